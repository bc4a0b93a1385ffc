//! The run's safety structure against the simulated drives on the in-memory CAN bus, on virtual
//! time: a half-finished connect disables the axes already enabled; a dropped guard disables the
//! drives; a lost drive ends any wait (a move, an operator prompt) and nothing more is sent to it;
//! no set-point goes to a drive that is not Operation Enabled; a panic in a step is caught so the
//! teardown after it runs.

mod can_support;

use std::time::Duration;

use can_support::{attach_drives, gimbal_config};
use shaftcal::can::mem::MemBus;
use shaftcal::canopen::master::{FrameDirection, FrameRecord, Master, MasterConfig};
use shaftcal::gimbal::ShaftId;
use shaftcal::procedure::bench::{BenchError, StopKind};
use shaftcal::run::guard::{DriveError, DriveGuard};
use shaftcal::run::link::{DriveStop, InMotion, LinkLost, LinkWatch};
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::drive::PowerState;
use shaftcal_sim::canopen::{BusConfig, DriveControl, Fault};
use tokio::sync::broadcast;

struct Rig {
    master: Master,
    drives: DriveControl,
    guard: DriveGuard,
    frames: broadcast::Receiver<FrameRecord>,
}

fn rig() -> Rig {
    let bus = MemBus::default();
    let drives = attach_drives(&bus, BusConfig::bench(1.0), ShaftState::default());
    let (master, _tasks) = Master::start(bus.port(), MasterConfig::default());
    let frames = master.frame_records();
    let guard = DriveGuard::new(master.clone(), &gimbal_config());
    Rig {
        master,
        drives,
        guard,
        frames,
    }
}

async fn power(d: &DriveControl, node: u8) -> PowerState {
    d.status(node).await.expect("drive running").power
}

fn links(r: &Rig) -> LinkWatch {
    LinkWatch::new(
        &r.master,
        r.guard.nodes().iter().map(|(shaft, _, id)| (*shaft, *id)),
    )
}

/// A connected rig and a drive watch that leaves the drive `InMotion` marks to its move.
async fn connected_with_motion() -> (Rig, InMotion, LinkWatch) {
    let mut r = rig();
    r.guard.connect(gimbal_config()).await.unwrap();
    let in_motion = InMotion::default();
    let links = LinkWatch::with_motion(
        &r.master,
        r.guard.nodes().iter().map(|(shaft, _, id)| (*shaft, *id)),
        in_motion.clone(),
    );
    (r, in_motion, links)
}

/// The lost link a drive stop must be.
fn link_lost(stop: DriveStop) -> LinkLost {
    match stop {
        DriveStop::Link(l) => l,
        other => panic!("not a lost link: {other:?}"),
    }
}

/// Frames the master sent to `node` (SDO requests 0x600 + node, RPDOs) since the last call.
fn sent_to(frames: &mut broadcast::Receiver<FrameRecord>, node: u8) -> Vec<FrameRecord> {
    let mut v = Vec::new();
    while let Ok(f) = frames.try_recv() {
        let id = f.id;
        let to_node = id & 0x7F == u32::from(node) && (0x180..0x700).contains(&(id & !0x7F));
        if f.direction == FrameDirection::Tx && to_node {
            v.push(f);
        }
    }
    v
}

#[tokio::test(start_paused = true)]
async fn third_axis_failing_to_enable_leaves_the_first_two_disabled() {
    let mut r = rig();
    // The pitch drive is in Fault before the connect: its enable fails after the two azimuth
    // drives were enabled.
    r.drives.inject(3, Fault::DriveFault(0x7500)).await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    let err = r.guard.connect(gimbal_config()).await.unwrap_err();
    assert_eq!(err.stop_kind(), StopKind::DriveFault, "{err}");
    // The message gives the class of the drive's error code (CiA 301: 0x7xxx) and what to do.
    assert!(
        err.to_string().contains("7500 (additional modules)"),
        "{err}"
    );
    assert_eq!(power(&r.drives, 1).await, PowerState::OperationEnabled);
    assert_eq!(power(&r.drives, 2).await, PowerState::OperationEnabled);
    let rep = r.guard.teardown().await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    for n in [1, 2] {
        assert_eq!(
            power(&r.drives, n).await,
            PowerState::SwitchOnDisabled,
            "node {n}"
        );
    }
    assert_eq!(rep.disabled.len(), 3, "{rep:?}");
    assert!(!rep.parked);
}

