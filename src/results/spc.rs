//! Statistical process control of one parameter over the production: the individuals (X) chart
//! with limits from the average moving range, the run rules, and the process capability.
//!
//! * Centre line `x̄`; `σ̂ = MR̄ / d₂` with `d₂ = 1.128` (moving ranges of two); control limits
//!   `x̄ ± 3σ̂`; zones at 1σ̂ and 2σ̂.
//! * Rules (Western Electric 1–4, Nelson 3), each marking the point that completes the pattern:
//!   1. one point beyond a control limit;
//!   2. two of three successive points beyond 2σ̂ on the same side;
//!   3. four of five successive points beyond 1σ̂ on the same side;
//!   4. eight successive points on the same side of the centre line;
//!   5. six successive points steadily increasing or decreasing (a trend).
//! * Capability against the specification limit: for `|x| ≤ L`, `Cpk = min(L − x̄, x̄ + L) / 3σ̂`;
//!   for `x ≤ L` (one-sided), `Cpk = (L − x̄) / 3σ̂`. `Ppk` is the same with the overall standard
//!   deviation `s`.

use serde::Serialize;

use crate::procedure::requirements::Comparison;

/// `d₂` of moving ranges of two.
pub const D2: f64 = 1.128;

/// A run rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// WE 1: one point beyond 3σ̂.
    BeyondControlLimit,
    /// WE 2: two of three beyond 2σ̂, same side.
    TwoOfThreeBeyond2Sigma,
    /// WE 3: four of five beyond 1σ̂, same side.
    FourOfFiveBeyond1Sigma,
    /// WE 4: eight in a row on one side of the centre line.
    EightOnOneSide,
    /// Nelson 3: six in a row steadily increasing or decreasing.
    SixTrending,
}

impl Rule {
    /// Every rule, in order.
    pub const ALL: [Rule; 5] = [
        Rule::BeyondControlLimit,
        Rule::TwoOfThreeBeyond2Sigma,
        Rule::FourOfFiveBeyond1Sigma,
        Rule::EightOnOneSide,
        Rule::SixTrending,
    ];

    /// Its number on the chart.
    pub fn number(self) -> u8 {
        self as u8 + 1
    }

    /// The rule in words.
    pub fn text(self) -> &'static str {
        match self {
            Rule::BeyondControlLimit => {
                "one point beyond a control limit (3σ) — Western Electric 1"
            }
            Rule::TwoOfThreeBeyond2Sigma => {
                "two of three successive points beyond 2σ on the same side — Western Electric 2"
            }
            Rule::FourOfFiveBeyond1Sigma => {
                "four of five successive points beyond 1σ on the same side — Western Electric 3"
            }
            Rule::EightOnOneSide => {
                "eight successive points on the same side of the centre line — Western Electric 4"
            }
            Rule::SixTrending => {
                "six successive points steadily increasing or decreasing — Nelson 3"
            }
        }
    }
}

/// A rule broken at a point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Signal {
    /// Index of the point that completes the pattern.
    pub index: usize,
    /// The rule.
    pub rule: Rule,
}

/// The specification limit a parameter is checked against.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SpecLimit {
    /// The limit.
    pub limit: f64,
    /// `|x| ≤ limit` or `x ≤ limit`.
    pub comparison: Comparison,
}

/// Capability indices against a specification limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Capability {
    /// With the within (moving-range) σ̂.
    pub cpk: f64,
    /// With the overall standard deviation.
    pub ppk: f64,
}

/// The individuals chart of a series.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControlChart {
    /// Points.
    pub n: usize,
    /// Centre line.
    pub mean: f64,
    /// Average moving range.
    pub mr_bar: f64,
    /// Within σ̂ = MR̄ / d₂.
    pub sigma: f64,
    /// Overall standard deviation.
    pub sigma_overall: f64,
    /// Upper control limit.
    pub ucl: f64,
    /// Lower control limit.
    pub lcl: f64,
    /// Broken rules.
    pub signals: Vec<Signal>,
    /// Capability, when there is a limit and σ̂ > 0.
    pub capability: Option<Capability>,
}

