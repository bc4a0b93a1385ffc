//! The bench configuration (`bench-configs/*.toml`): the unit under test, the station, the
//! theodolites, the CAN link and the three axes, the sweep plans, the limits of every requirement,
//! and for `backend = "sim"` the truth of the simulated bench.
//!
//! Everything is validated before anything moves; every error names file, line and column and
//! says what to do.

pub mod bench_time;
pub mod decision;
pub mod results;
pub mod span;
pub mod validate;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use shaftcal_sim::bench::ShaftId;

/// Which bench the procedure runs against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// The simulated bench, started in-process on real pseudo-terminals and an SLCAN link.
    #[default]
    Sim,
    /// Real instruments and drives on the configured ports.
    Hardware,
}

/// The whole bench configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchConfig {
    /// The unit under test.
    pub unit: Unit,
    /// The test station.
    pub station: Station,
    /// Simulated or real bench.
    #[serde(default)]
    pub backend: Backend,
    /// Where run folders are created (`--out DIR` overrides it).
    #[serde(default = "default_output_dir")]
    pub output_dir: PathBuf,
    /// The theodolites by name (e.g. `T1`).
    pub theodolites: BTreeMap<String, TheodoliteConfig>,
    /// Which theodolite stands at which station of docs/method/bench-layout.md §1.3 (`S1` … `S7`, `S5r`).
    pub stations: BTreeMap<String, String>,
    /// The CAN link.
    pub can: CanConfig,
    /// The three axes.
    pub axes: Axes,
    /// Sweep plans and repetition.
    #[serde(default)]
    pub plan: Plan,
    /// The limits of every requirement.
    #[serde(default)]
    pub limits: Limits,
    /// Known constants of the bench fixtures (from certificates and earlier calibrations).
    #[serde(default)]
    pub fixtures: Fixtures,
    /// The simulated bench (required for `backend = "sim"`).
    #[serde(default)]
    pub sim: Option<SimConfig>,
    /// Operator times and the bench rule on motion during readings (`shaftcal plan`).
    #[serde(default)]
    pub bench_time: bench_time::BenchTime,
    /// Optional 1-sigma limits the plan must reach (`shaftcal plan`).
    #[serde(default)]
    pub sigma_limits: bench_time::SigmaLimits,
    /// The theodolites' configured reading noise (docs/method/uncertainty.md).
    #[serde(default)]
    pub instrument_noise: Option<decision::InstrumentNoise>,
    /// Where finished runs are stored (`[results]`).
    #[serde(default)]
    pub results: results::ResultsConfig,
}

fn default_output_dir() -> PathBuf {
    PathBuf::from("runs")
}

/// The unit under test.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Unit {
    /// Model designation.
    pub model: String,
    /// Serial number.
    pub serial: String,
}

/// The test station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Station {
    /// Station name.
    pub name: String,
    /// Operator name.
    #[serde(default)]
    pub operator: String,
}

/// One theodolite on a serial port or behind a serial-device server (Leica GeoCOM).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TheodoliteConfig {
    /// Where the instrument is: a serial port (`/dev/serial/by-id/…`, `/dev/ttyUSB0`), or
    /// `tcp://HOST:PORT` of a serial-device server in raw TCP mode (`baud` is then set on the
    /// server, not here; an IPv6 host in brackets). Ignored for the simulated bench, which assigns
    /// a pseudo-terminal.
    #[serde(default)]
    pub port: Option<String>,
    /// Baud rate.
    #[serde(default = "default_baud")]
    pub baud: u32,
    /// Append and check the CRC-16 of GeoCOM.
    #[serde(default)]
    pub crc: bool,
    /// Timeout of an ordinary RPC, ms.
    #[serde(default = "default_rpc_timeout")]
    pub timeout_ms: u64,
    /// Timeout of a positioning or face change, ms.
    #[serde(default = "default_positioning_timeout")]
    pub positioning_timeout_ms: u64,
    /// Retries after a timeout or a link error.
    #[serde(default = "default_retries")]
    pub retries: u32,
    /// A face change (`AUT_ChangeFace`) with settling, s; default 4.5 s (a motorized 1″-class
    /// instrument turning 180° at 45°/s).
    #[serde(default = "default_face_change_s")]
    pub face_change_s: f64,
    /// A motorized positioning onto the next target at the same station, with fine pointing, s;
    /// default 3 s.
    #[serde(default = "default_positioning_s")]
    pub positioning_s: f64,
    /// One angle measurement with the compensator (`TMC_GetAngle1`), s; default 1 s.
    #[serde(default = "default_measure_s")]
    pub measure_s: f64,
    /// 1-sigma of one face reading, arcsec, for the plan's predictions. Default: `sim.noise_as`
    /// on the simulated bench, else 1.4″ (a 1″-class instrument: 1″ for a direction in two faces).
    #[serde(default)]
    pub reading_sigma_as: Option<f64>,
    /// Whether the instrument has motors (changes face and turns onto a target by itself). A
    /// manual instrument (`false`) is turned by the operator, who is asked for every face change
    /// and every pointing; its angles are still read over GeoCOM. Default true.
    #[serde(default = "yes")]
    pub motorized: bool,
    /// The instrument's serial number (`CSV_GetInstrumentNo`, on its type plate): when given,
    /// the run refuses to start with another instrument on this port.
    #[serde(default)]
    pub serial: Option<i64>,
    /// The instrument's name (`CSV_GetInstrumentName`, e.g. `TM50`): when given, checked like
    /// `serial`.
    #[serde(default)]
    pub model: Option<String>,
}

