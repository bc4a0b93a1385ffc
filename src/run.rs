//! `shaftcal run`: a whole calibration on a bench, real or simulated, ending in a verdict.
//!
//! Connect and identify everything, run the acquisition (with Ctrl-C ending it as ABORTED),
//! always tear down (quick stop if needed, park, disable), evaluate, write the run folder and
//! finish the log. Every measurement taken is in the log whatever happens.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant, SystemTime};

use sha2::{Digest, Sha256};
use shaftcal_sim::bench::ShaftId;
use tokio_serial::SerialStream;

use crate::can::slcan::{Bitrate, SlcanBus};
use crate::canopen::master::{Master, MasterConfig, MasterTasks};
use crate::config::{Backend, BenchConfig, CanTransport, ConfigError};
use crate::geocom::{Client, ClientOptions, InstrumentInfo};
use crate::gimbal::{AxisId, Gimbal};
use crate::procedure::acquire::{Acquisition, Progress};
use crate::procedure::bench::BenchError;
use crate::procedure::evaluate::{Evaluation, evaluate};
use crate::procedure::measure::Measurement;
use crate::procedure::report::{RunHeader, write_reports};
use crate::procedure::requirements::Outcome;
use crate::record::{self, Recorder, RecorderOptions};
use crate::simbench::devices::{self, SimDevices};
use crate::simbench::hil::{BenchRecord, HilBench, Motion, Operator};

/// Options of a run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output folder (overrides the configuration's `output_dir`).
    pub out: Option<PathBuf>,
    /// Operator name (overrides the configuration's).
    pub operator: Option<String>,
    /// Show progress bars on the terminal.
    pub progress: bool,
    /// Print the current step as plain lines on standard error (when there are no bars).
    pub step_lines: bool,
}

/// What a finished run reports.
#[derive(Debug)]
pub struct RunSummary {
    /// The run folder.
    pub dir: PathBuf,
    /// The verdict.
    pub verdict: Outcome,
    /// The evaluation.
    pub evaluation: Evaluation,
    /// Why the run stopped early.
    pub stop_reason: Option<String>,
    /// Wall time of the whole run.
    pub wall: Duration,
    /// Time spent in moves (commanded to settled), wall-clock.
    pub motion: Duration,
    /// Time spent in theodolite two-face measurements, wall-clock.
    pub measuring: Duration,
    /// The files written.
    pub files: Vec<PathBuf>,
}

/// A run that could not even start (bad configuration, no output folder, no log).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The configuration is not usable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A file or folder could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The log could not be created.
    #[error("cannot create the run log: {0}")]
    Record(#[from] record::RecordError),
    /// The simulated devices could not be started.
    #[error("cannot start the simulated bench: {0} (are pseudo-terminals available? /dev/ptmx)")]
    Sim(std::io::Error),
}

/// A fault the simulated bench injects after some moves (`[sim.fault]`).
enum PendingFault {
    Theodolite(shaftcal_sim::geocom::SimTheodolite),
    Drive(
        shaftcal_sim::canopen::DriveControl,
        u8,
        shaftcal_sim::canopen::Fault,
    ),
}

/// The motion side over the gimbal driver.
pub struct GimbalMotion {
    gimbal: Option<Gimbal>,
    /// Total time of the moves.
    pub motion: Duration,
    status: crate::record::Channel<crate::record::messages::AxisStatus>,
    moves: u32,
    fault: Option<(u32, PendingFault)>,
}

fn axis_id(shaft: ShaftId) -> AxisId {
    match shaft {
        ShaftId::InsAzimuth => AxisId::InsAzimuth,
        ShaftId::StarAzimuth => AxisId::StarAzimuth,
        ShaftId::StarPitch => AxisId::StarPitch,
    }
}

fn axis_key(shaft: ShaftId) -> &'static str {
    match shaft {
        ShaftId::InsAzimuth => "ins_azimuth",
        ShaftId::StarAzimuth => "star_azimuth",
        ShaftId::StarPitch => "star_pitch",
    }
}

impl Motion for GimbalMotion {
    async fn move_to(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        self.moves += 1;
        if self.fault.as_ref().is_some_and(|(n, _)| self.moves > *n) {
            match self.fault.take().map(|f| f.1) {
                Some(PendingFault::Theodolite(t)) => {
                    for rpc in [
                        crate::geocom::rpc::TMC_GET_ANGLE1,
                        crate::geocom::rpc::TMC_GET_FACE,
                    ] {
                        t.inject(shaftcal_sim::geocom::ScheduledFault {
                            trigger: shaftcal_sim::geocom::Trigger::EveryRpc { rpc },
                            fault: shaftcal_sim::geocom::Fault::NoReply,
                        });
                    }
                }
                Some(PendingFault::Drive(c, node, f)) => {
                    c.inject(node, f).await;
                }
                None => {}
            }
        }
        let g = self.gimbal.as_mut().ok_or(BenchError::Axis {
            axis: axis_key(shaft),
            reason: "the drives are not connected".into(),
        })?;
        let r = g
            .move_axis(axis_id(shaft), deg)
            .await
            .map_err(|e| BenchError::Axis {
                axis: axis_key(shaft),
                reason: e.to_string(),
            })?;
        self.motion += r.duration;
        let st = g.axis(axis_id(shaft)).status();
        let _ = self.status.log(&crate::record::messages::AxisStatus {
            axis: axis_key(shaft).into(),
            actual_deg: r.actual_deg,
            target_deg: Some(r.target_deg),
            velocity_deg_s: None,
            statusword: r.statusword,
            state: format!("{:?}", st.state),
            target_reached: r.statusword & 0x0400 != 0,
            fault: r.statusword & 0x0008 != 0,
            warning: r.statusword & 0x0080 != 0,
            internal_limit: r.statusword & 0x0800 != 0,
        });
        Ok(r.actual_deg)
    }
}

