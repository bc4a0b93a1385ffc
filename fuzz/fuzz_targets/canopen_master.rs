//! CAN frames into the CANopen master's cores: classification by COB-ID, heartbeat and NMT
//! decoding, the heartbeat consumer, EMCY, PDO mapping, and an SDO client transfer fed
//! arbitrary responses.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use shaftcal::can::Frame;
use shaftcal::canopen::Message;
use shaftcal::canopen::emcy::Emcy;
use shaftcal::canopen::nmt::{HeartbeatConsumer, NmtCommand, NmtState};
use shaftcal::canopen::pdo::{MappingEntry, decode_mapped};
use shaftcal::canopen::sdo::{Address, Progress, Transfer};

/// Frames: 2 bytes id (11 bits), 1 byte length (≤ 8), data.
fn frames(mut data: &[u8]) -> Vec<Frame> {
    let mut out = Vec::new();
    while data.len() >= 3 {
        let id = u16::from_le_bytes([data[0], data[1]]) & 0x7FF;
        let len = usize::from(data[2] % 9).min(data.len() - 3);
        if let Some(f) = Frame::standard(id, &data[3..3 + len]) {
            out.push(f);
        }
        data = &data[3 + len..];
    }
    out
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else {
        return;
    };
    let frames = frames(rest);
    let mapping = [
        MappingEntry::new(0x6041, 0, 16),
        MappingEntry::new(0x6064, 0, 32),
    ];
    let mut hb = HeartbeatConsumer::new(Duration::from_millis(300));
    let addr = Address::new(0x6064, 0);
    let (mut transfer, _first) = if sel & 1 == 0 {
        Transfer::upload(addr)
    } else {
        Transfer::download(addr, &rest[..rest.len().min(40)])
    };
    for (k, frame) in frames.iter().enumerate() {
        let now = Duration::from_millis(k as u64 * 37);
        match Message::classify(frame) {
            Message::Heartbeat(_, d) => {
                if let Some(state) = NmtState::decode_heartbeat(d) {
                    let _ = hb.on_heartbeat(now, state);
                }
            }
            Message::Emcy(_, d) => {
                let _ = Emcy::decode(d);
            }
            Message::Tpdo(..) => {
                let _ = decode_mapped(&mapping, frame.data());
            }
            Message::SdoResponse(_, d) => {
                if let Progress::Send(_) = transfer.on_response(d) {}
            }
            _ => {}
        }
        let _ = NmtCommand::decode(frame.data());
        let _ = hb.poll(now);
        let _ = transfer.on_response(frame.data());
    }
});
