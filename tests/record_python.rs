//! An independent reader agrees: the Python `mcap` package (PyPI, `pip install mcap`) reads
//! our files with `StreamReader(validate_crcs=True)` and reports the same channels, schemas,
//! message counts, metadata and attachments; it rejects a corrupted copy, and reads the output
//! of `recover` on a cut file as a clean file.
//!
//! The tests need `python3` with the package, so they are `#[ignore]`d for machines without it;
//! `.ci/run` installs both and runs them.

mod python_support;

use python_support::require_python_module;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::Value;
use shaftcal::record::messages::{
    AngleMeasurement, CanFrame, Direction, EventKind, Face, LogLevel, LogLine, Outcome,
    ProcedureEvent, StopKind,
};
use shaftcal::record::metadata::{RunResult, Station, UnitUnderTest};
use shaftcal::record::{Backpressure, Recorder, RecorderOptions, recover};

/// Reads a file with the Python package and prints what it found as JSON.
const READER: &str = r#"
import json, sys
from mcap.stream_reader import StreamReader
from mcap.records import Schema, Channel, Message, Metadata, Attachment, Footer, DataEnd

out = {"schemas": {}, "channels": {}, "counts": {}, "metadata": [], "attachments": [],
       "footer": False, "data_end": False, "stamped": 0, "error": None}
try:
    with open(sys.argv[1], "rb") as f:
        for r in StreamReader(f, validate_crcs=True).records:
            if isinstance(r, Schema):
                out["schemas"][str(r.id)] = [r.name, r.encoding]
                json.loads(r.data)
            elif isinstance(r, Channel):
                out["channels"][str(r.id)] = [r.topic, r.schema_id, r.message_encoding]
            elif isinstance(r, Message):
                key = str(r.channel_id)
                out["counts"][key] = out["counts"].get(key, 0) + 1
                payload = json.loads(r.data)
                if "header" in payload or "timestamp" in payload:
                    out["stamped"] += 1
            elif isinstance(r, Metadata):
                out["metadata"].append([r.name, r.metadata])
            elif isinstance(r, Attachment):
                out["attachments"].append([r.name, r.media_type, len(r.data)])
            elif isinstance(r, DataEnd):
                out["data_end"] = True
            elif isinstance(r, Footer):
                out["footer"] = True
except Exception as e:
    out["error"] = type(e).__name__ + ": " + str(e)
print(json.dumps(out))
"#;

