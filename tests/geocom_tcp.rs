//! The GeoCOM driver over TCP, as a bench with a serial-device server reaches its theodolite:
//! `Client::open("tcp://127.0.0.1:PORT", ..)` against the simulated instrument served by
//! `shaftcal_sim::geocom::tcp::bind_tcp` in this process, and the `tcp://` port of the bench
//! configuration.
//!
//! Real time is used (a paused clock would auto-advance while a socket is pending); nothing
//! sleeps to order events and no assertion is on a duration.

mod geocom_support;

use std::time::Duration;

use geocom_support::{config, target};
use shaftcal::config::{BenchConfig, ConfigError};
use shaftcal::geocom::{
    AttemptOutcome, Client, ClientOptions, Error, Face, InclineMode, LinkError, NoOperator, Port,
};
use shaftcal::sim::bench::ShaftState;
use shaftcal::sim::geocom::tcp::{TcpServer, bind_tcp};
use shaftcal::sim::geocom::{Fault, ScheduledFault, SimTheodolite, TheodoliteConfig};
use shaftcal::sim::model::rot::{rad_to_as, wrap_pi};
use shaftcal::sim::theodolite::{Face as SimFace, Sighting, ideal_angles};

fn opts() -> ClientOptions {
    ClientOptions {
        timeout: Duration::from_secs(5),
        motion_timeout: Duration::from_secs(10),
        ..ClientOptions::default()
    }
}

async fn serve(cfg: TheodoliteConfig) -> TcpServer {
    let sim = SimTheodolite::new(cfg, ShaftState::default());
    sim.set_target(Some(Sighting::fixed(target())));
    bind_tcp("127.0.0.1:0", sim)
        .await
        .expect("bind the listener")
}

async fn open(server: &TcpServer) -> Client<Port> {
    // The baud rate is the serial-device server's business: any value is ignored.
    Client::open(&format!("tcp://{}", server.addr), 0, opts())
        .await
        .expect("connect over TCP")
}

#[tokio::test]
async fn identify_and_a_two_face_measurement_over_tcp() {
    let cfg = config();
    let server = serve(cfg.clone()).await;
    let mut c = open(&server).await;
    let info = c.identify().await.unwrap();
    assert_eq!(info.name, cfg.identity.name);
    assert_eq!(info.serial, i64::from(cfg.identity.serial));
    let fw = info.firmware.expect("CSV_GetSWVersion");
    assert_eq!(
        [fw.release, fw.version, fw.subversion],
        cfg.identity.firmware.map(i64::from)
    );
    assert_eq!(info.motorized, Some(cfg.motorized));

    let pair = c
        .measure_two_face(InclineMode::Measure, &mut NoOperator)
        .await
        .unwrap();
    assert_eq!(server.theodolite.face(), SimFace::II);
    assert_eq!(pair.face_one.face, Face::I);
    assert_eq!(pair.face_two.face, Face::II);
    let e = &cfg.errors;
    let (hz, z) = ideal_angles(&target(), e.circle_zero);
    assert!(rad_to_as(wrap_pi(pair.hz() - hz)).abs() < 0.01);
    assert!(rad_to_as(pair.zenith() - z).abs() < 0.01);
    let expect_ca = e.collimation / z.sin() + e.tilt_axis * z.cos() / z.sin();
    assert!(rad_to_as(pair.collimation_term() - expect_ca).abs() < 0.01);
    assert!(rad_to_as(pair.index() - e.vertical_index).abs() < 0.01);
    // TCP carries the replies and nothing else.
    let (log, _) = c.take_exchanges();
    assert!(log.iter().all(|e| e.discarded.is_empty()), "{log:?}");
}

