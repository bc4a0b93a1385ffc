//! Evaluation: from the measurements of a run (live or read back from its log) to the estimates,
//! their uncertainties, the verification and the requirements. A pure function of the
//! measurements and the configuration, so that `shaftcal analyze` reproduces a run exactly.

use serde::Serialize;
use shaftcal_sim::model::chain::ParamsArcsec;
use shaftcal_sim::model::rot::{as_to_rad, rad_to_as, wrap_pi};

use super::estimate::{CircleFit, Estimate2, azimuth_tilt, circle_fit, pitch_tilt};
use super::measure::{Measurement, Measurements, Role, Step};
use super::reduce::{self, Offsets, Reduced};
use super::requirements::{Comparison, Outcome, Requirement, verdict};
use crate::budget::monte_carlo::{self, MonteCarlo};
use crate::budget::{BudgetConfig, MonteCarloConfig, SigmaArcsec};
use crate::config::BenchConfig;

/// One alignment attempt, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AlignmentAttempt {
    /// Attempt number, from 1.
    pub attempt: u32,
    /// Roll φ_I.
    pub roll_as: f64,
    /// Pitch θ_I.
    pub pitch_as: f64,
    /// Heading ψ_I.
    pub heading_as: f64,
}

/// Offsets of eq. 16 in the units of the configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OffsetsOut {
    /// ΔH_(1) of eq. 1, arcsec.
    pub dh1_as: f64,
    /// ΔH_z = −ΔH_(1), degrees.
    pub dh_z_deg: f64,
    /// ρx, arcsec.
    pub rho_x_as: f64,
    /// ρy, arcsec.
    pub rho_y_as: f64,
    /// 1-sigma of ΔH_z, arcsec.
    pub dh_sigma_as: f64,
    /// 1-sigma of ρx, arcsec.
    pub rho_x_sigma_as: f64,
    /// 1-sigma of ρy, arcsec.
    pub rho_y_sigma_as: f64,
}

/// A sweep's fit and the estimate it gives.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShaftResult {
    /// The fit.
    pub fit: CircleFit,
    /// The tilt estimate, arcsec: `(t1, t2)` for azimuth shafts, `(κ, i)` for the pitch shaft.
    pub tilt: Estimate2,
    /// Sweep angles, degrees (for plots).
    pub angles_deg: Vec<f64>,
    /// Readings, arcsec (for plots).
    pub readings_as: Vec<[f64; 2]>,
    /// Liquid-horizon tie (azimuth shafts): `t_tie`, arcsec.
    pub tie_as: Option<[f64; 2]>,
    /// Held-out residuals normalised by their predicted sigma (V3).
    pub held_out_norm: Vec<f64>,
}

/// Everything the evaluation produces.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Alignment attempts.
    pub alignment: Vec<AlignmentAttempt>,
    /// Offsets from steps 4–5.
    pub offsets: Option<OffsetsOut>,
    /// Offsets from the repeat (V2).
    pub offsets_repeat: Option<OffsetsOut>,
    /// Step 6.
    pub ins_shaft: Option<ShaftResult>,
    /// Step 7.
    pub star_shaft: Option<ShaftResult>,
    /// Step 8a.
    pub pitch_shaft: Option<ShaftResult>,
    /// Step 8b.
    pub pitch_reversal: Option<ShaftResult>,
    /// The pitch tilt combined from 8a and 8b.
    pub eps_theta: Option<Estimate2>,
    /// V1: the largest change of a normal's elevation at zero, arcsec.
    pub return_to_zero_as: Option<f64>,
    /// V4: predicted transfer errors after compensation.
    pub prediction: Option<Prediction>,
    /// Estimation problems (a fit that could not be computed), in words.
    pub problems: Vec<String>,
    /// The requirements.
    pub requirements: Vec<Requirement>,
    /// The verdict.
    pub verdict: Outcome,
    /// The outlier rule used (robust sigmas).
    pub outlier_sigmas: f64,
}

/// V4: the predicted transfer errors over the paper's sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// The residual parameters' 1-sigma used.
    pub sigma: SigmaArcsec,
    /// Monte Carlo of the compensated unit.
    pub compensated: MonteCarlo,
    /// The budget of the unit as estimated, uncompensated.
    pub uncompensated: crate::budget::Budget,
}

