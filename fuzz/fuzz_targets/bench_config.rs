//! Bench configurations: parse and validate never panic; an accepted configuration yields a
//! bounded plan inside its limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use shaftcal::config::BenchConfig;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match BenchConfig::from_toml(text, "fuzz.toml") {
        Ok(cfg) => {
            let plan = shaftcal::config::validate::planned_targets(&cfg);
            for (targets, (_, axis)) in plan.iter().zip(cfg.axes.iter()) {
                assert!(targets.len() < 5000);
                for t in targets {
                    assert!(t.is_finite() && *t >= axis.min_deg && *t <= axis.max_deg);
                }
            }
        }
        Err(e) => {
            // Every error names the file, a line and a column.
            assert!(e.to_string().starts_with("fuzz.toml:"), "{e}");
        }
    }
});
