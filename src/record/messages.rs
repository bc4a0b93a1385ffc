//! Typed payloads of the recorder's channels.
//!
//! Every channel carries JSON messages described by a JSON Schema (`jsonschema` encoding),
//! generated from the type with `schemars` ([`schema_of`]) and put in the form the Foxglove
//! viewers parse ([`viewer_compatible`]), so that Foxglove can decode, autocomplete and plot
//! them. An optional field is left out of the message when absent (never `null`). The structs here are plain data: the
//! drivers and the procedure convert their own records into them, and nothing here depends on a
//! driver module.
//!
//! The recorder adds the time stamp itself (see [`StampField`]): measurement messages get a
//! top-level `header.stamp {sec, nsec}` (so Foxglove's Plot can use "header stamp"), and
//! [`LogLine`] gets the `timestamp` field of `foxglove.Log`. The stamp is the publish time of
//! the message: the device's own time where it has one, the log time otherwise.
//!
//! Angles are named with their unit (`hz_deg`, `accuracy_arcsec`). JSON cannot carry NaN or
//! infinity (serde_json would write `null`), so a non-finite float makes [`log`] fail with
//! [`RecordError::Encode`](super::RecordError::Encode) instead of writing a value that reads back
//! as something else.
//!
//! [`log`]: super::Channel::log

use std::borrow::Cow;

use schemars::generate::SchemaSettings;
use schemars::{JsonSchema, SchemaGenerator, json_schema};
use serde::{Deserialize, Serialize, Serializer};
use serde_json::{Map, Value, json};

/// A channel payload: a serde type with a schema name and a default topic. Its JSON Schema is
/// generated from the type ([`schema_of`]).
pub trait Payload: Serialize + JsonSchema {
    /// The schema name, e.g. `shaftcal.AngleMeasurement`. Foxglove's well-known schemas must
    /// use their exact names (`foxglove.Log`).
    const SCHEMA_NAME: &'static str;
    /// The topic the recorder uses unless told otherwise.
    const TOPIC: &'static str;
    /// Where the recorder writes the message's time stamp.
    const STAMP: StampField = StampField::Header;
}

/// Where the recorder puts a message's time stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StampField {
    /// A top-level `header: {stamp: {sec, nsec}}` object (Foxglove's "header stamp").
    Header,
    /// A top-level `timestamp: {sec, nsec}` field, as in `foxglove.Log`.
    Timestamp,
}

/// A time in Foxglove's `time` form: seconds and nanoseconds.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema,
)]
#[schemars(title = "time")]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, 0..=999 999 999.
    #[schemars(range(max = 999_999_999))]
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds (since the Unix epoch for log times). Saturates after 2106.
    pub fn from_nanos(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32;
        Self {
            sec,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }

    /// Back to nanoseconds.
    pub fn as_nanos(self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }
}

/// The outcome of a step, a measurement or a run (OpenHTF's and TestStand's set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Outcome {
    /// Within limits.
    Pass,
    /// Outside limits.
    Fail,
    /// Could not be decided: equipment, software or recording failure.
    Error,
    /// Stopped by the operator.
    Aborted,
    /// Ran out of time.
    Timeout,
    /// Deliberately not run.
    Skip,
    /// Never reached.
    NotRun,
    /// Measured within the guard band of its limit: neither accepted nor rejected.
    Indeterminate,
}

/// How a run (or a sweep) ended: a stable word for scripts, dashboards and tests, recorded in
/// `report.json` (`stop_kind`), the MCAP `result` record (`kind`), JUnit (the `type` of the run's
/// `<error>`) and the results database. New kinds may be added; existing ones keep their word.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum StopKind {
    /// Every step ran (the verdict says whether the unit passed).
    Completed,
    /// The operator stopped the run (Ctrl-C, SIGTERM, SIGHUP or an answer at a prompt).
    Aborted,
    /// A theodolite did not answer in time.
    TheodoliteTimeout,
    /// The link to a theodolite failed: closed, an I/O error, corrupt or undecodable replies, a
    /// communication error code.
    TheodoliteLink,
    /// A theodolite answered with an error code, or could not change face.
    TheodoliteError,
    /// A drive went to Fault (an EMCY), or reported a following error.
    DriveFault,
    /// A drive's heartbeat stopped, or never came.
    HeartbeatLost,
    /// The CAN link (adapter or interface) closed or failed.
    CanLinkClosed,
    /// A drive did not answer an SDO request in time.
    SdoTimeout,
    /// An SDO transfer was aborted (by the drive or, on a protocol error, by us).
    SdoAbort,
    /// A move was refused before it was sent (a limit, a drive not enabled) or clamped by the drive.
    MotionRefused,
    /// A drive did not reach its target, settle or change state in time.
    DriveTimeout,
    /// A device could not be opened or is not the device configured.
    ConnectFailed,
    /// The run log could not be written.
    LogFailed,
    /// The teardown (quick stop, park, disable) did not complete on every drive.
    TeardownFailed,
    /// A step panicked: a bug, reported with its message.
    InternalError,
    /// The run's log has no end: the process was killed or lost power (a recovered log).
    Interrupted,
    /// An error recorded by an older version, which did not classify it.
    Unclassified,
}