fn offsets_from(
    ms: &[Measurement],
    step_dh: Step,
    step_lev: Step,
    sigma_xy: f64,
) -> Option<(Offsets, f64)> {
    let r = |s: Step, role: Role| ms.find(s, role).map(Measurement::reduced);
    let dh1 = reduce::delta_h(
        &r(step_dh, Role::S1OnP)?,
        &r(step_dh, Role::S1OnS2)?,
        &r(step_dh, Role::S2OnC1)?,
        &r(step_dh, Role::S2OnS1)?,
    );
    let e = |role| r(step_lev, role).map(|x: Reduced| x.normal_elevation());
    let o = reduce::offsets(
        dh1,
        e(Role::ElevC2x)?,
        e(Role::ElevC2y)?,
        e(Role::ElevC1x)?,
        e(Role::ElevC1y)?,
        sigma_xy,
    );
    Some((o, dh1))
}

/// The scatter of single sets about their sighting's mean, pooled over the sightings of a step
/// that took two or more sets (re-levelled between sets, so the standing-axis tilt is in it):
/// `(σ of one set's Hz̄, σ of one set's Z̄)`, radians.
fn pooled_set_sigma(ms: &[Measurement], steps: &[Step]) -> Option<(f64, f64)> {
    let (mut shz, mut sz, mut dof) = (0.0, 0.0, 0usize);
    for m in ms
        .iter()
        .filter(|m| steps.contains(&m.step) && m.pairs.len() > 1)
    {
        let mean = m.reduced();
        for p in &m.pairs {
            let r = p.reduce();
            shz += wrap_pi(r.hz - mean.hz).powi(2);
            sz += (r.zenith - mean.zenith).powi(2);
        }
        dof += m.pairs.len() - 1;
    }
    (dof > 0).then(|| ((shz / dof as f64).sqrt(), (sz / dof as f64).sqrt()))
}

fn out(o: Offsets, dh1: f64, sets_sigma: Option<(f64, f64)>, sets: u32) -> OffsetsOut {
    // ΔH_(1) combines four Hz̄ means, ρx and ρy two elevations each with unit gain (step 5's
    // first-order forms); each mean is over `sets` sets.
    let (s_hz, s_z) = sets_sigma.unwrap_or((0.0, 0.0));
    let n = f64::from(sets.max(1)).sqrt();
    OffsetsOut {
        dh1_as: rad_to_as(dh1),
        dh_z_deg: o.dh_z.to_degrees(),
        rho_x_as: rad_to_as(o.rho_x),
        rho_y_as: rad_to_as(o.rho_y),
        dh_sigma_as: rad_to_as(2.0 * s_hz / n),
        rho_x_sigma_as: rad_to_as(2f64.sqrt() * s_z / n),
        rho_y_sigma_as: rad_to_as(2f64.sqrt() * s_z / n),
    }
}

/// The sweep of a step: angles (radians, from the shaft actually moved), readings (radians)
/// and the held-out positions.
struct Sweep {
    angles: Vec<f64>,
    readings: Vec<[f64; 2]>,
    held_angles: Vec<f64>,
    held_index: Vec<f64>,
    held_readings: Vec<[f64; 2]>,
    lh: Vec<[f64; 2]>,
}

fn sweep_of(ms: &[Measurement], step: Step, shaft: usize) -> Option<Sweep> {
    let sweep: Vec<&Measurement> = ms
        .of_step(step)
        .into_iter()
        .filter(|m| matches!(m.role, Role::Sweep(_)))
        .collect();
    let first = sweep.first()?.reduced();
    let map = |m: &Measurement| -> [f64; 2] {
        let r = m.reduced();
        match step {
            Step::InsShaft | Step::StarShaft => reduce::pentaprism_u(&r, first.hz, 0.0),
            _ => reduce::end_face_p(&r, first.hz),
        }
    };
    let held: Vec<&Measurement> = ms
        .of_step(step)
        .into_iter()
        .filter(|m| matches!(m.role, Role::HeldOut(_)))
        .collect();
    let lh: Vec<[f64; 2]> = ms
        .of_step(step)
        .into_iter()
        .filter(|m| matches!(m.role, Role::LiquidHorizon(_)))
        .map(map)
        .collect();
    Some(Sweep {
        angles: sweep
            .iter()
            .map(|m| m.shafts_deg[shaft].to_radians())
            .collect(),
        readings: sweep.iter().map(|m| map(m)).collect(),
        held_angles: held
            .iter()
            .map(|m| m.shafts_deg[shaft].to_radians())
            .collect(),
        held_index: held.iter().map(|m| f64::from(m.index)).collect(),
        held_readings: held.iter().map(|m| map(m)).collect(),
        lh,
    })
}

