//! Shaft-tilt estimation from the sweeps (docs/method/bench-layout.md §3 steps 6–8): the circle fits of
//! docs/method/error-model.md §8.1 with a stated outlier rule, and the mapping of the fitted cone onto the
//! model parameters with standard deviations from the a-posteriori reading noise.

use serde::Serialize;
use shaftcal_sim::model::rot::{AS_PER_RAD, rad_to_as};

use super::reduce::r2;
use super::uncertainty::{Dof, Quantity, Source};
use crate::calibration::{AzimuthFit, AzimuthFitOptions, FitError, fit_azimuth_tilt};

/// A sweep fitted with the circle model `u(a) = c + R2(a) r + d t`, outliers removed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CircleFit {
    /// `c`, arcsec.
    pub center_as: [f64; 2],
    /// `r`, arcsec.
    pub radius_as: [f64; 2],
    /// Drift rate per station, arcsec.
    pub drift_as: [f64; 2],
    /// Covariance of `r`, arcsec².
    pub cov_r_as2: [[f64; 2]; 2],
    /// 1-sigma of `c`, arcsec.
    pub sigma_center_as: [f64; 2],
    /// A-posteriori noise of one reading component, arcsec.
    pub sigma_reading_as: f64,
    /// Degrees of freedom of `sigma_reading_as` (and of every σ from this fit): readings
    /// components used minus parameters, `2 n − 6`.
    pub dof: f64,
    /// RMS of the residuals of the positions kept, arcsec.
    pub rms_as: f64,
    /// Condition number of the design.
    pub cond: f64,
    /// Positions used.
    pub n_used: usize,
    /// Positions rejected by the outlier rule, with their residuals (arcsec).
    pub rejected: Vec<Rejected>,
    /// Residuals per position (arcsec), NaN for rejected positions.
    pub residuals_as: Vec<[f64; 2]>,
    /// All parameters `c, r, d` (arcsec), for predictions.
    #[serde(skip)]
    params: Vec<f64>,
    /// Their covariance per unit noise.
    #[serde(skip)]
    cov_unit: nalgebra::DMatrix<f64>,
}

impl CircleFit {
    /// The predicted reading (arcsec) at shaft angle `a` (radians) and station index `t`, with the
    /// standard deviation of a new reading's residual against it,
    /// `s · sqrt(1 + xᵀ (AᵀA)⁻¹ x)` per component.
    pub fn predict(&self, a: f64, t: f64) -> ([f64; 2], [f64; 2]) {
        let (s, c) = a.sin_cos();
        let rows = [[1.0, 0.0, c, -s, t, 0.0], [0.0, 1.0, s, c, 0.0, t]];
        let mut value = [0.0; 2];
        let mut sigma = [0.0; 2];
        for (k, row) in rows.iter().enumerate() {
            let x = nalgebra::DVector::from_row_slice(row);
            value[k] = row.iter().zip(&self.params).map(|(a, b)| a * b).sum();
            let q = (x.transpose() * &self.cov_unit * &x)[(0, 0)];
            sigma[k] = self.sigma_reading_as * (1.0 + q).sqrt();
        }
        (value, sigma)
    }
}

/// A rejected reading.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rejected {
    /// Index in the sweep.
    pub index: usize,
    /// Its residual in the first fit, arcsec.
    pub residual_as: [f64; 2],
    /// The threshold it exceeded, arcsec.
    pub threshold_as: f64,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Fit a sweep (angles in radians, readings in radians) with the circle model plus a linear drift