#[tokio::test]
async fn a_disconnect_is_a_link_error_and_the_server_takes_a_new_connection() {
    let server = serve(config()).await;
    let mut c = open(&server).await;
    c.identify().await.unwrap();
    // One line per attempt so far: the next request is the one the instrument drops on.
    let sent = c.exchanges().count() as u64;
    server
        .theodolite
        .inject(ScheduledFault::on_request(sent + 1, Fault::Disconnect));
    let err = c.face().await.unwrap_err();
    // Not a timeout: the closed socket ends the call at once, without retries.
    assert!(
        matches!(err, Error::Link(LinkError::Closed | LinkError::Io(_))),
        "{err}"
    );
    let last = c.exchanges().last().unwrap();
    assert!(
        matches!(
            last.outcome,
            AttemptOutcome::Closed | AttemptOutcome::Io { .. }
        ),
        "{last:?}"
    );
    assert_eq!(last.attempt, 1);

    let mut again = open(&server).await;
    assert_eq!(again.face().await.unwrap(), Face::I);
}

#[tokio::test]
async fn a_closed_port_is_refused_with_what_to_check() {
    // Bind, note the port, stop: nothing listens there now.
    let server = serve(config()).await;
    let addr = server.addr;
    server.task.abort();
    let _ = server.task.await;
    let address = format!("tcp://{addr}");
    let err = Client::open(&address, 115_200, opts()).await.unwrap_err();
    match &err {
        Error::Link(LinkError::Refused { port, .. }) => assert_eq!(*port, addr.port()),
        other => panic!("expected a refused connection, got: {other}"),
    }
    let msg = err.to_string();
    assert!(msg.starts_with(&address), "{msg}");
    assert!(msg.contains("serial-device server"), "{msg}");
}

#[tokio::test]
async fn a_bad_tcp_address_is_refused_before_connecting() {
    let err = Client::open("tcp://127.0.0.1", 115_200, opts())
        .await
        .unwrap_err();
    assert!(matches!(err, Error::Link(LinkError::Address(_))), "{err}");
    assert!(err.to_string().contains("tcp://HOST:PORT"), "{err}");
}

const DEFAULT: &str = include_str!("../bench-configs/default.toml");

/// The default configuration with `port = <port>` in `[theodolites.T1]`, and the 1-based line
/// it is on.
fn with_port(port: &str) -> (String, usize) {
    let header = "[theodolites.T1]";
    let at = DEFAULT.find(header).expect(header) + header.len();
    let text = format!("{}\nport = \"{port}\"{}", &DEFAULT[..at], &DEFAULT[at..]);
    let line = DEFAULT[..at].lines().count() + 1;
    (text, line)
}

#[test]
fn a_tcp_port_without_a_port_number_is_refused_at_its_position() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.toml");
    let (text, line) = with_port("tcp://host");
    std::fs::write(&path, &text).unwrap();
    let err = BenchConfig::from_file(&path).unwrap_err();
    let ConfigError::At {
        line: l,
        column,
        ref message,
        ..
    } = err
    else {
        panic!("expected a positioned error, got: {err}");
    };
    assert_eq!((l, column), (line, 8), "{err}");
    assert!(message.contains("theodolites.T1.port"), "{message}");
    assert!(message.contains("tcp://HOST:PORT"), "{message}");
    let shown = err.to_string();
    assert!(
        shown.starts_with(&format!("{}:{line}:8: ", path.display())),
        "{shown}"
    );
}

#[test]
fn tcp_ports_the_configuration_accepts_and_refuses() {
    for good in [
        "tcp://192.168.1.50:4001",
        "tcp://nport-7.lab:950",
        "tcp://[::1]:4001",
    ] {
        let (text, _) = with_port(good);
        let cfg = BenchConfig::from_toml(&text, "bench.toml").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cfg.theodolites["T1"].port.as_deref(), Some(good));
    }
    for bad in [
        "tcp://host:0",
        "tcp://host:65536",
        "tcp://:4001",
        "telnet://host:23",
    ] {
        let (text, line) = with_port(bad);
        let err = BenchConfig::from_toml(&text, "bench.toml").unwrap_err();
        assert!(
            err.to_string()
                .starts_with(&format!("bench.toml:{line}:8: theodolites.T1.port: ")),
            "{bad}: {err}"
        );
    }
}