#[tokio::test(start_paused = true)]
async fn a_guard_dropped_without_teardown_disables_the_drives() {
    let mut r = rig();
    r.guard.connect(gimbal_config()).await.unwrap();
    for n in 1..=3 {
        assert_eq!(power(&r.drives, n).await, PowerState::OperationEnabled);
    }
    drop(r.guard);
    tokio::time::sleep(Duration::from_millis(200)).await;
    for n in 1..=3 {
        assert_eq!(
            power(&r.drives, n).await,
            PowerState::SwitchOnDisabled,
            "node {n}"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn a_lost_drive_ends_an_unanswered_prompt_and_the_others_are_quick_stopped() {
    let mut r = rig();
    r.guard.connect(gimbal_config()).await.unwrap();
    let mut links = links(&r);
    r.drives.inject(2, Fault::Silence(true)).await;
    // The operator never answers: only the link-lost signal can end this wait.
    let lost = tokio::time::timeout(Duration::from_secs(5), async {
        tokio::select! {
            _ = std::future::pending::<()>() => unreachable!(),
            l = links.lost() => link_lost(l),
        }
    })
    .await
    .expect("the lost link ends the prompt");
    assert_eq!(lost.axis, "star_azimuth");
    assert!(!lost.closed);
    let _ = sent_to(&mut r.frames, 2);
    let rep = r.guard.teardown().await;
    assert_eq!(rep.quick_stopped, ["ins_azimuth", "star_pitch"], "{rep:?}");
    assert_eq!(rep.disabled, ["ins_azimuth", "star_pitch"], "{rep:?}");
    assert_eq!(rep.skipped.len(), 1);
    assert!(!rep.parked, "no parking with a drive lost");
    assert!(
        sent_to(&mut r.frames, 2).is_empty(),
        "nothing is sent to the lost drive"
    );
    for n in [1, 3] {
        assert_eq!(
            power(&r.drives, n).await,
            PowerState::SwitchOnDisabled,
            "node {n}"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn a_lost_drive_ends_a_move_of_another_axis() {
    let mut r = rig();
    r.guard.connect(gimbal_config()).await.unwrap();
    let mut links = links(&r);
    let drives = r.drives.clone();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(300)).await;
        drives.inject(3, Fault::HeartbeatStop(true)).await;
    });
    // A long move (about 4 s at 90°/s); the heartbeat of the pitch drive stops after 0.3 s.
    let t0 = tokio::time::Instant::now();
    let r2 = tokio::select! {
        m = r.guard.move_axis(ShaftId::InsAzimuth, 350.0) => Err(m.map(|_| ())),
        l = links.lost() => Ok(link_lost(l)),
    };
    let lost = r2.expect("the link watch ends the move first");
    assert_eq!(lost.axis, "star_pitch");
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    let rep = r.guard.teardown().await;
    assert!(
        rep.quick_stopped.contains(&"ins_azimuth".to_string()),
        "{rep:?}"
    );
}

#[tokio::test(start_paused = true)]
async fn a_drive_faulting_while_it_stands_stops_the_run_wherever_it_is() {
    let (mut r, in_motion, mut links) = connected_with_motion().await;
    let drives = r.drives.clone();
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(300)).await;
        drives.inject(1, Fault::DriveFault(0x3210)).await;
    });
    // The star azimuth moves (marked as moving, as the run's motion marks it) while the INS
    // azimuth drive, standing, faults: the watch ends the move.
    let t0 = tokio::time::Instant::now();
    let stop = {
        let _moving = in_motion.during(ShaftId::StarAzimuth);
        tokio::select! {
            m = r.guard.move_axis(ShaftId::StarAzimuth, 350.0) => panic!("the move ended first: {:?}", m.map(|_| ())),
            s = links.lost() => s,
        }
    };
    let DriveStop::Fault(f) = &stop else {
        panic!("not a fault: {stop:?}")
    };
    assert_eq!(f.axis, ShaftId::InsAzimuth);
    assert_eq!(f.emcy.code, 0x3210);
    assert!(t0.elapsed() < Duration::from_secs(1), "{:?}", t0.elapsed());
    let e = BenchError::from(stop);
    assert_eq!(e.kind(), StopKind::DriveFault);
    // The message names the code's class and says what to do.
    assert!(e.to_string().contains("EMCY 3210 (voltage)"), "{e}");
    assert!(e.to_string().contains("holds no torque"), "{e}");
    let rep = r.guard.teardown().await;
    assert!(
        rep.quick_stopped.contains(&"star_azimuth".to_string()),
        "{rep:?}"
    );
    assert_eq!(
        power(&r.drives, 2).await,
        PowerState::SwitchOnDisabled,
        "the moving axis is disabled"
    );
}

