//! `shaftcal sim serve`: the simulated bench as a service for other programs (docs/simulator.md).
//!
//! Starts the devices ([`super::devices::start_with`]), prints every endpoint in one JSON line,
//! then carries out control commands from standard input or a Unix socket and the steps of a
//! scenario, one at a time, until SIGTERM or SIGINT (or, when standard input is the control
//! channel, until it closes). Every command with its reply, and every injected, fired and
//! cleared fault, can be recorded to MCAP.

use std::io::{BufRead, Write};
use std::path::PathBuf;

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt};
use tokio::sync::{mpsc, oneshot};

use super::control::{self, Controller, DriveFault, FaultEvent};
use super::devices::{DeviceOptions, StartError, start_with};
use super::scenario::{Scenario, command_json};
use crate::config::BenchConfig;
use crate::record::messages::Payload;
use crate::record::{Channel, RecordError, Recorder, RecorderOptions};

/// How `sim serve` runs.
#[derive(Debug, Clone, Default)]
pub struct ServeOptions {
    /// Transports of the devices.
    pub devices: DeviceOptions,
    /// The control channel on this Unix socket (standard input is then not read).
    pub control_socket: Option<PathBuf>,
    /// A scenario to play.
    pub scenario: Option<Scenario>,
    /// Record commands and faults to this MCAP file.
    pub record: Option<PathBuf>,
    /// The seed (over the scenario's and the configuration's).
    pub seed: Option<u64>,
}

/// Why `sim serve` could not run.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The devices did not start.
    #[error(transparent)]
    Start(#[from] StartError),
    /// The control socket.
    #[error(
        "cannot listen on the control socket {path}: {source} (is the directory there and writable?)"
    )]
    Socket {
        /// The path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The recording.
    #[error("recording to {path}: {source}")]
    Record {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: RecordError,
    },
    /// Signals.
    #[error("cannot watch for SIGTERM/SIGINT: {0}")]
    Signals(#[source] std::io::Error),
    /// The endpoints line.
    #[error("cannot write to standard output: {0}")]
    Stdout(#[source] std::io::Error),
}

/// One control command with its reply, as recorded on `/sim/control`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControlRecord {
    /// Where the command came from: `stdin`, `socket` or `scenario`.
    pub source: String,
    /// Simulated time when it was carried out, s.
    pub sim_time_s: f64,
    /// The command's name (`inject`, `status`…), empty when the line was not a command.
    pub cmd: String,
    /// Whether it was carried out.
    pub ok: bool,
    /// Why it was refused.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The request line as received (JSON; for a scenario step, its command).
    pub request_json: String,
    /// The reply line as sent (JSON).
    pub reply_json: String,
}

impl Payload for ControlRecord {
    const SCHEMA_NAME: &'static str = "shaftcal.SimControl";
    const TOPIC: &'static str = "/sim/control";
}

/// A fault injected, fired (applied on the wire) or cleared, as recorded on `/sim/fault`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FaultRecord {
    /// `injected`, `fired` or `cleared`.
    pub event: String,
    /// `theodolite T1`, `node 3` or `all`.
    pub device: String,
    /// The fault's kind (`late`, `following_error`…), empty for a clear.
    pub kind: String,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// The fault with its fields (JSON).
    pub fault_json: String,
    /// When it fires or where it fired (JSON).
    pub detail_json: String,
}

impl Payload for FaultRecord {
    const SCHEMA_NAME: &'static str = "shaftcal.SimFault";
    const TOPIC: &'static str = "/sim/fault";
}

struct Log {
    recorder: Recorder,
    control: Channel<ControlRecord>,
    faults: Channel<FaultRecord>,
    path: PathBuf,
}

impl Log {
    fn open(path: PathBuf) -> Result<Self, ServeError> {
        let err = |source| ServeError::Record {
            path: path.clone(),
            source,
        };
        let recorder = Recorder::create(&path, RecorderOptions::default()).map_err(err)?;
        let control = recorder.channel::<ControlRecord>().map_err(err)?;
        let faults = recorder.channel::<FaultRecord>().map_err(err)?;
        Ok(Self {
            recorder,
            control,
            faults,
            path,
        })
    }

    fn fault(&self, ev: &FaultEvent, sim_time_s: f64) {
        let kind = ev
            .fault
            .get("kind")
            .and_then(Value::as_str)
            .unwrap_or_default()
            .to_string();
        let _ = self.faults.log(&FaultRecord {
            event: ev.event.to_string(),
            device: ev.device.clone(),
            kind,
            sim_time_s,
            fault_json: ev.fault.to_string(),
            detail_json: ev.detail.to_string(),
        });
    }
}

/// Where a control line came from, and where its reply goes.
enum Source {
    Stdin,
    Socket(oneshot::Sender<String>),
    Scenario(usize),
}

enum Input {
    Line(Source, String),
    Command(Source, control::Command),
    StdinClosed,
}