impl StopKind {
    /// The word recorded (the serde name).
    pub fn as_str(self) -> &'static str {
        match self {
            StopKind::Completed => "completed",
            StopKind::Aborted => "aborted",
            StopKind::TheodoliteTimeout => "theodolite_timeout",
            StopKind::TheodoliteLink => "theodolite_link",
            StopKind::TheodoliteError => "theodolite_error",
            StopKind::DriveFault => "drive_fault",
            StopKind::HeartbeatLost => "heartbeat_lost",
            StopKind::CanLinkClosed => "can_link_closed",
            StopKind::SdoTimeout => "sdo_timeout",
            StopKind::SdoAbort => "sdo_abort",
            StopKind::MotionRefused => "motion_refused",
            StopKind::DriveTimeout => "drive_timeout",
            StopKind::ConnectFailed => "connect_failed",
            StopKind::LogFailed => "log_failed",
            StopKind::TeardownFailed => "teardown_failed",
            StopKind::InternalError => "internal_error",
            StopKind::Interrupted => "interrupted",
            StopKind::Unclassified => "unclassified",
        }
    }

    /// Every kind, in declaration order.
    pub const ALL: [StopKind; 18] = [
        StopKind::Completed,
        StopKind::Aborted,
        StopKind::TheodoliteTimeout,
        StopKind::TheodoliteLink,
        StopKind::TheodoliteError,
        StopKind::DriveFault,
        StopKind::HeartbeatLost,
        StopKind::CanLinkClosed,
        StopKind::SdoTimeout,
        StopKind::SdoAbort,
        StopKind::MotionRefused,
        StopKind::DriveTimeout,
        StopKind::ConnectFailed,
        StopKind::LogFailed,
        StopKind::TeardownFailed,
        StopKind::InternalError,
        StopKind::Interrupted,
        StopKind::Unclassified,
    ];
}

impl std::str::FromStr for StopKind {
    type Err = UnknownStopKind;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        StopKind::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| UnknownStopKind(s.to_string()))
    }
}

/// A stop kind this version does not know (from a newer version's record).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not a stop kind this version knows")]
pub struct UnknownStopKind(pub String);

impl std::fmt::Display for StopKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

// ---------------------------------------------------------------------------------------------
// Theodolite

/// How one theodolite request/reply attempt ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ExchangeOutcome {
    /// Return code 0.
    Ok,
    /// A warning return code with valid data.
    Warning,
    /// A hard error code from the instrument.
    InstrumentError,
    /// A communication error code.
    ComError,
    /// No matching reply in time.
    Timeout,
    /// A corrupt reply line.
    Framing,
    /// A reply whose parameters did not fit the request.
    Decode,
    /// A reply without the required checksum.
    MissingCrc,
    /// The link closed.
    Closed,
    /// An I/O error on the link.
    Io,
}

/// One request/reply attempt with the theodolite, as sent and received on the serial line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct TheodoliteExchange {
    /// The instrument (model and serial number as identified at connect).
    pub instrument: String,
    /// The RPC number of the request.
    pub rpc: u16,
    /// The attempt number, 1-based.
    pub attempt: u32,
    /// The request line exactly as sent, without the terminator.
    pub request: String,
    /// The reply line taken as the answer (or the corrupt line that ended the attempt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reply: Option<String>,
    /// Other lines received while waiting (late replies, noise).
    pub discarded: Vec<String>,
    /// Send time on the driver's clock, ms.
    #[serde(serialize_with = "finite")]
    pub sent_ms: f64,
    /// Receive time of `reply` on the driver's clock, ms.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub received_ms: Option<f64>,
    /// How the attempt ended.
    pub outcome: ExchangeOutcome,
    /// The instrument's return code, where it sent one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub return_code: Option<u16>,
    /// A description of a framing, decode or I/O error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

impl Payload for TheodoliteExchange {
    const SCHEMA_NAME: &'static str = "shaftcal.TheodoliteExchange";
    const TOPIC: &'static str = "/theodolite/exchange";
}

/// Telescope face: the driver's (one name for the concept; its schema is the log's).
pub use crate::geocom::Face;

/// An angle measurement of the theodolite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AngleMeasurement {
    /// The instrument (model and serial number).
    pub instrument: String,
    /// Horizontal circle reading, degrees.
    #[serde(serialize_with = "finite")]
    pub hz_deg: f64,
    /// Zenith angle, degrees.
    #[serde(serialize_with = "finite")]
    pub v_deg: f64,
    /// The face the reading was taken in.
    pub face: Face,
    /// The instrument's angle accuracy, arcseconds.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub accuracy_arcsec: Option<f64>,
    /// Compensator cross inclination, arcseconds.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub cross_incline_arcsec: Option<f64>,
    /// Compensator length inclination, arcseconds.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub length_incline_arcsec: Option<f64>,
}

impl Payload for AngleMeasurement {
    const SCHEMA_NAME: &'static str = "shaftcal.AngleMeasurement";
    const TOPIC: &'static str = "/theodolite/angle";
}

// ---------------------------------------------------------------------------------------------
// CAN

/// Direction of a CAN frame, seen from this host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Received.
    Rx,
    /// Sent.
    Tx,
}

