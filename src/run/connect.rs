//! The one place that maps the bench configuration onto the drivers: the theodolite client
//! options, the CAN link (transport, bit rate, the SLCAN adapter's serial speed), the master's SDO
//! and heartbeat timeouts. `run`, `sweep` and `probe` all open their devices through it, on the
//! real bench and on the simulated one (which only substitutes the paths of its devices).

use std::time::Duration;

use crate::can::BusError;
use crate::can::slcan::{Bitrate, SlcanBus};
use crate::canopen::master::{Master, MasterConfig, MasterTasks};
use crate::config::{BenchConfig, CanConfig, CanTransport, TheodoliteConfig};
use crate::geocom::ClientOptions;
use crate::procedure::bench::{BenchError, StopKind};
use crate::run::guard::DriveError;

/// Serial speed of an SLCAN adapter when the configuration names none (USB adapters ignore it).
pub const DEFAULT_SLCAN_SERIAL_BAUD: u32 = 115_200;

/// The GeoCOM client options of a configured theodolite.
pub fn client_options(t: &TheodoliteConfig) -> ClientOptions {
    ClientOptions {
        timeout: Duration::from_millis(t.timeout_ms),
        motion_timeout: Duration::from_millis(t.positioning_timeout_ms),
        retries: t.retries,
        crc: t.crc,
        ..ClientOptions::default()
    }
}

/// The gimbal driver's configuration of an axis from the bench configuration.
pub fn gimbal_axis(name: &str, a: &crate::config::AxisConfig) -> crate::gimbal::AxisConfig {
    let per_deg = a.shaft_counts_per_rev() / 360.0;
    crate::gimbal::AxisConfig {
        name: name.to_string(),
        node_id: a.node_id,
        counts_per_rev: f64::from(a.counts_per_rev),
        gear_ratio: a.gear_ratio,
        direction: a.direction,
        zero_offset_deg: -(a.zero_offset_counts as f64) / per_deg * f64::from(a.direction),
        min_deg: Some(a.min_deg),
        max_deg: Some(a.max_deg),
        velocity_dps: a.velocity_deg_s,
        acceleration_dps2: a.accel_deg_s2,
        position_window_counts: ((a.settle_window_as / 3600.0) * per_deg).max(1.0) as u32,
        settle_window_deg: a.settle_window_as / 3600.0,
        settle_dwell_ms: a.settle_dwell_ms,
        expect_serial: a.serial,
        expect_device_name: a.device_name.clone(),
        ..crate::gimbal::AxisConfig::ins_azimuth()
    }
}

/// The gimbal configuration of a bench.
pub fn gimbal_config(cfg: &BenchConfig) -> crate::gimbal::GimbalConfig {
    let a = &cfg.axes;
    crate::gimbal::GimbalConfig {
        ins_azimuth: gimbal_axis("ins_azimuth", &a.ins_azimuth),
        star_azimuth: gimbal_axis("star_azimuth", &a.star_azimuth),
        star_pitch: gimbal_axis("star_pitch", &a.star_pitch),
        park_deg: [
            a.ins_azimuth.park_deg,
            a.star_azimuth.park_deg,
            a.star_pitch.park_deg,
        ],
        plan_deg: crate::config::validate::planned_targets(cfg),
    }
}

/// The CANopen master settings of the configured CAN link.
pub fn master_config(can: &CanConfig) -> MasterConfig {
    MasterConfig {
        sdo_timeout: Duration::from_millis(can.sdo_timeout_ms),
        heartbeat_timeout: Duration::from_millis(can.heartbeat_timeout_ms),
        ..MasterConfig::default()
    }
}

