//! V4: the transfer errors predicted after compensation, from the covariance of the estimates
//! (docs/method/uncertainty.md §6).
//!
//! After compensation the unit's residual parameters are the estimation errors, `truth − estimate`.
//! Their state of knowledge is centred on zero with the estimates' covariance; where that rests
//! on `ν` degrees of freedom, a multivariate Student t with `ν` (a normal draw scaled by
//! `sqrt(ν / χ²_ν)`), so that an estimated σ is not taken as known. Each group (the three tilts,
//! the three offsets) is drawn with its full covariance; groups are independent. The worst
//! heading and level transfer errors over the paper's sweep are taken per draw; the requirement
//! is their 99.73 % quantile. The repeat difference of the offsets (V2) does not enter: it is a
//! consistency check, not a bias.

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{ChiSquared, Distribution, StandardNormal};
use serde::Serialize;
use shaftcal_sim::model::chain::ParamsArcsec;

use super::estimate::Estimate2;
use super::uncertainty::{Dof, Quantity, Source};
use crate::budget::monte_carlo::{self, MonteCarlo};
use crate::budget::{BudgetConfig, MonteCarloConfig, SigmaArcsec};

/// A group of jointly drawn parameters: covariance (arcsec²) and degrees of freedom.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// Covariance, arcsec².
    pub cov_as2: Vec<Vec<f64>>,
    /// Degrees of freedom (`null`: infinite).
    pub dof: Dof,
}

impl Group {
    /// The group of a two-component estimate.
    pub fn of(e: &Estimate2) -> Self {
        Group {
            cov_as2: e.cov_as2.iter().map(|r| r.to_vec()).collect(),
            dof: e.dof,
        }
    }

    fn factor(&self) -> DMatrix<f64> {
        let n = self.cov_as2.len();
        let c = DMatrix::from_fn(n, n, |i, j| self.cov_as2[i][j]);
        // A zero (noise-free) or singular covariance: factor its eigen-decomposition instead.
        match c.clone().cholesky() {
            Some(ch) => ch.l(),
            None => {
                let eig = c.symmetric_eigen();
                let sq = eig.eigenvalues.map(|v| v.max(0.0).sqrt());
                &eig.eigenvectors * DMatrix::from_diagonal(&sq)
            }
        }
    }
}

/// The compensated unit's residuals, jointly drawn.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Residuals {
    /// INS azimuth tilt (t1, t2).
    pub eps_beta: Group,
    /// Star azimuth tilt (t1, t2).
    pub eps_gamma: Group,
    /// Pitch tilt (κ, i).
    pub eps_theta: Group,
    /// Offsets (ρx, ρy, ΔH_z), arcsec: they enter the chain as the star mount's residual.
    pub offsets: Group,
}

/// V4's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Prediction {
    /// The per-component 1-sigma of the residuals drawn (the diagonal of their covariance).
    pub sigma: SigmaArcsec,
    /// The jointly drawn residuals (covariances and degrees of freedom).
    pub residuals: Residuals,
    /// Monte Carlo of the compensated unit.
    pub compensated: MonteCarlo,
    /// The 99.73 % quantile of the worst heading error CNS → INS over the sweep, with the
    /// Monte Carlo's standard uncertainty of that quantile.
    pub heading_p99_73: Quantity,
    /// The same for the worst level error INS → CNS.
    pub level_p99_73: Quantity,
    /// The budget of the unit as estimated, uncompensated.
    pub uncompensated: crate::budget::Budget,
}

/// Draws of the Monte Carlo (fixed, seeded: the evaluation is a pure function of the data).
pub const DRAWS: usize = 4000;

fn draw_group(g: &Group, l: &DMatrix<f64>, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let n = l.nrows();
    let z = DVector::from_fn(n, |_, _| StandardNormal.sample(rng));
    let scale = match g.dof {
        Some(nu) if nu.is_finite() && nu > 0.0 => {
            ChiSquared::new(nu).map_or(1.0, |c| (nu / c.sample(rng)).sqrt())
        }
        _ => 1.0,
    };
    (l * z * scale).iter().copied().collect()
}

/// The standard uncertainty of the `p` quantile of `sorted` (ascending) from the binomial
/// spread of its rank: half the distance between the ranks `N p ± sqrt(N p (1 − p))`.
fn quantile_u(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len() as f64;
    if sorted.is_empty() {
        return f64::NAN;
    }
    let s = (n * p * (1.0 - p)).sqrt();
    let at = |r: f64| sorted[(r.round().max(1.0) as usize).min(sorted.len()) - 1];
    0.5 * (at(n * p + s) - at(n * p - s))
}

