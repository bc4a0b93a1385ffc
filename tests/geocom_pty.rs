//! The GeoCOM driver against the simulated instrument over a real pseudo-terminal, as shipped:
//! the simulator holds the master, the driver opens the slave path with tokio-serial.
//!
//! Real time is used here (a paused clock would auto-advance while the PTY is pending), so the
//! timeouts are short and nothing sleeps to order events.

use std::time::{Duration, Instant};

use shaftcal::geocom::{
    Client, ClientOptions, Error, Face, InclineMode, LinkError, NoOperator, Port,
};
use shaftcal::sim::bench::ShaftState;
use shaftcal::sim::geocom::{
    Fault, PtyServer, ScheduledFault, TheodoliteConfig, serve_pty, wire_time,
};
use shaftcal::sim::theodolite::{Mirror, SightingSpec};

fn config() -> TheodoliteConfig {
    TheodoliteConfig {
        sighting: Some(SightingSpec::Autocollimation {
            mirror: Mirror::PPlusX,
        }),
        settle_time: 0.0,
        slew_rate: 360f64.to_radians(),
        ..TheodoliteConfig::default()
    }
}

fn opts() -> ClientOptions {
    ClientOptions {
        timeout: Duration::from_millis(500),
        motion_timeout: Duration::from_secs(5),
        ..ClientOptions::default()
    }
}

async fn open(server: &PtyServer) -> Client<Port> {
    Client::open(&server.path.to_string_lossy(), 115_200, opts())
        .await
        .expect("open the PTY slave")
}

#[tokio::test]
async fn identify_and_two_faces_over_a_pty() {
    let server = serve_pty(config(), ShaftState::default()).unwrap();
    assert!(server.path.exists(), "{}", server.path.display());
    let mut c = open(&server).await;
    let info = c.identify().await.unwrap();
    assert_eq!(info.name, "TM30");
    assert_eq!(info.motorized, Some(true));
    let pair = c
        .measure_two_face(InclineMode::Measure, &mut NoOperator)
        .await
        .unwrap();
    assert_eq!(pair.face_two.face, Face::II);
    // Raw mode, no echo: nothing but replies came back.
    let (log, _) = c.take_exchanges();
    assert!(log.iter().all(|e| e.discarded.is_empty()), "{log:?}");
    assert!(log.iter().all(|e| e.reply.is_some()));
}

#[tokio::test]
async fn a_second_client_can_connect_after_the_first_leaves() {
    let server = serve_pty(config(), ShaftState::default()).unwrap();
    let mut first = open(&server).await;
    first.face().await.unwrap();
    drop(first);
    let mut second = open(&server).await;
    assert_eq!(second.face().await.unwrap(), Face::I);
}

#[tokio::test]
async fn faults_over_a_pty_end_in_retry_or_typed_error() {
    let server = serve_pty(config(), ShaftState::default()).unwrap();
    let mut c = open(&server).await;
    let sim = &server.theodolite;
    sim.inject(ScheduledFault::on_rpc(2003, 1, Fault::NoReply));
    sim.inject(ScheduledFault::on_rpc(
        2003,
        2,
        Fault::Garbage {
            len: 64,
            terminated: false,
        },
    ));
    sim.inject(ScheduledFault::on_rpc(2003, 3, Fault::CorruptCrc));
    sim.inject(ScheduledFault::on_rpc(
        2003,
        4,
        Fault::Split {
            at: 10,
            gap: Duration::from_millis(50),
        },
    ));
    for _ in 0..3 {
        c.angle_complete(InclineMode::Measure).await.unwrap();
    }
    // The link drops: a typed error, promptly, not a hang.
    sim.inject(ScheduledFault::on_rpc(2026, 1, Fault::Disconnect));
    let t0 = Instant::now();
    let err = c.face().await.unwrap_err();
    assert!(
        matches!(err, Error::Link(LinkError::Closed | LinkError::Io(_))),
        "{err}"
    );
    assert!(t0.elapsed() < Duration::from_secs(2));
}

#[tokio::test]
async fn wire_time_emulation_paces_the_exchange() {
    let baud = 9600;
    let server = serve_pty(
        TheodoliteConfig {
            wire_baud: Some(baud),
            ..config()
        },
        ShaftState::default(),
    )
    .unwrap();
    let mut c = open(&server).await;
    let _ = c.take_exchanges();
    let t0 = Instant::now();
    c.angle_complete(InclineMode::Measure).await.unwrap();
    let elapsed = t0.elapsed();
    let (log, _) = c.take_exchanges();
    let e = &log[0];
    let bytes = 1 + e.request.len() + 2 + e.reply.as_ref().unwrap().len() + 2;
    let wire = wire_time(bytes, baud);
    // At 9600 baud about 150 bytes take about 160 ms on the wire: the exchange cannot be faster.
    assert!(elapsed >= wire, "{elapsed:?} < {wire:?}");
    assert!(elapsed < wire * 3, "{elapsed:?} vs {wire:?}");
}
