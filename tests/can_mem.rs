//! The CANopen master and the gimbal API against the simulated drives over the in-memory bus,
//! on virtual time: full pitch sweep, azimuth turns each way, fault injection, limits, probe.

mod can_support;

use std::time::Duration;

use can_support::{COUNT_DEG, attach_drives, deg, gimbal_config};
use shaftcal::can::mem::MemBus;
use shaftcal::canopen::NodeId;
use shaftcal::canopen::cia402::State;
use shaftcal::canopen::master::{FrameDirection, Master, MasterConfig, SdoError};
use shaftcal::canopen::nmt::NmtState;
use shaftcal::canopen::sdo::AbortCode;
use shaftcal::gimbal::{AxisError, Gimbal, LimitSource, Procedure, Rotation};
use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::{BusConfig, DriveControl, Fault};

struct Bench {
    master: Master,
    gimbal: Gimbal,
    shafts: ShaftState,
    drives: DriveControl,
}

async fn bench() -> Bench {
    let bus = MemBus::default();
    let shafts = ShaftState::default();
    let drives = attach_drives(&bus, BusConfig::bench(1.0), shafts.clone());
    let (master, _tasks) = Master::start(bus.port(), MasterConfig::default());
    let gimbal = Gimbal::connect(&master, gimbal_config()).await.unwrap();
    Bench {
        master,
        gimbal,
        shafts,
        drives,
    }
}

fn truth(shafts: &ShaftState, id: ShaftId) -> f64 {
    deg(shafts.snapshot().get(id))
}

#[tokio::test(start_paused = true)]
async fn full_pitch_sweep_matches_the_truth() {
    let mut b = bench().await;
    for a in ShaftId::ALL {
        assert_eq!(
            b.gimbal.axis(a).status().state,
            Some(State::OperationEnabled)
        );
        let mut h = b.master.health(b.gimbal.axis(a).node());
        tokio::time::timeout(
            Duration::from_secs(1),
            h.wait_for(|h| h.nmt == Some(NmtState::Operational)),
        )
        .await
        .expect("heartbeat shows operational")
        .unwrap();
        assert_eq!(b.gimbal.axis(a).nmt_state(), Some(NmtState::Operational));
    }
    let pitch = b.gimbal.axis(ShaftId::StarPitch);
    let (lo, hi) = pitch.drive_limits_deg().unwrap();
    assert!(
        (lo + 81.0).abs() < 1e-3 && (hi - 81.0).abs() < 1e-3,
        "{lo} {hi}"
    );
    assert_eq!(pitch.device_name(), "SimGimbal-Star-Pitch");
    assert_eq!(pitch.device_type(), 0x0002_0192);
    let reports = b.gimbal.pitch_sweep(-80.0, 80.0, 10.0).await.unwrap();
    assert_eq!(reports.len(), 17);
    for (k, r) in reports.iter().enumerate() {
        let want = -80.0 + 10.0 * k as f64;
        assert_eq!(r.target_deg, want);
        assert_eq!(r.actual_counts, r.target_counts);
        assert!((r.actual_deg - want).abs() <= COUNT_DEG, "{r:?}");
    }
    let t = truth(&b.shafts, ShaftId::StarPitch);
    assert!((t - 80.0).abs() <= COUNT_DEG, "truth {t}");
    // The other shafts did not move.
    assert_eq!(truth(&b.shafts, ShaftId::StarAzimuth), 0.0);
    assert_eq!(truth(&b.shafts, ShaftId::InsAzimuth), 0.0);
}

#[tokio::test(start_paused = true)]
async fn azimuth_turns_each_way_match_the_truth() {
    let mut b = bench().await;
    for (id, shaft) in [
        (ShaftId::StarAzimuth, ShaftId::StarAzimuth),
        (ShaftId::InsAzimuth, ShaftId::InsAzimuth),
    ] {
        let cw = b
            .gimbal
            .azimuth_turns(id, Rotation::Clockwise, 1, 90.0)
            .await
            .unwrap();
        let targets: Vec<f64> = cw.iter().map(|r| r.target_deg).collect();
        assert_eq!(targets, [90.0, 180.0, 270.0, 360.0]);
        let t = truth(&b.shafts, shaft);
        assert!((t - 360.0).abs() <= COUNT_DEG, "cw truth {t}");
        let ccw = b
            .gimbal
            .azimuth_turns(id, Rotation::CounterClockwise, 1, 120.0)
            .await
            .unwrap();
        let targets: Vec<f64> = ccw.iter().map(|r| r.target_deg).collect();
        assert_eq!(targets, [240.0, 120.0, 0.0]);
        let t = truth(&b.shafts, shaft);
        assert!(t.abs() <= COUNT_DEG, "ccw truth {t}");
    }
    let parked = b.gimbal.park().await.unwrap();
    assert_eq!(parked.len(), 3);
}

