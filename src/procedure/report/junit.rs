//! `junit.xml`: one test case per requirement, in the Ant JUnit format that CI servers read
//! (validated against the published schema in `tests/data/JUnit.xsd`). Written with the
//! `quick-xml` writer, which escapes every attribute and text.
//!
//! - `time` on every test case (the wall time of the steps the requirement rests on; 0 for one
//!   computed after the acquisition) and on the suite (the run's wall time);
//! - a failure (`type="out_of_limit"`) for a requirement measured beyond its limit, a failure
//!   (`type="indeterminate"`) for one within the guard band of its limit, an error
//!   (`type="not_measured"`, `"aborted"` or `"incomplete_sweep"`) for one that was not decided;
//! - the uncertainty (1σ, ν, source), the decision rule with its limits, the probability of
//!   conformance and the risk of the decision in each failure's text and in the suite's
//!   `system-out` line of every requirement (the schema has no per-testcase `system-out`);
//! - `<properties>` with the unit, software version, configuration hash, operator, station and
//!   log; `hostname` is the machine's host name.

use std::io;

use quick_xml::Writer;
use quick_xml::events::{BytesDecl, BytesText, Event};

use super::notation;
use super::{RunHeader, StepDuration};
use crate::procedure::coverage::step_number;
use crate::procedure::evaluate::Evaluation;
use crate::procedure::measure::Step;
use crate::procedure::requirements::{Requirement, Verdict};
use crate::record::messages::StopKind;

/// Characters XML 1.0 cannot carry, even escaped, replaced by U+FFFD.
fn xml_chars(s: &str) -> String {
    s.chars()
        .map(|c| match c {
            '\t' | '\n' | '\r' => c,
            '\u{0}'..='\u{1f}' | '\u{fffe}' | '\u{ffff}' => '\u{fffd}',
            c => c,
        })
        .collect()
}

/// A value for an `xs:token` with `minLength 1`: collapsed whitespace, never empty.
fn token(s: &str) -> String {
    let t = xml_chars(s)
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    if t.is_empty() { "unnamed".into() } else { t }
}

/// `YYYY-MM-DDTHH:MM:SS` (the schema's timestamp, no zone: the reports' times are UTC).
fn timestamp(rfc3339: &str) -> String {
    let head: String = rfc3339.chars().take(19).collect();
    let ok = head.len() == 19
        && head.char_indices().all(|(i, c)| match i {
            4 | 7 => c == '-',
            10 => c == 'T',
            13 | 16 => c == ':',
            _ => c.is_ascii_digit(),
        });
    if ok {
        head
    } else {
        "1970-01-01T00:00:00".into()
    }
}

/// The steps a requirement's step label covers: "6" is step 6, "8" steps 8a and 8b, "6-8"
/// steps 6 to 8b, "1-3" the alignment.
fn steps_of(label: &str) -> Vec<Step> {
    let major = |s: Step| -> Option<u32> {
        step_number(s)
            .split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|d| d.parse().ok())
    };
    if let Some(s) = Step::PROCEDURE.iter().find(|s| step_number(**s) == label) {
        return vec![*s];
    }
    if let Some((Ok(a), Ok(b))) = label
        .split_once('-')
        .map(|(a, b)| (a.trim().parse::<u32>(), b.trim().parse::<u32>()))
    {
        return Step::PROCEDURE
            .iter()
            .copied()
            .filter(|s| {
                major(*s).is_some_and(|m| (a..=b).contains(&m))
                    && *s != Step::ReturnToZero
                    && *s != Step::Repeat
            })
            .collect();
    }
    Step::PROCEDURE
        .iter()
        .copied()
        .filter(|s| {
            let n = step_number(*s);
            n.strip_prefix(label).is_some_and(|rest| {
                rest.chars().all(|c| c.is_ascii_lowercase()) && !rest.is_empty()
            })
        })
        .collect()
}

fn seconds_of(label: &str, durations: &[StepDuration]) -> f64 {
    steps_of(label)
        .iter()
        .filter_map(|s| durations.iter().find(|d| d.step == *s))
        .map(|d| d.seconds)
        .sum()
}