fn held_out_norm(fit: &CircleFit, s: &Sweep) -> Vec<f64> {
    s.held_angles
        .iter()
        .zip(&s.held_index)
        .zip(&s.held_readings)
        .map(|((&a, &t), u)| {
            let (pred, sigma) = fit.predict(a, t);
            (0..2)
                .map(|k| ((rad_to_as(u[k]) - pred[k]) / sigma[k]).abs())
                .fold(0f64, f64::max)
        })
        .collect()
}

/// Evaluate the measurements of a run. `stopped` is the outcome of a run that ended early
/// (error or abort); the requirements it did not reach are marked so.
pub fn evaluate(cfg: &BenchConfig, ms: &[Measurement], stopped: Option<Outcome>) -> Evaluation {
    let mut problems = Vec::new();
    let sigma_xy = cfg.fixtures.c1_squareness_as;

    // Steps 1–3.
    let mut alignment = Vec::new();
    for attempt in 1.. {
        let r = |role| ms.find(Step::Alignment, role).map(Measurement::reduced);
        let (Some(f), Some(p), Some(x), Some(y)) = (
            r(Role::AlignF(attempt)),
            r(Role::AlignP(attempt)),
            r(Role::AlignC2x(attempt)),
            r(Role::AlignC2y(attempt)),
        ) else {
            break;
        };
        let a_f = -cfg.fixtures.s1_centring_mm * 1e-3 / cfg.fixtures.target_f_distance_m;
        let heading = reduce::ins_heading(&p, &f, a_f);
        let (pitch, roll) = reduce::ins_level(&x, &y);
        alignment.push(AlignmentAttempt {
            attempt,
            roll_as: rad_to_as(roll),
            pitch_as: rad_to_as(pitch),
            heading_as: rad_to_as(heading),
        });
    }
    let psi_i = alignment.last().map_or(0.0, |a| as_to_rad(a.heading_as));

    // Steps 4–5 and V2.
    let off = offsets_from(ms, Step::DeltaH, Step::LevelOffsets, as_to_rad(sigma_xy));
    let off_rep = offsets_from(ms, Step::Repeat, Step::Repeat, as_to_rad(sigma_xy));
    let sets_sigma = pooled_set_sigma(ms, &[Step::DeltaH, Step::LevelOffsets, Step::Repeat]);
    let offsets = off.map(|(o, d)| out(o, d, sets_sigma, cfg.plan.sets));
    let offsets_repeat = off_rep.map(|(o, d)| out(o, d, sets_sigma, cfg.plan.sets));
    let dh_z = off.map_or(0.0, |(o, _)| o.dh_z);
    // C2 and C1 axis elevations ℓ (for the liquid-horizon ties).
    let elev = |role| {
        ms.find(Step::LevelOffsets, role)
            .map(|m| m.reduced().normal_elevation())
    };
    let ell_i = [
        elev(Role::ElevC2x).unwrap_or(0.0),
        elev(Role::ElevC2y).unwrap_or(0.0),
    ];
    let ell_g = [
        elev(Role::ElevC1x).unwrap_or(0.0),
        elev(Role::ElevC1y).unwrap_or(0.0),
    ];

    let mut fit_step = |step: Step, shaft: usize| -> Option<(CircleFit, Sweep)> {
        let s = sweep_of(ms, step, shaft)?;
        match circle_fit(&s.angles, &s.readings, cfg.plan.outlier_sigmas) {
            Ok(f) => Some((f, s)),
            Err(e) => {
                problems.push(format!("{}: {e}", step.title()));
                None
            }
        }
    };

    let azimuth_result = |fit: CircleFit, s: Sweep, psi: f64, mu: [f64; 2], ell: [f64; 2]| {
        let tilt = azimuth_tilt(&fit, psi, mu);
        let tie_as = (s.lh.len() == 2).then(|| {
            let lh = [
                0.5 * rad_to_as(s.lh[0][0] + s.lh[1][0]),
                0.5 * rad_to_as(s.lh[0][1] + s.lh[1][1]),
            ];
            let d = reduce::r2(-psi, [fit.center_as[0] - lh[0], fit.center_as[1] - lh[1]]);
            [d[0] - rad_to_as(ell[0]), d[1] - rad_to_as(ell[1])]
        });
        ShaftResult {
            held_out_norm: held_out_norm(&fit, &s),
            angles_deg: s.angles.iter().map(|a| a.to_degrees()).collect(),
            readings_as: s.readings.iter().map(|u| u.map(rad_to_as)).collect(),
            fit,
            tilt,
            tie_as,
        }
    };
    let ins_shaft =
        fit_step(Step::InsShaft, 0).map(|(f, s)| azimuth_result(f, s, psi_i, [0.0, 0.0], ell_i));
    let star_shaft = fit_step(Step::StarShaft, 1)
        .map(|(f, s)| azimuth_result(f, s, psi_i + dh_z, cfg.fixtures.mirror_m_as, ell_g));
    let pitch_result = |fit: CircleFit, s: Sweep| ShaftResult {
        held_out_norm: held_out_norm(&fit, &s),
        tilt: pitch_tilt(&fit, sigma_xy),
        angles_deg: s.angles.iter().map(|a| a.to_degrees()).collect(),
        readings_as: s.readings.iter().map(|u| u.map(rad_to_as)).collect(),
        fit,
        tie_as: None,
    };
    let pitch_shaft = fit_step(Step::PitchShaft, 2).map(|(f, s)| pitch_result(f, s));
    let pitch_reversal = fit_step(Step::PitchReversal, 2).map(|(f, s)| pitch_result(f, s));
    let eps_theta = match (&pitch_shaft, &pitch_reversal) {
        (Some(a), Some(b)) => Some(weighted_mean(&a.tilt, &b.tilt)),
        (Some(a), None) => Some(a.tilt),
        _ => None,
    };

    // V1.
    let return_to_zero_as = {
        let pairs = [
            (Step::DeltaH, Role::S1OnP, Role::S1OnP),
            (Step::LevelOffsets, Role::ElevC1x, Role::ElevC1x),
            (Step::LevelOffsets, Role::ElevC1y, Role::ElevC1y),
        ];
        let mut worst: Option<f64> = None;
        for (s, a, b) in pairs {
            if let (Some(m0), Some(m1)) = (ms.find(s, a), ms.find(Step::ReturnToZero, b)) {
                let d = rad_to_as(wrap_pi(m1.reduced().zenith - m0.reduced().zenith)).abs();
                worst = Some(worst.map_or(d, |w: f64| w.max(d)));
            }
        }
        worst
    };

    let prediction = match (&ins_shaft, &star_shaft, &eps_theta, &offsets) {
        (Some(b), Some(g), Some(t), Some(o)) => Some(predict(b, g, t, o, offsets_repeat.as_ref())),
        _ => None,
    };

    let mut requirements = requirements(
        cfg,
        stopped,
        &alignment,
        offsets.as_ref(),
        offsets_repeat.as_ref(),
        [&ins_shaft, &star_shaft, &pitch_shaft, &pitch_reversal],
        eps_theta.as_ref(),
        return_to_zero_as,
        prediction.as_ref(),
    );
    super::coverage::guard(cfg, ms, stopped, &mut requirements);
    let verdict = verdict(&requirements, stopped);
    Evaluation {
        alignment,
        offsets,
        offsets_repeat,
        ins_shaft,
        star_shaft,
        pitch_shaft,
        pitch_reversal,
        eps_theta,
        return_to_zero_as,
        prediction,
        problems,
        requirements,
        verdict,
        outlier_sigmas: cfg.plan.outlier_sigmas,
    }
}

