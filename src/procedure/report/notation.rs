//! The reports' one notation: arcseconds as ″, degrees as °, Greek symbols for the model's
//! quantities, a true minus sign, limits rounded.

use crate::procedure::requirements::{Comparison, DecisionRule, Requirement};
use crate::procedure::uncertainty::{Dof, Source};

/// A requirement's name in the reports' notation ("pitch-shaft tilt |(κ, i)|").
pub fn display_name(name: &str) -> String {
    // Longest words first, so that "theta" is not taken for "eta".
    const WORDS: [(&str, &str); 17] = [
        (" arcsec", "″"),
        ("t_gamma", "t_γ"),
        ("t_beta", "t_β"),
        ("rho_x", "ρx"),
        ("rho_y", "ρy"),
        ("kappa", "κ"),
        ("gamma", "γ"),
        ("theta", "θ"),
        ("beta", "β"),
        ("sigmas", "σ"),
        ("sigma", "σ"),
        ("dH", "ΔH"),
        (" deg", "°"),
        ("CNS -> INS", "CNS → INS"),
        ("INS -> CNS", "INS → CNS"),
        ("->", "→"),
        ("arcsec", "″"),
    ];
    let mut s = name.to_owned();
    for (from, to) in WORDS {
        s = s.replace(from, to);
    }
    s
}

/// The symbol of a unit: ″ for arcseconds, σ for sigmas, else the unit after a space.
pub fn unit_suffix(unit: &str) -> String {
    match unit {
        "arcsec" | "as" => "″".into(),
        "deg" => "°".into(),
        "sigma" => " σ".into(),
        "" => String::new(),
        u => format!(" {u}"),
    }
}

/// A signed number with a true minus sign.
pub fn num(v: f64, decimals: usize) -> String {
    if !v.is_finite() {
        return "not finite".into();
    }
    let s = format!("{v:.decimals$}");
    let zero = s
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.');
    if zero {
        s.trim_start_matches('-').to_owned()
    } else {
        s.replace('-', "−")
    }
}

/// A signed number with an explicit sign.
pub fn signed(v: f64, decimals: usize) -> String {
    let s = num(v, decimals);
    if v > 0.0 && !s.chars().all(|c| c == '0' || c == '.') {
        format!("+{s}")
    } else {
        s
    }
}

/// A value with its unit: `45.30″`, `3.21 σ`.
pub fn value(v: f64, unit: &str) -> String {
    format!("{}{}", num(v, 2), unit_suffix(unit))
}

/// A limit rounded for print: at most two decimals, trailing zeros dropped (`30″`, `4.32 σ`).
pub fn limit(v: f64, unit: &str) -> String {
    let s = num(v, 2);
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    };
    format!("{s}{}", unit_suffix(unit))
}

/// The limit in its comparison form: `|x| ≤ 20″`, `≤ 30″`. Unmeasured requirements show the
/// same form as measured ones.
pub fn limit_form(r: &Requirement) -> String {
    match r.comparison {
        Comparison::AbsAtMost => format!("|x| ≤ {}", limit(r.limit, &r.unit)),
        Comparison::AtMost => format!("≤ {}", limit(r.limit, &r.unit)),
    }
}

/// What was found beyond the limit: "45.30″ > 30″", "|−25.10″| > 20″".
pub fn beyond(r: &Requirement) -> Option<String> {
    let v = r.measured?;
    Some(match r.comparison {
        Comparison::AbsAtMost => format!("|{}| > {}", value(v, &r.unit), limit(r.limit, &r.unit)),
        Comparison::AtMost => format!("{} > {}", value(v, &r.unit), limit(r.limit, &r.unit)),
    })
}

/// A measured value with its 1σ, if known: `45.30″ ± 0.21″`.
pub fn measured(r: &Requirement) -> Option<String> {
    let v = r.measured?;
    Some(match r.sigma {
        Some(s) => format!("{} ± {}", value(v, &r.unit), value(s, &r.unit)),
        None => value(v, &r.unit),
    })
}

/// Degrees of freedom for print: `16`, `∞` for a configured (known) σ.
pub fn dof(d: Dof) -> String {
    match d {
        None => "∞".into(),
        Some(n) if n.is_finite() => format!("{n:.0}"),
        Some(_) => "∞".into(),
    }
}

/// Where a standard uncertainty comes from, in words.
pub fn source(s: Source) -> &'static str {
    match s {
        Source::Data => "data",
        Source::ConfiguredReadingNoise => "configured reading noise",
        Source::Combined => "combined (configured prior and data)",
    }
}

