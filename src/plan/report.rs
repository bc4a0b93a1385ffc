//! What `shaftcal plan` prints: the set-ups, the sightings and the bench time per step, the
//! overlapped schedule and its lower bound, the predicted 1-sigma of every estimate with the
//! condition of each fit, and warnings where a configured limit cannot be met.

use std::fmt::Write as _;

use serde::Serialize;

use super::actions::Action;
use super::sigma::{self, EstimateSigma, SigmaError};
use super::timing::Breakdown;
use super::{Plan, wire};
use crate::config::BenchConfig;
use crate::procedure::bench::{StationId, Target};
use crate::procedure::measure::Step;

/// A set-up of an instrument at a station.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SetUpLine {
    /// The step it happens in.
    pub step: Step,
    /// Instrument.
    pub instrument: String,
    /// Station.
    pub station: StationId,
    /// The target it is set on first.
    pub target: String,
}

/// One step of the plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepLine {
    /// The step.
    pub step: Step,
    /// Its title.
    pub title: &'static str,
    /// Set-ups by the operator.
    pub setups: usize,
    /// Motorized pointings onto another target.
    pub pointings: usize,
    /// Sightings.
    pub sightings: usize,
    /// Face pairs.
    pub face_pairs: u32,
    /// Shaft moves.
    pub moves: usize,
    /// Where the time goes, s.
    pub time: Breakdown,
    /// Bench time of the step, s.
    pub total_s: f64,
}

/// Bytes and wire time of one two-face measurement of an instrument.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WireLine {
    /// Instrument.
    pub instrument: String,
    /// Baud rate.
    pub baud: u32,
    /// The exchanges.
    pub exchanges: Vec<wire::ExchangeBytes>,
    /// Wire time of one two-face measurement, s.
    pub seconds: f64,
}

/// Bench time of the whole run, s.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Totals {
    /// The sequential plan (the run as it is today).
    pub sequential_s: f64,
    /// The sequential plan if every alignment attempt is needed.
    pub sequential_worst_case_s: f64,
    /// The overlapped schedule.
    pub overlapped_s: f64,
    /// No schedule can be shorter.
    pub lower_bound_s: f64,
    /// What sets the lower bound.
    pub lower_bound_set_by: String,
    /// Sequential over the lower bound.
    pub sequential_ratio: f64,
    /// Overlapped over the lower bound.
    pub overlapped_ratio: f64,
    /// Where the sequential time goes.
    pub breakdown: Breakdown,
}

/// The whole plan summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlanReport {
    /// What the figures assume.
    pub assumptions: Vec<String>,
    /// Alignment attempts counted on.
    pub alignment_attempts: u32,
    /// The set-ups in order.
    pub setups: Vec<SetUpLine>,
    /// How many times the run asks the operator for something (set-ups, first pointings at a
    /// station, re-levellings, the INS adjustment): the N of the run's "operator task k of N".
    pub operator_prompts: u32,
    /// The steps in order.
    pub steps: Vec<StepLine>,
    /// The run.
    pub totals: Totals,
    /// The GeoCOM traffic of a two-face measurement per instrument.
    pub wire: Vec<WireLine>,
    /// Predicted 1-sigma of every estimate.
    pub sigma: Vec<EstimateSigma>,
    /// Limits the plan cannot meet, and risks it runs (a repeat tolerance tight for the plan's
    /// uncertainty).
    pub warnings: Vec<String>,
}

fn target_name(t: Target) -> String {
    t.describe()
}

impl PlanReport {
    /// The report of the plan of `cfg`.
    pub fn new(cfg: &BenchConfig) -> Result<Self, SigmaError> {
        let plan = Plan::new(cfg);
        Self::of(cfg, &plan)
    }

