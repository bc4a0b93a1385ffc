//! Starting the simulated devices of a bench configuration: one simulated GeoCOM theodolite per
//! configured instrument on its own pseudo-terminal (and, for `sim serve --tcp`, on a TCP port
//! too), and the three simulated CiA 402 drives behind an emulated SLCAN adapter on another
//! pseudo-terminal or on a SocketCAN interface, or no drives at all (`sim serve --can none`:
//! drives of another implementation turn the shafts and report them on the control channel).
//! All of them run on one simulated clock. Used by `shaftcal run` (backend "sim") and
//! `shaftcal sim serve`.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::{BusConfig, DriveConfig, DriveControl};
use shaftcal_sim::clock::SimClock;
use shaftcal_sim::geocom::{
    Identity, PtyServer, SimTheodolite, TcpServer, TheodoliteConfig, bind_tcp, serve_pty_with,
};
use shaftcal_sim::slcan;

use super::world::World;
use crate::config::{AxisConfig, BenchConfig};

/// Where the simulated drives are on the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CanEndpoint {
    /// Behind an emulated SLCAN adapter on this pseudo-terminal.
    Slcan(PathBuf),
    /// On this SocketCAN interface.
    SocketCan(String),
}

/// Where `sim serve` puts the simulated drives.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum DriveTransport {
    /// Behind an emulated SLCAN adapter on a pseudo-terminal.
    #[default]
    Slcan,
    /// On this SocketCAN interface.
    SocketCan(String),
    /// No simulated drives: the shafts are turned by drives of another implementation, which
    /// report their angles with the control channel's `set_shafts`.
    External,
}

/// How the simulated devices are reached.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DeviceOptions {
    /// Also serve each theodolite on TCP: port 0 picks free ports, any other port is the first of
    /// consecutive ports in the order of the theodolites' names.
    pub tcp: Option<SocketAddr>,
    /// Where the drives are.
    pub drives: DriveTransport,
}

/// The running simulated drives.
#[derive(Debug)]
pub struct SimCan {
    /// Where they are.
    pub endpoint: CanEndpoint,
    /// Fault injection and status.
    pub control: DriveControl,
    tasks: Vec<tokio::task::AbortHandle>,
}

/// The running simulated devices.
pub struct SimDevices {
    /// The simulated world they share.
    pub world: Arc<Mutex<World>>,
    /// The true shaft angles.
    pub shafts: ShaftState,
    /// The simulated clock of every device.
    pub clock: SimClock,
    /// Theodolites by name, on their pseudo-terminals.
    pub theodolites: BTreeMap<String, PtyServer>,
    /// Theodolites by name, on TCP (with [`DeviceOptions::tcp`]).
    pub tcp: BTreeMap<String, TcpServer>,
    /// The simulated drives (`None`: the drives are external, [`DriveTransport::External`]).
    pub can: Option<SimCan>,
}

