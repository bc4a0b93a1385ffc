//! Crash test: a recording process is killed with SIGKILL in the middle of a run; `recover`
//! keeps every message up to the last flush, and no completed step's measurements are lost.
//!
//! The test binary re-executes itself as the recording child (selected by an environment
//! variable). The child prints `FLUSHED step=<k> frames=<n>` once everything logged so far is
//! on disk; the parent kills it after the third such line, with more data logged after the last
//! flush and still unflushed (the flush interval is set to an hour).

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::ExitStatusExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use shaftcal::record::messages::{
    CanFrame, Direction, EventKind, Outcome, ProcedureEvent, StepResult,
};
use shaftcal::record::{
    Kind, Recorder, RecorderOptions, doctor, info, part_path, read_typed, recover,
};

const CHILD: &str = "SHAFTCAL_RECORD_CRASH_CHILD";
const FRAMES_PER_STEP: u32 = 500;
const STEPS_BEFORE_KILL: u32 = 3;
/// Logged after the last flush: enough to push part of the open chunk past the file buffer.
const UNFLUSHED_FRAMES: u32 = 40_000;

/// Frame `i`, with data that does not compress well (so that unflushed data reaches the disk).
fn frame(i: u32) -> CanFrame {
    // splitmix64
    let mut z = u64::from(i).wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    CanFrame::data("can0", Direction::Rx, 0x181, false, &z.to_le_bytes())
}

fn step_result(step: u32) -> StepResult {
    StepResult {
        step: format!("step {step}"),
        step_index: step,
        attempt: 1,
        measurement: "tilt_x".into(),
        value: Some(f64::from(step) * 1.5),
        unit: "arcsec".into(),
        low: Some(-30.0),
        high: Some(30.0),
        outcome: Outcome::Pass,
    }
}

fn event(kind: EventKind, step: u32) -> ProcedureEvent {
    ProcedureEvent {
        kind,
        step: format!("step {step}"),
        step_index: step,
        attempt: 1,
        text: None,
        outcome: (kind == EventKind::StepEnd).then_some(Outcome::Pass),
    }
}

/// The recording child: runs steps forever; never returns.
fn child(path: &Path) -> ! {
    let options = RecorderOptions {
        // Only the explicit step-boundary flushes close chunks.
        flush_interval: Duration::from_secs(3600),
        chunk_size: 16 * 1024 * 1024,
        ..RecorderOptions::default()
    };
    // If the parent test dies, its end of our stdin closes: follow it instead of lingering.
    std::thread::spawn(|| {
        let _ = std::io::copy(&mut std::io::stdin(), &mut std::io::sink());
        std::process::exit(3);
    });
    let rec = Recorder::create(path, options).unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    let events = rec.channel::<ProcedureEvent>().unwrap();
    let results = rec.channel::<StepResult>().unwrap();
    let mut n = 0;
    let mut stdout = std::io::stdout();
    for step in 0.. {
        events.log(&event(EventKind::StepStart, step)).unwrap();
        for _ in 0..FRAMES_PER_STEP {
            can.log(&frame(n)).unwrap();
            n += 1;
        }
        if step >= STEPS_BEFORE_KILL {
            // Logged, never flushed. Wait until the writer has taken all of it (it is then
            // partly in the file, partly in buffers), say so, and wait to be killed.
            for _ in 0..UNFLUSHED_FRAMES {
                can.log(&frame(n)).unwrap();
                n += 1;
            }
            let logged = u64::from(n) + u64::from(step) * 3 + 1;
            while rec.health().written < logged {
                std::thread::yield_now();
            }
            writeln!(stdout, "UNFLUSHED frames={n}").unwrap();
            stdout.flush().unwrap();
            loop {
                std::thread::park();
            }
        }
        results.log(&step_result(step)).unwrap();
        events.log(&event(EventKind::StepEnd, step)).unwrap();
        rec.flush_and_wait().unwrap();
        writeln!(stdout, "FLUSHED step={step} frames={n}").unwrap();
        stdout.flush().unwrap();
    }
    unreachable!("the step loop is endless")
}

