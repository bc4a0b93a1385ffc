//! Requirements, their limits and outcomes, and the verdict of a run.

use serde::{Deserialize, Serialize};

use super::uncertainty::{self, Dof, Quantity, Source};
pub use crate::config::decision::DecisionRule;

/// The verdict on one requirement or on the whole run (the log keeps it in its own, wider set of
/// test outcomes: `record::messages::Outcome`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum Verdict {
    /// Within its limit.
    Pass,
    /// Measured, outside its limit.
    Fail,
    /// Not measured because the run stopped on an error.
    Error,
    /// Not measured because the operator aborted the run.
    Aborted,
    /// Measured, but within the guard band about the limit: neither accepted nor rejected
    /// (guarded acceptance, docs/method/uncertainty.md §4). Not an acceptance.
    Indeterminate,
}

impl Verdict {
    /// The word printed and recorded.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "PASS",
            Verdict::Fail => "FAIL",
            Verdict::Error => "ERROR",
            Verdict::Aborted => "ABORTED",
            Verdict::Indeterminate => "INDETERMINATE",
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

/// What kind of requirement: a measured quantity against a tolerance, or a statistical
/// consistency check of the data against the model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// A measured quantity with its uncertainty against a limit, decided by a decision rule.
    /// Reports written before the kind was recorded decided every requirement this way.
    #[default]
    Measured,
    /// A consistency check: the value is the normal-equivalent "sigmas" of the check's p-value
    /// and the limit the sigmas of its stated false-alarm rate.
    Consistency,
}

/// What a requirement is: identity, limit and comparison.
#[derive(Debug, Clone, Copy)]
pub struct Spec<'a> {
    /// Stable identifier.
    pub id: &'a str,
    /// In words.
    pub name: &'a str,
    /// Procedure step.
    pub step: &'a str,
    /// The limit.
    pub limit: f64,
    /// Unit of value and limit.
    pub unit: &'a str,
    /// The comparison.
    pub comparison: Comparison,
}

/// One requirement with its measurement and decision.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Requirement {
    /// Stable identifier (JUnit test-case name).
    pub id: String,
    /// What is required, in words.
    pub name: String,
    /// The procedure step that measures it.
    pub step: String,
    /// Measured quantity or consistency check (absent from reports written before it was
    /// recorded, which `results import` still reads: then `measured`).
    #[serde(default)]
    pub kind: Kind,
    /// The measured value (None when not measured).
    pub measured: Option<f64>,
    /// Standard uncertainty (1 sigma) of the measured value, where known.
    pub sigma: Option<f64>,
    /// Degrees of freedom of `sigma` (`null` with a sigma: infinite, a configured σ).
    pub dof: Option<f64>,
    /// Where `sigma` comes from.
    pub uncertainty_source: Option<Source>,
    /// The limit.
    pub limit: f64,
    /// The comparison.
    pub comparison: Comparison,
    /// Unit of value and limit.
    pub unit: String,
    /// The decision rule applied (measured requirements).
    pub rule: Option<DecisionRule>,
    /// Accepted when the measured value (its magnitude for `abs_at_most`) is at most this: the
    /// limit, less the guard band for the guarded rule.
    pub acceptance_limit: Option<f64>,
    /// Rejected when the measured value is beyond this: the limit, plus the guard band for the
    /// guarded rule. In between: INDETERMINATE.
    pub rejection_limit: Option<f64>,
    /// Probability that the true value is within the limit, given the measured value and its
    /// uncertainty (Student's t with `dof`).
    pub p_conforming: Option<f64>,
    /// Probability that the decision taken is a false acceptance: `1 − p_conforming` when
    /// accepted, 0 when rejected, null when indeterminate or without uncertainty.
    pub p_false_accept: Option<f64>,
    /// Probability that the decision taken is a false rejection: `p_conforming` when rejected,
    /// 0 when accepted, null when indeterminate or without uncertainty.
    pub p_false_reject: Option<f64>,
    /// Consistency checks: the stated false-alarm rate of the check (probability that a bench
    /// and unit without fault fail it).
    pub false_alarm_rate: Option<f64>,
    /// The outcome.
    pub outcome: Verdict,
    /// Why, in words (for a failure: what was found).
    pub detail: String,
}

fn rel(c: Comparison) -> &'static str {
    match c {
        Comparison::AbsAtMost => "|value| ≤",
        Comparison::AtMost => "value ≤",
    }
}

