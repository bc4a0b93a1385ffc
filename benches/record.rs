//! Recorder throughput and the control loop's wait on it (issue 5).
//!
//! * `record/sustained`: messages per second through the recorder to a finished file on disk,
//!   about 150-byte JSON `CanFrame` messages, queue drained, summary written and fsynced
//!   (`Backpressure::Block`, so nothing is dropped). Goal ≥ 500 000 msg/s.
//! * After criterion, the bench runs a 1 kHz CAN frame loop for 10 s with default options (a
//!   flush every second and at a simulated step boundary every 500 ms, fsync on each) and prints
//!   the worst, 99.9th percentile and median wait per `log` call. Goal: no wait over 1 ms.
//!
//! `cargo bench --bench record`

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput};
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
        reason: None,
        steps_passed: 0,
        steps_failed: 0,
    }
}

/// Logs `n` frames and finishes; the time includes the drain, the summary and the fsync.
fn sustained(dir: &std::path::Path, n: u64, run: &mut u32) -> Duration {
    *run += 1;
    let path = dir.join(format!("sustained-{run}.mcap"));
    let rec = Recorder::create(
        &path,
        RecorderOptions {
            backpressure: Backpressure::Block,
            ..RecorderOptions::default()
        },
    )
    .expect("recorder");
    let can = rec.channel::<CanFrame>().expect("channel");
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
        b.iter_custom(|iters| sustained(dir, iters, &mut run))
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
fn worst_wait_at_1khz(dir: &std::path::Path, seconds: u32) {
    let n = seconds * 1000;
    let (worst, p999, median, over) = paced(n, |i| {
        std::hint::black_box(frame(i));
    })
    .summary();
    println!(
        "record/1khz baseline (no recorder): worst {worst:?}, p99.9 {p999:?}, median {median:?}, {over} over 1 ms"
    );
    let rec =
        Recorder::create(dir.join("1khz.mcap"), RecorderOptions::default()).expect("recorder");
    let can = rec.channel::<CanFrame>().expect("channel");
    let angles = rec.channel::<AngleMeasurement>().expect("channel");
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
        "record/1khz: {n} log calls at 1 kHz over {seconds} s: worst {worst:?}, p99.9 {p999:?}, \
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
    worst_wait_at_1khz(dir.path(), if test_mode { 1 } else { 10 });
}
