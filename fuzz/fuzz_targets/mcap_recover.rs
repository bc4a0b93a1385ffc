//! Arbitrary bytes into the MCAP scan and `recover`: never a panic, and what recover writes is a
//! valid MCAP file that the mcap crate reads back with the reported number of messages.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok((out, report)) = shaftcal::record::recover_bytes(data) else {
        return;
    };
    let n = mcap::MessageStream::new(&out)
        .expect("recover writes a readable file")
        .map(|m| m.expect("recover writes valid messages"))
        .count() as u64;
    assert_eq!(n, report.messages_recovered);
});
