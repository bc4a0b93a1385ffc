//! The control channel of a running simulated bench (`shaftcal sim serve`): JSON-line commands
//! that inject and clear faults, read and change the bench truth, point the theodolites and
//! scale or pause simulated time (docs/simulator.md §7).
//!
//! [`parse`] turns one line into a [`Request`] (or a refusal that changes nothing);
//! [`Controller::execute`] carries it out on the running devices and gives the reply's fields.
//! Every command is checked whole before anything changes.

use std::collections::BTreeMap;
use std::sync::PoisonError;

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value, json};
use shaftcal_sim::bench::ShaftId;
use shaftcal_sim::canopen::Fault as DriveFaultKind;
use shaftcal_sim::geocom::{Fault as TheodoliteFault, ScheduledFault, SimTheodolite, Trigger};

use super::devices::SimDevices;
use super::world::{InView, World, place};
use crate::config::{BenchConfig, SimTruth};
use crate::procedure::bench::{StationId, Target};

/// One control request: its id (echoed in the reply) and the command.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// Anything the sender chose, echoed; `null` when absent.
    pub id: Value,
    /// What to do.
    pub command: Command,
}

/// A control command (docs/simulator.md §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum Command {
    /// Endpoints, simulated time, rate, scheduled faults.
    Status {},
    /// The true shaft angles.
    Shafts {},
    /// Set the true shaft angles, degrees (only when the drives are external: `--can none`).
    SetShafts {
        /// INS azimuth β.
        #[serde(default)]
        ins_azimuth_deg: Option<f64>,
        /// Star-sensor azimuth γ.
        #[serde(default)]
        star_azimuth_deg: Option<f64>,
        /// Star-sensor pitch θ.
        #[serde(default)]
        star_pitch_deg: Option<f64>,
    },
    /// The bench truth and where each theodolite stands.
    Truth {},
    /// Change part of the bench truth (`[sim.truth]` names, and the fixtures' mirror and cube).
    SetTruth {
        /// The fields to change.
        truth: Map<String, Value>,
    },
    /// Set a theodolite up at a station, on a target (`null`: nothing in view).
    Point {
        /// The theodolite's name in the configuration.
        theodolite: String,
        /// The station.
        station: StationId,
        /// The target.
        #[serde(default)]
        target: Option<Target>,
    },
    /// Schedule a fault.
    Inject {
        /// A theodolite by name…
        #[serde(default)]
        theodolite: Option<String>,
        /// …or a drive by node id.
        #[serde(default)]
        node: Option<u8>,
        /// The fault (`kind` and its fields).
        fault: Value,
        /// The device's input events to let pass first.
        #[serde(default)]
        after: u64,
        /// Theodolites: on every request from then on, until cleared.
        #[serde(default)]
        every: bool,
    },
    /// Remove scheduled faults and end the lasting ones (of one device, or of all).
    Clear {
        /// A theodolite by name.
        #[serde(default)]
        theodolite: Option<String>,
        /// A drive by node id.
        #[serde(default)]
        node: Option<u8>,
    },
    /// Run simulated time at `rate` (0 pauses).
    Time {
        /// Simulated seconds per real second.
        rate: f64,
    },
    /// Stop simulated time.
    Pause {},
    /// Restart simulated time at the rate it had before the pause.
    Resume {},
}

/// A drive fault as the control channel names it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum DriveFault {
    /// The drive faults at once with this error code (EMCY, Fault).
    DriveFault {
        /// The CiA 402 error code (0x603F).
        #[serde(default = "generic_error")]
        code: u16,
    },
    /// The load stalls: a following-error fault (0x8611) during the next move.
    FollowingError,
    /// The heartbeat stops.
    HeartbeatLoss,
    /// The node sends nothing at all.
    Silent,
    /// The next SDO request is aborted with this code.
    SdoAbort {
        /// The SDO abort code.
        code: u32,
    },
    /// The next `count` SDO responses are lost.
    DropSdoResponses {
        /// How many.
        count: u32,
    },
}

fn generic_error() -> u16 {
    0x1000
}

impl DriveFault {
    fn to_sim(self) -> DriveFaultKind {
        match self {
            Self::DriveFault { code } => DriveFaultKind::DriveFault(code),
            Self::FollowingError => DriveFaultKind::Stall,
            Self::HeartbeatLoss => DriveFaultKind::HeartbeatStop(true),
            Self::Silent => DriveFaultKind::Silence(true),
            Self::SdoAbort { code } => DriveFaultKind::AbortNextSdo(code),
            Self::DropSdoResponses { count } => DriveFaultKind::DropSdoResponses(count),
        }
    }