/// A classic CAN frame as seen on the bus.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct CanFrame {
    /// The interface, e.g. `can0` or the SLCAN device.
    pub interface: String,
    /// Received or sent.
    pub direction: Direction,
    /// The identifier (11 or 29 bits).
    pub id: u32,
    /// A 29-bit identifier.
    pub extended: bool,
    /// A remote frame.
    pub rtr: bool,
    /// The data length code.
    pub dlc: u8,
    /// The data bytes as lowercase hex, no separators.
    pub data_hex: String,
}

impl CanFrame {
    /// A data frame with `data` rendered as hex.
    pub fn data(
        interface: impl Into<String>,
        direction: Direction,
        id: u32,
        extended: bool,
        data: &[u8],
    ) -> Self {
        Self {
            interface: interface.into(),
            direction,
            id,
            extended,
            rtr: false,
            dlc: data.len().min(usize::from(u8::MAX)) as u8,
            data_hex: hex(data),
        }
    }
}

/// Lowercase hex of `bytes`, no separators.
pub fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    let mut out = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        // Writing to a String cannot fail.
        let _ = write!(out, "{b:02x}");
    }
    out
}

impl Payload for CanFrame {
    const SCHEMA_NAME: &'static str = "shaftcal.CanFrame";
    const TOPIC: &'static str = "/can/frames";
}

// ---------------------------------------------------------------------------------------------
// Axes

/// A command sent to one gimbal axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AxisCommand {
    /// The shaft, as configurations name it: `ins_azimuth`, `star_azimuth` or `star_pitch`.
    pub axis: String,
    /// What was commanded, e.g. `move_absolute`, `halt`, `enable`, `home`.
    pub command: String,
    /// The target position, degrees.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub target_deg: Option<f64>,
    /// The profile velocity, degrees per second.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub velocity_deg_s: Option<f64>,
    /// The CiA 402 controlword sent, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controlword: Option<u16>,
}

impl AxisCommand {
    /// The per-axis topic, `/axis/<axis>/command`.
    pub fn topic(axis: &str) -> String {
        format!("/axis/{axis}/command")
    }
}

impl Payload for AxisCommand {
    const SCHEMA_NAME: &'static str = "shaftcal.AxisCommand";
    const TOPIC: &'static str = "/axis/command";
}

/// The status of one gimbal axis, with its decoded CiA 402 statusword.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AxisStatus {
    /// The shaft, as configurations name it: `ins_azimuth`, `star_azimuth` or `star_pitch`.
    pub axis: String,
    /// The actual position, degrees.
    #[serde(serialize_with = "finite")]
    pub actual_deg: f64,
    /// The target position in force, degrees.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub target_deg: Option<f64>,
    /// The actual velocity, degrees per second.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub velocity_deg_s: Option<f64>,
    /// The raw statusword (object 0x6041).
    pub statusword: u16,
    /// The decoded CiA 402 state, e.g. `operation_enabled`, `fault`.
    pub state: String,
    /// Statusword bit 10.
    pub target_reached: bool,
    /// Statusword bit 3.
    pub fault: bool,
    /// Statusword bit 7.
    pub warning: bool,
    /// Statusword bit 11.
    pub internal_limit: bool,
}

impl AxisStatus {
    /// The per-axis topic, `/axis/<axis>/status`.
    pub fn topic(axis: &str) -> String {
        format!("/axis/{axis}/status")
    }
}

impl Payload for AxisStatus {
    const SCHEMA_NAME: &'static str = "shaftcal.AxisStatus";
    const TOPIC: &'static str = "/axis/status";
}

// ---------------------------------------------------------------------------------------------
// Procedure

/// What happened in the procedure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A step started.
    StepStart,
    /// A step ended (`outcome` says how).
    StepEnd,
    /// The operator was asked something (`text`).
    Prompt,
    /// The operator answered (`text`: done, repeat or skip).
    Answer,
    /// The operator asked to repeat the step: what its `attempt` measured is set aside (its
    /// measurements stay in the log and are left out of the evaluation); the next attempt
    /// follows.
    StepRepeated,
    /// The operator skipped the step: what its `attempt` measured is set aside, and what the
    /// step measures is not measured.
    StepSkipped,
    /// The run was aborted.
    Abort,
}

/// A procedure event: step start and end, operator prompts and answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ProcedureEvent {
    /// What happened.
    pub kind: EventKind,
    /// The step's name.
    pub step: String,
    /// The step's position in the procedure, 0-based.
    pub step_index: u32,
    /// The attempt, 1-based.
    pub attempt: u32,
    /// The prompt or answer text, or a reason.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub text: Option<String>,
    /// For `step_end`, how the step ended.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outcome: Option<Outcome>,
}

impl Payload for ProcedureEvent {
    const SCHEMA_NAME: &'static str = "shaftcal.ProcedureEvent";
    const TOPIC: &'static str = "/procedure/event";
}

/// One estimated parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Parameter {
    /// The parameter's name, e.g. `tilt_x`.
    pub name: String,
    /// Its unit, e.g. `arcsec`.
    pub unit: String,
    /// The estimate.
    #[serde(serialize_with = "finite")]
    pub value: f64,
    /// Its standard deviation (square root of the covariance diagonal).
    #[serde(serialize_with = "finite")]
    pub sigma: f64,
}