fn secs(v: f64) -> String {
    format!("{:.3}", if v.is_finite() && v > 0.0 { v } else { 0.0 })
}

/// The failure or error element of a requirement, if it did not pass: `(element, type)`. A
/// requirement left unmeasured by a run that stopped carries the run's stop kind as its type
/// (`heartbeat_lost`, `theodolite_timeout`, ...).
fn verdict_of(r: &Requirement, stop: StopKind) -> Option<(&'static str, &'static str)> {
    let incomplete = r.detail.contains("incomplete sweep");
    match r.outcome {
        Verdict::Pass => None,
        Verdict::Fail => Some(("failure", "out_of_limit")),
        Verdict::Error if incomplete => Some(("error", "incomplete_sweep")),
        Verdict::Error if stop != StopKind::Completed => Some(("error", stop.as_str())),
        Verdict::Error => Some(("error", "not_measured")),
        Verdict::Aborted => Some(("error", "aborted")),
        // A failure, not an error: the measurement worked and the unit is not accepted, which is
        // what CI servers (Jenkins, GitLab, GitHub reporters) show as a failed test and count in
        // `failures`; an `error` reads as a broken test harness and some tools retry or hide it.
        // The type tells it apart from a measured exceedance.
        Verdict::Indeterminate => Some(("failure", "indeterminate")),
    }
}