    /// The control channel's name of a fault the drives report (`None` for the ones it
    /// cannot inject, such as an end of silence).
    pub fn from_sim(f: DriveFaultKind) -> Option<Self> {
        Some(match f {
            DriveFaultKind::DriveFault(code) => Self::DriveFault { code },
            DriveFaultKind::Stall => Self::FollowingError,
            DriveFaultKind::HeartbeatStop(true) => Self::HeartbeatLoss,
            DriveFaultKind::Silence(true) => Self::Silent,
            DriveFaultKind::AbortNextSdo(code) => Self::SdoAbort { code },
            DriveFaultKind::DropSdoResponses(count) => Self::DropSdoResponses { count },
            DriveFaultKind::HeartbeatStop(false) | DriveFaultKind::Silence(false) => return None,
        })
    }
}

/// Why a control request was refused. Nothing changed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// Not a JSON object.
    #[error("not a JSON object: {0}; send one object per line, e.g. {{\"cmd\":\"status\"}}")]
    NotJson(String),
    /// No `cmd`, an unknown one, or wrong fields.
    #[error(
        "{0} (commands: status, shafts, set_shafts, truth, set_truth, point, inject, clear, time, pause, resume; docs/simulator.md §7)"
    )]
    BadCommand(String),
    /// No such theodolite.
    #[error("no theodolite {name:?}: the configuration has {known}")]
    UnknownTheodolite {
        /// The name sent.
        name: String,
        /// The configured names.
        known: String,
    },
    /// No such drive.
    #[error("no drive with node id {node}: the drives are nodes {known}")]
    UnknownNode {
        /// The node sent.
        node: u8,
        /// The configured nodes.
        known: String,
    },
    /// Both or neither of `theodolite` and `node`.
    #[error("name the device: either \"theodolite\" or \"node\", not both")]
    WhichDevice,
    /// A fault that does not fit the device.
    #[error("{device}: bad fault: {why}")]
    BadFault {
        /// The device.
        device: String,
        /// What is wrong.
        why: String,
    },
    /// A bad truth field.
    #[error("bad truth: {0}")]
    BadTruth(String),
    /// A bad rate.
    #[error("{0}")]
    BadRate(#[from] shaftcal_sim::clock::BadRate),
    /// The drives have stopped.
    #[error("the simulated drives have stopped; restart sim serve")]
    DrivesGone,
    /// A drive command with no simulated drives.
    #[error(
        "the drives are external (sim serve --can none): fault them on their own side; only the theodolites can be faulted here"
    )]
    NoSimulatedDrives,
    /// `set_shafts` while the simulated drives turn the shafts.
    #[error(
        "the simulated drives turn the shafts: move them over CAN, or start sim serve with --can none to report the angles of other drives with set_shafts"
    )]
    DrivesOwnShafts,
    /// A shaft angle that is not a finite number.
    #[error("{shaft}: {value} is not a finite angle in degrees")]
    BadShaftAngle {
        /// The field.
        shaft: &'static str,
        /// The value sent.
        value: f64,
    },
}

/// Parse one control line. Blank lines are not requests (`None`).
pub fn parse(line: &str) -> Option<Result<Request, (Value, ControlError)>> {
    let line = line.trim();
    if line.is_empty() {
        return None;
    }
    let mut obj = match serde_json::from_str::<Value>(line) {
        Ok(Value::Object(o)) => o,
        Ok(other) => return Some(Err((Value::Null, ControlError::NotJson(other.to_string())))),
        Err(e) => return Some(Err((Value::Null, ControlError::NotJson(e.to_string())))),
    };
    let id = obj.remove("id").unwrap_or(Value::Null);
    Some(
        serde_json::from_value::<Command>(Value::Object(obj))
            .map(|command| Request {
                id: id.clone(),
                command,
            })
            .map_err(|e| (id, ControlError::BadCommand(e.to_string()))),
    )
}

