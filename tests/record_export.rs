//! `shaftcal mcap export`: the CAN frames of a recording read back by independent parsers give
//! the same ids, flags and data: the socketcan crate's candump parser (`socketcan::dump`), and
//! python-can's `CanutilsLogReader` (candump) and `ASCReader` (Vector ASC). The CSV export of a
//! JSON channel has one row per message and every field by its dotted path.
//!
//! The python-can check needs `python3` with `python-can` (`pip install python-can`), so it is
//! `#[ignore]`d for machines without it; `.ci/run` installs both and runs it.

mod python_support;

use python_support::require_python_module;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;
use shaftcal::record::export;
use shaftcal::record::messages::{CanFrame, Direction, Outcome, StepResult, StopKind, hex};
use shaftcal::record::metadata::RunResult;
use shaftcal::record::{Recorder, RecorderOptions};
use socketcan::{CanAnyFrame, EmbeddedFrame as _, Frame as _};

/// (id, extended, rtr, dlc, data, direction)
type Spec = (u32, bool, bool, u8, &'static [u8], Direction);

const FRAMES: [Spec; 6] = [
    (
        0x181,
        false,
        false,
        8,
        &[1, 2, 3, 4, 5, 6, 7, 0xff],
        Direction::Rx,
    ),
    (
        0x601,
        false,
        false,
        8,
        &[0x40, 0x41, 0x60, 0, 0, 0, 0, 0],
        Direction::Tx,
    ),
    (
        0x18FF_50E5,
        true,
        false,
        3,
        &[0xde, 0xad, 0x01],
        Direction::Rx,
    ),
    (0x701, false, true, 0, &[], Direction::Tx),
    (0x0, false, false, 0, &[], Direction::Rx),
    (0x1abc_def0, true, true, 4, &[], Direction::Tx),
];

fn recording(dir: &Path) -> PathBuf {
    let path = dir.join("can.mcap");
    let rec = Recorder::create(&path, RecorderOptions::default()).unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    for (id, extended, rtr, dlc, data, direction) in FRAMES {
        let mut f = CanFrame::data("can0", direction, id, extended, data);
        f.rtr = rtr;
        f.dlc = dlc;
        can.log(&f).unwrap();
    }
    for k in 0..3 {
        rec.log(&StepResult {
            step: "6".into(),
            step_index: k,
            attempt: 1,
            measurement: "tilt, \"t1\"".into(),
            value: (k != 1).then_some(f64::from(k) * 0.5),
            unit: "arcsec".into(),
            low: None,
            high: Some(10.0),
            outcome: Outcome::Pass,
        })
        .unwrap();
    }
    rec.finish(&RunResult {
        outcome: Outcome::Pass,
        kind: StopKind::Completed,
        reason: None,
        steps_passed: 0,
        steps_failed: 0,
    })
    .unwrap();
    path
}

fn export_to_string(f: impl FnOnce(&mut Vec<u8>) -> Result<usize, export::ExportError>) -> String {
    let mut out = Vec::new();
    f(&mut out).unwrap();
    String::from_utf8(out).unwrap()
}

#[test]
fn candump_export_reads_back_with_the_socketcan_parser() {
    let tmp = tempfile::tempdir().unwrap();
    let path = recording(tmp.path());
    let text = export_to_string(|out| export::candump(&path, out));
    assert_eq!(text.lines().count(), FRAMES.len(), "{text}");
    let times: Vec<u64> = shaftcal::record::read_messages(&path, "/can/frames")
        .unwrap()
        .iter()
        .map(|m| m.log_time / 1_000)
        .collect();
    let records: Vec<_> = socketcan::dump::Reader::from_reader(text.as_bytes())
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(records.len(), FRAMES.len());
    for ((record, spec), t_us) in records.iter().zip(FRAMES).zip(times) {
        let (id, extended, rtr, dlc, data, _) = spec;
        assert_eq!(record.device, "can0");
        assert_eq!(record.t_us, t_us);
        match &record.frame {
            CanAnyFrame::Normal(f) => {
                assert!(!rtr, "{record}");
                assert_eq!(f.raw_id(), id, "{record}");
                assert_eq!(f.is_extended(), extended, "{record}");
                assert_eq!(f.data(), data, "{record}");
            }
            CanAnyFrame::Remote(f) => {
                assert!(rtr, "{record}");
                assert_eq!(f.raw_id(), id, "{record}");
                assert_eq!(f.is_extended(), extended, "{record}");
                assert_eq!(f.dlc(), usize::from(dlc), "{record}");
            }
            other => panic!("unexpected frame {other:?}"),
        }
    }
}

#[test]
fn csv_export_flattens_a_json_channel() {
    let tmp = tempfile::tempdir().unwrap();
    let path = recording(tmp.path());
    let text = export_to_string(|out| export::csv(&path, "/procedure/result", out));
    let mut reader = csv::Reader::from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .unwrap()
        .iter()
        .map(str::to_owned)
        .collect();
    for col in [
        "log_time",
        "sequence",
        "header.stamp.sec",
        "header.stamp.nsec",
        "value",
        "measurement",
    ] {
        assert!(header.contains(&col.to_owned()), "{col} not in {header:?}");
    }
    let rows: Vec<csv::StringRecord> = reader.records().collect::<Result<_, _>>().unwrap();
    assert_eq!(rows.len(), 3);
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(&rows[0][col("measurement")], "tilt, \"t1\"");
    assert_eq!(&rows[2][col("value")], "1.0");
    // The message without a value has an empty cell there.
    assert_eq!(&rows[1][col("value")], "");
    assert_eq!(&rows[1][col("sequence")], "1");
    assert!(matches!(
        export::csv(&path, "/nope", &mut Vec::new()),
        Err(export::ExportError::Record(
            shaftcal::record::RecordError::NoSuchTopic { .. }
        ))
    ));
}

/// Reads candump and ASC exports with python-can; prints [[id, extended, rtr, dlc, data hex, rx]].
const PYTHON_CAN: &str = r#"
import json, sys
import can
out = {}
for kind, path in (("candump", sys.argv[1]), ("asc", sys.argv[2])):
    reader = can.CanutilsLogReader(path) if kind == "candump" else can.ASCReader(path)
    out[kind] = [[m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, m.data.hex(),
                  m.is_rx, m.timestamp, m.channel] for m in reader]
print(json.dumps(out))
"#;

#[test]
#[ignore = "needs python3 with python-can (pip install python-can); .ci/run runs it"]
fn candump_and_asc_exports_read_back_with_python_can() {
    require_python_module("can", "python-can");
    let tmp = tempfile::tempdir().unwrap();
    let path = recording(tmp.path());
    let candump = tmp.path().join("can.log");
    let asc = tmp.path().join("can.asc");
    std::fs::write(
        &candump,
        export_to_string(|out| export::candump(&path, out)),
    )
    .unwrap();
    std::fs::write(&asc, export_to_string(|out| export::asc(&path, out))).unwrap();
    let out = Command::new("python3")
        .args(["-c", PYTHON_CAN])
        .arg(&candump)
        .arg(&asc)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read: Value = serde_json::from_slice(&out.stdout).unwrap();
    let times: Vec<f64> = shaftcal::record::read_messages(&path, "/can/frames")
        .unwrap()
        .iter()
        .map(|m| (m.log_time / 1_000) as f64 * 1e-6)
        .collect();
    for kind in ["candump", "asc"] {
        let frames = read[kind].as_array().unwrap();
        assert_eq!(frames.len(), FRAMES.len(), "{kind}: {frames:?}");
        for (k, (got, (id, extended, rtr, dlc, data, direction))) in
            frames.iter().zip(FRAMES).enumerate()
        {
            assert_eq!(got[0], id, "{kind} {got}");
            assert_eq!(got[1], extended, "{kind} {got}");
            assert_eq!(got[2], rtr, "{kind} {got}");
            assert_eq!(got[3], dlc, "{kind} {got}");
            assert_eq!(got[4], hex(data), "{kind} {got}");
            let t = got[6].as_f64().unwrap();
            if kind == "asc" {
                // Direction is in the ASC log; times are relative to the first frame.
                assert_eq!(got[5], direction == Direction::Rx, "{kind} {got}");
                assert!((t - (times[k] - times[0])).abs() < 2e-6, "{kind} {got}");
            } else {
                assert_eq!(got[7], "can0", "{kind} {got}");
                assert!((t - times[k]).abs() < 2e-6, "{kind} {got}");
            }
        }
    }
}