impl GimbalMotion {
    /// Teardown: quick stop anything moving, park, disable. Returns what went wrong, if anything.
    pub async fn teardown(&mut self) -> Vec<String> {
        match self.gimbal.as_mut() {
            Some(g) => {
                g.teardown(crate::gimbal::TeardownBounds::default())
                    .await
                    .problems
            }
            None => Vec::new(),
        }
    }
}

fn utc_now() -> String {
    humantime::format_rfc3339_seconds(SystemTime::now()).to_string()
}

fn stamp_for_folder() -> String {
    utc_now().replace([':', '-'], "")
}

/// Run a calibration from a configuration file.
pub async fn run(config_path: &Path, opts: RunOptions) -> Result<RunSummary, RunError> {
    let t0 = Instant::now();
    let cfg = BenchConfig::from_file(config_path)?;
    let config_bytes = std::fs::read(config_path).map_err(|source| RunError::Io {
        path: config_path.to_path_buf(),
        source,
    })?;
    let sha = hex(&Sha256::digest(&config_bytes));
    let out_root = opts.out.clone().unwrap_or_else(|| cfg.output_dir.clone());
    let run_id = format!("{}-{}", sanitize(&cfg.unit.serial), stamp_for_folder());
    let dir = out_root.join(&run_id);
    std::fs::create_dir_all(&dir).map_err(|source| RunError::Io {
        path: dir.clone(),
        source,
    })?;
    let recorder = Recorder::create(dir.join("run.mcap"), RecorderOptions::default())?;
    let started = utc_now();
    let operator_name = opts
        .operator
        .clone()
        .unwrap_or_else(|| cfg.station.operator.clone());
    recorder.metadata(&record::metadata::UnitUnderTest {
        serial: cfg.unit.serial.clone(),
        part_number: cfg.unit.model.clone(),
        revision: None,
        firmware: None,
    })?;
    recorder.metadata(&record::metadata::FoxgloveDevice {
        device_name: format!("{} {}", cfg.unit.model, cfg.unit.serial),
        device_id: Some(cfg.unit.serial.clone()),
        project_id: Some(cfg.station.name.clone()),
    })?;
    // The `software` record is written by the recorder itself at create.
    recorder.configuration(
        &record::metadata::Configuration {
            file_name: config_path
                .file_name()
                .map(|f| f.to_string_lossy().into_owned()),
            content: serde_json::to_value(&cfg).unwrap_or_default(),
        },
        Some(config_bytes),
    )?;

    let mut session = Session::connect(&cfg, &recorder).await;
    let mut stop_reason = session.error.clone();
    let mut stopped = stop_reason.as_ref().map(|_| Outcome::Error);
    recorder.metadata(&record::metadata::Station {
        station_id: cfg.station.name.clone(),
        host: None,
        operator: Some(operator_name.clone()),
        instruments: session.instrument_records(),
    })?;

    let mut measurements: Vec<Measurement> = Vec::new();
    if let (None, Some(bench)) = (&stop_reason, session.bench.as_mut()) {
        let progress = ProgressUi::new(opts.progress, opts.step_lines);
        let events = recorder.channel::<record::messages::ProcedureEvent>()?;
        let meas_channel = recorder.channel_on::<MeasurementRecord>(MeasurementRecord::TOPIC)?;
        let mut step_index = 0u32;
        let recorder_ref = &recorder;
        let mut on_progress = |p: &Progress, m: Option<&Measurement>| {
            progress.update(p);
            match p {
                Progress::StepStart { step, .. } | Progress::StepEnd { step } => {
                    let start = matches!(p, Progress::StepStart { .. });
                    if start {
                        step_index += 1;
                    }
                    let _ = events.log(&record::messages::ProcedureEvent {
                        kind: if start {
                            record::messages::EventKind::StepStart
                        } else {
                            record::messages::EventKind::StepEnd
                        },
                        step: step.title().into(),
                        step_index,
                        attempt: 1,
                        text: None,
                        outcome: None,
                    });
                    recorder_ref.flush();
                }
                Progress::Note(text) => {
                    let _ = events.log(&record::messages::ProcedureEvent {
                        kind: record::messages::EventKind::Prompt,
                        step: String::new(),
                        step_index,
                        attempt: 1,
                        text: Some(text.clone()),
                        outcome: None,
                    });
                }
                Progress::Sighted { .. } => {}
            }
            if let Some(m) = m {
                let _ = meas_channel.log(&MeasurementRecord(m.clone()));
            }
        };
        let mut acq = Acquisition::new(bench, &cfg, &mut on_progress);
        let result = tokio::select! {
            r = acq.run_all() => r,
            _ = tokio::signal::ctrl_c() => Err(BenchError::Aborted),
        };
        measurements = std::mem::take(&mut acq.measurements);
        drop(acq);
        progress.finish();
        if let Err(e) = result {
            stopped = Some(match e {
                BenchError::Aborted => Outcome::Aborted,
                _ => Outcome::Error,
            });
            stop_reason = Some(e.to_string());
        }
        if !recorder.health().is_ok() && stop_reason.is_none() {
            stopped = Some(Outcome::Error);
            stop_reason = Some(format!("the run log failed: {:?}", recorder.health()));
        }
    }
    // Teardown, always: quick stop, park, disable (also after an error or Ctrl-C).
    let teardown_problems = session.teardown().await;
    if let Ok(ev) = recorder.channel::<record::messages::ProcedureEvent>() {
        let _ = ev.log(&record::messages::ProcedureEvent {
            kind: record::messages::EventKind::StepEnd,
            step: "teardown".into(),
            step_index: 99,
            attempt: 1,
            text: Some(if teardown_problems.is_empty() {
                "axes quick-stopped, parked and disabled".into()
            } else {
                format!("teardown problems: {}", teardown_problems.join("; "))
            }),
            outcome: None,
        });
    }
    if !teardown_problems.is_empty() {
        let msg = format!("teardown: {}", teardown_problems.join("; "));
        if stop_reason.is_none() {
            stopped = Some(Outcome::Error);
            stop_reason = Some(msg);
        } else if let Some(r) = stop_reason.as_mut() {
            r.push_str(&format!(" ({msg})"));
        }
    }

    let evaluation = evaluate(&cfg, &measurements, stopped);
    let header = RunHeader {
        run_id,
        unit_model: cfg.unit.model.clone(),
        unit_serial: cfg.unit.serial.clone(),
        station: cfg.station.name.clone(),
        operator: operator_name,
        backend: match cfg.backend {
            Backend::Sim => "sim".into(),
            Backend::Hardware => "hardware".into(),
        },
        software_version: env!("CARGO_PKG_VERSION").into(),
        config_sha256: sha,
        config_path: config_path.display().to_string(),
        started_utc: started,
        finished_utc: utc_now(),
        instruments: session.identities_json(),
        stop_reason: stop_reason.clone(),
    };
    log_results(&recorder, &evaluation);
    let mut files = write_reports(&dir, &header, &evaluation, &measurements).map_err(|source| {
        RunError::Io {
            path: dir.clone(),
            source,
        }
    })?;
    let motion = session.motion_time();
    let measuring = session
        .bench
        .as_ref()
        .map_or(Duration::ZERO, |b| b.measuring());
    session.stop_devices();
    let result = record::metadata::RunResult {
        outcome: to_record_outcome(evaluation.verdict),
        reason: stop_reason.clone(),
        steps_passed: evaluation
            .requirements
            .iter()
            .filter(|r| r.outcome == Outcome::Pass)
            .count() as u32,
        steps_failed: evaluation
            .requirements
            .iter()
            .filter(|r| r.outcome == Outcome::Fail)
            .count() as u32,
    };
    let mut verdict = evaluation.verdict;
    match recorder.finish(&result) {
        Ok(f) => files.push(f.path.clone()),
        Err(e) => {
            // The log could not be finished: the run cannot be signed off.
            verdict = Outcome::Error;
            stop_reason = Some(format!("the run log could not be finished: {e}"));
        }
    }
    Ok(RunSummary {
        dir,
        verdict,
        evaluation,
        stop_reason,
        wall: t0.elapsed(),
        motion,
        measuring,
        files,
    })
}

