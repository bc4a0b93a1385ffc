//! `shaftcal analyze RUN.mcap`: the evaluation again from a run's log alone.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};

use shaftcal::config::BenchConfig;
use shaftcal::procedure::evaluate::evaluate;
use shaftcal::procedure::measure::{Measurement, Step};
use shaftcal::procedure::report::{RunHeader, write_reports};
use shaftcal::procedure::requirements::Verdict;
use shaftcal::record::messages::{Estimate, EventKind, Payload, ProcedureEvent, StopKind};
use shaftcal::run::MeasurementRecord;

use super::status;

/// `shaftcal analyze RUN.mcap`: read the configuration and every measurement from the log, run
/// the evaluation again, compare the estimates with the recorded ones and regenerate the report.
pub fn run(run: &Path, out: Option<&Path>) -> anyhow::Result<ExitCode> {
    let info = shaftcal::record::info(run)?;
    let content = info
        .metadata
        .iter()
        .find(|m| m.name == "configuration")
        .and_then(|m| m.values.get("content"))
        .context(
            "the log has no `configuration` metadata record: it was not written by `shaftcal run`",
        )?;
    let cfg: BenchConfig =
        serde_json::from_str(content).context("the recorded configuration cannot be read")?;
    let mut records =
        shaftcal::record::read_typed::<MeasurementRecord>(run, MeasurementRecord::TOPIC)?;
    // The attempts of steps the operator repeated or skipped: their measurements are in the log
    // and out of the evaluation, as in the run.
    let events = match shaftcal::record::read_typed::<ProcedureEvent>(run, ProcedureEvent::TOPIC) {
        Ok(r) => r.into_iter().map(|m| m.payload).collect(),
        Err(shaftcal::record::RecordError::NoSuchTopic { .. }) => Vec::new(),
        Err(e) => return Err(e.into()),
    };
    let set_aside: Vec<(&str, u32)> = events
        .iter()
        .filter(|e| matches!(e.kind, EventKind::StepRepeated | EventKind::StepSkipped))
        .map(|e| (e.step.as_str(), e.attempt))
        .collect();
    let skipped: Vec<Step> = events
        .iter()
        .filter(|e| e.kind == EventKind::StepSkipped)
        .filter_map(|e| Step::PROCEDURE.into_iter().find(|s| s.title() == e.step))
        .collect();
    let before = records.len();
    records.retain(|r| !set_aside.contains(&(r.payload.0.step.title(), r.payload.0.attempt)));
    if records.len() < before {
        writeln!(
            std::io::stdout().lock(),
            "{} sightings of repeated or skipped steps set aside, as in the run",
            before - records.len()
        )?;
    }
    // Times from the log: the first and last sighting, and each step's span of sightings.
    let utc = |ns: u64| {
        humantime::format_rfc3339_seconds(
            std::time::UNIX_EPOCH + std::time::Duration::from_nanos(ns),
        )
        .to_string()
    };
    let (first_ns, last_ns) = (
        records.first().map_or(0, |r| r.log_time),
        records.last().map_or(0, |r| r.log_time),
    );
    let mut clock = shaftcal::procedure::report::StepClock::default();
    let mut k = 0;
    while k < records.len() {
        let step = records[k].payload.0.step;
        let start = records[k].log_time;
        while k + 1 < records.len() && records[k + 1].payload.0.step == step {
            k += 1;
        }
        clock.add(
            step,
            records[k].log_time.saturating_sub(start) as f64 * 1e-9,
        );
        k += 1;
    }
    let ms: Vec<Measurement> = records.into_iter().map(|m| m.payload.0).collect();
    if ms.is_empty() {
        bail!(
            "the log holds no measurements ({}): nothing to analyse",
            MeasurementRecord::TOPIC
        );
    }
    let result = info.metadata.iter().find(|m| m.name == "result");
    // A run that ended writes its result; a log without one is from a run that was interrupted
    // (killed, power lost) and then recovered: what it measured is evaluated as a stopped run.
    let interrupted = result.is_none();
    let stopped = result
        .and_then(|m| m.values.get("outcome"))
        .and_then(|o| match o.as_str() {
            "ERROR" | "Error" => Some(Verdict::Error),
            "ABORTED" | "Aborted" => Some(Verdict::Aborted),
            _ => None,
        })
        .filter(|_| result.and_then(|m| m.values.get("reason")).is_some())
        .or(interrupted.then_some(Verdict::Error));
    let stop_kind = match result {
        None => StopKind::Interrupted,
        Some(r) => match r.values.get("kind") {
            Some(k) => k.parse().unwrap_or(StopKind::Unclassified),
            None if stopped == Some(Verdict::Aborted) => StopKind::Aborted,
            None if stopped.is_some() => StopKind::Unclassified,
            None => StopKind::Completed,
        },
    };
    let e = evaluate(&cfg, &ms, stopped).with_skipped(&skipped);

    // The recorded estimates against the recomputed ones.
    let recorded: Option<Vec<Estimate>> =
        match shaftcal::record::read_typed::<Estimate>(run, Estimate::TOPIC) {
            Ok(r) => Some(r.into_iter().map(|m| m.payload).collect()),
            // The estimates are logged when a run ends: an interrupted run has none.
            Err(shaftcal::record::RecordError::NoSuchTopic { .. }) if interrupted => None,
            Err(e) => return Err(e.into()),
        };
    // Matched by step and estimator (an older log may lack some of them), compared value by
    // value: the log alone must give back exactly what the run logged.
    let recomputed = shaftcal::run::record::estimates(&e);
    let recorded_estimates = recorded.as_deref().unwrap_or_default();
    let mut identical = recorded_estimates.len() == recomputed.len();
    for rec in recorded_estimates {
        let Some(now) = recomputed
            .iter()
            .find(|n| n.step == rec.step && n.estimator == rec.estimator)
        else {
            identical = false;
            writeln!(
                std::io::stdout().lock(),
                "step {} {}: recorded, not recomputed from the measurements",
                rec.step,
                rec.estimator
            )?;
            continue;
        };
        if rec.parameters.len() != now.parameters.len() || rec.covariance != now.covariance {
            identical = false;
        }
        for (p, q) in rec.parameters.iter().zip(&now.parameters) {
            if p.value != q.value || p.sigma != q.sigma {
                identical = false;
                writeln!(
                    std::io::stdout().lock(),
                    "step {} {}: recorded {} ± {}, recomputed {} ± {}",
                    rec.step,
                    p.name,
                    p.value,
                    p.sigma,
                    q.value,
                    q.sigma
                )?;
            }
        }
    }
    let dir: PathBuf = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| run.parent().unwrap_or(Path::new(".")).join("analysis"));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let step_durations = clock.durations();
    let header = RunHeader {
        run_id: run
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        unit_model: cfg.unit.model.clone(),
        unit_serial: cfg.unit.serial.clone(),
        station: cfg.station.name.clone(),
        operator: cfg.station.operator.clone(),
        backend: format!("analysis of {}", run.display()),
        software_version: env!("CARGO_PKG_VERSION").into(),
        config_sha256: String::new(),
        config_path: format!("{} (recorded)", run.display()),
        started_utc: utc(first_ns),
        finished_utc: utc(last_ns),
        hostname: shaftcal::procedure::report::host_name(),
        duration_s: last_ns.saturating_sub(first_ns) as f64 * 1e-9,
        plan: shaftcal::run::plan_figures(&cfg, &e, &step_durations),
        step_durations,
        instruments: serde_json::Value::Null,
        log: shaftcal::procedure::report::LogFile::of(run).ok(),
        stop_kind,
        stop_reason: if interrupted {
            Some("the recorded run was interrupted (its log has no result record): only what it measured is evaluated".into())
        } else {
            stopped.map(|o| format!("the recorded run ended {}", o.as_str()))
        },
    };
    let files = write_reports(&dir, &header, &cfg, &e, &ms)?;
    for r in &e.requirements {
        writeln!(
            std::io::stdout().lock(),
            "  {:<8} {:<34} {}",
            r.outcome.as_str(),
            r.id,
            r.detail
        )?;
    }
    match recorded {
        Some(_) => writeln!(
            std::io::stdout().lock(),
            "\n{} measurements re-analysed; estimates {} the recorded ones.",
            ms.len(),
            if identical {
                "identical to"
            } else {
                "DIFFER from"
            }
        )?,
        None => {
            let missing: Vec<&str> = shaftcal::procedure::measure::Step::PROCEDURE
                .iter()
                .filter(|s| !ms.iter().any(|m| m.step == **s))
                .map(|s| s.title())
                .collect();
            writeln!(
                std::io::stdout().lock(),
                "\nthe run was interrupted: {} measurements evaluated (it logged no estimates to compare with); not measured: {}.",
                ms.len(),
                if missing.is_empty() {
                    "nothing".to_string()
                } else {
                    missing.join(", ")
                }
            )?;
        }
    }
    for f in files {
        writeln!(std::io::stdout().lock(), "  {}", f.display())?;
    }
    writeln!(std::io::stdout().lock(), "VERDICT: {}", e.verdict.as_str())?;
    // Estimates that differ from the logged ones are an error of the analysis, whatever the
    // verdict.
    Ok(if identical || recorded.is_none() {
        status::verdict(e.verdict)
    } else {
        status::error()
    })
}
