//! Recorder throughput and the control loop's wait on it (issue 5).
//!
//! * `record/sustained`: messages per second through the recorder to a finished file on disk,
//!   about 150-byte JSON `CanFrame` messages, queue drained, summary written and fsynced
//!   (`Backpressure::Block`, so nothing is dropped). Goal ≥ 500 000 msg/s.
//! * After criterion, the bench runs a 1 kHz CAN frame loop for 10 s with default options (a
//!   flush every second and at a simulated step boundary every 500 ms, fsync on each) and prints
//!   the worst, 99.9th percentile and median wait per `log` call. Goal: no wait over 1 ms.
//!
//! * The same two with a live view (`RecorderOptions::live`) and a stalled client: a
//!   WebSocket client subscribed to every channel that never reads. The SDK queues per client
//!   and drops the oldest, so no `log` call may be slower than without the client.
//!
//! `cargo bench --bench record`

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput};
use shaftcal::record::live::LiveView;
use shaftcal::record::messages::{AngleMeasurement, CanFrame, Direction, Face, Outcome};
use shaftcal::record::metadata::RunResult;
use shaftcal::record::{Backpressure, Recorder, RecorderOptions};

fn frame(i: u32) -> CanFrame {
    CanFrame::data(
        "can0",
        Direction::Rx,
        0x181 + (i & 0x7),
        false,
        &u64::from(i)
            .wrapping_mul(0x9e37_79b9_7f4a_7c15)
            .to_le_bytes(),
    )
}

fn result() -> RunResult {
    RunResult {
        outcome: Outcome::Pass,
        kind: shaftcal::record::messages::StopKind::Completed,
        reason: None,
        steps_passed: 0,
        steps_failed: 0,
    }
}

/// A live view with one client that subscribed to every channel and then stopped reading.
struct Stalled {
    live: LiveView,
    runtime: tokio::runtime::Runtime,
    clients: Vec<
        tokio_tungstenite::WebSocketStream<
            tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
        >,
    >,
}

impl Stalled {
    fn start() -> Self {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .expect("runtime");
        let live = runtime
            .block_on(LiveView::start(
                "127.0.0.1:0".parse().expect("addr"),
                "bench",
            ))
            .expect("live view");
        Self {
            live,
            runtime,
            clients: Vec::new(),
        }
    }

    /// Connects a client, subscribes to the `channels` advertised so far and stops reading.
    fn stall(&mut self, channels: usize) {
        use futures::{SinkExt as _, StreamExt as _};
        use tokio_tungstenite::tungstenite::{Message, client::IntoClientRequest as _};
        let addr = self.live.local_addr();
        let ws = self.runtime.block_on(async move {
            let mut request = format!("ws://{addr}")
                .into_client_request()
                .expect("request");
            request.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                "foxglove.sdk.v1".parse().expect("header"),
            );
            // A small receive buffer: the client's socket is full after a few messages.
            let socket = tokio::net::TcpSocket::new_v4().expect("socket");
            socket.set_recv_buffer_size(4096).expect("SO_RCVBUF");
            let stream = socket.connect(addr).await.expect("connect");
            let (mut ws, _) = tokio_tungstenite::client_async(
                request,
                tokio_tungstenite::MaybeTlsStream::Plain(stream),
            )
            .await
            .expect("handshake");
            let mut ids = Vec::new();
            while ids.len() < channels {
                if let Some(Ok(Message::Text(t))) = ws.next().await {
                    let v: serde_json::Value = serde_json::from_str(t.as_str()).expect("json");
                    if v["op"] == "advertise" {
                        ids.extend(
                            v["channels"]
                                .as_array()
                                .expect("channels")
                                .iter()
                                .map(|c| c["id"].clone()),
                        );
                    }
                }
            }
            let subs: Vec<_> = ids
                .iter()
                .enumerate()
                .map(|(k, id)| serde_json::json!({"id": k, "channelId": id}))
                .collect();
            ws.send(Message::text(
                serde_json::json!({"op": "subscribe", "subscriptions": subs}).to_string(),
            ))
            .await
            .expect("subscribe");
            ws
        });
        // Let the subscription take effect; from now on nobody reads this socket.
        std::thread::sleep(Duration::from_millis(200));
        self.clients.push(ws);
    }
}

/// Logs `n` frames and finishes; the time includes the drain, the summary and the fsync.
fn sustained(dir: &std::path::Path, n: u64, run: &mut u32, live: Option<&mut Stalled>) -> Duration {
    *run += 1;
    let path = dir.join(format!("sustained-{run}.mcap"));
    let rec = Recorder::create(
        &path,
        RecorderOptions {
            backpressure: Backpressure::Block,
            live: live.as_ref().map(|l| l.live.clone()),
            ..RecorderOptions::default()
        },
    )
    .expect("recorder");
    let can = rec.channel::<CanFrame>().expect("channel");
    if let Some(live) = live {
        live.stall(1);
    }
    let frames: Vec<CanFrame> = (0..1024).map(frame).collect();
    let start = Instant::now();
    for i in 0..n {
        can.log(&frames[(i % 1024) as usize]).expect("log");
    }
    let done = rec.finish(&result()).expect("finish");
    let elapsed = start.elapsed();
    assert_eq!(done.messages, n);
    std::fs::remove_file(&path).expect("remove");
    elapsed
}