fn weighted_mean(a: &Estimate2, b: &Estimate2) -> Estimate2 {
    let mut v = [0.0; 2];
    let mut s = [0.0; 2];
    for k in 0..2 {
        let (wa, wb) = (1.0 / a.sigma_as[k].powi(2), 1.0 / b.sigma_as[k].powi(2));
        v[k] = (wa * a.value_as[k] + wb * b.value_as[k]) / (wa + wb);
        s[k] = (1.0 / (wa + wb)).sqrt();
    }
    Estimate2 {
        value_as: v,
        sigma_as: s,
        cov_as2: [[s[0] * s[0], 0.0], [0.0, s[1] * s[1]]],
    }
}

fn predict(
    beta: &ShaftResult,
    gamma: &ShaftResult,
    theta: &Estimate2,
    off: &OffsetsOut,
    rep: Option<&OffsetsOut>,
) -> Prediction {
    // After compensation the residual tilts are (truth − estimate) ~ N(0, Σ̂); the offsets'
    // error and their change between steps 4–5 and the repeat go into mount_star (§4).
    let drift = rep.map_or([0.0; 3], |r| {
        [
            r.rho_x_as - off.rho_x_as,
            r.rho_y_as - off.rho_y_as,
            (r.dh_z_deg - off.dh_z_deg) * 3600.0,
        ]
    });
    let own = [off.rho_x_sigma_as, off.rho_y_sigma_as, off.dh_sigma_as];
    let mut calib_sigma = [0.0; 3];
    for k in 0..3 {
        calib_sigma[k] = own[k].max(drift[k].abs() / 2f64.sqrt());
    }
    let sigma = SigmaArcsec {
        eps_beta_as: beta.tilt.sigma_as,
        eps_gamma_as: gamma.tilt.sigma_as,
        eps_theta_as: theta.sigma_as,
        mount_ins_as: [0.0; 3],
        mount_star_as: calib_sigma,
    };
    let calib = [off.rho_x_as, off.rho_y_as, off.dh_z_deg];
    let mut budget_cfg = BudgetConfig {
        params: ParamsArcsec {
            calib,
            mount_star_as: drift,
            ..Default::default()
        },
        monte_carlo: MonteCarloConfig {
            draws: 4000,
            seed: 1,
            sigma,
            centered_on_params: true,
            bins: 30,
        },
        ..Default::default()
    };
    let compensated = monte_carlo::run(&budget_cfg, 2);
    budget_cfg.params = ParamsArcsec {
        eps_beta_as: beta.tilt.value_as,
        eps_gamma_as: gamma.tilt.value_as,
        eps_theta_as: theta.value_as,
        calib,
        ..Default::default()
    };
    let uncompensated = crate::budget::compute(&budget_cfg);
    Prediction {
        sigma,
        compensated,
        uncompensated,
    }
}

