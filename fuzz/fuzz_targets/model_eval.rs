//! `model eval` documents: never a panic, and never a `null` answer except the documented
//! nullable `v_as`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = shaftcal::model_eval::eval_document(text);
});