/// Run `sim serve` for `cfg` until a signal (or the end of standard input when it is the
/// control channel).
pub async fn run(mut cfg: BenchConfig, opts: ServeOptions) -> Result<(), ServeError> {
    let seed = opts
        .seed
        .or(opts.scenario.as_ref().and_then(|s| s.seed))
        .unwrap_or_else(|| cfg.sim.as_ref().map_or(0, |s| s.seed));
    cfg.sim.get_or_insert_with(Default::default).seed = seed;
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .map_err(ServeError::Signals)?;
    let mut sigint = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt())
        .map_err(ServeError::Signals)?;
    let devices = start_with(&cfg, &opts.devices).await?;
    let log = opts.record.clone().map(Log::open).transpose()?;
    let (tx, mut rx) = mpsc::channel::<Input>(64);
    let control_name = match &opts.control_socket {
        Some(path) => {
            remove_stale_socket(path).map_err(|source| ServeError::Socket {
                path: path.clone(),
                source,
            })?;
            let listener =
                tokio::net::UnixListener::bind(path).map_err(|source| ServeError::Socket {
                    path: path.clone(),
                    source,
                })?;
            tokio::spawn(accept_control(listener, tx.clone()));
            path.display().to_string()
        }
        None => {
            read_stdin(tx.clone());
            "stdin".to_string()
        }
    };
    let mut endpoints = devices.paths_json();
    endpoints["control"] = control_name.clone().into();
    endpoints["seed"] = seed.into();
    if let Some(l) = &log {
        endpoints["record"] = l.path.display().to_string().into();
    }
    let clock = devices.clock.clone();
    // Faults as they fire, into the log.
    let (fired_tx, mut fired_rx) = mpsc::unbounded_channel::<FaultEvent>();
    for (name, t) in devices.instruments() {
        let (stx, mut srx) = mpsc::unbounded_channel();
        t.report_faults(stx);
        let out = fired_tx.clone();
        tokio::spawn(async move {
            while let Some(f) = srx.recv().await {
                let f: shaftcal_sim::geocom::FiredFault = f;
                let _ = out.send(FaultEvent {
                    event: "fired",
                    device: format!("theodolite {name}"),
                    fault: serde_json::to_value(&f.fault).unwrap_or_default(),
                    detail: json!({ "line": f.line, "rpc": f.rpc, "instrument_time_s": f.at_s }),
                });
            }
        });
    }
    if let Some(can) = &devices.can {
        let (stx, mut srx) = mpsc::unbounded_channel();
        can.control.report_faults(stx).await;
        let out = fired_tx.clone();
        tokio::spawn(async move {
            while let Some(f) = srx.recv().await {
                let f: shaftcal_sim::canopen::AppliedFault = f;
                let _ = out.send(FaultEvent {
                    event: "fired",
                    device: format!("node {}", f.node),
                    fault: serde_json::to_value(DriveFault::from_sim(f.fault)).unwrap_or_default(),
                    detail: json!({ "bus_time_s": f.at.as_secs_f64() }),
                });
            }
        });
    }
    drop(fired_tx);
    if let Some(s) = &opts.scenario {
        tokio::spawn(play(s.clone(), clock.clone(), tx.clone()));
    }
    drop(tx);
    let mut controller = Controller::new(&cfg, devices, endpoints.clone());
    {
        let mut out = std::io::stdout().lock();
        writeln!(out, "{endpoints}").map_err(ServeError::Stdout)?;
        out.flush().map_err(ServeError::Stdout)?;
    }
    let stdin_is_control = opts.control_socket.is_none();
    loop {
        tokio::select! {
            _ = sigterm.recv() => break,
            _ = sigint.recv() => break,
            Some(ev) = fired_rx.recv() => {
                if let Some(l) = &log {
                    l.fault(&ev, clock.now().as_secs_f64());
                }
            }
            input = rx.recv() => match input {
                None => {
                    // No control channel left (a socket that failed): serve until signalled.
                    tokio::select! { _ = sigterm.recv() => (), _ = sigint.recv() => () }
                    break;
                }
                Some(Input::StdinClosed) if stdin_is_control => break,
                Some(Input::StdinClosed) => {}
                Some(Input::Line(source, line)) => {
                    let Some(parsed) = control::parse(&line) else {
                        answer(source, "");
                        continue;
                    };
                    let (id, outcome, cmd) = match parsed {
                        Ok(req) => {
                            let cmd = cmd_name(&req.command);
                            let r = controller.execute(&req.command).await;
                            (req.id, r, cmd)
                        }
                        Err((id, e)) => (id, Err(e), String::new()),
                    };
                    finish(&log, &clock, source, &line, &id, cmd, outcome);
                }
                Some(Input::Command(source, command)) => {
                    let line = command_json(&command).to_string();
                    let r = controller.execute(&command).await;
                    let cmd = cmd_name(&command);
                    finish(&log, &clock, source, &line, &Value::Null, cmd, r);
                }
            },
        }
    }
    // Faults that fired up to the end.
    while let Ok(ev) = fired_rx.try_recv() {
        if let Some(l) = &log {
            l.fault(&ev, clock.now().as_secs_f64());
        }
    }
    controller.into_devices().stop();
    if let Some(path) = &opts.control_socket {
        let _ = remove_stale_socket(path);
    }
    if let Some(l) = log {
        let path = l.path.clone();
        drop(l.control);
        drop(l.faults);
        l.recorder
            .close()
            .map_err(|source| ServeError::Record { path, source })?;
    }
    Ok(())
}