/// The JUnit XML of a run.
pub fn junit_xml(header: &RunHeader, e: &Evaluation) -> io::Result<String> {
    let failures = e
        .requirements
        .iter()
        .filter(|r| matches!(r.outcome, Verdict::Fail | Verdict::Indeterminate))
        .count();
    let errors = e
        .requirements
        .iter()
        .filter(|r| matches!(r.outcome, Verdict::Error | Verdict::Aborted))
        .count();
    let tests = e.requirements.len().to_string();
    let (failures, errors) = (failures.to_string(), errors.to_string());
    let suite_name = token(&format!("{} {}", header.unit_model, header.unit_serial));
    let hostname = token(&header.hostname);
    let started = timestamp(&header.started_utc);
    let time = secs(header.duration_s);

    let mut props: Vec<(&str, String)> = vec![
        ("unit_model", header.unit_model.clone()),
        ("unit_serial", header.unit_serial.clone()),
        ("software_version", header.software_version.clone()),
        ("config_sha256", header.config_sha256.clone()),
        ("config_path", header.config_path.clone()),
        ("operator", header.operator.clone()),
        ("station", header.station.clone()),
        ("backend", header.backend.clone()),
        ("run_id", header.run_id.clone()),
        ("started_utc", header.started_utc.clone()),
        ("finished_utc", header.finished_utc.clone()),
        ("verdict", e.verdict.as_str().into()),
    ];
    if let Some(l) = &header.log {
        props.push(("log_file", l.name.clone()));
        props.push(("log_sha256", l.sha256.clone()));
    }
    props.push(("stop_kind", header.stop_kind.as_str().into()));
    if let Some(why) = &header.stop_reason {
        props.push(("stop_reason", why.clone()));
    }

    let mut out = String::new();
    for r in &e.requirements {
        out.push_str(&format!(
            "{} {}: {}\n",
            r.outcome.as_str(),
            r.id,
            notation::display_name(&r.detail)
        ));
        let d = notation::decision(r);
        if !d.is_empty() {
            out.push_str(&format!("  {d}\n"));
        }
    }
    out.push_str(&format!(
        "run risk: false accept {}, false reject {}, consistency false alarm {}\n",
        notation::probability(e.risk.p_false_accept),
        notation::probability(e.risk.p_false_reject),
        notation::probability(e.risk.consistency_false_alarm)
    ));
    let mut err = String::new();
    if let Some(why) = &header.stop_reason {
        err.push_str(&format!("the run stopped: {why}\n"));
    }
    for p in &e.problems {
        err.push_str(&format!("estimation problem: {p}\n"));
    }

    let mut w = Writer::new_with_indent(Vec::new(), b' ', 2);
    w.write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))?;
    w.create_element("testsuites").write_inner_content(|w| {
        w.create_element("testsuite")
            .with_attributes([
                ("name", suite_name.as_str()),
                ("package", "shaftcal"),
                ("id", "0"),
                ("timestamp", started.as_str()),
                ("hostname", hostname.as_str()),
                ("tests", tests.as_str()),
                ("failures", failures.as_str()),
                ("errors", errors.as_str()),
                ("skipped", "0"),
                ("time", time.as_str()),
            ])
            .write_inner_content(|w| {
                w.create_element("properties").write_inner_content(|w| {
                    for (name, value) in &props {
                        w.create_element("property")
                            .with_attributes([("name", *name), ("value", &xml_chars(value))])
                            .write_empty()?;
                    }
                    Ok(())
                })?;
                for r in &e.requirements {
                    let classname = token(&format!(
                        "shaftcal.step{}",
                        r.step.replace(char::is_whitespace, "_")
                    ));
                    let name = token(&r.id);
                    let t = secs(seconds_of(&r.step, &header.step_durations));
                    let el = w.create_element("testcase").with_attributes([
                        ("name", name.as_str()),
                        ("classname", classname.as_str()),
                        ("time", t.as_str()),
                    ]);
                    match verdict_of(r, header.stop_kind) {
                        None => {
                            el.write_empty()?;
                        }
                        Some((kind, ty)) => {
                            let decision = notation::decision(r);
                            let mut message = match notation::beyond(r) {
                                Some(b) if r.outcome == Verdict::Fail => {
                                    format!("{}: {b}", notation::display_name(&r.name))
                                }
                                _ => format!("{}: {}", notation::display_name(&r.name), r.detail),
                            };
                            if r.outcome == Verdict::Indeterminate {
                                message =
                                    format!("INDETERMINATE (within the guard band): {message}");
                            }
                            if !decision.is_empty() {
                                message = format!("{message} [{decision}]");
                            }
                            let message = xml_chars(&message);
                            let text = xml_chars(&format!(
                                "{}\nstep {}, measured {}, limit {}\n{}\n{}",
                                notation::display_name(&r.name),
                                r.step,
                                notation::measured(r).unwrap_or_else(|| "nothing".into()),
                                notation::limit_form(r),
                                decision,
                                r.detail
                            ));
                            el.write_inner_content(|w| {
                                w.create_element(kind)
                                    .with_attributes([("message", message.as_str()), ("type", ty)])
                                    .write_text_content(BytesText::new(&text))?;
                                Ok(())
                            })?;
                        }
                    }
                }
                w.create_element("system-out")
                    .write_text_content(BytesText::new(&xml_chars(&out)))?;
                w.create_element("system-err")
                    .write_text_content(BytesText::new(&xml_chars(&err)))?;
                Ok(())
            })?;
        Ok(())
    })?;
    let mut s = String::from_utf8(w.into_inner()).map_err(io::Error::other)?;
    s.push('\n');
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_labels_cover_their_steps() {
        assert_eq!(steps_of("6"), vec![Step::InsShaft]);
        assert_eq!(steps_of("8"), vec![Step::PitchShaft, Step::PitchReversal]);
        assert_eq!(
            steps_of("6-8"),
            vec![
                Step::InsShaft,
                Step::StarShaft,
                Step::PitchShaft,
                Step::PitchReversal
            ]
        );
        assert_eq!(steps_of("1-3"), vec![Step::Alignment]);
        assert_eq!(steps_of("9 V1"), vec![Step::ReturnToZero]);
        assert!(steps_of("9 V4").is_empty());
    }

    #[test]
    fn timestamps_and_tokens_fit_the_schema() {
        assert_eq!(timestamp("2026-12-16T15:39:33Z"), "2026-12-16T15:39:33");
        assert_eq!(timestamp(""), "1970-01-01T00:00:00");
        assert_eq!(token("  a \n b  "), "a b");
        assert_eq!(token(""), "unnamed");
        assert_eq!(xml_chars("a\u{1}b"), "a\u{fffd}b");
    }
}
