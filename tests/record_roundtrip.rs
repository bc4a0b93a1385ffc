//! Write-then-read of every channel and metadata record, with every CRC checked.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use shaftcal::record::messages::{
    AngleMeasurement, AxisCommand, AxisStatus, CanFrame, Direction, Estimate, EventKind,
    ExchangeOutcome, Face, LogLevel, LogLine, Outcome, Parameter, Payload, ProcedureEvent,
    StepResult, TheodoliteExchange, Time, UncertaintySource,
};
use shaftcal::record::metadata::{
    Configuration, FoxgloveDevice, Instrument, RunResult, Software, Station, UnitUnderTest, to_map,
};
use shaftcal::record::{Recorder, RecorderOptions, Stamp, doctor, info, read_messages, read_typed};

fn exchange(i: u32) -> TheodoliteExchange {
    TheodoliteExchange {
        instrument: "TS60 #123456".into(),
        rpc: 2167,
        attempt: 1 + i % 2,
        request: format!("%R1Q,2167,{i}:1"),
        reply: (!i.is_multiple_of(3)).then(|| format!("%R1P,0,{i}:0,1.23,1.57")),
        discarded: vec![],
        sent_ms: f64::from(i) * 10.0,
        received_ms: (!i.is_multiple_of(3)).then(|| f64::from(i) * 10.0 + 31.5),
        outcome: if i.is_multiple_of(3) {
            ExchangeOutcome::Timeout
        } else {
            ExchangeOutcome::Ok
        },
        return_code: (!i.is_multiple_of(3)).then_some(0),
        error: i.is_multiple_of(3).then(|| "no reply in 3 s".into()),
    }
}

fn angle(i: u32) -> AngleMeasurement {
    AngleMeasurement {
        instrument: "TS60 #123456".into(),
        hz_deg: 10.0 + f64::from(i) * 0.001,
        v_deg: 90.0 - f64::from(i) * 1e-4,
        face: if i.is_multiple_of(2) {
            Face::I
        } else {
            Face::II
        },
        accuracy_arcsec: Some(0.5),
        cross_incline_arcsec: Some(1.0 / 3.0),
        length_incline_arcsec: None,
    }
}

fn frame(i: u32) -> CanFrame {
    let dir = if i.is_multiple_of(2) {
        Direction::Tx
    } else {
        Direction::Rx
    };
    CanFrame::data("can0", dir, 0x580 + (i % 8), false, &i.to_le_bytes())
}

fn command(i: u32) -> AxisCommand {
    AxisCommand {
        axis: "az".into(),
        command: "move_absolute".into(),
        target_deg: Some(f64::from(i) * 15.0),
        velocity_deg_s: Some(5.0),
        controlword: Some(0x3f),
    }
}

fn status(i: u32) -> AxisStatus {
    AxisStatus {
        axis: "el".into(),
        actual_deg: f64::from(i) * 0.5 - 1e-5,
        target_deg: Some(f64::from(i) * 0.5),
        velocity_deg_s: Some(0.0),
        statusword: 0x1637,
        state: "operation_enabled".into(),
        target_reached: i.is_multiple_of(2),
        fault: false,
        warning: i == 3,
        internal_limit: false,
    }
}

fn event(i: u32) -> ProcedureEvent {
    ProcedureEvent {
        kind: [
            EventKind::StepStart,
            EventKind::Prompt,
            EventKind::Answer,
            EventKind::StepEnd,
        ][i as usize % 4],
        step: "level".into(),
        step_index: 1,
        attempt: 1,
        text: (i % 4 == 1).then(|| "Sight the collimator, then press Enter".into()),
        outcome: (i % 4 == 3).then_some(Outcome::Pass),
    }
}

fn estimate(i: u32) -> Estimate {
    Estimate {
        estimator: "shaft_tilt_lsq".into(),
        step: "estimate".into(),
        parameters: vec![
            Parameter {
                name: "tilt_x".into(),
                unit: "arcsec".into(),
                value: 12.0 + f64::from(i),
                sigma: 0.25,
            },
            Parameter {
                name: "tilt_y".into(),
                unit: "arcsec".into(),
                value: -3.0,
                sigma: 0.5,
            },
        ],
        covariance: vec![0.0625, 0.001, 0.001, 0.25],
        residuals_arcsec: vec![0.1, -0.3, 0.2, 0.0],
        rms_residual_arcsec: 0.187,
        observations: 4,
        degrees_of_freedom: None,
        uncertainty_source: Some(UncertaintySource::ConfiguredReadingNoise),
    }
}

