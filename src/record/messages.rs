//! Typed payloads of the recorder's channels.
//!
//! Every channel carries JSON messages described by a JSON Schema (`jsonschema` encoding), so
//! that Foxglove can decode, autocomplete and plot them. The structs here are plain data: the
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

use serde::{Deserialize, Serialize, Serializer};
use serde_json::{Value, json};

/// A channel payload: a serde type with a schema name, a default topic and a JSON Schema.
pub trait Payload: Serialize {
    /// The schema name, e.g. `shaftcal.AngleMeasurement`. Foxglove's well-known schemas must
    /// use their exact names (`foxglove.Log`).
    const SCHEMA_NAME: &'static str;
    /// The topic the recorder uses unless told otherwise.
    const TOPIC: &'static str;
    /// Where the recorder writes the message's time stamp.
    const STAMP: StampField = StampField::Header;
    /// The JSON Schema of the payload's own fields, without the stamp field the recorder adds.
    fn json_schema() -> Value;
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, 0..=999 999 999.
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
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

impl Outcome {
    const NAMES: [&'static str; 8] = [
        "PASS",
        "FAIL",
        "ERROR",
        "ABORTED",
        "TIMEOUT",
        "SKIP",
        "NOT_RUN",
        "INDETERMINATE",
    ];
}

// ---------------------------------------------------------------------------------------------
// Theodolite

/// How one theodolite request/reply attempt ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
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

impl ExchangeOutcome {
    const NAMES: [&'static str; 10] = [
        "ok",
        "warning",
        "instrument_error",
        "com_error",
        "timeout",
        "framing",
        "decode",
        "missing_crc",
        "closed",
        "io",
    ];
}

/// One request/reply attempt with the theodolite, as sent and received on the serial line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    pub reply: Option<String>,
    /// Other lines received while waiting (late replies, noise).
    pub discarded: Vec<String>,
    /// Send time on the driver's clock, ms.
    #[serde(serialize_with = "finite")]
    pub sent_ms: f64,
    /// Receive time of `reply` on the driver's clock, ms.
    #[serde(serialize_with = "finite_opt")]
    pub received_ms: Option<f64>,
    /// How the attempt ended.
    pub outcome: ExchangeOutcome,
    /// The instrument's return code, where it sent one.
    pub return_code: Option<u16>,
    /// A description of a framing, decode or I/O error.
    pub error: Option<String>,
}

impl Payload for TheodoliteExchange {
    const SCHEMA_NAME: &'static str = "shaftcal.TheodoliteExchange";
    const TOPIC: &'static str = "/theodolite/exchange";
    fn json_schema() -> Value {
        object(
            "One request/reply attempt with the theodolite",
            &[
                ("instrument", string("model and serial number")),
                ("rpc", integer("RPC number")),
                ("attempt", integer("attempt number, 1-based")),
                ("request", string("request line as sent")),
                ("reply", nullable(string("reply line as received"))),
                ("discarded", array(string("a line received while waiting"))),
                ("sent_ms", number("send time, driver clock, ms")),
                (
                    "received_ms",
                    nullable(number("receive time, driver clock, ms")),
                ),
                (
                    "outcome",
                    enumeration("how the attempt ended", &ExchangeOutcome::NAMES),
                ),
                ("return_code", nullable(integer("instrument return code"))),
                ("error", nullable(string("error description"))),
            ],
        )
    }
}

/// Telescope face.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Face {
    /// Face I (V < 180°).
    I,
    /// Face II.
    II,
}

/// An angle measurement of the theodolite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    #[serde(serialize_with = "finite_opt")]
    pub accuracy_arcsec: Option<f64>,
    /// Compensator cross inclination, arcseconds.
    #[serde(serialize_with = "finite_opt")]
    pub cross_incline_arcsec: Option<f64>,
    /// Compensator length inclination, arcseconds.
    #[serde(serialize_with = "finite_opt")]
    pub length_incline_arcsec: Option<f64>,
}

impl Payload for AngleMeasurement {
    const SCHEMA_NAME: &'static str = "shaftcal.AngleMeasurement";
    const TOPIC: &'static str = "/theodolite/angle";
    fn json_schema() -> Value {
        object(
            "An angle measurement of the theodolite",
            &[
                ("instrument", string("model and serial number")),
                ("hz_deg", number("horizontal circle reading, degrees")),
                ("v_deg", number("zenith angle, degrees")),
                ("face", enumeration("telescope face", &["I", "II"])),
                (
                    "accuracy_arcsec",
                    nullable(number("angle accuracy, arcseconds")),
                ),
                (
                    "cross_incline_arcsec",
                    nullable(number("cross inclination, arcseconds")),
                ),
                (
                    "length_incline_arcsec",
                    nullable(number("length inclination, arcseconds")),
                ),
            ],
        )
    }
}

