//! A damage campaign against `recover` (issue 12): flipped bytes, damaged record lengths,
//! zeroed and deleted ranges, inserted garbage, a damaged start magic and duplicated chunks.
//! After each damage `recover` must resynchronise and bring back every message of every chunk
//! the damage did not touch, no message twice and no message that was not recorded.
//!
//! `cargo test --release --test record_resync -- --nocapture` prints the share of intact
//! messages recovered over the campaign.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use shaftcal::record::messages::{CanFrame, Direction, Outcome};
use shaftcal::record::metadata::RunResult;
use shaftcal::record::{Backpressure, Kind, Recorder, RecorderOptions, info, recover};

/// A message by identity: channel topic, sequence, log time.
type Id = (String, u32, u64);

fn sample(dir: &Path) -> Vec<u8> {
    let path = dir.join("sample.mcap");
    let options = RecorderOptions {
        chunk_size: 4 * 1024,
        backpressure: Backpressure::Block,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(&path, options).unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    for i in 0u32..3000 {
        let dir = if i % 3 == 0 {
            Direction::Tx
        } else {
            Direction::Rx
        };
        can.log(&CanFrame::data(
            "can0",
            dir,
            0x180 + (i % 5),
            false,
            &(i.wrapping_mul(2_654_435_761)).to_le_bytes(),
        ))
        .unwrap();
    }
    rec.finish(&RunResult {
        outcome: Outcome::Pass,
        kind: shaftcal::record::messages::StopKind::Completed,
        reason: None,
        steps_passed: 1,
        steps_failed: 0,
    })
    .unwrap();
    std::fs::read(&path).unwrap()
}

fn messages(bytes: &[u8]) -> Vec<Id> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.sequence, m.log_time)
        })
        .collect()
}

/// Every chunk of the original: (offset, length, its messages).
fn chunks(bytes: &[u8]) -> Vec<(usize, usize, Vec<Id>)> {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    summary
        .chunk_indexes
        .iter()
        .map(|c| {
            let ids = summary
                .stream_chunk(bytes, c)
                .unwrap()
                .map(|m| {
                    let m = m.unwrap();
                    (m.channel.topic.clone(), m.sequence, m.log_time)
                })
                .collect();
            (c.chunk_start_offset as usize, c.chunk_length as usize, ids)
        })
        .collect()
}

/// A small deterministic generator (the campaign must be reproducible).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

#[derive(Debug, Clone, Copy)]
enum Damage {
    FlipByte,
    RecordLength,
    ZeroRange,
    DeleteRange,
    InsertGarbage,
    StartMagic,
    DuplicateChunk,
}

/// Damage `clean`; the damaged bytes and the range of the original they destroyed
/// (`start..end`, empty for an insertion at `start`).
fn damage(
    clean: &[u8],
    kind: Damage,
    rng: &mut Lcg,
    chunks: &[(usize, usize, Vec<Id>)],
) -> (Vec<u8>, usize, usize) {
    let mut b = clean.to_vec();
    match kind {
        Damage::FlipByte => {
            let p = 8 + rng.below(clean.len() - 16);
            b[p] ^= 1 << rng.below(8);
            (b, p, p + 1)
        }
        Damage::RecordLength => {
            let (o, _, _) = &chunks[rng.below(chunks.len())];
            let p = o + 1 + rng.below(8);
            b[p] = b[p].wrapping_add(1 + rng.below(255) as u8);
            (b, p, p + 1)
        }
        Damage::ZeroRange => {
            let p = 8 + rng.below(clean.len() - 16);
            let n = (1 + rng.below(4096)).min(clean.len() - 8 - p);
            b[p..p + n].fill(0);
            (b, p, p + n)
        }
        Damage::DeleteRange => {
            let p = 8 + rng.below(clean.len() - 16);
            let n = (1 + rng.below(2048)).min(clean.len() - 8 - p);
            b.drain(p..p + n);
            (b, p, p + n)
        }
        Damage::InsertGarbage => {
            let p = 8 + rng.below(clean.len() - 16);
            let garbage: Vec<u8> = (0..1 + rng.below(512)).map(|_| rng.next() as u8).collect();
            b.splice(p..p, garbage);
            (b, p, p)
        }
        Damage::StartMagic => {
            let p = rng.below(8);
            b[p] ^= 1 << rng.below(8);
            (b, p, p + 1)
        }
        Damage::DuplicateChunk => {
            let (o, l, _) = &chunks[rng.below(chunks.len())];
            let copy = clean[*o..o + l].to_vec();
            b.splice(o + l..o + l, copy);
            (b, 0, 0)
        }
    }
}

