//! Standard uncertainties, degrees of freedom and coverage (docs/method/uncertainty.md).
//!
//! Every estimate of the evaluation carries its standard uncertainty `u`, the degrees of freedom
//! `ν` it rests on and where it comes from. Where `u` is estimated from the data, coverage uses
//! Student's t with `ν` (so a "3 sigma" statement has the 0.27 % it states); where it is the
//! configured reading noise, `ν` is infinite and the normal distribution applies.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF, FisherSnedecor, Normal, StudentsT};

/// Where a standard uncertainty comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// Estimated from the scatter of this run's readings (sets or fit residuals).
    Data,
    /// The configured reading noise of the theodolites (`[instrument_noise]`, or the simulated
    /// bench's `[sim]` noise): taken as known, infinite degrees of freedom.
    ConfiguredReadingNoise,
    /// The configured reading noise as a prior with its degrees of freedom, pooled with the data.
    Combined,
}

/// The two-sided tail probability that corresponds to "3 sigma" of a normal distribution.
pub const ALPHA_3SIGMA: f64 = 0.002_699_796_063_260_2;

/// Degrees of freedom as recorded: `None` is infinite (a known, configured σ).
pub type Dof = Option<f64>;

/// A scalar estimate with its standard uncertainty.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quantity {
    /// The value.
    pub value: f64,
    /// Standard uncertainty (1 sigma), same unit.
    pub u: f64,
    /// Degrees of freedom of `u` (`null`: infinite, a configured σ).
    pub dof: Dof,
    /// Where `u` comes from.
    pub source: Source,
    /// Coverage factor for 99.73 % (the "3 sigma" of a normal): `t_{ν}(0.998 65)`; 3 for ν = ∞.
    pub k_99_73: f64,
}

impl Quantity {
    /// A value with its uncertainty.
    pub fn new(value: f64, u: f64, dof: Dof, source: Source) -> Self {
        Quantity {
            value,
            u,
            dof,
            source,
            k_99_73: coverage_factor(dof, ALPHA_3SIGMA),
        }
    }
}

/// The per-set noise of one two-face sighting, radians: `(σ of Hz̄, σ of Z̄)` of one set, with the
/// degrees of freedom and the source.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SetNoise {
    /// σ of one set's reduced horizontal direction, rad.
    pub hz: f64,
    /// σ of one set's reduced zenith angle (re-levelled between sets), rad.
    pub zenith: f64,
    /// Degrees of freedom.
    pub dof: Dof,
    /// Where it comes from.
    pub source: Source,
}

impl SetNoise {
    /// The configured per-set noise: a face reading's σ `reading` (both circles) and the
    /// residual standing-axis tilt `tilt` per component after levelling. A two-face mean halves
    /// the reading variance; the tilt enters the zenith angle in full and the horizontal
    /// direction of a near-horizontal sight not at all.
    pub fn configured(reading: f64, tilt: f64) -> Self {
        SetNoise {
            hz: reading / 2f64.sqrt(),
            zenith: (reading * reading / 2.0 + tilt * tilt).sqrt(),
            dof: None,
            source: Source::ConfiguredReadingNoise,
        }
    }

    /// Pool data `(s_hz, s_z, ν)` with an optional configured prior `(prior, ν0)`: with a prior of
    /// `ν0 > 0` degrees of freedom, `s² = (ν0 σ0² + ν s²) / (ν0 + ν)` on `ν0 + ν`.
    pub fn from_data(
        data: Option<(f64, f64, f64)>,
        prior: Option<(SetNoise, f64)>,
    ) -> Option<Self> {
        match (data, prior) {
            (Some((hz, zenith, nu)), Some((p, nu0))) if nu0 > 0.0 => {
                let pool = |s: f64, s0: f64| ((nu0 * s0 * s0 + nu * s * s) / (nu0 + nu)).sqrt();
                Some(SetNoise {
                    hz: pool(hz, p.hz),
                    zenith: pool(zenith, p.zenith),
                    dof: Some(nu0 + nu),
                    source: Source::Combined,
                })
            }
            (Some((hz, zenith, nu)), _) => Some(SetNoise {
                hz,
                zenith,
                dof: Some(nu),
                source: Source::Data,
            }),
            (None, Some((p, _))) => Some(p),
            (None, None) => None,
        }
    }
}

/// The coverage factor `k` with `P(|T| > k) = alpha` for Student's t with `dof` (normal when
/// `None` or very large).
pub fn coverage_factor(dof: Dof, alpha: f64) -> f64 {
    let p = 1.0 - alpha / 2.0;
    match dof {
        Some(nu) if nu.is_finite() && nu > 0.0 && nu < 1e7 => {
            StudentsT::new(0.0, 1.0, nu).map_or(f64::NAN, |t| t.inverse_cdf(p))
        }
        Some(nu) if !(nu > 0.0) => f64::NAN,
        _ => std_normal().inverse_cdf(p),
    }
}

