//! The self-contained HTML control chart of `shaftcal results trend PARAM --html FILE`: the
//! individuals chart (SVG) with centre line, control limits, 1σ/2σ zones and the specification
//! limit, points that break a rule marked, the rules stated, and the capability. Generated with
//! `maud` (every text escaped), no scripts, no external resources.

use std::fmt::Write as _;

use maud::{DOCTYPE, Markup, PreEscaped, html};

use super::query::{Scope, Series};
use super::spc::{ControlChart, Rule};
use crate::procedure::requirements::Comparison;

const W: f64 = 1000.0;
const H: f64 = 420.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 20.0;
const BOTTOM: f64 = 40.0;

/// The rules broken at each point, as text.
fn rules_at(chart: &ControlChart, i: usize) -> Vec<Rule> {
    chart
        .signals
        .iter()
        .filter(|s| s.index == i)
        .map(|s| s.rule)
        .collect()
}

fn scope_text(s: Scope) -> &'static str {
    match s {
        Scope::LatestPassPerUnit => "each unit's latest PASS run",
        Scope::AllRuns => "every run",
    }
}

/// The spec limit lines: `+L` and, for `|x| ≤ L`, `−L`.
fn spec_lines(series: &Series) -> Vec<f64> {
    match series.spec {
        Some(s) if s.comparison == Comparison::AbsAtMost => vec![s.limit, -s.limit],
        Some(s) => vec![s.limit],
        None => vec![],
    }
}