#[test]
fn recover_resynchronises_and_keeps_every_intact_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let clean = sample(dir.path());
    let chunks = chunks(&clean);
    assert!(chunks.len() >= 10, "{} chunks", chunks.len());
    let all: BTreeSet<Id> = messages(&clean).into_iter().collect();
    let mut rng = Lcg(12);
    let kinds = [
        Damage::FlipByte,
        Damage::RecordLength,
        Damage::ZeroRange,
        Damage::DeleteRange,
        Damage::InsertGarbage,
        Damage::StartMagic,
        Damage::DuplicateChunk,
    ];
    let per_kind = 40;
    let (mut intact_total, mut intact_back) = (0usize, 0usize);
    let mut per: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    for (k, kind) in kinds.iter().enumerate() {
        for i in 0..per_kind {
            let (bytes, start, end) = damage(&clean, *kind, &mut rng, &chunks);
            let input = dir.path().join(format!("d{k}-{i}.mcap"));
            let output = dir.path().join(format!("d{k}-{i}.recovered.mcap"));
            std::fs::write(&input, &bytes).unwrap();
            let report = recover(&input, &output)
                .unwrap_or_else(|e| panic!("{kind:?} at {start}..{end}: recover failed: {e}"));
            let back = messages(&std::fs::read(&output).unwrap());
            let set: BTreeSet<Id> = back.iter().cloned().collect();
            assert_eq!(
                set.len(),
                back.len(),
                "{kind:?} at {start}..{end}: a message came back twice"
            );
            assert!(
                set.is_subset(&all),
                "{kind:?} at {start}..{end}: a message that was never recorded"
            );
            let touched = |o: usize, l: usize| {
                if start == end {
                    o < start && start < o + l
                } else {
                    start < o + l && o < end
                }
            };
            let intact: Vec<&Id> = chunks
                .iter()
                .filter(|(o, l, _)| !touched(*o, *l))
                .flat_map(|(_, _, ids)| ids)
                .collect();
            let got = intact.iter().filter(|id| set.contains(**id)).count();
            let e = per.entry(format!("{kind:?}")).or_default();
            e.0 += intact.len();
            e.1 += got;
            intact_total += intact.len();
            intact_back += got;
            assert_eq!(
                got,
                intact.len(),
                "{kind:?} at {start}..{end}: {got} of {} intact messages recovered\n{report}",
                intact.len()
            );
            if matches!(kind, Damage::DuplicateChunk) {
                assert_eq!(set, all, "{report}");
                assert!(
                    report.damage.iter().any(|d| d.kind == Kind::Duplicate),
                    "{report}"
                );
                assert!(report.to_string().contains("repeats the chunk"), "{report}");
            }
            if !report.is_lossless() || report.messages_recovered < all.len() as u64 {
                assert!(
                    report.messages_lost_known + report.messages_recovered >= all.len() as u64
                        || report.lost_count_unknown,
                    "{kind:?} at {start}..{end}: the report hides a loss\n{report}"
                );
            }
        }
    }
    for (kind, (n, got)) in &per {
        println!("{kind}: {got} of {n} intact messages recovered");
    }
    println!(
        "campaign: {} damaged files, {intact_back} of {intact_total} intact messages recovered ({:.3} %)",
        kinds.len() * per_kind,
        100.0 * intact_back as f64 / intact_total as f64
    );
}

#[test]
fn info_refuses_a_file_that_is_not_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.mcap");
    std::fs::write(
        &path,
        b"these are not the bytes you are looking for\n".repeat(20),
    )
    .unwrap();
    assert!(info(&path).is_err());
    // A damaged start magic alone does not make a recording unreadable.
    let mut bytes = sample(dir.path());
    bytes[3] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    let i = info(&path).unwrap();
    assert_eq!(i.messages, 3000, "{i}");
}

/// One bit of a MessageIndex opcode (0x07) flipped makes it read as a Message (0x05) whose
/// fields are the index's entries. The record right after each chunk is such an index: with any
/// of them damaged so, `recover` keeps every recorded message and invents none (it handed the
/// "message" out once, about 1 run in 20 of the campaign above).
#[test]
fn a_message_index_damaged_into_a_message_is_not_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let clean = sample(dir.path());
    let all: BTreeSet<Id> = messages(&clean).into_iter().collect();
    for (k, (o, l, _)) in chunks(&clean).iter().enumerate().take(5) {
        let p = o + l;
        assert_eq!(clean[p], 0x07, "a MessageIndex follows the chunk at {o}");
        let mut bytes = clean.clone();
        bytes[p] = 0x05;
        let input = dir.path().join(format!("index{k}.mcap"));
        let output = dir.path().join(format!("index{k}.recovered.mcap"));
        std::fs::write(&input, &bytes).unwrap();
        recover(&input, &output).unwrap();
        let back: BTreeSet<Id> = messages(&std::fs::read(&output).unwrap())
            .into_iter()
            .collect();
        assert_eq!(back, all, "MessageIndex at {p} read as a Message");
    }
}

