//! Where a run's devices are, chosen by `backend` (and, for the simulated bench, by
//! `[sim] transport`): the configured ports and a person at the bench ([`Hardware`]), the
//! simulated bench on pseudo-terminals ([`SimDevices`]) or inside the run's process
//! ([`MemDevices`]). Everything else of a run (the drivers, the drive guard, the bench, the
//! procedure) is the same for all three.

use std::collections::BTreeMap;

use futures::FutureExt as _;
use futures::future::BoxFuture;
use shaftcal_sim::bench::ShaftId;
use shaftcal_sim::canopen::DriveControl;
use shaftcal_sim::geocom::SimTheodolite;
use tokio::io::{AsyncRead, AsyncWrite};

use super::connect::{
    ConnectError, can_link_name, client_options, gimbal_config, master_config, open_can,
};
use super::progress::ConsoleOperator;
use crate::canopen::master::{Master, MasterTasks};
use crate::config::{Backend, BenchConfig, SimFaultKind, SimTransport, TheodoliteConfig};
use crate::geocom::Port;
use crate::gimbal::GimbalConfig;
use crate::hil::Operator;
use crate::simbench::devices::{self, SimDevices};
use crate::simbench::fault::{PendingFault, Planned};
use crate::simbench::memory::{self, MemDevices};
use crate::simbench::operator::SimOperator;

/// A byte stream to a theodolite: a serial port, a TCP connection or an in-memory pipe.
pub trait TheodoliteStream: AsyncRead + AsyncWrite + Unpin + Send {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send> TheodoliteStream for T {}

/// The link a run's GeoCOM clients talk over.
pub type TheodoliteLink = Box<dyn TheodoliteStream>;

/// A bench's device connections and its operator.
pub trait Devices: Send {
    /// Where theodolite `name` is, as the log records it.
    fn theodolite_address(&self, name: &str, t: &TheodoliteConfig) -> String;
    /// Open the link to theodolite `name` (before any GeoCOM is spoken on it); by default the
    /// serial port or TCP address [`Devices::theodolite_address`] names.
    fn open_theodolite<'a>(
        &'a self,
        name: &'a str,
        t: &'a TheodoliteConfig,
    ) -> BoxFuture<'a, Result<TheodoliteLink, crate::geocom::Error>> {
        open_port(self.theodolite_address(name, t), t).boxed()
    }
    /// The CAN link, as a report names it.
    fn can_link_name(&self, cfg: &BenchConfig) -> String {
        can_link_name(cfg, None)
    }
    /// Open the CAN link and start the CANopen master on it.
    fn open_can<'a>(
        &'a self,
        cfg: &'a BenchConfig,
    ) -> BoxFuture<'a, Result<(Master, MasterTasks), ConnectError>>;
    /// The gimbal's configuration as the drives get it.
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig;
    /// The fault to inject into the motion, after how many moves (`[sim.fault]`).
    fn fault(&self, cfg: &BenchConfig) -> Option<Planned>;
    /// Who does the operator's tasks.
    fn operator(&self, cfg: &BenchConfig) -> Box<dyn Operator>;
    /// Stop what was started for the run (after the teardown).
    fn stop(self: Box<Self>);
}

/// The devices of `cfg`'s backend (starting the simulated ones).
pub fn open(cfg: &BenchConfig) -> Result<Box<dyn Devices>, ConnectError> {
    let transport = cfg.sim.as_ref().map(|s| s.transport).unwrap_or_default();
    Ok(match (cfg.backend, transport) {
        (Backend::Hardware, _) => Box::new(Hardware),
        (Backend::Sim, SimTransport::Pty) => Box::new(devices::start(cfg)?),
        (Backend::Sim, SimTransport::Memory) => Box::new(memory::start(cfg)),
    })
}

/// Open the serial port or TCP address `port` of a theodolite.
async fn open_port(
    port: String,
    t: &TheodoliteConfig,
) -> Result<TheodoliteLink, crate::geocom::Error> {
    let p = Port::open(&port, t.baud, client_options(t).timeout).await?;
    Ok(Box::new(p))
}

/// The real bench: the configured ports, a person at the console, no faults but its own.
pub struct Hardware;

impl Devices for Hardware {
    fn theodolite_address(&self, _name: &str, t: &TheodoliteConfig) -> String {
        t.port.clone().unwrap_or_default()
    }
    fn open_can<'a>(
        &'a self,
        cfg: &'a BenchConfig,
    ) -> BoxFuture<'a, Result<(Master, MasterTasks), ConnectError>> {
        open_can(cfg, None).boxed()
    }
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig {
        gimbal_config(cfg)
    }
    fn fault(&self, _cfg: &BenchConfig) -> Option<Planned> {
        None
    }
    fn operator(&self, _cfg: &BenchConfig) -> Box<dyn Operator> {
        Box::new(ConsoleOperator)
    }
    fn stop(self: Box<Self>) {}
}