#[tokio::test(start_paused = true)]
async fn a_fault_of_the_drive_being_moved_is_left_to_its_move() {
    let (mut r, in_motion, mut links) = connected_with_motion().await;
    // A stall of the pitch drive during its own move: a following-error fault that the gimbal
    // resets and retries once (the stall outlives the reset, so the retry fails too); the watch
    // does not pre-empt the move.
    r.drives.inject(3, Fault::Stall).await;
    let moved = {
        let _moving = in_motion.during(ShaftId::StarPitch);
        tokio::select! {
            m = r.guard.move_axis(ShaftId::StarPitch, 40.0) => m,
            s = links.lost() => panic!("the watch took the moving drive's fault: {s:?}"),
        }
    };
    let e = moved.unwrap_err();
    assert_eq!(e.stop_kind(), StopKind::DriveFault, "{e}");
    // No EMCY came since: nothing more resolves the watch.
    assert!(
        tokio::time::timeout(Duration::from_secs(2), links.lost())
            .await
            .is_err(),
        "the watch fired after the move had reported the fault"
    );
    let _ = r.guard.teardown().await;
}

#[tokio::test(start_paused = true)]
async fn no_set_point_goes_out_while_a_link_is_lost_or_to_a_drive_not_enabled() {
    let mut r = rig();
    r.guard.connect(gimbal_config()).await.unwrap();
    // A faulted drive: no set-point.
    r.drives.inject(3, Fault::DriveFault(0x7500)).await;
    tokio::time::sleep(Duration::from_millis(100)).await;
    let _ = sent_to(&mut r.frames, 3);
    let e = r
        .guard
        .move_axis(ShaftId::StarPitch, 10.0)
        .await
        .unwrap_err();
    assert!(matches!(e, DriveError::NotEnabled { .. }), "{e}");
    assert_eq!(e.stop_kind(), StopKind::MotionRefused);
    assert!(sent_to(&mut r.frames, 3).is_empty());
    // A lost link anywhere: no set-point to any drive.
    r.drives.inject(2, Fault::Silence(true)).await;
    let mut links = links(&r);
    links.lost().await;
    let _ = sent_to(&mut r.frames, 1);
    let e = r
        .guard
        .move_axis(ShaftId::InsAzimuth, 10.0)
        .await
        .unwrap_err();
    assert!(
        matches!(e, DriveError::LinkLost { ref axis, closed: false } if axis == "star_azimuth"),
        "{e}"
    );
    assert_eq!(e.stop_kind(), StopKind::HeartbeatLost);
    assert!(sent_to(&mut r.frames, 1).is_empty());
    r.guard.teardown().await;
}

