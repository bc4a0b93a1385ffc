//! Evaluation: from the measurements of a run (live or read back from its log) to the estimates,
//! their uncertainties, the verification and the requirements. A pure function of the
//! measurements and the configuration, so that `shaftcal analyze` reproduces a run exactly.
//!
//! How each standard uncertainty is obtained, with its degrees of freedom, and the decision
//! rules: docs/method/uncertainty.md.

use serde::Serialize;
use shaftcal_sim::model::rot::{as_to_rad, rad_to_as, wrap_pi};

use super::estimate::{CircleFit, Estimate2, azimuth_tilt, circle_fit, pitch_tilt, rotate_cov};
use super::measure::{Measurement, Measurements, Role, Step};
pub use super::predict::Prediction;
use super::predict::{Group, Residuals};
use super::reduce::{self, Offsets, Reduced};
use super::requirements::{Comparison, Requirement, RunRisk, Spec, Verdict, run_risk, verdict};
use super::uncertainty::{self, Dof, Quantity, SetNoise, Source};
use crate::config::BenchConfig;
use crate::config::decision::configured_noise;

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
    /// Standard uncertainty of roll, pitch and heading, arcsec.
    pub sigma_as: [f64; 3],
    /// Degrees of freedom of the sigmas (`null`: infinite, configured).
    pub dof: Dof,
    /// Where the sigmas come from.
    pub source: Source,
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
    /// 1-sigma of ΔH_z (and of ΔH_(1)), arcsec.
    pub dh_sigma_as: f64,
    /// 1-sigma of ρx, arcsec.
    pub rho_x_sigma_as: f64,
    /// 1-sigma of ρy, arcsec.
    pub rho_y_sigma_as: f64,
    /// Covariance of (ρx, ρy, ΔH_z), arcsec², propagated through the exact reduction of step 5
    /// (its Jacobian) from the sightings' noise.
    pub cov_as2: [[f64; 3]; 3],
    /// Degrees of freedom of the sigmas (`null`: infinite, configured).
    pub dof: Dof,
    /// Where the sigmas come from.
    pub source: Source,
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
    /// The liquid-horizon tie with its covariance (the same value as `tie_as`).
    pub tie: Option<Estimate2>,
    /// Held-out residuals normalised by their predicted sigma (V3).
    pub held_out_norm: Vec<f64>,
}

/// The per-set noise of the sightings used by the evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SightingNoise {
    /// σ of one set's Hz̄, arcsec.
    pub hz_as: f64,
    /// σ of one set's Z̄, arcsec.
    pub zenith_as: f64,
    /// Degrees of freedom (`null`: infinite, configured).
    pub dof: Dof,
    /// Where it comes from: the scatter of the sets, the configured reading noise, or both.
    pub source: Source,
}

/// Everything the evaluation produces.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Alignment attempts.
    pub alignment: Vec<AlignmentAttempt>,
    /// The per-set noise of the theodolite sightings (steps 1–5 and V1, V2), from which the
    /// uncertainties of the alignment, the offsets, the ties and V1/V2 follow.
    pub sighting_noise: Option<SightingNoise>,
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
    /// The pitch tilt combined from 8a and 8b (generalised weighted mean with full covariances).
    pub eps_theta: Option<Estimate2>,
    /// V1: the largest change of a normal's elevation at zero, arcsec.
    pub return_to_zero_as: Option<f64>,
    /// V1's value with its standard uncertainty.
    pub return_to_zero: Option<Quantity>,
    /// V4: predicted transfer errors after compensation.
    pub prediction: Option<Prediction>,
    /// Estimation problems (a fit that could not be computed), in words.
    pub problems: Vec<String>,
    /// The requirements.
    pub requirements: Vec<Requirement>,
    /// The verdict.
    pub verdict: Verdict,
    /// The risks of the verdict (false acceptance and false rejection).
    pub risk: RunRisk,
    /// The outlier rule used (robust sigmas).
    pub outlier_sigmas: f64,
    /// Steps the operator skipped (what they measure is not measured).
    pub skipped_steps: Vec<Step>,
}