/// The chart of `x` (in order of production); None for fewer than two points.
pub fn control_chart(x: &[f64], spec: Option<SpecLimit>) -> Option<ControlChart> {
    let n = x.len();
    if n < 2 || x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let mean = x.iter().sum::<f64>() / n as f64;
    let mr_bar = x.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (n - 1) as f64;
    let sigma = mr_bar / D2;
    let sigma_overall = (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let capability = spec.and_then(|s| {
        let k = |sd: f64| {
            (sd > 0.0).then(|| match s.comparison {
                Comparison::AbsAtMost => (s.limit - mean).min(mean + s.limit) / (3.0 * sd),
                Comparison::AtMost => (s.limit - mean) / (3.0 * sd),
            })
        };
        Some(Capability {
            cpk: k(sigma)?,
            ppk: k(sigma_overall)?,
        })
    });
    Some(ControlChart {
        n,
        mean,
        mr_bar,
        sigma,
        sigma_overall,
        ucl: mean + 3.0 * sigma,
        lcl: mean - 3.0 * sigma,
        signals: signals(x, mean, sigma),
        capability,
    })
}

/// The broken rules of `x` about centre `mean` with σ̂ `sigma`.
pub fn signals(x: &[f64], mean: f64, sigma: f64) -> Vec<Signal> {
    let mut out = Vec::new();
    let z: Vec<f64> = x
        .iter()
        .map(|v| if sigma > 0.0 { (v - mean) / sigma } else { 0.0 })
        .collect();
    let side = |v: f64| {
        if v > 0.0 {
            1
        } else if v < 0.0 {
            -1
        } else {
            0
        }
    };
    // `k` of the last `m` points beyond `t` σ̂ on one side, the last among them.
    let k_of_m = |i: usize, k: usize, m: usize, t: f64| {
        if i + 1 < m || z[i].abs() <= t {
            return false;
        }
        let w = &z[i + 1 - m..=i];
        let s = side(z[i]);
        w.iter().filter(|&&v| side(v) == s && v.abs() > t).count() >= k
    };
    for i in 0..z.len() {
        let mut hit = |rule| out.push(Signal { index: i, rule });
        if sigma > 0.0 && z[i].abs() > 3.0 {
            hit(Rule::BeyondControlLimit);
        }
        if sigma > 0.0 && k_of_m(i, 2, 3, 2.0) {
            hit(Rule::TwoOfThreeBeyond2Sigma);
        }
        if sigma > 0.0 && k_of_m(i, 4, 5, 1.0) {
            hit(Rule::FourOfFiveBeyond1Sigma);
        }
        if i >= 7 {
            let s = side(z[i]);
            if s != 0 && z[i - 7..=i].iter().all(|&v| side(v) == s) {
                hit(Rule::EightOnOneSide);
            }
        }
        if i >= 5 {
            let w = &x[i - 5..=i];
            let up = w.windows(2).all(|p| p[1] > p[0]);
            let down = w.windows(2).all(|p| p[1] < p[0]);
            if up || down {
                hit(Rule::SixTrending);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn rules_at(x: &[f64], mean: f64, sigma: f64, i: usize) -> Vec<Rule> {
        signals(x, mean, sigma)
            .into_iter()
            .filter(|s| s.index == i)
            .map(|s| s.rule)
            .collect()
    }

    #[test]
    fn limits_from_the_moving_range() {
        let x = [1.0, 3.0, 1.0, 3.0];
        let c = control_chart(&x, None).unwrap();
        assert_eq!(c.mean, 2.0);
        assert_eq!(c.mr_bar, 2.0);
        assert!((c.sigma - 2.0 / 1.128).abs() < 1e-12);
        assert!((c.ucl - (2.0 + 3.0 * 2.0 / 1.128)).abs() < 1e-12);
        assert!(control_chart(&[1.0], None).is_none());
    }

    #[test]
    fn each_rule_fires_on_its_pattern_and_not_before() {
        // Centre 0, σ 1 given.
        let x = [0.1, -0.2, 3.5];
        assert_eq!(rules_at(&x, 0.0, 1.0, 2), vec![Rule::BeyondControlLimit]);
        let x = [2.5, 0.0, 2.2];
        assert_eq!(
            rules_at(&x, 0.0, 1.0, 2),
            vec![Rule::TwoOfThreeBeyond2Sigma]
        );
        assert!(rules_at(&[2.5, 0.0, -2.2], 0.0, 1.0, 2).is_empty());
        let x = [1.5, 1.2, 0.1, 1.4, 1.1];
        assert_eq!(
            rules_at(&x, 0.0, 1.0, 4),
            vec![Rule::FourOfFiveBeyond1Sigma]
        );
        let x = [0.3, 0.1, 0.5, 0.2, 0.4, 0.1, 0.2, 0.3];
        assert_eq!(rules_at(&x, 0.0, 1.0, 7), vec![Rule::EightOnOneSide]);
        assert!(rules_at(&x, 0.0, 1.0, 6).is_empty());
        let x = [-0.5, -0.4, -0.2, 0.0, 0.2, 0.3];
        assert_eq!(rules_at(&x, 0.0, 1.0, 5), vec![Rule::SixTrending]);
        assert!(rules_at(&x, 0.0, 1.0, 4).is_empty());
    }

    #[test]
    fn capability_against_one_and_two_sided_limits() {
        // x̄ = 10, MR̄ = 1.128 → σ̂ = 1.
        let x = [9.436, 10.564, 9.436, 10.564];
        let one = control_chart(
            &x,
            Some(SpecLimit {
                limit: 16.0,
                comparison: Comparison::AtMost,
            }),
        )
        .unwrap();
        let cap = one.capability.unwrap();
        assert!((cap.cpk - 2.0).abs() < 1e-9, "{cap:?}");
        let two = control_chart(
            &x,
            Some(SpecLimit {
                limit: 16.0,
                comparison: Comparison::AbsAtMost,
            }),
        )
        .unwrap();
        // min(16 − 10, 10 + 16) / 3 = 2: the nearer side decides.
        assert!((two.capability.unwrap().cpk - 2.0).abs() < 1e-9);
        let neg: Vec<f64> = x.iter().map(|v| -v).collect();
        let two = control_chart(
            &neg,
            Some(SpecLimit {
                limit: 16.0,
                comparison: Comparison::AbsAtMost,
            }),
        )
        .unwrap();
        assert!((two.capability.unwrap().cpk - 2.0).abs() < 1e-9);
        // Constant data: no σ̂, no capability, no signals.
        let flat = control_chart(
            &[1.0; 10],
            Some(SpecLimit {
                limit: 2.0,
                comparison: Comparison::AtMost,
            }),
        )
        .unwrap();
        assert!(flat.capability.is_none());
        assert!(flat.signals.is_empty());
    }

    proptest! {
        /// Shifting and scaling the data (by a positive factor) moves the chart with it and
        /// changes no signal.
        #[test]
        fn chart_is_affine_equivariant(
            x in proptest::collection::vec(-100.0f64..100.0, 2..60),
            shift in -1e3f64..1e3,
            scale in 0.01f64..100.0,
        ) {
            let a = control_chart(&x, None).unwrap();
            let y: Vec<f64> = x.iter().map(|v| v * scale + shift).collect();
            let b = control_chart(&y, None).unwrap();
            let tol = 1e-6 * (1.0 + shift.abs() + scale * 100.0);
            prop_assert!((b.mean - (a.mean * scale + shift)).abs() < tol);
            prop_assert!((b.ucl - (a.ucl * scale + shift)).abs() < tol);
            prop_assert!((b.sigma - a.sigma * scale).abs() < tol);
            // Points right at a zone boundary may flip with rounding; compare away from them.
            let near = |v: f64| [0.0, 1.0, 2.0, 3.0].iter().any(|t| (v.abs() - t).abs() < 1e-6);
            let z_near = x.iter().any(|v| a.sigma > 0.0 && near((v - a.mean) / a.sigma));
            if !z_near {
                prop_assert_eq!(a.signals, b.signals);
            }
        }
    }
}
