//! `shaftcal run`: a whole calibration on a bench, real or simulated, ending in a verdict.
//!
//! The shape that keeps the hardware safe: [`run`] sets up the log, then calls the fallible body
//! ([`body`]: connect, identify, acquire) and, whatever the body returned (an error, a signal, a
//! lost drive, a panic in a step), tears the drives down after it, then evaluates, writes the run
//! folder and finishes the log. Every measurement taken is in the log whatever happens.
//!
//! * [`connect`]: the configuration mapped onto the drivers; [`session`]: connecting the devices; [`guard`]: the drive guard and its teardown;
//!   [`link`]: the link-lost signal; [`signals`]: SIGINT, SIGTERM, SIGHUP;
//!   [`motion`]: moves through the guard; [`record`]: recording glue; [`progress`]: what the
//!   operator sees; [`sweep`]: `shaftcal sweep`.

pub mod connect;
pub mod devices;
pub mod guard;
pub mod link;
pub mod motion;
pub mod progress;
pub mod record;
pub(crate) mod session;
pub mod signals;
pub mod sweep;

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use futures::FutureExt as _;
use sha2::{Digest, Sha256};

use self::connect::ConnectError;
use self::guard::DriveError;
use self::progress::ProgressUi;
use self::record::{hex, log_results, sanitize, set_aside_event, to_record_outcome};
use self::session::Session;
use self::signals::Shutdown;
use crate::config::bench_time::RunSchedule;
use crate::config::{Backend, BenchConfig, ConfigError};
use crate::procedure::acquire::{Acquisition, Progress, skipped_steps};
use crate::procedure::bench::{BenchError, StopKind};
use crate::procedure::evaluate::{Evaluation, evaluate};
use crate::procedure::measure::{Measurement, Step};
use crate::procedure::report::{LogFile, RunHeader, StepClock, host_name, write_reports};
use crate::procedure::requirements::Verdict;
use crate::record::{Recorder, RecorderOptions};
use std::collections::HashMap;

pub use self::record::MeasurementRecord;
pub use self::sweep::{SweepRequest, ad_hoc_sweep};

/// Options of a run.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Output folder (overrides the configuration's `output_dir`).
    pub out: Option<PathBuf>,
    /// Operator name (overrides the configuration's).
    pub operator: Option<String>,
    /// The unit's serial number (overrides the configuration's `[unit] serial`).
    pub serial: Option<String>,
    /// Show progress bars on the terminal.
    pub progress: bool,
    /// Print the current step as plain lines on standard error (when there are no bars).
    pub step_lines: bool,
    /// Serve the run's channels live on this address (Foxglove WebSocket).
    pub live: Option<std::net::SocketAddr>,
}

/// What a finished run reports.
#[derive(Debug)]
pub struct RunSummary {
    /// The run folder.
    pub dir: PathBuf,
    /// The verdict.
    pub verdict: Verdict,
    /// The evaluation.
    pub evaluation: Evaluation,
    /// How the run ended.
    pub stop_kind: StopKind,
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
    Record(#[from] crate::record::RecordError),
    /// The simulated devices could not be started.
    #[error("cannot start the simulated bench: {0} (are pseudo-terminals available? /dev/ptmx)")]
    Sim(std::io::Error),
    /// The unit serial given on the command line is not one.
    #[error(
        "--serial {0:?}: give the unit's serial number: 1 to 64 letters, digits and - _ . / (as on its type plate)"
    )]
    Serial(String),
    /// The signal handlers could not be installed.
    #[error("cannot install the signal handlers: {0}")]
    Signals(std::io::Error),
}

fn utc_now() -> String {
    humantime::format_rfc3339_seconds(SystemTime::now()).to_string()
}

fn stamp_for_folder() -> String {
    utc_now().replace([':', '-'], "")
}