impl Evaluation {
    /// The evaluation of a run in which the operator skipped `skipped`: each such step is a
    /// problem, and every requirement not measured says that steps were skipped (its outcome
    /// stays ERROR: a unit is never accepted on a step left out).
    pub fn with_skipped(mut self, skipped: &[Step]) -> Self {
        if skipped.is_empty() {
            return self;
        }
        let steps = skipped
            .iter()
            .map(|s| s.title())
            .collect::<Vec<_>>()
            .join("; ");
        for s in skipped {
            self.problems
                .push(format!("step {}: skipped by the operator", s.title()));
        }
        for r in &mut self.requirements {
            if r.measured.is_none() && r.outcome != Verdict::Pass {
                r.detail = format!("not measured: the operator skipped step {steps}");
            }
        }
        self.skipped_steps = skipped.to_vec();
        self
    }
}

fn offsets_from(
    ms: &[Measurement],
    step_dh: Step,
    step_lev: Step,
    sigma_xy: f64,
    noise: Option<&SetNoise>,
) -> Option<(Offsets, f64, [[f64; 3]; 3])> {
    let find = |s: Step, role: Role| ms.find(s, role);
    let r = |s: Step, role: Role| find(s, role).map(Measurement::reduced);
    let dh_roles = [Role::S1OnP, Role::S1OnS2, Role::S2OnC1, Role::S2OnS1];
    let dh1 = reduce::delta_h(
        &r(step_dh, dh_roles[0])?,
        &r(step_dh, dh_roles[1])?,
        &r(step_dh, dh_roles[2])?,
        &r(step_dh, dh_roles[3])?,
    );
    let lev_roles = [Role::ElevC2x, Role::ElevC2y, Role::ElevC1x, Role::ElevC1y];
    let e = |role| r(step_lev, role).map(|x: Reduced| x.normal_elevation());
    let x = [
        dh1,
        e(lev_roles[0])?,
        e(lev_roles[1])?,
        e(lev_roles[2])?,
        e(lev_roles[3])?,
    ];
    let f = |x: &[f64; 5]| {
        let o = reduce::offsets(x[0], x[1], x[2], x[3], x[4], sigma_xy);
        [o.rho_x, o.rho_y, o.dh_z]
    };
    let o = reduce::offsets(x[0], x[1], x[2], x[3], x[4], sigma_xy);
    // Input variances: ΔH_(1) sums four Hz̄ means, each elevation is one Z̄ mean; a mean over n
    // sets has the per-set variance over n.
    let sets = |s: Step, role: Role| find(s, role).map_or(1.0, |m| m.pairs.len().max(1) as f64);
    let (s_hz, s_z) = noise.map_or((0.0, 0.0), |n| (n.hz, n.zenith));
    let mut var = [0.0; 5];
    var[0] = dh_roles
        .iter()
        .map(|&ro| s_hz * s_hz / sets(step_dh, ro))
        .sum();
    for k in 0..4 {
        var[k + 1] = s_z * s_z / sets(step_lev, lev_roles[k]);
    }
    // Jacobian of the exact reduction by central differences (0.1" steps: the reduction is
    // smooth and the second-order terms are far below the noise).
    let h = as_to_rad(0.1);
    let mut jac = [[0.0; 5]; 3];
    for j in 0..5 {
        let (mut xp, mut xm) = (x, x);
        xp[j] += h;
        xm[j] -= h;
        let (fp, fm) = (f(&xp), f(&xm));
        for i in 0..3 {
            jac[i][j] = wrap_pi(fp[i] - fm[i]) / (2.0 * h);
        }
    }
    let mut cov = [[0.0; 3]; 3];
    for (i, row) in cov.iter_mut().enumerate() {
        for (k, c) in row.iter_mut().enumerate() {
            *c = (0..5).map(|j| jac[i][j] * var[j] * jac[k][j]).sum::<f64>()
                * rad_to_as(1.0).powi(2);
        }
    }
    Some((o, dh1, cov))
}

/// The scatter of single sets about their sighting's mean, pooled over the sightings of the
/// steps that took two or more sets (re-levelled between sets, so the standing-axis tilt is in
/// it): `(σ of one set's Hz̄, σ of one set's Z̄, degrees of freedom)`, radians.
fn pooled_set_sigma(ms: &[Measurement], steps: &[Step]) -> Option<(f64, f64, f64)> {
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
    (dof > 0).then(|| {
        (
            (shz / dof as f64).sqrt(),
            (sz / dof as f64).sqrt(),
            dof as f64,
        )
    })
}