impl Requirement {
    fn blank(spec: &Spec, kind: Kind, outcome: Verdict, detail: String) -> Self {
        Requirement {
            id: spec.id.into(),
            name: spec.name.into(),
            step: spec.step.into(),
            kind,
            measured: None,
            sigma: None,
            dof: None,
            uncertainty_source: None,
            limit: spec.limit,
            comparison: spec.comparison,
            unit: spec.unit.into(),
            rule: None,
            acceptance_limit: None,
            rejection_limit: None,
            p_conforming: None,
            p_false_accept: None,
            p_false_reject: None,
            false_alarm_rate: None,
            outcome,
            detail,
        }
    }

    /// Decide a measured value `q` against its limit with `rule` (guard factor `guard_k`).
    /// A value that is not finite is an ERROR, never a PASS.
    pub fn decide(spec: &Spec, q: Quantity, rule: DecisionRule, guard_k: f64) -> Self {
        let unit = spec.unit;
        let limit = spec.limit;
        if !q.value.is_finite() || !(q.u >= 0.0) || q.u.is_infinite() {
            let mut r = Self::blank(
                spec,
                Kind::Measured,
                Verdict::Error,
                format!(
                    "the measured value is not a number ({} ± {} {unit}): the estimate failed, \
                     see the problems and the log",
                    q.value, q.u
                ),
            );
            r.measured = Some(q.value);
            r.sigma = Some(q.u);
            return r;
        }
        let y = match spec.comparison {
            Comparison::AbsAtMost => q.value.abs(),
            Comparison::AtMost => q.value,
        };
        // The guard band: k·u for a known σ; with ν degrees of freedom the t quantile of the same
        // one-sided probability.
        let band = match rule {
            DecisionRule::Simple => 0.0,
            DecisionRule::Guarded => {
                let p = uncertainty::cdf(None, guard_k);
                let k = uncertainty::coverage_factor(q.dof, 2.0 * (1.0 - p));
                k * q.u
            }
        };
        let (acc, rej) = (limit - band, limit + band);
        let outcome = if y <= acc {
            Verdict::Pass
        } else if y > rej {
            Verdict::Fail
        } else {
            Verdict::Indeterminate
        };
        let p_c = p_conforming(q, spec.comparison, limit);
        let (pfa, pfr) = match outcome {
            Verdict::Pass => (Some(1.0 - p_c), Some(0.0)),
            Verdict::Fail => (Some(0.0), Some(p_c)),
            _ => (None, None),
        };
        let dof = q
            .dof
            .map_or("ν = ∞".to_string(), |nu| format!("ν = {nu:.0}"));
        let rule_text = match rule {
            DecisionRule::Simple => "simple acceptance".to_string(),
            DecisionRule::Guarded => {
                format!("guarded acceptance, accept ≤ {acc:.3}, reject > {rej:.3}")
            }
        };
        let mut r = Self::blank(
            spec,
            Kind::Measured,
            outcome,
            format!(
                "{:.3} ± {:.3} {unit} ({dof}) ({} {limit} {unit} required; {rule_text}; \
                 P(within limit) = {})",
                q.value,
                q.u,
                rel(spec.comparison),
                format_probability(p_c)
            ),
        );
        r.measured = Some(q.value);
        r.sigma = Some(q.u);
        r.dof = q.dof;
        r.uncertainty_source = Some(q.source);
        r.rule = Some(rule);
        r.acceptance_limit = Some(acc);
        r.rejection_limit = Some(rej);
        r.p_conforming = Some(p_c);
        r.p_false_accept = pfa;
        r.p_false_reject = pfr;
        r
    }

    /// A consistency check whose p-value is `p` (the probability, for a faultless bench and
    /// unit, of a statistic at least as extreme), at false-alarm rate `alpha`. The value is the
    /// normal-equivalent sigmas of `p`, the limit those of `alpha`. `what` states the statistic.
    pub fn consistency(spec: &Spec, p: f64, alpha: f64, what: &str) -> Self {
        let limit = uncertainty::z_equivalent(alpha);
        let mut spec = *spec;
        spec.limit = (limit * 1000.0).round() / 1000.0;
        spec.unit = "sigma";
        spec.comparison = Comparison::AtMost;
        if !p.is_finite() {
            let mut r = Self::blank(
                &spec,
                Kind::Consistency,
                Verdict::Error,
                format!("the check's statistic is not a number ({what}): see the problems"),
            );
            r.false_alarm_rate = Some(alpha);
            return r;
        }
        let z = uncertainty::z_equivalent(p);
        let outcome = if p >= alpha {
            Verdict::Pass
        } else {
            Verdict::Fail
        };
        let mut r = Self::blank(
            &spec,
            Kind::Consistency,
            outcome,
            format!(
                "{what}: p = {}, {z:.2} sigma equivalent (fails below p = {} = {:.2} sigma, \
                 the check's false-alarm rate)",
                format_probability(p),
                format_probability(alpha),
                limit
            ),
        );
        r.measured = Some(if z.is_finite() { z } else { f64::MAX });
        r.false_alarm_rate = Some(alpha);
        r
    }