/// The reply line to a request: `{"id":…,"ok":true,…fields}` or `{"id":…,"ok":false,"error":…}`.
pub fn reply(id: &Value, outcome: &Result<Map<String, Value>, ControlError>) -> Value {
    let mut o = Map::new();
    o.insert("id".into(), id.clone());
    match outcome {
        Ok(fields) => {
            o.insert("ok".into(), true.into());
            for (k, v) in fields {
                o.insert(k.clone(), v.clone());
            }
        }
        Err(e) => {
            o.insert("ok".into(), false.into());
            o.insert("error".into(), e.to_string().into());
        }
    }
    Value::Object(o)
}

/// Where a theodolite stands and what it is set on.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aim {
    station: StationId,
    target: Option<Target>,
}

/// What the controller reports of a fault event (logged and, for `status`, listed).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultEvent {
    /// `injected`, `fired` (applied on the wire) or `cleared`.
    pub event: &'static str,
    /// `theodolite T1` or `node 3`.
    pub device: String,
    /// The fault as the control channel names it (`null` for a clear of everything).
    pub fault: Value,
    /// Details: the trigger, the line it fired on.
    pub detail: Value,
}

/// Carries out control commands on a running simulated bench.
pub struct Controller {
    devices: SimDevices,
    nodes: Vec<u8>,
    truth: SimTruth,
    mirror_m_as: [f64; 2],
    c1_squareness_as: f64,
    aims: BTreeMap<String, Aim>,
    /// What is in view from each station: the targets the procedure sights from it.
    in_view: InView,
    resume_rate: f64,
    endpoints: Value,
}

impl Controller {
    /// A controller for `devices`, started from `cfg`; `endpoints` is what `status` reports.
    pub fn new(cfg: &BenchConfig, devices: SimDevices, endpoints: Value) -> Self {
        let sim = cfg.sim.clone().unwrap_or_default();
        Self {
            nodes: cfg
                .axes
                .iter()
                .into_iter()
                .map(|(_, a)| a.node_id)
                .collect(),
            devices,
            truth: sim.truth,
            mirror_m_as: cfg.fixtures.mirror_m_as,
            c1_squareness_as: cfg.fixtures.c1_squareness_as,
            aims: BTreeMap::new(),
            in_view: InView::of(cfg),
            resume_rate: 1.0,
            endpoints,
        }
    }

    /// The running devices.
    pub fn devices(&self) -> &SimDevices {
        &self.devices
    }

    /// Give the devices back (to stop them).
    pub fn into_devices(self) -> SimDevices {
        self.devices
    }

    fn theodolites(&self) -> impl Iterator<Item = (&String, &SimTheodolite)> {
        self.devices
            .theodolites
            .iter()
            .map(|(name, pty)| (name, &pty.theodolite))
    }

