//! Azimuth shaft: a fixed autocollimator on a mirror on the moving part (docs/method/error-model.md §8.1).
//!
//! `u_k = c + R2(a_k) r [+ R2(−a_k) r′] + Σ_{j≥2} (A_j cos j a_k + B_j sin j a_k) [+ d t_k] + ν_k`,
//! linear in the parameters; `c = z0 + t` (axis tilt plus instrument zero), `r = μ − t`; the
//! reported tilt is `−r` (the axis tilt when the mirror defines the moving frame).

use nalgebra::{DMatrix, DVector};

use super::{FitError, lsq};

/// Which terms the azimuth fit includes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AzimuthFitOptions {
    /// Harmonics up to this order; 1 fits the tilt only.
    pub n_harmonics: u32,
    /// Fit the retrograde first harmonic `R2(−a) r′` (scale/orthogonality errors, elliptic wobble).
    pub retrograde: bool,
    /// Fit a linear drift `d t_k` (needs the reading times).
    pub drift: bool,
}

impl Default for AzimuthFitOptions {
    fn default() -> Self {
        AzimuthFitOptions {
            n_harmonics: 1,
            retrograde: false,
            drift: false,
        }
    }
}

/// The result of an azimuth fit, in the unit of the readings.
#[derive(Debug, Clone, PartialEq)]
pub struct AzimuthFit {
    /// `−r`: the shaft tilt relative to the mirror.
    pub tilt: [f64; 2],
    /// `c`: axis tilt plus instrument zero.
    pub center: [f64; 2],
    /// Every parameter after `r`, in order: `r′` (if retrograde), then `Ax_k, Bx_k, Ay_k, By_k`
    /// for each `k ≥ 2`, then `d_x, d_y` (if drift).
    pub extra: Vec<f64>,
    /// Names of all parameters, in the order of `params` and `sigma_unit`.
    pub names: Vec<String>,
    /// All parameters: `c_x, c_y, r_x, r_y`, then `extra`.
    pub params: Vec<f64>,
    /// Standard deviation of each parameter per unit of reading noise.
    pub sigma_unit: Vec<f64>,
    /// `(AᵀA)⁻¹`: the parameter covariance per unit of reading noise.
    pub cov_unit: DMatrix<f64>,
    /// Condition number of the design.
    pub cond: f64,
    /// RMS of all residuals.
    pub rms: f64,
    /// Residuals per position `(x, y)`.
    pub residuals: Vec<[f64; 2]>,
}