// ---------------------------------------------------------------------------------------------
// CAN

/// Direction of a CAN frame, seen from this host.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Received.
    Rx,
    /// Sent.
    Tx,
}

/// A classic CAN frame as seen on the bus.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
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
    fn json_schema() -> Value {
        object(
            "A classic CAN frame",
            &[
                ("interface", string("CAN interface")),
                ("direction", enumeration("received or sent", &["rx", "tx"])),
                ("id", integer("identifier")),
                ("extended", boolean("29-bit identifier")),
                ("rtr", boolean("remote frame")),
                ("dlc", integer("data length code")),
                ("data_hex", string("data bytes, lowercase hex")),
            ],
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Axes

/// A command sent to one gimbal axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisCommand {
    /// The axis name, e.g. `az` or `el`.
    pub axis: String,
    /// What was commanded, e.g. `move_absolute`, `halt`, `enable`, `home`.
    pub command: String,
    /// The target position, degrees.
    #[serde(serialize_with = "finite_opt")]
    pub target_deg: Option<f64>,
    /// The profile velocity, degrees per second.
    #[serde(serialize_with = "finite_opt")]
    pub velocity_deg_s: Option<f64>,
    /// The CiA 402 controlword sent, if any.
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
    fn json_schema() -> Value {
        object(
            "A command sent to one gimbal axis",
            &[
                ("axis", string("axis name")),
                ("command", string("what was commanded")),
                ("target_deg", nullable(number("target position, degrees"))),
                (
                    "velocity_deg_s",
                    nullable(number("profile velocity, degrees per second")),
                ),
                ("controlword", nullable(integer("CiA 402 controlword"))),
            ],
        )
    }
}

/// The status of one gimbal axis, with its decoded CiA 402 statusword.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AxisStatus {
    /// The axis name, e.g. `az` or `el`.
    pub axis: String,
    /// The actual position, degrees.
    #[serde(serialize_with = "finite")]
    pub actual_deg: f64,
    /// The target position in force, degrees.
    #[serde(serialize_with = "finite_opt")]
    pub target_deg: Option<f64>,
    /// The actual velocity, degrees per second.
    #[serde(serialize_with = "finite_opt")]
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
    fn json_schema() -> Value {
        object(
            "The status of one gimbal axis",
            &[
                ("axis", string("axis name")),
                ("actual_deg", number("actual position, degrees")),
                ("target_deg", nullable(number("target position, degrees"))),
                (
                    "velocity_deg_s",
                    nullable(number("actual velocity, degrees per second")),
                ),
                ("statusword", integer("CiA 402 statusword (0x6041)")),
                ("state", string("decoded CiA 402 state")),
                ("target_reached", boolean("statusword bit 10")),
                ("fault", boolean("statusword bit 3")),
                ("warning", boolean("statusword bit 7")),
                ("internal_limit", boolean("statusword bit 11")),
            ],
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Procedure

/// What happened in the procedure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// A step started.
    StepStart,
    /// A step ended (`outcome` says how).
    StepEnd,
    /// The operator was asked something (`text`).
    Prompt,
    /// The operator answered (`text`).
    Answer,
    /// The run was aborted.
    Abort,
}

/// A procedure event: step start and end, operator prompts and answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    pub text: Option<String>,
    /// For `step_end`, how the step ended.
    pub outcome: Option<Outcome>,
}

impl Payload for ProcedureEvent {
    const SCHEMA_NAME: &'static str = "shaftcal.ProcedureEvent";
    const TOPIC: &'static str = "/procedure/event";
    fn json_schema() -> Value {
        object(
            "A procedure event",
            &[
                (
                    "kind",
                    enumeration(
                        "what happened",
                        &["step_start", "step_end", "prompt", "answer", "abort"],
                    ),
                ),
                ("step", string("step name")),
                ("step_index", integer("step position, 0-based")),
                ("attempt", integer("attempt, 1-based")),
                ("text", nullable(string("prompt, answer or reason"))),
                (
                    "outcome",
                    nullable(enumeration("how the step ended", &Outcome::NAMES)),
                ),
            ],
        )
    }
}

/// One estimated parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
}