#[tokio::test(start_paused = true)]
async fn targets_outside_limits_are_refused_before_sending() {
    let bus = MemBus::default();
    let shafts = ShaftState::default();
    attach_drives(&bus, BusConfig::bench(1.0), shafts.clone());
    let (master, _tasks) = Master::start(bus.port(), MasterConfig::default());
    let mut cfg = gimbal_config();
    // Configured wider than the drive: the drive's 0x607D (±81°) must still refuse 85°.
    cfg.star_pitch.min_deg = Some(-90.0);
    cfg.star_pitch.max_deg = Some(90.0);
    let mut g = Gimbal::connect(&master, cfg).await.unwrap();
    let mut records = master.frame_records();
    let e = g.move_axis(ShaftId::StarPitch, 85.0).await.unwrap_err();
    assert!(
        matches!(
            e,
            AxisError::OutOfLimits {
                limit: LimitSource::Drive,
                ..
            }
        ),
        "{e}"
    );
    let e = g.move_axis(ShaftId::StarPitch, -95.0).await.unwrap_err();
    assert!(
        matches!(
            e,
            AxisError::OutOfLimits {
                limit: LimitSource::Config,
                ..
            }
        ),
        "{e}"
    );
    let e = g.pitch_sweep(-80.0, 85.0, 10.0).await.unwrap_err();
    assert!(matches!(e, AxisError::OutOfLimits { .. }), "{e}");
    // Nothing was sent by the master for any of these.
    while let Ok(r) = records.try_recv() {
        assert_ne!(r.direction, FrameDirection::Tx, "{r:?}");
    }
    assert_eq!(truth(&shafts, ShaftId::StarPitch), 0.0);
}

/// Wait until the pitch drive is moving (its TPDO position left `from_counts`).
async fn wait_moving(master: &Master, node: u8, from_counts: i32) {
    let mut rx = master.tpdo(NodeId::new(node).unwrap(), 1).unwrap();
    rx.wait_for(|s| {
        s.is_some_and(|s| {
            let p = i32::from_le_bytes(s.frame.data()[2..6].try_into().unwrap());
            (p - from_counts).abs() > 10_000
        })
    })
    .await
    .unwrap();
}

#[tokio::test(start_paused = true)]
async fn drive_fault_during_a_move_is_reset_and_retried() {
    let mut b = bench().await;
    let moving = async {
        wait_moving(&b.master, 3, 0).await;
        b.drives.inject(3, Fault::DriveFault(0x2310)).await;
    };
    let (r, ()) = tokio::join!(b.gimbal.move_axis(ShaftId::StarPitch, 60.0), moving);
    let r = r.unwrap();
    assert_eq!(r.target_deg, 60.0);
    assert!((truth(&b.shafts, ShaftId::StarPitch) - 60.0).abs() <= COUNT_DEG);
}

#[tokio::test(start_paused = true)]
async fn drive_fault_without_retry_stops_all_axes() {
    let mut b = bench().await;
    b.gimbal.set_procedure(Procedure {
        retry_after_fault: false,
    });
    let moving = async {
        wait_moving(&b.master, 3, 0).await;
        b.drives.inject(3, Fault::DriveFault(0x2310)).await;
    };
    let (r, ()) = tokio::join!(b.gimbal.move_axis(ShaftId::StarPitch, 60.0), moving);
    match r.unwrap_err() {
        AxisError::Fault {
            error_code, emcy, ..
        } => {
            assert_eq!(error_code, 0x2310);
            assert_eq!(emcy.unwrap().code, 0x2310);
        }
        e => panic!("{e}"),
    }
    // The other axes were quick-stopped (quick stop option 2 ends in switch on disabled).
    for a in [ShaftId::InsAzimuth, ShaftId::StarAzimuth] {
        let s = b
            .drives
            .status(b.gimbal.axis(a).node().get())
            .await
            .unwrap();
        assert_ne!(
            s.power,
            shaftcal_sim::canopen::drive::PowerState::OperationEnabled
        );
    }
}

#[tokio::test(start_paused = true)]
async fn following_error_ends_the_move() {
    let mut b = bench().await;
    b.gimbal.set_procedure(Procedure {
        retry_after_fault: false,
    });
    let moving = async {
        wait_moving(&b.master, 3, 0).await;
        b.drives.inject(3, Fault::Stall).await;
    };
    let (r, ()) = tokio::join!(b.gimbal.move_axis(ShaftId::StarPitch, -70.0), moving);
    let e = r.unwrap_err();
    assert!(
        matches!(
            e,
            AxisError::FollowingError { .. }
                | AxisError::Fault {
                    error_code: 0x8611,
                    ..
                }
        ),
        "{e}"
    );
}

