//! The procedure against the direct simulation: every injected tilt and offset is recovered
//! within three reported standard deviations, over several seeds, and the reported standard
//! deviations agree with the scatter of the estimates.

use shaftcal::config::BenchConfig;
use shaftcal::gimbal::ShaftId;
use shaftcal::procedure::acquire::{Acquisition, Progress, SetAside, skipped_steps};
use shaftcal::procedure::bench::{
    Bench, BenchError, FacePair, InsAlignment, StationId, StepRequest, Target,
};
use shaftcal::procedure::evaluate::{Evaluation, evaluate};
use shaftcal::procedure::measure::{Measurement, Step};
use shaftcal::procedure::requirements::Verdict;
use shaftcal::simbench::direct::DirectSim;

fn config(name: &str) -> BenchConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench-configs")
        .join(name);
    BenchConfig::from_file(&path).unwrap()
}

fn run(cfg: &BenchConfig) -> Evaluation {
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    let mut bench = DirectSim::new(cfg);
    let mut progress = |_: &_, _: Option<&_>| {};
    let ms = rt.block_on(async {
        let mut acq = Acquisition::new(&mut bench, cfg, &mut progress);
        acq.run_all().await.unwrap();
        acq.measurements
    });
    evaluate(cfg, &ms, None)
}

#[test]
fn default_unit_passes_and_recovers_the_truth() {
    let cfg = config("default.toml");
    let e = run(&cfg);
    for r in &e.requirements {
        println!("{:<28} {:?} {}", r.id, r.outcome, r.detail);
    }
    assert!(e.problems.is_empty(), "{:?}", e.problems);
    assert_eq!(e.verdict, Verdict::Pass);
    let t = &cfg.sim.as_ref().unwrap().truth;
    let check = |what: &str, est: [f64; 2], sigma: [f64; 2], truth: [f64; 2]| {
        for k in 0..2 {
            let z = (est[k] - truth[k]) / sigma[k];
            println!(
                "{what}[{k}]: {:.3} ± {:.3} vs {:.3} (z {z:.2})",
                est[k], sigma[k], truth[k]
            );
            assert!(z.abs() < 4.0, "{what}[{k}]");
        }
    };
    let b = e.ins_shaft.as_ref().unwrap();
    check("eps_beta", b.tilt.value_as, b.tilt.sigma_as, t.eps_beta_as);
    let g = e.star_shaft.as_ref().unwrap();
    check(
        "eps_gamma",
        g.tilt.value_as,
        g.tilt.sigma_as,
        t.eps_gamma_as,
    );
    let th = e.eps_theta.as_ref().unwrap();
    check("eps_theta", th.value_as, th.sigma_as, t.eps_theta_as);
    let o = e.offsets.unwrap();
    check(
        "rho",
        [o.rho_x_as, o.rho_y_as],
        [o.rho_x_sigma_as, o.rho_y_sigma_as],
        [t.calib[0], t.calib[1]],
    );
    let dh = (o.dh_z_deg - t.calib[2]) * 3600.0;
    println!("dH_z: {dh:.3} ± {:.3}", o.dh_sigma_as);
    assert!(dh.abs() < 4.0 * o.dh_sigma_as, "dH_z off by {dh}");
}

