//! Where a run's devices are, chosen by `backend`: the configured ports and a person at the bench
//! ([`Hardware`]), or the simulated bench started for the run ([`SimDevices`]). Everything else
//! of a run (the drivers, the drive guard, the bench, the procedure) is the same for both.

use shaftcal_sim::bench::ShaftId;

use super::connect::{ConnectError, gimbal_config};
use super::progress::ConsoleOperator;
use crate::config::{Backend, BenchConfig, SimFaultKind, TheodoliteConfig};
use crate::gimbal::GimbalConfig;
use crate::hil::Operator;
use crate::simbench::devices::{self, SimDevices};
use crate::simbench::fault::PendingFault;
use crate::simbench::operator::SimOperator;

/// A bench's device connections and its operator.
pub(crate) trait Devices: Send {
    /// The port of theodolite `name` (a serial device, or `tcp://HOST:PORT`).
    fn theodolite_port(&self, name: &str, t: &TheodoliteConfig) -> String;
    /// The SLCAN adapter's port in place of the configured one, if any.
    fn slcan_port(&self) -> Option<String>;
    /// The gimbal's configuration as the drives get it.
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig;
    /// The fault to inject into the motion, after how many moves (`[sim.fault]`).
    fn fault(&self, cfg: &BenchConfig) -> Option<(u32, PendingFault)>;
    /// Who does the operator's tasks.
    fn operator(&self, cfg: &BenchConfig) -> Box<dyn Operator>;
    /// Stop what was started for the run (after the teardown).
    fn stop(self: Box<Self>);
}

/// The devices of `cfg`'s backend (starting the simulated ones).
pub(crate) fn open(cfg: &BenchConfig) -> Result<Box<dyn Devices>, ConnectError> {
    Ok(match cfg.backend {
        Backend::Hardware => Box::new(Hardware),
        Backend::Sim => Box::new(devices::start(cfg)?),
    })
}

/// The real bench: the configured ports, a person at the console, no faults but its own.
pub(crate) struct Hardware;

impl Devices for Hardware {
    fn theodolite_port(&self, _name: &str, t: &TheodoliteConfig) -> String {
        t.port.clone().unwrap_or_default()
    }
    fn slcan_port(&self) -> Option<String> {
        None
    }
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig {
        gimbal_config(cfg)
    }
    fn fault(&self, _cfg: &BenchConfig) -> Option<(u32, PendingFault)> {
        None
    }
    fn operator(&self, _cfg: &BenchConfig) -> Box<dyn Operator> {
        Box::new(ConsoleOperator)
    }
    fn stop(self: Box<Self>) {}
}

impl Devices for SimDevices {
    fn theodolite_port(&self, name: &str, _t: &TheodoliteConfig) -> String {
        self.theodolites
            .get(name)
            .map(|t| t.path.display().to_string())
            .unwrap_or_default()
    }
    fn slcan_port(&self) -> Option<String> {
        self.slcan_path().map(|p| p.display().to_string())
    }
    fn gimbal_config(&self, cfg: &BenchConfig) -> GimbalConfig {
        let mut g = gimbal_config(cfg);
        // The settle dwell is simulated time too.
        let scale = cfg.sim.as_ref().map_or(1.0, |s| s.time_scale.max(1.0));
        for a in [&mut g.ins_azimuth, &mut g.star_azimuth, &mut g.star_pitch] {
            a.settle_dwell_ms = ((a.settle_dwell_ms as f64 / scale).ceil() as u64).max(2);
        }
        g
    }
    fn fault(&self, cfg: &BenchConfig) -> Option<(u32, PendingFault)> {
        let f = cfg.sim.as_ref()?.fault.as_ref()?;
        let node = match f.axis {
            Some(ShaftId::InsAzimuth) => cfg.axes.ins_azimuth.node_id,
            Some(ShaftId::StarAzimuth) => cfg.axes.star_azimuth.node_id,
            Some(ShaftId::StarPitch) | None => cfg.axes.star_pitch.node_id,
        };
        let drive = |fault| {
            self.can
                .as_ref()
                .map(|c| PendingFault::Drive(c.control.clone(), node, fault))
        };
        let pending = match f.kind {
            SimFaultKind::TheodoliteSilent => f
                .instrument
                .as_ref()
                .and_then(|i| self.theodolites.get(i))
                .map(|t| PendingFault::Theodolite(t.theodolite.clone())),
            SimFaultKind::DriveFault => drive(shaftcal_sim::canopen::Fault::Stall),
            SimFaultKind::HeartbeatLoss => drive(shaftcal_sim::canopen::Fault::HeartbeatStop(true)),
        };
        pending.map(|p| (f.after_moves, p))
    }
    fn operator(&self, cfg: &BenchConfig) -> Box<dyn Operator> {
        Box::new(SimOperator::new(
            cfg,
            self.world.clone(),
            self.theodolites
                .iter()
                .map(|(k, v)| (k.clone(), v.theodolite.clone()))
                .collect(),
        ))
    }
    fn stop(self: Box<Self>) {
        SimDevices::stop(*self);
    }
}