/// An estimate: parameters, covariance and residuals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Estimate {
    /// The estimator, e.g. `shaft_tilt_lsq`.
    pub estimator: String,
    /// The step that produced it.
    pub step: String,
    /// The parameters, in covariance order.
    pub parameters: Vec<Parameter>,
    /// The covariance, row-major, `parameters.len()`² entries, in the parameters' units.
    #[serde(serialize_with = "finite_vec")]
    pub covariance: Vec<f64>,
    /// The residuals of the fit, arcseconds.
    #[serde(serialize_with = "finite_vec")]
    pub residuals_arcsec: Vec<f64>,
    /// The root-mean-square residual, arcseconds.
    #[serde(serialize_with = "finite")]
    pub rms_residual_arcsec: f64,
    /// The number of observations used.
    pub observations: u32,
    /// Degrees of freedom of the covariance; absent: infinite (a configured, known σ).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub degrees_of_freedom: Option<f64>,
    /// Where the covariance comes from (absent in logs written before it was recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub uncertainty_source: Option<UncertaintySource>,
}

/// Where an estimate's uncertainty comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum UncertaintySource {
    /// The scatter of this run's readings (sets or fit residuals).
    Data,
    /// The configured reading noise of the theodolites, taken as known.
    ConfiguredReadingNoise,
    /// The configured reading noise as a prior, pooled with the data.
    Combined,
}

impl Payload for Estimate {
    const SCHEMA_NAME: &'static str = "shaftcal.Estimate";
    const TOPIC: &'static str = "/estimate";
}

/// The result of a step: one measurement against its limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StepResult {
    /// The step's name.
    pub step: String,
    /// The step's position in the procedure, 0-based.
    pub step_index: u32,
    /// The attempt, 1-based.
    pub attempt: u32,
    /// The measurement's name.
    pub measurement: String,
    /// The measured value (absent if it could not be measured).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub value: Option<f64>,
    /// The unit of `value` and the limits.
    pub unit: String,
    /// The lower limit, inclusive.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub low: Option<f64>,
    /// The upper limit, inclusive.
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        serialize_with = "finite_opt"
    )]
    pub high: Option<f64>,
    /// The verdict.
    pub outcome: Outcome,
}

impl Payload for StepResult {
    const SCHEMA_NAME: &'static str = "shaftcal.StepResult";
    const TOPIC: &'static str = "/procedure/result";
}

// ---------------------------------------------------------------------------------------------
// Log

/// `foxglove.Log` levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum LogLevel {
    /// 0.
    Unknown,
    /// 1.
    Debug,
    /// 2.
    Info,
    /// 3.
    Warning,
    /// 4.
    Error,
    /// 5.
    Fatal,
}

impl LogLevel {
    /// The numeric value in `foxglove.Log`.
    pub fn code(self) -> u8 {
        match self {
            Self::Unknown => 0,
            Self::Debug => 1,
            Self::Info => 2,
            Self::Warning => 3,
            Self::Error => 4,
            Self::Fatal => 5,
        }
    }

    /// The level of a numeric value; `None` outside 0..=5.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0 => Self::Unknown,
            1 => Self::Debug,
            2 => Self::Info,
            3 => Self::Warning,
            4 => Self::Error,
            5 => Self::Fatal,
            _ => return None,
        })
    }
}

impl Serialize for LogLevel {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(self.code())
    }
}

impl JsonSchema for LogLevel {
    fn schema_name() -> Cow<'static, str> {
        "foxglove.LogLevel".into()
    }

    fn inline_schema() -> bool {
        true
    }

    /// As `foxglove.LogLevel`: integer constants with their names as titles.
    fn json_schema(_: &mut SchemaGenerator) -> schemars::Schema {
        json_schema!({
            "title": "foxglove.LogLevel",
            "description": "Log level",
            "oneOf": [
                {"title": "UNKNOWN", "const": 0, "description": "Unknown log level"},
                {"title": "DEBUG", "const": 1, "description": "Debug log level"},
                {"title": "INFO", "const": 2, "description": "Info log level"},
                {"title": "WARNING", "const": 3, "description": "Warning log level"},
                {"title": "ERROR", "const": 4, "description": "Error log level"},
                {"title": "FATAL", "const": 5, "description": "Fatal log level"}
            ]
        })
    }
}

impl<'de> Deserialize<'de> for LogLevel {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let code = u8::deserialize(d)?;
        Self::from_code(code)
            .ok_or_else(|| serde::de::Error::custom(format!("log level {code} is not in 0..=5")))
    }
}

/// A log line in Foxglove's well-known `foxglove.Log` form (its `timestamp` is added by the
/// recorder).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct LogLine {
    /// Severity.
    pub level: LogLevel,
    /// The text.
    pub message: String,
    /// The emitting component, e.g. the tracing target.
    pub name: String,
    /// The source file.
    pub file: String,
    /// The source line.
    pub line: u32,
}

impl LogLine {
    /// A log line without source location.
    pub fn new(level: LogLevel, name: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            level,
            message: message.into(),
            name: name.into(),
            file: String::new(),
            line: 0,
        }
    }
}

impl Payload for LogLine {
    const SCHEMA_NAME: &'static str = "foxglove.Log";
    const TOPIC: &'static str = "/log";
    const STAMP: StampField = StampField::Timestamp;
}

// ---------------------------------------------------------------------------------------------
// The gimbal in 3D

