//! The simulated devices of a bench configuration inside the run's own process
//! (`[sim] transport = "memory"`): each theodolite served over an in-memory byte pipe, the three
//! drives on the in-memory CAN bus. The devices are the same as on pseudo-terminals
//! ([`super::devices`]): the same world, clock, instruments and drives, speaking the same GeoCOM
//! and CANopen bytes; only the operating system's transports are left out, so a whole run can go
//! on a paused (virtual) tokio clock in a test.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};

use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::DriveControl;
use shaftcal_sim::clock::SimClock;
use shaftcal_sim::geocom::SimTheodolite;
use tokio::io::DuplexStream;
use tokio::task::AbortHandle;

use super::devices::Parts;
use super::world::World;
use crate::can::mem::MemBus;
use crate::config::BenchConfig;

/// Room in each direction of a theodolite's pipe: several replies, as a serial driver buffers.
const PIPE_BYTES: usize = 4096;

/// The running simulated devices in this process.
pub struct MemDevices {
    /// The simulated world they share.
    pub world: Arc<Mutex<World>>,
    /// The true shaft angles.
    pub shafts: ShaftState,
    /// The simulated clock of every device.
    pub clock: SimClock,
    /// Theodolites by name.
    pub theodolites: BTreeMap<String, SimTheodolite>,
    /// The drives' fault injection and status.
    pub control: DriveControl,
    bus: MemBus,
    tasks: Mutex<Vec<AbortHandle>>,
}

/// Start the simulated devices of `cfg` in this process. Must be called inside a tokio runtime.
pub fn start(cfg: &BenchConfig) -> MemDevices {
    let parts = Parts::new(cfg);
    let bus = MemBus::default();
    let (link, control, drives) = shaftcal_sim::canopen::spawn_drives_with_clock(
        parts.bus.clone(),
        parts.shafts.clone(),
        parts.clock.clone(),
    );
    let bridge = crate::can::sim::attach(bus.port(), link);
    MemDevices {
        world: Arc::new(Mutex::new(parts.world)),
        shafts: parts.shafts,
        clock: parts.clock,
        theodolites: parts.theodolites,
        control,
        bus,
        tasks: Mutex::new(vec![drives.abort_handle(), bridge.abort_handle()]),
    }
}

impl MemDevices {
    /// A new connection to theodolite `name` (its serial line), served until either end closes
    /// it; `None` if the configuration has no such instrument.
    pub fn connect_theodolite(&self, name: &str) -> Option<DuplexStream> {
        let t = self.theodolites.get(name)?.clone();
        let (ours, device) = tokio::io::duplex(PIPE_BYTES);
        let task = tokio::spawn(shaftcal_sim::geocom::serve(device, t));
        self.tasks
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(task.abort_handle());
        Some(ours)
    }

    /// The CAN bus the drives are on.
    pub fn bus(&self) -> &MemBus {
        &self.bus
    }

    /// Stop every device task.
    pub fn stop(self) {
        let tasks = self
            .tasks
            .into_inner()
            .unwrap_or_else(PoisonError::into_inner);
        for t in tasks {
            t.abort();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geocom::Client;
    use crate::geocom::client::ClientOptions;

    #[tokio::test(start_paused = true)]
    async fn each_theodolite_answers_on_its_own_pipe() {
        let cfg = BenchConfig::from_toml(
            include_str!("../../bench-configs/default.toml"),
            "default.toml",
        )
        .unwrap();
        let d = start(&cfg);
        assert!(d.connect_theodolite("T9").is_none());
        for name in cfg.theodolites.keys() {
            let pipe = d.connect_theodolite(name).unwrap();
            let mut c = Client::connect(pipe, ClientOptions::default())
                .await
                .unwrap();
            let info = c.identify().await.unwrap();
            assert!(!info.name.is_empty(), "{info:?}");
        }
        d.stop();
    }
}