/// Why the bench could not be connected. Each variant says which device and what to check.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConnectError {
    /// The simulated devices could not be started.
    #[error("cannot start the simulated bench: {0}")]
    Sim(#[from] crate::simbench::devices::StartError),
    /// A theodolite could not be opened or did not identify itself.
    #[error("theodolite {name} on {port}: {}{source} ({})", if *.identify { "identify failed: " } else { "" }, port_hint(.port))]
    Theodolite {
        /// Its name in the configuration.
        name: String,
        /// The port or address.
        port: String,
        /// The port opened, the identification failed.
        identify: bool,
        /// The driver's error.
        source: crate::geocom::Error,
    },
    /// The instrument on the port is not the one the configuration names.
    #[error(
        "theodolite {name} on {port} reports {what} {found:?}, the configuration expects {expected:?}: check which instrument is on which port (or the serial in the configuration)"
    )]
    WrongInstrument {
        /// Its name in the configuration.
        name: String,
        /// The port or address.
        port: String,
        /// Which identity field.
        what: &'static str,
        /// Configured.
        expected: String,
        /// Reported.
        found: String,
    },
    /// The configured CAN bit rate is not one an SLCAN adapter has.
    #[error(
        "CAN bitrate {0} is not one an SLCAN adapter can be set to: use one of {rates} (the drives' rate)",
        rates = Bitrate::list()
    )]
    SlcanBitrate(u32),
    /// `can.port` is missing.
    #[error("can.port: the SLCAN adapter's serial port is not configured")]
    NoSlcanPort,
    /// `can.interface` is missing.
    #[error("can.interface: the SocketCAN interface is not configured")]
    NoInterface,
    /// The SLCAN adapter's serial port could not be opened.
    #[error(
        "CAN adapter on {port}: {source} (check the USB cable and the port; `shaftcal ports` lists them)"
    )]
    SlcanPort {
        /// The port.
        port: String,
        /// Why.
        source: tokio_serial::Error,
    },
    /// The SLCAN adapter did not take its set-up.
    #[error(
        "CAN adapter on {port}: {source} (is it an SLCAN adapter, at the configured serial speed?)"
    )]
    Slcan {
        /// The port.
        port: String,
        /// Why.
        source: BusError,
    },
    /// The SocketCAN interface runs at another bit rate than the configured one.
    #[error(
        "SocketCAN interface {interface} runs at {actual} bit/s, the configuration says {configured} bit/s: set can.bitrate = {actual} if the drives run at it, else sudo ip link set {interface} down && sudo ip link set {interface} up type can bitrate {configured}"
    )]
    SocketcanBitrate {
        /// The interface.
        interface: String,
        /// `can.bitrate`.
        configured: u32,
        /// What the interface reports.
        actual: u32,
    },
    /// The SocketCAN interface could not be opened.
    #[error(
        "SocketCAN interface {interface}: {source} (is it up? sudo ip link set {interface} up type can bitrate {bitrate})"
    )]
    Socketcan {
        /// The interface.
        interface: String,
        /// The configured bit rate (for the hint).
        bitrate: u32,
        /// Why.
        source: std::io::Error,
    },
    /// The drives could not be connected.
    #[error("gimbal: {0}")]
    Gimbal(#[from] DriveError),
    /// The run log's channels could not be opened.
    #[error("the run log: {0}")]
    Record(#[from] crate::record::RecordError),
}

fn port_hint(port: &str) -> &'static str {
    match crate::geocom::port::Address::parse(port) {
        Ok(crate::geocom::port::Address::Tcp { .. }) => {
            "check the serial-device server, its network and its serial settings"
        }
        _ => "check the cable, the port and the baud rate",
    }
}

impl ConnectError {
    /// The stable kind of a run stopped by this error.
    pub fn stop_kind(&self) -> StopKind {
        match self {
            ConnectError::Theodolite { source, .. } => source.stop_kind(),
            ConnectError::Gimbal(e) => e.stop_kind(),
            ConnectError::Record(_) => StopKind::LogFailed,
            ConnectError::Sim(_)
            | ConnectError::WrongInstrument { .. }
            | ConnectError::SlcanBitrate(_)
            | ConnectError::NoSlcanPort
            | ConnectError::NoInterface
            | ConnectError::SlcanPort { .. }
            | ConnectError::Slcan { .. }
            | ConnectError::Socketcan { .. }
            | ConnectError::SocketcanBitrate { .. } => StopKind::ConnectFailed,
        }
    }
}

impl From<ConnectError> for BenchError {
    fn from(e: ConnectError) -> Self {
        BenchError::Connect {
            kind: e.stop_kind(),
            source: Box::new(e),
        }
    }
}