#[tokio::test(start_paused = true)]
async fn heartbeat_loss_ends_the_move_without_hanging() {
    let mut b = bench().await;
    let moving = async {
        wait_moving(&b.master, 3, 0).await;
        b.drives.inject(3, Fault::Silence(true)).await;
    };
    let t0 = tokio::time::Instant::now();
    let (r, ()) = tokio::join!(b.gimbal.move_axis(ShaftId::StarPitch, 70.0), moving);
    let e = r.unwrap_err();
    assert!(matches!(e, AxisError::HeartbeatLost { .. }), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
}

#[tokio::test(start_paused = true)]
async fn sdo_abort_is_a_clear_error() {
    let mut b = bench().await;
    b.drives.inject(3, Fault::AbortNextSdo(0x0606_0000)).await;
    let e = b
        .gimbal
        .move_axis(ShaftId::StarPitch, 10.0)
        .await
        .unwrap_err();
    match &e {
        AxisError::Sdo(s @ SdoError::Abort { .. }) => {
            assert_eq!(s.abort_code(), Some(AbortCode::HardwareError));
        }
        e => panic!("{e}"),
    }
    assert!(e.to_string().contains("hardware error"), "{e}");
}

#[tokio::test(start_paused = true)]
async fn lost_sdo_response_is_retried() {
    let mut b = bench().await;
    let mut records = b.master.frame_records();
    b.drives.inject(3, Fault::DropSdoResponses(1)).await;
    let t0 = tokio::time::Instant::now();
    let r = b.gimbal.move_axis(ShaftId::StarPitch, 20.0).await.unwrap();
    assert_eq!(r.actual_counts, r.target_counts);
    assert!(
        t0.elapsed() >= Duration::from_millis(500),
        "waited for the timeout"
    );
    let mut saw_timeout_abort = false;
    while let Ok(f) = records.try_recv() {
        saw_timeout_abort |= f.direction == FrameDirection::Tx
            && f.id == 0x603
            && f.data[0] == 0x80
            && f.data[4..8] == 0x0504_0000u32.to_le_bytes();
    }
    assert!(saw_timeout_abort);
}

#[tokio::test(start_paused = true)]
async fn quick_stop_during_a_move() {
    let mut b = bench().await;
    let master = b.master.clone();
    let moving = async {
        wait_moving(&master, 3, 0).await;
    };
    // Start a long move, quick-stop once it is moving (select drops the move future).
    tokio::select! {
        _ = b.gimbal.move_axis(ShaftId::StarPitch, 80.0) => panic!("move finished first"),
        () = moving => {}
    }
    b.gimbal
        .axis_mut(ShaftId::StarPitch)
        .quick_stop()
        .await
        .unwrap();
    let st = b.drives.status(3).await.unwrap();
    let stopped_at = st.angle;
    assert!(
        deg(stopped_at) > 0.0 && deg(stopped_at) < 80.0,
        "{}",
        deg(stopped_at)
    );
    // Enable again and finish the move from where it stopped.
    let a = b.gimbal.axis_mut(ShaftId::StarPitch);
    a.enable().await.unwrap();
    let r = a.move_to(80.0).await.unwrap();
    assert_eq!(r.actual_counts, r.target_counts);
}

#[tokio::test(start_paused = true)]
async fn probe_reports_identity_and_state() {
    let bus = MemBus::default();
    attach_drives(&bus, BusConfig::bench(1.0), ShaftState::default());
    let nodes: Vec<NodeId> = [1, 2, 3, 9].map(|n| NodeId::new(n).unwrap()).to_vec();
    let reports =
        shaftcal::canopen::probe::probe(bus.port(), &nodes, MasterConfig::default()).await;
    assert_eq!(reports.len(), 4);
    let r = &reports[2];
    assert_eq!(r.device_type, Some(0x0002_0192));
    let id = r.identity.unwrap();
    assert_eq!((id.vendor_id, id.serial), (0x5A7, 0x5100_0003));
    assert_eq!(r.device_name.as_deref(), Some("SimGimbal-Star-Pitch"));
    assert_eq!(r.nmt_state, Some(NmtState::PreOperational));
    assert_eq!(r.cia402_state, Some(State::SwitchOnDisabled));
    assert!(r.error.is_none());
    // Node 9 does not exist: a clear timeout, no identity.
    assert!(reports[3].identity.is_none());
    assert!(reports[3].error.as_deref().unwrap().contains("timed out"));
    let json = serde_json::to_value(&reports).unwrap();
    assert_eq!(json[2]["nmt_state"], "pre_operational");
}
