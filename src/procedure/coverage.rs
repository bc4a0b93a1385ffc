//! How much of each planned sweep was measured, and the rule that a requirement resting on an
//! incomplete sweep cannot pass: it is not measured as planned, so its outcome is that of the run
//! that stopped (ERROR or ABORTED), with the positions measured of those planned in its detail.

use serde::Serialize;

use super::acquire::{held_out_azimuths_deg, held_out_pitches_deg};
use super::measure::{Measurement, Role, Step};
use super::requirements::{Requirement, Verdict};
use crate::config::BenchConfig;

/// The positions of one sweep step, planned and measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct SweepCoverage {
    /// The step.
    pub step: Step,
    /// Sweep positions planned (forward and back).
    pub planned: usize,
    /// Sweep positions measured.
    pub measured: usize,
    /// Held-out positions planned (V3).
    pub held_out_planned: usize,
    /// Held-out positions measured.
    pub held_out_measured: usize,
}

impl SweepCoverage {
    /// Every planned position measured.
    pub fn complete(&self) -> bool {
        self.measured >= self.planned && self.held_out_measured >= self.held_out_planned
    }

    /// "step 6: 20 of 48 positions, 0 of 8 held-out".
    pub fn describe(&self) -> String {
        format!(
            "step {}: {} of {} positions, {} of {} held-out",
            step_number(self.step),
            self.measured,
            self.planned,
            self.held_out_measured,
            self.held_out_planned
        )
    }
}

/// The step's number in bench-layout.md §3 ("6", "8a").
pub fn step_number(step: Step) -> &'static str {
    match step {
        Step::Alignment => "1-3",
        Step::DeltaH => "4",
        Step::LevelOffsets => "5",
        Step::InsShaft => "6",
        Step::StarShaft => "7",
        Step::PitchShaft => "8a",
        Step::PitchReversal => "8b",
        Step::ReturnToZero => "9 V1",
        Step::Repeat => "9 V2",
        Step::AdHoc => "ad hoc",
    }
}

/// The sweep steps of the plan.
pub fn planned_sweeps(cfg: &BenchConfig) -> Vec<Step> {
    let mut v = vec![Step::InsShaft, Step::StarShaft, Step::PitchShaft];
    if cfg.plan.pitch_reversal {
        v.push(Step::PitchReversal);
    }
    v
}

/// The coverage of every planned sweep.
pub fn of_run(cfg: &BenchConfig, ms: &[Measurement]) -> Vec<SweepCoverage> {
    planned_sweeps(cfg)
        .into_iter()
        .map(|step| {
            let (planned, held_out_planned) = match step {
                Step::InsShaft | Step::StarShaft => (
                    cfg.plan.azimuth_stations_deg().len(),
                    held_out_azimuths_deg().len(),
                ),
                _ => (
                    cfg.plan.pitch_stations_deg().len(),
                    held_out_pitches_deg().len(),
                ),
            };
            let count =
                |f: fn(&Role) -> bool| ms.iter().filter(|m| m.step == step && f(&m.role)).count();
            SweepCoverage {
                step,
                planned,
                measured: count(|r| matches!(r, Role::Sweep(_))),
                held_out_planned,
                held_out_measured: count(|r| matches!(r, Role::HeldOut(_))),
            }
        })
        .collect()
}

/// The sweeps a requirement (by its id) rests on.
pub fn sweeps_of(id: &str, cfg: &BenchConfig) -> Vec<Step> {
    let pitch = || {
        let mut v = vec![Step::PitchShaft];
        if cfg.plan.pitch_reversal {
            v.push(Step::PitchReversal);
        }
        v
    };
    match id {
        "ins_shaft_tilt" => vec![Step::InsShaft],
        "star_azimuth_shaft_tilt" => vec![Step::StarShaft],
        "pitch_shaft_tilt" | "pitch_reversal_agreement" => pitch(),
        "tilt_uncertainty"
        | "sweep_fit_rms"
        | "held_out_residuals"
        | "predicted_heading_to_ins"
        | "predicted_level_to_star" => planned_sweeps(cfg),
        _ => Vec::new(),
    }
}

/// The rule: a requirement computed from an incomplete sweep does not pass. A PASS becomes the
/// outcome of the stopped run (ERROR when the run did not stop), and every such requirement
/// names the positions measured of those planned.
pub fn guard(
    cfg: &BenchConfig,
    ms: &[Measurement],
    stopped: Option<Verdict>,
    requirements: &mut [Requirement],
) {
    let cov = of_run(cfg, ms);
    for r in requirements.iter_mut().filter(|r| r.measured.is_some()) {
        let short: Vec<String> = sweeps_of(&r.id, cfg)
            .iter()
            .filter_map(|s| cov.iter().find(|c| c.step == *s))
            .filter(|c| !c.complete())
            .map(SweepCoverage::describe)
            .collect();
        if short.is_empty() {
            continue;
        }
        if r.outcome == Verdict::Pass {
            r.outcome = stopped.unwrap_or(Verdict::Error);
        }
        r.detail = format!(
            "{}; computed from an incomplete sweep ({}), so it cannot pass",
            r.detail,
            short.join("; ")
        );
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::procedure::bench::{StationId, Target};
    use crate::procedure::requirements::Comparison;

    fn m(step: Step, role: Role) -> Measurement {
        Measurement {
            step,
            role,
            station: StationId::S6,
            instrument: "T1".into(),
            target: Target::PTop,
            shafts_deg: [0.0; 3],
            index: 0,
            attempt: 1,
            pairs: Vec::new(),
        }
    }

    pub(crate) fn default_config() -> BenchConfig {
        BenchConfig::from_toml(
            include_str!("../../bench-configs/default.toml"),
            "default.toml",
        )
        .expect("the default configuration")
    }

    #[test]
    fn a_requirement_from_an_incomplete_sweep_cannot_pass() {
        let cfg = default_config();
        let n = cfg.plan.azimuth_stations_deg().len();
        let ms: Vec<Measurement> = (0..n as u32 / 2)
            .map(|k| m(Step::InsShaft, Role::Sweep(k)))
            .collect();
        let cov = of_run(&cfg, &ms);
        assert_eq!(cov[0].measured, n / 2);
        assert!(!cov[0].complete());
        let mut reqs = vec![
            Requirement::measured(
                "ins_shaft_tilt",
                "t",
                "6",
                1.0,
                None,
                Comparison::AtMost,
                30.0,
                "arcsec",
            ),
            Requirement::measured(
                "ins_heading_alignment",
                "a",
                "1-3",
                1.0,
                None,
                Comparison::AbsAtMost,
                20.0,
                "arcsec",
            ),
        ];
        guard(&cfg, &ms, Some(Verdict::Aborted), &mut reqs);
        assert_eq!(reqs[0].outcome, Verdict::Aborted);
        assert!(
            reqs[0]
                .detail
                .contains(&format!("step 6: {} of {n} positions", n / 2)),
            "{}",
            reqs[0].detail
        );
        assert_eq!(reqs[1].outcome, Verdict::Pass, "not a sweep requirement");
        guard(&cfg, &ms, None, &mut reqs[..1]);
        assert_ne!(reqs[0].outcome, Verdict::Pass);
    }
}