/// A vector, metres (`foxglove.Vector3`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "foxglove.Vector3")]
pub struct Vector3 {
    /// x component.
    #[serde(serialize_with = "finite")]
    pub x: f64,
    /// y component.
    #[serde(serialize_with = "finite")]
    pub y: f64,
    /// z component.
    #[serde(serialize_with = "finite")]
    pub z: f64,
}

/// A rotation quaternion (`foxglove.Quaternion`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "foxglove.Quaternion")]
pub struct Quaternion {
    /// x value.
    #[serde(serialize_with = "finite")]
    pub x: f64,
    /// y value.
    #[serde(serialize_with = "finite")]
    pub y: f64,
    /// z value.
    #[serde(serialize_with = "finite")]
    pub z: f64,
    /// w value.
    #[serde(serialize_with = "finite")]
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `deg` about the unit axis `(x, y, z)`.
    pub fn about(axis: [f64; 3], deg: f64) -> Self {
        let (s, c) = (deg.to_radians() / 2.0).sin_cos();
        Self {
            x: axis[0] * s,
            y: axis[1] * s,
            z: axis[2] * s,
            w: c,
        }
    }
}

/// The pose of a child frame in its parent frame, Foxglove's well-known `foxglove.FrameTransform`
/// (its `timestamp` is added by the recorder), so that the 3D panel draws the gimbal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransform {
    /// Name of the parent frame.
    pub parent_frame_id: String,
    /// Name of the child frame.
    pub child_frame_id: String,
    /// The child frame's origin in the parent frame, metres.
    pub translation: Vector3,
    /// The child frame's orientation in the parent frame.
    pub rotation: Quaternion,
}

impl Payload for FrameTransform {
    const SCHEMA_NAME: &'static str = "foxglove.FrameTransform";
    const TOPIC: &'static str = "/gimbal/tf";
    const STAMP: StampField = StampField::Timestamp;
}

/// Where each shaft's frame sits on the bench (metres) and the axis it turns about, in its
/// parent frame: the INS azimuth shaft and the star azimuth shaft on the common `base`, the
/// pitch shaft on the star azimuth stage.
const SHAFT_FRAMES: [(&str, &str, [f64; 3], [f64; 3]); 3] = [
    ("ins_azimuth", "base", [0.25, 0.0, 0.10], [0.0, 0.0, 1.0]),
    ("star_azimuth", "base", [-0.25, 0.0, 0.10], [0.0, 0.0, 1.0]),
    (
        "star_pitch",
        "star_azimuth",
        [0.0, 0.0, 0.15],
        [0.0, 1.0, 0.0],
    ),
];

impl FrameTransform {
    /// The frame of shaft `axis` (`ins_azimuth`, `star_azimuth`, `star_pitch`) turned to `deg`:
    /// the true (actual) pose as `<axis>`, or the commanded one as `<axis>_commanded` in the
    /// commanded chain. `None` for an unknown axis.
    pub fn shaft(axis: &str, deg: f64, commanded: bool) -> Option<Self> {
        let (name, parent, at, about) = SHAFT_FRAMES.iter().find(|f| f.0 == axis)?;
        let frame = |n: &str| {
            if commanded && n != "base" {
                format!("{n}_commanded")
            } else {
                n.to_owned()
            }
        };
        Some(Self {
            parent_frame_id: frame(parent),
            child_frame_id: frame(name),
            translation: Vector3 {
                x: at[0],
                y: at[1],
                z: at[2],
            },
            rotation: Quaternion::about(*about, deg),
        })
    }
}

// ---------------------------------------------------------------------------------------------
// Schemas

/// The JSON Schema of `T` as written: generated from the type (serialized form, every subschema
/// inlined), plus the stamp field the recorder adds, in the form the Foxglove viewers parse
/// ([`viewer_compatible`]).
pub fn schema_of<T: Payload>() -> Value {
    let mut generator = SchemaSettings::draft2020_12()
        .for_serialize()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let time = generator.subschema_for::<Time>().to_value();
    let mut schema = generator.into_root_schema_for::<T>().to_value();
    schema["title"] = json!(T::SCHEMA_NAME);
    let (key, field) = match T::STAMP {
        StampField::Header => (
            "header",
            json!({"type": "object", "properties": {"stamp": time}, "required": ["stamp"]}),
        ),
        StampField::Timestamp => ("timestamp", time),
    };
    if let Some(props) = schema["properties"].as_object_mut() {
        props.insert(key.to_owned(), field);
    }
    match schema["required"].as_array_mut() {
        Some(required) => required.insert(0, json!(key)),
        None => schema["required"] = json!([key]),
    }
    viewer_compatible(&mut schema);
    schema
}