fn yes() -> bool {
    true
}

fn default_face_change_s() -> f64 {
    4.5
}
fn default_positioning_s() -> f64 {
    3.0
}
fn default_measure_s() -> f64 {
    1.0
}

fn default_baud() -> u32 {
    115_200
}
fn default_rpc_timeout() -> u64 {
    3000
}
fn default_positioning_timeout() -> u64 {
    30_000
}
fn default_retries() -> u32 {
    2
}

/// CAN transport.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CanTransport {
    /// Lawicel SLCAN over a serial port (USB-CAN adapters).
    Slcan,
    /// Linux SocketCAN.
    Socketcan,
}

/// The CAN link.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// Transport.
    pub transport: CanTransport,
    /// Serial port of the SLCAN adapter.
    #[serde(default)]
    pub port: Option<String>,
    /// SocketCAN interface (e.g. `can0`).
    #[serde(default)]
    pub interface: Option<String>,
    /// Serial speed of the SLCAN adapter's port (a UART adapter; USB adapters ignore it),
    /// default 115200.
    #[serde(default)]
    pub serial_baud: Option<u32>,
    /// Bit rate, bit/s.
    #[serde(default = "default_bitrate")]
    pub bitrate: u32,
    /// Heartbeat consumer timeout, ms.
    #[serde(default = "default_heartbeat")]
    pub heartbeat_timeout_ms: u64,
    /// SDO timeout, ms.
    #[serde(default = "default_sdo_timeout")]
    pub sdo_timeout_ms: u64,
}

fn default_bitrate() -> u32 {
    1_000_000
}
fn default_heartbeat() -> u64 {
    500
}
fn default_sdo_timeout() -> u64 {
    500
}

/// The three axes of the unit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axes {
    /// INS azimuth shaft (β).
    pub ins_azimuth: AxisConfig,
    /// Star-sensor azimuth shaft (γ).
    pub star_azimuth: AxisConfig,
    /// Star-sensor pitch shaft (θ).
    pub star_pitch: AxisConfig,
}

impl Axes {
    /// The axes with their configuration keys.
    pub fn iter(&self) -> [(&'static str, &AxisConfig); 3] {
        [
            ("ins_azimuth", &self.ins_azimuth),
            ("star_azimuth", &self.star_azimuth),
            ("star_pitch", &self.star_pitch),
        ]
    }
}

/// One CiA 402 axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisConfig {
    /// CANopen node id (1…127).
    pub node_id: u8,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: u32,
    /// Motor revolutions per shaft revolution.
    #[serde(default = "one")]
    pub gear_ratio: f64,
    /// +1 or −1: the sign of counts relative to the shaft angle convention (azimuth clockwise
    /// from above, pitch boresight up).
    #[serde(default = "plus_one")]
    pub direction: i8,
    /// Counts at the shaft's mechanical zero.
    #[serde(default)]
    pub zero_offset_counts: i64,
    /// Lowest allowed shaft angle, degrees (the drive's own limits are also enforced).
    pub min_deg: f64,
    /// Highest allowed shaft angle, degrees.
    pub max_deg: f64,
    /// Profile velocity, degrees per second.
    pub velocity_deg_s: f64,
    /// Profile acceleration and deceleration, degrees per second².
    pub accel_deg_s2: f64,
    /// Settled when the actual position stays within this window, arcsec …
    #[serde(default = "default_window")]
    pub settle_window_as: f64,
    /// … for this long, ms.
    #[serde(default = "default_dwell")]
    pub settle_dwell_ms: u64,
    /// Park position, degrees.
    #[serde(default)]
    pub park_deg: f64,
    /// The drive's serial number (0x1018:04): when given, the run refuses to start with another
    /// drive at this node (nothing is enabled).
    #[serde(default)]
    pub serial: Option<u32>,
    /// The drive's device name (0x1008): when given, checked like `serial`.
    #[serde(default)]
    pub device_name: Option<String>,
}