/// Run a calibration from a configuration file.
pub async fn run(config_path: &Path, opts: RunOptions) -> Result<RunSummary, RunError> {
    // From here to the end of the process SIGINT, SIGTERM and SIGHUP are ours: none of them can
    // kill the process half-way through the teardown.
    let mut shutdown = Shutdown::install().map_err(RunError::Signals)?;
    // The tokio clock, like every bench time of the run (on a paused clock, virtual).
    let t0 = tokio::time::Instant::now();
    let mut cfg = BenchConfig::from_file(config_path)?;
    if let Some(serial) = &opts.serial {
        let ok = (1..=64).contains(&serial.len())
            && serial
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./".contains(c));
        if !ok {
            return Err(RunError::Serial(serial.clone()));
        }
        cfg.unit.serial = serial.clone();
    }
    let config_bytes = std::fs::read(config_path).map_err(|source| RunError::Io {
        path: config_path.to_path_buf(),
        source,
    })?;
    let sha = hex(&Sha256::digest(&config_bytes));
    let out_root = opts.out.clone().unwrap_or_else(|| cfg.output_dir.clone());
    let (run_id, dir) = new_run_folder(&out_root, &sanitize(&cfg.unit.serial))?;
    let live = crate::record::live::serve(opts.live, "shaftcal run").await?;
    let recorder = Recorder::create(
        dir.join("run.mcap"),
        RecorderOptions {
            live,
            ..RecorderOptions::default()
        },
    )?;
    let _log = recorder.capture_log()?;
    let started = utc_now();
    let operator_name = opts
        .operator
        .clone()
        .unwrap_or_else(|| cfg.station.operator.clone());
    write_run_metadata(&recorder, &cfg, config_path, config_bytes)?;
    for w in crate::results::hook::bench_warnings(&cfg.results, &out_root, &cfg.station.name).await
    {
        progress::say(format_args!("warning: {w}"));
    }

    // The fallible body, then the teardown, whatever the body did.
    let mut session = Session::default();
    let mut measurements: Vec<Measurement> = Vec::new();
    let mut skipped: Vec<Step> = Vec::new();
    let mut clock = StepClock::default();
    let body = body(
        &cfg,
        &recorder,
        &mut session,
        &mut shutdown,
        &opts,
        &operator_name,
        &mut measurements,
        &mut skipped,
        &mut clock,
    );
    let result = catch_panics(body).await;
    let teardown = session.teardown().await;
    let (mut stopped, mut stop_reason, mut stop_kind) = match &result {
        Ok(()) => (None, None, StopKind::Completed),
        Err(s) => (Some(s.outcome()), Some(s.to_string()), s.kind()),
    };
    if let Some(ev) = recorder
        .channel::<crate::record::messages::ProcedureEvent>()
        .ok()
        .zip(teardown.as_ref())
    {
        let _ = ev.0.log(&crate::record::messages::ProcedureEvent {
            kind: crate::record::messages::EventKind::StepEnd,
            step: "teardown".into(),
            step_index: 99,
            attempt: 1,
            text: Some(ev.1.summary()),
            outcome: None,
        });
    }
    if let Some(t) = teardown.as_ref().filter(|t| !t.problems.is_empty()) {
        let msg = format!("teardown: {}", t.problems.join("; "));
        match stop_reason.as_mut() {
            None => {
                stopped = Some(Verdict::Error);
                stop_reason = Some(msg);
                stop_kind = StopKind::TeardownFailed;
            }
            Some(r) => r.push_str(&format!(" ({msg})")),
        }
    }

    let evaluation = evaluate(&cfg, &measurements, stopped).with_skipped(&skipped);
    let step_durations = clock.durations();
    let mut header = RunHeader {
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
        hostname: host_name(),
        duration_s: t0.elapsed().as_secs_f64(),
        plan: plan_figures(&cfg, &evaluation, &step_durations),
        step_durations,
        instruments: session.identities_json(),
        log: None,
        stop_kind,
        stop_reason: stop_reason.clone(),
    };
    log_results(&recorder, &evaluation);
    let mut files =
        write_reports(&dir, &header, &cfg, &evaluation, &measurements).map_err(|source| {
            RunError::Io {
                path: dir.clone(),
                source,
            }
        })?;
    if let Err(e) = recorder.attach_files(&files) {
        tracing::warn!(error = %e, "the reports could not be attached to the run log");
    }
    let motion = session.motion_time();
    let measuring = session.measuring();
    session.stop_devices().await;
    let result = crate::record::metadata::RunResult {
        outcome: to_record_outcome(evaluation.verdict),
        kind: stop_kind,
        reason: stop_reason.clone(),
        steps_passed: evaluation
            .requirements
            .iter()
            .filter(|r| r.outcome == Verdict::Pass)
            .count() as u32,
        steps_failed: evaluation
            .requirements
            .iter()
            .filter(|r| r.outcome == Verdict::Fail)
            .count() as u32,
    };
    let mut verdict = evaluation.verdict;
    match recorder.finish(&result) {
        Ok(f) => {
            // The reports beside the finished log name it with its hash.
            if let Ok(log) = LogFile::of(&f.path) {
                header.log = Some(log);
                let _ = write_reports(&dir, &header, &cfg, &evaluation, &measurements);
            }
            files.push(f.path.clone());
        }
        Err(e) => {
            // The log could not be finished: the run cannot be signed off.
            verdict = Verdict::Error;
            stop_kind = StopKind::LogFailed;
            stop_reason = Some(format!("the run log could not be finished: {e}"));
        }
    }
    let stored = crate::results::hook::after_run(&cfg.results, &out_root, &dir).await;
    stored.notes.iter().for_each(progress::say);
    files.extend(stored.files);
    Ok(RunSummary {
        dir,
        verdict,
        evaluation,
        stop_kind,
        stop_reason,
        wall: t0.elapsed(),
        motion,
        measuring,
        files,
    })
}

