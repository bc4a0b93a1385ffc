//! GeoCOM requests into the simulated theodolite: the line assembler, the request parser and
//! the device itself.
#![no_main]

use std::time::Duration;

use bytes::BytesMut;
use libfuzzer_sys::fuzz_target;
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::geocom::config::TheodoliteConfig;
use shaftcal_sim::geocom::device::Device;
use shaftcal_sim::geocom::wire::{Line, LineAssembler, parse_request};
use tokio_util::codec::Decoder;

fuzz_target!(|data: &[u8]| {
    let _ = parse_request(data);
    let mut lines = LineAssembler::new(256);
    let mut buf = BytesMut::from(data);
    let mut device = Device::new(TheodoliteConfig::default(), ShaftState::default());
    let mut now = Duration::ZERO;
    while let Ok(Some(line)) = lines.decode(&mut buf) {
        if let Line::Text(t) = &line {
            let _ = parse_request(t);
        }
        now += Duration::from_millis(50);
        let _ = device.handle_line(&line, now);
    }
});