impl AxisConfig {
    /// Encoder counts per revolution of the shaft (motor counts times the gear ratio).
    pub fn shaft_counts_per_rev(&self) -> f64 {
        f64::from(self.counts_per_rev) * self.gear_ratio
    }
}

fn one() -> f64 {
    1.0
}
fn plus_one() -> i8 {
    1
}
fn default_window() -> f64 {
    3.0
}
fn default_dwell() -> u64 {
    300
}

/// Sweep plans (docs/method/bench-layout.md §3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Plan {
    /// Face pairs per sighting in steps 1, 2, 4 and 5.
    pub sets: u32,
    /// Azimuth sweep step (steps 6 and 7), degrees; forward over a full turn, then back.
    pub azimuth_step_deg: f64,
    /// Pitch sweep from (step 8), degrees.
    pub pitch_from_deg: f64,
    /// Pitch sweep to, degrees.
    pub pitch_to_deg: f64,
    /// Pitch sweep step, degrees.
    pub pitch_step_deg: f64,
    /// Repeat the pitch sweep at gimbal azimuth 180° (step 8b).
    pub pitch_reversal: bool,
    /// Alignment attempts (steps 1–3) before the run fails.
    pub alignment_attempts: u32,
    /// Outlier rule: a reading whose fit residual exceeds this many robust sigmas (1.4826 × MAD)
    /// is rejected, recorded, and the fit repeated once.
    pub outlier_sigmas: f64,
}

impl Default for Plan {
    fn default() -> Self {
        Plan {
            sets: 2,
            azimuth_step_deg: 15.0,
            pitch_from_deg: -80.0,
            pitch_to_deg: 80.0,
            pitch_step_deg: 10.0,
            pitch_reversal: true,
            alignment_attempts: 4,
            outlier_sigmas: 5.0,
        }
    }
}

/// The limits of every requirement, arcsec unless named otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// INS azimuth alignment to the fore-aft reference, |ψ_I|.
    pub ins_heading_as: f64,
    /// INS level alignment, |θ_I| and |φ_I|.
    pub ins_level_as: f64,
    /// Largest acceptable INS azimuth-shaft tilt |t_β|.
    pub eps_beta_max_as: f64,
    /// Largest acceptable star azimuth-shaft tilt |t_γ|.
    pub eps_gamma_max_as: f64,
    /// Largest acceptable pitch-shaft tilt |(κ, i)|.
    pub eps_theta_max_as: f64,
    /// Largest acceptable 1-sigma of each estimated tilt component.
    pub tilt_sigma_max_as: f64,
    /// Largest acceptable fit residual RMS of a sweep.
    pub fit_rms_max_as: f64,
    /// Return-to-zero change (V1).
    pub return_to_zero_as: f64,
    /// Predicted heading error transferred to the INS after compensation (V4, 3 sigma).
    pub predicted_heading_as: f64,
    /// Predicted level error transferred to the star sensor after compensation (V4, 3 sigma).
    pub predicted_level_as: f64,
    /// Repeatability of the offsets ΔH, ρx, ρy between steps 4–5 and their repeat (V2).
    pub calib_repeat_as: f64,
    /// The decision rules (docs/method/uncertainty.md).
    pub decision: decision::DecisionConfig,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            ins_heading_as: 20.0,
            ins_level_as: 10.0,
            eps_beta_max_as: 30.0,
            eps_gamma_max_as: 30.0,
            eps_theta_max_as: 30.0,
            tilt_sigma_max_as: 1.0,
            fit_rms_max_as: 2.0,
            return_to_zero_as: 3.0,
            predicted_heading_as: 5.0,
            predicted_level_as: 5.0,
            calib_repeat_as: 3.0,
            decision: decision::DecisionConfig::default(),
        }
    }
}

