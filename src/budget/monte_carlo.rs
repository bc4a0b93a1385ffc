//! `shaftcal model budget --monte-carlo N`: the residuals drawn from 1-sigma values, and the
//! distribution of the worst heading and level transfer errors over the sweep.
//!
//! Draw `k` uses its own ChaCha8 stream `k` of the seed, so the result is the same for any number
//! of threads.

use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;
use shaftcal_sim::model::chain::{Carrier, Chain, ParamsArcsec, Pose};
use shaftcal_sim::model::rot::rad_to_as;

use super::config::BudgetConfig;

/// Summary statistics of one quantity over the draws, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stats {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Smallest draw.
    pub min: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 95th percentile.
    pub p95: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.73th percentile (3 sigma of a normal).
    pub p99_73: f64,
    /// Largest draw.
    pub max: f64,
}

impl Stats {
    /// Statistics of `samples` (sorted internally; nearest-rank percentiles).
    pub fn of(samples: &[f64]) -> Stats {
        let mut v: Vec<f64> = samples.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        let pct = |p: f64| -> f64 {
            if v.is_empty() {
                return f64::NAN;
            }
            let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
            v[rank.clamp(1, v.len()) - 1]
        };
        Stats {
            mean,
            std: var.sqrt(),
            min: v.first().copied().unwrap_or(f64::NAN),
            p50: pct(50.0),
            p90: pct(90.0),
            p95: pct(95.0),
            p99: pct(99.0),
            p99_73: pct(99.73),
            max: v.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// The Monte Carlo result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MonteCarlo {
    /// Number of draws.
    pub draws: usize,
    /// Seed.
    pub seed: u64,
    /// Schedule swept.
    pub schedule: String,
    /// Points per sweep.
    pub points: usize,
    /// Per draw: max |e_B,D| over the sweep (heading to the INS), arcsec.
    pub heading_to_ins: Stats,
    /// Per draw: max hypot(e_A,N, e_A,E) over the sweep (level to the star sensor), arcsec.
    pub level_to_star: Stats,
    /// Share of draws whose worst heading reaches the claim.
    pub share_heading_reaches_claim: f64,
    /// The per-draw worst headings, arcsec, in draw order.
    #[serde(skip)]
    pub heading_samples: Vec<f64>,
    /// The per-draw worst levels, arcsec, in draw order.
    #[serde(skip)]
    pub level_samples: Vec<f64>,
}

fn draw_params(cfg: &BudgetConfig, index: u64) -> ParamsArcsec {
    let mc = &cfg.monte_carlo;
    let mut rng = ChaCha8Rng::seed_from_u64(mc.seed);
    rng.set_stream(index);
    let mut n = |sigma: f64| -> f64 {
        let z: f64 = StandardNormal.sample(&mut rng);
        sigma * z
    };
    let base = if mc.centered_on_params {
        cfg.params
    } else {
        ParamsArcsec {
            calib: cfg.params.calib,
            ..Default::default()
        }
    };
    let s = &mc.sigma;
    let mut p = base;
    for k in 0..2 {
        p.eps_beta_as[k] += n(s.eps_beta_as[k]);
    }
    for k in 0..2 {
        p.eps_gamma_as[k] += n(s.eps_gamma_as[k]);
    }
    for k in 0..2 {
        p.eps_theta_as[k] += n(s.eps_theta_as[k]);
    }
    for k in 0..3 {
        p.mount_ins_as[k] += n(s.mount_ins_as[k]);
    }
    for k in 0..3 {
        p.mount_star_as[k] += n(s.mount_star_as[k]);
    }
    p
}

/// One draw: the worst heading and level over the sweep, radians.
#[inline]
fn evaluate(
    params: &ParamsArcsec,
    carrier: &Carrier,
    poses: &[(Pose, Matrix3<f64>)],
) -> (f64, f64) {
    let chain = Chain::new(&params.to_rad(), carrier);
    poses.iter().fold((0f64, 0f64), |(h, l), (pose, p_hat)| {
        let e = chain.nav_errors_with_nominal(pose, p_hat);
        (h.max(e.heading_to_ins().abs()), l.max(e.level_to_star()))
    })
}

/// Run `cfg.monte_carlo.draws` draws on `threads` threads. `cfg` must be validated.
pub fn run(cfg: &BudgetConfig, threads: usize) -> MonteCarlo {
    run_with(cfg, threads, |index| draw_params(cfg, index))
}

/// [`run`] with the parameters of draw `index` from `draw` (e.g. correlated draws from a
/// covariance, docs/method/uncertainty.md §6).
pub fn run_with(
    cfg: &BudgetConfig,
    threads: usize,
    draw: impl Fn(u64) -> ParamsArcsec + Sync,
) -> MonteCarlo {
    let draws = cfg.monte_carlo.draws;
    let schedule = cfg
        .reference_schedule()
        .cloned()
        .unwrap_or_else(shaftcal_sim::model::sweep::Schedule::b);
    let carrier = Carrier::from_deg(cfg.carrier_deg);
    // The nominal chain depends only on the pose and the known calibration: compute it once.
    let nominal = Chain::new(
        &ParamsArcsec {
            calib: cfg.params.calib,
            ..Default::default()
        }
        .to_rad(),
        &carrier,
    );
    let poses: Vec<(Pose, Matrix3<f64>)> = cfg
        .grid
        .poses(&schedule)
        .into_iter()
        .map(|p| (p, nominal.p_nominal(&p)))
        .collect();
    let mut heading = vec![0.0; draws];
    let mut level = vec![0.0; draws];
    let threads = threads.clamp(1, 256);
    let chunk = draws.div_ceil(threads).max(1);
    std::thread::scope(|scope| {
        for (t, (hs, ls)) in heading
            .chunks_mut(chunk)
            .zip(level.chunks_mut(chunk))
            .enumerate()
        {
            let poses = &poses;
            let carrier = &carrier;
            let draw = &draw;
            scope.spawn(move || {
                for (j, (h, l)) in hs.iter_mut().zip(ls.iter_mut()).enumerate() {
                    let index = (t * chunk + j) as u64;
                    let (mh, ml) = evaluate(&draw(index), carrier, poses);
                    *h = rad_to_as(mh);
                    *l = rad_to_as(ml);
                }
            });
        }
    });
    let claim = cfg.heading_claim_as;
    let reach = heading.iter().filter(|h| **h >= claim).count();
    MonteCarlo {
        draws,
        seed: cfg.monte_carlo.seed,
        schedule: schedule.name,
        points: poses.len(),
        heading_to_ins: Stats::of(&heading),
        level_to_star: Stats::of(&level),
        share_heading_reaches_claim: reach as f64 / draws.max(1) as f64,
        heading_samples: heading,
        level_samples: level,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(draws: usize) -> BudgetConfig {
        let mut c = BudgetConfig::default();
        c.monte_carlo.draws = draws;
        c.monte_carlo.seed = 42;
        c
    }

    #[test]
    fn independent_of_thread_count_and_reproducible() {
        let a = run(&cfg(301), 1);
        let b = run(&cfg(301), 3);
        assert_eq!(a.heading_samples, b.heading_samples);
        assert_eq!(a.level_samples, b.level_samples);
        let mut other = cfg(301);
        other.monte_carlo.seed = 43;
        assert_ne!(run(&other, 2).heading_samples, a.heading_samples);
    }

    #[test]
    fn heading_follows_the_pitch_law() {
        // Only the pitch tilt gives heading on a level carrier: with σ_i only, the worst heading
        // is |i| sin 80°, so its mean is σ √(2/π) sin 80° (half-normal).
        let mut c = cfg(4000);
        c.monte_carlo.sigma = crate::budget::SigmaArcsec {
            eps_beta_as: [0.0; 2],
            eps_gamma_as: [0.0; 2],
            eps_theta_as: [0.0, 5.0],
            mount_ins_as: [0.0; 3],
            mount_star_as: [0.0; 3],
        };
        let r = run(&c, 2);
        let expected = 5.0 * (2.0 / std::f64::consts::PI).sqrt() * 80f64.to_radians().sin();
        // Standard error of the mean: 5 · 0.6 / √4000 ≈ 0.05".
        assert!(
            (r.heading_to_ins.mean - expected).abs() < 0.2,
            "{} vs {expected}",
            r.heading_to_ins.mean
        );
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let s = Stats::of(&(1..=100).map(f64::from).collect::<Vec<_>>());
        assert_eq!(
            (s.p50, s.p90, s.p99, s.max, s.min),
            (50.0, 90.0, 99.0, 100.0, 1.0)
        );
    }
}
