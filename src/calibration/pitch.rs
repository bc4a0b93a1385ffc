//! Pitch shaft: a level theodolite reads the azimuth of the boresight normal while θ is swept
//! (docs/method/error-model.md §8.2).
//!
//! `A_f(θ_k) = A0′ + f (κ sec θ_k + i tan θ_k) [+ v tan θ_k] + ν_k`, with face `f = +1`
//! (γ = 0, pitch θ) or `f = −1` (γ = 180°, pitch 180° − θ, the same pointing). One face gives
//! `A0′`, `κ` and `i + v` only (reported as `i`); both faces separate `i` and `v`.

use nalgebra::{DMatrix, DVector};
use shaftcal_sim::model::rot::wrap_deg;

use super::{FitError, lsq};

/// The result of a pitch-axis fit.
#[derive(Debug, Clone, PartialEq)]
pub struct PitchFit {
    /// `A0′ = A0 − κ`, degrees in (−180°, 180°].
    pub a0p_deg: f64,
    /// Collimation-type tilt κ, arcsec.
    pub kappa_as: f64,
    /// Trunnion tilt `i`, arcsec (with one face: `i + v`).
    pub i_as: f64,
    /// Base tilt term `v`, arcsec; `None` with one face.
    pub v_as: Option<f64>,
    /// Standard deviation per unit of reading noise, in the order `A0′, κ, i, (v)`.
    pub sigma_unit: Vec<f64>,
    /// Condition number of the design.
    pub cond: f64,
    /// RMS of the residuals, arcsec.
    pub rms_as: f64,
    /// Residuals per reading, arcsec.
    pub residuals_as: Vec<f64>,
}