impl Payload for Estimate {
    const SCHEMA_NAME: &'static str = "shaftcal.Estimate";
    const TOPIC: &'static str = "/estimate";
    fn json_schema() -> Value {
        let parameter = object(
            "an estimated parameter",
            &[
                ("name", string("parameter name")),
                ("unit", string("unit")),
                ("value", number("estimate")),
                ("sigma", number("standard deviation")),
            ],
        );
        object(
            "An estimate",
            &[
                ("estimator", string("estimator name")),
                ("step", string("step that produced it")),
                ("parameters", array(parameter)),
                ("covariance", array(number("covariance entry, row-major"))),
                ("residuals_arcsec", array(number("residual, arcseconds"))),
                ("rms_residual_arcsec", number("RMS residual, arcseconds")),
                ("observations", integer("observations used")),
            ],
        )
    }
}

/// The result of a step: one measurement against its limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    #[serde(serialize_with = "finite_opt")]
    pub value: Option<f64>,
    /// The unit of `value` and the limits.
    pub unit: String,
    /// The lower limit, inclusive.
    #[serde(serialize_with = "finite_opt")]
    pub low: Option<f64>,
    /// The upper limit, inclusive.
    #[serde(serialize_with = "finite_opt")]
    pub high: Option<f64>,
    /// The verdict.
    pub outcome: Outcome,
}

impl Payload for StepResult {
    const SCHEMA_NAME: &'static str = "shaftcal.StepResult";
    const TOPIC: &'static str = "/procedure/result";
    fn json_schema() -> Value {
        object(
            "The result of a step",
            &[
                ("step", string("step name")),
                ("step_index", integer("step position, 0-based")),
                ("attempt", integer("attempt, 1-based")),
                ("measurement", string("measurement name")),
                ("value", nullable(number("measured value"))),
                ("unit", string("unit of value and limits")),
                ("low", nullable(number("lower limit, inclusive"))),
                ("high", nullable(number("upper limit, inclusive"))),
                ("outcome", enumeration("verdict", &Outcome::NAMES)),
            ],
        )
    }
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

impl<'de> Deserialize<'de> for LogLevel {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let code = u8::deserialize(d)?;
        Self::from_code(code)
            .ok_or_else(|| serde::de::Error::custom(format!("log level {code} is not in 0..=5")))
    }
}

/// A log line in Foxglove's well-known `foxglove.Log` form (its `timestamp` is added by the
/// recorder).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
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
    fn json_schema() -> Value {
        // As foxglove-sdk `schemas/jsonschema/Log.json`, less the timestamp added by the recorder.
        let mut schema = object(
            "A log message",
            &[
                (
                    "level",
                    json!({"title": "foxglove.LogLevel", "description": "Log level",
                        "oneOf": [
                            {"title": "UNKNOWN", "const": 0}, {"title": "DEBUG", "const": 1},
                            {"title": "INFO", "const": 2}, {"title": "WARNING", "const": 3},
                            {"title": "ERROR", "const": 4}, {"title": "FATAL", "const": 5}]}),
                ),
                ("message", string("Log message")),
                ("name", string("Process or node name")),
                ("file", string("Filename")),
                (
                    "line",
                    json!({"type": "integer", "minimum": 0, "description": "Line number in the file"}),
                ),
            ],
        );
        schema["title"] = json!("foxglove.Log");
        schema
    }
}

// ---------------------------------------------------------------------------------------------
// Schema helpers

/// The schema of `T` as written: its own fields plus the stamp field the recorder adds.
pub fn schema_of<T: Payload>() -> Value {
    let mut schema = T::json_schema();
    schema["$schema"] = json!("https://json-schema.org/draft/2020-12/schema");
    if schema.get("title").is_none() {
        schema["title"] = json!(T::SCHEMA_NAME);
    }
    let time = json!({
        "type": "object",
        "title": "time",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"]
    });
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
    if let Some(required) = schema["required"].as_array_mut() {
        required.insert(0, json!(key));
    }
    schema
}

fn object(description: &str, props: &[(&str, Value)]) -> Value {
    let properties: serde_json::Map<String, Value> = props
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect();
    let required: Vec<&str> = props.iter().map(|(k, _)| *k).collect();
    json!({
        "type": "object",
        "description": description,
        "properties": properties,
        "required": required,
    })
}