    fn theodolite(&self, name: &str) -> Result<&SimTheodolite, ControlError> {
        self.devices
            .theodolites
            .get(name)
            .map(|pty| &pty.theodolite)
            .ok_or_else(|| ControlError::UnknownTheodolite {
                name: name.to_string(),
                known: self
                    .devices
                    .theodolites
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    fn node(&self, node: u8) -> Result<u8, ControlError> {
        if self.nodes.contains(&node) {
            Ok(node)
        } else {
            Err(ControlError::UnknownNode {
                node,
                known: self
                    .nodes
                    .iter()
                    .map(u8::to_string)
                    .collect::<Vec<_>>()
                    .join(", "),
            })
        }
    }

    /// The simulated drives' control, or why there is none.
    fn drives(&self) -> Result<&shaftcal_sim::canopen::DriveControl, ControlError> {
        self.devices
            .can
            .as_ref()
            .map(|c| &c.control)
            .ok_or(ControlError::NoSimulatedDrives)
    }

    fn shafts_doc(&self) -> Map<String, Value> {
        let q = self.devices.shafts.snapshot();
        obj(json!({
            "ins_azimuth_deg": q.get(ShaftId::InsAzimuth).to_degrees(),
            "star_azimuth_deg": q.get(ShaftId::StarAzimuth).to_degrees(),
            "star_pitch_deg": q.get(ShaftId::StarPitch).to_degrees(),
            "sim_time_s": self.devices.clock.now().as_secs_f64(),
        }))
    }

    fn world(&self) -> std::sync::MutexGuard<'_, World> {
        self.devices
            .world
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// Carry out `command`. Returns the reply's fields and the fault events it caused.
    pub async fn execute(
        &mut self,
        command: &Command,
    ) -> Result<(Map<String, Value>, Vec<FaultEvent>), ControlError> {
        let mut events = Vec::new();
        let fields = match command {
            Command::Status {} => self.status().await,
            Command::Shafts {} => self.shafts_doc(),
            Command::SetShafts {
                ins_azimuth_deg,
                star_azimuth_deg,
                star_pitch_deg,
            } => {
                if self.devices.can.is_some() {
                    return Err(ControlError::DrivesOwnShafts);
                }
                let angles = [
                    (ShaftId::InsAzimuth, "ins_azimuth_deg", *ins_azimuth_deg),
                    (ShaftId::StarAzimuth, "star_azimuth_deg", *star_azimuth_deg),
                    (ShaftId::StarPitch, "star_pitch_deg", *star_pitch_deg),
                ];
                for (_, shaft, v) in angles {
                    if let Some(value) = v.filter(|v| !v.is_finite()) {
                        return Err(ControlError::BadShaftAngle { shaft, value });
                    }
                }
                for (id, _, v) in angles {
                    if let Some(deg) = v {
                        self.devices.shafts.set(id, deg.to_radians());
                    }
                }
                self.shafts_doc()
            }
            Command::Truth {} => self.truth_doc(),
            Command::SetTruth { truth } => {
                self.set_truth(truth)?;
                self.truth_doc()
            }
            Command::Point {
                theodolite,
                station,
                target,
            } => {
                let t = self.theodolite(theodolite)?.clone();
                place(
                    &mut self.world(),
                    &self.in_view,
                    &t,
                    theodolite,
                    *station,
                    *target,
                    false,
                );
                self.aims.insert(
                    theodolite.clone(),
                    Aim {
                        station: *station,
                        target: *target,
                    },
                );
                let (hz, v) = t.with(|d| d.pointing());
                obj(json!({
                    "theodolite": theodolite,
                    "station": station,
                    "target": target,
                    "face": if t.face() == shaftcal_sim::theodolite::Face::I { "I" } else { "II" },
                    "hz_deg": hz.to_degrees(),
                    "v_deg": v.to_degrees(),
                }))
            }
            Command::Inject {
                theodolite,
                node,
                fault,
                after,
                every,
            } => {
                let ev = self
                    .inject(theodolite.as_deref(), *node, fault, *after, *every)
                    .await?;
                let fields =
                    obj(json!({ "device": ev.device, "fault": ev.fault, "trigger": ev.detail }));
                events.push(ev);
                fields
            }
            Command::Clear { theodolite, node } => {
                let mut cleared = Map::new();
                match (theodolite, node) {
                    (Some(_), Some(_)) => return Err(ControlError::WhichDevice),
                    (Some(name), None) => {
                        let n = self.theodolite(name)?.clear_faults();
                        cleared.insert(format!("theodolite {name}"), n.into());
                        events.push(cleared_event(format!("theodolite {name}")));
                    }
                    (None, Some(n)) => {
                        let n = self.node(*n)?;
                        let pending = self
                            .drives()?
                            .pending()
                            .await
                            .iter()
                            .filter(|p| p.node == n)
                            .count();
                        if !self.drives()?.clear(Some(n)).await {
                            return Err(ControlError::DrivesGone);
                        }
                        cleared.insert(format!("node {n}"), pending.into());
                        events.push(cleared_event(format!("node {n}")));
                    }
                    (None, None) => {
                        for (name, t) in self.theodolites() {
                            cleared.insert(format!("theodolite {name}"), t.clear_faults().into());
                        }
                        if let Ok(drives) = self.drives() {
                            let pending = drives.pending().await;
                            for n in &self.nodes {
                                let k = pending.iter().filter(|p| p.node == *n).count();
                                cleared.insert(format!("node {n}"), k.into());
                            }
                            if !drives.clear(None).await {
                                return Err(ControlError::DrivesGone);
                            }
                        }
                        events.push(cleared_event("all".into()));
                    }
                }
                obj(json!({ "scheduled_faults_removed": cleared }))
            }
            Command::Time { rate } => {
                self.devices.clock.set_rate(*rate)?;
                if *rate > 0.0 {
                    self.resume_rate = *rate;
                }
                self.time_doc()
            }
            Command::Pause {} => {
                let r = self.devices.clock.rate();
                if r > 0.0 {
                    self.resume_rate = r;
                }
                self.devices.clock.set_rate(0.0)?;
                self.time_doc()
            }
            Command::Resume {} => {
                self.devices.clock.set_rate(self.resume_rate)?;
                self.time_doc()
            }
        };
        Ok((fields, events))
    }

    fn time_doc(&self) -> Map<String, Value> {
        let c = &self.devices.clock;
        obj(json!({
            "sim_time_s": c.now().as_secs_f64(),
            "rate": c.rate(),
            "paused": c.paused(),
        }))
    }

    async fn status(&self) -> Map<String, Value> {
        let mut t = Map::new();
        for (name, th) in self.theodolites() {
            let faults = th.with(|d| serde_json::to_value(&d.config().faults).unwrap_or_default());
            let lines = th.with(|d| d.lines());
            t.insert(
                name.clone(),
                json!({ "requests": lines, "scheduled_faults": faults }),
            );
        }
        let mut drives = Map::new();
        let control = self.drives().ok();
        let pending = match control {
            Some(c) => c.pending().await,
            None => Vec::new(),
        };
        for n in control.map_or(&[][..], |_| &self.nodes[..]) {
            let list: Vec<Value> = pending
                .iter()
                .filter(|p| p.node == *n)
                .map(|p| {
                    json!({
                        "fault": DriveFault::from_sim(p.fault),
                        "frames_left": p.frames_left,
                    })
                })
                .collect();
            let st = match control {
                Some(c) => c.status(*n).await,
                None => None,
            };
            drives.insert(
                n.to_string(),
                json!({
                    "scheduled_faults": list,
                    "position_counts": st.as_ref().map(|s| s.position),
                }),
            );
        }
        let mut m = self.time_doc();
        m.insert("endpoints".into(), self.endpoints.clone());
        m.insert("theodolites".into(), Value::Object(t));
        m.insert("drives".into(), Value::Object(drives));
        m
    }

    fn truth_doc(&self) -> Map<String, Value> {
        let mut truth = serde_json::to_value(&self.truth)
            .ok()
            .and_then(|v| v.as_object().cloned())
            .unwrap_or_default();
        truth.insert("mirror_m_as".into(), json!(self.mirror_m_as));
        truth.insert("c1_squareness_as".into(), json!(self.c1_squareness_as));
        let aims: Map<String, Value> = self
            .devices
            .theodolites
            .keys()
            .map(|name| {
                let a = self.aims.get(name);
                (
                    name.clone(),
                    json!({
                        "station": a.map(|a| a.station),
                        "target": a.and_then(|a| a.target),
                    }),
                )
            })
            .collect();
        obj(json!({ "truth": truth, "theodolites": aims }))
    }

    fn set_truth(&mut self, changes: &Map<String, Value>) -> Result<(), ControlError> {
        let mut merged = serde_json::to_value(&self.truth)
            .ok()
            .and_then(|v| v.as_object().cloned())
            .unwrap_or_default();
        let mut mirror = self.mirror_m_as;
        let mut square = self.c1_squareness_as;
        for (k, v) in changes {
            match k.as_str() {
                "mirror_m_as" => {
                    mirror = serde_json::from_value(v.clone())
                        .map_err(|e| ControlError::BadTruth(format!("mirror_m_as: {e}")))?;
                }
                "c1_squareness_as" => {
                    square = serde_json::from_value(v.clone())
                        .map_err(|e| ControlError::BadTruth(format!("c1_squareness_as: {e}")))?;
                }
                _ if merged.contains_key(k) => {
                    merged.insert(k.clone(), v.clone());
                }
                _ => {
                    let mut known: Vec<&str> = merged.keys().map(String::as_str).collect();
                    known.extend(["mirror_m_as", "c1_squareness_as"]);
                    return Err(ControlError::BadTruth(format!(
                        "no field {k:?}; the fields are {}",
                        known.join(", ")
                    )));
                }
            }
        }
        let truth: SimTruth = serde_json::from_value(Value::Object(merged))
            .map_err(|e| ControlError::BadTruth(e.to_string()))?;
        if !mirror.iter().chain(&[square]).all(|x| x.is_finite()) {
            return Err(ControlError::BadTruth("values must be finite".into()));
        }
        self.truth = truth;
        self.mirror_m_as = mirror;
        self.c1_squareness_as = square;
        let mut w = self.world();
        w.set_truth(&self.truth, mirror, square);
        for (name, aim) in &self.aims {
            if let Ok(t) = self.theodolite(name) {
                let view: Vec<_> = aim
                    .target
                    .into_iter()
                    .chain(self.in_view.others(aim.station, aim.target))
                    .map(|tg| w.sighting(aim.station, tg))
                    .collect();
                t.with(|d| d.set_view_keep_pointing(view));
            }
        }
        Ok(())
    }

    async fn inject(
        &self,
        theodolite: Option<&str>,
        node: Option<u8>,
        fault: &Value,
        after: u64,
        every: bool,
    ) -> Result<FaultEvent, ControlError> {
        match parse_fault(theodolite, node, fault, every)? {
            ParsedFault::Theodolite(name, f) => {
                let t = self.theodolite(name)?;
                let n = t.with(|d| d.lines()) + after + 1;
                let trigger = if every {
                    Trigger::From { n }
                } else {
                    Trigger::Request { n }
                };
                t.inject(ScheduledFault {
                    trigger,
                    fault: f.clone(),
                });
                Ok(FaultEvent {
                    event: "injected",
                    device: format!("theodolite {name}"),
                    fault: serde_json::to_value(&f).unwrap_or_default(),
                    detail: json!({ "on_request_line": n, "every": every }),
                })
            }
            ParsedFault::Drive(n, f) => {
                let n = self.node(n)?;
                if !self.drives()?.inject_after(n, after, f.to_sim()).await {
                    return Err(ControlError::DrivesGone);
                }
                Ok(FaultEvent {
                    event: "injected",
                    device: format!("node {n}"),
                    fault: serde_json::to_value(f).unwrap_or_default(),
                    detail: json!({ "after_frames": after }),
                })
            }
        }
    }
}

/// An `inject`'s fault, checked, for the device it names.
enum ParsedFault<'a> {
    Theodolite(&'a str, TheodoliteFault),
    Drive(u8, DriveFault),
}

/// Check an `inject`'s device and fault without the running bench: one device named, a fault
/// kind of that device with sensible fields, `every` only for theodolites.
fn parse_fault<'a>(
    theodolite: Option<&'a str>,
    node: Option<u8>,
    fault: &Value,
    every: bool,
) -> Result<ParsedFault<'a>, ControlError> {
    let bad = |device: String, why: String| ControlError::BadFault { device, why };
    match (theodolite, node) {
        (Some(name), None) => {
            let device = format!("theodolite {name}");
            let f: TheodoliteFault = serde_json::from_value(fault.clone()).map_err(|e| {
                bad(
                    device.clone(),
                    format!(
                        "{e} (kinds: no_reply, garbage, split, concatenate, late, wrong_tr_id, corrupt_crc, return_code, com_code, incomplete, disconnect)"
                    ),
                )
            })?;
            check_theodolite_fault(&f).map_err(|why| bad(device, why))?;
            Ok(ParsedFault::Theodolite(name, f))
        }
        (None, Some(n)) => {
            let device = format!("node {n}");
            if every {
                return Err(bad(
                    device,
                    "\"every\" is for theodolites; a drive's lasting faults (heartbeat_loss, silent, following_error) last until clear".into(),
                ));
            }
            let f: DriveFault = serde_json::from_value(fault.clone()).map_err(|e| {
                bad(
                    device,
                    format!(
                        "{e} (kinds: drive_fault, following_error, heartbeat_loss, silent, sdo_abort, drop_sdo_responses)"
                    ),
                )
            })?;
            Ok(ParsedFault::Drive(n, f))
        }
        _ => Err(ControlError::WhichDevice),
    }
}

/// What can be checked of a command without the running bench (a scenario's steps are checked
/// so before anything starts): an `inject`'s device and fault, a `time` rate, a `clear` naming
/// one device at most.
pub fn check(command: &Command) -> Result<(), ControlError> {
    match command {
        Command::Inject {
            theodolite,
            node,
            fault,
            every,
            ..
        } => parse_fault(theodolite.as_deref(), *node, fault, *every).map(drop),
        Command::Time { rate } => Ok(shaftcal_sim::clock::check_rate(*rate)?),
        Command::Clear {
            theodolite: Some(_),
            node: Some(_),
        } => Err(ControlError::WhichDevice),
        _ => Ok(()),
    }
}

fn cleared_event(device: String) -> FaultEvent {
    FaultEvent {
        event: "cleared",
        device,
        fault: Value::Null,
        detail: Value::Null,
    }
}

/// Limits that keep an injected theodolite fault meaningful (and the simulator responsive).
fn check_theodolite_fault(f: &TheodoliteFault) -> Result<(), String> {
    const HOUR: f64 = 3600.0;
    match f {
        TheodoliteFault::Garbage { len, .. } if *len == 0 || *len > 4096 => {
            Err(format!("garbage len {len}: use 1 to 4096 bytes"))
        }
        TheodoliteFault::Late { delay } if delay.as_secs_f64() > HOUR => {
            Err("late delay: at most 3600 s".into())
        }
        TheodoliteFault::Split { gap, .. } if gap.as_secs_f64() > HOUR => {
            Err("split gap: at most 3600 s".into())
        }
        _ => Ok(()),
    }
}

fn obj(v: Value) -> Map<String, Value> {
    match v {
        Value::Object(m) => m,
        _ => Map::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_commands_and_refuses_bad_ones_with_the_id() {
        let r = parse(
            r#"{"id":7,"cmd":"inject","node":3,"fault":{"kind":"following_error"},"after":40}"#,
        )
        .unwrap()
        .unwrap();
        assert_eq!(r.id, json!(7));
        assert!(matches!(
            r.command,
            Command::Inject {
                node: Some(3),
                after: 40,
                ..
            }
        ));
        assert!(parse("   ").is_none());
        for (line, why) in [
            ("not json", "not a JSON object"),
            ("[1,2]", "not a JSON object"),
            (r#"{"id":"a","cmd":"explode"}"#, "unknown variant `explode`"),
            (r#"{"id":"a","cmd":"time"}"#, "missing field `rate`"),
            (
                r#"{"id":"a","cmd":"status","extra":1}"#,
                "unknown field `extra`",
            ),
            (r#"{"id":"a"}"#, "missing field `cmd`"),
        ] {
            let (id, e) = parse(line).unwrap().unwrap_err();
            assert!(e.to_string().contains(why), "{line}: {e}");
            if line.contains("\"a\"") {
                assert_eq!(id, json!("a"), "the id is echoed even for a refusal");
            }
        }
    }

    proptest::proptest! {
        /// Any line, however damaged, gets a request or a refusal, never a panic; a refusal
        /// of a line that is an object keeps its id.
        #[test]
        fn any_line_is_parsed_or_refused(line in ".{0,200}") {
            let _ = parse(&line);
        }

        #[test]
        fn damaged_commands_are_refused_with_their_id(
            cut in 0usize..80,
            junk in "[ -~]{0,12}",
        ) {
            let good = r#"{"id":42,"cmd":"inject","node":3,"fault":{"kind":"sdo_abort","code":1},"after":2}"#;
            let line = format!("{}{junk}", &good[..cut.min(good.len())]);
            // A refused object echoes the id it carries ("{}" and `{"id":4}` are such cuts),
            // null when it has none.
            if let Some(Err((id, _))) = parse(&line)
                && let Ok(Value::Object(o)) = serde_json::from_str::<Value>(&line)
            {
                proptest::prop_assert_eq!(id, o.get("id").cloned().unwrap_or(Value::Null));
            }
        }
    }

    #[test]
    fn drive_fault_names_round_trip() {
        for f in [
            DriveFault::DriveFault { code: 0x5080 },
            DriveFault::FollowingError,
            DriveFault::HeartbeatLoss,
            DriveFault::Silent,
            DriveFault::SdoAbort { code: 0x0606_0000 },
            DriveFault::DropSdoResponses { count: 2 },
        ] {
            assert_eq!(DriveFault::from_sim(f.to_sim()), Some(f));
            let v = serde_json::to_value(f).unwrap();
            assert_eq!(serde_json::from_value::<DriveFault>(v).unwrap(), f);
        }
        let v: DriveFault = serde_json::from_value(json!({"kind":"drive_fault"})).unwrap();
        assert_eq!(v, DriveFault::DriveFault { code: 0x1000 });
    }

    #[test]
    fn a_reply_echoes_the_id_and_says_what_went_wrong() {
        let r = reply(&json!(3), &Err(ControlError::WhichDevice));
        assert_eq!(r["id"], 3);
        assert_eq!(r["ok"], false);
        assert!(r["error"].as_str().unwrap().contains("either"));
        let r = reply(&json!("x"), &Ok(obj(json!({"rate": 1.0}))));
        assert_eq!(r, json!({"id":"x","ok":true,"rate":1.0}));
    }
}
