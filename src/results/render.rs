//! Plain-text tables of the results for the terminal.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use super::bench::{InstrumentHealth, ReferenceSource};
use super::query::{RunRow, Series, UnitHistory};
use super::spc::{ControlChart, Rule};
use super::store::Tally;
use crate::procedure::requirements::Comparison;

/// `results list`.
pub fn runs_table(runs: &[RunRow]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<34} {:<14} {:<18} {:<20} {:<8} failed / stopped",
        "run", "unit", "station", "started (UTC)", "verdict"
    );
    for r in runs {
        let why = match (&r.stop_reason, r.failed.is_empty()) {
            (Some(reason), _) => format!("{}: {reason}", r.stop_kind),
            (None, false) => r.failed.join(", "),
            (None, true) => String::new(),
        };
        let _ = writeln!(
            s,
            "{:<34} {:<14} {:<18} {:<20} {:<8} {why}",
            r.run_id, r.unit_serial, r.station, r.started_utc, r.verdict
        );
    }
    let _ = writeln!(s, "{} run(s)", runs.len());
    s
}

/// The estimates shown as columns of a unit's history.
const HISTORY_COLUMNS: [&str; 8] = [
    "eps_beta.t1",
    "eps_beta.t2",
    "eps_gamma.t1",
    "eps_gamma.t2",
    "eps_theta.kappa",
    "eps_theta.i",
    "rho_x",
    "rho_y",
];

/// `results unit SERIAL`.
pub fn unit_history(h: &UnitHistory) -> String {
    let mut s = String::new();
    if h.runs.is_empty() {
        let _ = writeln!(s, "no stored run of unit {}", h.serial);
        return s;
    }
    let _ = writeln!(
        s,
        "unit {} ({}): {} run(s)",
        h.serial,
        h.runs[0].unit_model,
        h.runs.len()
    );
    let _ = writeln!(s);
    for (k, r) in h.runs.iter().enumerate() {
        let kind = if k == 0 { "first run" } else { "retest" };
        let why = match (&r.stop_reason, r.failed.is_empty()) {
            (Some(reason), _) => format!(" ({}: {reason})", r.stop_kind),
            (None, false) => format!(" (failed: {})", r.failed.join(", ")),
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "  #{:<3} {} {:<9} {:<8} {} at {}{why}",
            k + 1,
            r.started_utc,
            kind,
            r.verdict,
            r.run_id,
            r.station
        );
    }
    let mut by_run: BTreeMap<&str, BTreeMap<&str, (f64, Option<f64>)>> = BTreeMap::new();
    for e in &h.estimates {
        by_run
            .entry(&e.run_id)
            .or_default()
            .insert(&e.name, (e.value, e.sigma));
    }
    let _ = writeln!(s, "\n  estimates over time, arcsec (± 1σ):");
    let _ = write!(s, "  {:<5}", "run");
    for c in HISTORY_COLUMNS {
        let _ = write!(s, " {c:>16}");
    }
    let _ = writeln!(s);
    for (k, r) in h.runs.iter().enumerate() {
        let _ = write!(s, "  #{:<4}", k + 1);
        let est = by_run.get(r.run_id.as_str());
        for c in HISTORY_COLUMNS {
            let cell = match est.and_then(|m| m.get(c)) {
                Some((v, Some(sd))) => format!("{v:.2} ± {sd:.2}"),
                Some((v, None)) => format!("{v:.2}"),
                None => "—".into(),
            };
            let _ = write!(s, " {cell:>16}");
        }
        let _ = writeln!(s);
    }
    s
}