    /// A measured requirement with simple acceptance (the form before decision rules; `sigma`,
    /// when given, is taken as known).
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
        let spec = Spec {
            id,
            name,
            step,
            limit,
            unit,
            comparison,
        };
        let q = Quantity::new(value, sigma.unwrap_or(0.0), None, Source::Data);
        let mut r = Self::decide(&spec, q, DecisionRule::Simple, 0.0);
        if sigma.is_none() {
            r.sigma = None;
            r.uncertainty_source = None;
        }
        r
    }

    /// A requirement that was not measured.
    pub fn not_measured(spec: &Spec, outcome: Verdict, why: &str) -> Self {
        Self::blank(spec, Kind::Measured, outcome, why.into())
    }
}

/// `P(true value within the limit | measured q)`: the measured value and its uncertainty give
/// the state of knowledge `value + u·T_ν` of the true value.
pub fn p_conforming(q: Quantity, comparison: Comparison, limit: f64) -> f64 {
    if q.u == 0.0 {
        let ok = match comparison {
            Comparison::AbsAtMost => q.value.abs() <= limit,
            Comparison::AtMost => q.value <= limit,
        };
        return if ok { 1.0 } else { 0.0 };
    }
    let f = |x: f64| uncertainty::cdf(q.dof, (x - q.value) / q.u);
    match comparison {
        Comparison::AbsAtMost => f(limit) - f(-limit),
        Comparison::AtMost => f(limit),
    }
}

fn format_probability(p: f64) -> String {
    if p > 0.0 && p < 1e-4 {
        format!("{p:.1e}")
    } else {
        format!("{p:.4}")
    }
}

/// The risks of the run's verdict (docs/method/uncertainty.md §5), treating the requirements as
/// independent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunRisk {
    /// Probability that at least one accepted measured requirement is in truth beyond its limit:
    /// `1 − Π (1 − p_false_accept)` over the accepted ones.
    pub p_false_accept: f64,
    /// For a FAIL on measured requirements: probability that every rejected one is in truth within
    /// its limit, `Π p_conforming` over the rejected ones (0 when nothing was rejected).
    pub p_false_reject: f64,
    /// The false-alarm rate of the consistency checks together, `1 − Π (1 − αᵢ)`.
    pub consistency_false_alarm: f64,
}

/// The risks of a set of decided requirements.
pub fn run_risk(requirements: &[Requirement]) -> RunRisk {
    let accepted: f64 = requirements
        .iter()
        .filter(|r| r.outcome == Verdict::Pass)
        .filter_map(|r| r.p_false_accept)
        .map(|p| 1.0 - p)
        .product();
    let rejected: Vec<f64> = requirements
        .iter()
        .filter(|r| r.outcome == Verdict::Fail && r.kind == Kind::Measured)
        .filter_map(|r| r.p_false_reject)
        .collect();
    let alarm: f64 = requirements
        .iter()
        .filter_map(|r| r.false_alarm_rate)
        .map(|a| 1.0 - a)
        .product();
    RunRisk {
        p_false_accept: 1.0 - accepted,
        p_false_reject: if rejected.is_empty() {
            0.0
        } else {
            rejected.iter().product()
        },
        consistency_false_alarm: 1.0 - alarm,
    }
}

/// The verdict: ABORTED or ERROR if the run stopped; else FAIL if any requirement failed, ERROR if
/// any could not be evaluated, INDETERMINATE if any lies in its guard band, else PASS.
pub fn verdict(requirements: &[Requirement], stopped: Option<Verdict>) -> Verdict {
    if let Some(o) = stopped {
        return o;
    }
    let any = |o: Verdict| requirements.iter().any(|r| r.outcome == o);
    if any(Verdict::Fail) {
        Verdict::Fail
    } else if requirements.is_empty() || any(Verdict::Error) || any(Verdict::Aborted) {
        Verdict::Error
    } else if any(Verdict::Indeterminate) {
        Verdict::Indeterminate
    } else {
        Verdict::Pass
    }
}

