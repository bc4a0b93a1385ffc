//! The plan's predictions next to what a run achieved, for the run report
//! ([`crate::procedure::report::PlanFigures`]): bench time per step and the 1-sigma of every
//! estimate component.

use super::report::PlanReport;
use super::sigma::SigmaError;
use crate::config::BenchConfig;
use crate::procedure::evaluate::Evaluation;
use crate::procedure::report::{PlanFigures, PlanSigma, PlanStep, StepDuration};

/// The figures of the plan of `cfg` against the run's evaluation `e` and step times `steps`.
pub fn figures(
    cfg: &BenchConfig,
    e: &Evaluation,
    steps: &[StepDuration],
) -> Result<PlanFigures, SigmaError> {
    let plan = PlanReport::new(cfg)?;
    let time_basis = match &cfg.sim {
        Some(sim) => {
            let speed = if sim.time_scale == 1.0 {
                "at real speed".to_string()
            } else {
                format!(
                    "whose motion and settling ran {}× faster than real time",
                    sim.time_scale
                )
            };
            let who = if sim.paced {
                "its operator and instruments taking the configured times"
            } else {
                "its operator acting and its instruments measuring at once"
            };
            format!(
                "predicted: real hardware; achieved: this run's time on the simulated bench {speed}, {who}"
            )
        }
        None => "predicted and achieved: bench time on this bench".into(),
    };
    let steps = plan
        .steps
        .iter()
        .map(|s| PlanStep {
            step: s.step,
            predicted_s: s.total_s,
            achieved_s: steps.iter().find(|d| d.step == s.step).map(|d| d.seconds),
        })
        .collect();
    let mut sigma = Vec::new();
    for p in &plan.sigma {
        let achieved = achieved_sigma(p.id, e);
        for (k, (component, predicted)) in p.components.iter().zip(&p.sigma_as).enumerate() {
            sigma.push(PlanSigma {
                id: p.id.to_string(),
                name: p.name.to_string(),
                component: component.to_string(),
                predicted_as: *predicted,
                achieved_as: achieved.as_ref().and_then(|a| a.get(k).copied()),
                limit_as: p.limit_as,
            });
        }
    }
    Ok(PlanFigures {
        predicted_sequential_s: plan.totals.sequential_s,
        predicted_overlapped_s: plan.totals.overlapped_s,
        schedule: cfg.bench_time.schedule,
        lower_bound_s: plan.totals.lower_bound_s,
        time_basis,
        steps,
        sigma,
    })
}

/// The run's 1-sigma of the estimate the plan calls `id`, in the plan's component order.
fn achieved_sigma(id: &str, e: &Evaluation) -> Option<Vec<f64>> {
    match id {
        // The plan predicts one attempt; the run's last attempt is the one it kept.
        "ins_alignment" => e.alignment.last().map(|a| {
            // Run order: roll, pitch, heading; plan order: heading, pitch, roll.
            vec![a.sigma_as[2], a.sigma_as[1], a.sigma_as[0]]
        }),
        "offsets" => e
            .offsets
            .as_ref()
            .map(|o| vec![o.dh_sigma_as, o.rho_x_sigma_as, o.rho_y_sigma_as]),
        "eps_beta" => e.ins_shaft.as_ref().map(|s| s.tilt.sigma_as.to_vec()),
        "eps_gamma" => e.star_shaft.as_ref().map(|s| s.tilt.sigma_as.to_vec()),
        "eps_theta_8a" => e.pitch_shaft.as_ref().map(|s| s.tilt.sigma_as.to_vec()),
        "eps_theta_8b" => e.pitch_reversal.as_ref().map(|s| s.tilt.sigma_as.to_vec()),
        "eps_theta" => e.eps_theta.as_ref().map(|t| t.sigma_as.to_vec()),
        _ => None,
    }
}
