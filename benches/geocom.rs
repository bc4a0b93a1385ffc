//! GeoCOM exchange timing.
//!
//! * `geocom_get_angle1_duplex`: driver + simulator cost of one TMC_GetAngle1 exchange over an
//!   in-memory duplex (no wire-time emulation).
//! * `geocom_get_angle1_pty_115200`: one exchange over a real pseudo-terminal with wire-time
//!   emulation at 115200 baud. Before it runs, the bench prints the figure of issue 3: the mean
//!   exchange time divided by the wire time of its bytes (8N1, 10 bits per byte; goal ≤ 1.10).

use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use shaftcal::geocom::{Client, ClientOptions, InclineMode};
use shaftcal::sim::bench::ShaftState;
use shaftcal::sim::geocom::{SimTheodolite, TheodoliteConfig, serve, serve_pty, wire_time};
use shaftcal::sim::theodolite::{Mirror, SightingSpec};

const BAUD: u32 = 115_200;

fn config(wire_baud: Option<u32>) -> TheodoliteConfig {
    TheodoliteConfig {
        wire_baud,
        sighting: Some(SightingSpec::Autocollimation {
            mirror: Mirror::PPlusX,
        }),
        ..TheodoliteConfig::default()
    }
}

fn bench(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");

    let mut duplex_client = rt.block_on(async {
        let (a, b) = tokio::io::duplex(4096);
        let sim = SimTheodolite::new(config(None), ShaftState::default());
        tokio::spawn(serve(b, sim));
        Client::connect(a, ClientOptions::default())
            .await
            .expect("connect over duplex")
    });
    c.bench_function("geocom_get_angle1_duplex", |b| {
        b.iter(|| {
            rt.block_on(duplex_client.angle_complete(InclineMode::Measure))
                .expect("GetAngle1")
        })
    });

    let (mut pty_client, _server) = rt.block_on(async {
        let server = serve_pty(config(Some(BAUD)), ShaftState::default()).expect("pty");
        let path = server.path.to_string_lossy().into_owned();
        let client = Client::open(&path, BAUD, ClientOptions::default())
            .await
            .expect("open pty");
        (client, server)
    });

    // The ratio figure: N exchanges, mean time over mean wire time.
    let n = 200u32;
    let _ = pty_client.take_exchanges();
    let elapsed = rt.block_on(async {
        let t0 = Instant::now();
        for _ in 0..n {
            pty_client
                .angle_complete(InclineMode::Measure)
                .await
                .expect("GetAngle1");
        }
        t0.elapsed()
    });
    let (log, _) = pty_client.take_exchanges();
    let bytes: usize = log
        .iter()
        .map(|e| 1 + e.request.len() + 2 + e.reply.as_ref().map_or(0, |r| r.len() + 2))
        .sum();
    let wire = wire_time(bytes, BAUD);
    let ratio = elapsed.as_secs_f64() / wire.as_secs_f64();
    eprintln!(
        "geocom: TMC_GetAngle1 over a PTY at {BAUD} baud: {:.3} ms per exchange, wire time {:.3} ms \
         ({} bytes), ratio {ratio:.3} (goal <= 1.10)",
        elapsed.as_secs_f64() * 1e3 / f64::from(n),
        wire.as_secs_f64() * 1e3 / f64::from(n),
        bytes / n as usize,
    );

    let mut group = c.benchmark_group("geocom_pty");
    group
        .sample_size(20)
        .measurement_time(Duration::from_secs(3));
    group.bench_function("geocom_get_angle1_pty_115200", |b| {
        b.iter(|| {
            rt.block_on(pty_client.angle_complete(InclineMode::Measure))
                .expect("GetAngle1")
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
