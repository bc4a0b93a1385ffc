//! Corruption and truncation: a flipped byte anywhere is reported by `doctor`, readers refuse
//! the damaged file instead of reading it back silently, and `recover` keeps every intact chunk
//! and says exactly what was lost.

use std::path::{Path, PathBuf};

use shaftcal::record::messages::{CanFrame, Direction, Outcome};
use shaftcal::record::metadata::{RunResult, UnitUnderTest};
use shaftcal::record::{
    Backpressure, Kind, RecordError, Recorder, RecorderOptions, doctor, read_typed, recover,
};

const FRAMES: u32 = 1500;

fn frame(i: u32) -> CanFrame {
    let dir = if i.is_multiple_of(3) {
        Direction::Tx
    } else {
        Direction::Rx
    };
    CanFrame::data(
        "can0",
        dir,
        0x200 + (i % 16),
        false,
        &(i * 7919).to_le_bytes(),
    )
}

/// A finished recording of several small chunks, with metadata and an attachment.
fn sample(dir: &Path) -> (PathBuf, Vec<u8>) {
    let path = dir.join("sample.mcap");
    let options = RecorderOptions {
        chunk_size: 4 * 1024,
        backpressure: Backpressure::Block,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(&path, options).unwrap();
    rec.metadata(&UnitUnderTest {
        serial: "SN1".into(),
        part_number: "P".into(),
        revision: None,
        firmware: None,
    })
    .unwrap();
    rec.attach("bench.toml", "application/toml", b"x = 1\n".to_vec())
        .unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    for i in 0..FRAMES {
        can.log(&frame(i)).unwrap();
    }
    rec.finish(&RunResult {
        outcome: Outcome::Pass,
        kind: shaftcal::record::messages::StopKind::Completed,
        reason: None,
        steps_passed: 1,
        steps_failed: 0,
    })
    .unwrap();
    let bytes = std::fs::read(&path).unwrap();
    (path, bytes)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, bytes).unwrap();
    path
}

#[test]
fn the_clean_sample_is_healthy() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = sample(dir.path());
    let report = doctor(&path).unwrap();
    assert!(report.is_healthy(), "{report}");
    assert_eq!(report.diagnostics, vec![]);
    assert!(report.chunks >= 5, "{report}");
    assert_eq!(report.messages, u64::from(FRAMES));
}

#[test]
fn a_flipped_byte_anywhere_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let (_, clean) = sample(dir.path());
    // Every 29th byte and the last 40 (footer and end magic), one bit and whole bytes.
    let mut offsets: Vec<usize> = (0..clean.len()).step_by(29).collect();
    offsets.extend(clean.len().saturating_sub(40)..clean.len());
    let mut missed = Vec::new();
    for (n, &offset) in offsets.iter().enumerate() {
        let mut bytes = clean.clone();
        bytes[offset] ^= if n.is_multiple_of(2) { 0x01 } else { 0xff };
        let path = write(dir.path(), "flipped.mcap", &bytes);
        let report = doctor(&path).unwrap();
        if report.is_healthy() {
            missed.push(offset);
        }
    }
    assert!(
        missed.is_empty(),
        "{} of {} flips not reported, at {:?}",
        missed.len(),
        offsets.len(),
        &missed[..missed.len().min(20)]
    );
}

/// The offset and length of every chunk, and its message count, from the summary.
fn chunks(bytes: &[u8]) -> Vec<(u64, u64, u64)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let n = summary
                .read_message_indexes(bytes, c)
                .unwrap()
                .values()
                .map(|v| v.len() as u64)
                .sum();
            (c.chunk_start_offset, c.chunk_length, n)
        })
        .collect()
}

#[test]
fn a_damaged_chunk_is_refused_by_readers_and_skipped_by_recover() {
    let dir = tempfile::tempdir().unwrap();
    let (_, clean) = sample(dir.path());
    let chunks = chunks(&clean);
    let (start, length, in_chunk) = chunks[2];
    let mut bytes = clean.clone();
    bytes[(start + length / 2) as usize] ^= 0x20;
    let path = write(dir.path(), "damaged.mcap", &bytes);

    let report = doctor(&path).unwrap();
    assert!(!report.is_healthy());
    assert_eq!(report.damaged_chunks, 1, "{report}");
    assert!(report.errors().any(|d| d.kind == Kind::Crc), "{report}");
    assert!(
        report.to_string().contains(&format!("byte {start}")),
        "{report}"
    );

    // Not read back silently.
    assert!(matches!(
        read_typed::<CanFrame>(&path, "/can/frames"),
        Err(RecordError::Damaged { .. })
    ));

    let out = dir.path().join("recovered.mcap");
    let rr = recover(&path, &out).unwrap();
    assert!(rr.input_finished);
    assert_eq!(rr.messages_lost_known, in_chunk, "{rr}");
    assert!(!rr.lost_count_unknown, "{rr}");
    assert_eq!(rr.messages_recovered, u64::from(FRAMES) - in_chunk);
    assert_eq!(rr.bytes_lost, length);
    assert_eq!(rr.metadata_recovered, 3); // software, dut, result
    assert_eq!(rr.attachments_recovered, 1);
    assert!(doctor(&out).unwrap().is_healthy());

    // Exactly the other chunks' messages, unchanged: a gap in the sequence numbers.
    let before: u64 = chunks[..2].iter().map(|c| c.2).sum();
    let frames = read_typed::<CanFrame>(&out, "/can/frames").unwrap();
    let sequences: Vec<u32> = frames.iter().map(|m| m.sequence).collect();
    let expected: Vec<u32> = (0..FRAMES)
        .filter(|&s| u64::from(s) < before || u64::from(s) >= before + in_chunk)
        .collect();
    assert_eq!(sequences, expected);
    assert!(frames.iter().all(|m| m.payload == frame(m.sequence)));
}

#[test]
fn truncation_anywhere_keeps_every_chunk_before_the_cut() {
    let dir = tempfile::tempdir().unwrap();
    let (_, clean) = sample(dir.path());
    let chunks = chunks(&clean);
    for k in 1..=12 {
        let cut = clean.len() * k / 13;
        let path = write(dir.path(), "cut.mcap", &clean[..cut]);
        let report = doctor(&path).unwrap();
        assert!(!report.is_healthy(), "cut at {cut}");
        assert!(
            report.errors().any(|d| d.kind == Kind::Truncated),
            "cut at {cut}: {report}"
        );
        let out = dir.path().join(format!("cut-{k}.mcap"));
        let rr = recover(&path, &out).unwrap();
        let complete: u64 = chunks
            .iter()
            .filter(|(start, length, _)| (start + length) as usize <= cut)
            .map(|c| c.2)
            .sum();
        assert_eq!(rr.messages_recovered, complete, "cut at {cut}: {rr}");
        assert!(!rr.is_lossless(), "cut at {cut}: {rr}");
        assert!(doctor(&out).unwrap().is_healthy());
    }
}

#[test]
fn recover_of_a_clean_file_is_lossless_and_refuses_to_overwrite_its_input() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = sample(dir.path());
    let out = dir.path().join("copy.mcap");
    let rr = recover(&path, &out).unwrap();
    assert!(rr.is_lossless(), "{rr}");
    assert_eq!(rr.messages_recovered, u64::from(FRAMES));
    assert!(rr.to_string().contains("nothing lost"));
    assert!(recover(&path, &path).is_err());
    assert!(doctor(&path).unwrap().is_healthy());
}