/// Why the simulated devices could not start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// No pseudo-terminal.
    #[error(
        "cannot open a pseudo-terminal for the simulated devices: {0} (is /dev/ptmx there and devpts mounted?)"
    )]
    Pty(#[source] std::io::Error),
    /// The TCP port is taken or not ours.
    #[error(
        "cannot serve theodolite {name} on TCP {addr}: {source} (choose another port, or port 0 for free ones)"
    )]
    Tcp {
        /// The theodolite.
        name: String,
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The SocketCAN interface is missing or down.
    #[error(
        "cannot open SocketCAN interface {iface}: {source} (is it up? sudo ip link add dev {iface} type vcan && sudo ip link set {iface} up)"
    )]
    SocketCan {
        /// The interface.
        iface: String,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl SimDevices {
    /// The SLCAN adapter's pseudo-terminal, if the drives are behind one.
    pub fn slcan_path(&self) -> Option<&std::path::Path> {
        match self.can.as_ref().map(|c| &c.endpoint) {
            Some(CanEndpoint::Slcan(p)) => Some(p),
            Some(CanEndpoint::SocketCan(_)) | None => None,
        }
    }

    /// The instruments by name.
    pub fn instruments(&self) -> BTreeMap<String, SimTheodolite> {
        self.theodolites
            .iter()
            .map(|(k, v)| (k.clone(), v.theodolite.clone()))
            .collect()
    }

    /// The endpoints other programs open, as `shaftcal sim serve` prints them.
    pub fn paths_json(&self) -> serde_json::Value {
        let t: serde_json::Map<String, serde_json::Value> = self
            .theodolites
            .iter()
            .map(|(k, v)| (k.clone(), v.path.display().to_string().into()))
            .collect();
        let tcp: serde_json::Map<String, serde_json::Value> = self
            .tcp
            .iter()
            .map(|(k, v)| (k.clone(), v.addr.to_string().into()))
            .collect();
        let can = match self.can.as_ref().map(|c| &c.endpoint) {
            Some(CanEndpoint::Slcan(p)) => serde_json::json!({ "slcan": p.display().to_string() }),
            Some(CanEndpoint::SocketCan(i)) => serde_json::json!({ "socketcan": i }),
            None => serde_json::json!({ "external": true }),
        };
        serde_json::json!({ "theodolites": t, "tcp": tcp, "can": can })
    }

    /// Stop every device task.
    pub fn stop(self) {
        for t in self.theodolites.into_values() {
            t.task.abort();
        }
        for t in self.tcp.into_values() {
            t.task.abort();
        }
        for t in self.can.into_iter().flat_map(|c| c.tasks) {
            t.abort();
        }
    }
}

fn drive(shaft: ShaftId, a: &AxisConfig, name: &str, time_scale: f64, serial: u32) -> DriveConfig {
    let mut d = match shaft {
        ShaftId::InsAzimuth => DriveConfig::ins_azimuth(),
        ShaftId::StarAzimuth => DriveConfig::star_azimuth(),
        ShaftId::StarPitch => DriveConfig::star_pitch(),
    };
    let per_rev = a.shaft_counts_per_rev();
    let per_deg = per_rev / 360.0;
    d.node_id = a.node_id;
    d.device_name = name.to_string();
    d.serial = serial;
    d.counts_per_rev = per_rev.round() as u32;
    d.direction = a.direction;
    d.zero_offset = a.zero_offset_counts as i32;
    // The drive's own software limits sit a degree outside the configured ones.
    d.soft_limits = (
        ((a.min_deg - 1.0) * per_deg) as i32,
        ((a.max_deg + 1.0) * per_deg) as i32,
    );
    d.max_velocity = 2.0 * a.velocity_deg_s * per_deg;
    d.profile_velocity = a.velocity_deg_s * per_deg;
    d.profile_acceleration = a.accel_deg_s2 * per_deg;
    d.following_window = (1.0 * per_deg) as u32;
    d.time_scale = time_scale;
    d
}

/// Start the simulated devices of `cfg` on pseudo-terminals. Must be called inside a tokio
/// runtime.
pub fn start(cfg: &BenchConfig) -> Result<SimDevices, StartError> {
    let parts = Parts::new(cfg);
    let (path, h) =
        slcan::serve_pty_with_clock(parts.bus.clone(), parts.shafts.clone(), parts.clock.clone())
            .map_err(StartError::Pty)?;
    parts.on_ptys(Some(SimCan {
        endpoint: CanEndpoint::Slcan(path),
        control: h.control,
        tasks: vec![h.task.abort_handle()],
    }))
}

/// Start the simulated devices of `cfg` reachable as `opts` says (`shaftcal sim serve`).
pub async fn start_with(cfg: &BenchConfig, opts: &DeviceOptions) -> Result<SimDevices, StartError> {
    let mut devices = match &opts.drives {
        DriveTransport::Slcan => start(cfg)?,
        DriveTransport::External => Parts::new(cfg).on_ptys(None)?,
        DriveTransport::SocketCan(iface) => {
            let parts = Parts::new(cfg);
            let sock = crate::can::socketcan::SocketCanBus::open(iface).map_err(|source| {
                StartError::SocketCan {
                    iface: iface.clone(),
                    source,
                }
            })?;
            let (link, control, drives) = shaftcal_sim::canopen::spawn_drives_with_clock(
                parts.bus.clone(),
                parts.shafts.clone(),
                parts.clock.clone(),
            );
            let bridge = crate::can::sim::attach(sock, link);
            parts.on_ptys(Some(SimCan {
                endpoint: CanEndpoint::SocketCan(iface.clone()),
                control,
                tasks: vec![drives.abort_handle(), bridge.abort_handle()],
            }))?
        }
    };
    if let Some(base) = opts.tcp {
        for (k, (name, pty)) in devices.theodolites.iter().enumerate() {
            let mut addr = base;
            if base.port() != 0 {
                let port = u16::try_from(usize::from(base.port()) + k).unwrap_or(0);
                addr.set_port(port);
            }
            let server = bind_tcp(addr, pty.theodolite.clone())
                .await
                .map_err(|source| StartError::Tcp {
                    name: name.clone(),
                    addr,
                    source,
                })?;
            devices.tcp.insert(name.clone(), server);
        }
    }
    Ok(devices)
}

/// The simulated devices before any transport: the world, the clock, the theodolites and the
/// drives' configuration. On pseudo-terminals ([`start`]) or in memory
/// ([`super::memory::start`]).
pub(super) struct Parts {
    pub(super) world: World,
    pub(super) shafts: ShaftState,
    pub(super) clock: SimClock,
    pub(super) theodolites: BTreeMap<String, SimTheodolite>,
    pub(super) bus: BusConfig,
}

impl Parts {
    pub(super) fn new(cfg: &BenchConfig) -> Self {
        let sim = cfg.sim.clone().unwrap_or_default();
        let world = World::new(cfg);
        let shafts = ShaftState::default();
        let clock = SimClock::new();
        let scale = sim.time_scale.max(1.0);
        let mut theodolites = BTreeMap::new();
        for (k, (name, t)) in cfg.theodolites.iter().enumerate() {
            let errors = world.instruments.get(name).cloned().unwrap_or_default();
            let mut base = TheodoliteConfig::default();
            if sim.paced {
                // The configured instrument: a face change (180° at the slew rate, then the
                // settling) takes `face_change_s`, an angle measurement `measure_s`.
                let turn = t.face_change_s - base.settle_time;
                if turn > 0.0 {
                    base.slew_rate = std::f64::consts::PI / turn;
                }
                base.measure_time = t.measure_s;
            }
            let tc = TheodoliteConfig {
                identity: Identity {
                    serial: 362_514 + k as u32,
                    ..Identity::default()
                },
                motorized: t.motorized,
                crc_supported: true,
                errors,
                seed: sim.seed.wrapping_mul(1000) + k as u64,
                // Positioning and settling in simulated time, scaled like the drives.
                slew_rate: base.slew_rate * scale,
                settle_time: base.settle_time / scale,
                measure_time: base.measure_time / scale,
                wire_baud: Some(t.baud),
                ..base
            };
            let t = SimTheodolite::with_clock(tc, shafts.clone(), clock.clone());
            theodolites.insert(name.clone(), t);
        }
        let a = &cfg.axes;
        let bus = BusConfig {
            drives: vec![
                drive(
                    ShaftId::InsAzimuth,
                    &a.ins_azimuth,
                    "SimGimbal-INS-Azimuth",
                    scale,
                    0x5100_0001,
                ),
                drive(
                    ShaftId::StarAzimuth,
                    &a.star_azimuth,
                    "SimGimbal-Star-Azimuth",
                    scale,
                    0x5100_0002,
                ),
                drive(
                    ShaftId::StarPitch,
                    &a.star_pitch,
                    "SimGimbal-Star-Pitch",
                    scale,
                    0x5100_0003,
                ),
            ],
            tick_ms: 1.0,
        };
        Parts {
            world,
            shafts,
            clock,
            theodolites,
            bus,
        }
    }

    /// Each theodolite on its own pseudo-terminal, the drives on `can`.
    fn on_ptys(self, can: Option<SimCan>) -> Result<SimDevices, StartError> {
        let mut theodolites = BTreeMap::new();
        for (name, t) in self.theodolites {
            theodolites.insert(name, serve_pty_with(t).map_err(StartError::Pty)?);
        }
        Ok(SimDevices {
            world: Arc::new(Mutex::new(self.world)),
            shafts: self.shafts,
            clock: self.clock,
            theodolites,
            tcp: BTreeMap::new(),
            can,
        })
    }
}