/// Rewrites a generated schema into the subset of JSON Schema that the Foxglove viewers turn
/// into datatypes: one `type` per property (an optional field is simply not `required`, and
/// the serializer leaves it out when absent), string enums as `"type": "string", "enum"`, an
/// internally or adjacently tagged enum as one object with the union of its variants' fields
/// (the tag's values as a string enum; a field only some variants have is not `required`).
/// Integer-constant `oneOf`s with titles (`foxglove.LogLevel`) are kept: the viewers read them
/// as named constants.
pub fn viewer_compatible(schema: &mut Value) {
    let Some(obj) = schema.as_object_mut() else {
        return;
    };
    if let Some(Value::Object(props)) = obj.get_mut("properties") {
        props.values_mut().for_each(viewer_compatible);
    }
    if let Some(items) = obj.get_mut("items") {
        viewer_compatible(items);
    }
    for key in ["oneOf", "anyOf"] {
        if let Some(Value::Array(alts)) = obj.get_mut(key) {
            alts.iter_mut().for_each(viewer_compatible);
            // `Option<T>` of a structured `T`: `anyOf: [T, {"type": "null"}]`.
            alts.retain(|a| a.get("type") != Some(&json!("null")));
        }
    }
    // `Option<T>` of a plain `T`: `"type": [T, "null"]`.
    if let Some(Value::Array(types)) = obj.get_mut("type") {
        types.retain(|t| t != "null");
        if let [single] = types.as_slice() {
            let single = single.clone();
            obj.insert("type".into(), single);
        }
    }
    if let Some(Value::Array(names)) = obj.get_mut("enum") {
        names.retain(|v| !v.is_null());
    }
    for key in ["oneOf", "anyOf"] {
        let Some(Value::Array(alts)) = obj.get(key) else {
            continue;
        };
        let alts = alts.clone();
        if alts.len() == 1 {
            obj.remove(key);
            if let Value::Object(alt) = &alts[0] {
                for (k, v) in alt {
                    obj.entry(k.clone()).or_insert_with(|| v.clone());
                }
            }
        } else if let Some(names) = string_values(&alts) {
            obj.remove(key);
            obj.insert("type".into(), json!("string"));
            obj.insert("enum".into(), Value::Array(names));
        } else if alts.iter().all(|a| a.get("type") == Some(&json!("object"))) {
            obj.remove(key);
            let (properties, required) = merge_objects(&alts);
            obj.insert("type".into(), json!("object"));
            obj.insert("properties".into(), Value::Object(properties));
            obj.insert("required".into(), Value::Array(required));
        }
    }
}

/// The string values of alternatives that are all string constants or string enums.
fn string_values(alts: &[Value]) -> Option<Vec<Value>> {
    let mut names = Vec::new();
    for alt in alts {
        match (alt.get("const"), alt.get("enum")) {
            (Some(c @ Value::String(_)), _) => names.push(c.clone()),
            (None, Some(Value::Array(e))) if e.iter().all(Value::is_string) => {
                names.extend(e.iter().cloned());
            }
            _ => return None,
        }
    }
    Some(names)
}

/// One object schema with every alternative's properties; `required` is what all require.
fn merge_objects(alts: &[Value]) -> (Map<String, Value>, Vec<Value>) {
    let mut properties = Map::new();
    for alt in alts {
        for (name, prop) in alt["properties"].as_object().into_iter().flatten() {
            let merged = match properties.get(name) {
                None => prop.clone(),
                Some(seen) => match string_values(&[seen.clone(), prop.clone()]) {
                    Some(names) => {
                        let mut m = seen.clone();
                        if let Some(m) = m.as_object_mut() {
                            m.remove("const");
                            m.remove("description");
                            m.insert("type".into(), json!("string"));
                            m.insert("enum".into(), Value::Array(names));
                        }
                        m
                    }
                    None => seen.clone(),
                },
            };
            properties.insert(name.clone(), merged);
        }
    }
    // A single `const` left over (a tag with one value) becomes a one-name enum.
    for prop in properties.values_mut() {
        if let Some(m) = prop.as_object_mut()
            && let Some(c @ Value::String(_)) = m.remove("const")
        {
            m.insert("enum".into(), json!([c]));
        }
    }
    let required = properties
        .keys()
        .filter(|k| {
            alts.iter().all(|a| {
                a["required"]
                    .as_array()
                    .is_some_and(|r| r.contains(&json!(k)))
            })
        })
        .map(|k| json!(k))
        .collect();
    (properties, required)
}

// ---------------------------------------------------------------------------------------------
// Finite-float serializers

fn finite<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else {
        Err(serde::ser::Error::custom(format!(
            "non-finite value {v} cannot be recorded as JSON"
        )))
    }
}

fn finite_opt<S: Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    match v {
        Some(v) => finite(v, s),
        None => s.serialize_none(),
    }
}

fn finite_vec<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeSeq;
    let mut seq = s.serialize_seq(Some(v.len()))?;
    for x in v {
        if !x.is_finite() {
            return Err(serde::ser::Error::custom(format!(
                "non-finite value {x} cannot be recorded as JSON"
            )));
        }
        seq.serialize_element(x)?;
    }
    seq.end()
}

#[cfg(test)]
pub(crate) mod samples {
    //! One value of every payload, for round-trip and schema tests.
    use super::*;

    pub fn exchange() -> TheodoliteExchange {
        TheodoliteExchange {
            instrument: "TS60 #123456".into(),
            rpc: 2167,
            attempt: 1,
            request: "%R1Q,2167:1,0".into(),
            reply: Some("%R1P,0,0:0,1.5707963,1.5707963,0".into()),
            discarded: vec!["%R1P,0,7:0".into()],
            sent_ms: 12.5,
            received_ms: Some(40.25),
            outcome: ExchangeOutcome::Ok,
            return_code: Some(0),
            error: None,
        }
    }