/// Dof as a plain number for arithmetic (∞ for a configured σ).
pub fn dof_value(d: Dof) -> f64 {
    d.unwrap_or(f64::INFINITY)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(id: &str, comparison: Comparison) -> Spec<'_> {
        Spec {
            id,
            name: id,
            step: "6",
            limit: 3.0,
            unit: "arcsec",
            comparison,
        }
    }

    fn q(value: f64, u: f64) -> Quantity {
        Quantity::new(value, u, None, Source::Data)
    }

    #[test]
    fn comparisons_and_verdicts() {
        let s = DecisionRule::Simple;
        let ok = Requirement::decide(&spec("a", Comparison::AbsAtMost), q(-2.0, 0.1), s, 2.0);
        let bad = Requirement::decide(&spec("b", Comparison::AtMost), q(4.0, 0.0), s, 2.0);
        let nan = Requirement::decide(&spec("c", Comparison::AtMost), q(f64::NAN, 0.1), s, 2.0);
        let inf = Requirement::decide(
            &spec("c", Comparison::AtMost),
            q(f64::INFINITY, 0.1),
            s,
            2.0,
        );
        assert_eq!(ok.outcome, Verdict::Pass);
        assert_eq!(bad.outcome, Verdict::Fail);
        assert_eq!(nan.outcome, Verdict::Error);
        assert_eq!(inf.outcome, Verdict::Error);
        assert!(nan.detail.contains("not a number"), "{}", nan.detail);
        assert_eq!(verdict(std::slice::from_ref(&ok), None), Verdict::Pass);
        assert_eq!(verdict(&[ok.clone(), bad], None), Verdict::Fail);
        assert_eq!(verdict(&[ok.clone(), nan], None), Verdict::Error);
        assert_eq!(verdict(&[ok], Some(Verdict::Aborted)), Verdict::Aborted);
        assert_eq!(verdict(&[], None), Verdict::Error);
    }

    #[test]
    fn guarded_acceptance_has_an_indeterminate_band() {
        let g = DecisionRule::Guarded;
        let sp = spec("t", Comparison::AtMost);
        // Limit 3, u 0.1, k 2: accept ≤ 2.8, reject > 3.2.
        let at = |v: f64| Requirement::decide(&sp, q(v, 0.1), g, 2.0);
        assert_eq!(at(2.79).outcome, Verdict::Pass);
        assert_eq!(at(2.9).outcome, Verdict::Indeterminate);
        assert_eq!(at(3.1).outcome, Verdict::Indeterminate);
        assert_eq!(at(3.21).outcome, Verdict::Fail);
        assert_eq!(verdict(&[at(2.0), at(3.0)], None), Verdict::Indeterminate);
        // 2.5 u inside the limit, the risk of false acceptance is Φ(−2.5) ≈ 0.62 %.
        let r = at(2.75);
        assert!((r.p_false_accept.unwrap() - 0.00621).abs() < 1e-4, "{r:?}");
        assert_eq!(r.p_false_reject, Some(0.0));
        let f = at(3.2);
        assert_eq!(f.outcome, Verdict::Indeterminate);
        let f = at(3.3);
        assert!((f.p_false_reject.unwrap() - 0.00135).abs() < 1e-4, "{f:?}");
        // Few degrees of freedom widen the band (Student t).
        let wide = Requirement::decide(
            &sp,
            Quantity::new(2.79, 0.1, Some(5.0), Source::Data),
            g,
            2.0,
        );
        assert_eq!(wide.outcome, Verdict::Indeterminate);
        let risk = run_risk(&[at(2.75), at(3.3)]);
        assert!((risk.p_false_accept - 0.00621).abs() < 1e-4);
        assert!((risk.p_false_reject - 0.00135).abs() < 1e-4);
    }

    #[test]
    fn consistency_checks_state_their_false_alarm_rate() {
        let sp = spec("v2", Comparison::AtMost);
        let ok = Requirement::consistency(&sp, 0.5, 0.001, "T²");
        let bad = Requirement::consistency(&sp, 1e-5, 0.001, "T²");
        let nan = Requirement::consistency(&sp, f64::NAN, 0.001, "T²");
        assert_eq!(ok.outcome, Verdict::Pass);
        assert_eq!(bad.outcome, Verdict::Fail);
        assert_eq!(nan.outcome, Verdict::Error);
        assert!((ok.limit - 3.291).abs() < 1e-3, "{}", ok.limit);
        assert_eq!(ok.false_alarm_rate, Some(0.001));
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