/// After chunk `k` its message indexes zeroed (the framing lost there), and in their place a
/// record header `opcode` whose length runs to chunk `k + 3`, `fields` after it: a false record
/// start that a resynchronisation could take, swallowing chunks `k + 1` and `k + 2`.
fn false_record(
    clean: &[u8],
    chunks: &[(usize, usize, Vec<Id>)],
    k: usize,
    opcode: u8,
    fields: impl Fn(u64) -> Vec<u8>,
) -> Vec<u8> {
    let (o, l, _) = &chunks[k];
    let (from, to, end) = (o + l, chunks[k + 1].0, chunks[k + 3].0);
    let mut b = clean.to_vec();
    b[from..to].fill(0);
    // A MessageIndex's (time, offset) pairs fill it only in whole pairs.
    let q = (from + 16..from + 32)
        .find(|q| (end - q - 9 - 6) % 16 == 0)
        .unwrap();
    let len = (end - q - 9) as u64;
    let mut header = vec![opcode];
    header.extend(len.to_le_bytes());
    header.extend(fields(len));
    assert!(q + header.len() <= to, "room for the false record");
    b[q..q + header.len()].copy_from_slice(&header);
    b
}

/// A damage campaign find: after a damage, a byte of compressed data that read as a record
/// start with a length running over the chunks after it made `recover` lose them. A record
/// found by resynchronising must end by the next record the summary lists, and its fields
/// must fill it (the file may have no summary: a recording that crashed).
#[test]
fn a_false_record_start_does_not_swallow_the_chunks_after_it() {
    let dir = tempfile::tempdir().unwrap();
    let clean = sample(dir.path());
    let chunks = chunks(&clean);
    let all: BTreeSet<Id> = messages(&clean).into_iter().collect();
    let k = 2;
    // With the summary: a MessageIndex whose fields fill it exactly, over chunks the summary
    // lists.
    let listed = false_record(&clean, &chunks, k, 0x07, |len| {
        let mut f = 1u16.to_le_bytes().to_vec();
        f.extend(((len - 6) as u32).to_le_bytes());
        f
    });
    // Without a summary (cut after the last chunk): a summary offset (17 bytes of fields)
    // 'long' enough to reach chunk k + 3.
    let (last, last_len, _) = chunks.last().unwrap();
    let mut unlisted = false_record(&clean, &chunks, k, 0x0E, |_| {
        let mut f = vec![0x08];
        f.extend(0u64.to_le_bytes());
        f.extend(0u64.to_le_bytes());
        f
    });
    unlisted.truncate(last + last_len);
    for (name, bytes) in [("listed", listed), ("unlisted", unlisted)] {
        let input = dir.path().join(format!("{name}.mcap"));
        let output = dir.path().join(format!("{name}.recovered.mcap"));
        std::fs::write(&input, &bytes).unwrap();
        let report = recover(&input, &output).unwrap();
        let back: BTreeSet<Id> = messages(&std::fs::read(&output).unwrap())
            .into_iter()
            .collect();
        assert_eq!(
            back.len(),
            all.len(),
            "{name}: {} of {} messages recovered\n{report}",
            back.len(),
            all.len()
        );
    }
}

/// Writes the seed of the `mcap_recover` fuzz target: a small recording made by the recorder
/// (`cargo test --test record_resync -- --ignored write_fuzz_seed`).
#[test]
#[ignore = "writes fuzz/corpus/mcap_recover/recorder.mcap"]
fn write_fuzz_seed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seed.mcap");
    let options = RecorderOptions {
        chunk_size: 1024,
        backpressure: Backpressure::Block,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(&path, options).unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    for i in 0u32..40 {
        can.log(&CanFrame::data(
            "can0",
            Direction::Rx,
            0x185,
            false,
            &i.to_le_bytes(),
        ))
        .unwrap();
    }
    rec.finish(&RunResult {
        outcome: Outcome::Pass,
        kind: shaftcal::record::messages::StopKind::Completed,
        reason: None,
        steps_passed: 1,
        steps_failed: 0,
    })
    .unwrap();
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/mcap_recover/recorder.mcap");
    std::fs::copy(&path, out).unwrap();
}
