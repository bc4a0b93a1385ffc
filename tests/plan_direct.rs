//! The plan against the direct simulation: the plan lists exactly the sightings and moves a run
//! makes, and the predicted 1-sigma of every estimate agrees with the 1-sigma the evaluation
//! reports over several seeds, within 5 %.

use shaftcal::config::BenchConfig;
use shaftcal::plan::{Action, Plan};
use shaftcal::procedure::acquire::Acquisition;
use shaftcal::procedure::bench::{Bench, BenchError, FacePair, InsAlignment, StationId, Target};
use shaftcal::procedure::evaluate::{Evaluation, evaluate};
use shaftcal::procedure::measure::{Measurement, Role};
use shaftcal::sim::bench::ShaftId;
use shaftcal::simbench::direct::DirectSim;

fn config() -> BenchConfig {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml");
    BenchConfig::from_file(&path).unwrap()
}

/// What the bench was asked to do, in order.
#[derive(Debug, Clone, PartialEq)]
enum Event {
    Move(ShaftId, f64),
    Sight(StationId, Target, u32),
    Adjust,
}

struct Recording {
    inner: DirectSim,
    events: Vec<Event>,
}

impl Bench for Recording {
    async fn sight(
        &mut self,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> Result<Vec<FacePair>, BenchError> {
        self.events.push(Event::Sight(station, target, sets));
        self.inner.sight(station, target, sets).await
    }
    async fn move_shaft(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        self.events.push(Event::Move(shaft, deg));
        self.inner.move_shaft(shaft, deg).await
    }
    async fn adjust_ins(&mut self, measured: InsAlignment) -> Result<(), BenchError> {
        self.events.push(Event::Adjust);
        self.inner.adjust_ins(measured).await
    }
    async fn step_boundary(&mut self, step: &str) -> Result<(), BenchError> {
        self.inner.step_boundary(step).await
    }
}

fn run(cfg: &BenchConfig) -> (Vec<Event>, Vec<Measurement>, Evaluation) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    let mut bench = Recording {
        inner: DirectSim::new(cfg),
        events: Vec::new(),
    };
    let mut progress = |_: &_, _: Option<&_>| {};
    let ms = rt.block_on(async {
        let mut acq = Acquisition::new(&mut bench, cfg, &mut progress);
        acq.run_all().await.unwrap();
        acq.measurements
    });
    let e = evaluate(cfg, &ms, None);
    (bench.events, ms, e)
}

fn planned_events(plan: &Plan) -> Vec<Event> {
    plan.actions
        .iter()
        .filter_map(|p| match &p.action {
            Action::Move { shaft, to_deg, .. } => Some(Event::Move(*shaft, *to_deg)),
            Action::Sight {
                station,
                target,
                sets,
                ..
            } => Some(Event::Sight(*station, *target, *sets)),
            Action::AdjustIns => Some(Event::Adjust),
            Action::SetUp { .. } | Action::Point { .. } => None,
        })
        .collect()
}

#[test]
fn the_plan_is_what_the_run_does() {
    for reversal in [true, false] {
        let mut cfg = config();
        cfg.plan.pitch_reversal = reversal;
        cfg.plan.sets = if reversal { 2 } else { 3 };
        let (events, ms, _) = run(&cfg);
        let attempts = ms
            .iter()
            .filter(|m| matches!(m.role, Role::AlignF(_)))
            .count() as u32;
        // The default unit is mounted out of tolerance and adjusted once.
        assert_eq!(attempts, 2);
        let plan = Plan::with_attempts(&cfg, attempts);
        assert_eq!(Plan::new(&cfg).actions, plan.actions);
        assert_eq!(planned_events(&plan), events);
        // And the sightings carry the shaft angles the run recorded.
        let planned: Vec<[f64; 3]> = plan
            .actions
            .iter()
            .filter_map(|p| match &p.action {
                Action::Sight { shafts_deg, .. } => Some(*shafts_deg),
                _ => None,
            })
            .collect();
        let recorded: Vec<[f64; 3]> = ms.iter().map(|m| m.shafts_deg).collect();
        assert_eq!(planned, recorded);
    }
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn predicted_sigma_agrees_with_the_reported_sigma_within_5_percent() {
    let base = config();
    let plan = Plan::new(&base);
    let predicted = plan.sigma(&base).unwrap();
    let get = |id: &str| {
        predicted
            .iter()
            .find(|e| e.id == id)
            .unwrap()
            .sigma_as
            .clone()
    };
    let mut reported: std::collections::BTreeMap<&str, Vec<Vec<f64>>> = Default::default();
    for seed in 1..=48 {
        let mut cfg = base.clone();
        cfg.sim.as_mut().unwrap().seed = seed;
        let (_, _, e) = run(&cfg);
        let o = e.offsets.unwrap();
        let mut put = |id, v: Vec<f64>| reported.entry(id).or_default().push(v);
        put(
            "offsets",
            vec![o.dh_sigma_as, o.rho_x_sigma_as, o.rho_y_sigma_as],
        );
        put("eps_beta", e.ins_shaft.unwrap().tilt.sigma_as.to_vec());
        put("eps_gamma", e.star_shaft.unwrap().tilt.sigma_as.to_vec());
        put(
            "eps_theta_8a",
            e.pitch_shaft.unwrap().tilt.sigma_as.to_vec(),
        );
        put(
            "eps_theta_8b",
            e.pitch_reversal.unwrap().tilt.sigma_as.to_vec(),
        );
        put("eps_theta", e.eps_theta.unwrap().sigma_as.to_vec());
    }
    for (id, runs) in &reported {
        let want = get(id);
        for (k, w) in want.iter().enumerate() {
            let r: Vec<f64> = runs.iter().map(|v| v[k]).collect();
            let got = rms(&r);
            let rel = got / w - 1.0;
            println!(
                "{id}[{k}]: predicted {w:.4}\", reported (RMS over seeds) {got:.4}\" ({:+.1} %)",
                100.0 * rel
            );
            assert!(rel.abs() < 0.05, "{id}[{k}]: predicted {w}, reported {got}");
        }
    }
}
