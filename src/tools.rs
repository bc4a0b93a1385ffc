//! The smaller subcommands: `probe` (identify every instrument and drive), `analyze` (re-run the
//! evaluation from a run's log alone) and `sweep` (an ad-hoc recorded sweep).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context as _, bail};

use crate::canopen::NodeId;
use crate::config::{Backend, BenchConfig};
use crate::procedure::evaluate::evaluate;
use crate::procedure::measure::Measurement;
use crate::procedure::report::{RunHeader, write_reports};
use crate::procedure::requirements::Outcome;
use crate::record::messages::{Estimate, Payload, StopKind};
use crate::run::MeasurementRecord;
use crate::run::connect::{can_link_name, client_options, open_can};

/// `shaftcal check CONFIG` (also `probe`): validate the configuration, then connect read-only
/// (identify every instrument and drive: nothing enabled, nothing moved) and print one JSON line
/// per theodolite and per drive; exit 0 when everything answered and is the device the
/// configuration names (`serial`, `model`, `device_name`), 2 otherwise. With `backend = "sim"`
/// the simulated bench is started in-process and checked over its pseudo-terminals.
pub async fn probe(config: &Path) -> anyhow::Result<ExitCode> {
    let cfg = BenchConfig::from_file(config)?;
    let devices = match cfg.backend {
        Backend::Sim => Some(
            crate::simbench::devices::start(&cfg).context("cannot start the simulated bench")?,
        ),
        Backend::Hardware => None,
    };
    let mut all_ok = true;
    for (name, t) in &cfg.theodolites {
        let port = match &devices {
            Some(d) => d.theodolites[name].path.display().to_string(),
            None => t.port.clone().unwrap_or_default(),
        };
        match crate::geocom::probe(&port, t.baud, client_options(t)).await {
            Ok(info) => match crate::run::connect::check_instrument(name, &port, t, &info) {
                Ok(()) => {
                    emit(&serde_json::json!({"theodolite": name, "port": port, "info": info}))
                }
                Err(e) => {
                    all_ok = false;
                    emit(
                        &serde_json::json!({"theodolite": name, "port": port, "info": info, "error": e.to_string(), "kind": e.stop_kind()}),
                    );
                }
            },
            Err(e) => {
                all_ok = false;
                emit(
                    &serde_json::json!({"theodolite": name, "port": port, "error": e.to_string(), "kind": e.stop_kind()}),
                );
            }
        }
    }
    let slcan_path = devices
        .as_ref()
        .and_then(|d| d.slcan_path())
        .map(|p| p.display().to_string());
    let link = can_link_name(&cfg, slcan_path.as_deref());
    match open_can(&cfg, slcan_path.as_deref()).await {
        Ok((master, tasks)) => {
            for (axis, a) in cfg.axes.iter() {
                let Some(node) = NodeId::new(a.node_id) else {
                    continue;
                };
                let (report, error) =
                    probe_drive(&master, node, cfg.can.heartbeat_timeout_ms).await;
                let error = error.or_else(|| {
                    crate::gimbal::axis::check_identity(
                        &crate::simbench::devices::gimbal_axis(axis, a),
                        node,
                        report.identity.map(|i| i.serial),
                        report.device_name.as_deref(),
                    )
                    .err()
                    .map(|e| e.to_string())
                });
                all_ok &= error.is_none();
                emit(
                    &serde_json::json!({"axis": axis, "can": link, "node": report, "error": error}),
                );
            }
            tasks.shutdown();
        }
        Err(e) => {
            all_ok = false;
            emit(&serde_json::json!({"can": link, "error": e.to_string(), "kind": e.stop_kind()}));
        }
    }
    if let Some(d) = devices {
        d.stop();
    }
    Ok(if all_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    })
}

