//! SLCAN lines into the driver (line splitter and parser) and into the simulated adapter.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use shaftcal::can::slcan::{LineSplitter, encode_frame, parse_line};
use shaftcal_sim::slcan::{Adapter, AdapterOptions, parse_transmit};

fuzz_target!(|data: &[u8]| {
    let mut split = LineSplitter::default();
    split.extend(data);
    while let Some(line) = split.next_line() {
        if let Ok(line) = line
            && let Ok(Some(shaftcal::can::slcan::Event::Frame(frame))) = parse_line(&line)
        {
            // A parsed frame encodes back to a line that parses to the same frame.
            let mut out = Vec::new();
            encode_frame(&frame, &mut out);
            let again = parse_line(&out[..out.len() - 1]);
            assert!(
                matches!(again, Ok(Some(shaftcal::can::slcan::Event::Frame(f))) if f == frame),
                "{frame:?} -> {out:?} -> {again:?}"
            );
        }
    }
    let mut adapter = Adapter::new(AdapterOptions::default());
    for (k, line) in data.split(|&b| b == b'\r').enumerate() {
        let _ = parse_transmit(line);
        let reply = adapter.on_line(line);
        if let Some(f) = reply.frame {
            let _ = adapter.on_bus_frame(&f, Duration::from_millis(k as u64));
        }
    }
});