fn to_record_outcome(o: Outcome) -> record::messages::Outcome {
    match o {
        Outcome::Pass => record::messages::Outcome::Pass,
        Outcome::Fail => record::messages::Outcome::Fail,
        Outcome::Error => record::messages::Outcome::Error,
        Outcome::Aborted => record::messages::Outcome::Aborted,
    }
}

fn log_results(recorder: &Recorder, e: &Evaluation) {
    if let Ok(ch) = recorder.channel::<record::messages::StepResult>() {
        for (k, r) in e.requirements.iter().enumerate() {
            let _ = ch.log(&record::messages::StepResult {
                step: r.step.clone(),
                step_index: k as u32,
                attempt: 1,
                measurement: r.id.clone(),
                value: r.measured,
                unit: r.unit.clone(),
                low: match r.comparison {
                    crate::procedure::requirements::Comparison::AbsAtMost => Some(-r.limit),
                    crate::procedure::requirements::Comparison::AtMost => None,
                },
                high: Some(r.limit),
                outcome: to_record_outcome(r.outcome),
            });
        }
    }
    if let Ok(ch) = recorder.channel::<record::messages::Estimate>() {
        for (step, name, r) in [
            ("6", "INS azimuth shaft tilt", &e.ins_shaft),
            ("7", "star azimuth shaft tilt", &e.star_shaft),
            ("8a", "pitch shaft (kappa, i), gamma 0", &e.pitch_shaft),
            ("8b", "pitch shaft (kappa, i), gamma 180", &e.pitch_reversal),
        ] {
            if let Some(r) = r {
                let c = r.tilt.cov_as2;
                let _ = ch.log(&record::messages::Estimate {
                    estimator: format!("circle fit with drift: {name}"),
                    step: step.into(),
                    parameters: ["t1", "t2"]
                        .iter()
                        .enumerate()
                        .map(|(k, n)| record::messages::Parameter {
                            name: (*n).into(),
                            unit: "arcsec".into(),
                            value: r.tilt.value_as[k],
                            sigma: r.tilt.sigma_as[k],
                        })
                        .collect(),
                    covariance: vec![c[0][0], c[0][1], c[1][0], c[1][1]],
                    residuals_arcsec: r
                        .fit
                        .residuals_as
                        .iter()
                        .flatten()
                        .copied()
                        .filter(|v| v.is_finite())
                        .collect(),
                    rms_residual_arcsec: r.fit.rms_as,
                    observations: r.fit.n_used as u32,
                });
            }
        }
    }
}

