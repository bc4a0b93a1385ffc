//! CAN frames into the simulated CiA 402 drive: SDO, NMT, PDO, SYNC, EMCY-shaped garbage, with
//! time advancing between frames.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::node::DriveNode;
use shaftcal_sim::canopen::{CanFrame, DriveConfig};

fuzz_target!(|data: &[u8]| {
    let mut node = DriveNode::new(DriveConfig::star_pitch(), ShaftState::default());
    let mut out = Vec::new();
    let mut now = Duration::ZERO;
    node.power_on(now, &mut out);
    let mut rest = data;
    while rest.len() >= 3 {
        // Ids near the node's own COB-IDs most of the time, so that SDO and PDO paths are hit.
        let raw = u16::from_le_bytes([rest[0], rest[1]]);
        let id = match raw >> 14 {
            0 => 0x600 + u16::from(node.node_id()),
            1 => 0x200 + (raw & 0x300) + u16::from(node.node_id()),
            2 => raw & 0x0FF,
            _ => raw & 0x7FF,
        };
        let len = usize::from(rest[2] % 9).min(rest.len() - 3);
        let frame = CanFrame::standard(id, &rest[3..3 + len]);
        rest = &rest[3 + len..];
        now += Duration::from_millis(u64::from(raw & 0x1F));
        node.handle(now, &frame, &mut out);
        node.poll(now, &mut out);
        out.clear();
    }
});