#[allow(clippy::too_many_arguments)]
fn requirements(
    cfg: &BenchConfig,
    stopped: Option<Outcome>,
    alignment: &[AlignmentAttempt],
    offsets: Option<&OffsetsOut>,
    repeat: Option<&OffsetsOut>,
    shafts: [&Option<ShaftResult>; 4],
    eps_theta: Option<&Estimate2>,
    rtz: Option<f64>,
    prediction: Option<&Prediction>,
) -> Vec<Requirement> {
    let lim = &cfg.limits;
    let missing = stopped.unwrap_or(Outcome::Error);
    let why = match stopped {
        Some(Outcome::Aborted) => "not measured: the run was aborted",
        Some(_) => "not measured: the run stopped on an error",
        None => "not measured: the estimate could not be computed (see problems)",
    };
    let mut out = Vec::new();
    // `cmp` is the comparison of the measured form, which an unmeasured row shows too.
    let mut add = |r: Option<Requirement>,
                   id: &str,
                   name: &str,
                   step: &str,
                   limit: f64,
                   unit: &str,
                   cmp: Comparison| {
        out.push(r.unwrap_or_else(|| Requirement {
            comparison: cmp,
            ..Requirement::not_measured(id, name, step, limit, unit, missing, why)
        }));
    };
    let last = alignment.last();
    add(
        last.map(|a| {
            Requirement::measured(
                "ins_heading_alignment",
                "INS azimuth alignment to the fore-aft reference",
                "1-3",
                a.heading_as,
                None,
                Comparison::AbsAtMost,
                lim.ins_heading_as,
                "arcsec",
            )
        }),
        "ins_heading_alignment",
        "INS azimuth alignment to the fore-aft reference",
        "1-3",
        lim.ins_heading_as,
        "arcsec",
        Comparison::AbsAtMost,
    );
    add(
        last.map(|a| {
            Requirement::measured(
                "ins_level_alignment",
                "INS level alignment (max of |pitch|, |roll|)",
                "1-3",
                a.pitch_as.abs().max(a.roll_as.abs()),
                None,
                Comparison::AtMost,
                lim.ins_level_as,
                "arcsec",
            )
        }),
        "ins_level_alignment",
        "INS level alignment (max of |pitch|, |roll|)",
        "1-3",
        lim.ins_level_as,
        "arcsec",
        Comparison::AtMost,
    );
    let [b, g, p, pr] = shafts;
    add(
        b.as_ref().map(|s| {
            Requirement::measured(
                "ins_shaft_tilt",
                "INS azimuth-shaft tilt |t_beta|",
                "6",
                s.tilt.magnitude_as(),
                Some(s.tilt.sigma_as[0].max(s.tilt.sigma_as[1])),
                Comparison::AtMost,
                lim.eps_beta_max_as,
                "arcsec",
            )
        }),
        "ins_shaft_tilt",
        "INS azimuth-shaft tilt |t_beta|",
        "6",
        lim.eps_beta_max_as,
        "arcsec",
        Comparison::AtMost,
    );
    add(
        g.as_ref().map(|s| {
            Requirement::measured(
                "star_azimuth_shaft_tilt",
                "star azimuth-shaft tilt |t_gamma|",
                "7",
                s.tilt.magnitude_as(),
                Some(s.tilt.sigma_as[0].max(s.tilt.sigma_as[1])),
                Comparison::AtMost,
                lim.eps_gamma_max_as,
                "arcsec",
            )
        }),
        "star_azimuth_shaft_tilt",
        "star azimuth-shaft tilt |t_gamma|",
        "7",
        lim.eps_gamma_max_as,
        "arcsec",
        Comparison::AtMost,
    );
    add(
        eps_theta.map(|t| {
            Requirement::measured(
                "pitch_shaft_tilt",
                "pitch-shaft tilt |(kappa, i)|",
                "8",
                t.magnitude_as(),
                Some(t.sigma_as[0].max(t.sigma_as[1])),
                Comparison::AtMost,
                lim.eps_theta_max_as,
                "arcsec",
            )
        }),
        "pitch_shaft_tilt",
        "pitch-shaft tilt |(kappa, i)|",
        "8",
        lim.eps_theta_max_as,
        "arcsec",
        Comparison::AtMost,
    );
    let fits: Vec<&ShaftResult> = [b, g, p, pr].into_iter().flatten().collect();
    let all_fits = fits.len() == if cfg.plan.pitch_reversal { 4 } else { 3 };
    add(
        all_fits.then(|| {
            let s = fits
                .iter()
                .flat_map(|f| f.tilt.sigma_as)
                .fold(0f64, f64::max);
            Requirement::measured(
                "tilt_uncertainty",
                "largest 1-sigma of a shaft-tilt component",
                "6-8",
                s,
                None,
                Comparison::AtMost,
                lim.tilt_sigma_max_as,
                "arcsec",
            )
        }),
        "tilt_uncertainty",
        "largest 1-sigma of a shaft-tilt component",
        "6-8",
        lim.tilt_sigma_max_as,
        "arcsec",
        Comparison::AtMost,
    );
    add(
        all_fits.then(|| {
            let r = fits.iter().map(|f| f.fit.rms_as).fold(0f64, f64::max);
            Requirement::measured(
                "sweep_fit_rms",
                "largest residual RMS of a sweep fit",
                "6-8",
                r,
                None,
                Comparison::AtMost,
                lim.fit_rms_max_as,
                "arcsec",
            )
        }),
        "sweep_fit_rms",
        "largest residual RMS of a sweep fit",
        "6-8",
        lim.fit_rms_max_as,
        "arcsec",
        Comparison::AtMost,
    );
    if cfg.plan.pitch_reversal {
        add(
            match (p, pr) {
                (Some(a), Some(b)) => {
                    let z = (0..2)
                        .map(|k| {
                            (a.tilt.value_as[k] - b.tilt.value_as[k]).abs()
                                / a.tilt.sigma_as[k].hypot(b.tilt.sigma_as[k])
                        })
                        .fold(0f64, f64::max);
                    Some(Requirement::measured(
                        "pitch_reversal_agreement",
                        "pitch tilt at gamma 0 and 180 deg agree (sigmas of the difference)",
                        "8",
                        z,
                        None,
                        Comparison::AtMost,
                        3.0,
                        "sigma",
                    ))
                }
                _ => None,
            },
            "pitch_reversal_agreement",
            "pitch tilt at gamma 0 and 180 deg agree (sigmas of the difference)",
            "8",
            3.0,
            "sigma",
            Comparison::AtMost,
        );
    }
    add(
        rtz.map(|v| {
            Requirement::measured(
                "return_to_zero",
                "return to zero: largest change of a normal's elevation",
                "9 V1",
                v,
                None,
                Comparison::AtMost,
                lim.return_to_zero_as,
                "arcsec",
            )
        }),
        "return_to_zero",
        "return to zero: largest change of a normal's elevation",
        "9 V1",
        lim.return_to_zero_as,
        "arcsec",
        Comparison::AtMost,
    );
    add(
        match (offsets, repeat) {
            (Some(a), Some(r)) => {
                let d = (r.rho_x_as - a.rho_x_as)
                    .abs()
                    .max((r.rho_y_as - a.rho_y_as).abs())
                    .max(((r.dh_z_deg - a.dh_z_deg) * 3600.0).abs());
                Some(Requirement::measured(
                    "offsets_repeatability",
                    "repeat of dH, rho_x, rho_y: largest change",
                    "9 V2",
                    d,
                    None,
                    Comparison::AtMost,
                    lim.calib_repeat_as,
                    "arcsec",
                ))
            }
            _ => None,
        },
        "offsets_repeatability",
        "repeat of dH, rho_x, rho_y: largest change",
        "9 V2",
        lim.calib_repeat_as,
        "arcsec",
        Comparison::AtMost,
    );
    // V3: every held-out residual within 3 sigma of its prediction, taken family-wise over the
    // whole set (the largest of N normal values exceeds 3 sigma far more often than one does).
    let n_held: usize = fits.iter().map(|f| 2 * f.held_out_norm.len()).sum();
    let held_limit = super::requirements::family_wise_3sigma(n_held);
    let held_name = format!(
        "held-out positions against the fitted models: largest normalised residual of {n_held} (family-wise 3 sigma)"
    );
    add(
        (all_fits && n_held > 0).then(|| {
            let worst = fits
                .iter()
                .flat_map(|f| f.held_out_norm.iter().copied())
                .fold(0f64, f64::max);
            Requirement::measured(
                "held_out_residuals",
                &held_name,
                "9 V3",
                worst,
                None,
                Comparison::AtMost,
                (held_limit * 100.0).round() / 100.0,
                "sigma",
            )
        }),
        "held_out_residuals",
        &held_name,
        "9 V3",
        held_limit,
        "sigma",
        Comparison::AtMost,
    );
    add(
        prediction.map(|p| Requirement::measured("predicted_heading_to_ins", "predicted heading error CNS -> INS after compensation (p99.73 of the worst over the sweep)", "9 V4", p.compensated.heading_to_ins.p99_73, None, Comparison::AtMost, lim.predicted_heading_as, "arcsec")),
        "predicted_heading_to_ins", "predicted heading error CNS -> INS after compensation (p99.73 of the worst over the sweep)", "9 V4", lim.predicted_heading_as, "arcsec", Comparison::AtMost,
    );
    add(
        prediction.map(|p| Requirement::measured("predicted_level_to_star", "predicted level error INS -> CNS after compensation (p99.73 of the worst over the sweep)", "9 V4", p.compensated.level_to_star.p99_73, None, Comparison::AtMost, lim.predicted_level_as, "arcsec")),
        "predicted_level_to_star", "predicted level error INS -> CNS after compensation (p99.73 of the worst over the sweep)", "9 V4", lim.predicted_level_as, "arcsec", Comparison::AtMost,
    );
    out
}