/// over the station index. Outlier rule: a position with a residual component beyond
/// `outlier_sigmas` robust sigmas (1.4826 × MAD of all residual components) is rejected and the
/// fit repeated once without it.
pub fn circle_fit(
    angles: &[f64],
    readings: &[[f64; 2]],
    outlier_sigmas: f64,
) -> Result<CircleFit, FitError> {
    let u_as: Vec<[f64; 2]> = readings.iter().map(|u| u.map(rad_to_as)).collect();
    let times: Vec<f64> = (0..angles.len()).map(|k| k as f64).collect();
    let opts = AzimuthFitOptions {
        n_harmonics: 1,
        retrograde: false,
        drift: true,
    };
    let first = fit_azimuth_tilt(angles, &u_as, Some(&times), opts)?;
    let mut comps: Vec<f64> = first.residuals.iter().flatten().map(|r| r.abs()).collect();
    let robust = 1.4826 * median(&mut comps);
    // A floor keeps noise-free simulations from rejecting rounding-level residuals.
    let threshold = outlier_sigmas * robust.max(1e-3);
    let rejected: Vec<Rejected> = first
        .residuals
        .iter()
        .enumerate()
        .filter(|(_, r)| r[0].abs() > threshold || r[1].abs() > threshold)
        .map(|(index, r)| Rejected {
            index,
            residual_as: *r,
            threshold_as: threshold,
        })
        .collect();
    let (fit, kept): (AzimuthFit, Vec<usize>) = if rejected.is_empty() {
        (first, (0..angles.len()).collect())
    } else {
        let kept: Vec<usize> = (0..angles.len())
            .filter(|k| !rejected.iter().any(|r| r.index == *k))
            .collect();
        let a: Vec<f64> = kept.iter().map(|&k| angles[k]).collect();
        let u: Vec<[f64; 2]> = kept.iter().map(|&k| u_as[k]).collect();
        let t: Vec<f64> = kept.iter().map(|&k| times[k]).collect();
        (fit_azimuth_tilt(&a, &u, Some(&t), opts)?, kept)
    };
    let m = 2 * kept.len();
    let p = fit.params.len();
    let ssr: f64 = fit.residuals.iter().flatten().map(|r| r * r).sum();
    let s = (ssr / (m.saturating_sub(p)).max(1) as f64).sqrt();
    let mut residuals_as = vec![[f64::NAN; 2]; angles.len()];
    for (j, &k) in kept.iter().enumerate() {
        residuals_as[k] = fit.residuals[j];
    }
    let c = &fit.cov_unit;
    Ok(CircleFit {
        center_as: fit.center,
        radius_as: [fit.params[2], fit.params[3]],
        drift_as: [fit.params[4], fit.params[5]],
        cov_r_as2: [
            [s * s * c[(2, 2)], s * s * c[(2, 3)]],
            [s * s * c[(3, 2)], s * s * c[(3, 3)]],
        ],
        sigma_center_as: [s * fit.sigma_unit[0], s * fit.sigma_unit[1]],
        sigma_reading_as: s,
        dof: m.saturating_sub(p) as f64,
        rms_as: fit.rms,
        cond: fit.cond,
        n_used: kept.len(),
        rejected,
        residuals_as,
        params: fit.params.clone(),
        cov_unit: fit.cov_unit.clone(),
    })
}

/// A two-component estimate with its covariance, arcsec.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate2 {
    /// Value.
    pub value_as: [f64; 2],
    /// 1-sigma per component (standard uncertainty).
    pub sigma_as: [f64; 2],
    /// Covariance, arcsec².
    pub cov_as2: [[f64; 2]; 2],
    /// Degrees of freedom of the covariance (`null`: infinite, a configured σ).
    pub dof: Dof,
    /// Where the covariance comes from.
    pub source: Source,
}

impl Estimate2 {
    /// An estimate from its value and covariance.
    pub fn new(value_as: [f64; 2], cov_as2: [[f64; 2]; 2], dof: Dof, source: Source) -> Self {
        Estimate2 {
            value_as,
            sigma_as: [cov_as2[0][0].sqrt(), cov_as2[1][1].sqrt()],
            cov_as2,
            dof,
            source,
        }
    }

    /// Magnitude of the value.
    pub fn magnitude_as(&self) -> f64 {
        self.value_as[0].hypot(self.value_as[1])
    }

    /// The magnitude with its standard uncertainty, linearised: `u² = tᵀ Σ t / |t|²`; below
    /// three sigma of magnitude (where the linearisation fails) the larger component sigma.
    pub fn magnitude(&self) -> Quantity {
        let m = self.magnitude_as();
        let largest = self.sigma_as[0].max(self.sigma_as[1]);
        let u = if m > 3.0 * largest {
            let t = self.value_as;
            let c = self.cov_as2;
            ((t[0] * t[0] * c[0][0] + 2.0 * t[0] * t[1] * c[0][1] + t[1] * t[1] * c[1][1])
                / (m * m))
                .sqrt()
        } else {
            largest
        };
        Quantity::new(m, u, self.dof, self.source)
    }
}

