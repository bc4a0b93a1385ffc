//! The predicted 1-sigma of every estimate before anything moves: the sweeps' design matrices
//! (the circle fits the evaluation runs, `calibration::fit_azimuth_tilt` with the drift term)
//! give the covariance per unit of reading noise and the condition of each fit; the offsets and
//! the alignment follow the evaluation's propagation (`procedure::evaluate`) of the pooled set
//! scatter. The reading noise is the configured noise of each instrument.

use serde::Serialize;

use super::actions::{Action, Planned};
use crate::calibration::{AzimuthFitOptions, FitError, fit_azimuth_tilt};
use crate::config::{Backend, BenchConfig};
use crate::procedure::bench::StationId;
use crate::procedure::measure::{Role, Step};

/// The residual standing-axis tilt a re-levelling leaves on a real bench (a 1″-class
/// instrument's compensator), arcsec; the simulated bench uses `sim.instrument.residual_tilt_as`.
pub const RELEVEL_RESIDUAL_AS: f64 = 0.3;

/// The face-reading noise of a 1″-class instrument, arcsec (1″ for a direction in two faces).
pub const READING_SIGMA_AS: f64 = 1.4;

/// 1-sigma of one face reading of `instrument`, arcsec.
pub fn reading_sigma_as(cfg: &BenchConfig, instrument: &str) -> f64 {
    let sim = (cfg.backend == Backend::Sim)
        .then(|| cfg.sim.as_ref().map(|s| s.noise_as))
        .flatten();
    cfg.theodolites
        .get(instrument)
        .and_then(|t| t.reading_sigma_as)
        .or(sim)
        .unwrap_or(READING_SIGMA_AS)
}

/// The standing-axis tilt left after a re-levelling, arcsec.
pub fn relevel_residual_as(cfg: &BenchConfig) -> f64 {
    match (&cfg.sim, cfg.backend) {
        (Some(s), Backend::Sim) => s.instrument.residual_tilt_as,
        _ => RELEVEL_RESIDUAL_AS,
    }
}

/// The predicted uncertainty of one estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimateSigma {
    /// Identifier (`eps_beta`, `dh_z`, …).
    pub id: &'static str,
    /// What it is.
    pub name: &'static str,
    /// Procedure step(s).
    pub step: &'static str,
    /// The components' names.
    pub components: Vec<&'static str>,
    /// Predicted 1-sigma per component, arcsec.
    pub sigma_as: Vec<f64>,
    /// Condition number of the fit's design, where the estimate comes from a fit.
    pub cond: Option<f64>,
    /// The configured 1-sigma limit, arcsec.
    pub limit_as: Option<f64>,
}

impl EstimateSigma {
    /// The largest component.
    pub fn worst_as(&self) -> f64 {
        self.sigma_as.iter().copied().fold(0.0, f64::max)
    }

    /// Whether the limit (if any) is met.
    pub fn meets_limit(&self) -> bool {
        self.limit_as.is_none_or(|l| self.worst_as() <= l)
    }
}

/// Why the uncertainty of a plan cannot be predicted.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SigmaError {
    /// A sweep's design does not determine its parameters.
    #[error("step {step}: {source}")]
    Fit {
        /// The step.
        step: &'static str,
        /// Why.
        source: FitError,
    },
}

/// A sweep of the plan: shaft angles (radians) and the instrument reading it.
fn sweep(actions: &[Planned], step: Step, shaft: usize) -> (Vec<f64>, Option<String>) {
    let mut angles = Vec::new();
    let mut who = None;
    for p in actions.iter().filter(|p| p.step == step) {
        if let Action::Sight {
            role: Role::Sweep(_),
            shafts_deg,
            instrument,
            ..
        } = &p.action
        {
            angles.push(shafts_deg[shaft].to_radians());
            who = Some(instrument.clone());
        }
    }
    (angles, who)
}

/// `(σ per unit noise of r_x, r_y, cond)` of the circle fit with drift over `angles`.
fn circle_design(angles: &[f64], step: Step) -> Result<([f64; 2], f64), SigmaError> {
    let zeros = vec![[0.0; 2]; angles.len()];
    let times: Vec<f64> = (0..angles.len()).map(|k| k as f64).collect();
    let opts = AzimuthFitOptions {
        n_harmonics: 1,
        retrograde: false,
        drift: true,
    };
    let fit =
        fit_azimuth_tilt(angles, &zeros, Some(&times), opts).map_err(|source| SigmaError::Fit {
            step: step.title(),
            source,
        })?;
    Ok((
        [fit.cov_unit[(2, 2)].sqrt(), fit.cov_unit[(3, 3)].sqrt()],
        fit.cond,
    ))
}