/// The target a station autocollimates on in an ad-hoc sweep.
fn station_target(s: crate::procedure::bench::StationId) -> crate::procedure::bench::Target {
    use crate::procedure::bench::{StationId as S, Target as T};
    match s {
        S::S1 => T::PPlusX,
        S::S2 => T::C1PlusX,
        S::S3 => T::C2PlusX,
        S::S4 => T::C2PlusY,
        S::S5 | S::S5r => T::C1PlusY,
        S::S6 => T::PTop,
        S::S7 => T::MTop,
    }
}

/// `shaftcal sweep`: move one axis through `from..=to` in `step`s and take a face pair with the
/// station's theodolite at each position; the log, a CSV of the readings and the teardown as in
/// a run. Returns a printable summary.
pub async fn ad_hoc_sweep(args: &crate::cli::SweepArgs) -> Result<String, RunError> {
    use crate::procedure::bench::{Bench, StationId};
    use crate::procedure::measure::{Role, Step};
    use std::fmt::Write as _;
    let cfg = BenchConfig::from_file(&args.config)?;
    let bad = |m: String| RunError::Io {
        path: args.config.clone(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, m),
    };
    let shaft = match args.axis.as_str() {
        "ins_azimuth" => ShaftId::InsAzimuth,
        "star_azimuth" => ShaftId::StarAzimuth,
        "star_pitch" => ShaftId::StarPitch,
        other => {
            return Err(bad(format!(
                "unknown axis `{other}`: use ins_azimuth, star_azimuth or star_pitch"
            )));
        }
    };
    let station = StationId::ALL
        .into_iter()
        .find(|s| s.key() == args.station)
        .ok_or_else(|| bad(format!("unknown station `{}`", args.station)))?;
    if !(args.step > 0.0) || !args.from.is_finite() || !args.to.is_finite() {
        return Err(bad("--step must be > 0 and --from, --to finite".into()));
    }
    let axis = match shaft {
        ShaftId::InsAzimuth => &cfg.axes.ins_azimuth,
        ShaftId::StarAzimuth => &cfg.axes.star_azimuth,
        ShaftId::StarPitch => &cfg.axes.star_pitch,
    };
    for v in [args.from, args.to] {
        if v < axis.min_deg || v > axis.max_deg {
            return Err(bad(format!(
                "{v}° is outside the {} limits [{}, {}]: nothing was moved",
                args.axis, axis.min_deg, axis.max_deg
            )));
        }
    }
    let positions = crate::gimbal::sweep_targets(args.from, args.to, args.step)
        .map_err(|e| bad(format!("{e}: nothing was moved")))?;
    let out_root = args.out.clone().unwrap_or_else(|| cfg.output_dir.clone());
    let dir = out_root.join(format!("sweep-{}-{}", args.axis, stamp_for_folder()));
    std::fs::create_dir_all(&dir).map_err(|source| RunError::Io {
        path: dir.clone(),
        source,
    })?;
    let recorder = Recorder::create(dir.join("sweep.mcap"), RecorderOptions::default())?;
    let mut session = Session::connect(&cfg, &recorder).await;
    let meas = recorder.channel_on::<MeasurementRecord>(MeasurementRecord::TOPIC)?;
    let mut csv =
        String::from("position_deg,actual_deg,hz_deg,zenith_deg,collimation_as,index_as\n");
    let mut outcome = Ok(());
    if let (None, Some(bench)) = (&session.error, session.bench.as_mut()) {
        let target = station_target(station);
        for (k, &p) in positions.iter().enumerate() {
            let step = async {
                let actual = bench.move_shaft(shaft, p).await?;
                let pairs = bench.sight(station, target, 1).await?;
                Ok::<_, BenchError>((actual, pairs))
            };
            let r = tokio::select! {
                r = step => r,
                _ = tokio::signal::ctrl_c() => Err(BenchError::Aborted),
            };
            match r {
                Ok((actual, pairs)) => {
                    let mut shafts_deg = [0.0; 3];
                    shafts_deg[match shaft {
                        ShaftId::InsAzimuth => 0,
                        ShaftId::StarAzimuth => 1,
                        ShaftId::StarPitch => 2,
                    }] = actual;
                    let m = Measurement {
                        step: Step::AdHoc,
                        role: Role::Sweep(k as u32),
                        station,
                        instrument: cfg.stations.get(station.key()).cloned().unwrap_or_default(),
                        target,
                        shafts_deg,
                        index: k as u32,
                        pairs,
                    };
                    let red = m.reduced();
                    let _ = writeln!(
                        csv,
                        "{p},{actual},{},{},{},{}",
                        red.hz.to_degrees(),
                        red.zenith.to_degrees(),
                        red.collimation_term.to_degrees() * 3600.0,
                        red.index.to_degrees() * 3600.0
                    );
                    let _ = meas.log(&MeasurementRecord(m));
                }
                Err(e) => {
                    outcome = Err(e.to_string());
                    break;
                }
            }
        }
    } else {
        outcome = Err(session.error.clone().unwrap_or_default());
    }
    let problems = session.teardown().await;
    session.stop_devices();
    std::fs::write(dir.join("sweep.csv"), &csv).map_err(|source| RunError::Io {
        path: dir.clone(),
        source,
    })?;
    let verdict = match (&outcome, problems.is_empty()) {
        (Ok(()), true) => Outcome::Pass,
        (Err(e), _) if e.contains("aborted") => Outcome::Aborted,
        _ => Outcome::Error,
    };
    let finished = recorder.finish(&record::metadata::RunResult {
        outcome: to_record_outcome(verdict),
        reason: outcome.clone().err(),
        steps_passed: 0,
        steps_failed: 0,
    })?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "sweep of {} from {} to {} step {} read at {}: {} positions",
        args.axis,
        args.from,
        args.to,
        args.step,
        args.station,
        csv.lines().count() - 1
    );
    if let Err(e) = &outcome {
        let _ = writeln!(s, "stopped: {e}");
    }
    for p in &problems {
        let _ = writeln!(s, "teardown: {p}");
    }
    let _ = writeln!(
        s,
        "  {}\n  {}",
        dir.join("sweep.csv").display(),
        finished.path.display()
    );
    Ok(s)
}

