//! Reaction time of the run to a lost drive: from the last heartbeat the lost drive sent to the
//! quick stop of another axis, in real time, with the simulated drives on the in-memory CAN bus.
//!
//! Each trial connects the three drives through the drive guard, starts a long INS azimuth move,
//! stops the pitch drive's heartbeat producer 0.5 s into it, races the move against the link-lost
//! signal as `shaftcal run` does, and tears down. The times come from the master's frame records
//! (both ends stamped by the same clock).
//!
//! `cargo run --release --example heartbeat_reaction [TRIALS]`

use std::sync::{Arc, Mutex};
use std::time::Duration;

use shaftcal::can::mem::MemBus;
use shaftcal::canopen::master::{FrameDirection, FrameRecord, Master, MasterConfig};
use shaftcal::gimbal::{AxisConfig, GimbalConfig, ShaftId};
use shaftcal::run::guard::DriveGuard;
use shaftcal::run::link::LinkWatch;
use shaftcal::sim::bench::ShaftState;
use shaftcal::sim::canopen::{BusConfig, Fault};

const LOST_NODE: u32 = 3;

async fn trial(hb_timeout: Duration) -> Option<Duration> {
    let bus = MemBus::default();
    let (drives, _task) =
        shaftcal::can::sim::serve(bus.port(), BusConfig::bench(1.0), ShaftState::default());
    let (master, tasks) = Master::start(
        bus.port(),
        MasterConfig {
            heartbeat_timeout: hb_timeout,
            ..MasterConfig::default()
        },
    );
    let frames: Arc<Mutex<Vec<FrameRecord>>> = Arc::default();
    let mut rx = master.frame_records();
    let sink = frames.clone();
    let collector = tokio::spawn(async move {
        while let Ok(f) = rx.recv().await {
            sink.lock().unwrap().push(f);
        }
    });
    let cfg = GimbalConfig::default();
    let mut guard = DriveGuard::new(master.clone(), &cfg);
    guard.connect(cfg).await.expect("connect");
    let mut links = LinkWatch::new(
        &master,
        guard.nodes().iter().map(|(shaft, _, id)| (*shaft, *id)),
    );
    let d = drives.clone();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(500)).await;
        d.inject(LOST_NODE as u8, Fault::HeartbeatStop(true)).await;
    });
    tokio::select! {
        r = guard.move_axis(ShaftId::InsAzimuth, 120.0) => {
            eprintln!("the move ended first: {:?}", r.map(|_| ()));
            return None;
        }
        _ = links.lost() => {}
    }
    let rep = guard.teardown().await;
    tokio::time::sleep(Duration::from_millis(20)).await;
    collector.abort();
    tasks.shutdown().await;
    let frames = frames.lock().unwrap();
    let last_hb = frames
        .iter()
        .filter(|f| f.direction == FrameDirection::Rx && f.id == 0x700 + LOST_NODE)
        .map(|f| f.time)
        .max()?;
    // SDO expedited download of 2 bytes to 0x6040:00 with the quick-stop command 0x0002.
    let quick_stop = frames
        .iter()
        .filter(|f| f.direction == FrameDirection::Tx && f.id > 0x600 && f.id < 0x680)
        .filter(|f| f.id != 0x600 + LOST_NODE)
        .find(|f| f.data.get(..6) == Some(&[0x2B, 0x40, 0x60, 0x00, 0x02, 0x00][..]))
        .map(|f| f.time)?;
    if !rep.quick_stopped.contains(&"ins_azimuth".to_string()) {
        eprintln!("teardown: {}", rep.summary());
    }
    Some(quick_stop.saturating_sub(last_hb))
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(20);
    let hb_timeout = MasterConfig::default().heartbeat_timeout;
    let mut v = Vec::new();
    for _ in 0..n {
        if let Some(d) = trial(hb_timeout).await {
            v.push(d);
        }
    }
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let over: Vec<f64> = v.iter().map(|d| ms(*d) - ms(hb_timeout)).collect();
    println!(
        "heartbeat timeout {:.0} ms, producer period {} ms; {} of {n} trials measured",
        ms(hb_timeout),
        AxisConfig::ins_azimuth().heartbeat_ms,
        v.len()
    );
    if v.is_empty() {
        return;
    }
    println!(
        "last heartbeat -> quick stop of another axis: min {:.1} ms, median {:.1} ms, max {:.1} ms",
        ms(v[0]),
        ms(v[v.len() / 2]),
        ms(v[v.len() - 1])
    );
    println!(
        "beyond the heartbeat timeout: min {:.1} ms, median {:.1} ms, max {:.1} ms (goal <= 50 ms)",
        over[0],
        over[over.len() / 2],
        over[over.len() - 1]
    );
}