/// `results trend PARAM`.
pub fn trend(series: &Series, chart: Option<&ControlChart>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} ({}, {}): {} point(s)",
        series.param,
        series.kind,
        series.unit,
        series.points.len()
    );
    let Some(c) = chart else {
        let _ = writeln!(s, "fewer than two points: no chart");
        return s;
    };
    let _ = writeln!(
        s,
        "  centre {:.4}, control limits {:.4} … {:.4} (σ̂ = MR̄/1.128 = {:.4}; overall s = {:.4})",
        c.mean, c.lcl, c.ucl, c.sigma, c.sigma_overall
    );
    match (series.spec, c.capability) {
        (Some(sp), cap) => {
            let lim = match sp.comparison {
                Comparison::AbsAtMost => format!("|x| ≤ {}", sp.limit),
                Comparison::AtMost => format!("x ≤ {} (one-sided)", sp.limit),
            };
            let cap = cap.map_or("not computed (no variation)".to_string(), |k| {
                format!(
                    "Cpk {:.2}, Ppk {:.2}{}",
                    k.cpk,
                    k.ppk,
                    if k.cpk < 1.33 { " (below 1.33)" } else { "" }
                )
            });
            let _ = writeln!(s, "  specification {lim}: {cap}");
        }
        (None, _) => {
            let _ = writeln!(s, "  no specification limit (an estimate): no Cpk");
        }
    }
    for r in Rule::ALL {
        let hits: Vec<&str> = c
            .signals
            .iter()
            .filter(|x| x.rule == r)
            .map(|x| series.points[x.index].run_id.as_str())
            .collect();
        let _ = write!(
            s,
            "  rule {}: {}: {} point(s)",
            r.number(),
            r.text(),
            hits.len()
        );
        if !hits.is_empty() {
            let shown: Vec<&str> = hits.iter().rev().take(5).rev().copied().collect();
            let _ = write!(
                s,
                ", {}{}",
                if hits.len() > 5 { "latest: " } else { "" },
                shown.join(", ")
            );
        }
        let _ = writeln!(s);
    }
    s
}

/// `results bench`.
pub fn bench(health: &[InstrumentHealth]) -> String {
    let mut s = String::new();
    if health.is_empty() {
        let _ = writeln!(s, "no instrument errors stored yet");
        return s;
    }
    for h in health {
        let from = match &h.reference.source {
            ReferenceSource::Configured => "certificate ([results.reference])".to_string(),
            ReferenceSource::FirstRun(id) => format!("first stored run {id}"),
        };
        let _ = writeln!(
            s,
            "theodolite {} ({}), last at {}: reference from {}: c {:.2}\", i {:.2}\", a {}; tolerance {}\"",
            h.serial,
            h.model,
            h.station,
            from,
            h.reference.collimation_as,
            h.reference.index_as,
            h.reference
                .tilt_axis_as
                .map_or("—".to_string(), |a| format!("{a:.2}\"")),
            h.tolerance_as
        );
        let _ = writeln!(
            s,
            "  {:<20} {:<34} {:>9} {:>9} {:>9} {:>6}",
            "started (UTC)", "run", "c [\"]", "i [\"]", "a [\"]", "pairs"
        );
        let skip = h.points.len().saturating_sub(20);
        if skip > 0 {
            let _ = writeln!(s, "  … {skip} earlier run(s)");
        }
        for p in &h.points[skip..] {
            let _ = writeln!(
                s,
                "  {:<20} {:<34} {:>9.2} {:>9.2} {:>9} {:>6}",
                p.started_utc,
                p.run_id,
                p.collimation_as,
                p.index_as,
                p.tilt_axis_as
                    .map_or("—".to_string(), |a| format!("{a:.2}")),
                p.face_pairs
            );
        }
        if h.warnings.is_empty() {
            let _ = writeln!(s, "  OK: within tolerance of its reference");
        }
        for w in &h.warnings {
            let _ = writeln!(s, "  WARNING: {w}");
        }
        let _ = writeln!(s);
    }
    s
}

/// `results sync` and `results import`.
pub fn tally(what: &str, t: &Tally) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{what}: {} stored, {} already stored, {} failed",
        t.stored.len(),
        t.already.len(),
        t.failed.len()
    );
    for id in &t.stored {
        let _ = writeln!(s, "  stored {id}");
    }
    for (p, e) in &t.failed {
        let _ = writeln!(s, "  FAILED {}: {e}", p.display());
    }
    s
}
