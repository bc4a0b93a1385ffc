//! `shaftcal plan` as a library call: the JSON for scripts, the σ-limit warning, and the
//! optimiser's proposal (no slower, every limit met, and what it changed).

use std::io::Write as _;

use shaftcal::config::BenchConfig;
use shaftcal::plan::{Plan, PlanReport, command, optimise};

const DEFAULT: &str = include_str!("../bench-configs/default.toml");

fn file(text: &str) -> tempfile::NamedTempFile {
    let mut f = tempfile::Builder::new().suffix(".toml").tempfile().unwrap();
    f.write_all(text.as_bytes()).unwrap();
    f
}

#[test]
fn json_carries_the_totals_and_every_estimate() {
    let f = file(DEFAULT);
    let out = command(f.path(), true, false, false).unwrap();
    assert!(out.limits_met);
    let v: serde_json::Value = serde_json::from_str(&out.text).unwrap();
    let t = &v["plan"]["totals"];
    let (seq, ovl, lb) = (
        t["sequential_s"].as_f64().unwrap(),
        t["overlapped_s"].as_f64().unwrap(),
        t["lower_bound_s"].as_f64().unwrap(),
    );
    assert!(lb <= ovl && ovl <= seq, "{t}");
    let ids: Vec<&str> = v["plan"]["sigma"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    for id in [
        "ins_alignment",
        "offsets",
        "eps_beta",
        "eps_gamma",
        "eps_theta",
    ] {
        assert!(ids.contains(&id), "{ids:?}");
    }
    // The per-step times add up to the whole run.
    let steps: f64 = v["plan"]["steps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["total_s"].as_f64().unwrap())
        .sum();
    assert!((steps - seq).abs() < 1e-6);
}

#[test]
fn a_limit_the_plan_cannot_meet_is_warned_and_fails_the_command() {
    let text = format!("{DEFAULT}\n[sigma_limits]\noffset_as = 0.2\n");
    let f = file(&text);
    let out = command(f.path(), false, false, false).unwrap();
    assert!(!out.limits_met);
    assert!(
        out.text.contains("WARNING: gimbal-base offsets"),
        "{}",
        out.text
    );
    assert!(out.text.contains("plan.sets"), "{}", out.text);
}

#[test]
fn optimiser_is_no_slower_meets_the_limits_and_says_what_it_changed() {
    let cfg = BenchConfig::from_toml(DEFAULT, "default.toml").unwrap();
    let o = optimise::optimise(&cfg).unwrap();
    assert!(o.after.meets_limits);
    assert!(o.after.overlapped_s <= o.before.overlapped_s);
    // What it proposes is what it reports.
    let again = Plan::new(&o.config).schedule(&o.config);
    assert!((again.makespan_s - o.after.overlapped_s).abs() < 1e-9);
    for c in &o.changes {
        assert_ne!(c.from, c.to);
    }
    assert!(o.config.validate().is_ok());
    // A tight tilt limit keeps the sweeps fine enough.
    let mut tight = cfg.clone();
    tight.limits.tilt_sigma_max_as = 0.06;
    let o = optimise::optimise(&tight).unwrap();
    assert!(o.after.meets_limits);
    let r = PlanReport::of(&o.config, &Plan::new(&o.config)).unwrap();
    for e in r.sigma.iter().filter(|e| e.limit_as.is_some()) {
        assert!(e.worst_as() <= 0.06, "{}: {}", e.id, e.worst_as());
    }
    // Deterministic.
    assert_eq!(optimise::optimise(&tight).unwrap().config, o.config);
}

#[test]
fn simulated_timing_scales_the_motion() {
    let f = file(DEFAULT);
    let real = command(f.path(), true, false, false).unwrap();
    let sim = command(f.path(), true, false, true).unwrap();
    let t = |s: &str| {
        let v: serde_json::Value = serde_json::from_str(s).unwrap();
        v["plan"]["totals"]["breakdown"].clone()
    };
    let (r, s) = (t(&real.text), t(&sim.text));
    assert_eq!(s["operator_s"].as_f64().unwrap(), 0.0);
    // The wire is emulated at the real baud rate: it does not scale.
    assert_eq!(s["wire_s"], r["wire_s"]);
    assert!(s["motion_s"].as_f64().unwrap() < r["motion_s"].as_f64().unwrap());
}