fn benches(c: &mut Criterion, dir: &std::path::Path) {
    let sample = serde_json::to_vec(&frame(7)).expect("json").len();
    println!("CanFrame payload: {sample} bytes of JSON + the recorder's header stamp (~40)");

    let mut group = c.benchmark_group("record");
    group.throughput(Throughput::Elements(1));
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(10));
    let mut run = 0;
    group.bench_function("sustained", |b| {
        b.iter_custom(|iters| sustained(dir, iters, &mut run, None))
    });
    let mut stalled = Stalled::start();
    group.bench_function("sustained_live_stalled_client", |b| {
        b.iter_custom(|iters| sustained(dir, iters, &mut run, Some(&mut stalled)))
    });

    group.finish();
}

/// Percentiles of a set of waits.
struct Waits(Vec<Duration>);

impl Waits {
    fn summary(mut self) -> (Duration, Duration, Duration, usize) {
        self.0.sort();
        let at = |q: f64| self.0[((self.0.len() - 1) as f64 * q) as usize];
        let over = self
            .0
            .iter()
            .filter(|w| **w > Duration::from_millis(1))
            .count();
        (*self.0.last().expect("waits"), at(0.999), at(0.5), over)
    }
}

/// CPU time stolen from this virtual machine by its host so far (Linux `/proc/stat`), if known.
/// Stalls then happen inside any code, without a context switch of the calling thread.
fn steal() -> Option<Duration> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    let ticks: u64 = stat
        .lines()
        .next()?
        .split_whitespace()
        .nth(8)?
        .parse()
        .ok()?;
    // USER_HZ is 100 on Linux.
    Some(Duration::from_millis(ticks * 10))
}

/// Runs `f(i)` at 1 kHz for `n` periods and returns how long each call took.
fn paced(n: u32, mut f: impl FnMut(u32)) -> Waits {
    let stolen = steal();
    let mut waits = Vec::with_capacity(n as usize);
    let period = Duration::from_millis(1);
    let mut next = Instant::now() + period;
    for i in 0..n {
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        next += period;
        let t = Instant::now();
        f(i);
        waits.push(t.elapsed());
    }
    if let (Some(a), Some(b)) = (stolen, steal()) {
        println!(
            "  (CPU time stolen from this VM by its host during the run: {:?})",
            b - a
        );
    }
    Waits(waits)
}

/// The control loop's view: `log` at 1 kHz for `seconds`, with the writer flushing (and
/// fsyncing) every second and at step boundaries. A baseline loop that only builds the frame
/// shows the machine's own scheduling noise.
fn worst_wait_at_1khz(dir: &std::path::Path, seconds: u32, mut live: Option<Stalled>) {
    let n = seconds * 1000;
    let label = if live.is_some() {
        "record/1khz_live_stalled_client"
    } else {
        let (worst, p999, median, over) = paced(n, |i| {
            std::hint::black_box(frame(i));
        })
        .summary();
        println!(
            "record/1khz baseline (no recorder): worst {worst:?}, p99.9 {p999:?}, median {median:?}, {over} over 1 ms"
        );
        "record/1khz"
    };
    let rec = Recorder::create(
        dir.join(format!("{}.mcap", label.replace('/', "-"))),
        RecorderOptions {
            live: live.as_ref().map(|l| l.live.clone()),
            ..RecorderOptions::default()
        },
    )
    .expect("recorder");
    let can = rec.channel::<CanFrame>().expect("channel");
    let angles = rec.channel::<AngleMeasurement>().expect("channel");
    if let Some(live) = live.as_mut() {
        live.stall(2);
        // Fill the socket buffers and the SDK's queue for the client: from here on every
        // message for it pushes out the oldest, the steady state of a stalled client.
        for i in 0..50_000 {
            can.log(&frame(i)).expect("log");
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let waits = paced(n, |i| {
        can.log(&frame(i)).expect("log");
        if i.is_multiple_of(100) {
            angles
                .log(&AngleMeasurement {
                    instrument: "TS60".into(),
                    hz_deg: f64::from(i) * 1e-3,
                    v_deg: 90.0,
                    face: Face::I,
                    accuracy_arcsec: Some(0.5),
                    cross_incline_arcsec: None,
                    length_incline_arcsec: None,
                })
                .expect("log");
        }
        if i % 500 == 499 {
            rec.flush(); // a step boundary
        }
    });
    let health = rec.health();
    let done = rec.finish(&result()).expect("finish");
    let (worst, p999, median, over) = waits.summary();
    println!(
        "{label}: {n} log calls at 1 kHz over {seconds} s: worst {worst:?}, p99.9 {p999:?}, \
         median {median:?}, {over} over 1 ms; {} flushes, {} dropped, {} messages in the file; \
         goal (no wait over 1 ms) {}",
        health.flushes,
        health.dropped,
        done.messages,
        if over == 0 && health.dropped == 0 {
            "MET"
        } else {
            "MISSED"
        }
    );
}

fn main() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut c = Criterion::default().configure_from_args();
    benches(&mut c, dir.path());
    c.final_summary();
    // `cargo bench -- --test` (and `cargo test --benches`) only checks that benches run.
    let test_mode = std::env::args().any(|a| a == "--test");
    let seconds = if test_mode { 1 } else { 10 };
    worst_wait_at_1khz(dir.path(), seconds, None);
    worst_wait_at_1khz(dir.path(), seconds, Some(Stalled::start()));
}
