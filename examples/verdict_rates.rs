//! The statistical figures of docs/method/uncertainty.md, measured over many seeds of the direct
//! simulation:
//!
//! ```text
//! cargo run --release --example verdict_rates -- [SEEDS]
//! ```
//!
//! * with `plan.sets = 1`: the reported 1-sigma of ρx, ρy, ΔH against the true scatter of their
//!   errors, and the verdict's false-rejection rate;
//! * with the default plan: the coverage of "3 sigma" on every estimate (share of errors beyond
//!   three reported sigmas, 0.27 % for a correct σ and Gaussian errors), and the false-rejection
//!   rate of the verdict for the default unit (within specification), per requirement;
//! * the false-acceptance rate for a unit whose pitch-shaft tilt is 10 % over its limit, and for
//!   one 1 % over it (INDETERMINATE is not an acceptance).
//!
//! The figures before issue 10 came from this example at commit 745469d (without the coverage
//! factor lines, which need the degrees of freedom).

use shaftcal::config::BenchConfig;
use shaftcal::procedure::evaluate::Evaluation;
use shaftcal::procedure::requirements::Verdict;
use shaftcal::procedure::uncertainty::{ALPHA_3SIGMA, coverage_factor};
use shaftcal::simbench::direct::run_direct;

fn config() -> BenchConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml");
    BenchConfig::from_file(&path).expect("bench-configs/default.toml")
}

fn runs(base: &BenchConfig, seeds: u64, edit: impl Fn(&mut BenchConfig)) -> Vec<Evaluation> {
    (0..seeds)
        .map(|k| {
            let mut cfg = base.clone();
            edit(&mut cfg);
            cfg.sim.as_mut().expect("[sim]").seed = 10_000 + k;
            run_direct(&cfg).expect("direct simulation")
        })
        .collect()
}