    pub fn angle() -> AngleMeasurement {
        AngleMeasurement {
            instrument: "TS60 #123456".into(),
            hz_deg: 123.456789,
            v_deg: 89.999,
            face: Face::II,
            accuracy_arcsec: Some(0.5),
            cross_incline_arcsec: None,
            length_incline_arcsec: Some(-1.25),
        }
    }

    pub fn can() -> CanFrame {
        CanFrame::data(
            "can0",
            Direction::Tx,
            0x601,
            false,
            &[0x40, 0x41, 0x60, 0, 0],
        )
    }

    pub fn axis_command() -> AxisCommand {
        AxisCommand {
            axis: "az".into(),
            command: "move_absolute".into(),
            target_deg: Some(90.0),
            velocity_deg_s: Some(5.0),
            controlword: Some(0x003f),
        }
    }

    pub fn axis_status() -> AxisStatus {
        AxisStatus {
            axis: "az".into(),
            actual_deg: 89.9996,
            target_deg: Some(90.0),
            velocity_deg_s: None,
            statusword: 0x1637,
            state: "operation_enabled".into(),
            target_reached: true,
            fault: false,
            warning: false,
            internal_limit: false,
        }
    }

    pub fn event() -> ProcedureEvent {
        ProcedureEvent {
            kind: EventKind::StepEnd,
            step: "sight collimator".into(),
            step_index: 3,
            attempt: 2,
            text: Some("operator confirmed".into()),
            outcome: Some(Outcome::Pass),
        }
    }

    pub fn estimate() -> Estimate {
        Estimate {
            estimator: "shaft_tilt_lsq".into(),
            step: "estimate".into(),
            parameters: vec![
                Parameter {
                    name: "tilt_x".into(),
                    unit: "arcsec".into(),
                    value: 12.5,
                    sigma: 0.3,
                },
                Parameter {
                    name: "tilt_y".into(),
                    unit: "arcsec".into(),
                    value: -3.25,
                    sigma: 0.4,
                },
            ],
            covariance: vec![0.09, 0.01, 0.01, 0.16],
            residuals_arcsec: vec![0.1, -0.2, 0.05],
            rms_residual_arcsec: 0.13,
            observations: 3,
            degrees_of_freedom: Some(4.0),
            uncertainty_source: Some(UncertaintySource::Data),
        }
    }

    pub fn step_result() -> StepResult {
        StepResult {
            step: "estimate".into(),
            step_index: 4,
            attempt: 1,
            measurement: "tilt_x".into(),
            value: Some(12.5),
            unit: "arcsec".into(),
            low: Some(-30.0),
            high: None,
            outcome: Outcome::Pass,
        }
    }

    pub fn log() -> LogLine {
        LogLine {
            level: LogLevel::Warning,
            message: "retrying GetAngle".into(),
            name: "shaftcal::geocom".into(),
            file: "src/geocom/client.rs".into(),
            line: 42,
        }
    }

    pub fn transform() -> FrameTransform {
        FrameTransform::shaft("star_pitch", 30.0, false).expect("a shaft")
    }
}

#[cfg(test)]
mod tests {
    use super::samples::*;
    use super::*;

    #[test]
    fn every_stop_kind_has_one_word_that_reads_back() {
        let mut words = std::collections::BTreeSet::new();
        for k in StopKind::ALL {
            assert_eq!(serde_json::to_value(k).unwrap(), k.as_str(), "{k:?}");
            assert_eq!(k.as_str().parse::<StopKind>(), Ok(k));
            assert!(words.insert(k.as_str()), "{k:?} shares its word");
        }
        assert!("heartbeat".parse::<StopKind>().is_err());
    }

    /// Every key of `value` is declared in `schema` (drift the validator would allow, since the
    /// schemas do not forbid additional properties).
    fn undeclared(schema: &Value, value: &Value, path: &str) -> Vec<String> {
        match value {
            Value::Object(fields) => fields
                .iter()
                .flat_map(|(k, v)| match schema["properties"].get(k) {
                    Some(sub) => undeclared(sub, v, &format!("{path}.{k}")),
                    None => vec![format!("{path}.{k}")],
                })
                .collect(),
            Value::Array(items) => items
                .iter()
                .flat_map(|v| undeclared(&schema["items"], v, path))
                .collect(),
            _ => Vec::new(),
        }
    }

    fn stamped<T: Payload>(msg: &T) -> Value {
        let mut v = serde_json::to_value(msg).unwrap();
        let stamp = json!({"sec": 1_700_000_000u32, "nsec": 5});
        match T::STAMP {
            StampField::Header => v["header"] = json!({ "stamp": stamp }),
            StampField::Timestamp => v["timestamp"] = stamp,
        }
        v
    }

    fn check<T: Payload + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug>(msg: T) {
        let value = stamped(&msg);
        let schema = schema_of::<T>();
        let validator = jsonschema::validator_for(&schema).unwrap();
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{}: {errors:?}\n{value}", T::SCHEMA_NAME);
        assert_eq!(undeclared(&schema, &value, ""), Vec::<String>::new());
        let back: T = serde_json::from_value(value).unwrap();
        assert_eq!(back, msg);
    }

    #[test]
    fn every_payload_matches_its_schema_and_round_trips() {
        check(exchange());
        check(angle());
        check(can());
        check(axis_command());
        check(axis_status());
        check(event());
        check(estimate());
        check(step_result());
        check(log());
        check(transform());
    }

