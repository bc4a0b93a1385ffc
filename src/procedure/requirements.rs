//! Requirements, their limits and outcomes, and the verdict of a run.

use serde::{Deserialize, Serialize};

/// The outcome of one requirement or of the whole run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Outcome {
    /// Within its limit.
    Pass,
    /// Measured, outside its limit.
    Fail,
    /// Not measured because the run stopped on an error.
    Error,
    /// Not measured because the operator aborted the run.
    Aborted,
}

impl Outcome {
    /// The process exit status of a run with this verdict: 0 PASS, 1 FAIL, 2 ERROR, 3 ABORTED.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Pass => 0,
            Outcome::Fail => 1,
            Outcome::Error => 2,
            Outcome::Aborted => 3,
        }
    }

    /// The word printed and recorded.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Pass => "PASS",
            Outcome::Fail => "FAIL",
            Outcome::Error => "ERROR",
            Outcome::Aborted => "ABORTED",
        }
    }
}

/// How a measured value is compared with its limit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Comparison {
    /// `|value| ≤ limit`.
    AbsAtMost,
    /// `value ≤ limit`.
    AtMost,
}

/// One requirement with its measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Requirement {
    /// Stable identifier (JUnit test-case name).
    pub id: String,
    /// What is required, in words.
    pub name: String,
    /// The procedure step that measures it.
    pub step: String,
    /// The measured value (None when not measured).
    pub measured: Option<f64>,
    /// 1-sigma of the measured value, where known.
    pub sigma: Option<f64>,
    /// The limit.
    pub limit: f64,
    /// The comparison.
    pub comparison: Comparison,
    /// Unit of value and limit.
    pub unit: String,
    /// The outcome.
    pub outcome: Outcome,
    /// Why, in words (for a failure: what was found).
    pub detail: String,
}

impl Requirement {
    /// Evaluate a measured requirement.
    #[allow(clippy::too_many_arguments)]
    pub fn measured(
        id: &str,
        name: &str,
        step: &str,
        value: f64,
        sigma: Option<f64>,
        comparison: Comparison,
        limit: f64,
        unit: &str,
    ) -> Self {
        let ok = match comparison {
            Comparison::AbsAtMost => value.abs() <= limit,
            Comparison::AtMost => value <= limit,
        } && value.is_finite();
        let rel = match comparison {
            Comparison::AbsAtMost => "|value| ≤",
            Comparison::AtMost => "value ≤",
        };
        Requirement {
            id: id.into(),
            name: name.into(),
            step: step.into(),
            measured: Some(value),
            sigma,
            limit,
            comparison,
            unit: unit.into(),
            outcome: if ok { Outcome::Pass } else { Outcome::Fail },
            detail: format!(
                "{value:.3} {unit}{} ({rel} {limit} {unit} required)",
                sigma.map_or(String::new(), |s| format!(" ± {s:.3}"))
            ),
        }
    }

    /// A requirement that was not measured.
    pub fn not_measured(
        id: &str,
        name: &str,
        step: &str,
        limit: f64,
        unit: &str,
        outcome: Outcome,
        why: &str,
    ) -> Self {
        Requirement {
            id: id.into(),
            name: name.into(),
            step: step.into(),
            measured: None,
            sigma: None,
            limit,
            comparison: Comparison::AbsAtMost,
            unit: unit.into(),
            outcome,
            detail: why.into(),
        }
    }
}

/// The verdict: ABORTED or ERROR if the run stopped, else FAIL if any requirement failed, else PASS.
pub fn verdict(requirements: &[Requirement], stopped: Option<Outcome>) -> Outcome {
    if let Some(o) = stopped {
        return o;
    }
    if requirements.iter().any(|r| r.outcome == Outcome::Fail) {
        Outcome::Fail
    } else if requirements.iter().any(|r| r.outcome != Outcome::Pass) || requirements.is_empty() {
        Outcome::Error
    } else {
        Outcome::Pass
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comparisons_and_verdicts() {
        let ok = Requirement::measured(
            "a",
            "A",
            "6",
            -2.0,
            Some(0.1),
            Comparison::AbsAtMost,
            3.0,
            "arcsec",
        );
        let bad =
            Requirement::measured("b", "B", "6", 4.0, None, Comparison::AtMost, 3.0, "arcsec");
        let nan = Requirement::measured(
            "c",
            "C",
            "6",
            f64::NAN,
            None,
            Comparison::AtMost,
            3.0,
            "arcsec",
        );
        assert_eq!(ok.outcome, Outcome::Pass);
        assert_eq!(bad.outcome, Outcome::Fail);
        assert_eq!(nan.outcome, Outcome::Fail);
        assert_eq!(verdict(std::slice::from_ref(&ok), None), Outcome::Pass);
        assert_eq!(verdict(&[ok.clone(), bad], None), Outcome::Fail);
        assert_eq!(verdict(&[ok], Some(Outcome::Aborted)), Outcome::Aborted);
        assert_eq!(verdict(&[], None), Outcome::Error);
        assert_eq!(Outcome::Aborted.exit_code(), 3);
    }
}

/// `erfc(x)` (Numerical Recipes' Chebyshev fit, relative error below 1.2e-7).
pub fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = t
        * (-z * z - 1.265_512_23
            + t * (1.000_023_68
                + t * (0.374_091_96
                    + t * (0.096_784_18
                        + t * (-0.186_288_06
                            + t * (0.278_868_07
                                + t * (-1.135_203_98
                                    + t * (1.488_515_87
                                        + t * (-0.822_152_23 + t * 0.170_872_77)))))))))
            .exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// The family-wise "3 sigma" threshold for the largest of `n` normalised Gaussian residuals:
/// the `z` for which the chance that any of `n` values exceeds it equals that of one value
/// exceeding 3 sigma (0.27 %). For n = 1 it is 3.
pub fn family_wise_3sigma(n: usize) -> f64 {
    let alpha = erfc(3.0 / std::f64::consts::SQRT_2) / n.max(1) as f64;
    // Two-sided tail P(|z| > t) = erfc(t / √2); bisect for it.
    let (mut lo, mut hi) = (0.0f64, 10.0f64);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if erfc(mid / std::f64::consts::SQRT_2) > alpha {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod threshold_tests {
    use super::*;

    #[test]
    fn family_wise_threshold() {
        assert!((erfc(0.0) - 1.0).abs() < 1e-7);
        assert!((erfc(3.0 / std::f64::consts::SQRT_2) - 0.0026998).abs() < 1e-6);
        assert!((family_wise_3sigma(1) - 3.0).abs() < 1e-6);
        let t56 = family_wise_3sigma(56);
        assert!(t56 > 4.0 && t56 < 4.4, "{t56}");
    }
}