/// Pooled variances `(Hz̄, Z̄)` of one set, arcsec², over the sightings of `steps`, weighted by
/// their degrees of freedom as the evaluation pools them (every sighting counts once when the
/// plan takes single sets).
fn pooled_set_variance(cfg: &BenchConfig, actions: &[Planned], steps: &[Step]) -> (f64, f64) {
    let w2 = relevel_residual_as(cfg).powi(2);
    let (mut hz, mut z, mut dof) = (0.0, 0.0, 0.0);
    for p in actions.iter().filter(|p| steps.contains(&p.step)) {
        if let Action::Sight {
            instrument, sets, ..
        } = &p.action
        {
            let d = f64::from(sets.saturating_sub(1).max(1));
            let s2 = reading_sigma_as(cfg, instrument).powi(2) / 2.0;
            hz += d * s2;
            z += d * (s2 + w2);
            dof += d;
        }
    }
    if dof > 0.0 {
        (hz / dof, z / dof)
    } else {
        (0.0, 0.0)
    }
}

fn instrument_at(cfg: &BenchConfig, s: StationId) -> &str {
    cfg.stations.get(s.key()).map_or("", String::as_str)
}

/// The predicted 1-sigma of every estimate of the plan.
pub fn predict(cfg: &BenchConfig, actions: &[Planned]) -> Result<Vec<EstimateSigma>, SigmaError> {
    let tilt_limit = Some(cfg.limits.tilt_sigma_max_as);
    let mut out = Vec::new();
    let sets = f64::from(cfg.plan.sets.max(1));

    // Steps 1–3, per attempt: ψ = Hz̄_P − Hz̄_F at S1, θ and φ from the C2 elevations at S3, S4.
    let set_var = |s: StationId| {
        let s2 = reading_sigma_as(cfg, instrument_at(cfg, s)).powi(2) / 2.0;
        (s2, s2 + relevel_residual_as(cfg).powi(2))
    };
    let (hz_s1, _) = set_var(StationId::S1);
    let (_, z_s3) = set_var(StationId::S3);
    let (_, z_s4) = set_var(StationId::S4);
    out.push(EstimateSigma {
        id: "ins_alignment",
        name: "INS alignment (one attempt)",
        step: "1-3",
        components: vec!["heading", "pitch", "roll"],
        sigma_as: vec![
            (2.0 * hz_s1 / sets).sqrt(),
            (z_s3 / sets).sqrt(),
            (z_s4 / sets).sqrt(),
        ],
        cond: None,
        limit_as: cfg.sigma_limits.alignment_as,
    });

    // Steps 4–5: ΔH_(1) from four Hz̄ means, ρx and ρy from two elevations each.
    let (s_hz2, s_z2) = pooled_set_variance(
        cfg,
        actions,
        &[Step::DeltaH, Step::LevelOffsets, Step::Repeat],
    );
    out.push(EstimateSigma {
        id: "offsets",
        name: "gimbal-base offsets",
        step: "4-5",
        components: vec!["dh_z", "rho_x", "rho_y"],
        sigma_as: vec![
            2.0 * (s_hz2 / sets).sqrt(),
            (2.0 * s_z2 / sets).sqrt(),
            (2.0 * s_z2 / sets).sqrt(),
        ],
        cond: None,
        limit_as: cfg.sigma_limits.offset_as,
    });

    // Steps 6–8: one face pair per position, both reading components σ/√2.
    let sweep_sigma = |step: Step, shaft: usize| -> Result<Option<([f64; 2], f64)>, SigmaError> {
        let (angles, who) = sweep(actions, step, shaft);
        let Some(who) = who else { return Ok(None) };
        let (unit, cond) = circle_design(&angles, step)?;
        let s = reading_sigma_as(cfg, &who) / 2f64.sqrt();
        Ok(Some(([s * unit[0], s * unit[1]], cond)))
    };
    for (id, name, step, s, shaft) in [
        (
            "eps_beta",
            "INS azimuth-shaft tilt t_beta",
            "6",
            Step::InsShaft,
            0,
        ),
        (
            "eps_gamma",
            "star azimuth-shaft tilt t_gamma",
            "7",
            Step::StarShaft,
            1,
        ),
    ] {
        if let Some((sig, cond)) = sweep_sigma(s, shaft)? {
            out.push(EstimateSigma {
                id,
                name,
                step,
                components: vec!["x", "y"],
                sigma_as: sig.to_vec(),
                cond: Some(cond),
                limit_as: tilt_limit,
            });
        }
    }
    // The pitch tilt (κ, i) = (σ − r_y, −r_x): the components swap; 8a and 8b combine by weight.
    let a = sweep_sigma(Step::PitchShaft, 2)?;
    let b = sweep_sigma(Step::PitchReversal, 2)?;
    for (id, name, step, r) in [
        ("eps_theta_8a", "pitch-shaft tilt, step 8a alone", "8a", a),
        ("eps_theta_8b", "pitch-shaft tilt, step 8b alone", "8b", b),
    ] {
        if let Some((sig, cond)) = r {
            out.push(EstimateSigma {
                id,
                name,
                step,
                components: vec!["kappa", "i"],
                sigma_as: vec![sig[1], sig[0]],
                cond: Some(cond),
                limit_as: None,
            });
        }
    }
    let combined = match (a, b) {
        (Some((x, ca)), Some((y, cb))) => Some((
            [0, 1].map(|k| (1.0 / (1.0 / x[k].powi(2) + 1.0 / y[k].powi(2))).sqrt()),
            ca.max(cb),
        )),
        (Some(x), None) => Some(x),
        _ => None,
    };
    if let Some((sig, cond)) = combined {
        out.push(EstimateSigma {
            id: "eps_theta",
            name: "pitch-shaft tilt (kappa, i)",
            step: "8",
            components: vec!["kappa", "i"],
            sigma_as: vec![sig[1], sig[0]],
            cond: Some(cond),
            limit_as: tilt_limit,
        });
    }
    Ok(out)
}