fn result(i: u32) -> StepResult {
    StepResult {
        step: "estimate".into(),
        step_index: 4,
        attempt: 1,
        measurement: format!("tilt_{i}"),
        value: Some(12.0 + f64::from(i)),
        unit: "arcsec".into(),
        low: Some(-30.0),
        high: Some(30.0),
        outcome: Outcome::Pass,
    }
}

fn log(i: u32) -> LogLine {
    LogLine {
        level: LogLevel::from_code((i % 6) as u8).unwrap(),
        message: format!("line {i} \"quoted\" ünïcode"),
        name: "shaftcal::test".into(),
        file: file!().into(),
        line: line!(),
    }
}

fn dut() -> UnitUnderTest {
    UnitUnderTest {
        serial: "SN123".into(),
        part_number: "INS-7".into(),
        revision: Some("C".into()),
        firmware: None,
    }
}

fn station() -> Station {
    Station {
        station_id: "bench-1".into(),
        host: Some("hil-pc".into()),
        operator: Some("A. Operator".into()),
        instruments: vec![
            Instrument {
                role: "theodolite".into(),
                model: "Leica TS60".into(),
                serial: "123456".into(),
                firmware: Some("8.20".into()),
                port: Some("/dev/ttyUSB0".into()),
                calibration_due: Some("2027-01-31".into()),
            },
            Instrument {
                role: "gimbal_az".into(),
                model: "drive".into(),
                serial: "D1".into(),
                firmware: None,
                port: Some("can0 node 3".into()),
                calibration_due: None,
            },
        ],
    }
}

const N: u32 = 40;
const CONFIG: &[u8] = b"[station]\nid = \"bench-1\"\n";

/// Logs N messages on every channel (the angles with a device time), every metadata record,
/// the configuration, and finishes.
fn write_run(path: &std::path::Path) -> (shaftcal::record::Finished, Vec<u64>) {
    let options = RecorderOptions {
        // Several chunks, so that chunk boundaries are crossed.
        chunk_size: 4 * 1024,
        ..RecorderOptions::default()
    };
    let rec = Recorder::create(path, options).unwrap();
    rec.metadata(&dut()).unwrap();
    rec.metadata(&station()).unwrap();
    rec.metadata(&FoxgloveDevice {
        device_name: "bench-1".into(),
        device_id: None,
        project_id: None,
    })
    .unwrap();
    rec.configuration(
        &Configuration {
            file_name: Some("bench.toml".into()),
            content: serde_json::json!({"station": {"id": "bench-1"}}),
        },
        Some(CONFIG.to_vec()),
    )
    .unwrap();
    let exchanges = rec.channel::<TheodoliteExchange>().unwrap();
    let angles = rec.channel::<AngleMeasurement>().unwrap();
    let can = rec.channel::<CanFrame>().unwrap();
    let commands = rec
        .channel_on::<AxisCommand>(&AxisCommand::topic("az"))
        .unwrap();
    let statuses = rec
        .channel_on::<AxisStatus>(&AxisStatus::topic("el"))
        .unwrap();
    let events = rec.channel::<ProcedureEvent>().unwrap();
    let estimates = rec.channel::<Estimate>().unwrap();
    let results = rec.channel::<StepResult>().unwrap();
    let logs = rec.channel::<LogLine>().unwrap();
    let t0 = Instant::now();
    let mut device_times = Vec::new();
    for i in 0..N {
        let at = t0 + Duration::from_micros(u64::from(i) * 100);
        exchanges.log_stamped(&exchange(i), Stamp::at(at)).unwrap();
        let device = 5_000_000_000 + u64::from(i) * 1_000_000;
        device_times.push(device);
        angles
            .log_stamped(&angle(i), Stamp::at(at).with_device_time(device))
            .unwrap();
        can.log_stamped(&frame(i), Stamp::at(at)).unwrap();
        commands.log_stamped(&command(i), Stamp::at(at)).unwrap();
        statuses.log_stamped(&status(i), Stamp::at(at)).unwrap();
        events.log_stamped(&event(i), Stamp::at(at)).unwrap();
        estimates.log_stamped(&estimate(i), Stamp::at(at)).unwrap();
        results.log_stamped(&result(i), Stamp::at(at)).unwrap();
        logs.log_stamped(&log(i), Stamp::at(at)).unwrap();
        if i % 10 == 9 {
            rec.flush();
        }
    }
    rec.attach(
        "report.json",
        "application/json",
        b"{\"outcome\":\"PASS\"}".to_vec(),
    )
    .unwrap();
    let health = rec.health();
    assert!(health.is_ok(), "{health:?}");
    let done = rec
        .finish(&RunResult {
            outcome: Outcome::Pass,
            kind: shaftcal::record::messages::StopKind::Completed,
            reason: None,
            steps_passed: 5,
            steps_failed: 0,
        })
        .unwrap();
    (done, device_times)
}