/// A measurement as logged for `shaftcal analyze`.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(transparent)]
pub struct MeasurementRecord(pub Measurement);

impl MeasurementRecord {
    /// Topic of the measurements.
    pub const TOPIC: &'static str = "/procedure/measurement";
}

impl record::messages::Payload for MeasurementRecord {
    const SCHEMA_NAME: &'static str = "shaftcal.Measurement";
    const TOPIC: &'static str = "/procedure/measurement";
    fn json_schema() -> serde_json::Value {
        serde_json::json!({
            "type": "object",
            "description": "one sighting of the procedure: step, role, station, instrument, target, shaft angles (deg) and the face pairs (rad)",
            "properties": {
                "step": {"type": "string"},
                "station": {"type": "string"},
                "instrument": {"type": "string"},
                "shafts_deg": {"type": "array", "items": {"type": "number"}},
                "index": {"type": "integer"},
                "pairs": {"type": "array", "items": {"type": "object", "properties": {
                    "hz1": {"type": "number"}, "v1": {"type": "number"}, "hz2": {"type": "number"}, "v2": {"type": "number"}}}}
            }
        })
    }
}

/// A GeoCOM exchange record as logged.
fn exchange_record(
    instrument: &str,
    x: &crate::geocom::Exchange,
) -> record::messages::TheodoliteExchange {
    use crate::geocom::Outcome as O;
    use record::messages::ExchangeOutcome as E;
    let (outcome, return_code, error) = match &x.outcome {
        O::Ok => (E::Ok, Some(0), None),
        O::Warning { code, .. } => (E::Warning, Some(*code), None),
        O::InstrumentError { code, .. } => (E::InstrumentError, Some(*code), None),
        O::ComError { code, .. } => (E::ComError, Some(*code), None),
        O::Timeout => (
            E::Timeout,
            None,
            Some("no reply within the timeout".to_string()),
        ),
        O::Framing { error, .. } => (E::Framing, None, Some(error.clone())),
        O::Decode { error, .. } => (E::Decode, None, Some(error.clone())),
        O::MissingCrc => (
            E::MissingCrc,
            None,
            Some("reply without the expected CRC".to_string()),
        ),
        O::Closed => (E::Closed, None, Some("the port closed".to_string())),
        O::Io { error, .. } => (E::Io, None, Some(error.clone())),
    };
    record::messages::TheodoliteExchange {
        instrument: instrument.to_string(),
        rpc: x.rpc,
        attempt: x.attempt,
        request: x.request.clone(),
        reply: x.reply.clone(),
        discarded: x.discarded.clone(),
        sent_ms: x.sent_at.as_secs_f64() * 1e3,
        received_ms: x.received_at.map(|d| d.as_secs_f64() * 1e3),
        outcome,
        return_code,
        error,
    }
}