/// Kills the child if an assertion fails before the test kills it on purpose.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn sigkill_mid_run_loses_nothing_before_the_last_flush() {
    if let Some(path) = std::env::var_os(CHILD) {
        child(Path::new(&path));
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crash.mcap");
    let child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "sigkill_mid_run_loses_nothing_before_the_last_flush",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD, &path)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    // Lines arrive through a thread so that a stuck child fails the test instead of hanging it.
    let (tx, lines) = std::sync::mpsc::channel();
    let stdout = child.0.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut flushed_frames = 0;
    let mut flushed_steps = 0;
    let mut unflushed = false;
    while !unflushed {
        let line = match lines.recv_timeout(Duration::from_secs(120)) {
            Ok(line) => line.unwrap(),
            Err(e) => {
                panic!("the child stopped talking ({e}) after {flushed_steps} steps");
            }
        };
        // libtest prints `test NAME ... ` without a newline before the child's first line.
        if line.contains("UNFLUSHED ") {
            unflushed = true;
        } else if let Some(at) = line.find("FLUSHED step=") {
            let frames = line[at..].split("frames=").nth(1).unwrap();
            flushed_frames = frames.parse::<u32>().unwrap();
            flushed_steps += 1;
        }
    }
    assert_eq!(flushed_steps, STEPS_BEFORE_KILL);
    // `Child::kill` is SIGKILL on Unix: no destructor, no `finish()`, no flush.
    child.0.kill().unwrap();
    let status = child.0.wait().unwrap();
    assert_eq!(status.signal(), Some(9), "{status:?}");

    let part = part_path(&path);
    assert!(
        !path.exists(),
        "an unfinished run must not get its final name"
    );
    let report = doctor(&part).unwrap();
    assert!(!report.is_healthy(), "{report}");
    assert!(!report.finished);
    assert!(
        report
            .errors()
            .any(|d| d.kind == Kind::Truncated && d.message.contains("unfinished chunk")),
        "{report}"
    );
    // Readers that need a clean file refuse the crashed one instead of returning a part.
    assert!(read_typed::<CanFrame>(&part, "/can/frames").is_err());
    // info still lists what is there.
    let partial = info(&part).unwrap();
    assert!(!partial.finished);
    assert!(partial.messages >= u64::from(flushed_frames));

    let recovered = dir.path().join("recovered.mcap");
    let rr = recover(&part, &recovered).unwrap();
    println!("flushed {flushed_frames} frames before SIGKILL\n{rr}");
    assert!(!rr.input_finished);
    assert!(rr.messages_recovered >= u64::from(flushed_frames), "{rr}");
    // The open chunk reached the disk in part; its messages cannot be trusted and are counted
    // as lost, of unknown number.
    assert!(rr.bytes_lost > 0, "{rr}");
    assert!(rr.lost_count_unknown, "{rr}");
    assert!(!rr.is_lossless());
    assert_eq!(rr.metadata_recovered, 1, "{rr}"); // `software`
    let text = rr.to_string();
    assert!(text.contains("wrote"), "{text}");

    let out = doctor(&recovered).unwrap();
    assert!(out.is_healthy(), "{out}");
    assert!(out.finished);

    // Every frame logged before the last flush, in order, with its content.
    let frames = read_typed::<CanFrame>(&recovered, "/can/frames").unwrap();
    assert!(frames.len() >= flushed_frames as usize);
    for (i, m) in frames.iter().enumerate() {
        assert_eq!(m.sequence, i as u32);
        assert_eq!(m.payload, frame(i as u32));
    }
    // Every completed step's result and its end event.
    let results = read_typed::<StepResult>(&recovered, "/procedure/result").unwrap();
    let results: Vec<StepResult> = results.into_iter().map(|m| m.payload).collect();
    let expected: Vec<StepResult> = (0..STEPS_BEFORE_KILL).map(step_result).collect();
    assert_eq!(results, expected);
    let ends = read_typed::<ProcedureEvent>(&recovered, "/procedure/event")
        .unwrap()
        .into_iter()
        .filter(|m| m.payload.kind == EventKind::StepEnd)
        .count();
    assert_eq!(ends, STEPS_BEFORE_KILL as usize);
}
