//! `report.html`: one self-contained page (no external resources) for the QA manager who signs
//! it: the verdict and what decided it first, then the requirements (failing rows highlighted),
//! every estimate with its 1σ, the identities of the unit, instruments and drives, the fixtures,
//! the log's name and hash, the sweeps as plots, the predicted transfer errors against their
//! limits, and a sign-off block. Built with `maud`, which escapes every value it writes.

use maud::{DOCTYPE, Markup, PreEscaped, html};

use super::notation::{self, num, signed};
use super::{PlanFigures, RunHeader};
use crate::config::BenchConfig;
use crate::plot::{Band, Histogram, LinePlot, Marker, RefLine, Series};
use crate::procedure::coverage::{self, SweepCoverage, step_number};
use crate::procedure::estimate::Estimate2;
use crate::procedure::evaluate::{Evaluation, OffsetsOut, ShaftResult};
use crate::procedure::measure::{Measurement, Role, Step};
use crate::procedure::requirements::{DecisionRule, Kind, Requirement, Verdict};
use crate::procedure::uncertainty::{Dof, Source};

const CSS: &str = r#"
:root { --pass:#1a7f37; --fail:#cf222e; --error:#9a6700; --aborted:#57606a; --indeterminate:#bf8700; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", Helvetica, Arial, sans-serif; margin: 1.5em auto; max-width: 1180px;
  padding: 0 1.2em; color: #1f2328; line-height: 1.4; }
h1 { font-size: 1.55em; margin: 0.3em 0; }
h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 2px solid #d0d7de; padding-bottom: 0.2em; }
h3 { font-size: 1.05em; margin: 1.2em 0 0.3em; }
table { border-collapse: collapse; margin: 0.6em 0 1em; width: 100%; font-size: 0.92em; }
td, th { border: 1px solid #d0d7de; padding: 4px 8px; text-align: left; vertical-align: top; }
th { background: #f3f4f6; }
td.num { text-align: right; white-space: nowrap; font-variant-numeric: tabular-nums; }
td.num .note { white-space: normal; display: block; }
table.requirements td:first-child { min-width: 13em; }
table.requirements td:nth-child(3) { min-width: 8em; max-width: 13em; }
table.requirements td:nth-child(7) { min-width: 8.5em; }
table.kv th { width: 28%; }
.mono { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.9em; word-break: break-all; }
.verdict { font-size: 2.2em; font-weight: bold; color: white; padding: 0.25em 0.8em;
  display: inline-block; border-radius: 6px; letter-spacing: 0.05em; }
.v-PASS { background: var(--pass); } .v-FAIL { background: var(--fail); }
.v-ERROR { background: var(--error); } .v-ABORTED { background: var(--aborted); }
.v-INDETERMINATE { background: var(--indeterminate); }
.summary { border-left: 6px solid #888; background: #f6f8fa; padding: 0.6em 1em; margin: 0.8em 0; }
.summary.s-PASS { border-color: var(--pass); } .summary.s-FAIL { border-color: var(--fail); background: #ffebe9; }
.summary.s-ERROR { border-color: var(--error); background: #fff8c5; } .summary.s-ABORTED { border-color: var(--aborted); }
.summary.s-INDETERMINATE { border-color: var(--indeterminate); background: #fff4d6; }
.summary ul { margin: 0.3em 0; padding-left: 1.3em; }
.o-PASS { color: var(--pass); font-weight: bold; } .o-FAIL { color: var(--fail); font-weight: bold; }
.o-ERROR { color: var(--error); font-weight: bold; } .o-ABORTED { color: var(--aborted); font-weight: bold; }
.o-INDETERMINATE { color: var(--indeterminate); font-weight: bold; }
tr.row-FAIL td { background: #ffebe9; } tr.row-ERROR td, tr.row-ABORTED td { background: #fff8c5; }
tr.row-INDETERMINATE td { background: #fff4d6; }
.risk { margin: 0.3em 0; }
.howto { border: 1px solid #d0d7de; padding: 0.4em 0.9em; margin: 0.6em 0 1em; }
.howto p { margin: 0.3em 0; }
.incomplete { color: var(--error); font-weight: bold; }
.note { color: #57606a; font-size: 0.9em; }
figure { margin: 0.8em 0 1.4em; }
figure svg { width: 100%; height: auto; display: block; }
figcaption { font-size: 0.9em; color: #57606a; margin-top: 0.2em; }
.signoff td, .signoff tbody th { height: 3.2em; vertical-align: bottom; }
.signoff th { width: 18%; }
@media print {
  body { margin: 0; max-width: none; font-size: 10pt; }
  .verdict, .summary, tr.row-FAIL td, tr.row-ERROR td, tr.row-ABORTED td, tr.row-INDETERMINATE td, th {
    -webkit-print-color-adjust: exact; print-color-adjust: exact; }
  table, figure, .summary, .signoff, .keep, .howto { break-inside: avoid; page-break-inside: avoid; }
  h1, h2, h3 { break-after: avoid; page-break-after: avoid; }
  section.sweep { break-before: auto; }
  a { color: inherit; text-decoration: none; }
}
@page { size: A4; margin: 14mm 12mm; }
"#;

/// The self-contained HTML report.
pub fn html(header: &RunHeader, cfg: &BenchConfig, e: &Evaluation, ms: &[Measurement]) -> String {
    let cov = coverage::of_run(cfg, ms);
    let v = e.verdict.as_str();
    let page = html! {
        (DOCTYPE)
        html lang="en" {
            head {
                meta charset="utf-8";
                meta name="viewport" content="width=device-width, initial-scale=1";
                title { "shaftcal " (header.unit_model) " " (header.unit_serial) " — " (v) }
                style { (PreEscaped(CSS)) }
            }
            body {
                header {
                    div class={ "verdict v-" (v) } id="verdict" { (v) }
                    h1 { "Shaft calibration of " (header.unit_model) " " (header.unit_serial) }
                    p class="note" {
                        "Run " b { (header.run_id) } " on " (header.station) ", operator "
                        (header.operator) ", finished " (header.finished_utc) "."
                    }
                    (risk(e))
                }
                (summary(header, e))
                @if let Some(p) = &header.plan { (plan_and_achieved(header, p)) }
                (requirements_table(cfg, e, &cov))
                (estimates_table(e, &cov))
                (identification(header, cfg))
                (sweeps(e, ms, &cov))
                (prediction(e))
                (signoff(header))
                footer class="note" {
                    p { "Generated by shaftcal " (header.software_version)
                        ". The complete record is report.json beside this file; "
                        "the per-requirement results for CI are junit.xml." }
                }
            }
        }
    };
    page.into_string()
}

/// The plan's predicted bench time and 1σ (`shaftcal plan`) next to what the run achieved.
fn plan_and_achieved(header: &RunHeader, p: &PlanFigures) -> Markup {
    let ratio = |a: Option<f64>, b: f64| a.filter(|_| b > 0.0).map(|a| a / b);
    let sigma = |v: f64| format!("{}″", num(v, 3));
    let overlapped = p.schedule == crate::config::bench_time::RunSchedule::Overlapped;
    let predicted_run = if overlapped {
        p.predicted_overlapped_s
    } else {
        p.predicted_sequential_s
    };
    html! {
        h2 id="plan" { "Plan and achieved" }
        p class="note" { (p.time_basis) "." }
        div class="keep" {
            table class="plan-time" {
                thead { tr { th { "step" } th { "predicted bench time" } th { "this run" } } }
                tbody {
                    @for s in &p.steps {
                        tr {
                            td { (s.step.title()) }
                            td class="num" { (notation::hms(s.predicted_s)) }
                            td class="num" { (s.achieved_s.map_or_else(|| "not reached".to_string(), notation::hms)) }
                        }
                    }
                    tr {
                        th { "whole run, " (p.schedule.as_str()) }
                        th class="num" { (notation::hms(predicted_run)) }
                        th class="num" { (notation::hms(header.duration_s)) }
                    }
                }
            }
            p class="note" {
                @if overlapped {
                    "The run took the overlapped schedule: its steps overlap, so their times add up to more than the run. Predicted for the sequential plan "
                    (notation::hms(p.predicted_sequential_s))
                } @else {
                    "Predicted for the overlapped schedule " (notation::hms(p.predicted_overlapped_s))
                }
                "; no schedule can be shorter than " (notation::hms(p.lower_bound_s)) "."
            }
        }
        div class="keep" {
            table class="plan-sigma" {
                thead { tr {
                    th { "estimate" } th { "component" } th { "predicted 1σ" } th { "this run's 1σ" }
                    th { "run / predicted" } th { "1σ limit" }
                } }
                tbody {
                    @for s in &p.sigma {
                        tr {
                            td { (notation::display_name(&s.name)) }
                            td { (notation::display_name(&s.component)) }
                            td class="num" { (sigma(s.predicted_as)) }
                            td class="num" { (s.achieved_as.map_or_else(|| "—".to_string(), sigma)) }
                            td class="num" { (ratio(s.achieved_as, s.predicted_as).map_or_else(|| "—".to_string(), |r| num(r, 2))) }
                            td class="num" { (s.limit_as.map_or_else(|| "—".to_string(), |l| notation::limit(l, "arcsec"))) }
                        }
                    }
                }
            }
        }
    }
}

/// What decided the verdict: failed requirements, why the run stopped, estimation problems.
fn summary(header: &RunHeader, e: &Evaluation) -> Markup {
    let v = e.verdict.as_str();
    let failed: Vec<&Requirement> = e
        .requirements
        .iter()
        .filter(|r| r.outcome == Verdict::Fail)
        .collect();
    let unmet: Vec<&Requirement> = e
        .requirements
        .iter()
        .filter(|r| matches!(r.outcome, Verdict::Error | Verdict::Aborted))
        .collect();
    let indeterminate: Vec<&Requirement> = e
        .requirements
        .iter()
        .filter(|r| r.outcome == Verdict::Indeterminate)
        .collect();
    let passed = e
        .requirements
        .iter()
        .filter(|r| r.outcome == Verdict::Pass)
        .count();
    html! {
        section class={ "summary s-" (v) } id="summary" {
            @match e.verdict {
                Verdict::Pass => p { b { "All " (e.requirements.len()) " requirements met." } }
                Verdict::Fail => p { b { (failed.len()) " of " (e.requirements.len()) " requirements failed:" } }
                Verdict::Error => p { b { "The run ended on an error; it cannot be signed off as calibrated." } }
                Verdict::Aborted => p { b { "The run was aborted by the operator; it cannot be signed off as calibrated." } }
                Verdict::Indeterminate => p { b { "A measured value lies within the guard band of its limit: neither accepted nor rejected." } }
            }
            @if let Some(why) = &header.stop_reason {
                p { "Why the run stopped (" code { (header.stop_kind.as_str()) } "): " (why) }
            }
            @if !failed.is_empty() {
                ul class="failed" {
                    @for r in &failed {
                        li {
                            b { (notation::display_name(&r.name)) } " "
                            (notation::beyond(r).unwrap_or_else(|| notation::display_name(&r.detail)))
                            " (step " (r.step) ")"
                            @if r.detail.contains("incomplete sweep") {
                                span class="incomplete" { " — from an incomplete sweep" }
                            }
                        }
                    }
                }
            }
            @if !indeterminate.is_empty() {
                p { (indeterminate.len()) " requirement" @if indeterminate.len() != 1 { "s" }
                    " within the guard band of the limit (neither accepted nor rejected; a re-measurement with more sets narrows the band):" }
                ul class="indeterminate" {
                    @for r in &indeterminate {
                        li {
                            b { (notation::display_name(&r.name)) } " "
                            (notation::measured(r).unwrap_or_default())
                            @if let (Some(a), Some(j)) = (r.acceptance_limit, r.rejection_limit) {
                                ": accepted up to " (notation::value(a, &r.unit)) ", rejected beyond " (notation::value(j, &r.unit))
                            }
                            @if let Some(p) = r.p_conforming {
                                ", P(within limit) = " (notation::probability(p))
                            }
                            " (step " (r.step) ")"
                        }
                    }
                }
            }
            @if !unmet.is_empty() {
                p { (unmet.len()) " requirement" @if unmet.len() != 1 { "s" } " not decided:" }
                ul {
                    @for r in &unmet {
                        li { (notation::display_name(&r.name)) ": " (notation::display_name(&r.detail)) }
                    }
                }
            }
            @for p in &e.problems {
                p { "Estimation problem: " (p) }
            }
            @if e.verdict != Verdict::Pass && passed > 0 {
                p class="note" { (passed) " of " (e.requirements.len()) " requirements passed." }
            }
        }
    }
}

/// Positions used (in the fit) and planned of the sweeps a requirement rests on, and whether
/// every planned position was measured.
fn positions(
    steps: &[Step],
    e: &Evaluation,
    cov: &[SweepCoverage],
) -> Option<(usize, usize, usize, bool)> {
    if steps.is_empty() {
        return None;
    }
    let (mut used, mut measured, mut planned, mut complete) = (0, 0, 0, true);
    for s in steps {
        if let Some(c) = cov.iter().find(|c| c.step == *s) {
            planned += c.planned;
            measured += c.measured;
            complete &= c.complete();
        }
        used += shaft(e, *s).map_or(0, |r| r.fit.n_used);
    }
    Some((used, measured, planned, complete))
}

fn shaft(e: &Evaluation, s: Step) -> Option<&ShaftResult> {
    match s {
        Step::InsShaft => e.ins_shaft.as_ref(),
        Step::StarShaft => e.star_shaft.as_ref(),
        Step::PitchShaft => e.pitch_shaft.as_ref(),
        Step::PitchReversal => e.pitch_reversal.as_ref(),
        _ => None,
    }
}

fn requirements_table(cfg: &BenchConfig, e: &Evaluation, cov: &[SweepCoverage]) -> Markup {
    html! {
        h2 id="requirements" { "Requirements" }
        table class="requirements" {
            thead { tr {
                th { "requirement" } th { "step" } th { "measured ± 1σ" } th { "limit" }
                th { "decision rule" } th { "P(within limit)" } th { "risk of the decision" }
                th { "sweep positions used / planned" } th { "outcome" }
            } }
            tbody {
                @for r in &e.requirements {
                    @let o = r.outcome.as_str();
                    @let pos = positions(&coverage::sweeps_of(&r.id, cfg), e, cov);
                    tr class={ "row-" (o) } id={ "req-" (r.id) } {
                        td { (notation::display_name(&r.name)) }
                        td { (r.step) }
                        td class="num" {
                            (notation::measured(r).unwrap_or_else(|| "not measured".into()))
                            @if let (Some(_), Some(src)) = (r.sigma, r.uncertainty_source) {
                                span class="note" { "ν = " (notation::dof(r.dof)) ", " (notation::source(src)) }
                            }
                        }
                        td class="num" { (notation::limit_form(r)) }
                        td { (decision_cell(r)) }
                        td class="num" { (r.p_conforming.map_or_else(|| "—".to_string(), notation::probability)) }
                        td { (risk_cell(r)) }
                        td class="num" {
                            @if let Some((used, measured, planned, complete)) = pos {
                                (used) " / " (planned)
                                @if !complete {
                                    br; span class="incomplete" { "incomplete: " (measured) " of " (planned) " measured" }
                                }
                            } @else { "—" }
                        }
                        td class={ "o-" (o) } { (o) }
                    }
                }
            }
        }
        (how_to_read(cfg))
        p class="note" {
            "Positions used are those kept in the sweep fits after the outlier rule (a position with a residual component beyond "
            (num(e.outlier_sigmas, 1)) " robust σ, 1.4826 × MAD, is rejected and the fit repeated once). "
            "A requirement computed from an incomplete sweep does not pass."
        }
        @let rejected = rejected_lines(e);
        @if !rejected.is_empty() {
            ul class="note" { @for l in &rejected { li { (l) } } }
        }
    }
}

/// The rule and its limits: "guarded acceptance: accept ≤ 28.9″, reject > 31.1″".
fn decision_cell(r: &Requirement) -> Markup {
    if r.kind == Kind::Consistency {
        return html! {
            "consistency check"
            @if let Some(a) = r.false_alarm_rate { br; span class="note" { "false-alarm rate " (notation::probability(a)) } }
        };
    }
    let Some(rule) = r.rule else {
        return html! { "—" };
    };
    html! {
        (notation::rule(rule))
        @if let (Some(a), Some(j)) = (r.acceptance_limit, r.rejection_limit) {
            @if rule == DecisionRule::Guarded {
                br; span class="note" { "accept ≤ " (notation::value(a, &r.unit)) ", reject > " (notation::value(j, &r.unit)) }
            }
        }
    }
}

/// The probability that the decision taken is wrong.
fn risk_cell(r: &Requirement) -> Markup {
    match (r.outcome, r.p_false_accept, r.p_false_reject) {
        (Verdict::Pass, Some(p), _) => html! { "false accept " (notation::probability(p)) },
        (Verdict::Fail, _, Some(p)) => html! { "false reject " (notation::probability(p)) },
        (Verdict::Indeterminate, ..) => html! { "not decided" },
        _ => html! { "—" },
    }
}

/// The run's overall risk, shown beside the verdict.
fn risk(e: &Evaluation) -> Markup {
    let r = &e.risk;
    html! {
        p class="risk" id="risk" {
            "Risk of this verdict: probability that an accepted requirement is in truth beyond its limit "
            b { (notation::probability(r.p_false_accept)) }
            @if e.verdict == Verdict::Fail && r.p_false_reject > 0.0 {
                "; that every rejected requirement is in truth within its limit " b { (notation::probability(r.p_false_reject)) }
            }
            "; false-alarm rate of the consistency checks together " (notation::probability(r.consistency_false_alarm)) "."
        }
    }
}

/// How to read the decision columns (guarded acceptance per ISO 14253-1 and JCGM 106).
fn how_to_read(cfg: &BenchConfig) -> Markup {
    let d = &cfg.limits.decision;
    html! {
        div class="howto note keep" {
            p { b { "How to read the decision. " }
                "Measured requirements are decided by guarded acceptance (ISO 14253-1, JCGM 106) unless marked simple: "
                "a value is accepted when it plus the guard band k·u (k = " (num(d.guard_k, 1))
                ", Student's t for an estimated σ with ν degrees of freedom) is within the limit, rejected when it minus the band is beyond it, "
                "and INDETERMINATE in between: neither accepted nor rejected. Simple acceptance compares the value itself with the limit. "
                "The rules are set in [limits.decision] of the configuration." }
            p { "P(within limit) is the probability that the true value is within the limit, given the measured value and its uncertainty. "
                "The risk of a decision is the probability that it is wrong: for an accepted value 1 − P(within limit) (false accept), "
                "for a rejected one P(within limit) (false reject). Consistency checks fail below their stated false-alarm rate." }
        }
    }
}

fn rejected_lines(e: &Evaluation) -> Vec<String> {
    let mut v = Vec::new();
    for s in [
        Step::InsShaft,
        Step::StarShaft,
        Step::PitchShaft,
        Step::PitchReversal,
    ] {
        if let Some(r) = shaft(e, s) {
            for x in &r.fit.rejected {
                v.push(format!(
                    "Step {}: position {} rejected, residual ({}″, {}″) beyond {}″.",
                    step_number(s),
                    x.index,
                    signed(x.residual_as[0], 2),
                    signed(x.residual_as[1], 2),
                    num(x.threshold_as, 2)
                ));
            }
        }
    }
    v
}

/// One row of the estimates table.
struct Row {
    quantity: String,
    value: String,
    sigma: String,
    /// Degrees of freedom of the σ and where it comes from.
    dof: String,
    source: String,
    basis: String,
}

impl Row {
    fn new(
        quantity: String,
        value: String,
        sigma: String,
        dof: Dof,
        source: Source,
        basis: String,
    ) -> Self {
        Row {
            quantity,
            value,
            sigma,
            dof: notation::dof(dof),
            source: notation::source(source).into(),
            basis,
        }
    }
}

fn pair(v: [f64; 2], decimals: usize) -> String {
    format!("({}″, {}″)", signed(v[0], decimals), signed(v[1], decimals))
}

fn tilt_row(quantity: &str, t: &Estimate2, basis: String) -> Row {
    let rho = t.cov_as2[0][1] / (t.sigma_as[0] * t.sigma_as[1]);
    let basis = if rho.is_finite() {
        format!("{basis}; correlation of the components {}", signed(rho, 2))
    } else {
        basis
    };
    Row::new(
        quantity.into(),
        pair(t.value_as, 2),
        format!("({}″, {}″)", num(t.sigma_as[0], 2), num(t.sigma_as[1], 2)),
        t.dof,
        t.source,
        basis,
    )
}

fn offsets_rows(o: &OffsetsOut, what: &str) -> Vec<Row> {
    let row = |q: String, v: String, u: f64, basis: &str| {
        Row::new(
            q,
            v,
            format!("{}″", num(u, 2)),
            o.dof,
            o.source,
            basis.into(),
        )
    };
    let c = &o.cov_as2;
    let r = |i: usize, j: usize| c[i][j] / (c[i][i] * c[j][j]).sqrt();
    let corr = |i: usize, j: usize| {
        let v = r(i, j);
        if v.is_finite() {
            signed(v, 2)
        } else {
            "—".into()
        }
    };
    vec![
        row(
            format!("ΔH₍₁₎ (eq. 1){what}"),
            format!("{}″", signed(o.dh1_as, 2)),
            o.dh_sigma_as,
            "four mutual-sighting means (step 4)",
        ),
        row(
            format!("ΔH_z = −ΔH₍₁₎{what}"),
            format!("{}°", signed(o.dh_z_deg, 6)),
            o.dh_sigma_as,
            "",
        ),
        row(
            format!("ρx{what}"),
            format!("{}″", signed(o.rho_x_as, 2)),
            o.rho_x_sigma_as,
            "cube-normal elevations (step 5)",
        ),
        row(
            format!("ρy{what}"),
            format!("{}″", signed(o.rho_y_as, 2)),
            o.rho_y_sigma_as,
            &format!(
                "cube-normal elevations (step 5); correlations ρx–ρy {}, ρx–ΔH_z {}, ρy–ΔH_z {}",
                corr(0, 1),
                corr(0, 2),
                corr(1, 2)
            ),
        ),
    ]
}

fn fit_basis(r: &ShaftResult, c: Option<&SweepCoverage>) -> String {
    let mut s = format!(
        "{} of {} positions used",
        r.fit.n_used,
        c.map_or(r.angles_deg.len(), |c| c.planned)
    );
    if let Some(c) = c.filter(|c| !c.complete()) {
        s.push_str(&format!(" (incomplete: {} measured)", c.measured));
    }
    s.push_str(&format!(
        ", {} rejected; fit RMS {}″, condition {}",
        r.fit.rejected.len(),
        num(r.fit.rms_as, 2),
        num(r.fit.cond, 1)
    ));
    s
}

fn estimates_table(e: &Evaluation, cov: &[SweepCoverage]) -> Markup {
    let mut rows: Vec<Row> = Vec::new();
    if let Some(a) = e.alignment.last() {
        let basis = format!("attempt {} of {} (steps 1–3)", a.attempt, e.alignment.len());
        for (i, (q, v)) in [
            ("INS alignment residual, roll φ_I", a.roll_as),
            ("INS alignment residual, pitch θ_I", a.pitch_as),
            ("INS alignment residual, heading ψ_I", a.heading_as),
        ]
        .into_iter()
        .enumerate()
        {
            rows.push(Row::new(
                q.into(),
                format!("{}″", signed(v, 2)),
                format!("{}″", num(a.sigma_as[i], 2)),
                a.dof,
                a.source,
                basis.clone(),
            ));
        }
    }
    if let Some(o) = &e.offsets {
        rows.extend(offsets_rows(o, ""));
    }
    if let Some(o) = &e.offsets_repeat {
        rows.extend(offsets_rows(o, ", repeat (V2)"));
    }
    let c = |s: Step| cov.iter().find(|c| c.step == s);
    for (q, s) in [
        ("INS azimuth-shaft tilt ε_β = (t₁, t₂)", Step::InsShaft),
        ("star azimuth-shaft tilt ε_γ = (t₁, t₂)", Step::StarShaft),
        ("pitch-shaft tilt (κ, i) at γ = 0°", Step::PitchShaft),
        ("pitch-shaft tilt (κ, i) at γ = 180°", Step::PitchReversal),
    ] {
        if let Some(r) = shaft(e, s) {
            rows.push(tilt_row(q, &r.tilt, fit_basis(r, c(s))));
            if let Some(t) = &r.tie {
                rows.push(tilt_row(
                    &format!("liquid-horizon tie of step {}", step_number(s)),
                    t,
                    "two liquid-horizon readings".into(),
                ));
            }
        }
    }
    if let Some(t) = &e.eps_theta {
        rows.push(tilt_row(
            "pitch-shaft tilt ε_θ = (κ, i), combined",
            t,
            "inverse-variance mean of γ = 0° and 180°".into(),
        ));
    }
    if let Some(q) = &e.return_to_zero {
        rows.push(Row::new(
            "return to zero (V1): largest change of a normal's elevation".into(),
            format!("{}″", num(q.value, 2)),
            format!("{}″", num(q.u, 2)),
            q.dof,
            q.source,
            String::new(),
        ));
    }
    html! {
        h2 id="estimates" { "Estimates" }
        table class="estimates" {
            thead { tr { th { "quantity" } th { "value" } th { "1σ" } th { "ν" } th { "σ from" } th { "basis" } } }
            tbody {
                @for r in &rows {
                    tr {
                        td { (r.quantity) }
                        td class="num" { (r.value) }
                        td class="num" { (r.sigma) }
                        td class="num" { (r.dof) }
                        td { (r.source) }
                        td class="note" { (r.basis) }
                    }
                }
            }
        }
        p class="note" {
            "1σ: standard uncertainty. ν: the degrees of freedom it rests on (∞: a configured, known σ). "
            "σ from: the scatter of this run's data, the configured reading noise of the theodolites "
            "(one set per sighting), or the configured noise as a prior combined with the data. "
            "Covariances of (ρx, ρy, ΔH_z) and of each tilt's components are in report.json and compensation.toml."
        }
    }
}

/// A JSON value in display form: strings bare, numbers rounded, versions as release.version.subversion (`4.2.0`), nested
/// objects as `key: value` pairs (never Rust `Debug` text of ours).
fn json_text(v: &serde_json::Value) -> String {
    use serde_json::Value;
    match v {
        Value::Null => "—".into(),
        Value::String(s) => s.clone(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.to_string(),
            (None, Some(f)) => {
                let s = num(f, 3);
                s.trim_end_matches('0').trim_end_matches('.').to_owned()
            }
            _ => n.to_string(),
        },
        Value::Array(a) => a.iter().map(json_text).collect::<Vec<_>>().join(" … "),
        Value::Object(o) => {
            let part = |k: &str| o.get(k).and_then(Value::as_i64);
            // A GeoCOM version triple reads release.version.subversion (as the instruments
            // print it: GeoCOM 1.50.0).
            match (
                part("release"),
                part("version"),
                part("subversion"),
                o.len(),
            ) {
                (Some(r), Some(v), Some(s), 3) => format!("{r}.{v}.{s}"),
                _ => o
                    .iter()
                    .map(|(k, v)| format!("{}: {}", k.replace('_', " "), json_text(v)))
                    .collect::<Vec<_>>()
                    .join("; "),
            }
        }
        other => other.to_string(),
    }
}

/// Records (a JSON map name → object, or a list of objects) as one table, one row per record, a
/// column per field.
fn records_table(title: &str, v: &serde_json::Value) -> Markup {
    let rows: Vec<(String, &serde_json::Value)> = match v {
        serde_json::Value::Object(map) => map.iter().map(|(k, v)| (k.clone(), v)).collect(),
        serde_json::Value::Array(list) => list
            .iter()
            .enumerate()
            .map(|(i, v)| {
                let name = ["axis", "name"]
                    .iter()
                    .find_map(|k| v.get(*k).map(json_text))
                    .unwrap_or_else(|| (i + 1).to_string());
                (name, v)
            })
            .collect(),
        _ => Vec::new(),
    };
    if rows.is_empty() {
        return html! {};
    }
    let mut columns: Vec<String> = Vec::new();
    for (_, rec) in &rows {
        if let Some(o) = rec.as_object() {
            for k in o.keys() {
                if !columns.contains(k) && (v.is_object() || k != "axis") {
                    columns.push(k.clone());
                }
            }
        }
    }
    html! {
        h3 { (title) }
        table class="records" {
            thead { tr {
                th { "name" }
                @for c in &columns { th { (c.replace('_', " ")) } }
                @if columns.is_empty() { th { "value" } }
            } }
            tbody {
                @for (name, rec) in &rows {
                    tr {
                        td { (name) }
                        @if columns.is_empty() {
                            td class="mono" { (json_text(rec)) }
                        } @else {
                            @for c in &columns {
                                td { (rec.get(c).map(json_text).unwrap_or_default()) }
                            }
                        }
                    }
                }
            }
        }
    }
}

fn identification(h: &RunHeader, cfg: &BenchConfig) -> Markup {
    let f = &cfg.fixtures;
    let p = &cfg.plan;
    let inst = &h.instruments;
    let known = ["theodolites", "drives", "ports"];
    html! {
        h2 id="identification" { "Unit, run and equipment" }
        table class="kv" {
            tbody {
                tr { th { "unit" } td { (h.unit_model) ", serial " b { (h.unit_serial) } } }
                tr { th { "run" } td class="mono" { (h.run_id) } }
                tr { th { "station, host" } td { (h.station) " on host " (h.hostname) " (" (h.backend) " backend)" } }
                tr { th { "operator" } td { (h.operator) } }
                tr { th { "started, finished (UTC)" } td { (h.started_utc) " — " (h.finished_utc)
                    @if h.duration_s > 0.0 { " (" (num(h.duration_s, 0)) " s)" } } }
                tr { th { "software" } td { "shaftcal " (h.software_version) } }
                tr { th { "configuration" } td { (h.config_path) br; span class="mono" { "SHA-256 " (h.config_sha256) } } }
                tr { th { "log" } td {
                    @match &h.log {
                        Some(l) => { (l.name) " (" (l.bytes) " bytes)" br; span class="mono" { "SHA-256 " (l.sha256) } }
                        None => { "run.mcap in the run folder; its SHA-256 is in the report.html beside it (this copy was written before the log was closed)" }
                    }
                } }
            }
        }
        @if inst.is_object() {
            (records_table("Theodolites", &inst["theodolites"]))
            (records_table("Drives", &inst["drives"]))
            (records_table("Ports", &inst["ports"]))
            @for (k, v) in inst.as_object().into_iter().flatten().filter(|(k, _)| !known.contains(&k.as_str())) {
                (records_table(k, v))
            }
        }
        h3 { "Fixture constants" }
        table class="kv" {
            tbody {
                tr { th { "cube C1 squareness σ_xy" } td { (num(f.c1_squareness_as, 2)) "″" } }
                tr { th { "mirror M tilt μ_M in the star frame" } td { (pair(f.mirror_m_as, 2)) } }
                tr { th { "S1 to the fore-aft target F" } td { (num(f.target_f_distance_m, 3)) " m" } }
                tr { th { "S1 centring offset, starboard" } td { (num(f.s1_centring_mm, 2)) " mm" } }
            }
        }
        h3 { "Plan" }
        table class="kv" {
            tbody {
                tr { th { "face pairs per sighting (steps 1–5)" } td { (p.sets) } }
                tr { th { "azimuth sweeps (steps 6, 7)" } td {
                    "full turn in " (num(p.azimuth_step_deg, 1)) "° steps, forward and back: "
                    (p.azimuth_stations_deg().len()) " positions" } }
                tr { th { "pitch sweeps (step 8)" } td {
                    "θ " (num(p.pitch_from_deg, 0)) "° … " (num(p.pitch_to_deg, 0)) "° in "
                    (num(p.pitch_step_deg, 1)) "° steps, forward and back: " (p.pitch_stations_deg().len()) " positions"
                    @if p.pitch_reversal { "; repeated at γ = 180°" } } }
                tr { th { "alignment attempts" } td { (p.alignment_attempts) } }
            }
        }
    }
}

/// Forward (true) or backward pass of each sweep reading, in the order of the result's vectors:
/// the plan goes forward over its angles, then back, so position k of `planned` is forward when
/// k < planned / 2.
fn passes(ms: &[Measurement], step: Step, planned: usize) -> Vec<bool> {
    let turn = planned.div_ceil(2) as u32;
    ms.iter()
        .filter(|m| m.step == step)
        .filter_map(|m| match m.role {
            Role::Sweep(k) => Some(k < turn),
            _ => None,
        })
        .collect()
}

const FWD: [&str; 2] = ["#0072b2", "#d55e00"];
const BWD: [&str; 2] = ["#56b4e9", "#e69f00"];

fn sweep_figures(
    title: &str,
    r: &ShaftResult,
    forward: &[bool],
    angle: &str,
    comp: [&str; 2],
    rms_limit: Option<f64>,
) -> Markup {
    let n = r.angles_deg.len();
    let fwd = |k: usize| forward.get(k).copied().unwrap_or(true);
    let mut readings = Vec::new();
    let (lo, hi) = r
        .angles_deg
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &a| {
            (l.min(a), h.max(a))
        });
    let t_mid = (n as f64 - 1.0) / 2.0;
    for k in 0..2 {
        for (pass, on) in [("forward", true), ("backward", false)] {
            let pts: Vec<(f64, f64)> = (0..n)
                .filter(|&j| fwd(j) == on)
                .map(|j| (r.angles_deg[j], r.readings_as[j][k]))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let s = Series::markers(format!("{} {pass}", comp[k]), pts);
            readings.push(pass_style(s, k, on));
        }
        if lo.is_finite() {
            let model: Vec<(f64, f64)> = (0..=200)
                .map(|j| {
                    let a = lo + (hi - lo) * j as f64 / 200.0;
                    (a, r.fit.predict(a.to_radians(), t_mid).0[k])
                })
                .collect();
            readings.push(
                Series::line(format!("{} fitted model", comp[k]), model)
                    .color(FWD[k])
                    .dash(if k == 0 { "" } else { "8 4" })
                    .no_markers(),
            );
        }
    }
    let rejected: Vec<(f64, f64)> = r
        .fit
        .rejected
        .iter()
        .filter(|x| x.index < n)
        .flat_map(|x| (0..2).map(move |k| (r.angles_deg[x.index], r.readings_as[x.index][k])))
        .collect();
    if !rejected.is_empty() {
        readings.push(
            Series::markers("rejected by the outlier rule", rejected)
                .color("#c0392b")
                .marker(Marker::Cross),
        );
    }
    let p = LinePlot {
        title: format!("{title}: readings and fitted model"),
        x_label: angle.into(),
        y_label: "reading [″]".into(),
        series: readings,
        ..Default::default()
    };
    let mut res = Vec::new();
    for (k, name) in comp.iter().enumerate() {
        for (pass, on) in [("forward", true), ("backward", false)] {
            let pts: Vec<(f64, f64)> = (0..n)
                .filter(|&j| fwd(j) == on)
                .map(|j| (r.angles_deg[j], r.fit.residuals_as[j][k]))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let s = Series::markers(format!("{name} residual, {pass}"), pts);
            res.push(pass_style(s, k, on));
        }
    }
    let s3 = 3.0 * r.fit.sigma_reading_as;
    let mut h_lines = Vec::new();
    if s3.is_finite() && s3 > 0.0 {
        h_lines.push(RefLine::dashed(
            s3,
            format!("±3σ̂ of one reading ({}″)", num(s3, 2)),
            "#57606a",
        ));
        h_lines.push(RefLine::dashed(-s3, "", "#57606a"));
    }
    let rp = LinePlot {
        title: format!("{title}: residuals (fit RMS {}″)", num(r.fit.rms_as, 2)),
        x_label: angle.into(),
        y_label: "residual [″]".into(),
        series: res,
        h_lines,
        bands: rms_limit
            .map(|l| Band {
                lo: -l,
                hi: l,
                label: format!("tolerance: fit RMS limit ±{}″", notation::limit(l, "")),
            })
            .into_iter()
            .collect(),
    };
    html! {
        figure { (p.to_markup()) }
        figure { (rp.to_markup())
            figcaption { "Residuals of the positions kept; the shaded band is the tolerance on the fit's RMS." }
        }
    }
}

fn sweeps(e: &Evaluation, ms: &[Measurement], cov: &[SweepCoverage]) -> Markup {
    let rms_limit = e
        .requirements
        .iter()
        .find(|r| r.id == "sweep_fit_rms")
        .map(|r| r.limit);
    let list = [
        (
            Step::InsShaft,
            "Step 6, INS azimuth shaft ε_β",
            "INS azimuth β [°]",
            ["u_x", "u_y"],
        ),
        (
            Step::StarShaft,
            "Step 7, star azimuth shaft ε_γ",
            "star azimuth γ [°]",
            ["u_x", "u_y"],
        ),
        (
            Step::PitchShaft,
            "Step 8a, pitch shaft ε_θ at γ = 0°",
            "pitch θ [°]",
            ["p₁ = −e", "p₂ = −ΔA"],
        ),
        (
            Step::PitchReversal,
            "Step 8b, pitch shaft ε_θ at γ = 180°",
            "pitch θ [°]",
            ["p₁ = −e", "p₂ = −ΔA"],
        ),
    ];
    html! {
        h2 id="sweeps" { "Sweeps" }
        p class="note" { "Forward pass: dark filled markers; backward pass: light open markers. Arcseconds (″) throughout." }
        @for (step, title, angle, comp) in list {
            @if let Some(r) = shaft(e, step) {
                section class="sweep" {
                    h3 { (title) }
                    @let planned = cov.iter().find(|c| c.step == step).map_or(r.angles_deg.len(), |c| c.planned);
                    (sweep_figures(title, r, &passes(ms, step, planned), angle, comp, rms_limit))
                }
            }
        }
    }
}

fn prediction(e: &Evaluation) -> Markup {
    let Some(p) = &e.prediction else {
        return html! {};
    };
    let limit_of = |id: &str| e.requirements.iter().find(|r| r.id == id).map(|r| r.limit);
    let c = &p.compensated;
    let hist = |title: &str,
                what: &str,
                samples: &[f64],
                st: &crate::budget::monte_carlo::Stats,
                id: &str| {
        let mut markers = vec![RefLine::dashed(
            st.p99_73,
            format!("p99.73 {}″", num(st.p99_73, 2)),
            "#333333",
        )];
        if let Some(l) = limit_of(id) {
            markers.push(RefLine::limit(
                l,
                format!("limit {}", notation::limit(l, "arcsec")),
            ));
        }
        Histogram {
            title: format!("{title} ({} draws)", c.draws),
            x_label: "worst error over the sweep [″]".into(),
            label: what.into(),
            samples: samples.to_vec(),
            bins: 30,
            markers,
        }
        .to_markup()
    };
    let u = &p.uncompensated;
    let xy = |v: &[f64]| {
        u.theta_deg
            .iter()
            .copied()
            .zip(v.iter().copied())
            .collect::<Vec<_>>()
    };
    let curves = LinePlot {
        title: "Transfer errors of the unit as estimated, before compensation".into(),
        x_label: "star-sensor pitch θ [°]".into(),
        y_label: "error [″]".into(),
        series: u
            .curves
            .iter()
            .flat_map(|c| {
                [
                    Series::line(
                        format!("heading CNS → INS e_B,D, schedule {}", c.schedule),
                        xy(&c.heading_to_ins_as),
                    ),
                    Series::line(
                        format!("level INS → CNS, schedule {}", c.schedule),
                        xy(&c.level_to_star_as),
                    ),
                ]
            })
            .collect(),
        ..Default::default()
    };
    html! {
        h2 id="prediction" { "Predicted transfer errors after compensation (V4)" }
        p {
            "After compensation the residual parameters are the estimation errors: the tilts and the offsets (ρx, ρy, ΔH_z) are drawn, each group with its full covariance Σ̂ "
            "(a multivariate Student t where Σ̂ rests on finite degrees of freedom), and propagated through the error model; "
            "the repeat difference of the offsets (V2) does not enter, it is a consistency check. "
            (c.draws) " draws over the sweep θ −80° … +80° (schedule " (c.schedule) "). "
            "Worst heading CNS → INS per sweep: p50 " (num(c.heading_to_ins.p50, 2)) "″, p99.73 "
            (num(c.heading_to_ins.p99_73, 2)) "″. Worst level INS → CNS: p50 " (num(c.level_to_star.p50, 2))
            "″, p99.73 " (num(c.level_to_star.p99_73, 2)) "″."
        }
        figure { (hist("Compensated: worst heading error CNS → INS per sweep", "draws (worst |e_B,D| of a sweep)", &c.heading_samples, &c.heading_to_ins, "predicted_heading_to_ins")) }
        figure { (hist("Compensated: worst level error INS → CNS per sweep", "draws (worst level error of a sweep)", &c.level_samples, &c.level_to_star, "predicted_level_to_star")) }
        figure { (curves.to_markup()) }
    }
}

fn signoff(h: &RunHeader) -> Markup {
    html! {
        section class="signoff keep" {
            h2 id="signoff" { "Sign-off" }
            table class="signoff" {
                thead { tr { th { "" } th { "name" } th { "signature" } th { "date" } } }
                tbody {
                    tr { th { "Tested by" } td { (h.operator) } td {} td {} }
                    tr { th { "Reviewed by" } td {} td {} td {} }
                    tr { th { "Approved by (QA)" } td {} td {} td {} }
                }
            }
        }
    }
}

/// The colour and marker of component `k` of a sweep's forward (`on`) or backward pass: the
/// readings and the residual plots tell the passes apart the same way.
fn pass_style(s: Series, k: usize, forward: bool) -> Series {
    match (forward, k == 0) {
        (true, true) => s.color(FWD[k]).marker(Marker::Circle),
        (true, false) => s.color(FWD[k]).marker(Marker::Triangle),
        (false, true) => s.color(BWD[k]).marker(Marker::Square),
        (false, false) => s.color(BWD[k]).marker(Marker::Diamond),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_values_read_in_their_display_form() {
        let geocom = serde_json::json!({"release": 1, "version": 50, "subversion": 0});
        assert_eq!(json_text(&geocom), "1.50.0");
        let identity = serde_json::json!({"vendor_id": 1447, "serial": 42});
        assert_eq!(json_text(&identity), "serial: 42; vendor id: 1447");
        assert_eq!(json_text(&serde_json::json!([-86.0, 86.0])), "−86 … 86");
        assert_eq!(json_text(&serde_json::Value::Null), "—");
    }
}