/// Fit the pitch-axis model to azimuth readings (degrees) at pitches `thetas` (radians) on
/// `faces` (+1 / −1).
pub fn fit_pitch_axis(
    thetas: &[f64],
    faces: &[i8],
    az_readings_deg: &[f64],
) -> Result<PitchFit, FitError> {
    let n = thetas.len();
    for (what, len) in [
        ("faces", faces.len()),
        ("az_readings_deg", az_readings_deg.len()),
    ] {
        if len != n {
            return Err(FitError::LengthMismatch {
                what,
                expected: n,
                got: len,
            });
        }
    }
    if let Some(k) = faces.iter().position(|f| *f != 1 && *f != -1) {
        return Err(FitError::BadInput {
            what: format!("faces[{k}]"),
            why: format!("is {}, must be +1 or -1", faces[k]),
        });
    }
    if let Some(k) = thetas
        .iter()
        .position(|t| !t.is_finite() || t.cos().abs() < 1e-6)
    {
        return Err(FitError::BadInput {
            what: format!("thetas_deg[{k}]"),
            why: "must be finite and away from ±90° (sec and tan are singular there)".into(),
        });
    }
    if let Some(k) = az_readings_deg.iter().position(|a| !a.is_finite()) {
        return Err(FitError::NonFinite { row: k });
    }
    if n == 0 {
        return Err(FitError::TooFewObservations { needed: 3, got: 0 });
    }
    let both_faces = faces.contains(&1) && faces.contains(&-1);
    let p = if both_faces { 4 } else { 3 };
    // Unwrap relative to the first reading and work in arcseconds.
    let base = az_readings_deg[0];
    let mut a_mat = DMatrix::<f64>::zeros(n, p);
    let mut y = DVector::<f64>::zeros(n);
    for k in 0..n {
        let f = f64::from(faces[k]);
        let (sec, tan) = (1.0 / thetas[k].cos(), thetas[k].tan());
        a_mat[(k, 0)] = 1.0;
        a_mat[(k, 1)] = f * sec;
        a_mat[(k, 2)] = f * tan;
        if both_faces {
            a_mat[(k, 3)] = tan;
        }
        y[k] = wrap_deg(az_readings_deg[k] - base) * 3600.0;
    }
    let sol = lsq::solve(a_mat, y)?;
    Ok(PitchFit {
        a0p_deg: wrap_deg(base + sol.x[0] / 3600.0),
        kappa_as: sol.x[1],
        i_as: sol.x[2],
        v_as: both_faces.then(|| sol.x[3]),
        sigma_unit: sol.sigma_unit,
        cond: sol.cond,
        rms_as: sol.rms,
        residuals_as: sol.residuals,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use shaftcal_sim::model::observe::PitchAxisTruth;
    use shaftcal_sim::model::rot::as_to_rad;

    fn nine() -> Vec<f64> {
        (0..9)
            .map(|k| (-80.0 + 20.0 * k as f64).to_radians())
            .collect()
    }

    #[test]
    fn design_figures_of_section_8_2() {
        // Nine points in ±80°: one face σ_i = 0.12, σ_κ = 0.18, σ_A0′ = 0.54;
        // two faces σ_i = 0.083, σ_κ = 0.079, σ_v = 0.083.
        let th = nine();
        let one = fit_pitch_axis(&th, &[1; 9], &[0.0; 9]).unwrap();
        assert!(
            (one.sigma_unit[0] - 0.54).abs() < 0.01,
            "{:?}",
            one.sigma_unit
        );
        assert!((one.sigma_unit[1] - 0.18).abs() < 0.01);
        assert!((one.sigma_unit[2] - 0.12).abs() < 0.01);
        let th2: Vec<f64> = th.iter().chain(&th).copied().collect();
        let faces: Vec<i8> = [1; 9].into_iter().chain([-1; 9]).collect();
        let two = fit_pitch_axis(&th2, &faces, &[0.0; 18]).unwrap();
        assert!(
            (two.sigma_unit[1] - 0.079).abs() < 0.005,
            "{:?}",
            two.sigma_unit
        );
        assert!((two.sigma_unit[2] - 0.083).abs() < 0.005);
        assert!((two.sigma_unit[3] - 0.083).abs() < 0.005);
    }

    #[test]
    fn bad_face_is_named() {
        let err = fit_pitch_axis(&[0.1, 0.2, 0.3], &[1, 0, 1], &[0.0; 3]).unwrap_err();
        assert!(err.to_string().contains("faces[1]"), "{err}");
    }

    proptest! {
        /// Noise-free sweeps on both faces recover κ, i and the base-tilt term; the wrap of A0
        /// through ±180° is handled.
        #[test]
        fn recovers_noise_free_two_face_sweeps(
            kappa in -30.0f64..30.0, i in -30.0f64..30.0,
            vx in -30.0f64..30.0, vy in -30.0f64..30.0,
            a0 in -180.0f64..180.0,
        ) {
            let truth = PitchAxisTruth {
                kappa: as_to_rad(kappa), i: as_to_rad(i), a0_deg: a0,
                base_tilt: [as_to_rad(vx), as_to_rad(vy)],
            };
            let th = nine();
            let mut thetas = vec![];
            let mut faces = vec![];
            let mut az = vec![];
            for f in [1i8, -1] {
                for &t in &th {
                    thetas.push(t);
                    faces.push(f);
                    az.push(truth.reading_deg(t, f));
                }
            }
            let fit = fit_pitch_axis(&thetas, &faces, &az).unwrap();
            prop_assert!((fit.kappa_as - kappa).abs() < 0.05, "kappa {} vs {}", fit.kappa_as, kappa);
            prop_assert!((fit.i_as - i).abs() < 0.05, "i {} vs {}", fit.i_as, i);
            // The base tilt about the boresight (roll, v_x) tilts the pitch plane: v = v_x; a
            // tilt about the pitch axis (v_y) only moves the pitch zero.
            prop_assert!((fit.v_as.unwrap() - vx).abs() < 0.05, "v {:?} vs {}", fit.v_as, vx);
            prop_assert!((wrap_deg(fit.a0p_deg - (a0 - kappa / 3600.0)) * 3600.0).abs() < 0.05);
            // What the first-order model leaves: products of two 30" errors times tan² 80°.
            prop_assert!(fit.rms_as < 0.3, "rms {}", fit.rms_as);
        }
    }
}
