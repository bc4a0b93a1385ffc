//! SocketCAN: the master and a pitch sweep against the simulated drives on `vcan0`.
//!
//! Needs a kernel with CAN and a `vcan0` interface (docs/protocols/socketcan-in-a-vm.md). Where the kernel has
//! none, `open` fails with ENODEV/EAFNOSUPPORT and the test says so and returns; set
//! `SHAFTCAL_REQUIRE_VCAN=1` (as the VM run does) to make that a failure instead.

use std::time::Duration;

use shaftcal::can::socketcan::{SocketCanBus, is_unavailable};
use shaftcal::canopen::master::{Master, MasterConfig};
use shaftcal::gimbal::{AxisConfig, Gimbal, GimbalConfig};
use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::BusConfig;

fn open(ifname: &str) -> Option<SocketCanBus> {
    match SocketCanBus::open(ifname) {
        Ok(b) => Some(b),
        Err(e) if is_unavailable(&e) && std::env::var_os("SHAFTCAL_REQUIRE_VCAN").is_none() => {
            eprintln!(
                "SKIP: {ifname} unavailable ({e}); set SHAFTCAL_REQUIRE_VCAN=1 to require it"
            );
            None
        }
        Err(e) => panic!("opening {ifname}: {e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pitch_sweep_on_vcan0() {
    let (Some(sim_bus), Some(host_bus)) = (open("vcan0"), open("vcan0")) else {
        return;
    };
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