fn python_read(path: &Path) -> Value {
    let out = Command::new("python3")
        .args(["-c", READER])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

const FRAMES: u32 = 3000;
const ANGLES: u32 = 25;
const LOGS: u32 = 7;

fn write_run(path: &Path) {
    let options = RecorderOptions {
        chunk_size: 16 * 1024,
        backpressure: Backpressure::Block,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(path, options).unwrap();
    rec.metadata(&UnitUnderTest {
        serial: "SN42".into(),
        part_number: "INS-7".into(),
        revision: None,
        firmware: Some("1.2.3".into()),
    })
    .unwrap();
    rec.metadata(&Station {
        station_id: "bench-2".into(),
        ..Station::default()
    })
    .unwrap();
    rec.attach("bench.toml", "application/toml", b"[a]\nb = 1\n".to_vec())
        .unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    let angles = rec.channel::<AngleMeasurement>().unwrap();
    let logs = rec.channel::<LogLine>().unwrap();
    for i in 0..FRAMES {
        can.log(&CanFrame::data(
            "can0",
            Direction::Rx,
            0x181,
            false,
            &i.to_be_bytes(),
        ))
        .unwrap();
        if i < ANGLES {
            angles
                .log(&AngleMeasurement {
                    instrument: "TS60".into(),
                    hz_deg: f64::from(i),
                    v_deg: 90.0,
                    face: Face::I,
                    accuracy_arcsec: None,
                    cross_incline_arcsec: None,
                    length_incline_arcsec: None,
                })
                .unwrap();
        }
        if i < LOGS {
            logs.log(&LogLine::new(LogLevel::Info, "test", format!("line {i}")))
                .unwrap();
        }
    }
    rec.log(&ProcedureEvent {
        kind: EventKind::StepEnd,
        step: "only".into(),
        step_index: 0,
        attempt: 1,
        text: None,
        outcome: Some(Outcome::Pass),
    })
    .unwrap();
    rec.finish(&RunResult {
        outcome: Outcome::Pass,
        kind: StopKind::Completed,
        reason: None,
        steps_passed: 1,
        steps_failed: 0,
    })
    .unwrap();
}

fn counts_by_topic(read: &Value) -> BTreeMap<String, u64> {
    read["counts"]
        .as_object()
        .unwrap()
        .iter()
        .map(|(id, n)| {
            let topic = read["channels"][id][0].as_str().unwrap().to_owned();
            (topic, n.as_u64().unwrap())
        })
        .collect()
}

#[test]
#[ignore = "needs python3 with mcap (pip install mcap); .ci/run runs it"]
fn python_mcap_reads_what_we_write_with_crcs_checked() {
    require_python_module("mcap.stream_reader", "mcap");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_run(&path);
    let read = python_read(&path);
    assert_eq!(read["error"], Value::Null, "{read}");
    assert_eq!(read["footer"], true);
    assert_eq!(read["data_end"], true);

    let schemas: BTreeMap<String, String> = read["schemas"]
        .as_object()
        .unwrap()
        .values()
        .map(|s| (s[0].as_str().unwrap().into(), s[1].as_str().unwrap().into()))
        .collect();
    assert_eq!(
        schemas,
        BTreeMap::from([
            ("foxglove.Log".into(), "jsonschema".into()),
            ("shaftcal.AngleMeasurement".into(), "jsonschema".into()),
            ("shaftcal.CanFrame".into(), "jsonschema".into()),
            ("shaftcal.ProcedureEvent".into(), "jsonschema".into()),
        ])
    );
    for channel in read["channels"].as_object().unwrap().values() {
        assert_eq!(channel[2], "json");
        assert!(
            read["schemas"].get(channel[1].to_string()).is_some(),
            "{channel}"
        );
    }
    assert_eq!(
        counts_by_topic(&read),
        BTreeMap::from([
            ("/can/frames".into(), u64::from(FRAMES)),
            ("/theodolite/angle".into(), u64::from(ANGLES)),
            ("/log".into(), u64::from(LOGS)),
            ("/procedure/event".into(), 1),
        ])
    );
    assert_eq!(
        read["stamped"].as_u64().unwrap(),
        u64::from(FRAMES + ANGLES + LOGS + 1)
    );
    let names: Vec<&str> = read["metadata"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m[0].as_str().unwrap())
        .collect();
    assert_eq!(names, ["software", "dut", "station", "result"]);
    assert_eq!(read["metadata"][1][1]["serial"], "SN42");
    assert_eq!(read["metadata"][3][1]["outcome"], "PASS");
    assert_eq!(
        read["attachments"],
        serde_json::json!([["bench.toml", "application/toml", 10]])
    );
}

#[test]
#[ignore = "needs python3 with mcap (pip install mcap); .ci/run runs it"]
fn python_mcap_rejects_a_flipped_byte_and_accepts_the_recovered_cut() {
    require_python_module("mcap.stream_reader", "mcap");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_run(&path);
    let clean = std::fs::read(&path).unwrap();

    // Inside the first chunk's compressed records.
    let summary = mcap::Summary::read(&clean).unwrap().unwrap();
    let first = &summary.chunk_indexes[0];
    let mut bytes = clean.clone();
    bytes[(first.chunk_start_offset + first.chunk_length / 2) as usize] ^= 0x04;
    let flipped = dir.path().join("flipped.mcap");
    std::fs::write(&flipped, &bytes).unwrap();
    let read = python_read(&flipped);
    let error = read["error"].as_str().unwrap_or_default();
    println!("Python on the flipped file: {error}");
    // A flip inside compressed data can also break the zstd frame before the CRC is reached.
    assert!(
        error.starts_with("CRCValidationError") || error.contains("zstd"),
        "the Python reader accepted a flipped byte: {read}"
    );

    // A run cut at 60 %, as a crash leaves it, then recovered.
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &clean[..clean.len() * 6 / 10]).unwrap();
    let recovered = dir.path().join("recovered.mcap");
    let rr = recover(&cut, &recovered).unwrap();
    let read = python_read(&recovered);
    assert_eq!(read["error"], Value::Null, "{read}");
    assert_eq!(read["footer"], true);
    let total: u64 = counts_by_topic(&read).values().sum();
    assert_eq!(total, rr.messages_recovered);
    assert!(total > 0 && total < u64::from(FRAMES));
}