#[tokio::test(start_paused = true)]
async fn a_panic_in_a_step_is_caught_and_the_teardown_after_it_runs() {
    let mut r = rig();
    r.guard.connect(gimbal_config()).await.unwrap();
    let body = async {
        r.guard.move_axis(ShaftId::StarPitch, 5.0).await.unwrap();
        if r.guard.gimbal().is_some() {
            panic!("a bug in a step");
        }
        Ok::<(), BenchError>(())
    };
    let stop = shaftcal::run::catch_panics(body).await.unwrap_err();
    assert!(stop.to_string().contains("a bug in a step"), "{stop}");
    assert_eq!(stop.kind(), StopKind::InternalError);
    assert_eq!(
        stop.outcome(),
        shaftcal::procedure::requirements::Verdict::Error
    );
    let rep = r.guard.teardown().await;
    assert!(rep.parked && rep.problems.is_empty(), "{rep:?}");
    for n in 1..=3 {
        assert_eq!(
            power(&r.drives, n).await,
            PowerState::SwitchOnDisabled,
            "node {n}"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn probe_reports_a_drive_without_heartbeat_as_an_error() {
    let r = rig();
    r.drives.inject(2, Fault::HeartbeatStop(true)).await;
    for (n, bad) in [(1u8, false), (2, true)] {
        let node = shaftcal::canopen::NodeId::new(n).unwrap();
        let (report, error) = shaftcal::canopen::probe::probe_drive(&r.master, node, 500).await;
        assert!(report.identity.is_some(), "the drive answers SDOs");
        assert_eq!(error.is_some(), bad, "node {n}: {error:?}");
        if let Some(e) = error {
            assert!(e.contains("no heartbeat"), "{e}");
        }
    }
}

#[tokio::test(start_paused = true)]
async fn a_drive_that_is_not_the_configured_one_is_refused_before_anything_is_written_to_it() {
    let mut r = rig();
    // The simulated drives report serial 0x5100_0000 + node and their device names.
    let mut cfg = gimbal_config();
    cfg.ins_azimuth.expect_serial = Some(0x5100_0001);
    cfg.ins_azimuth.expect_device_name = Some("SimGimbal-INS-Azimuth".into());
    cfg.star_pitch.expect_serial = Some(0x5100_0002);
    let _ = sent_to(&mut r.frames, 3);
    let err = r.guard.connect(cfg).await.unwrap_err();
    assert_eq!(err.stop_kind(), StopKind::ConnectFailed, "{err}");
    let text = err.to_string();
    assert!(
        text.contains("star_pitch") && text.contains("1358954499") && text.contains("1358954498"),
        "{text}"
    );
    // Node 3 was only read: SDO uploads (initiate and segment requests, client command
    // specifiers 2 and 3), no download.
    for f in sent_to(&mut r.frames, 3) {
        assert!(
            f.id == 0x603 && matches!(f.data[0] >> 5, 2 | 3),
            "written to the wrong drive: {f:?}"
        );
    }
    assert_eq!(power(&r.drives, 3).await, PowerState::SwitchOnDisabled);
    let rep = r.guard.teardown().await;
    tokio::time::sleep(Duration::from_millis(50)).await;
    for n in 1..=3 {
        assert_ne!(
            power(&r.drives, n).await,
            PowerState::OperationEnabled,
            "{rep:?}"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn the_configured_drives_connect() {
    let mut r = rig();
    let mut cfg = gimbal_config();
    for (a, n, name) in [
        (&mut cfg.ins_azimuth, 1, "SimGimbal-INS-Azimuth"),
        (&mut cfg.star_azimuth, 2, "SimGimbal-Star-Azimuth"),
        (&mut cfg.star_pitch, 3, "SimGimbal-Star-Pitch"),
    ] {
        a.expect_serial = Some(0x5100_0000 + n);
        a.expect_device_name = Some(name.into());
    }
    r.guard.connect(cfg).await.unwrap();
    r.guard.teardown().await;
}
