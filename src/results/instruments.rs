//! A theodolite's own errors from the two-face readings of a run (bench-layout.md §2.1).
//!
//! Every face pair reduces to `½ wrap(Hz_I − Hz_II + 180°) = c / sin Z + a cot Z` and
//! `½ (V_I + V_II − 360°) = i` ([`Reduced`]). Over the run's sightings of one instrument:
//!
//! * the vertical index `i` is the mean of the index terms;
//! * the collimation `c` and the tilting-axis error `a` are the least-squares fit of the
//!   collimation terms on `(1 / sin Z, cot Z)`. `a` needs sightings spread in zenith angle (the
//!   pitch sweep gives them); when the spread of `cot Z` is below [`MIN_COT_SPREAD`] it is not
//!   estimated and `c` is fitted alone.
//!
//! The standing-axis tilt cancels in both terms (it enters both faces with the same sign).

use serde::{Deserialize, Serialize};
use shaftcal_sim::model::rot::rad_to_as;

use crate::procedure::measure::Measurement;
use crate::procedure::reduce::Reduced;

/// The smallest spread (max − min) of `cot Z` over which the tilting-axis error is fitted:
/// about ±6° of elevation about the horizon.
pub const MIN_COT_SPREAD: f64 = 0.2;

/// One instrument's errors over a run, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstrumentErrors {
    /// Serial number as the instrument reported it.
    pub serial: String,
    /// The instrument's name in the configuration (e.g. `T1`).
    pub name: String,
    /// Model as the instrument reported it.
    pub model: String,
    /// Face pairs used.
    pub face_pairs: u32,
    /// Collimation error c.
    pub collimation_as: f64,
    /// 1-sigma of c.
    pub collimation_sigma_as: Option<f64>,
    /// Vertical index error i.
    pub index_as: f64,
    /// 1-sigma of i.
    pub index_sigma_as: Option<f64>,
    /// Tilting-axis error a (None: the sightings did not spread in zenith angle).
    pub tilt_axis_as: Option<f64>,
    /// 1-sigma of a.
    pub tilt_axis_sigma_as: Option<f64>,
}

/// The estimate from the reduced face pairs of one instrument (radians in, arcsec out).
/// None without any usable pair.
pub fn estimate(pairs: &[Reduced]) -> Option<Estimate> {
    let obs: Vec<(f64, f64, f64, f64)> = pairs
        .iter()
        .filter(|r| {
            r.zenith.is_finite()
                && r.collimation_term.is_finite()
                && r.index.is_finite()
                && r.zenith.sin().abs() > 1e-3
        })
        .map(|r| {
            let (s, c) = r.zenith.sin_cos();
            (1.0 / s, c / s, r.collimation_term, r.index)
        })
        .collect();
    let n = obs.len();
    if n == 0 {
        return None;
    }
    let mean_i = obs.iter().map(|o| o.3).sum::<f64>() / n as f64;
    let sd = |ss: f64, dof: usize| (dof > 0).then(|| (ss / dof as f64).sqrt());
    let index_sigma = sd(obs.iter().map(|o| (o.3 - mean_i).powi(2)).sum(), n - 1)
        .map(|s| rad_to_as(s / (n as f64).sqrt()));
    let (lo, hi) = obs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), o| {
            (l.min(o.1), h.max(o.1))
        });
    // Normal equations of y = c x1 + a x2.
    let (mut s11, mut s12, mut s22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x1, x2, y, _) in &obs {
        s11 += x1 * x1;
        s12 += x1 * x2;
        s22 += x2 * x2;
        b1 += x1 * y;
        b2 += x2 * y;
    }
    let det = s11 * s22 - s12 * s12;
    let two = hi - lo >= MIN_COT_SPREAD && n >= 3 && det > 1e-12 * s11 * s22;
    let (c, a, var_c, var_a) = if two {
        let c = (s22 * b1 - s12 * b2) / det;
        let a = (s11 * b2 - s12 * b1) / det;
        (c, Some(a), s22 / det, Some(s11 / det))
    } else {
        (b1 / s11, None, 1.0 / s11, None)
    };
    let p = if two { 2 } else { 1 };
    let rss: f64 = obs
        .iter()
        .map(|&(x1, x2, y, _)| (y - c * x1 - a.unwrap_or(0.0) * x2).powi(2))
        .sum();
    let s2 = (n > p).then(|| rss / (n - p) as f64);
    Some(Estimate {
        face_pairs: n as u32,
        collimation_as: rad_to_as(c),
        collimation_sigma_as: s2.map(|s2| rad_to_as((s2 * var_c).sqrt())),
        index_as: rad_to_as(mean_i),
        index_sigma_as: index_sigma,
        tilt_axis_as: a.map(rad_to_as),
        tilt_axis_sigma_as: s2.zip(var_a).map(|(s2, v)| rad_to_as((s2 * v).sqrt())),
    })
}

