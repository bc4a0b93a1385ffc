//! Inputs the fuzzers found (tests/data/fuzz-regressions/TARGET/), replayed through the same
//! entry points as the fuzz targets, with the memory they allocate counted: a damaged file must
//! not make the reader allocate what a flipped length field declares.

use std::alloc::System;
use std::path::Path;

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

fn inputs(target: &str) -> Vec<(String, Vec<u8>)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/fuzz-regressions")
        .join(target);
    let mut out: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    out.sort();
    assert!(!out.is_empty(), "no inputs in {}", dir.display());
    out
}

/// Each input through `recover` (the `mcap_recover` fuzz target's property), allocating less
/// than 64 MiB in all; the inputs are a few kilobytes. (One test in this binary: the count is
/// the process's.)
/// ... and without a panic anywhere, not even one that `recover` catches inside the mcap crate
/// (the fuzz build aborts on it; a user would see its message).
#[test]
fn mcap_recover_inputs_stay_within_bounded_memory() {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static PANICS: AtomicUsize = AtomicUsize::new(0);
    std::panic::set_hook(Box::new(|info| {
        PANICS.fetch_add(1, Ordering::SeqCst);
        eprintln!("panic: {info}");
    }));
    const BOUND: usize = 64 << 20;
    for (name, data) in inputs("mcap_recover") {
        let panics = PANICS.load(Ordering::SeqCst);
        let region = Region::new(GLOBAL);
        if let Ok((out, report)) = shaftcal::record::recover_bytes(&data) {
            let mut n = 0u64;
            for m in mcap::MessageStream::new(&out).expect("recover writes a readable file") {
                m.expect("recover writes valid messages");
                n += 1;
            }
            assert_eq!(n, report.messages_recovered, "{name}");
        }
        let allocated = region.change().bytes_allocated;
        eprintln!("{name}: {allocated} bytes allocated");
        assert!(
            allocated <= BOUND,
            "{name}: {allocated} bytes allocated for a {}-byte input",
            data.len()
        );
        assert_eq!(
            PANICS.load(Ordering::SeqCst),
            panics,
            "{name}: a panic (above)"
        );
    }
}