/// A decision rule in words.
pub fn rule(r: DecisionRule) -> &'static str {
    match r {
        DecisionRule::Simple => "simple acceptance",
        DecisionRule::Guarded => "guarded acceptance",
    }
}

/// A probability for print, as a percentage: `99.73 %`, `0.012 %`, `< 0.0001 %`. The
/// probabilities printed come from a distribution's tail, so a tail that rounds to nothing (or
/// underflows to exactly 0 or 1) is printed as the bound it is below, never as a certainty.
pub fn probability(p: f64) -> String {
    if !p.is_finite() {
        return "not finite".into();
    }
    let pc = 100.0 * p;
    if pc < 1e-4 {
        "< 0.0001 %".into()
    } else if pc > 100.0 - 1e-4 {
        "> 99.9999 %".into()
    } else if pc < 0.1 {
        format!("{} %", num(pc, 4))
    } else {
        format!("{} %", num(pc, 2))
    }
}

/// The uncertainty, rule and risk of a decided requirement in one plain line, for the JUnit
/// messages: "1σ 0.21″ (ν = 16, data); guarded acceptance: accept ≤ 29.5″, reject > 30.5″;
/// P(within limit) 99.98 %; false accept 0.02 %".
pub fn decision(r: &Requirement) -> String {
    let mut parts = Vec::new();
    if let (Some(u), Some(src)) = (r.sigma, r.uncertainty_source) {
        parts.push(format!(
            "1σ {} (ν = {}, {})",
            value(u, &r.unit),
            dof(r.dof),
            source(src)
        ));
    }
    if let Some(ru) = r.rule {
        let mut s = rule(ru).to_string();
        if let (DecisionRule::Guarded, Some(a), Some(j)) =
            (ru, r.acceptance_limit, r.rejection_limit)
        {
            s.push_str(&format!(
                ": accept ≤ {}, reject > {}",
                value(a, &r.unit),
                value(j, &r.unit)
            ));
        }
        parts.push(s);
    }
    if let Some(a) = r.false_alarm_rate {
        parts.push(format!(
            "consistency check, false-alarm rate {}",
            probability(a)
        ));
    }
    if let Some(p) = r.p_conforming {
        parts.push(format!("P(within limit) {}", probability(p)));
    }
    if let Some(p) = r.p_false_accept.filter(|_| r.p_false_reject == Some(0.0)) {
        parts.push(format!("false accept {}", probability(p)));
    }
    if let Some(p) = r.p_false_reject.filter(|_| r.p_false_accept == Some(0.0)) {
        parts.push(format!("false reject {}", probability(p)));
    }
    parts.join("; ")
}

/// Seconds as `1h02m03s`, `2m03s` or `3.4s`.
pub fn hms(s: f64) -> String {
    if !s.is_finite() {
        return "-".into();
    }
    let r = s.round() as u64;
    match r {
        _ if s < 60.0 => format!("{s:.1}s"),
        _ if r < 3600 => format!("{}m{:02}s", r / 60, r % 60),
        _ => format!("{}h{:02}m{:02}s", r / 3600, (r % 3600) / 60, r % 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn notation() {
        assert_eq!(
            display_name("pitch-shaft tilt |(kappa, i)|"),
            "pitch-shaft tilt |(κ, i)|"
        );
        assert_eq!(
            display_name("repeat of dH, rho_x, rho_y: largest change"),
            "repeat of ΔH, ρx, ρy: largest change"
        );
        assert_eq!(
            display_name("pitch tilt at gamma 0 and 180 deg agree (sigmas of the difference)"),
            "pitch tilt at γ 0 and 180° agree (σ of the difference)"
        );
        assert_eq!(limit(30.0, "arcsec"), "30″");
        assert_eq!(limit(4.3219, "sigma"), "4.32 σ");
        assert_eq!(limit(2.5, "arcsec"), "2.5″");
        assert_eq!(num(-0.001, 2), "0.00");
        assert_eq!(num(-1.5, 1), "−1.5");
        assert_eq!(signed(1.5, 1), "+1.5");
        let r = Requirement::measured(
            "x",
            "x",
            "8",
            45.3,
            None,
            Comparison::AtMost,
            30.0,
            "arcsec",
        );
        assert_eq!(beyond(&r).as_deref(), Some("45.30″ > 30″"));
        assert_eq!(dof(None), "∞");
        assert_eq!(dof(Some(16.0)), "16");
        assert_eq!(probability(0.0), "< 0.0001 %");
        assert_eq!(probability(1.0), "> 99.9999 %");
        assert_eq!(probability(0.9973), "99.73 %");
        assert_eq!(probability(0.000_123), "0.0123 %");
        assert_eq!(probability(1e-9), "< 0.0001 %");
    }
}