#[test]
fn reported_sigmas_match_the_scatter_over_seeds() {
    let base = config("default.toml");
    let truth = base.sim.as_ref().unwrap().truth.clone();
    let mut z = Vec::new();
    let mut z_off = Vec::new();
    for seed in 1..=20u64 {
        let mut cfg = base.clone();
        cfg.sim.as_mut().unwrap().seed = 100 + seed;
        let e = run(&cfg);
        let est = [
            (e.ins_shaft.as_ref().unwrap().tilt, truth.eps_beta_as),
            (e.star_shaft.as_ref().unwrap().tilt, truth.eps_gamma_as),
            (*e.eps_theta.as_ref().unwrap(), truth.eps_theta_as),
        ];
        for (t, want) in est {
            z.extend((0..2).map(|k| (t.value_as[k] - want[k]) / t.sigma_as[k]));
        }
        let o = e.offsets.unwrap();
        z_off.push((o.rho_x_as - truth.calib[0]) / o.rho_x_sigma_as);
        z_off.push((o.rho_y_as - truth.calib[1]) / o.rho_y_sigma_as);
        z_off.push((o.dh_z_deg - truth.calib[2]) * 3600.0 / o.dh_sigma_as);
    }
    let n = z.len() as f64;
    let rms = (z.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    println!("{} normalised errors, RMS {rms:.3}", z.len());
    assert!(
        (0.7..=1.3).contains(&rms),
        "reported sigmas disagree with the scatter: RMS z = {rms}"
    );
    // Every estimate of the first five seeds within three reported sigmas (over all 20 seeds and
    // 9 components, a Gaussian puts about one value in 200 beyond 3 sigma by chance).
    assert!(z[..30].iter().all(|v| v.abs() < 3.0), "{z:?}");
    let rms_off = (z_off.iter().map(|v| v * v).sum::<f64>() / z_off.len() as f64).sqrt();
    println!("{} normalised offset errors, RMS {rms_off:.3}", z_off.len());
    assert!(z_off[..15].iter().all(|v| v.abs() < 3.0), "{z_off:?}");
    assert!(
        (0.7..=1.3).contains(&rms_off),
        "offset sigmas disagree with the scatter: RMS z = {rms_off}"
    );
}

#[test]
fn out_of_spec_unit_fails_on_the_pitch_shaft_tilt() {
    let cfg = config("out-of-spec.toml");
    let e = run(&cfg);
    assert_eq!(e.verdict, Verdict::Fail);
    let failed: Vec<&str> = e
        .requirements
        .iter()
        .filter(|r| r.outcome == Verdict::Fail)
        .map(|r| r.id.as_str())
        .collect();
    assert_eq!(failed, vec!["pitch_shaft_tilt"]);
}

/// The direct simulation, with an operator who answers "repeat" or "skip" instead of the set-up
/// of the `at`-th sighting (counted from 1 over the whole run).
struct Answering {
    inner: DirectSim,
    sightings: u32,
    at: std::collections::BTreeMap<u32, StepRequest>,
}

impl Bench for Answering {
    async fn sight(
        &mut self,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> Result<Vec<FacePair>, BenchError> {
        self.sightings += 1;
        if let Some(&r) = self.at.get(&self.sightings) {
            return Err(BenchError::StepInterrupted(r));
        }
        self.inner.sight(station, target, sets).await
    }
    async fn move_shaft(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        self.inner.move_shaft(shaft, deg).await
    }
    async fn adjust_ins(&mut self, measured: InsAlignment) -> Result<(), BenchError> {
        self.inner.adjust_ins(measured).await
    }
    async fn step_boundary(&mut self, step: &str) -> Result<(), BenchError> {
        self.inner.step_boundary(step).await
    }
}

/// The acquisition with answers at `at`: the kept measurements, what was set aside, and the
/// progress events.
fn run_answering(
    cfg: &BenchConfig,
    at: &[(u32, StepRequest)],
) -> (Vec<Measurement>, Vec<SetAside>, Vec<Progress>) {
    let mut bench = Answering {
        inner: DirectSim::new(cfg),
        sightings: 0,
        at: at.iter().copied().collect(),
    };
    let mut events = Vec::new();
    let mut progress = |p: &Progress, _: Option<&Measurement>| events.push(p.clone());
    let (ms, aside) = futures::executor::block_on(async {
        let mut acq = Acquisition::new(&mut bench, cfg, &mut progress);
        acq.run_all().await.unwrap();
        (acq.measurements, acq.set_aside)
    });
    (ms, aside, events)
}

#[test]
fn a_repeated_step_is_measured_again_from_its_start_and_its_first_attempt_set_aside() {
    let cfg = config("default.toml");
    let (plain, none, _) = run_answering(&cfg, &[]);
    assert!(none.is_empty());
    // The sixth sighting of step 6 (the INS azimuth sweep) is answered "repeat".
    let k = plain.iter().position(|m| m.step == Step::InsShaft).unwrap() as u32 + 6;
    let (ms, aside, events) = run_answering(&cfg, &[(k, StepRequest::Repeat)]);
    assert_eq!(aside.len(), 1);
    let a = &aside[0];
    assert_eq!(
        (a.step, a.attempt, a.request),
        (Step::InsShaft, 1, StepRequest::Repeat)
    );
    assert_eq!(
        a.measurements.len(),
        5,
        "the five sightings before the answer"
    );
    assert!(a.measurements.iter().all(|m| m.attempt == 1));
    // What is kept is the plan's sightings, once each; step 6's are all of attempt 2.
    assert_eq!(ms.len(), plain.len());
    for (m, p) in ms.iter().zip(&plain) {
        assert_eq!((m.step, m.role), (p.step, p.role));
        let want = if m.step == Step::InsShaft { 2 } else { 1 };
        assert_eq!(m.attempt, want, "{:?} {:?}", m.step, m.role);
    }
    let starts: Vec<_> = events
        .iter()
        .filter_map(|p| match p {
            Progress::StepStart { step, attempt, .. } if *step == Step::InsShaft => Some(*attempt),
            _ => None,
        })
        .collect();
    assert_eq!(starts, [1, 2]);
    assert_eq!(evaluate(&cfg, &ms, None).verdict, Verdict::Pass);
}

#[test]
fn a_skipped_step_is_recorded_and_what_it_measures_is_not_measured() {
    let cfg = config("default.toml");
    let (plain, _, _) = run_answering(&cfg, &[]);
    let first = |s: Step| plain.iter().position(|m| m.step == s).unwrap() as u32 + 1;
    // Skip step 7 at its third sighting.
    let (ms, aside, events) =
        run_answering(&cfg, &[(first(Step::StarShaft) + 2, StepRequest::Skip)]);
    assert_eq!(aside.len(), 1);
    assert_eq!(
        (aside[0].step, aside[0].request),
        (Step::StarShaft, StepRequest::Skip)
    );
    assert_eq!(aside[0].measurements.len(), 2);
    assert!(ms.iter().all(|m| m.step != Step::StarShaft));
    assert_eq!(
        ms.len(),
        plain.len() - plain.iter().filter(|m| m.step == Step::StarShaft).count()
    );
    assert!(events.iter().any(|p| matches!(
        p,
        Progress::SetAside {
            step: Step::StarShaft,
            request: StepRequest::Skip,
            sightings: 2,
            ..
        }
    )));
    let e = evaluate(&cfg, &ms, None).with_skipped(&skipped_steps(&aside));
    assert_eq!(e.skipped_steps, [Step::StarShaft]);
    assert_eq!(
        e.verdict,
        Verdict::Error,
        "a skipped step never passes the unit"
    );
    let tilt = e
        .requirements
        .iter()
        .find(|r| r.id == "star_azimuth_shaft_tilt")
        .unwrap();
    assert_eq!(tilt.outcome, Verdict::Error);
    assert!(tilt.detail.contains("skipped step 7"), "{}", tilt.detail);
    // What the other steps measure is evaluated as usual.
    let ins = e
        .requirements
        .iter()
        .find(|r| r.id == "ins_shaft_tilt")
        .unwrap();
    assert_eq!(ins.outcome, Verdict::Pass);
    assert!(
        e.problems
            .iter()
            .any(|p| p.contains("skipped by the operator"))
    );
}