/// Whether the instrument that identified itself as `info` on `port` is the one configured as
/// `name` (`serial`, `model`).
pub fn check_instrument(
    name: &str,
    port: &str,
    t: &TheodoliteConfig,
    info: &crate::geocom::InstrumentInfo,
) -> Result<(), ConnectError> {
    let wrong = |what, expected: String, found: String| ConnectError::WrongInstrument {
        name: name.to_string(),
        port: port.to_string(),
        what,
        expected,
        found,
    };
    if let Some(want) = t.serial.filter(|w| *w != info.serial) {
        return Err(wrong(
            "serial number",
            want.to_string(),
            info.serial.to_string(),
        ));
    }
    if let Some(want) = t.model.as_ref().filter(|w| **w != info.name) {
        return Err(wrong("name", want.clone(), info.name.clone()));
    }
    Ok(())
}

/// The SLCAN `Sn` rate of a bit rate.
pub fn slcan_bitrate(bps: u32) -> Result<Bitrate, ConnectError> {
    Bitrate::from_bps(bps).ok_or(ConnectError::SlcanBitrate(bps))
}

/// Where the CAN link is, for messages and the log.
pub fn can_link_name(cfg: &BenchConfig, slcan_path: Option<&str>) -> String {
    match cfg.can.transport {
        CanTransport::Slcan => format!(
            "SLCAN adapter on {}",
            slcan_path
                .map(str::to_string)
                .or_else(|| cfg.can.port.clone())
                .unwrap_or_default()
        ),
        CanTransport::Socketcan => format!(
            "SocketCAN {}",
            cfg.can.interface.clone().unwrap_or_default()
        ),
    }
}

/// Open the configured CAN link and start the master on it. `slcan_path` overrides the
/// configured adapter port (the simulated bench's pseudo-terminal).
pub async fn open_can(
    cfg: &BenchConfig,
    slcan_path: Option<&str>,
) -> Result<(Master, MasterTasks), ConnectError> {
    let master_cfg = master_config(&cfg.can);
    match cfg.can.transport {
        CanTransport::Slcan => {
            let bitrate = slcan_bitrate(cfg.can.bitrate)?;
            let port = slcan_path
                .map(str::to_string)
                .or_else(|| cfg.can.port.clone())
                .ok_or(ConnectError::NoSlcanPort)?;
            let baud = cfg.can.serial_baud.unwrap_or(DEFAULT_SLCAN_SERIAL_BAUD);
            use tokio_serial::SerialPortBuilderExt as _;
            let serial = match tokio_serial::new(&port, baud).open_native_async() {
                Ok(s) => s,
                Err(source) => return Err(ConnectError::SlcanPort { port, source }),
            };
            let bus = match SlcanBus::open(serial, bitrate).await {
                Ok(b) => b,
                Err(source) => return Err(ConnectError::Slcan { port, source }),
            };
            Ok(Master::start(bus, master_cfg))
        }
        CanTransport::Socketcan => {
            let interface = cfg.can.interface.clone().ok_or(ConnectError::NoInterface)?;
            // The interface's rate is set with `ip link`; a virtual interface has none.
            match crate::can::socketcan::bitrate(&interface) {
                Ok(Some(actual)) if actual != cfg.can.bitrate => {
                    return Err(ConnectError::SocketcanBitrate {
                        interface,
                        configured: cfg.can.bitrate,
                        actual,
                    });
                }
                Ok(Some(actual)) => {
                    tracing::info!(%interface, bitrate = actual, "SocketCAN bit rate")
                }
                Ok(None) => {
                    tracing::info!(%interface, "SocketCAN interface without a bit rate (virtual)")
                }
                Err(e) => {
                    tracing::warn!(%interface, error = %e, "cannot read the SocketCAN bit rate")
                }
            }
            let bus = crate::can::socketcan::SocketCanBus::open(&interface).map_err(|source| {
                ConnectError::Socketcan {
                    interface: interface.clone(),
                    bitrate: cfg.can.bitrate,
                    source,
                }
            })?;
            Ok(Master::start(bus, master_cfg))
        }
    }
}