/// The chance that the V2 repeat of a unit within specification (offsets that do not change)
/// exceeds the repeat tolerance `tolerance_as` in one of its three components: each change is
/// the difference of two independent reductions of the plan, 1-sigma `√2 σ`, and is decided by
/// simple acceptance against the tolerance.
pub fn repeat_false_rejection(estimates: &[EstimateSigma], tolerance_as: f64) -> Option<f64> {
    use statrs::function::erf::erfc;
    let offsets = estimates.iter().find(|e| e.id == "offsets")?;
    let within: f64 = offsets
        .sigma_as
        .iter()
        .map(|s| {
            1.0 - erfc(tolerance_as / (std::f64::consts::SQRT_2 * s) / std::f64::consts::SQRT_2)
        })
        .product();
    Some(1.0 - within)
}

/// Above this predicted false-rejection rate of the repeat (V2) the plan warns.
pub const REPEAT_FALSE_REJECTION_WARN: f64 = 1e-3;

/// A warning when the repeat tolerance is tight for the plan's uncertainty of the offsets.
pub fn repeat_warning(estimates: &[EstimateSigma], tolerance_as: f64) -> Option<String> {
    let p = repeat_false_rejection(estimates, tolerance_as)?;
    let offsets = estimates.iter().find(|e| e.id == "offsets")?;
    (p > REPEAT_FALSE_REJECTION_WARN).then(|| {
        format!(
            "repeat of the offsets (step 9 V2): the change between the two reductions has a \
             predicted 1-sigma of up to {:.2}\", so a unit within specification exceeds \
             limits.calib_repeat_as = {tolerance_as}\" in {:.2} % of runs: take more plan.sets \
             or widen limits.calib_repeat_as",
            std::f64::consts::SQRT_2 * offsets.worst_as(),
            100.0 * p
        )
    })
}

/// A warning for every estimate whose predicted 1-sigma exceeds its configured limit.
pub fn warnings(estimates: &[EstimateSigma]) -> Vec<String> {
    estimates
        .iter()
        .filter(|e| !e.meets_limit())
        .map(|e| {
            let hint = match e.id {
                "eps_beta" | "eps_gamma" => "use a smaller plan.azimuth_step_deg",
                "eps_theta" => "use a smaller plan.pitch_step_deg or keep plan.pitch_reversal",
                _ => "take more plan.sets",
            };
            format!(
                "{} (step {}): predicted 1-sigma {:.3}\" exceeds the limit {:.3}\": {hint}",
                e.name,
                e.step,
                e.worst_as(),
                e.limit_as.unwrap_or(f64::NAN)
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::report::PlanReport;

    fn plan(sets: u32) -> PlanReport {
        let mut cfg = BenchConfig::default_bench();
        cfg.plan.sets = sets;
        PlanReport::new(&cfg).unwrap()
    }

    #[test]
    fn a_repeat_tolerance_tight_for_one_set_is_a_warning_with_its_rate() {
        // Two sets: the change's σ is about 0.66″ against 3″, far beyond 4σ: no warning.
        let two = plan(2);
        let p2 = repeat_false_rejection(&two.sigma, 3.0).unwrap();
        assert!(p2 < 1e-4, "{p2}");
        assert!(two.warnings.iter().all(|w| !w.contains("V2")));
        // One set: σ about 0.93″; the direct simulation's 1000 seeds fail the tolerance in
        // 5 (docs/method/uncertainty.md §7), the prediction is about 0.4 %.
        let one = plan(1);
        let p1 = repeat_false_rejection(&one.sigma, 3.0).unwrap();
        assert!((0.002..0.008).contains(&p1), "{p1}");
        let w = one
            .warnings
            .iter()
            .find(|w| w.contains("V2"))
            .expect("a warning");
        assert!(
            w.contains("calib_repeat_as = 3\"") && w.contains(" % of runs"),
            "{w}"
        );
        // A known normal tail: σ = 1 per component, tolerance √2·3 ⇒ z = 3 per component.
        let unit = [EstimateSigma {
            id: "offsets",
            name: "gimbal-base offsets",
            step: "4-5",
            components: vec!["dh_z", "rho_x", "rho_y"],
            sigma_as: vec![1.0; 3],
            cond: None,
            limit_as: None,
        }];
        let p = repeat_false_rejection(&unit, 3.0 * std::f64::consts::SQRT_2).unwrap();
        let one_tail: f64 = 0.002_699_796;
        assert!((p - (1.0 - (1.0 - one_tail).powi(3))).abs() < 1e-8, "{p}");
    }
}