/// Remove a socket left at `path` by an earlier server (bind would fail on it); anything else
/// there is not ours to delete and is refused.
fn remove_stale_socket(path: &std::path::Path) -> std::io::Result<()> {
    use std::os::unix::fs::FileTypeExt as _;
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
        Ok(m) if m.file_type().is_socket() => std::fs::remove_file(path),
        Ok(_) => Err(std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "a file that is not a socket is there; name a new path",
        )),
    }
}

fn cmd_name(c: &control::Command) -> String {
    command_json(c)
        .get("cmd")
        .and_then(Value::as_str)
        .unwrap_or_default()
        .to_string()
}

/// Reply, log the command and the faults it injected or cleared.
fn finish(
    log: &Option<Log>,
    clock: &shaftcal_sim::clock::SimClock,
    source: Source,
    line: &str,
    id: &Value,
    cmd: String,
    outcome: Result<(serde_json::Map<String, Value>, Vec<FaultEvent>), control::ControlError>,
) {
    let (fields, events) = match outcome {
        Ok((f, e)) => (Ok(f), e),
        Err(e) => (Err(e), Vec::new()),
    };
    let reply = control::reply(id, &fields);
    let t = clock.now().as_secs_f64();
    if let Some(l) = log {
        let source_name = match &source {
            Source::Stdin => "stdin".to_string(),
            Source::Socket(_) => "socket".to_string(),
            Source::Scenario(line) => format!("scenario:{line}"),
        };
        let _ = l.control.log(&ControlRecord {
            source: source_name,
            sim_time_s: t,
            cmd,
            ok: fields.is_ok(),
            error: fields.as_ref().err().map(ToString::to_string),
            request_json: line.to_string(),
            reply_json: reply.to_string(),
        });
        for ev in &events {
            l.fault(ev, t);
        }
    }
    if let (Source::Scenario(at), Err(e)) = (&source, &fields) {
        eprintln!("warning: scenario step at line {at}: {e}");
    }
    answer(source, &reply.to_string());
}

fn answer(source: Source, reply: &str) {
    match source {
        Source::Stdin => {
            if reply.is_empty() {
                return;
            }
            let mut out = std::io::stdout().lock();
            // A closed standard output must not end the simulation.
            let _ = writeln!(out, "{reply}").and_then(|()| out.flush());
        }
        Source::Socket(tx) => {
            let _ = tx.send(reply.to_string());
        }
        Source::Scenario(_) => {}
    }
}

/// Standard input, line by line, on a thread of its own: a blocking read must not hold up the
/// end of the process (a tokio blocking task would be waited for at shutdown).
fn read_stdin(tx: mpsc::Sender<Input>) {
    std::thread::Builder::new()
        .name("sim-control-stdin".into())
        .spawn(move || {
            for line in std::io::stdin().lock().lines() {
                let Ok(line) = line else { break };
                if tx.blocking_send(Input::Line(Source::Stdin, line)).is_err() {
                    return;
                }
            }
            let _ = tx.blocking_send(Input::StdinClosed);
        })
        .map(drop)
        .unwrap_or_else(|e| eprintln!("warning: cannot read standard input: {e}"));
}

async fn accept_control(listener: tokio::net::UnixListener, tx: mpsc::Sender<Input>) {
    loop {
        let Ok((stream, _)) = listener.accept().await else {
            return;
        };
        let tx = tx.clone();
        tokio::spawn(async move {
            let (rd, mut wr) = stream.into_split();
            let mut lines = tokio::io::BufReader::new(rd).lines();
            while let Ok(Some(line)) = lines.next_line().await {
                let (rtx, rrx) = oneshot::channel();
                if tx
                    .send(Input::Line(Source::Socket(rtx), line))
                    .await
                    .is_err()
                {
                    return;
                }
                let Ok(reply) = rrx.await else { return };
                if reply.is_empty() {
                    continue;
                }
                if wr.write_all(format!("{reply}\n").as_bytes()).await.is_err() {
                    return;
                }
            }
        });
    }
}

async fn play(s: Scenario, clock: shaftcal_sim::clock::SimClock, tx: mpsc::Sender<Input>) {
    for step in s.steps {
        clock
            .sleep_until(std::time::Duration::from_secs_f64(step.at_s))
            .await;
        if tx
            .send(Input::Command(Source::Scenario(step.line), step.command))
            .await
            .is_err()
        {
            return;
        }
    }
}