/// `P(T ≤ x)` for Student's t with `dof` (normal when `None`).
pub fn cdf(dof: Dof, x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    match dof {
        Some(nu) if nu.is_finite() && nu > 0.0 && nu < 1e7 => {
            StudentsT::new(0.0, 1.0, nu).map_or(f64::NAN, |t| t.cdf(x))
        }
        _ => std_normal().cdf(x),
    }
}

fn std_normal() -> Normal {
    Normal::standard()
}

/// The two-sided normal-equivalent "sigmas" of a tail probability `p`: the `z` with
/// `P(|Z| > z) = p`. Consistency checks report their statistic on this scale, so that every
/// check reads "so many sigmas" against a limit that states its false-alarm rate.
pub fn z_equivalent(p: f64) -> f64 {
    if !(p > 0.0) {
        return f64::INFINITY;
    }
    std_normal().inverse_cdf(1.0 - (p.min(1.0)) / 2.0)
}

/// The upper tail `P(X > x)` of a quadratic form `x = dᵀ Σ⁻¹ d` in `m` dimensions whose Σ rests
/// on `dof` degrees of freedom: Hotelling's T² (`x (ν − m + 1)/(m ν) ~ F(m, ν − m + 1)`), χ²_m for
/// a known Σ.
pub fn quadratic_form_tail(x: f64, m: usize, dof: Dof) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    let m_f = m as f64;
    match dof {
        Some(nu) if nu.is_finite() && nu < 1e7 && nu - m_f + 1.0 > 0.0 => {
            let d2 = nu - m_f + 1.0;
            FisherSnedecor::new(m_f, d2).map_or(f64::NAN, |f| 1.0 - f.cdf(x * d2 / (m_f * nu)))
        }
        Some(nu) if nu.is_finite() && nu < 1e7 => f64::NAN,
        _ => ChiSquared::new(m_f).map_or(f64::NAN, |c| 1.0 - c.cdf(x)),
    }
}

/// Welch–Satterthwaite: the effective degrees of freedom of `Σ cᵢ² uᵢ²` from terms `(cᵢ uᵢ, νᵢ)`.
pub fn welch_satterthwaite(terms: &[(f64, Dof)]) -> Dof {
    let total: f64 = terms.iter().map(|(u, _)| u * u).sum();
    let denom: f64 = terms
        .iter()
        .filter_map(|(u, nu)| nu.map(|nu| u.powi(4) / nu))
        .sum();
    if denom > 0.0 {
        Some(total * total / denom)
    } else {
        None
    }
}

/// The smaller of two degrees of freedom (infinite is the larger).
pub fn min_dof(a: Dof, b: Dof) -> Dof {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.min(y)),
        (Some(x), None) | (None, Some(x)) => Some(x),
        (None, None) => None,
    }
}

/// The source of a combination of two.
pub fn combine_source(a: Source, b: Source) -> Source {
    if a == b { a } else { Source::Combined }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coverage_factors() {
        assert!((coverage_factor(None, ALPHA_3SIGMA) - 3.0).abs() < 1e-6);
        // t with 16 degrees of freedom: P(|T| > 3) ≈ 0.85 %, the 99.73 % factor ≈ 3.54.
        let p = 2.0 * (1.0 - cdf(Some(16.0), 3.0));
        assert!((p - 0.0085).abs() < 0.0005, "{p}");
        let k = coverage_factor(Some(16.0), ALPHA_3SIGMA);
        assert!((k - 3.54).abs() < 0.02, "{k}");
        assert!((z_equivalent(ALPHA_3SIGMA) - 3.0).abs() < 1e-6);
    }

    #[test]
    fn quadratic_form_tails() {
        // χ²_2 tail is exp(−x/2).
        assert!((quadratic_form_tail(4.0, 2, None) - (-2f64).exp()).abs() < 1e-9);
        // Hotelling with many degrees of freedom tends to χ².
        let a = quadratic_form_tail(6.0, 3, Some(1e6));
        let b = quadratic_form_tail(6.0, 3, Some(1e5));
        assert!((a - b).abs() < 1e-3);
        // Heavier tail with few degrees of freedom.
        assert!(quadratic_form_tail(6.0, 3, Some(10.0)) > quadratic_form_tail(6.0, 3, None));
    }

    #[test]
    fn pooling_and_welch() {
        let prior = SetNoise::configured(1.0, 0.0);
        let s =
            SetNoise::from_data(Some((prior.hz, prior.zenith, 10.0)), Some((prior, 10.0))).unwrap();
        assert_eq!(s.source, Source::Combined);
        assert_eq!(s.dof, Some(20.0));
        assert!((s.hz - prior.hz).abs() < 1e-12);
        let nu = welch_satterthwaite(&[(1.0, Some(10.0)), (1.0, Some(10.0))]).unwrap();
        assert!((nu - 20.0).abs() < 1e-9);
        assert_eq!(welch_satterthwaite(&[(1.0, None)]), None);
    }
}