/// Reads `topic` back as `T` and as raw JSON, checks the stamp and returns the payloads.
fn read_back<T: Payload + serde::de::DeserializeOwned>(
    path: &std::path::Path,
    topic: &str,
) -> Vec<T> {
    let raw = read_messages(path, topic).unwrap();
    let typed = read_typed::<T>(path, topic).unwrap();
    assert_eq!(raw.len(), typed.len());
    let stamp_key = match T::STAMP {
        shaftcal::record::messages::StampField::Header => "/header/stamp",
        shaftcal::record::messages::StampField::Timestamp => "/timestamp",
    };
    for (i, m) in raw.iter().enumerate() {
        assert_eq!(m.sequence, i as u32, "{topic}");
        let stamp: Time = serde_json::from_value(m.payload.pointer(stamp_key).unwrap().clone())
            .unwrap_or_else(|e| panic!("{topic}: stamp: {e}"));
        assert_eq!(stamp.as_nanos(), m.publish_time, "{topic}");
        if i > 0 {
            assert!(
                m.log_time > raw[i - 1].log_time,
                "{topic}: log time must grow"
            );
        }
    }
    typed.into_iter().map(|m| m.payload).collect()
}

fn all<T>(f: fn(u32) -> T) -> Vec<T> {
    (0..N).map(f).collect()
}

#[test]
fn every_channel_round_trips_with_crcs_checked() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("SN123_run.mcap");
    let (done, device_times) = write_run(&path);
    assert_eq!(done.path, path);
    assert!(path.exists());
    assert!(!shaftcal::record::part_path(&path).exists());
    assert_eq!(done.messages, u64::from(N) * 9);
    assert_eq!(done.channels, 9);
    assert_eq!(done.dropped, 0);

    let report = doctor(&path).unwrap();
    assert!(report.is_healthy(), "{report}");
    assert_eq!(report.diagnostics, vec![], "{report}");
    assert!(report.chunks > 2, "{report}");

    assert_eq!(
        read_back::<TheodoliteExchange>(&path, "/theodolite/exchange"),
        all(exchange)
    );
    assert_eq!(
        read_back::<AngleMeasurement>(&path, "/theodolite/angle"),
        all(angle)
    );
    assert_eq!(read_back::<CanFrame>(&path, "/can/frames"), all(frame));
    assert_eq!(
        read_back::<AxisCommand>(&path, "/axis/az/command"),
        all(command)
    );
    assert_eq!(
        read_back::<AxisStatus>(&path, "/axis/el/status"),
        all(status)
    );
    assert_eq!(
        read_back::<ProcedureEvent>(&path, "/procedure/event"),
        all(event)
    );
    assert_eq!(read_back::<Estimate>(&path, "/estimate"), all(estimate));
    assert_eq!(
        read_back::<StepResult>(&path, "/procedure/result"),
        all(result)
    );
    assert_eq!(read_back::<LogLine>(&path, "/log"), all(log));

    // Publish time: the device's own where given, the log time otherwise.
    let angles = read_messages(&path, "/theodolite/angle").unwrap();
    let publish: Vec<u64> = angles.iter().map(|m| m.publish_time).collect();
    assert_eq!(publish, device_times);
    let frames = read_messages(&path, "/can/frames").unwrap();
    assert!(frames.iter().all(|m| m.publish_time == m.log_time));
    // Log times come from the run clock: 100 µs apart as stamped.
    assert_eq!(frames[1].log_time - frames[0].log_time, 100_000);
    assert!(matches!(
        read_messages(&path, "/nope"),
        Err(shaftcal::record::RecordError::NoSuchTopic { .. })
    ));
}

