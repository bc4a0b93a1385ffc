//! SocketCAN: the master and a pitch sweep against the simulated drives on `vcan0`.
//!
//! Needs a kernel with CAN and a `vcan0` interface (docs/protocols/socketcan-in-a-vm.md), so the
//! test is `#[ignore]`d for machines without one; `.ci/run` runs it with `--ignored` in a VM
//! that has vcan0.

use std::time::Duration;

use shaftcal::can::socketcan::SocketCanBus;
use shaftcal::canopen::master::{Master, MasterConfig};
use shaftcal::gimbal::{AxisConfig, Gimbal, GimbalConfig};
use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::BusConfig;

fn open(ifname: &str) -> SocketCanBus {
    SocketCanBus::open(ifname).unwrap_or_else(|e| {
        panic!("opening {ifname}: {e} (this test needs a vcan0 interface: docs/protocols/socketcan-in-a-vm.md)")
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a vcan0 interface; .ci/run runs it in a VM that has one"]
async fn pitch_sweep_on_vcan0() {
    let (sim_bus, host_bus) = (open("vcan0"), open("vcan0"));
    let shafts = ShaftState::default();
    let (_control, sim) =
        shaftcal::can::sim::serve(sim_bus, BusConfig::bench(20.0), shafts.clone());
    let (master, tasks) = Master::start(host_bus, MasterConfig::default());
    let fast = |mut a: AxisConfig| {
        a.velocity_dps = 90.0;
        a.acceleration_dps2 = 360.0;
        a
    };
    let cfg = GimbalConfig {
        ins_azimuth: fast(AxisConfig::ins_azimuth()),
        star_azimuth: fast(AxisConfig::star_azimuth()),
        star_pitch: fast(AxisConfig::star_pitch()),
        park_deg: [0.0; 3],
        plan_deg: Default::default(),
    };
    let run = async {
        let mut g = Gimbal::connect(&master, cfg).await.unwrap();
        let reports = g.pitch_sweep(-80.0, 80.0, 10.0).await.unwrap();
        assert_eq!(reports.len(), 17);
        let t = shafts.snapshot().get(ShaftId::StarPitch).to_degrees();
        assert!((t - 80.0).abs() <= 360.0 / 1_048_576.0, "truth {t}");
    };
    tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .expect("sweep finished");
    tasks.shutdown();
    sim.abort();
}