/// Fit the azimuth-shaft model to readings `readings[k] = (u_x, u_y)` at shaft angles
/// `angles[k]` (radians). `times` are needed when `opts.drift` is set.
pub fn fit_azimuth_tilt(
    angles: &[f64],
    readings: &[[f64; 2]],
    times: Option<&[f64]>,
    opts: AzimuthFitOptions,
) -> Result<AzimuthFit, FitError> {
    let n = angles.len();
    if readings.len() != n {
        return Err(FitError::LengthMismatch {
            what: "readings",
            expected: n,
            got: readings.len(),
        });
    }
    if opts.n_harmonics == 0 {
        return Err(FitError::BadInput {
            what: "n_harmonics".into(),
            why: "must be at least 1 (1 fits the tilt only)".into(),
        });
    }
    let times = match (opts.drift, times) {
        (false, _) => None,
        (true, None) => {
            return Err(FitError::BadInput {
                what: "times".into(),
                why: "a drift fit needs the time of every reading".into(),
            });
        }
        (true, Some(t)) if t.len() != n => {
            return Err(FitError::LengthMismatch {
                what: "times",
                expected: n,
                got: t.len(),
            });
        }
        (true, Some(t)) => Some(t),
    };
    if let Some(k) = angles.iter().position(|a| !a.is_finite()) {
        return Err(FitError::BadInput {
            what: format!("angles[{k}]"),
            why: "not a finite number".into(),
        });
    }

    let mut names: Vec<String> = ["c_x", "c_y", "r_x", "r_y"].map(String::from).to_vec();
    if opts.retrograde {
        names.extend(["rr_x", "rr_y"].map(String::from));
    }
    for k in 2..=opts.n_harmonics {
        names.extend([
            format!("Ax_{k}"),
            format!("Bx_{k}"),
            format!("Ay_{k}"),
            format!("By_{k}"),
        ]);
    }
    if times.is_some() {
        names.extend(["d_x", "d_y"].map(String::from));
    }
    let p = names.len();

    // Rows interleaved (x, y) per angle.
    let mut a_mat = DMatrix::<f64>::zeros(2 * n, p);
    let mut y = DVector::<f64>::zeros(2 * n);
    for (k, (&a, u)) in angles.iter().zip(readings).enumerate() {
        let (s, c) = a.sin_cos();
        let (rx, ry) = (2 * k, 2 * k + 1);
        y[rx] = u[0];
        y[ry] = u[1];
        a_mat[(rx, 0)] = 1.0;
        a_mat[(ry, 1)] = 1.0;
        // R2(a) r = (c r_x − s r_y, s r_x + c r_y)
        a_mat[(rx, 2)] = c;
        a_mat[(rx, 3)] = -s;
        a_mat[(ry, 2)] = s;
        a_mat[(ry, 3)] = c;
        let mut col = 4;
        if opts.retrograde {
            // R2(−a) r′ = (c r′_x + s r′_y, −s r′_x + c r′_y)
            a_mat[(rx, col)] = c;
            a_mat[(rx, col + 1)] = s;
            a_mat[(ry, col)] = -s;
            a_mat[(ry, col + 1)] = c;
            col += 2;
        }
        for j in 2..=opts.n_harmonics {
            let (sj, cj) = (j as f64 * a).sin_cos();
            a_mat[(rx, col)] = cj;
            a_mat[(rx, col + 1)] = sj;
            a_mat[(ry, col + 2)] = cj;
            a_mat[(ry, col + 3)] = sj;
            col += 4;
        }
        if let Some(t) = times {
            a_mat[(rx, col)] = t[k];
            a_mat[(ry, col + 1)] = t[k];
        }
    }
    let sol = lsq::solve(a_mat, y)?;
    let params: Vec<f64> = sol.x.iter().copied().collect();
    Ok(AzimuthFit {
        tilt: [-params[2], -params[3]],
        center: [params[0], params[1]],
        extra: params[4..].to_vec(),
        names,
        sigma_unit: sol.sigma_unit,
        cov_unit: sol.cov_unit,
        cond: sol.cond,
        rms: sol.rms,
        residuals: sol.residuals.chunks(2).map(|r| [r[0], r[1]]).collect(),
        params,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use shaftcal_sim::model::observe::AzimuthMirrorTruth;
    use shaftcal_sim::model::rot::{as_to_rad, rad_to_as};

    fn uniform(n: usize) -> Vec<f64> {
        (0..n)
            .map(|k| 2.0 * std::f64::consts::PI * k as f64 / n as f64)
            .collect()
    }

    fn readings_as(truth: &AzimuthMirrorTruth, angles: &[f64]) -> Vec<[f64; 2]> {
        angles
            .iter()
            .map(|&a| truth.reading(a).map(rad_to_as))
            .collect()
    }

    #[test]
    fn uniform_circle_is_perfectly_conditioned() {
        // docs/method/error-model.md §8.1: N uniform positions give AᵀA = N I, cond 1, σ = 1/√N.
        let angles = uniform(12);
        let fit = fit_azimuth_tilt(
            &angles,
            &[[0.0, 0.0]; 12],
            None,
            AzimuthFitOptions::default(),
        )
        .unwrap();
        assert!((fit.cond - 1.0).abs() < 1e-9);
        for s in &fit.sigma_unit {
            assert!((s - 1.0 / 12f64.sqrt()).abs() < 1e-12);
        }
    }

    #[test]
    fn partial_arc_degrades_as_stated() {
        // §8.1: 12 positions over a 90° arc give 0.61σ (cond 4.0), a 30° arc 1.77σ (cond 12).
        let arc = |deg: f64| -> Vec<f64> {
            (0..12)
                .map(|k| (deg * k as f64 / 11.0).to_radians())
                .collect()
        };
        for (deg, sigma, cond) in [(90.0, 0.61, 4.0), (30.0, 1.77, 12.0)] {
            let fit = fit_azimuth_tilt(
                &arc(deg),
                &[[0.0, 0.0]; 12],
                None,
                AzimuthFitOptions::default(),
            )
            .unwrap();
            let s_r = fit.sigma_unit[2].max(fit.sigma_unit[3]);
            assert!((s_r - sigma).abs() < 0.02, "{deg}°: σ {s_r}");
            assert!(
                (fit.cond - cond).abs() / cond < 0.1,
                "{deg}°: cond {}",
                fit.cond
            );
        }
    }

    #[test]
    fn harmonics_beyond_nyquist_are_refused() {
        let angles = uniform(6);
        let opts = AzimuthFitOptions {
            n_harmonics: 4,
            ..Default::default()
        };
        let err = fit_azimuth_tilt(&angles, &[[0.0, 0.0]; 6], None, opts).unwrap_err();
        assert!(matches!(
            err,
            FitError::Singular { .. } | FitError::TooFewObservations { .. }
        ));
    }

    #[test]
    fn drift_is_orthogonal_to_the_harmonics_forward_and_back() {
        // §8.1: forward plus backward passes visit each angle at t and T − t, so a linear drift
        // does not bias the tilt.
        let fwd = uniform(12);
        let angles: Vec<f64> = fwd.iter().chain(fwd.iter().rev()).copied().collect();
        let times: Vec<f64> = (0..24).map(|k| k as f64).collect();
        let truth = AzimuthMirrorTruth {
            tilt: [as_to_rad(6.0), as_to_rad(-2.0)],
            ..Default::default()
        };
        let mut u = readings_as(&truth, &angles);
        for (k, r) in u.iter_mut().enumerate() {
            r[0] += 0.1 * k as f64;
            r[1] += 0.05 * k as f64;
        }
        let no_drift = fit_azimuth_tilt(&angles, &u, None, AzimuthFitOptions::default()).unwrap();
        assert!((no_drift.tilt[0] - 6.0).abs() < 1e-3 && (no_drift.tilt[1] + 2.0).abs() < 1e-3);
        let with_drift = fit_azimuth_tilt(
            &angles,
            &u,
            Some(&times),
            AzimuthFitOptions {
                drift: true,
                ..Default::default()
            },
        )
        .unwrap();
        assert!((with_drift.extra[0] - 0.1).abs() < 1e-6);
        assert!((with_drift.extra[1] - 0.05).abs() < 1e-6);
        // Forward only, the same drift biases an unmodelled fit.
        let fwd_u = &u[..12];
        let biased = fit_azimuth_tilt(&fwd, fwd_u, None, AzimuthFitOptions::default()).unwrap();
        assert!((biased.tilt[0] - 6.0).abs() > 0.05);
    }

    proptest! {
        /// Noise-free synthetic sweeps are recovered: tilt, centre, retrograde-free harmonics.
        #[test]
        fn recovers_noise_free_sweeps(
            t in prop::array::uniform2(-30.0f64..30.0),
            mirror in prop::array::uniform2(-60.0f64..60.0),
            zero in prop::array::uniform2(-100.0f64..100.0),
            h2 in prop::array::uniform4(-2.0f64..2.0),
            h3 in prop::array::uniform4(-2.0f64..2.0),
            n in 12usize..40,
        ) {
            let truth = AzimuthMirrorTruth {
                tilt: t.map(as_to_rad),
                mirror: mirror.map(as_to_rad),
                zero: zero.map(as_to_rad),
                harmonics: vec![(2, h2.map(as_to_rad)), (3, h3.map(as_to_rad))],
            };
            let angles = uniform(n);
            let u = readings_as(&truth, &angles);
            let opts = AzimuthFitOptions { n_harmonics: 3, ..Default::default() };
            let fit = fit_azimuth_tilt(&angles, &u, None, opts).unwrap();
            // −r = t − μ; c = z0 + t (to first order: residual terms are O(ε²) ≈ 1e-3").
            prop_assert!((fit.tilt[0] - (t[0] - mirror[0])).abs() < 0.02);
            prop_assert!((fit.tilt[1] - (t[1] - mirror[1])).abs() < 0.02);
            prop_assert!((fit.center[0] - (zero[0] + t[0])).abs() < 0.02);
            prop_assert!((fit.center[1] - (zero[1] + t[1])).abs() < 0.02);
            for (got, want) in fit.extra[0..4].iter().zip(&h2) {
                prop_assert!((got - want).abs() < 0.02);
            }
            prop_assert!(fit.rms < 0.02);
        }
    }
}