/// The numbers of [`InstrumentErrors`] without the instrument's identity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Face pairs used.
    pub face_pairs: u32,
    /// Collimation c, arcsec.
    pub collimation_as: f64,
    /// 1-sigma of c.
    pub collimation_sigma_as: Option<f64>,
    /// Vertical index i, arcsec.
    pub index_as: f64,
    /// 1-sigma of i.
    pub index_sigma_as: Option<f64>,
    /// Tilting-axis error a, arcsec.
    pub tilt_axis_as: Option<f64>,
    /// 1-sigma of a.
    pub tilt_axis_sigma_as: Option<f64>,
}

/// Every face pair of the measurements taken with instrument `name`, reduced.
pub fn pairs_of(measurements: &[Measurement], name: &str) -> Vec<Reduced> {
    measurements
        .iter()
        .filter(|m| m.instrument == name)
        .flat_map(|m| m.pairs.iter().map(|p| p.reduce()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;
    use shaftcal_sim::model::rot::as_to_rad;
    use shaftcal_sim::theodolite::{Face, InstrumentErrors as SimErrors, observe};

    /// Face pairs of the simulated instrument's exact observation chain at the given elevations
    /// and azimuths (deg), no noise.
    fn sightings(e: &SimErrors, w: [f64; 2], elevations: &[f64]) -> Vec<Reduced> {
        elevations
            .iter()
            .enumerate()
            .map(|(k, &el)| {
                let (az, el) = ((37.0 * k as f64).to_radians(), el.to_radians());
                let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin());
                let (h1, v1) = observe(&d, Face::I, e, w).unwrap();
                let (h2, v2) = observe(&d, Face::II, e, w).unwrap();
                Reduced::from_faces(h1, v1, h2, v2)
            })
            .collect()
    }

    proptest! {
        #[test]
        fn recovers_the_simulated_instrument(
            c in -20.0f64..20.0, a in -20.0f64..20.0, i in -20.0f64..20.0,
            wx in -2.0f64..2.0, wy in -2.0f64..2.0,
        ) {
            let e = SimErrors {
                collimation: as_to_rad(c),
                tilt_axis: as_to_rad(a),
                vertical_index: as_to_rad(i),
                ..SimErrors::default()
            };
            let w = [as_to_rad(wx), as_to_rad(wy)];
            let els: Vec<f64> = (-8..=8).map(|k| 10.0 * f64::from(k)).collect();
            let est = estimate(&sightings(&e, w, &els)).unwrap();
            // The exact chain departs from the first-order terms by far less than 0.05".
            prop_assert!((est.collimation_as - c).abs() < 0.05, "c {} vs {c}", est.collimation_as);
            prop_assert!((est.index_as - i).abs() < 0.05, "i {} vs {i}", est.index_as);
            let ea = est.tilt_axis_as.unwrap();
            prop_assert!((ea - a).abs() < 0.05, "a {ea} vs {a}");
        }
    }

    #[test]
    fn horizontal_sightings_give_no_tilt_axis_error() {
        let e = SimErrors {
            collimation: as_to_rad(7.0),
            tilt_axis: as_to_rad(9.0),
            vertical_index: as_to_rad(-3.0),
            ..SimErrors::default()
        };
        let est = estimate(&sightings(&e, [0.0; 2], &[0.0, 0.5, -0.5, 1.0, 0.0])).unwrap();
        assert_eq!(est.tilt_axis_as, None);
        assert!((est.collimation_as - 7.0).abs() < 0.2, "{est:?}");
        assert!((est.index_as + 3.0).abs() < 0.01, "{est:?}");
        assert_eq!(estimate(&[]), None);
    }
}