/// Known constants of the bench fixtures, arcsec (docs/method/bench-layout.md §1.2, §3 step 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Fixtures {
    /// Squareness σ_xy of the star cube C1, from its certificate.
    pub c1_squareness_as: f64,
    /// Tilt μ_M of mirror M relative to the star frame (mean of ≥ 16 liquid-horizon ties).
    #[serde(deserialize_with = "validate::exact")]
    pub mirror_m_as: [f64; 2],
    /// Distance from S1 to the fore-aft target F, m.
    pub target_f_distance_m: f64,
    /// Centring offset of S1 from the fore-aft line, to starboard, mm.
    pub s1_centring_mm: f64,
}

impl Default for Fixtures {
    fn default() -> Self {
        Fixtures {
            c1_squareness_as: 0.0,
            mirror_m_as: [0.0, 0.0],
            target_f_distance_m: 10.0,
            s1_centring_mm: 0.0,
        }
    }
}

/// The simulated bench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Seed of every random draw of the simulation.
    pub seed: u64,
    /// Simulated motion and settling run this many times faster than real time.
    pub time_scale: f64,
    /// 1-sigma of each theodolite face reading, arcsec.
    pub noise_as: f64,
    /// 1-sigma of the simulated operator's adjustment of the INS case, arcsec.
    pub operator_sigma_as: f64,
    /// The truth of the bench.
    pub truth: SimTruth,
    /// The theodolites' own errors (the same class for every instrument; each instrument draws
    /// its own values from these 1-sigma figures with the seed).
    pub instrument: SimInstrument,
    /// A fault to inject during the run (for testing the failure paths).
    pub fault: Option<SimFault>,
    /// How the simulated operator answers (for testing the repeat and skip paths).
    pub operator: SimOperator,
    /// How the run reaches the simulated devices.
    pub transport: SimTransport,
    /// The simulated operator and instruments take the bench's configured times (`[bench_time]`
    /// set-up, re-level and INS adjustment; each theodolite's `measure_s`, `face_change_s` and,
    /// for a manual one, `positioning_s`), run `time_scale` times faster like the motion. By
    /// default (false) the operator acts at once and the instruments measure at once and turn at
    /// their motor's rate, so a simulated run spends its time on motion, turning and the wire.
    pub paced: bool,
}

/// How a run reaches the simulated devices.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimTransport {
    /// Each theodolite on its own pseudo-terminal and the drives behind an emulated SLCAN
    /// adapter on another, opened like a real bench's serial ports.
    #[default]
    Pty,
    /// In the run's own process: in-memory byte pipes and an in-memory CAN bus, the same
    /// devices and bytes without an operating-system transport (tests on a virtual clock).
    Memory,
}

/// The simulated operator's answers: by default "done" to every prompt, having done the task.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimOperator {
    /// Operator tasks, numbered as the prompts count them ("operator task k of N"), that the
    /// simulated operator answers with "repeat the step" instead of doing them.
    pub repeat_at: Vec<u32>,
    /// Operator tasks it answers with "skip the step".
    pub skip_at: Vec<u32>,
}

/// A fault the simulated bench injects after a number of moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFault {
    /// What fails.
    pub kind: SimFaultKind,
    /// It fails after this many shaft moves.
    pub after_moves: u32,
    /// When, after those moves: at the start of the next move (`"move"`, the default, so during
    /// it), or as soon as the last of them has settled (`"reading"`, while the instruments read
    /// at that position).
    #[serde(default)]
    pub at: SimFaultAt,
    /// The theodolite (for `theodolite_silent`).
    #[serde(default)]
    pub instrument: Option<String>,
    /// The axis (for `drive_fault` and `heartbeat_loss`): ins_azimuth, star_azimuth, star_pitch.
    #[serde(default)]
    pub axis: Option<ShaftId>,
}

/// When an injected fault strikes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimFaultAt {
    /// At the start of the next move.
    #[default]
    Move,
    /// Once the last counted move has settled, while the instruments read.
    Reading,
}

/// Kinds of injected fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimFaultKind {
    /// The theodolite stops answering angle requests.
    TheodoliteSilent,
    /// The drive's load stalls: a following-error fault that persists after a reset.
    DriveFault,
    /// The drive's heartbeat stops.
    HeartbeatLoss,
}