    #[test]
    fn absent_optional_fields_are_left_out() {
        let mut e = exchange();
        e.reply = None;
        e.received_ms = None;
        e.return_code = None;
        e.error = Some("timeout".into());
        e.outcome = ExchangeOutcome::Timeout;
        let v = serde_json::to_value(&e).unwrap();
        assert!(v.get("reply").is_none() && v.get("return_code").is_none());
        check(e);
        let mut ev = event();
        ev.outcome = None;
        ev.text = None;
        ev.kind = EventKind::StepStart;
        check(ev);
    }

    #[test]
    fn schemas_reject_drift() {
        let schema = schema_of::<CanFrame>();
        let validator = jsonschema::validator_for(&schema).unwrap();
        let mut v = stamped(&can());
        v["dlc"] = json!("five");
        assert!(!validator.is_valid(&v));
        let mut v = stamped(&can());
        v.as_object_mut().unwrap().remove("id");
        assert!(!validator.is_valid(&v));
        let mut v = stamped(&can());
        v["direction"] = json!("sideways");
        assert!(!validator.is_valid(&v));
        let mut v = stamped(&can());
        v["surprise"] = json!(1);
        assert_eq!(undeclared(&schema, &v, ""), [".surprise"]);
    }

    #[test]
    fn optional_fields_have_one_type_and_are_not_required() {
        let schema = schema_of::<StepResult>();
        assert_eq!(schema["properties"]["value"]["type"], json!("number"));
        let required = schema["required"].as_array().unwrap();
        assert!(!required.contains(&json!("value")));
        assert!(required.contains(&json!("outcome")));
        assert!(required.contains(&json!("header")));
        assert_eq!(
            schema["properties"]["outcome"]["enum"],
            json!([
                "PASS",
                "FAIL",
                "ERROR",
                "ABORTED",
                "TIMEOUT",
                "SKIP",
                "NOT_RUN",
                "INDETERMINATE"
            ])
        );
        let schema = schema_of::<ProcedureEvent>();
        assert_eq!(schema["properties"]["outcome"]["type"], json!("string"));
        assert!(
            !schema["properties"]["outcome"]["enum"]
                .as_array()
                .unwrap()
                .contains(&Value::Null)
        );
    }

    #[test]
    fn tagged_enums_become_one_object() {
        #[derive(Serialize, JsonSchema)]
        #[serde(rename_all = "snake_case", tag = "role", content = "index")]
        enum Role {
            /// A.
            First(u32),
            /// B.
            Second,
        }
        #[derive(Serialize, JsonSchema)]
        struct Wrapper {
            role: Role,
        }
        impl Payload for Wrapper {
            const SCHEMA_NAME: &'static str = "test.Wrapper";
            const TOPIC: &'static str = "/t";
        }
        let schema = schema_of::<Wrapper>();
        let role = &schema["properties"]["role"];
        assert_eq!(role["type"], json!("object"));
        assert_eq!(
            role["properties"]["role"]["enum"],
            json!(["first", "second"])
        );
        assert_eq!(role["required"], json!(["role"]));
        let validator = jsonschema::validator_for(&schema).unwrap();
        for r in [Role::First(3), Role::Second] {
            assert!(validator.is_valid(&stamped(&Wrapper { role: r })));
        }
    }

    #[test]
    fn non_finite_floats_are_refused() {
        let mut a = angle();
        a.hz_deg = f64::NAN;
        assert!(serde_json::to_vec(&a).is_err());
        let mut a = angle();
        a.accuracy_arcsec = Some(f64::INFINITY);
        assert!(serde_json::to_vec(&a).is_err());
        let mut e = estimate();
        e.residuals_arcsec.push(f64::NAN);
        assert!(serde_json::to_vec(&e).is_err());
        let mut t = transform();
        t.rotation.w = f64::NAN;
        assert!(serde_json::to_vec(&t).is_err());
    }

    #[test]
    fn log_level_codes() {
        assert_eq!(serde_json::to_value(LogLevel::Error).unwrap(), json!(4));
        assert!(serde_json::from_value::<LogLevel>(json!(9)).is_err());
        for code in 0..=5 {
            assert_eq!(LogLevel::from_code(code).unwrap().code(), code);
        }
    }

    #[test]
    fn shaft_frames() {
        let t = FrameTransform::shaft("star_pitch", 90.0, true).unwrap();
        assert_eq!(t.parent_frame_id, "star_azimuth_commanded");
        assert_eq!(t.child_frame_id, "star_pitch_commanded");
        let half = std::f64::consts::FRAC_1_SQRT_2;
        assert!((t.rotation.y - half).abs() < 1e-12 && (t.rotation.w - half).abs() < 1e-12);
        let t = FrameTransform::shaft("ins_azimuth", 0.0, true).unwrap();
        assert_eq!(t.parent_frame_id, "base");
        assert!(FrameTransform::shaft("roll", 0.0, false).is_none());
    }

    #[test]
    fn time_and_hex() {
        let t = Time::from_nanos(1_700_000_000_123_456_789);
        assert_eq!((t.sec, t.nsec), (1_700_000_000, 123_456_789));
        assert_eq!(t.as_nanos(), 1_700_000_000_123_456_789);
        assert_eq!(hex(&[0x00, 0xab, 0x7f]), "00ab7f");
        assert_eq!(can().dlc, 5);
    }
}
