//! The one place that maps the bench configuration onto the drivers: the theodolite client
//! options, the CAN link (transport, bit rate, the SLCAN adapter's serial speed), the master's SDO
//! and heartbeat timeouts. `run`, `sweep` and `probe` all open their devices through it, on the
//! real bench and on the simulated one (which only substitutes the paths of its devices).

use std::time::Duration;

use crate::can::slcan::{Bitrate, SlcanBus};
use crate::canopen::master::{Master, MasterConfig, MasterTasks};
use crate::config::{BenchConfig, CanConfig, CanTransport, TheodoliteConfig};
use crate::geocom::ClientOptions;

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

/// The CANopen master settings of the configured CAN link.
pub fn master_config(can: &CanConfig) -> MasterConfig {
    MasterConfig {
        sdo_timeout: Duration::from_millis(can.sdo_timeout_ms),
        heartbeat_timeout: Duration::from_millis(can.heartbeat_timeout_ms),
        ..MasterConfig::default()
    }
}

/// The SLCAN `Sn` rate of a bit rate, or what to write instead.
pub fn slcan_bitrate(bps: u32) -> Result<Bitrate, String> {
    Bitrate::from_bps(bps).ok_or_else(|| {
        format!(
            "CAN bitrate {bps} is not one an SLCAN adapter can be set to: use 10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000 or 1000000 (the drives' rate)"
        )
    })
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
) -> Result<(Master, MasterTasks), String> {
    let master_cfg = master_config(&cfg.can);
    match cfg.can.transport {
        CanTransport::Slcan => {
            let bitrate = slcan_bitrate(cfg.can.bitrate)?;
            let port = slcan_path
                .map(str::to_string)
                .or_else(|| cfg.can.port.clone())
                .ok_or("can.port: the SLCAN adapter's serial port is not configured")?;
            let baud = cfg.can.serial_baud.unwrap_or(DEFAULT_SLCAN_SERIAL_BAUD);
            use tokio_serial::SerialPortBuilderExt as _;
            let serial = tokio_serial::new(&port, baud)
                .open_native_async()
                .map_err(|e| {
                    format!("CAN adapter on {port}: {e} (check the USB cable and the port; `shaftcal ports` lists them)")
                })?;
            let bus = SlcanBus::open(serial, bitrate)
                .await
                .map_err(|e| format!("CAN adapter on {port}: {e}"))?;
            Ok(Master::start(bus, master_cfg))
        }
        CanTransport::Socketcan => {
            let ifname = cfg
                .can
                .interface
                .clone()
                .ok_or("can.interface: the SocketCAN interface is not configured")?;
            let bus = crate::can::socketcan::SocketCanBus::open(&ifname).map_err(|e| {
                format!(
                    "SocketCAN interface {ifname}: {e} (is it up? sudo ip link set {ifname} up type can bitrate {})",
                    cfg.can.bitrate
                )
            })?;
            Ok(Master::start(bus, master_cfg))
        }
    }
}