fn std_of(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Errors, reported sigmas and 99.73 % coverage factors of the offsets: (ρx, ρy, ΔH_z), arcsec.
fn offset_errors(e: &Evaluation, truth: [f64; 3]) -> [(f64, f64, f64); 3] {
    let o = e.offsets.expect("offsets");
    let k = coverage_factor(o.dof, ALPHA_3SIGMA);
    [
        (o.rho_x_as - truth[0], o.rho_x_sigma_as, k),
        (o.rho_y_as - truth[1], o.rho_y_sigma_as, k),
        ((o.dh_z_deg - truth[2]) * 3600.0, o.dh_sigma_as, k),
    ]
}

fn rejection(evals: &[Evaluation], what: &str) {
    let n = evals.len();
    let not_pass = evals.iter().filter(|e| e.verdict != Verdict::Pass).count();
    println!(
        "{what}: verdict not PASS in {not_pass} of {n} runs ({:.2} %)",
        100.0 * not_pass as f64 / n as f64
    );
    let mut by_req = std::collections::BTreeMap::<String, usize>::new();
    for e in evals {
        for r in e.requirements.iter().filter(|r| r.outcome != Verdict::Pass) {
            *by_req
                .entry(format!("{} {:?}", r.id, r.outcome))
                .or_default() += 1;
        }
    }
    for (id, c) in by_req {
        println!("    {id}: {c}");
    }
}

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().expect("SEEDS must be a number"))
        .unwrap_or(1000);
    let base = config();
    let truth = base.sim.as_ref().expect("[sim]").truth.clone();

    println!("== plan.sets = 1, default unit, {seeds} seeds");
    let one = runs(&base, seeds, |c| c.plan.sets = 1);
    for (k, name) in ["rho_x", "rho_y", "dH_z"].iter().enumerate() {
        let errs: Vec<(f64, f64, f64)> = one
            .iter()
            .map(|e| offset_errors(e, truth.calib)[k])
            .collect();
        let err: Vec<f64> = errs.iter().map(|x| x.0).collect();
        let sig: Vec<f64> = errs.iter().map(|x| x.1).collect();
        println!(
            "{name}: reported sigma mean {:.3}\" (min {:.3}), true scatter {:.3}\"",
            mean(&sig),
            sig.iter().copied().fold(f64::INFINITY, f64::min),
            std_of(&err)
        );
    }
    rejection(&one, "sets = 1");

    println!("== default plan, default unit (within specification), {seeds} seeds");
    let def = runs(&base, seeds, |_| {});
    let mut beyond_off = 0;
    let mut beyond_off_k = 0;
    let mut n_off = 0;
    for e in &def {
        for (err, s, k) in offset_errors(e, truth.calib) {
            n_off += 1;
            if err.abs() > 3.0 * s {
                beyond_off += 1;
            }
            if err.abs() > k * s {
                beyond_off_k += 1;
            }
        }
    }
    let mut beyond_tilt = 0;
    let mut beyond_tilt_k = 0;
    let mut n_tilt = 0;
    for e in &def {
        let est = [
            (e.ins_shaft.as_ref().expect("ins").tilt, truth.eps_beta_as),
            (
                e.star_shaft.as_ref().expect("star").tilt,
                truth.eps_gamma_as,
            ),
            (e.eps_theta.expect("theta"), truth.eps_theta_as),
        ];
        for (t, want) in est {
            for (k, w) in want.iter().enumerate() {
                n_tilt += 1;
                let err = (t.value_as[k] - w).abs();
                if err > 3.0 * t.sigma_as[k] {
                    beyond_tilt += 1;
                }
                let kt = coverage_factor(t.dof, ALPHA_3SIGMA);
                if err > kt * t.sigma_as[k] {
                    beyond_tilt_k += 1;
                }
            }
        }
    }
    println!(
        "offsets beyond 3 reported sigma: {beyond_off} of {n_off} ({:.2} %; 0.27 % expected)",
        100.0 * beyond_off as f64 / n_off as f64
    );
    println!(
        "tilt components beyond 3 reported sigma: {beyond_tilt} of {n_tilt} ({:.2} %; 0.27 % expected)",
        100.0 * beyond_tilt as f64 / n_tilt as f64
    );
    println!(
        "offsets beyond k(nu) reported sigma (the 99.73 % coverage factor of their dof): {beyond_off_k} of {n_off} ({:.2} %)",
        100.0 * beyond_off_k as f64 / n_off as f64
    );
    println!(
        "tilt components beyond k(nu) reported sigma: {beyond_tilt_k} of {n_tilt} ({:.2} %)",
        100.0 * beyond_tilt_k as f64 / n_tilt as f64
    );
    // The pitch reversal: the scatter of the 8a − 8b difference against its reported σ.
    for (k, name) in ["kappa", "i"].iter().enumerate() {
        let (d, s): (Vec<f64>, Vec<f64>) = def
            .iter()
            .map(|e| {
                let (a, b) = (
                    e.pitch_shaft.as_ref().expect("8a").tilt,
                    e.pitch_reversal.as_ref().expect("8b").tilt,
                );
                (
                    a.value_as[k] - b.value_as[k],
                    a.sigma_as[k].powi(2) + b.sigma_as[k].powi(2),
                )
            })
            .unzip();
        let reported = mean(&s).sqrt();
        println!(
            "pitch reversal 8a - 8b, {name}: scatter {:.4}\", reported sigma {reported:.4}\" (ratio {:.3}), mean {:+.4}\"",
            std_of(&d),
            std_of(&d) / reported,
            mean(&d)
        );
    }
    rejection(&def, "within specification");

    for (over, what) in [(1.10, "10 %"), (1.01, "1 %")] {
        let limit = base.limits.eps_theta_max_as;
        println!(
            "== pitch-shaft tilt {what} over its limit ({:.1}\" vs {limit}\"), {seeds} seeds",
            over * limit
        );
        let out = runs(&base, seeds, |c| {
            c.sim.as_mut().expect("[sim]").truth.eps_theta_as = [0.0, over * limit];
        });
        let accepted = out.iter().filter(|e| e.verdict == Verdict::Pass).count();
        let indeterminate = out
            .iter()
            .filter(|e| e.verdict == Verdict::Indeterminate)
            .count();
        println!("verdict INDETERMINATE (not accepted) in {indeterminate} of {seeds} runs");
        let tilt_pass = out
            .iter()
            .filter(|e| {
                e.requirements
                    .iter()
                    .any(|r| r.id == "pitch_shaft_tilt" && r.outcome == Verdict::Pass)
            })
            .count();
        println!(
            "verdict PASS (false acceptance) in {accepted} of {seeds} runs ({:.2} %); pitch_shaft_tilt PASS in {tilt_pass}",
            100.0 * accepted as f64 / seeds as f64
        );
    }
}