    /// The report of `plan` on `cfg`.
    pub fn of(cfg: &BenchConfig, plan: &Plan) -> Result<Self, SigmaError> {
        let mut setups = Vec::new();
        let mut steps: Vec<StepLine> = Vec::new();
        let mut total = Breakdown::default();
        for (p, d) in plan.actions.iter().zip(&plan.durations_s) {
            if steps.last().is_none_or(|s| s.step != p.step) {
                steps.push(StepLine {
                    step: p.step,
                    title: p.step.title(),
                    setups: 0,
                    pointings: 0,
                    sightings: 0,
                    face_pairs: 0,
                    moves: 0,
                    time: Breakdown::default(),
                    total_s: 0.0,
                });
            }
            let s = steps.last_mut().expect("just pushed");
            s.time.add(cfg, p);
            total.add(cfg, p);
            s.total_s += d;
            match &p.action {
                Action::Move { .. } => s.moves += 1,
                Action::SetUp {
                    instrument,
                    station,
                    target,
                } => {
                    s.setups += 1;
                    setups.push(SetUpLine {
                        step: p.step,
                        instrument: instrument.clone(),
                        station: *station,
                        target: target_name(*target),
                    });
                }
                Action::Point { .. } => s.pointings += 1,
                Action::Sight { sets, .. } => {
                    s.sightings += 1;
                    s.face_pairs += sets;
                }
                Action::AdjustIns => {}
            }
        }
        let schedule = plan.schedule(cfg);
        let worst = Plan::with_attempts(cfg, cfg.plan.alignment_attempts).sequential_s();
        let lb = schedule.lower_bound.seconds.max(1e-9);
        let totals = Totals {
            sequential_s: schedule.sequential_s,
            sequential_worst_case_s: worst,
            overlapped_s: schedule.makespan_s,
            lower_bound_s: schedule.lower_bound.seconds,
            lower_bound_set_by: schedule.lower_bound.set_by.clone(),
            sequential_ratio: schedule.sequential_s / lb,
            overlapped_ratio: schedule.makespan_s / lb,
            breakdown: total,
        };
        let wire = cfg
            .theodolites
            .iter()
            .map(|(name, t)| WireLine {
                instrument: name.clone(),
                baud: t.baud,
                exchanges: wire::two_face_exchanges(t),
                seconds: wire::two_face_wire_s(t),
            })
            .collect();
        let sigma = plan.sigma(cfg)?;
        let mut warnings = sigma::warnings(&sigma);
        warnings.extend(sigma::repeat_warning(&sigma, cfg.limits.calib_repeat_as));
        let noise: Vec<String> = cfg
            .theodolites
            .keys()
            .map(|n| format!("{n} {:.2}\"", sigma::reading_sigma_as(cfg, n)))
            .collect();
        let assumptions = vec![
            format!(
                "{} alignment attempt(s): one to measure the case as mounted, one to confirm the adjustment (up to {} if the adjustment is poor: {})",
                plan.alignment_attempts,
                cfg.plan.alignment_attempts,
                hms(worst)
            ),
            format!(
                "operator: set-up {:.0} s, re-level {:.0} s, INS adjustment {:.0} s; motion while reading: {}",
                cfg.bench_time.setup_s,
                cfg.bench_time.relevel_s,
                cfg.bench_time.adjust_ins_s,
                if cfg.bench_time.motion_while_reading {
                    "allowed"
                } else {
                    "not allowed"
                }
            ),
            format!(
                "reading noise of one face reading: {}; re-level residual {:.2}\"",
                noise.join(", "),
                sigma::relevel_residual_as(cfg)
            ),
            "moves: trapezoidal profile of each axis plus its settle dwell, from the park positions, one at a time; CAN traffic not counted".into(),
            format!(
                "the run takes the {} schedule (bench_time.schedule)",
                cfg.bench_time.schedule.as_str()
            ),
        ];
        Ok(PlanReport {
            assumptions,
            alignment_attempts: plan.alignment_attempts,
            setups,
            operator_prompts: super::actions::operator_prompts(cfg, &plan.actions),
            steps,
            totals,
            wire,
            sigma,
            warnings,
        })
    }

    /// The report for a terminal.
    pub fn text(&self) -> String {
        let mut o = String::new();
        let _ = writeln!(o, "Plan");
        for a in &self.assumptions {
            let _ = writeln!(o, "  - {a}");
        }
        let _ = writeln!(
            o,
            "\nSet-ups ({}); the operator is asked {} times in all (set-ups, first pointings at a station, re-levellings, face changes of manual instruments, the INS adjustment):",
            self.setups.len(),
            self.operator_prompts
        );
        for s in &self.setups {
            let _ = writeln!(
                o,
                "  {:<40} {} at {:<3} on {}",
                s.step.title(),
                s.instrument,
                s.station.key(),
                s.target
            );
        }
        let _ = writeln!(
            o,
            "\n{:<40} {:>6} {:>6} {:>6} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9}",
            "Step",
            "setup",
            "point",
            "sight",
            "pairs",
            "moves",
            "motion",
            "operator",
            "measure",
            "total"
        );
        for s in &self.steps {
            let _ = writeln!(
                o,
                "{:<40} {:>6} {:>6} {:>6} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9}",
                s.title,
                s.setups,
                s.pointings,
                s.sightings,
                s.face_pairs,
                s.moves,
                hms(s.time.motion_s),
                hms(s.time.operator_s),
                hms(s.time.measuring_s + s.time.pointing_s + s.time.wire_s),
                hms(s.total_s)
            );
        }
        let t = &self.totals;
        let b = &t.breakdown;
        let _ = writeln!(
            o,
            "\nBench time: sequential {} (motion {}, operator {}, pointing {}, measuring {}, wire {})",
            hms(t.sequential_s),
            hms(b.motion_s),
            hms(b.operator_s),
            hms(b.pointing_s),
            hms(b.measuring_s),
            hms(b.wire_s)
        );
        let _ = writeln!(
            o,
            "            overlapped {} · lower bound {} ({}) · ratios {:.2} and {:.2}",
            hms(t.overlapped_s),
            hms(t.lower_bound_s),
            t.lower_bound_set_by,
            t.sequential_ratio,
            t.overlapped_ratio
        );
        for w in &self.wire {
            let bytes: usize = w.exchanges.iter().map(|e| e.request + e.reply).sum();
            let _ = writeln!(
                o,
                "Wire: {} at {} baud, {} exchanges, {} bytes, {:.1} ms per two-face measurement",
                w.instrument,
                w.baud,
                w.exchanges.len(),
                bytes,
                w.seconds * 1e3
            );
        }
        let _ = writeln!(o, "\nPredicted 1-sigma:");
        for e in &self.sigma {
            let comps: Vec<String> = e
                .components
                .iter()
                .zip(&e.sigma_as)
                .map(|(c, s)| format!("{c} {s:.3}\""))
                .collect();
            let cond = e.cond.map_or(String::new(), |c| format!("  cond {c:.2}"));
            let limit = e.limit_as.map_or(String::new(), |l| {
                format!(
                    "  limit {l:.2}\" {}",
                    if e.meets_limit() { "met" } else { "NOT MET" }
                )
            });
            let _ = writeln!(
                o,
                "  {:<36} {:<4} {}{cond}{limit}",
                e.name,
                e.step,
                comps.join(", ")
            );
        }
        if self.warnings.is_empty() {
            let _ = writeln!(o, "\nEvery configured 1-sigma limit is met.");
        } else {
            let _ = writeln!(o);
            for w in &self.warnings {
                let _ = writeln!(o, "WARNING: {w}");
            }
        }
        o
    }
}

pub use crate::procedure::report::notation::hms;
