//! Linear least squares by SVD, with the diagnostics the estimators report: the standard deviation
//! of each parameter per unit of reading noise, the 2-norm condition number and the residual RMS.

use nalgebra::{DMatrix, DVector};

use super::FitError;

/// The solution of `A x ≈ y` and its diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub struct LsqSolution {
    /// The parameters.
    pub x: DVector<f64>,
    /// `sqrt(diag((AᵀA)⁻¹))`: the standard deviation of each parameter per unit of noise.
    pub sigma_unit: Vec<f64>,
    /// `(AᵀA)⁻¹`, the unit-noise covariance.
    pub cov_unit: DMatrix<f64>,
    /// Largest over smallest singular value of `A`.
    pub cond: f64,
    /// Residuals `y − A x`, in row order.
    pub residuals: Vec<f64>,
    /// RMS of the residuals.
    pub rms: f64,
}

/// Below this ratio of smallest to largest singular value the design is treated as singular: the
/// parameters are not identifiable from these positions.
const RCOND_MIN: f64 = 1e-10;

/// Solve `A x ≈ y` in the least-squares sense.
pub fn solve(a: DMatrix<f64>, y: DVector<f64>) -> Result<LsqSolution, FitError> {
    let (rows, cols) = a.shape();
    if rows < cols {
        return Err(FitError::TooFewObservations {
            needed: cols,
            got: rows,
        });
    }
    if let Some(row) = y.iter().position(|v| !v.is_finite()) {
        return Err(FitError::NonFinite { row });
    }
    let svd = a.clone().svd(true, true);
    let s = &svd.singular_values;
    let smax = s.max();
    let smin = s.min();
    if !(smin > RCOND_MIN * smax) {
        return Err(FitError::Singular {
            cond: if smin > 0.0 {
                smax / smin
            } else {
                f64::INFINITY
            },
        });
    }
    let (u, v_t) = match (&svd.u, &svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t),
        _ => return Err(FitError::Singular { cond: f64::NAN }),
    };
    let s_inv = DVector::from_iterator(cols, s.iter().map(|v| 1.0 / v));
    let x = v_t.transpose() * (u.transpose() * &y).component_mul(&s_inv);
    let v = v_t.transpose();
    let s_inv2 = DMatrix::from_diagonal(&s_inv.map(|v| v * v));
    let cov_unit = &v * s_inv2 * v.transpose();
    let sigma_unit = (0..cols).map(|k| cov_unit[(k, k)].sqrt()).collect();
    let r = &y - &a * &x;
    let rms = (r.norm_squared() / rows as f64).sqrt();
    Ok(LsqSolution {
        x,
        sigma_unit,
        cov_unit,
        cond: smax / smin,
        residuals: r.iter().copied().collect(),
        rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_line() {
        let a = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.0]);
        let y = DVector::from_vec(vec![1.0, 3.0, 5.0, 7.0]);
        let s = solve(a, y).unwrap();
        assert!((s.x[0] - 1.0).abs() < 1e-12 && (s.x[1] - 2.0).abs() < 1e-12);
        assert!(s.rms < 1e-12);
        // Var(slope) = 1 / Σ(x − x̄)² = 1/5.
        assert!((s.sigma_unit[1] - (0.2f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn singular_design_is_refused() {
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 2.0, 4.0, 3.0, 6.0]);
        let y = DVector::from_vec(vec![1.0, 2.0, 3.0]);
        assert!(matches!(solve(a, y), Err(FitError::Singular { .. })));
    }

    #[test]
    fn underdetermined_is_refused() {
        let a = DMatrix::from_row_slice(1, 2, &[1.0, 2.0]);
        let y = DVector::from_vec(vec![1.0]);
        assert!(matches!(
            solve(a, y),
            Err(FitError::TooFewObservations { needed: 2, got: 1 })
        ));
    }
}
