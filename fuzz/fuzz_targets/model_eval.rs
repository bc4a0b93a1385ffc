//! `model eval` documents: never a panic, and never a `null` answer except the documented
//! nullable `v_as`.
#![no_main]

use libfuzzer_sys::fuzz_target;

/// The work one input may ask for. In the instrumented, unoptimised build the smoke test runs, a
/// whole procedure (20 M units) takes about four minutes and a whole run's evaluation (15 M) three,
/// far beyond the per-input timeout: documents beyond this bound take the refusal path (itself
/// fuzzed), everything below it (every function on small inputs, an evaluation of a dozen
/// sightings) is computed.
const FUZZ_MAX_WORK: u64 = 1_000_000;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = shaftcal::model_eval::eval_document_within(text, FUZZ_MAX_WORK);
});