impl SimConfig {
    /// A drive's settle dwell on the simulated bench: simulated time too, `time_scale` times
    /// shorter, to no less than 2 ms (the run's gimbal and the plan's `--simulated` timing).
    pub fn settle_dwell_ms(&self, ms: u64) -> u64 {
        ((ms as f64 / self.time_scale.max(1.0)).ceil() as u64).max(2)
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            time_scale: 50.0,
            noise_as: 0.5,
            operator_sigma_as: 3.0,
            truth: SimTruth::default(),
            instrument: SimInstrument::default(),
            fault: None,
            operator: SimOperator::default(),
            transport: SimTransport::Pty,
            paced: false,
        }
    }
}

/// The truth of the simulated bench, arcsec unless named otherwise (docs/method/bench-layout.md §1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimTruth {
    /// Initial INS-to-ship misalignment (φ_I, θ_I, ψ_I).
    #[serde(deserialize_with = "validate::exact")]
    pub ins_misalignment_as: [f64; 3],
    /// INS azimuth-shaft tilt t_β.
    #[serde(deserialize_with = "validate::exact")]
    pub eps_beta_as: [f64; 2],
    /// Star azimuth-shaft tilt t_γ.
    #[serde(deserialize_with = "validate::exact")]
    pub eps_gamma_as: [f64; 2],
    /// Pitch-shaft tilt (κ, i).
    #[serde(deserialize_with = "validate::exact")]
    pub eps_theta_as: [f64; 2],
    /// Gimbal-base offsets ρ_x, ρ_y [arcsec] and ΔH_z [deg].
    #[serde(deserialize_with = "validate::exact")]
    pub calib: [f64; 3],
}

impl Default for SimTruth {
    fn default() -> Self {
        SimTruth {
            ins_misalignment_as: [40.0, -25.0, 90.0],
            eps_beta_as: [4.0, -6.0],
            eps_gamma_as: [-3.0, 5.0],
            eps_theta_as: [2.5, 7.0],
            calib: [35.0, -20.0, 0.6],
        }
    }
}

/// 1-sigma of the theodolites' own errors, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimInstrument {
    /// Collimation c.
    pub collimation_as: f64,
    /// Tilting-axis error a.
    pub tilt_axis_as: f64,
    /// Vertical index i.
    pub vertical_index_as: f64,
    /// Residual standing-axis tilt w per component.
    pub residual_tilt_as: f64,
}

impl Default for SimInstrument {
    fn default() -> Self {
        SimInstrument {
            collimation_as: 10.0,
            tilt_axis_as: 10.0,
            vertical_index_as: 10.0,
            residual_tilt_as: 0.3,
        }
    }
}

/// A configuration that cannot be used: where, and what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Syntax, unknown key, wrong type or an invalid value, at a position.
    #[error("{path}:{line}:{column}: {message}")]
    At {
        /// The file.
        path: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong and what to do.
        message: String,
    },
}

/// The sweep positions derived from a plan.
impl Plan {
    /// Pitch stations forward then back (bench-layout §3 step 8), degrees.
    pub fn pitch_stations_deg(&self) -> Vec<f64> {
        let n = ((self.pitch_to_deg - self.pitch_from_deg) / self.pitch_step_deg).round() as usize;
        let fwd: Vec<f64> = (0..=n)
            .map(|k| self.pitch_from_deg + self.pitch_step_deg * k as f64)
            .collect();
        fwd.iter().chain(fwd.iter().rev()).copied().collect()
    }

    /// Azimuth stations forward over a full turn then back (steps 6 and 7), degrees.
    pub fn azimuth_stations_deg(&self) -> Vec<f64> {
        let n = (360.0 / self.azimuth_step_deg).round() as usize;
        let fwd: Vec<f64> = (0..n).map(|k| self.azimuth_step_deg * k as f64).collect();
        fwd.iter().chain(fwd.iter().rev()).copied().collect()
    }
}

impl BenchConfig {
    /// `bench-configs/default.toml`, for unit tests.
    #[cfg(test)]
    pub(crate) fn default_bench() -> Self {
        Self::from_toml(
            include_str!("../../bench-configs/default.toml"),
            "default.toml",
        )
        .expect("bench-configs/default.toml is valid")
    }

    /// Parse and validate TOML text; `path` names the source in errors.
    pub fn from_toml(text: &str, path: &str) -> Result<Self, ConfigError> {
        let cfg: BenchConfig = toml::from_str(text).map_err(|e| {
            let (line, column) = e
                .span()
                .map(|s| span::line_col(text, s.start))
                .unwrap_or((1, 1));
            ConfigError::At {
                path: path.to_string(),
                line,
                column,
                message: e.message().trim_end().to_string(),
            }
        })?;
        if let Err((key, message)) = cfg.validate() {
            let parts: Vec<&str> = key.split('.').collect();
            let (line, column) = span::locate(text, &parts);
            return Err(ConfigError::At {
                path: path.to_string(),
                line,
                column,
                message: format!("{key}: {message}"),
            });
        }
        Ok(cfg)
    }

