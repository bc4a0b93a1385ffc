//! The master and the gimbal against the simulated drives behind the emulated SLCAN adapter
//! on a pseudo-terminal, as `shaftcal sim serve` ships it. Real time (pseudo-terminal I/O
//! does not mix with paused tokio time); motion runs 20× faster than real time.

mod can_support;

use std::time::Duration;

use can_support::{COUNT_DEG, deg, gimbal_config};
use shaftcal::can::slcan::{Bitrate, SlcanBus};
use shaftcal::canopen::NodeId;
use shaftcal::canopen::master::{Master, MasterConfig};
use shaftcal::gimbal::{Gimbal, Rotation};
use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::BusConfig;
use shaftcal_sim::slcan::serve_pty;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sweep_and_turns_over_slcan_on_a_pty() {
    let shafts = ShaftState::default();
    let (path, handle) = serve_pty(BusConfig::bench(20.0), shafts.clone()).unwrap();
    let bus = SlcanBus::open_serial(path.to_str().unwrap(), Bitrate::M1)
        .await
        .unwrap();
    let (master, tasks) = Master::start(bus, MasterConfig::default());
    let run = async {
        let mut g = Gimbal::connect(&master, gimbal_config()).await.unwrap();
        let reports = g.pitch_sweep(-80.0, 80.0, 10.0).await.unwrap();
        assert_eq!(reports.len(), 17);
        for r in &reports {
            assert_eq!(r.actual_counts, r.target_counts, "{r:?}");
        }
        let t = deg(shafts.snapshot().get(ShaftId::StarPitch));
        assert!((t - 80.0).abs() <= COUNT_DEG, "truth {t}");
        g.azimuth_turns(ShaftId::StarAzimuth, Rotation::Clockwise, 1, 90.0)
            .await
            .unwrap();
        let t = deg(shafts.snapshot().get(ShaftId::StarAzimuth));
        assert!((t - 360.0).abs() <= COUNT_DEG, "cw truth {t}");
        g.azimuth_turns(ShaftId::StarAzimuth, Rotation::CounterClockwise, 1, 90.0)
            .await
            .unwrap();
        let t = deg(shafts.snapshot().get(ShaftId::StarAzimuth));
        assert!(t.abs() <= COUNT_DEG, "ccw truth {t}");
        g.azimuth_turns(ShaftId::InsAzimuth, Rotation::CounterClockwise, 1, 180.0)
            .await
            .unwrap();
        let t = deg(shafts.snapshot().get(ShaftId::InsAzimuth));
        assert!((t + 360.0).abs() <= COUNT_DEG, "ins ccw truth {t}");
    };
    // A bound on the whole run so a bug fails the test instead of hanging CI.
    tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .expect("run finished");
    tasks.shutdown().await;
    handle.task.abort();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn probe_over_slcan_on_a_pty() {
    let (path, handle) = serve_pty(BusConfig::bench(1.0), ShaftState::default()).unwrap();
    let bus = SlcanBus::open_serial(path.to_str().unwrap(), Bitrate::M1)
        .await
        .unwrap();
    let nodes: Vec<NodeId> = [1, 2, 3].map(|n| NodeId::new(n).unwrap()).to_vec();
    let reports = tokio::time::timeout(
        Duration::from_secs(10),
        shaftcal::canopen::probe::probe(bus, &nodes, MasterConfig::default()),
    )
    .await
    .unwrap();
    for (r, name) in reports.iter().zip([
        "SimGimbal-INS-Azimuth",
        "SimGimbal-Star-Azimuth",
        "SimGimbal-Star-Pitch",
    ]) {
        assert_eq!(r.device_name.as_deref(), Some(name), "{r:?}");
        assert_eq!(r.device_type, Some(0x0002_0192));
        assert!(r.nmt_state.is_some(), "{r:?}");
    }
    handle.task.abort();
}

/// An adapter that never acknowledges anything (like python-can on the other end): the host
/// must not depend on acks. Over an in-process byte stream, on virtual time.
#[tokio::test(start_paused = true)]
async fn silent_adapter_over_a_duplex_stream() {
    use shaftcal_sim::slcan::{AdapterOptions, serve};
    let shafts = ShaftState::default();
    let (host, device) = tokio::io::duplex(4096);
    let (link, _control, _drives) =
        shaftcal_sim::canopen::spawn_drives(BusConfig::bench(1.0), shafts.clone());
    let opts = AdapterOptions {
        acks: false,
        open_at_start: false,
    };
    tokio::spawn(serve(device, link, opts));
    let bus = SlcanBus::open(host, Bitrate::M1).await.unwrap();
    let (master, _tasks) = Master::start(bus, MasterConfig::default());
    let mut g = Gimbal::connect(&master, gimbal_config()).await.unwrap();
    let r = g.move_axis(ShaftId::StarPitch, -45.0).await.unwrap();
    assert_eq!(r.actual_counts, r.target_counts);
    let t = deg(shafts.snapshot().get(ShaftId::StarPitch));
    assert!((t + 45.0).abs() <= COUNT_DEG, "truth {t}");
}