fn svg(series: &Series, chart: &ControlChart) -> Markup {
    let values: Vec<f64> = series.points.iter().map(|p| p.value).collect();
    let specs = spec_lines(series);
    let (mut lo, mut hi) = values
        .iter()
        .chain(&[chart.lcl, chart.ucl])
        .chain(&specs)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    if !(hi > lo) {
        lo -= 1.0;
        hi += 1.0;
    }
    let pad = 0.05 * (hi - lo);
    let (lo, hi) = (lo - pad, hi + pad);
    let n = values.len().max(2);
    let x = |i: usize| LEFT + (W - LEFT - RIGHT) * i as f64 / (n - 1) as f64;
    let y = |v: f64| TOP + (H - TOP - BOTTOM) * (hi - v) / (hi - lo);
    let mut path = String::new();
    for (i, v) in values.iter().enumerate() {
        let _ = write!(
            path,
            "{}{:.2},{:.2} ",
            if i == 0 { "M" } else { "L" },
            x(i),
            y(*v)
        );
    }
    let ticks: Vec<f64> = (0..=5).map(|k| lo + (hi - lo) * k as f64 / 5.0).collect();
    let hline = |v: f64, class: &'static str, label: String| {
        html! {
            line class=(class) x1=(LEFT) x2=(W - RIGHT) y1=(y(v)) y2=(y(v)) {}
            text class="lbl" x=(W - RIGHT - 4.0) y=(y(v) - 3.0) text-anchor="end" { (label) }
        }
    };
    html! {
        svg xmlns="http://www.w3.org/2000/svg" viewBox=(format!("0 0 {W} {H}")) role="img"
            aria-label=(format!("individuals chart of {}", series.param)) {
            rect x=(LEFT) y=(TOP) width=(W - LEFT - RIGHT) height=(H - TOP - BOTTOM) class="frame" {}
            @for t in &ticks {
                line class="grid" x1=(LEFT) x2=(W - RIGHT) y1=(y(*t)) y2=(y(*t)) {}
                text class="tick" x=(LEFT - 6.0) y=(y(*t) + 4.0) text-anchor="end" { (format!("{t:.3}")) }
            }
            @for k in [1.0, 2.0] {
                (hline(chart.mean + k * chart.sigma, "zone", format!("+{k}σ")))
                (hline(chart.mean - k * chart.sigma, "zone", format!("−{k}σ")))
            }
            (hline(chart.ucl, "cl", format!("UCL {:.3}", chart.ucl)))
            (hline(chart.lcl, "cl", format!("LCL {:.3}", chart.lcl)))
            (hline(chart.mean, "centre", format!("centre {:.3}", chart.mean)))
            @for s in &specs {
                (hline(*s, "spec", format!("spec limit {s}")))
            }
            path class="series" d=(path) {}
            @for (i, p) in series.points.iter().enumerate() {
                @let rules = rules_at(chart, i);
                circle cx=(x(i)) cy=(y(p.value)) r=(if rules.is_empty() { 2.5 } else { 4.5 })
                    class=(if rules.is_empty() { "pt" } else { "pt signal" }) {
                    title {
                        (format!("{} unit {} {}: {:.4} {}", p.run_id, p.unit_serial, p.started_utc, p.value, series.unit))
                        @if !rules.is_empty() {
                            (format!(" — rule {}", rules.iter().map(|r| r.number().to_string()).collect::<Vec<_>>().join(", ")))
                        }
                    }
                }
            }
            text class="axis" x=(LEFT) y=(H - 12.0) {
                (series.points.first().map_or("", |p| p.started_utc.as_str()))
            }
            text class="axis" x=(W - RIGHT) y=(H - 12.0) text-anchor="end" {
                (series.points.last().map_or("", |p| p.started_utc.as_str()))
            }
            text class="axis" x=(W / 2.0) y=(H - 12.0) text-anchor="middle" {
                (format!("{} points in order of the runs' start", series.points.len()))
            }
            text class="axis" x="14" y=(H / 2.0) transform=(format!("rotate(-90 14 {})", H / 2.0)) text-anchor="middle" {
                (format!("{} [{}]", series.param, series.unit))
            }
        }
    }
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;max-width:1100px}\
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:left}\
th{background:#f3f3f3}svg{max-width:100%;height:auto;background:#fff}\
.frame{fill:none;stroke:#999}.grid{stroke:#eee}.zone{stroke:#bbb;stroke-dasharray:2 4}\
.cl{stroke:#cf222e;stroke-dasharray:6 4}.centre{stroke:#1a7f37}.spec{stroke:#8250df;stroke-width:2}\
.series{fill:none;stroke:#0969da;stroke-width:1}.pt{fill:#0969da}.signal{fill:#cf222e}\
.tick,.lbl,.axis{font-size:12px;fill:#333}.bad{color:#cf222e;font-weight:bold}.good{color:#1a7f37;font-weight:bold}";

/// The whole page.
pub fn html_page(series: &Series, chart: Option<&ControlChart>) -> String {
    let page = html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                title { (format!("shaftcal control chart — {}", series.param)) }
                style { (PreEscaped(STYLE)) }
            }
            body {
                h1 { "Control chart: " (series.param) }
                p {
                    (format!("Individuals chart of the {} {} over {}, {} points.",
                        series.kind, series.param, scope_text(series.scope), series.points.len()))
                }
                @match chart {
                    None => p class="bad" { "Fewer than two points: no chart." }
                    Some(c) => {
                        table {
                            tr { th { "centre line x̄" } td { (format!("{:.4} {}", c.mean, series.unit)) } }
                            tr { th { "σ̂ = MR̄ / 1.128 (within)" } td { (format!("{:.4} (MR̄ {:.4})", c.sigma, c.mr_bar)) } }
                            tr { th { "control limits x̄ ± 3σ̂" } td { (format!("{:.4} … {:.4}", c.lcl, c.ucl)) } }
                            tr { th { "overall standard deviation s" } td { (format!("{:.4}", c.sigma_overall)) } }
                            tr {
                                th { "specification limit" }
                                td {
                                    @match series.spec {
                                        Some(s) if s.comparison == Comparison::AbsAtMost => (format!("|x| ≤ {} {}", s.limit, series.unit)),
                                        Some(s) => (format!("x ≤ {} {} (one-sided)", s.limit, series.unit)),
                                        None => "none (an estimate; trend a requirement id for its limit)",
                                    }
                                }
                            }
                            tr {
                                th { "capability Cpk (σ̂) / Ppk (s)" }
                                td {
                                    @match c.capability {
                                        Some(k) => span class=(if k.cpk >= 1.33 { "good" } else { "bad" }) {
                                            (format!("Cpk {:.2} / Ppk {:.2}", k.cpk, k.ppk))
                                        }
                                        None => "not computed (no limit, or no variation)",
                                    }
                                }
                            }
                        }
                        (svg(series, c))
                        h2 { "Rules" }
                        p { "A red point completes one of these patterns (σ is σ̂ above):" }
                        ol {
                            @for r in Rule::ALL {
                                li { (r.text()) " — " (c.signals.iter().filter(|s| s.rule == r).count()) " point(s)" }
                            }
                        }
                        @if !c.signals.is_empty() {
                            h2 { "Points that break a rule" }
                            table {
                                tr { th { "run" } th { "unit" } th { "station" } th { "started (UTC)" } th { "value" } th { "rules" } }
                                @for (i, p) in series.points.iter().enumerate() {
                                    @let rules = rules_at(c, i);
                                    @if !rules.is_empty() {
                                        tr {
                                            td { (p.run_id) } td { (p.unit_serial) } td { (p.station) } td { (p.started_utc) }
                                            td { (format!("{:.4}", p.value)) }
                                            td { (rules.iter().map(|r| r.number().to_string()).collect::<Vec<_>>().join(", ")) }
                                        }
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    };
    page.into_string()
}