/// Probe one drive: its heartbeat period (0x1017) first, then identity and state, waiting for a
/// heartbeat 1.5 periods (and a margin). A drive that answers no SDO or sends no heartbeat is an
/// error, with what to check.
pub async fn probe_drive(
    master: &crate::canopen::master::Master,
    node: NodeId,
    consumer_timeout_ms: u64,
) -> (crate::canopen::probe::NodeReport, Option<String>) {
    use crate::canopen::cia402::obj;
    use crate::canopen::nmt::NmtState;
    use crate::canopen::sdo::Address;
    master.register(node);
    let period = master
        .read_u16(node, Address::new(obj::HEARTBEAT_TIME, 0))
        .await;
    let wait_ms = match &period {
        Ok(p) if *p > 0 => u64::from(*p) * 3 / 2 + 50,
        _ => consumer_timeout_ms.max(500),
    };
    let report =
        crate::canopen::probe::probe_node(master, node, std::time::Duration::from_millis(wait_ms))
            .await;
    let error = match (&period, report.nmt_state) {
        (Err(e), _) => Some(format!(
            "node {node} does not answer ({e}): check its power, node id, the bitrate and the bus termination"
        )),
        (Ok(0), _) => Some(format!(
            "node {node}: its heartbeat producer is off (0x1017 = 0): a lost link could not be detected; set 0x1017 or let `shaftcal run` write it"
        )),
        (Ok(_), None | Some(NmtState::BootUp)) => Some(format!(
            "node {node}: no heartbeat within {wait_ms} ms (0x1017 = {} ms): check the drive's heartbeat producer and the bus",
            period.as_ref().map_or(0, |p| *p)
        )),
        _ => report.error.clone(),
    };
    (report, error)
}

/// `shaftcal analyze RUN.mcap`: read the configuration and every measurement from the log, run
/// the evaluation again, compare the estimates with the recorded ones and regenerate the report.
pub fn analyze(run: &Path, out: Option<&Path>) -> anyhow::Result<ExitCode> {
    let info = crate::record::info(run)?;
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
    let records = crate::record::read_typed::<MeasurementRecord>(run, MeasurementRecord::TOPIC)?;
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
    let mut clock = crate::procedure::report::StepClock::default();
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
            "ERROR" | "Error" => Some(Outcome::Error),
            "ABORTED" | "Aborted" => Some(Outcome::Aborted),
            _ => None,
        })
        .filter(|_| result.and_then(|m| m.values.get("reason")).is_some())
        .or(interrupted.then_some(Outcome::Error));
    let stop_kind = match result {
        None => StopKind::Interrupted,
        Some(r) => match r.values.get("kind") {
            Some(k) => k.parse().unwrap_or(StopKind::Unclassified),
            None if stopped == Some(Outcome::Aborted) => StopKind::Aborted,
            None if stopped.is_some() => StopKind::Unclassified,
            None => StopKind::Completed,
        },
    };
    let e = evaluate(&cfg, &ms, stopped);

    // The recorded estimates against the recomputed ones.
    let recorded: Option<Vec<Estimate>> =
        match crate::record::read_typed::<Estimate>(run, Estimate::TOPIC) {
            Ok(r) => Some(r.into_iter().map(|m| m.payload).collect()),
            // The estimates are logged when a run ends: an interrupted run has none.
            Err(crate::record::RecordError::NoSuchTopic { .. }) if interrupted => None,
            Err(e) => return Err(e.into()),
        };
    // Matched by step and estimator (an older log may lack some of them), compared value by
    // value: the log alone must give back exactly what the run logged.
    let recomputed = crate::run::record::estimates(&e);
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
        hostname: crate::procedure::report::host_name(),
        duration_s: last_ns.saturating_sub(first_ns) as f64 * 1e-9,
        plan: crate::run::plan_figures(&cfg, &e, &step_durations),
        step_durations,
        instruments: serde_json::Value::Null,
        log: crate::procedure::report::LogFile::of(run).ok(),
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
            let missing: Vec<&str> = crate::procedure::measure::Step::PROCEDURE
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
    Ok(ExitCode::from(if identical || recorded.is_none() {
        e.verdict.exit_code()
    } else {
        2
    }))
}

/// One line of `probe`'s report on standard output. A reader who closed the pipe loses the
/// report, not the probe: its outcome is the exit status.
fn emit(line: &serde_json::Value) {
    use std::io::Write as _;
    let _ = writeln!(std::io::stdout().lock(), "{line}");
}

/// `shaftcal sweep`: see [`crate::run::ad_hoc_sweep`].
pub async fn sweep(args: crate::cli::SweepArgs) -> anyhow::Result<ExitCode> {
    let report = crate::run::ad_hoc_sweep(&args).await?;
    // The outcome is the exit code even if nobody reads standard output any more.
    let _ = write!(std::io::stdout().lock(), "{}", report.text);
    Ok(ExitCode::from(report.outcome.exit_code()))
}