/// Predict the compensated unit's transfer errors. `calib` are the estimated offsets
/// `[ρx as, ρy as, ΔH_z deg]`; the estimates give the values (for the uncompensated budget).
pub fn predict(
    residuals: Residuals,
    calib: [f64; 3],
    estimates: [&Estimate2; 3],
    threads: usize,
) -> Prediction {
    let groups = [
        &residuals.eps_beta,
        &residuals.eps_gamma,
        &residuals.eps_theta,
        &residuals.offsets,
    ];
    let factors: Vec<DMatrix<f64>> = groups.iter().map(|g| g.factor()).collect();
    let diag = |g: &Group| -> Vec<f64> {
        (0..g.cov_as2.len())
            .map(|i| g.cov_as2[i][i].sqrt())
            .collect()
    };
    let d2 = |g: &Group| {
        let d = diag(g);
        [d[0], d[1]]
    };
    let d3 = diag(&residuals.offsets);
    let sigma = SigmaArcsec {
        eps_beta_as: d2(&residuals.eps_beta),
        eps_gamma_as: d2(&residuals.eps_gamma),
        eps_theta_as: d2(&residuals.eps_theta),
        mount_ins_as: [0.0; 3],
        mount_star_as: [d3[0], d3[1], d3[2]],
    };
    let mut budget_cfg = BudgetConfig {
        params: ParamsArcsec {
            calib,
            ..Default::default()
        },
        monte_carlo: MonteCarloConfig {
            draws: DRAWS,
            seed: 1,
            sigma,
            centered_on_params: false,
            bins: 30,
        },
        ..Default::default()
    };
    let draw = |index: u64| -> ParamsArcsec {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        rng.set_stream(index);
        let mut x: Vec<Vec<f64>> = groups
            .iter()
            .zip(&factors)
            .map(|(g, l)| draw_group(g, l, &mut rng))
            .collect();
        let off = x.pop().unwrap_or_default();
        let two = |v: &Vec<f64>| [v[0], v[1]];
        ParamsArcsec {
            eps_beta_as: two(&x[0]),
            eps_gamma_as: two(&x[1]),
            eps_theta_as: two(&x[2]),
            mount_ins_as: [0.0; 3],
            mount_star_as: [off[0], off[1], off[2]],
            calib,
        }
    };
    let compensated = monte_carlo::run_with(&budget_cfg, threads, draw);
    let q = |samples: &[f64], value: f64| {
        let mut v = samples.to_vec();
        v.sort_by(f64::total_cmp);
        Quantity::new(value, quantile_u(&v, 0.9973), None, Source::Combined)
    };
    let heading_p99_73 = q(
        &compensated.heading_samples,
        compensated.heading_to_ins.p99_73,
    );
    let level_p99_73 = q(&compensated.level_samples, compensated.level_to_star.p99_73);
    budget_cfg.params = ParamsArcsec {
        eps_beta_as: estimates[0].value_as,
        eps_gamma_as: estimates[1].value_as,
        eps_theta_as: estimates[2].value_as,
        calib,
        ..Default::default()
    };
    let uncompensated = crate::budget::compute(&budget_cfg);
    Prediction {
        sigma,
        residuals,
        compensated,
        heading_p99_73,
        level_p99_73,
        uncompensated,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn est(s: f64, dof: Dof) -> Estimate2 {
        Estimate2::new([0.0, 0.0], [[s * s, 0.0], [0.0, s * s]], dof, Source::Data)
    }

    fn residuals(s: f64, dof: Dof) -> Residuals {
        let e = est(s, dof);
        Residuals {
            eps_beta: Group::of(&e),
            eps_gamma: Group::of(&e),
            eps_theta: Group::of(&e),
            offsets: Group {
                cov_as2: vec![vec![0.0; 3]; 3],
                dof: None,
            },
        }
    }

    #[test]
    fn noise_free_estimates_predict_zero_and_few_dof_widen_the_prediction() {
        let e = est(0.0, None);
        let p = predict(residuals(0.0, None), [0.0; 3], [&e, &e, &e], 2);
        assert!(
            p.heading_p99_73.value.abs() < 1e-9,
            "{:?}",
            p.heading_p99_73
        );
        let known = predict(residuals(1.0, None), [0.0; 3], [&e, &e, &e], 2);
        let few = predict(residuals(1.0, Some(4.0)), [0.0; 3], [&e, &e, &e], 2);
        assert!(known.heading_p99_73.value > 1.0);
        assert!(
            few.heading_p99_73.value > 1.2 * known.heading_p99_73.value,
            "{} vs {}",
            few.heading_p99_73.value,
            known.heading_p99_73.value
        );
        assert!(known.heading_p99_73.u > 0.0 && known.heading_p99_73.u < 0.5);
    }
}
