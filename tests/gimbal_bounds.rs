//! Bounded waits of the motion layer (issue 12), on virtual time against the simulated drives:
//! teardown ends in bounded time when a drive never settles (and disables it, saying so), and a
//! plan outside a drive's own limits (0x607D) is refused right after connect, before anything is
//! enabled.
//!
//! `cargo test --test gimbal_bounds -- --nocapture` prints the teardown time.

mod can_support;

use std::time::Duration;

use can_support::{attach_drives, gimbal_config};
use shaftcal::can::mem::MemBus;
use shaftcal::canopen::cia402::State;
use shaftcal::canopen::master::{Master, MasterConfig};
use shaftcal::gimbal::{AxisError, Gimbal, ShaftId, TeardownBounds};
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::BusConfig;

#[tokio::test(start_paused = true)]
async fn teardown_is_bounded_when_a_drive_never_settles() {
    let bus = MemBus::default();
    attach_drives(&bus, BusConfig::bench(1.0), ShaftState::default());
    let (master, _tasks) = Master::start(bus.port(), MasterConfig::default());
    let mut cfg = gimbal_config();
    // `settle_dwell_ms = 2^63-1` of issue 12: the park of this axis can never settle.
    cfg.star_pitch.settle_dwell_ms = i64::MAX as u64;
    cfg.park_deg = [0.0, 0.0, 10.0];
    let mut g = Gimbal::connect(&master, cfg).await.unwrap();
    let bounds = TeardownBounds {
        park: Duration::from_secs(20),
    };
    let start = tokio::time::Instant::now();
    let report = g.teardown(bounds).await;
    let took = start.elapsed();
    println!(
        "teardown with a drive that never settles: {took:?} (bound {:?})",
        bounds.park
    );
    assert!(!report.parked);
    assert!(
        report
            .problems
            .iter()
            .any(|p| p.contains("star_pitch") && p.contains("not settled")),
        "{report:?}"
    );
    // The park bound plus one SDO exchange per disable, nothing open-ended.
    assert!(took <= bounds.park + Duration::from_secs(5), "{took:?}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    for id in ShaftId::ALL {
        assert_ne!(
            g.axis(id).status().state,
            Some(State::OperationEnabled),
            "{id:?} left enabled"
        );
    }
}

#[tokio::test(start_paused = true)]
async fn plan_outside_the_drive_limits_is_refused_at_connect() {
    let bus = MemBus::default();
    attach_drives(&bus, BusConfig::bench(1.0), ShaftState::default());
    let (master, _tasks) = Master::start(bus.port(), MasterConfig::default());
    let mut cfg = gimbal_config();
    // Configured wider than the drive (0x607D: ±81°), with a plan that needs 85°.
    cfg.star_pitch.min_deg = Some(-90.0);
    cfg.star_pitch.max_deg = Some(90.0);
    cfg.plan_deg[2] = vec![-80.0, 0.0, 85.0];
    let e = Gimbal::connect(&master, cfg).await.unwrap_err();
    assert!(
        matches!(e, AxisError::PlanOutsideDriveLimits { target_deg, .. } if target_deg == 85.0),
        "{e}"
    );
    assert!(e.to_string().contains("nothing has moved"), "{e}");
}