/// Why a run stopped before its end.
#[derive(Debug, thiserror::Error)]
pub enum Stop {
    /// The bench failed or the operator aborted.
    #[error(transparent)]
    Bench(#[from] BenchError),
    /// A step panicked (a bug); the drives were torn down after it.
    #[error("internal error in a step: {0} (the drives were torn down; please report this)")]
    Panic(String),
}

impl Stop {
    /// The stable kind of a run stopped by this.
    pub fn kind(&self) -> StopKind {
        match self {
            Stop::Bench(e) => e.kind(),
            Stop::Panic(_) => StopKind::InternalError,
        }
    }

    /// The outcome of a run stopped by this: ABORTED when the operator stopped it (an abort, a
    /// signal, a skipped one-step sweep), ERROR otherwise. It follows [`Stop::kind`], so the
    /// outcome and the stop kind of a record never disagree.
    pub fn outcome(&self) -> Verdict {
        match self.kind() {
            StopKind::Aborted => Verdict::Aborted,
            _ => Verdict::Error,
        }
    }
}

/// Await `body`, turning a panic in it into [`Stop::Panic`], so that the caller's teardown after it
/// runs in every case.
pub async fn catch_panics(
    body: impl std::future::Future<Output = Result<(), BenchError>>,
) -> Result<(), Stop> {
    match std::panic::AssertUnwindSafe(body).catch_unwind().await {
        Ok(r) => r.map_err(Stop::from),
        Err(panic) => Err(Stop::Panic(panic_message(&*panic))),
    }
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a step panicked".into())
}

/// The fallible part of a run: connect, identify, acquire. Returns at the first error, on a signal
/// or when a drive's link is lost (racing every wait, the operator's prompt included); the caller
/// tears down after it.
#[allow(clippy::too_many_arguments)] // the run's state, passed as it is
async fn body(
    cfg: &BenchConfig,
    recorder: &Recorder,
    session: &mut Session,
    shutdown: &mut Shutdown,
    opts: &RunOptions,
    operator_name: &str,
    measurements: &mut Vec<Measurement>,
    skipped: &mut Vec<Step>,
    clock: &mut StepClock,
) -> Result<(), BenchError> {
    tokio::select! {
        r = session.connect(cfg, recorder) => r?,
        _ = shutdown.recv() => return Err(BenchError::Aborted),
    }
    write_station(recorder, cfg, session, operator_name)?;
    let mut links = session.link_watch();
    let Some(bench) = session.bench.as_mut() else {
        return Err(ConnectError::Gimbal(DriveError::NotConnected).into());
    };
    let progress = ProgressUi::new(opts.progress, opts.step_lines);
    let events = recorder
        .channel::<crate::record::messages::ProcedureEvent>()
        .map_err(BenchError::record)?;
    let meas_channel = recorder
        .channel_on::<MeasurementRecord>(MeasurementRecord::TOPIC)
        .map_err(BenchError::record)?;
    // Each step's index in the run and its attempt under way (steps overlap in an overlapped
    // run, so a step's end is not the last start's).
    let mut step_index = 0u32;
    let mut steps: HashMap<Step, (u32, u32)> = HashMap::new();
    let mut on_progress = |p: &Progress, m: Option<&Measurement>| {
        progress.update(p);
        clock.observe(p);
        use crate::record::messages::{EventKind, ProcedureEvent};
        let event = |kind, step: &str, step_index, attempt, text| ProcedureEvent {
            kind,
            step: step.into(),
            step_index,
            attempt,
            text,
            outcome: None,
        };
        match p {
            Progress::StepStart { step, attempt, .. } => {
                // A step taken again keeps its index.
                let index = match steps.get(step) {
                    Some((i, _)) if *attempt > 1 => *i,
                    _ => {
                        step_index += 1;
                        step_index
                    }
                };
                steps.insert(*step, (index, *attempt));
                let _ = events.log(&event(
                    EventKind::StepStart,
                    step.title(),
                    index,
                    *attempt,
                    None,
                ));
                recorder.flush();
            }
            Progress::StepEnd { step } => {
                let (index, attempt) = steps.get(step).copied().unwrap_or((step_index, 1));
                let _ = events.log(&event(
                    EventKind::StepEnd,
                    step.title(),
                    index,
                    attempt,
                    None,
                ));
                recorder.flush();
            }
            Progress::SetAside {
                step,
                attempt,
                request,
                sightings,
            } => {
                let index = steps.get(step).map_or(step_index, |(i, _)| *i);
                let _ = events.log(&set_aside_event(
                    *step, index, *attempt, *request, *sightings,
                ));
                recorder.flush();
            }
            Progress::Note(text) => {
                let _ = events.log(&event(
                    EventKind::Prompt,
                    "",
                    step_index,
                    1,
                    Some(text.clone()),
                ));
            }
            Progress::Sighted { .. } => {}
        }
        if let Some(m) = m {
            let _ = meas_channel.log(&MeasurementRecord(m.clone()));
        }
    };
    let mut acq = Acquisition::new(bench, cfg, &mut on_progress);
    let acquisition = async {
        match cfg.bench_time.schedule {
            RunSchedule::Sequential => acq.run_all().await,
            RunSchedule::Overlapped => crate::plan::execute::overlapped(&mut acq, cfg).await,
        }
    };
    let result = tokio::select! {
        r = acquisition => r,
        _ = shutdown.recv() => Err(BenchError::Aborted),
        stop = links.lost() => Err(stop.into()),
    };
    *measurements = std::mem::take(&mut acq.measurements);
    *skipped = skipped_steps(&acq.set_aside);
    drop(acq);
    progress.finish();
    result?;
    if !recorder.health().is_ok() {
        let health = recorder.health();
        return Err(BenchError::record(match health.failure {
            Some(reason) => crate::record::RecordError::WriterFailed { reason },
            None => crate::record::RecordError::Dropped {
                count: health.dropped,
            },
        }));
    }
    Ok(())
}

/// The station, its operator and the instruments as identified at connect.
pub(crate) fn write_station(
    recorder: &Recorder,
    cfg: &BenchConfig,
    session: &Session,
    operator: &str,
) -> Result<(), BenchError> {
    let instruments = session.instrument_records();
    tracing::info!(
        station = %cfg.station.name,
        instruments = instruments.len(),
        "connected and identified"
    );
    recorder
        .metadata(&crate::record::metadata::Station {
            station_id: cfg.station.name.clone(),
            host: None,
            operator: Some(operator.to_string()),
            instruments,
        })
        .map_err(BenchError::record)
}

pub(crate) fn write_run_metadata(
    recorder: &Recorder,
    cfg: &BenchConfig,
    config_path: &Path,
    config_bytes: Vec<u8>,
) -> Result<(), RunError> {
    use crate::record::metadata as md;
    recorder.metadata(&md::UnitUnderTest {
        serial: cfg.unit.serial.clone(),
        part_number: cfg.unit.model.clone(),
        revision: None,
        firmware: None,
    })?;
    recorder.metadata(&md::FoxgloveDevice {
        device_name: format!("{} {}", cfg.unit.model, cfg.unit.serial),
        device_id: Some(cfg.unit.serial.clone()),
        project_id: Some(cfg.station.name.clone()),
    })?;
    // The `software` record is written by the recorder itself at create.
    recorder.configuration(
        &md::Configuration {
            file_name: config_path
                .file_name()
                .map(|f| f.to_string_lossy().into_owned()),
            content: serde_json::to_value(cfg).unwrap_or_default(),
        },
        Some(config_bytes),
    )?;
    Ok(())
}

/// A new run folder `<serial>-<UTC stamp>` under `root`; a second run in the same second gets
/// `-2`, `-3`, ... (the folder is created atomically, so two processes cannot share one).
pub(crate) fn new_run_folder(root: &Path, prefix: &str) -> Result<(String, PathBuf), RunError> {
    let io = |path: &Path, source| RunError::Io {
        path: path.to_path_buf(),
        source,
    };
    std::fs::create_dir_all(root).map_err(|e| io(root, e))?;
    let base = format!("{prefix}-{}", stamp_for_folder());
    for k in 1u32.. {
        let id = if k == 1 {
            base.clone()
        } else {
            format!("{base}-{k}")
        };
        let dir = root.join(&id);
        match std::fs::create_dir(&dir) {
            Ok(()) => return Ok((id, dir)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(io(&dir, e)),
        }
    }
    unreachable!("u32 folders in one second")
}

/// The plan's predictions next to what the run achieved, for the report; a plan that cannot be
/// predicted leaves them out of the report and says why in the log.
pub fn plan_figures(
    cfg: &BenchConfig,
    e: &Evaluation,
    steps: &[crate::procedure::report::StepDuration],
) -> Option<crate::procedure::report::PlanFigures> {
    crate::plan::achieved::figures(cfg, e, steps)
        .inspect_err(|err| tracing::warn!(%err, "the plan's predictions are not in the report"))
        .ok()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedure::bench::StepRequest;

    #[test]
    fn a_stop_the_operator_asked_for_is_aborted_and_every_other_is_an_error() {
        let stops = [
            (Stop::Bench(BenchError::Aborted), Verdict::Aborted),
            (
                Stop::Bench(BenchError::StepInterrupted(StepRequest::Skip)),
                Verdict::Aborted,
            ),
            (
                Stop::Bench(BenchError::LinkLost {
                    axis: "star_pitch".into(),
                    closed: false,
                }),
                Verdict::Error,
            ),
            (Stop::Panic("x".into()), Verdict::Error),
        ];
        for (stop, want) in stops {
            assert_eq!(stop.outcome(), want, "{stop}");
            assert_eq!(stop.kind() == StopKind::Aborted, want == Verdict::Aborted);
        }
    }
}
