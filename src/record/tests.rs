//! Unit tests of the recorder's plumbing; file round trips live in `tests/record_*.rs`.

use super::messages::{LogLevel, LogLine, Outcome, StopKind, samples};
use super::metadata::RunResult;
use super::*;

fn pass() -> RunResult {
    RunResult {
        outcome: Outcome::Pass,
        kind: StopKind::Completed,
        reason: None,
        steps_passed: 1,
        steps_failed: 0,
    }
}

#[test]
fn part_path_appends_part() {
    assert_eq!(
        part_path(Path::new("/x/run.mcap")),
        PathBuf::from("/x/run.mcap.part")
    );
}

#[test]
fn run_clock_is_monotonic_and_anchored() {
    let clock = RunClock::start();
    let a = Instant::now();
    let b = a + Duration::from_millis(5);
    assert_eq!(clock.unix_ns(b) - clock.unix_ns(a), 5_000_000);
    let before = clock.origin - Duration::from_millis(1);
    assert_eq!(clock.origin_unix_ns - clock.unix_ns(before), 1_000_000);
    // Anchored to the wall clock: after 2020.
    assert!(clock.now_ns() > 1_577_836_800_000_000_000);
}

#[test]
fn refuses_to_overwrite_a_recording() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    std::fs::write(&path, b"old").unwrap();
    assert!(matches!(
        Recorder::create(&path, RecorderOptions::default()),
        Err(RecordError::Create { .. })
    ));
    let path = dir.path().join("other.mcap");
    std::fs::write(part_path(&path), b"old").unwrap();
    assert!(Recorder::create(&path, RecorderOptions::default()).is_err());
    assert_eq!(std::fs::read(part_path(&path)).unwrap(), b"old");
}

#[test]
fn same_topic_same_channel_other_schema_conflicts() {
    let dir = tempfile::tempdir().unwrap();
    let rec = Recorder::create(dir.path().join("r.mcap"), RecorderOptions::default()).unwrap();
    let a = rec.channel::<LogLine>().unwrap();
    let b = rec.channel_on::<LogLine>("/log").unwrap();
    assert_eq!(a.id, b.id);
    assert!(matches!(
        rec.channel_on::<messages::CanFrame>("/log"),
        Err(RecordError::TopicConflict { .. })
    ));
    let c = rec.channel_on::<LogLine>("/log/other").unwrap();
    assert_ne!(a.id, c.id);
    // Both /log handles share one sequence counter.
    a.log(&LogLine::new(LogLevel::Info, "t", "one")).unwrap();
    b.log(&LogLine::new(LogLevel::Info, "t", "two")).unwrap();
    assert_eq!(a.seq.load(Ordering::Relaxed), 2);
    let done = rec.finish(&pass()).unwrap();
    assert_eq!(done.messages, 2);
    assert_eq!(done.channels, 2);
}

#[test]
fn non_finite_values_are_refused_not_written_as_null() {
    let dir = tempfile::tempdir().unwrap();
    let rec = Recorder::create(dir.path().join("r.mcap"), RecorderOptions::default()).unwrap();
    let ch = rec.channel::<messages::AngleMeasurement>().unwrap();
    let mut angle = samples::angle();
    angle.hz_deg = f64::NAN;
    assert!(matches!(ch.log(&angle), Err(RecordError::Encode(_))));
    assert_eq!(rec.finish(&pass()).unwrap().messages, 0);
}

#[test]
fn a_full_queue_drops_counts_and_reports() {
    let dir = tempfile::tempdir().unwrap();
    let options = RecorderOptions {
        queue_capacity: 1,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(dir.path().join("r.mcap"), options).unwrap();
    let ch = rec.channel::<LogLine>().unwrap();
    let line = LogLine::new(LogLevel::Info, "t", "x");
    // Stall the writer: from here on at most one message fits in the queue.
    let (go, hold) = sync_channel(0);
    rec.tx.send(Cmd::Hold(hold)).unwrap();
    let results: Vec<_> = (0..3).map(|_| ch.log(&line)).collect();
    let rejected = results
        .iter()
        .filter(|r| matches!(r, Err(RecordError::QueueFull { capacity: 1 })))
        .count() as u64;
    assert!(rejected >= 2, "{results:?}");
    drop(go);
    let health = rec.health();
    assert_eq!(health.dropped, rejected);
    assert!(!health.is_ok());
    let done = rec.finish(&pass()).unwrap();
    assert_eq!(done.dropped, rejected);
    assert_eq!(done.messages, 3 - rejected);
}

#[test]
fn a_write_error_surfaces_in_health_log_and_finish() {
    // /dev/full accepts the open and fails every write with ENOSPC.
    let full = Path::new("/dev/full");
    if !full.exists() {
        eprintln!("skipping: no /dev/full on this system");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    std::os::unix::fs::symlink(full, part_path(&path)).unwrap();
    // `create` refuses an existing `.part`; build the recorder on the symlink by hand.
    let file = OpenOptions::new()
        .write(true)
        .open(part_path(&path))
        .unwrap();
    let rec = Recorder::with_file(path.clone(), file, RecorderOptions::default()).unwrap();
    let line = LogLine::new(LogLevel::Info, "t", "x");
    // The writer first touches the disk when a chunk closes or its buffer fills, so the error
    // may or may not have shown yet; if it has, it must be the writer's failure.
    if let Err(e) = rec.channel::<LogLine>().and_then(|ch| ch.log(&line)) {
        assert!(matches!(e, RecordError::WriterFailed { .. }), "{e}");
    }
    let flushed = rec.flush_and_wait();
    assert!(
        matches!(&flushed, Err(RecordError::WriterFailed { reason }) if reason.contains("space")),
        "{flushed:?}"
    );
    let health = rec.health();
    assert!(health.failure.is_some(), "{health:?}");
    assert!(matches!(
        rec.log(&line),
        Err(RecordError::WriterFailed { .. })
    ));
    assert!(matches!(
        rec.finish(&pass()),
        Err(RecordError::WriterFailed { .. })
    ));
    assert!(
        !path.exists(),
        "a failed recording must not get its final name"
    );
}

#[test]
fn dropping_without_finish_closes_the_part_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.mcap");
    {
        let rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
        rec.log(&samples::log()).unwrap();
    }
    assert!(!path.exists());
    let report = doctor(part_path(&path)).unwrap();
    assert!(report.is_healthy(), "{report}");
    assert!(report.finished);
    assert_eq!(report.messages, 1);
    assert!(
        report
            .warnings()
            .any(|w| w.message.contains("no `result` metadata record")),
        "{report}"
    );
}

#[test]
fn handles_can_be_shared_across_threads() {
    fn shareable<T: Send + Sync>() {}
    shareable::<Recorder>();
    shareable::<Channel<LogLine>>();
}