    /// Read, parse and validate a file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Check every value. On error: the dotted key and what to do.
    pub fn validate(&self) -> Result<(), (String, String)> {
        validate::values(self)?;
        self.validate_consistency()?;
        validate::plan_within_limits(self)
    }

    /// Checks across values (stations, node ids, limits against the sweeps).
    fn validate_consistency(&self) -> Result<(), (String, String)> {
        let err = |k: String, m: String| Err((k, m));
        if self.theodolites.is_empty() {
            return err(
                "theodolites".into(),
                "configure at least one theodolite ([theodolites.T1])".into(),
            );
        }
        for (name, t) in &self.theodolites {
            if self.backend == Backend::Hardware && t.port.is_none() {
                return err(
                    format!("theodolites.{name}"),
                    "a real bench needs `port` (e.g. \"/dev/ttyUSB0\" or \"tcp://192.168.1.50:4001\")"
                        .into(),
                );
            }
            if ![
                1200, 2400, 4800, 9600, 19200, 38400, 57600, 115_200, 230_400,
            ]
            .contains(&t.baud)
            {
                return err(
                    format!("theodolites.{name}.baud"),
                    format!("{} is not a GeoCOM baud rate (use 9600 … 115200)", t.baud),
                );
            }
            if t.timeout_ms == 0 || t.positioning_timeout_ms < t.timeout_ms {
                return err(
                    format!("theodolites.{name}.timeout_ms"),
                    "timeouts must be > 0, and positioning_timeout_ms ≥ timeout_ms".into(),
                );
            }
        }
        const STATIONS: [&str; 8] = ["S1", "S2", "S3", "S4", "S5", "S5r", "S6", "S7"];
        for s in STATIONS {
            match self.stations.get(s) {
                None => {
                    return err(
                        "stations".into(),
                        format!(
                            "station {s} has no theodolite: give every station of bench-layout §1.3 one (S1 = \"T1\", …)"
                        ),
                    );
                }
                Some(t) if !self.theodolites.contains_key(t) => {
                    return err(
                        format!("stations.{s}"),
                        format!("`{t}` is not a configured theodolite"),
                    );
                }
                Some(_) => {}
            }
        }
        if let Some(extra) = self
            .stations
            .keys()
            .find(|k| !STATIONS.contains(&k.as_str()))
        {
            return err(
                format!("stations.{extra}"),
                format!("unknown station; the stations are {}", STATIONS.join(", ")),
            );
        }
        if self.stations.get("S1") == self.stations.get("S2") {
            return err(
                "stations.S2".into(),
                "S1 and S2 sight each other (step 4): they need two different theodolites".into(),
            );
        }
        match self.can.transport {
            CanTransport::Slcan if self.backend == Backend::Hardware && self.can.port.is_none() => {
                return err(
                    "can.port".into(),
                    "SLCAN needs the adapter's serial port".into(),
                );
            }
            CanTransport::Socketcan if self.can.interface.is_none() => {
                return err(
                    "can.interface".into(),
                    "SocketCAN needs an interface (e.g. \"can0\")".into(),
                );
            }
            _ => {}
        }
        if self.backend == Backend::Sim && self.can.transport != CanTransport::Slcan {
            return err(
                "can.transport".into(),
                "the simulated bench serves its drives over SLCAN: use transport = \"slcan\""
                    .into(),
            );
        }
        bench_time::validate(&self.bench_time, &self.sigma_limits, &self.theodolites)?;
        let mut ids = std::collections::BTreeSet::new();
        for (name, a) in self.axes.iter() {
            let k = |f: &str| format!("axes.{name}.{f}");
            if !(1..=127).contains(&a.node_id) {
                return err(
                    k("node_id"),
                    format!("{} is not a CANopen node id (1…127)", a.node_id),
                );
            }
            if !ids.insert(a.node_id) {
                return err(
                    k("node_id"),
                    format!("node id {} is used by two axes", a.node_id),
                );
            }
            if a.counts_per_rev == 0 || !(a.gear_ratio > 0.0) {
                return err(
                    k("counts_per_rev"),
                    "counts_per_rev and gear_ratio must be > 0".into(),
                );
            }
            if a.direction != 1 && a.direction != -1 {
                return err(k("direction"), "must be +1 or -1".into());
            }
            if !(a.min_deg < a.max_deg) {
                return err(
                    k("max_deg"),
                    format!("max_deg {} must exceed min_deg {}", a.max_deg, a.min_deg),
                );
            }
            if !(a.velocity_deg_s > 0.0) || !(a.accel_deg_s2 > 0.0) {
                return err(
                    k("velocity_deg_s"),
                    "velocity and acceleration must be > 0".into(),
                );
            }
            if !(a.settle_window_as > 0.0) {
                return err(k("settle_window_as"), "must be > 0".into());
            }
            if a.park_deg < a.min_deg || a.park_deg > a.max_deg {
                return err(
                    k("park_deg"),
                    format!(
                        "{} is outside the axis limits [{}, {}]",
                        a.park_deg, a.min_deg, a.max_deg
                    ),
                );
            }
        }
        let p = &self.plan;
        let pitch = &self.axes.star_pitch;
        if !(p.pitch_step_deg > 0.0) || !(p.pitch_from_deg < p.pitch_to_deg) {
            return err(
                "plan.pitch_step_deg".into(),
                "the pitch sweep needs from < to and a step > 0".into(),
            );
        }
        for (key, v) in [
            ("plan.pitch_from_deg", p.pitch_from_deg),
            ("plan.pitch_to_deg", p.pitch_to_deg),
        ] {
            if v < pitch.min_deg || v > pitch.max_deg {
                return err(
                    key.into(),
                    format!(
                        "{v}° is outside the star_pitch axis limits [{}, {}]: narrow the sweep or widen the axis limits if the gimbal allows it",
                        pitch.min_deg, pitch.max_deg
                    ),
                );
            }
        }
        if p.pitch_from_deg.abs() >= 90.0 || p.pitch_to_deg.abs() >= 90.0 {
            return err(
                "plan.pitch_to_deg".into(),
                "the pitch sweep must stay inside (-90°, 90°)".into(),
            );
        }
        if !(p.azimuth_step_deg > 0.0)
            || (360.0 / p.azimuth_step_deg).fract().abs() > 1e-9
            || 360.0 / p.azimuth_step_deg < 6.0
        {
            return err(
                "plan.azimuth_step_deg".into(),
                "must divide 360° into at least 6 positions (15° to 30° avoids aliasing, error-model §8.1)".into(),
            );
        }
        for (name, a) in [
            ("ins_azimuth", &self.axes.ins_azimuth),
            ("star_azimuth", &self.axes.star_azimuth),
        ] {
            if a.min_deg > 0.0 || a.max_deg < 360.0 - p.azimuth_step_deg {
                return err(
                    format!("axes.{name}.max_deg"),
                    format!(
                        "the azimuth sweep needs 0 … {}° within the axis limits",
                        360.0 - p.azimuth_step_deg
                    ),
                );
            }
        }
        if p.pitch_reversal && self.axes.star_azimuth.max_deg < 180.0 {
            return err(
                "plan.pitch_reversal".into(),
                "the reversal needs the star azimuth at 180°".into(),
            );
        }
        if p.sets == 0 || p.alignment_attempts == 0 {
            return err(
                "plan.sets".into(),
                "sets and alignment_attempts must be ≥ 1".into(),
            );
        }
        if !(p.outlier_sigmas >= 3.0) {
            return err(
                "plan.outlier_sigmas".into(),
                "must be ≥ 3 (a smaller rule rejects good readings)".into(),
            );
        }
        let l = &self.limits;
        for (key, v) in [
            ("ins_heading_as", l.ins_heading_as),
            ("ins_level_as", l.ins_level_as),
            ("eps_beta_max_as", l.eps_beta_max_as),
            ("eps_gamma_max_as", l.eps_gamma_max_as),
            ("eps_theta_max_as", l.eps_theta_max_as),
            ("tilt_sigma_max_as", l.tilt_sigma_max_as),
            ("fit_rms_max_as", l.fit_rms_max_as),
            ("return_to_zero_as", l.return_to_zero_as),
            ("predicted_heading_as", l.predicted_heading_as),
            ("predicted_level_as", l.predicted_level_as),
            ("calib_repeat_as", l.calib_repeat_as),
        ] {
            if !(v > 0.0) || !v.is_finite() {
                return err(
                    format!("limits.{key}"),
                    format!("{v} is not a possible limit: give a positive number"),
                );
            }
        }
        decision::validate(self)?;
        match (&self.sim, self.backend) {
            (None, Backend::Sim) => {
                return err(
                    "backend".into(),
                    "backend = \"sim\" needs a [sim] table (the truth of the simulated bench)"
                        .into(),
                );
            }
            (Some(s), _) => {
                if !(s.time_scale >= 1.0) {
                    return err(
                        "sim.time_scale".into(),
                        "must be ≥ 1 (simulated motion runs this many times faster)".into(),
                    );
                }
                if !(s.noise_as >= 0.0) || !(s.operator_sigma_as >= 0.0) {
                    return err("sim.noise_as".into(), "noise figures must be ≥ 0".into());
                }
                if let Some(f) = &s.fault {
                    match f.kind {
                        SimFaultKind::TheodoliteSilent
                            if !f
                                .instrument
                                .as_ref()
                                .is_some_and(|i| self.theodolites.contains_key(i)) =>
                        {
                            return err(
                                "sim.fault.instrument".into(),
                                "name one of the configured theodolites".into(),
                            );
                        }
                        SimFaultKind::DriveFault | SimFaultKind::HeartbeatLoss
                            if f.axis.is_none() =>
                        {
                            return err(
                                "sim.fault.axis".into(),
                                "name an axis: ins_azimuth, star_azimuth or star_pitch".into(),
                            );
                        }
                        _ => {}
                    }
                }
            }
            _ => {}
        }
        self.results.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DEFAULT: &str = include_str!("../../bench-configs/default.toml");

    #[test]
    fn shipped_configs_are_valid() {
        for (name, text) in [
            ("default.toml", DEFAULT),
            (
                "out-of-spec.toml",
                include_str!("../../bench-configs/out-of-spec.toml"),
            ),
            (
                "paper-section5.toml",
                include_str!("../../bench-configs/paper-section5.toml"),
            ),
            (
                "real-bench-template.toml",
                include_str!("../../bench-configs/real-bench-template.toml"),
            ),
        ] {
            BenchConfig::from_toml(text, name).unwrap_or_else(|e| panic!("{e}"));
        }
    }

    #[test]
    fn unknown_key_names_line_and_column() {
        let text = DEFAULT.replacen("[plan]", "[plan]\nsetz = 3", 1);
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        let line = text.lines().position(|l| l.starts_with("setz")).unwrap() + 1;
        assert!(e.starts_with(&format!("x.toml:{line}:1:")), "{e}");
        assert!(e.contains("setz"), "{e}");
    }

    #[test]
    fn sweep_outside_axis_limits_is_located() {
        let text = DEFAULT.replacen("pitch_to_deg = 80.0", "pitch_to_deg = 86.0", 1);
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        let line = text
            .lines()
            .position(|l| l.starts_with("pitch_to_deg"))
            .unwrap()
            + 1;
        assert!(e.starts_with(&format!("x.toml:{line}:16:")), "{e}");
        assert!(e.contains("outside the star_pitch axis limits"), "{e}");
    }

    #[test]
    fn impossible_limit_and_wrong_type_are_located() {
        let text = DEFAULT.replacen("fit_rms_max_as = 2.0", "fit_rms_max_as = -1.0", 1);
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("limits.fit_rms_max_as"), "{e}");
        let line = text
            .lines()
            .position(|l| l.starts_with("fit_rms_max_as"))
            .unwrap()
            + 1;
        assert!(e.starts_with(&format!("x.toml:{line}:")), "{e}");
        let text = DEFAULT.replacen("sets = 2", "sets = \"two\"", 1);
        let e = BenchConfig::from_toml(&text, "x.toml")
            .unwrap_err()
            .to_string();
        let line = text.lines().position(|l| l.starts_with("sets")).unwrap() + 1;
        assert!(e.starts_with(&format!("x.toml:{line}:8:")), "{e}");
    }

    #[test]
    fn plans_go_forward_then_back() {
        let p = Plan::default();
        let az = p.azimuth_stations_deg();
        assert_eq!(az.len(), 48);
        assert_eq!((az[0], az[23], az[24], az[47]), (0.0, 345.0, 345.0, 0.0));
        let th = p.pitch_stations_deg();
        assert_eq!(th.len(), 34);
        assert_eq!((th[0], th[16], th[33]), (-80.0, 80.0, -80.0));
    }
}