fn string(description: &str) -> Value {
    json!({"type": "string", "description": description})
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn integer(description: &str) -> Value {
    json!({"type": "integer", "description": description})
}

fn boolean(description: &str) -> Value {
    json!({"type": "boolean", "description": description})
}

fn enumeration(description: &str, names: &[&str]) -> Value {
    json!({"type": "string", "description": description, "enum": names})
}

fn array(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

/// Adds `null` to a schema's type: the field is always present but may be `null`.
fn nullable(mut schema: Value) -> Value {
    let ty = schema["type"].clone();
    schema["type"] = json!([ty, "null"]);
    if let Some(names) = schema.get_mut("enum").and_then(Value::as_array_mut) {
        names.push(Value::Null);
    }
    schema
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
}

#[cfg(test)]
mod tests {
    use super::samples::*;
    use super::*;

    /// Checks `value` against the subset of JSON Schema used here: `type` (with `null`),
    /// `properties` (every instance key must be declared), `required`, `items`, `enum`, `const`,
    /// `oneOf` of consts, `minimum`, `maximum`.
    fn validate(schema: &Value, value: &Value, path: &str) -> Result<(), String> {
        if let Some(one_of) = schema.get("oneOf").and_then(Value::as_array) {
            return if one_of.iter().any(|s| s.get("const") == Some(value)) {
                Ok(())
            } else {
                Err(format!("{path}: {value} matches no oneOf"))
            };
        }
        let types: Vec<&str> = match &schema["type"] {
            Value::String(t) => vec![t.as_str()],
            Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
            other => return Err(format!("{path}: schema has no type: {other}")),
        };
        let actual = match value {
            Value::Null => "null",
            Value::Bool(_) => "boolean",
            Value::Number(n) if n.is_u64() || n.is_i64() => "integer",
            Value::Number(_) => "number",
            Value::String(_) => "string",
            Value::Array(_) => "array",
            Value::Object(_) => "object",
        };
        let ok = types.contains(&actual) || (actual == "integer" && types.contains(&"number"));
        if !ok {
            return Err(format!("{path}: {actual} is not one of {types:?}"));
        }
        if let Some(names) = schema.get("enum").and_then(Value::as_array)
            && !names.contains(value)
        {
            return Err(format!("{path}: {value} not in {names:?}"));
        }
        if let (Some(min), Some(v)) = (schema.get("minimum"), value.as_f64())
            && v < min.as_f64().unwrap_or(f64::NEG_INFINITY)
        {
            return Err(format!("{path}: {v} below minimum"));
        }
        if let (Some(max), Some(v)) = (schema.get("maximum"), value.as_f64())
            && v > max.as_f64().unwrap_or(f64::INFINITY)
        {
            return Err(format!("{path}: {v} above maximum"));
        }
        match value {
            Value::Object(fields) => {
                let props = schema["properties"]
                    .as_object()
                    .ok_or_else(|| format!("{path}: object without properties"))?;
                for (k, v) in fields {
                    let sub = props
                        .get(k)
                        .ok_or_else(|| format!("{path}: undeclared field `{k}`"))?;
                    validate(sub, v, &format!("{path}.{k}"))?;
                }
                for r in schema["required"].as_array().into_iter().flatten() {
                    let r = r.as_str().unwrap_or_default();
                    if !fields.contains_key(r) {
                        return Err(format!("{path}: required field `{r}` missing"));
                    }
                }
                // A declared field the serializer never writes is drift too.
                for k in props.keys() {
                    if !fields.contains_key(k) {
                        return Err(format!("{path}: declared field `{k}` not written"));
                    }
                }
                Ok(())
            }
            Value::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    validate(&schema["items"], item, &format!("{path}[{i}]"))?;
                }
                Ok(())
            }
            _ => Ok(()),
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
        validate(&schema_of::<T>(), &value, T::SCHEMA_NAME).unwrap();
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
    }

    #[test]
    fn nullable_fields_accept_null() {
        let mut e = exchange();
        e.reply = None;
        e.received_ms = None;
        e.return_code = None;
        e.error = Some("timeout".into());
        e.outcome = ExchangeOutcome::Timeout;
        check(e);
        let mut ev = event();
        ev.outcome = None;
        ev.text = None;
        ev.kind = EventKind::StepStart;
        check(ev);
    }

    #[test]
    fn validator_rejects_drift() {
        let schema = schema_of::<CanFrame>();
        let mut v = stamped(&can());
        v["surprise"] = json!(1);
        assert!(
            validate(&schema, &v, "")
                .unwrap_err()
                .contains("undeclared")
        );
        let mut v = stamped(&can());
        v["dlc"] = json!("five");
        assert!(validate(&schema, &v, "").is_err());
        let mut v = stamped(&can());
        v.as_object_mut().unwrap().remove("id");
        assert!(validate(&schema, &v, "").is_err());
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
    }

    #[test]
    fn log_matches_foxglove_log_field_names() {
        let schema = schema_of::<LogLine>();
        let mut keys: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        keys.sort();
        assert_eq!(
            keys,
            ["file", "level", "line", "message", "name", "timestamp"]
        );
        assert_eq!(serde_json::to_value(LogLevel::Error).unwrap(), json!(4));
        assert!(serde_json::from_value::<LogLevel>(json!(9)).is_err());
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