fn out(o: Offsets, dh1: f64, cov: [[f64; 3]; 3], noise: Option<&SetNoise>) -> OffsetsOut {
    OffsetsOut {
        dh1_as: rad_to_as(dh1),
        dh_z_deg: o.dh_z.to_degrees(),
        rho_x_as: rad_to_as(o.rho_x),
        rho_y_as: rad_to_as(o.rho_y),
        dh_sigma_as: cov[2][2].sqrt(),
        rho_x_sigma_as: cov[0][0].sqrt(),
        rho_y_sigma_as: cov[1][1].sqrt(),
        cov_as2: cov,
        dof: noise.and_then(|n| n.dof),
        source: noise.map_or(Source::Data, |n| n.source),
    }
}

impl OffsetsOut {
    /// `(ρx, ρy, ΔH_z)` in arcsec.
    pub fn values_as(&self) -> [f64; 3] {
        [self.rho_x_as, self.rho_y_as, self.dh_z_deg * 3600.0]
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

/// The liquid-horizon tie `R2(−ψ)(c − l̄h) − ℓ` with its covariance: the fit's centre, the mean
/// of the two horizon readings (each with the fit's reading σ) and the cube's two elevations `ℓ`
/// (each one Z̄ mean, `s_z² / n`).
fn tie(
    fit: &CircleFit,
    lh: &[[f64; 2]],
    psi: f64,
    ell: [f64; 2],
    ell_var_as2: [f64; 2],
) -> Option<Estimate2> {
    if lh.len() != 2 {
        return None;
    }
    let lh_mean = [
        0.5 * rad_to_as(lh[0][0] + lh[1][0]),
        0.5 * rad_to_as(lh[0][1] + lh[1][1]),
    ];
    let d = reduce::r2(
        -psi,
        [fit.center_as[0] - lh_mean[0], fit.center_as[1] - lh_mean[1]],
    );
    let value = [d[0] - rad_to_as(ell[0]), d[1] - rad_to_as(ell[1])];
    let s_lh2 = fit.sigma_reading_as.powi(2) / 2.0;
    let c = [
        [fit.sigma_center_as[0].powi(2) + s_lh2, 0.0],
        [0.0, fit.sigma_center_as[1].powi(2) + s_lh2],
    ];
    let (sn, cs) = (-psi).sin_cos();
    let mut cov = rotate_cov(&[[cs, -sn], [sn, cs]], &c);
    cov[0][0] += ell_var_as2[0];
    cov[1][1] += ell_var_as2[1];
    Some(Estimate2::new(value, cov, Some(fit.dof), Source::Combined))
}

/// Evaluate the measurements of a run. `stopped` is the outcome of a run that ended early
/// (error or abort); the requirements it did not reach are marked so.
pub fn evaluate(cfg: &BenchConfig, ms: &[Measurement], stopped: Option<Verdict>) -> Evaluation {
    let mut problems = Vec::new();
    let sigma_xy = cfg.fixtures.c1_squareness_as;

    // The per-set noise of the sightings: the sets' scatter where there are sets, with the
    // configured reading noise as a prior (or alone with one set).
    let configured = configured_noise(cfg).map(|n| {
        (
            SetNoise::configured(as_to_rad(n.reading_as), as_to_rad(n.residual_tilt_as)),
            n.dof,
        )
    });
    let data = pooled_set_sigma(
        ms,
        &[
            Step::Alignment,
            Step::DeltaH,
            Step::LevelOffsets,
            Step::Repeat,
            Step::ReturnToZero,
        ],
    );
    let noise = SetNoise::from_data(data, configured);
    if noise.is_none() {
        problems.push(
            "no σ for the sightings: one set per sighting and no configured reading noise \
             ([instrument_noise])"
                .to_string(),
        );
    }
    let (s_hz, s_z) = noise.map_or((f64::NAN, f64::NAN), |n| (n.hz, n.zenith));
    let n_dof = noise.and_then(|n| n.dof);
    let n_source = noise.map_or(Source::Data, |n| n.source);
    let sets_of = |m: &Measurement| m.pairs.len().max(1) as f64;

    // Steps 1–3.
    let mut alignment = Vec::new();
    for attempt in 1.. {
        let m = |role| ms.find(Step::Alignment, role);
        let (Some(f), Some(p), Some(x), Some(y)) = (
            m(Role::AlignF(attempt)),
            m(Role::AlignP(attempt)),
            m(Role::AlignC2x(attempt)),
            m(Role::AlignC2y(attempt)),
        ) else {
            break;
        };
        let a_f = -cfg.fixtures.s1_centring_mm * 1e-3 / cfg.fixtures.target_f_distance_m;
        let heading = reduce::ins_heading(&p.reduced(), &f.reduced(), a_f);
        let (pitch, roll) = reduce::ins_level(&x.reduced(), &y.reduced());
        // ψ̂ is a difference of two Hz̄ means, θ̂ one Z̄ mean, φ̂ one Z̄ mean over cos θ̂.
        let u_heading = (s_hz * s_hz / sets_of(p) + s_hz * s_hz / sets_of(f)).sqrt();
        let u_pitch = s_z / sets_of(x).sqrt();
        let u_roll = s_z / sets_of(y).sqrt() / pitch.cos();
        alignment.push(AlignmentAttempt {
            attempt,
            roll_as: rad_to_as(roll),
            pitch_as: rad_to_as(pitch),
            heading_as: rad_to_as(heading),
            sigma_as: [u_roll, u_pitch, u_heading].map(rad_to_as),
            dof: n_dof,
            source: n_source,
        });
    }
    let psi_i = alignment.last().map_or(0.0, |a| as_to_rad(a.heading_as));

    // Steps 4–5 and V2.
    let off = offsets_from(
        ms,
        Step::DeltaH,
        Step::LevelOffsets,
        as_to_rad(sigma_xy),
        noise.as_ref(),
    );
    let off_rep = offsets_from(
        ms,
        Step::Repeat,
        Step::Repeat,
        as_to_rad(sigma_xy),
        noise.as_ref(),
    );
    let offsets = off.map(|(o, d, c)| out(o, d, c, noise.as_ref()));
    let offsets_repeat = off_rep.map(|(o, d, c)| out(o, d, c, noise.as_ref()));
    let dh_z = off.map_or(0.0, |(o, _, _)| o.dh_z);
    // C2 and C1 axis elevations ℓ (for the liquid-horizon ties) and their variances.
    let elev = |role| ms.find(Step::LevelOffsets, role);
    let ell = |role| elev(role).map_or(0.0, |m| m.reduced().normal_elevation());
    let ell_var = |role| elev(role).map_or(0.0, |m| rad_to_as(s_z).powi(2) / sets_of(m));
    let ell_i = [ell(Role::ElevC2x), ell(Role::ElevC2y)];
    let ell_g = [ell(Role::ElevC1x), ell(Role::ElevC1y)];
    let ell_i_var = [ell_var(Role::ElevC2x), ell_var(Role::ElevC2y)];
    let ell_g_var = [ell_var(Role::ElevC1x), ell_var(Role::ElevC1y)];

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

    let azimuth_result =
        |fit: CircleFit, s: Sweep, psi: f64, mu: [f64; 2], ell: [f64; 2], ell_var: [f64; 2]| {
            let tilt = azimuth_tilt(&fit, psi, mu);
            let tie = tie(&fit, &s.lh, psi, ell, ell_var);
            ShaftResult {
                held_out_norm: held_out_norm(&fit, &s),
                angles_deg: s.angles.iter().map(|a| a.to_degrees()).collect(),
                readings_as: s.readings.iter().map(|u| u.map(rad_to_as)).collect(),
                fit,
                tilt,
                tie_as: tie.map(|t| t.value_as),
                tie,
            }
        };
    let ins_shaft = fit_step(Step::InsShaft, 0)
        .map(|(f, s)| azimuth_result(f, s, psi_i, [0.0, 0.0], ell_i, ell_i_var));
    let star_shaft = fit_step(Step::StarShaft, 1).map(|(f, s)| {
        azimuth_result(
            f,
            s,
            psi_i + dh_z,
            cfg.fixtures.mirror_m_as,
            ell_g,
            ell_g_var,
        )
    });
    let pitch_result = |fit: CircleFit, s: Sweep| ShaftResult {
        held_out_norm: held_out_norm(&fit, &s),
        tilt: pitch_tilt(&fit, sigma_xy),
        angles_deg: s.angles.iter().map(|a| a.to_degrees()).collect(),
        readings_as: s.readings.iter().map(|u| u.map(rad_to_as)).collect(),
        fit,
        tie_as: None,
        tie: None,
    };
    let pitch_shaft = fit_step(Step::PitchShaft, 2).map(|(f, s)| pitch_result(f, s));
    let pitch_reversal = fit_step(Step::PitchReversal, 2).map(|(f, s)| pitch_result(f, s));
    let eps_theta = match (&pitch_shaft, &pitch_reversal) {
        (Some(a), Some(b)) => Some(weighted_mean(&a.tilt, &b.tilt)),
        (Some(a), None) => Some(a.tilt),
        _ => None,
    };

    // V1: the change of a normal's elevation, the difference of two Z̄ means.
    let return_to_zero = {
        let pairs = [
            (Step::DeltaH, Role::S1OnP, Role::S1OnP),
            (Step::LevelOffsets, Role::ElevC1x, Role::ElevC1x),
            (Step::LevelOffsets, Role::ElevC1y, Role::ElevC1y),
        ];
        let mut worst: Option<Quantity> = None;
        for (s, a, b) in pairs {
            if let (Some(m0), Some(m1)) = (ms.find(s, a), ms.find(Step::ReturnToZero, b)) {
                let d = rad_to_as(wrap_pi(m1.reduced().zenith - m0.reduced().zenith)).abs();
                let u = rad_to_as(s_z * (1.0 / sets_of(m0) + 1.0 / sets_of(m1)).sqrt());
                if worst.is_none_or(|w| d > w.value) {
                    worst = Some(Quantity::new(d, u, n_dof, n_source));
                }
            }
        }
        worst
    };

    let prediction = match (&ins_shaft, &star_shaft, &eps_theta, &offsets) {
        (Some(b), Some(g), Some(t), Some(o)) => Some(predict(b, g, t, o)),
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
        return_to_zero,
        prediction.as_ref(),
    );
    super::coverage::guard(cfg, ms, stopped, &mut requirements);
    let verdict = verdict(&requirements, stopped);
    let risk = run_risk(&requirements);
    Evaluation {
        alignment,
        sighting_noise: noise.map(|n| SightingNoise {
            hz_as: rad_to_as(n.hz),
            zenith_as: rad_to_as(n.zenith),
            dof: n.dof,
            source: n.source,
        }),
        offsets,
        offsets_repeat,
        ins_shaft,
        star_shaft,
        pitch_shaft,
        pitch_reversal,
        eps_theta,
        return_to_zero_as: return_to_zero.map(|q| q.value),
        return_to_zero,
        prediction,
        problems,
        requirements,
        verdict,
        risk,
        outlier_sigmas: cfg.plan.outlier_sigmas,
        skipped_steps: Vec::new(),
    }
}

/// The generalised weighted mean of two independent estimates with full covariances,
/// `Σ = (Σa⁻¹ + Σb⁻¹)⁻¹`, `x = Σ (Σa⁻¹ a + Σb⁻¹ b)`; degrees of freedom by Welch–Satterthwaite
/// on the diagonal (docs/method/uncertainty.md §2.4). Falls back to `a` when a covariance is
/// singular (a noise-free fit).
fn weighted_mean(a: &Estimate2, b: &Estimate2) -> Estimate2 {
    use nalgebra::{Matrix2, Vector2};
    let m = |c: [[f64; 2]; 2]| Matrix2::new(c[0][0], c[0][1], c[1][0], c[1][1]);
    let (ca, cb) = (m(a.cov_as2), m(b.cov_as2));
    let (Some(ia), Some(ib)) = (ca.try_inverse(), cb.try_inverse()) else {
        let v = [
            0.5 * (a.value_as[0] + b.value_as[0]),
            0.5 * (a.value_as[1] + b.value_as[1]),
        ];
        return Estimate2::new(v, a.cov_as2, a.dof, a.source);
    };
    let Some(c) = (ia + ib).try_inverse() else {
        return *a;
    };
    let x = c * (ia * Vector2::from(a.value_as) + ib * Vector2::from(b.value_as));
    // Each estimate's weight in the mean, per component, for the effective degrees of freedom.
    let wa = c * ia;
    let wb = c * ib;
    let dof = (0..2)
        .filter_map(|k| {
            uncertainty::welch_satterthwaite(&[
                (wa[(k, k)] * a.sigma_as[k], a.dof),
                (wb[(k, k)] * b.sigma_as[k], b.dof),
            ])
        })
        .reduce(f64::min);
    Estimate2::new(
        [x[0], x[1]],
        [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
        dof,
        uncertainty::combine_source(a.source, b.source),
    )
}

fn predict(
    beta: &ShaftResult,
    gamma: &ShaftResult,
    theta: &Estimate2,
    off: &OffsetsOut,
) -> Prediction {
    // After compensation the residual parameters are the estimation errors: drawn from the
    // estimates' covariance (predict.rs). The offsets' repeat difference is not a bias (V2 checks
    // it for consistency).
    let residuals = Residuals {
        eps_beta: Group::of(&beta.tilt),
        eps_gamma: Group::of(&gamma.tilt),
        eps_theta: Group::of(theta),
        offsets: Group {
            cov_as2: off.cov_as2.iter().map(|r| r.to_vec()).collect(),
            dof: off.dof,
        },
    };
    super::predict::predict(
        residuals,
        [off.rho_x_as, off.rho_y_as, off.dh_z_deg],
        [&beta.tilt, &gamma.tilt, theta],
        2,
    )
}

/// The consistency checks of a run: V2 (repeat of the offsets), V3 (held-out positions) and the
/// pitch reversal where planned. The run's false-alarm budget is split equally among them.
fn consistency_checks(cfg: &BenchConfig) -> usize {
    2 + usize::from(cfg.plan.pitch_reversal)
}

/// `dᵀ Σ⁻¹ d` for a small symmetric Σ (NaN when singular).
fn quadratic_form(d: &[f64], cov: &[Vec<f64>]) -> f64 {
    let n = d.len();
    let c = nalgebra::DMatrix::from_fn(n, n, |i, j| cov[i][j]);
    let v = nalgebra::DVector::from_column_slice(d);
    match c.try_inverse() {
        Some(ci) => (v.transpose() * ci * &v)[(0, 0)],
        None => f64::NAN,
    }
}

#[allow(clippy::too_many_arguments)]
fn requirements(
    cfg: &BenchConfig,
    stopped: Option<Verdict>,
    alignment: &[AlignmentAttempt],
    offsets: Option<&OffsetsOut>,
    repeat: Option<&OffsetsOut>,
    shafts: [&Option<ShaftResult>; 4],
    eps_theta: Option<&Estimate2>,
    rtz: Option<Quantity>,
    prediction: Option<&Prediction>,
) -> Vec<Requirement> {
    let lim = &cfg.limits;
    let dec = &lim.decision;
    let alpha = dec.consistency_alpha / consistency_checks(cfg) as f64;
    let missing = stopped.unwrap_or(Verdict::Error);
    let why = match stopped {
        Some(Verdict::Aborted) => "not measured: the run was aborted",
        Some(_) => "not measured: the run stopped on an error",
        None => "not measured: the estimate could not be computed (see problems)",
    };
    let mut out = Vec::new();
    let mut add = |spec: Spec, r: Option<Requirement>| {
        out.push(r.unwrap_or_else(|| Requirement::not_measured(&spec, missing, why)));
    };
    let decide =
        |spec: &Spec, q: Quantity| Requirement::decide(spec, q, dec.rule_of(spec.id), dec.guard_k);
    let spec = |id, name, step, limit, comparison| Spec {
        id,
        name,
        step,
        limit,
        unit: "arcsec",
        comparison,
    };
    let last = alignment.last();
    let sp = spec(
        "ins_heading_alignment",
        "INS azimuth alignment to the fore-aft reference",
        "1-3",
        lim.ins_heading_as,
        Comparison::AbsAtMost,
    );
    add(
        sp,
        last.map(|a| {
            decide(
                &sp,
                Quantity::new(a.heading_as, a.sigma_as[2], a.dof, a.source),
            )
        }),
    );
    let sp = spec(
        "ins_level_alignment",
        "INS level alignment (max of |pitch|, |roll|)",
        "1-3",
        lim.ins_level_as,
        Comparison::AtMost,
    );
    add(
        sp,
        last.map(|a| {
            let (v, u) = if a.pitch_as.abs() >= a.roll_as.abs() {
                (a.pitch_as.abs(), a.sigma_as[1])
            } else {
                (a.roll_as.abs(), a.sigma_as[0])
            };
            decide(&sp, Quantity::new(v, u, a.dof, a.source))
        }),
    );
    let [b, g, p, pr] = shafts;
    for (sp, est) in [
        (
            spec(
                "ins_shaft_tilt",
                "INS azimuth-shaft tilt |t_beta|",
                "6",
                lim.eps_beta_max_as,
                Comparison::AtMost,
            ),
            b.as_ref().map(|s| s.tilt),
        ),
        (
            spec(
                "star_azimuth_shaft_tilt",
                "star azimuth-shaft tilt |t_gamma|",
                "7",
                lim.eps_gamma_max_as,
                Comparison::AtMost,
            ),
            g.as_ref().map(|s| s.tilt),
        ),
        (
            spec(
                "pitch_shaft_tilt",
                "pitch-shaft tilt |(kappa, i)|",
                "8",
                lim.eps_theta_max_as,
                Comparison::AtMost,
            ),
            eps_theta.copied(),
        ),
    ] {
        add(sp, est.map(|t| decide(&sp, t.magnitude())));
    }
    let fits: Vec<&ShaftResult> = [b, g, p, pr].into_iter().flatten().collect();
    let all_fits = fits.len() == if cfg.plan.pitch_reversal { 4 } else { 3 };
    // A σ estimated on ν degrees of freedom has a relative standard uncertainty of 1/√(2ν).
    let sp = spec(
        "tilt_uncertainty",
        "largest 1-sigma of a shaft-tilt component",
        "6-8",
        lim.tilt_sigma_max_as,
        Comparison::AtMost,
    );
    add(
        sp,
        all_fits.then(|| {
            let (s, nu) = fits
                .iter()
                .flat_map(|f| f.tilt.sigma_as.map(|s| (s, f.fit.dof)))
                .fold((0f64, f64::INFINITY), |w, x| if x.0 > w.0 { x } else { w });
            decide(
                &sp,
                Quantity::new(s, s / (2.0 * nu).sqrt(), Some(nu), Source::Data),
            )
        }),
    );
    let sp = spec(
        "sweep_fit_rms",
        "largest residual RMS of a sweep fit",
        "6-8",
        lim.fit_rms_max_as,
        Comparison::AtMost,
    );
    add(
        sp,
        all_fits.then(|| {
            let (r, nu) = fits
                .iter()
                .map(|f| (f.fit.rms_as, f.fit.dof))
                .fold((0f64, f64::INFINITY), |w, x| if x.0 > w.0 { x } else { w });
            decide(
                &sp,
                Quantity::new(r, r / (2.0 * nu).sqrt(), Some(nu), Source::Data),
            )
        }),
    );
    if cfg.plan.pitch_reversal {
        let sp = spec(
            "pitch_reversal_agreement",
            "pitch tilt at gamma 0 and 180 deg agree (Hotelling T² of the difference)",
            "8",
            0.0,
            Comparison::AtMost,
        );
        add(
            sp,
            match (p, pr) {
                (Some(a), Some(b)) => {
                    let d = [
                        a.tilt.value_as[0] - b.tilt.value_as[0],
                        a.tilt.value_as[1] - b.tilt.value_as[1],
                    ];
                    let cov: Vec<Vec<f64>> = (0..2)
                        .map(|i| {
                            (0..2)
                                .map(|j| a.tilt.cov_as2[i][j] + b.tilt.cov_as2[i][j])
                                .collect()
                        })
                        .collect();
                    let t2 = quadratic_form(&d, &cov);
                    let nu = uncertainty::min_dof(a.tilt.dof, b.tilt.dof);
                    let pv = uncertainty::quadratic_form_tail(t2, 2, nu);
                    Some(Requirement::consistency(
                        &sp,
                        pv,
                        alpha,
                        &format!("T² = {t2:.2} on 2 components"),
                    ))
                }
                _ => None,
            },
        );
    }
    let sp = spec(
        "return_to_zero",
        "return to zero: largest change of a normal's elevation",
        "9 V1",
        lim.return_to_zero_as,
        Comparison::AtMost,
    );
    add(sp, rtz.map(|q| decide(&sp, q)));
    // V2: the largest change against the configured tolerance (a measured quantity) …
    let sp = spec(
        "offsets_repeatability",
        "repeat of dH, rho_x, rho_y: largest change",
        "9 V2",
        lim.calib_repeat_as,
        Comparison::AbsAtMost,
    );
    let diff = match (offsets, repeat) {
        (Some(a), Some(r)) => {
            let (va, vr) = (a.values_as(), r.values_as());
            let d: Vec<f64> = (0..3).map(|k| vr[k] - va[k]).collect();
            let cov: Vec<Vec<f64>> = (0..3)
                .map(|i| (0..3).map(|j| a.cov_as2[i][j] + r.cov_as2[i][j]).collect())
                .collect();
            Some((d, cov, a.dof, a.source))
        }
        _ => None,
    };
    add(
        sp,
        diff.as_ref().map(|(d, cov, dof, source)| {
            let k = (0..3)
                .max_by(|&i, &j| d[i].abs().total_cmp(&d[j].abs()))
                .unwrap_or(0);
            decide(&sp, Quantity::new(d[k], cov[k][k].sqrt(), *dof, *source))
        }),
    );
    // … and the consistency of the two estimates with their uncertainties (Hotelling T²).
    let sp = spec(
        "offsets_consistency",
        "repeat of dH, rho_x, rho_y consistent with their uncertainties (Hotelling T²)",
        "9 V2",
        0.0,
        Comparison::AtMost,
    );
    add(
        sp,
        diff.as_ref().map(|(d, cov, dof, _)| {
            let t2 = quadratic_form(d, cov);
            let pv = uncertainty::quadratic_form_tail(t2, 3, *dof);
            Requirement::consistency(&sp, pv, alpha, &format!("T² = {t2:.2} on 3 components"))
        }),
    );
    // V3: every held-out residual against its prediction, family-wise over the whole set: the
    // p-value of the largest of N normalised residuals, each Student t with its fit's ν.
    let n_held: usize = fits.iter().map(|f| 2 * f.held_out_norm.len()).sum();
    let held_name = format!(
        "held-out positions against the fitted models: largest normalised residual of {n_held}, family-wise"
    );
    let sp = spec(
        "held_out_residuals",
        &held_name,
        "9 V3",
        0.0,
        Comparison::AtMost,
    );
    add(
        sp,
        (all_fits && n_held > 0).then(|| {
            // P(no component of any position exceeds its observed normalised residual).
            let mut p_none = 1.0;
            let mut worst = 0f64;
            for f in &fits {
                for &z in &f.held_out_norm {
                    worst = worst.max(z);
                }
            }
            for f in &fits {
                let tail = 2.0 * (1.0 - uncertainty::cdf(Some(f.fit.dof), worst));
                p_none *= (1.0 - tail).powi(2 * f.held_out_norm.len() as i32);
            }
            Requirement::consistency(
                &sp,
                1.0 - p_none,
                alpha,
                &format!("largest |residual| / predicted sigma = {worst:.2}"),
            )
        }),
    );
    let v4 = |q: fn(&Prediction) -> Quantity| prediction.map(q);
    let sp = spec(
        "predicted_heading_to_ins",
        "predicted heading error CNS -> INS after compensation (p99.73 of the worst over the sweep)",
        "9 V4",
        lim.predicted_heading_as,
        Comparison::AtMost,
    );
    add(sp, v4(|p| p.heading_p99_73).map(|q| decide(&sp, q)));
    let sp = spec(
        "predicted_level_to_star",
        "predicted level error INS -> CNS after compensation (p99.73 of the worst over the sweep)",
        "9 V4",
        lim.predicted_level_as,
        Comparison::AtMost,
    );
    add(sp, v4(|p| p.level_p99_73).map(|q| decide(&sp, q)));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decision_rules_name_only_measured_requirements() {
        // Every id the configuration may give a rule to is a measured requirement of the
        // evaluation, and the other way round.
        let cfg = BenchConfig::from_toml(
            include_str!("../../bench-configs/default.toml"),
            "default.toml",
        )
        .unwrap();
        let reqs = requirements(
            &cfg,
            Some(Verdict::Error),
            &[],
            None,
            None,
            [&None, &None, &None, &None],
            None,
            None,
            None,
        );
        let measured: Vec<&str> = reqs
            .iter()
            .filter(|r| {
                !r.id.contains("consistency")
                    && !["held_out_residuals", "pitch_reversal_agreement"].contains(&r.id.as_str())
            })
            .map(|r| r.id.as_str())
            .collect();
        assert_eq!(
            measured,
            crate::config::decision::MEASURED_REQUIREMENTS.to_vec()
        );
    }

    #[test]
    fn weighted_mean_of_equal_estimates_halves_the_variance() {
        let a = Estimate2::new(
            [1.0, 2.0],
            [[0.04, 0.01], [0.01, 0.09]],
            Some(40.0),
            Source::Data,
        );
        let b = Estimate2::new(
            [1.2, 1.8],
            [[0.04, 0.01], [0.01, 0.09]],
            Some(40.0),
            Source::Data,
        );
        let m = weighted_mean(&a, &b);
        assert!((m.value_as[0] - 1.1).abs() < 1e-12 && (m.value_as[1] - 1.9).abs() < 1e-12);
        assert!((m.cov_as2[0][1] - 0.005).abs() < 1e-12);
        assert!((m.dof.unwrap() - 80.0).abs() < 1e-9);
    }
}
