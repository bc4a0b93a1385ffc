//! Statistical checks of the uncertainties and the verdict on the direct simulation
//! (docs/method/uncertainty.md §7), with a bounded number of seeds.
//!
//! The seeds are fixed, so each test is deterministic (it cannot flake); the thresholds are chosen
//! by binomial reasoning so that the test fails when a rate is far from its goal and passes for a
//! rate at its goal (each test states the numbers). The full figures over 1000 seeds come from
//! `cargo run --release --example verdict_rates`.

use shaftcal::config::BenchConfig;
use shaftcal::procedure::evaluate::Evaluation;
use shaftcal::procedure::requirements::Verdict;
use shaftcal::procedure::uncertainty::{ALPHA_3SIGMA, Source, coverage_factor};
use shaftcal::simbench::direct::run_direct;

fn config() -> BenchConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml");
    BenchConfig::from_file(&path).unwrap()
}

fn runs(n: u64, first_seed: u64, edit: impl Fn(&mut BenchConfig)) -> Vec<Evaluation> {
    let base = config();
    (0..n)
        .map(|k| {
            let mut cfg = base.clone();
            edit(&mut cfg);
            cfg.sim.as_mut().unwrap().seed = first_seed + k;
            run_direct(&cfg).unwrap()
        })
        .collect()
}

#[test]
fn unit_within_specification_passes_and_offsets_are_covered() {
    // 100 seeds. A false-rejection rate at its goal of 0.5 % gives 3 or more rejections with
    // probability P(X ≥ 3 | n = 100, p = 0.005) = 1.4 %; the rate before issue 10 (6.6 %) gives 2
    // or fewer with probability 1.1 %. So at most 2 runs may end other than PASS.
    let evals = runs(100, 20_000, |_| {});
    let truth = config().sim.unwrap().truth;
    let rejected: Vec<(u64, Vec<String>)> = evals
        .iter()
        .enumerate()
        .filter(|(_, e)| e.verdict != Verdict::Pass)
        .map(|(k, e)| {
            (
                k as u64,
                e.requirements
                    .iter()
                    .filter(|r| r.outcome != Verdict::Pass)
                    .map(|r| format!("{} {}: {}", r.id, r.outcome.as_str(), r.detail))
                    .collect(),
            )
        })
        .collect();
    assert!(
        rejected.len() <= 2,
        "{} of 100 not PASS: {rejected:?}",
        rejected.len()
    );
    // Coverage of the offsets at k(ν)·u (the 99.73 % factor of Student t with their ν): 300
    // values, 0.27 % expected (0.8 values); P(X ≥ 4 | 300, 0.0027) = 0.9 %, while a σ used as
    // known on 16 degrees of freedom (0.85 % beyond 3σ) would give ≥ 4 with probability 24 %, and
    // a σ 30 % too small (2 % beyond) with 97 %. At most 3.
    let mut beyond = Vec::new();
    for (k, e) in evals.iter().enumerate() {
        let o = e.offsets.unwrap();
        assert_eq!(o.source, Source::Data);
        let kf = coverage_factor(o.dof, ALPHA_3SIGMA);
        assert!(kf > 3.0 && kf < 4.5, "{kf}");
        for (err, u) in [
            (o.rho_x_as - truth.calib[0], o.rho_x_sigma_as),
            (o.rho_y_as - truth.calib[1], o.rho_y_sigma_as),
            ((o.dh_z_deg - truth.calib[2]) * 3600.0, o.dh_sigma_as),
        ] {
            if err.abs() > kf * u {
                beyond.push((k, err / u));
            }
        }
        // Every decided requirement states its risks.
        for r in e.requirements.iter().filter(|r| r.rule.is_some()) {
            assert!(
                r.p_conforming.is_some_and(|p| (0.0..=1.0).contains(&p)),
                "{r:?}"
            );
        }
        assert!((0.0..=1.0).contains(&e.risk.p_false_accept), "{:?}", e.risk);
    }
    assert!(beyond.len() <= 3, "{beyond:?}");
}

#[test]
fn one_set_takes_sigma_from_the_configured_reading_noise() {
    // With one set the data give no σ: the configured reading noise does, and it matches the
    // scatter. 40 seeds, 120 normalised errors: their RMS has a standard error of about
    // 1/√240 ≈ 0.065, so [0.75, 1.25] is a ±4 standard-error band around 1; the σ before issue 10
    // was 0 (RMS infinite).
    let evals = runs(40, 30_000, |c| c.plan.sets = 1);
    let truth = config().sim.unwrap().truth;
    let mut z = Vec::new();
    let mut not_pass = 0;
    for e in &evals {
        let o = e.offsets.unwrap();
        assert_eq!(o.source, Source::ConfiguredReadingNoise);
        assert_eq!(o.dof, None);
        assert!(o.rho_x_sigma_as > 0.3 && o.rho_y_sigma_as > 0.3 && o.dh_sigma_as > 0.3);
        z.push((o.rho_x_as - truth.calib[0]) / o.rho_x_sigma_as);
        z.push((o.rho_y_as - truth.calib[1]) / o.rho_y_sigma_as);
        z.push((o.dh_z_deg - truth.calib[2]) * 3600.0 / o.dh_sigma_as);
        let a = e.alignment.last().unwrap();
        assert!(a.sigma_as.iter().all(|s| *s > 0.0) && a.source == Source::ConfiguredReadingNoise);
        let tie = e.ins_shaft.as_ref().unwrap().tie.unwrap();
        assert!(tie.sigma_as.iter().all(|s| *s > 0.0));
        if e.verdict != Verdict::Pass {
            not_pass += 1;
        }
    }
    let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    assert!((0.75..=1.25).contains(&rms), "RMS z = {rms}");
    // Before issue 10, 27 % of one-set runs failed: 40 runs with at most 2 rejections has
    // probability 0.03 % at 27 % and 99.9 % at 0.5 %.
    assert!(not_pass <= 2, "{not_pass} of 40 one-set runs not PASS");
}

#[test]
fn unit_ten_percent_over_a_limit_is_not_accepted() {
    // A pitch-shaft tilt 10 % over its limit. 30 seeds, none may be accepted: a false-acceptance
    // rate of 0.5 % would accept none of 30 with probability 86 %, a rate of 10 % with 4 %.
    // INDETERMINATE counts as not accepted.
    let limit = config().limits.eps_theta_max_as;
    let evals = runs(30, 40_000, |c| {
        c.sim.as_mut().unwrap().truth.eps_theta_as = [0.0, 1.1 * limit];
    });
    for e in &evals {
        assert_ne!(e.verdict, Verdict::Pass);
        let r = e
            .requirements
            .iter()
            .find(|r| r.id == "pitch_shaft_tilt")
            .unwrap();
        assert_eq!(r.outcome, Verdict::Fail, "{}", r.detail);
        assert!(r.p_false_reject.unwrap() < 1e-6, "{r:?}");
        assert!(e.risk.p_false_reject < 1e-6);
    }
}