impl Devices for SimDevices {
    fn theodolite_address(&self, name: &str, _t: &TheodoliteConfig) -> String {
        self.theodolites
            .get(name)
            .map(|t| t.path.display().to_string())
            .unwrap_or_default()
    }
    fn open_can<'a>(
        &'a self,
        cfg: &'a BenchConfig,
    ) -> BoxFuture<'a, Result<(Master, MasterTasks), ConnectError>> {
        let slcan = self.slcan_path().map(|p| p.display().to_string());
        async move { open_can(cfg, slcan.as_deref()).await }.boxed()
    }
    fn can_link_name(&self, cfg: &BenchConfig) -> String {
        let slcan = self.slcan_path().map(|p| p.display().to_string());
        can_link_name(cfg, slcan.as_deref())
    }
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig {
        simulated_gimbal_config(cfg)
    }
    fn fault(&self, cfg: &BenchConfig) -> Option<Planned> {
        simulated_fault(
            cfg,
            &self.instruments(),
            self.can.as_ref().map(|c| &c.control),
        )
    }
    fn operator(&self, cfg: &BenchConfig) -> Box<dyn Operator> {
        Box::new(SimOperator::new(
            cfg,
            self.world.clone(),
            self.instruments(),
        ))
    }
    fn stop(self: Box<Self>) {
        SimDevices::stop(*self);
    }
}

impl Devices for MemDevices {
    fn theodolite_address(&self, name: &str, _t: &TheodoliteConfig) -> String {
        format!("memory:{name}")
    }
    fn open_theodolite<'a>(
        &'a self,
        name: &'a str,
        _t: &'a TheodoliteConfig,
    ) -> BoxFuture<'a, Result<TheodoliteLink, crate::geocom::Error>> {
        let pipe = self.connect_theodolite(name);
        async move {
            match pipe {
                Some(p) => Ok(Box::new(p) as TheodoliteLink),
                None => Err(crate::geocom::LinkError::Io(std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("no simulated theodolite {name}"),
                ))
                .into()),
            }
        }
        .boxed()
    }
    fn open_can<'a>(
        &'a self,
        cfg: &'a BenchConfig,
    ) -> BoxFuture<'a, Result<(Master, MasterTasks), ConnectError>> {
        let started = Master::start(self.bus().port(), master_config(&cfg.can));
        async move { Ok(started) }.boxed()
    }
    fn can_link_name(&self, _cfg: &BenchConfig) -> String {
        "the in-memory CAN bus of the simulated drives".into()
    }
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig {
        simulated_gimbal_config(cfg)
    }
    fn fault(&self, cfg: &BenchConfig) -> Option<Planned> {
        simulated_fault(cfg, &self.theodolites, Some(&self.control))
    }
    fn operator(&self, cfg: &BenchConfig) -> Box<dyn Operator> {
        Box::new(SimOperator::new(
            cfg,
            self.world.clone(),
            self.theodolites.clone(),
        ))
    }
    fn stop(self: Box<Self>) {
        MemDevices::stop(*self);
    }
}

/// The gimbal configuration for simulated drives: the settle dwell is simulated time too.
fn simulated_gimbal_config(cfg: &BenchConfig) -> GimbalConfig {
    let mut g = gimbal_config(cfg);
    for a in [&mut g.ins_azimuth, &mut g.star_azimuth, &mut g.star_pitch] {
        a.settle_dwell_ms = match &cfg.sim {
            Some(sim) => sim.settle_dwell_ms(a.settle_dwell_ms),
            None => a.settle_dwell_ms.max(2),
        };
    }
    g
}

/// The `[sim.fault]` of `cfg` on these simulated theodolites and drives.
fn simulated_fault(
    cfg: &BenchConfig,
    theodolites: &BTreeMap<String, SimTheodolite>,
    drives: Option<&DriveControl>,
) -> Option<Planned> {
    let f = cfg.sim.as_ref()?.fault.as_ref()?;
    let node = match f.axis {
        Some(ShaftId::InsAzimuth) => cfg.axes.ins_azimuth.node_id,
        Some(ShaftId::StarAzimuth) => cfg.axes.star_azimuth.node_id,
        Some(ShaftId::StarPitch) | None => cfg.axes.star_pitch.node_id,
    };
    let drive = |fault| drives.map(|c| PendingFault::Drive(c.clone(), node, fault));
    let pending = match f.kind {
        SimFaultKind::TheodoliteSilent => f
            .instrument
            .as_ref()
            .and_then(|i| theodolites.get(i))
            .map(|t| PendingFault::Theodolite(t.clone())),
        SimFaultKind::DriveFault => drive(shaftcal_sim::canopen::Fault::Stall),
        SimFaultKind::HeartbeatLoss => drive(shaftcal_sim::canopen::Fault::HeartbeatStop(true)),
    };
    pending.map(|fault| Planned {
        after_moves: f.after_moves,
        at: f.at,
        fault,
    })
}