/// An angle reading as logged: degrees and arcseconds.
fn angle_record(
    instrument: &str,
    a: &crate::geocom::AngleComplete,
) -> record::messages::AngleMeasurement {
    let as_ = |r: f64| r.to_degrees() * 3600.0;
    record::messages::AngleMeasurement {
        instrument: instrument.to_string(),
        hz_deg: a.hz.to_degrees(),
        v_deg: a.v.to_degrees(),
        face: match a.face {
            crate::geocom::Face::I => record::messages::Face::I,
            crate::geocom::Face::II => record::messages::Face::II,
        },
        accuracy_arcsec: Some(as_(a.angle_accuracy)),
        cross_incline_arcsec: Some(as_(a.cross_incline)),
        length_incline_arcsec: Some(as_(a.length_incline)),
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Everything connected for a run.
struct Session {
    devices: Option<SimDevices>,
    identities: BTreeMap<String, InstrumentInfo>,
    ports: BTreeMap<String, String>,
    drive_ids: Vec<serde_json::Value>,
    bench: Option<HilBench<SerialStream, GimbalMotion>>,
    master: Option<(Master, MasterTasks)>,
    error: Option<String>,
}

impl Session {
    async fn connect(cfg: &BenchConfig, recorder: &Recorder) -> Session {
        let mut s = Session {
            devices: None,
            identities: BTreeMap::new(),
            ports: BTreeMap::new(),
            drive_ids: Vec::new(),
            bench: None,
            master: None,
            error: None,
        };
        if let Err(e) = s.try_connect(cfg, recorder).await {
            s.error = Some(e);
        }
        s
    }

    async fn try_connect(&mut self, cfg: &BenchConfig, recorder: &Recorder) -> Result<(), String> {
        let sim = cfg.backend == Backend::Sim;
        let scale = cfg.sim.as_ref().map_or(1.0, |s| s.time_scale.max(1.0));
        if sim {
            self.devices = Some(
                devices::start(cfg)
                    .map_err(|e| format!("cannot start the simulated bench: {e}"))?,
            );
        }
        let mut clients = BTreeMap::new();
        for (name, t) in &cfg.theodolites {
            let port = match &self.devices {
                Some(d) => d.theodolites[name].path.display().to_string(),
                None => t.port.clone().unwrap_or_default(),
            };
            let opts = ClientOptions {
                timeout: Duration::from_millis(t.timeout_ms),
                motion_timeout: Duration::from_millis(t.positioning_timeout_ms),
                retries: t.retries,
                crc: t.crc,
                ..ClientOptions::default()
            };
            let mut c = Client::open(&port, t.baud, opts).await.map_err(|e| {
                format!(
                    "theodolite {name} on {port}: {e} (check the cable, the port and the baud rate)"
                )
            })?;
            let info = c
                .identify()
                .await
                .map_err(|e| format!("theodolite {name} on {port}: identify failed: {e}"))?;
            self.identities.insert(name.clone(), info);
            self.ports.insert(name.clone(), port);
            clients.insert(name.clone(), c);
        }
        let bus_bitrate = match cfg.can.bitrate {
            1_000_000 => Bitrate::M1,
            500_000 => Bitrate::K500,
            250_000 => Bitrate::K250,
            125_000 => Bitrate::K125,
            other => {
                return Err(format!(
                    "CAN bitrate {other} is not supported by the SLCAN link: use 1000000, 500000, 250000 or 125000"
                ));
            }
        };
        let master_cfg = MasterConfig {
            sdo_timeout: Duration::from_millis(cfg.can.sdo_timeout_ms),
            heartbeat_timeout: Duration::from_millis(cfg.can.heartbeat_timeout_ms),
            ..MasterConfig::default()
        };
        let (master, tasks) = match (cfg.can.transport, &self.devices) {
            (CanTransport::Slcan, dev) => {
                let port = match dev {
                    Some(d) => d.can_path.display().to_string(),
                    None => cfg.can.port.clone().unwrap_or_default(),
                };
                let bus = SlcanBus::open_serial(&port, bus_bitrate)
                    .await
                    .map_err(|e| format!("CAN adapter on {port}: {e}"))?;
                Master::start(bus, master_cfg)
            }
            (CanTransport::Socketcan, _) => {
                let ifname = cfg.can.interface.clone().unwrap_or_default();
                let bus = crate::can::socketcan::SocketCanBus::open(&ifname)
                    .map_err(|e| format!("SocketCAN interface {ifname}: {e} (is it up? ip link set {ifname} up type can bitrate {})", cfg.can.bitrate))?;
                Master::start(bus, master_cfg)
            }
        };
        // Every CAN frame into the log.
        let frames = recorder
            .channel::<record::messages::CanFrame>()
            .map_err(|e| e.to_string())?;
        let mut rx = master.frame_records();
        let iface = match cfg.can.transport {
            CanTransport::Slcan => "slcan".to_string(),
            CanTransport::Socketcan => cfg.can.interface.clone().unwrap_or_default(),
        };
        tokio::spawn(async move {
            while let Ok(f) = rx.recv().await {
                let _ = frames.log(&record::messages::CanFrame {
                    interface: iface.clone(),
                    direction: match f.direction {
                        crate::canopen::master::FrameDirection::Rx => {
                            record::messages::Direction::Rx
                        }
                        crate::canopen::master::FrameDirection::Tx => {
                            record::messages::Direction::Tx
                        }
                    },
                    id: f.id,
                    extended: f.extended,
                    rtr: f.remote,
                    dlc: f.data.len() as u8,
                    data_hex: hex(&f.data),
                });
            }
        });
        let mut gcfg = devices::gimbal_config(cfg);
        if sim {
            // The settle dwell is simulated time too.
            for a in [
                &mut gcfg.ins_azimuth,
                &mut gcfg.star_azimuth,
                &mut gcfg.star_pitch,
            ] {
                a.settle_dwell_ms = ((a.settle_dwell_ms as f64 / scale).ceil() as u64).max(2);
            }
        }
        let gimbal = Gimbal::connect(&master, gcfg)
            .await
            .map_err(|e| format!("gimbal: {e}"))?;
        for a in AxisId::ALL {
            let ax = gimbal.axis(a);
            self.drive_ids.push(serde_json::json!({
                "axis": format!("{a:?}"),
                "node_id": ax.node().get(),
                "device_name": ax.device_name(),
                "device_type": format!("0x{:08X}", ax.device_type()),
                "identity": format!("{:?}", ax.identity()),
                "drive_limits_deg": ax.drive_limits_deg(),
            }));
        }
        let status = recorder
            .channel::<record::messages::AxisStatus>()
            .map_err(|e| e.to_string())?;
        let fault = match (
            cfg.sim.as_ref().and_then(|s| s.fault.as_ref()),
            &self.devices,
        ) {
            (Some(f), Some(d)) => {
                use crate::config::SimFaultKind as K;
                let node = |axis: &Option<String>| match axis.as_deref() {
                    Some("ins_azimuth") => cfg.axes.ins_azimuth.node_id,
                    Some("star_azimuth") => cfg.axes.star_azimuth.node_id,
                    _ => cfg.axes.star_pitch.node_id,
                };
                let pending = match f.kind {
                    K::TheodoliteSilent => f
                        .instrument
                        .as_ref()
                        .and_then(|i| d.theodolites.get(i))
                        .map(|t| PendingFault::Theodolite(t.theodolite.clone())),
                    K::DriveFault => Some(PendingFault::Drive(
                        d.can.control.clone(),
                        node(&f.axis),
                        shaftcal_sim::canopen::Fault::Stall,
                    )),
                    K::HeartbeatLoss => Some(PendingFault::Drive(
                        d.can.control.clone(),
                        node(&f.axis),
                        shaftcal_sim::canopen::Fault::HeartbeatStop(true),
                    )),
                };
                pending.map(|p| (f.after_moves, p))
            }
            _ => None,
        };
        let motion = GimbalMotion {
            gimbal: Some(gimbal),
            motion: Duration::ZERO,
            status,
            moves: 0,
            fault,
        };
        let operator = match &self.devices {
            Some(d) => Operator::Simulated {
                world: d.world.clone(),
                instruments: d
                    .theodolites
                    .iter()
                    .map(|(k, v)| (k.clone(), v.theodolite.clone()))
                    .collect(),
            },
            None => Operator::Console(Box::new(console_prompt)),
        };
        let exchanges = recorder
            .channel::<record::messages::TheodoliteExchange>()
            .map_err(|e| e.to_string())?;
        let angles = recorder
            .channel::<record::messages::AngleMeasurement>()
            .map_err(|e| e.to_string())?;
        let events = recorder
            .channel::<record::messages::ProcedureEvent>()
            .map_err(|e| e.to_string())?;
        let names: BTreeMap<String, String> = self
            .identities
            .iter()
            .map(|(k, i)| (k.clone(), format!("{k} {} #{}", i.name, i.serial)))
            .collect();
        let record = Box::new(move |r: BenchRecord| -> Result<(), BenchError> {
            let res = match r {
                BenchRecord::Exchanges {
                    instrument,
                    exchanges: xs,
                } => {
                    let who = names.get(&instrument).cloned().unwrap_or(instrument);
                    xs.iter()
                        .try_for_each(|x| exchanges.log(&exchange_record(&who, x)))
                }
                BenchRecord::TwoFace {
                    instrument,
                    reading,
                    ..
                } => {
                    let who = names.get(&instrument).cloned().unwrap_or(instrument);
                    [&reading.face_one, &reading.face_two]
                        .into_iter()
                        .try_for_each(|a| angles.log(&angle_record(&who, a)))
                }
                BenchRecord::Operator(text) => events.log(&record::messages::ProcedureEvent {
                    kind: record::messages::EventKind::Prompt,
                    step: String::new(),
                    step_index: 0,
                    attempt: 1,
                    text: Some(text),
                    outcome: None,
                }),
            };
            res.map_err(|e| BenchError::Record(e.to_string()))
        });
        self.bench = Some(HilBench::new(
            clients,
            cfg.stations.clone(),
            operator,
            motion,
            record,
        ));
        self.master = Some((master, tasks));
        Ok(())
    }

    fn instrument_records(&self) -> Vec<record::metadata::Instrument> {
        let mut v: Vec<record::metadata::Instrument> = self
            .identities
            .iter()
            .map(|(k, i)| record::metadata::Instrument {
                role: format!("theodolite {k}"),
                model: i.name.clone(),
                serial: i.serial.to_string(),
                firmware: i.firmware.as_ref().map(|f| format!("{f:?}")),
                port: self.ports.get(k).cloned(),
                calibration_due: None,
            })
            .collect();
        for d in &self.drive_ids {
            v.push(record::metadata::Instrument {
                role: format!("drive {}", d["axis"].as_str().unwrap_or("")),
                model: d["device_name"].as_str().unwrap_or("").to_string(),
                serial: d["identity"].as_str().unwrap_or("").to_string(),
                firmware: None,
                port: Some(format!("CANopen node {}", d["node_id"])),
                calibration_due: None,
            });
        }
        v
    }

    fn identities_json(&self) -> serde_json::Value {
        serde_json::json!({
            "theodolites": self.identities,
            "ports": self.ports,
            "drives": self.drive_ids,
        })
    }

    async fn teardown(&mut self) -> Vec<String> {
        let mut problems = Vec::new();
        if let Some(b) = self.bench.as_mut() {
            problems = b.motion_mut().teardown().await;
        }
        problems
    }

    fn motion_time(&mut self) -> Duration {
        self.bench
            .as_mut()
            .map_or(Duration::ZERO, |b| b.motion_mut().motion)
    }

    fn stop_devices(&mut self) {
        self.bench = None;
        if let Some((_, tasks)) = self.master.take() {
            tasks.shutdown();
        }
        if let Some(d) = self.devices.take() {
            d.stop();
        }
    }
}

fn console_prompt(msg: &str) -> Result<(), BenchError> {
    use std::io::{BufRead, Write};
    eprintln!("\n>>> {msg}");
    eprint!("    [Enter] continue, [a] abort: ");
    let _ = std::io::stderr().flush();
    let mut line = String::new();
    match std::io::stdin().lock().read_line(&mut line) {
        Ok(0) | Err(_) => Err(BenchError::Aborted),
        Ok(_) if line.trim().eq_ignore_ascii_case("a") => Err(BenchError::Aborted),
        Ok(_) => Ok(()),
    }
}

/// Progress bars per phase and the current step.
struct ProgressUi {
    bars: Option<(
        indicatif::MultiProgress,
        indicatif::ProgressBar,
        Mutex<Option<indicatif::ProgressBar>>,
    )>,
    lines: bool,
}

impl ProgressUi {
    fn new(enabled: bool, lines: bool) -> Self {
        if !enabled {
            return ProgressUi { bars: None, lines };
        }
        let mp = indicatif::MultiProgress::new();
        let total = mp.add(indicatif::ProgressBar::new(9));
        total.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>9} [{bar:30}] {pos}/{len} steps  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        total.set_prefix("run");
        ProgressUi {
            bars: Some((mp, total, Mutex::new(None))),
            lines: false,
        }
    }

    fn update(&self, p: &Progress) {
        let Some((mp, total, step)) = &self.bars else {
            if self.lines {
                match p {
                    Progress::StepStart { step, positions } => {
                        eprintln!("step: {} ({positions} sightings)", step.title())
                    }
                    Progress::Note(n) => eprintln!("  {n}"),
                    _ => {}
                }
            }
            return;
        };
        let mut step = step.lock().unwrap_or_else(PoisonError::into_inner);
        match p {
            Progress::StepStart { step: s, positions } => {
                let b = mp.add(indicatif::ProgressBar::new(*positions));
                b.set_style(
                    indicatif::ProgressStyle::with_template(
                        "{prefix:>9} [{bar:30}] {pos}/{len}  {msg}",
                    )
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                    .progress_chars("=> "),
                );
                b.set_prefix("step");
                b.set_message(s.title());
                total.set_message(s.title());
                *step = Some(b);
            }
            Progress::Sighted { what, .. } => {
                if let Some(b) = step.as_ref() {
                    b.inc(1);
                    b.set_message(what.clone());
                }
            }
            Progress::StepEnd { .. } => {
                if let Some(b) = step.take() {
                    b.finish_and_clear();
                }
                total.inc(1);
            }
            Progress::Note(n) => {
                let _ = mp.println(format!("  {n}"));
            }
        }
    }

    fn finish(&self) {
        if let Some((_, total, step)) = &self.bars {
            if let Some(b) = step.lock().unwrap_or_else(PoisonError::into_inner).take() {
                b.finish_and_clear();
            }
            total.finish_and_clear();
        }
    }
}