/// `−R2(−ψ) r + μ` and its covariance: the shaft tilt from the fitted cone of an azimuth sweep
/// with heading `psi` of the frame the readings are taken in (steps 6, 7).
pub fn azimuth_tilt(fit: &CircleFit, psi: f64, mu_as: [f64; 2]) -> Estimate2 {
    let rr = r2(-psi, fit.radius_as);
    let (s, c) = (-psi).sin_cos();
    let rot = [[c, -s], [s, c]];
    let cov = rotate_cov(&rot, &fit.cov_r_as2);
    Estimate2::new(
        [mu_as[0] - rr[0], mu_as[1] - rr[1]],
        cov,
        Some(fit.dof),
        Source::Data,
    )
}

/// `(κ, i)` from the end-face sweep of step 8: `î = −r̂_1`, `κ̂ = σ_xy − r̂_2`.
pub fn pitch_tilt(fit: &CircleFit, sigma_xy_as: f64) -> Estimate2 {
    let c = fit.cov_r_as2;
    // (κ, i) = (σ − r2, −r1): a swap with sign changes; the covariance swaps accordingly.
    let cov = [[c[1][1], c[1][0]], [c[0][1], c[0][0]]];
    Estimate2::new(
        [sigma_xy_as - fit.radius_as[1], -fit.radius_as[0]],
        cov,
        Some(fit.dof),
        Source::Data,
    )
}

/// `R C Rᵀ` for a 2×2 rotation `r`.
pub fn rotate_cov(r: &[[f64; 2]; 2], c: &[[f64; 2]; 2]) -> [[f64; 2]; 2] {
    let mut out = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            for k in 0..2 {
                for l in 0..2 {
                    out[i][j] += r[i][k] * c[k][l] * r[j][l];
                }
            }
        }
    }
    out
}

/// Radians to arcsec for a pair.
pub fn as2(v: [f64; 2]) -> [f64; 2] {
    [v[0] * AS_PER_RAD, v[1] * AS_PER_RAD]
}

#[cfg(test)]
mod tests {
    use super::*;
    use shaftcal_sim::model::rot::as_to_rad;

    fn sweep() -> Vec<f64> {
        let fwd: Vec<f64> = (0..24).map(|k| (15.0 * k as f64).to_radians()).collect();
        fwd.iter().chain(fwd.iter().rev()).copied().collect()
    }

    #[test]
    fn rejects_a_gross_reading_and_recovers_the_cone() {
        let angles = sweep();
        let r = [as_to_rad(3.0), as_to_rad(-4.0)];
        let mut u: Vec<[f64; 2]> = angles
            .iter()
            .enumerate()
            .map(|(k, &a)| {
                let rr = r2(a, r);
                // A little deterministic "noise" so the robust sigma is not zero.
                let n = as_to_rad(0.3 * ((k * 7919) % 13) as f64 / 13.0 - 0.15);
                [as_to_rad(10.0) + rr[0] + n, as_to_rad(-5.0) + rr[1] - n]
            })
            .collect();
        u[17][0] += as_to_rad(25.0);
        let fit = circle_fit(&angles, &u, 5.0).unwrap();
        assert_eq!(fit.rejected.len(), 1);
        assert_eq!(fit.rejected[0].index, 17);
        assert_eq!(fit.n_used, 47);
        assert!((fit.radius_as[0] - 3.0).abs() < 0.05 && (fit.radius_as[1] + 4.0).abs() < 0.05);
        assert!(fit.residuals_as[17][0].is_nan());
        // The tilt with ψ = 0 and μ = 0 is −r.
        let t = azimuth_tilt(&fit, 0.0, [0.0, 0.0]);
        assert!((t.value_as[0] + 3.0).abs() < 0.05 && (t.value_as[1] - 4.0).abs() < 0.05);
        assert!(t.sigma_as[0] > 0.0 && t.sigma_as[0] < 0.1);
    }

    #[test]
    fn clean_sweep_rejects_nothing() {
        let angles = sweep();
        let u: Vec<[f64; 2]> = angles
            .iter()
            .map(|&a| r2(a, [as_to_rad(1.0), 0.0]))
            .collect();
        let fit = circle_fit(&angles, &u, 5.0).unwrap();
        assert!(fit.rejected.is_empty());
        let (v, s) = fit.predict(0.3, 10.0);
        let want = r2(0.3, [1.0, 0.0]);
        assert!((v[0] - want[0]).abs() < 1e-6 && (v[1] - want[1]).abs() < 1e-6);
        assert!(s[0] >= fit.sigma_reading_as);
    }
}