#[test]
fn info_lists_channels_schemas_metadata_and_attachments() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_run(&path);
    let info = info(&path).unwrap();
    assert!(info.finished);
    assert!(info.problems.is_empty(), "{info}");
    assert_eq!(info.messages, u64::from(N) * 9);
    assert_eq!(info.compression, ["zstd".to_owned()].into());
    assert!(info.library.starts_with("mcap-rust/"));
    let expected = [
        ("/theodolite/exchange", "shaftcal.TheodoliteExchange"),
        ("/theodolite/angle", "shaftcal.AngleMeasurement"),
        ("/can/frames", "shaftcal.CanFrame"),
        ("/axis/az/command", "shaftcal.AxisCommand"),
        ("/axis/el/status", "shaftcal.AxisStatus"),
        ("/procedure/event", "shaftcal.ProcedureEvent"),
        ("/estimate", "shaftcal.Estimate"),
        ("/procedure/result", "shaftcal.StepResult"),
        ("/log", "foxglove.Log"),
    ];
    for (topic, schema) in expected {
        let c = info.channel(topic).unwrap_or_else(|| panic!("{topic}"));
        assert_eq!(c.schema_name, schema);
        assert_eq!(c.schema_encoding, "jsonschema");
        assert_eq!(c.message_encoding, "json");
        assert_eq!(c.messages, u64::from(N));
    }
    let (a, b) = info.time_span.unwrap();
    assert_eq!(b - a, u64::from(N - 1) * 100_000);

    // Every metadata record, the software first and the result last.
    let names: Vec<&str> = info.metadata.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "software",
            "dut",
            "station",
            "foxglove",
            "configuration",
            "result"
        ]
    );
    assert_eq!(info.metadata("dut"), Some(&to_map(&dut()).unwrap()));
    assert_eq!(info.metadata("station"), Some(&to_map(&station()).unwrap()));
    assert_eq!(
        info.metadata("software"),
        Some(&to_map(&Software::this_crate()).unwrap())
    );
    assert_eq!(
        info.metadata("foxglove").unwrap(),
        &BTreeMap::from([("deviceName".to_owned(), "bench-1".to_owned())])
    );
    let config = info.metadata("configuration").unwrap();
    assert_eq!(config["file_name"], "bench.toml");
    let content: serde_json::Value = serde_json::from_str(&config["content"]).unwrap();
    assert_eq!(content["station"]["id"], "bench-1");
    let result = info.metadata("result").unwrap();
    assert_eq!(result["outcome"], "PASS");
    assert_eq!(result["steps_passed"], "5");
    assert_eq!(result["messages_written"], (u64::from(N) * 9).to_string());
    assert_eq!(result["messages_dropped"], "0");

    let attachments: Vec<(&str, &str, u64)> = info
        .attachments
        .iter()
        .map(|a| (a.name.as_str(), a.media_type.as_str(), a.bytes))
        .collect();
    assert_eq!(
        attachments,
        [
            ("bench.toml", "application/toml", CONFIG.len() as u64),
            ("report.json", "application/json", 18),
        ]
    );
    assert_eq!(
        shaftcal::record::read_attachment(&path, "bench.toml").unwrap(),
        Some(CONFIG.to_vec())
    );
    assert_eq!(
        shaftcal::record::read_attachment(&path, "missing").unwrap(),
        None
    );
    let text = info.to_string();
    assert!(text.contains("/theodolite/angle"), "{text}");
}

#[test]
fn the_crate_reader_agrees_with_crc_validation() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    write_run(&path);
    let buf = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&buf).unwrap().expect("a summary");
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, u64::from(N) * 9);
    assert_eq!(stats.metadata_count, 6);
    assert_eq!(stats.attachment_count, 2);
    let options = mcap::sans_io::LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true);
    let reader =
        mcap::io::MessageReader::new_with_options(std::fs::File::open(&path).unwrap(), options);
    let mut per_topic: BTreeMap<String, u32> = BTreeMap::new();
    for m in reader {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        // Each schema is valid JSON Schema text with the stamp field declared.
        let schema: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        assert!(
            schema["properties"].get("header").is_some()
                || schema["properties"].get("timestamp").is_some()
        );
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(per_topic.len(), 9);
    assert!(per_topic.values().all(|n| *n == N));
}
