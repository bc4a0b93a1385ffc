//! Schemas that every consumer accepts, checked on real recordings:
//!
//! * every schema is valid JSON Schema (the `jsonschema` crate's meta-schema check) and every
//!   message of the recording validates against its channel's schema (the `jsonschema` crate,
//!   an implementation independent of the `schemars` derive that generated the schemas);
//! * every schema parses the way the Foxglove viewers parse JSON Schemas: the rules of
//!   `parseJsonSchema` (Lichtblick, `packages/mcap-support/src/parseJsonSchema.ts`, the same
//!   as Foxglove Studio's) replicated in [`parse_like_the_viewers`];
//! * the well-known schemas have the field names, types and enum values of the published ones
//!   (`tests/data/foxglove-schemas/`, copied from foxglove-sdk `schemas/jsonschema/`).
//!
//! The recordings: an ad-hoc sweep on the simulated bench, in process, over the real protocols
//! (CAN frames, axis status and transforms, theodolite exchanges and angles, measurements, the
//! log), and one message of each procedure payload.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::Value;
use shaftcal::record::messages::{
    Estimate, EventKind, FrameTransform, LogLevel, LogLine, Outcome, Parameter, ProcedureEvent,
    StepResult, UncertaintySource,
};
use shaftcal::record::metadata::RunResult;
use shaftcal::record::{Recorder, RecorderOptions};

/// A field as the viewers see it: its datatype name and whether it is an array.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Field {
    name: String,
    datatype: String,
    array: bool,
    constant: Option<i64>,
}

/// `parseJsonSchema`'s `addFieldsRecursive`: the datatypes of `schema` as `type_name`, or the
/// error the viewers raise (and then drop the channel from the topic list).
fn parse_like_the_viewers(
    schema: &Value,
    type_name: &str,
    key_path: &str,
    datatypes: &mut BTreeMap<String, Vec<Field>>,
) -> Result<(), String> {
    if schema["type"] != "object" {
        return Err(format!(
            "Expected \"type\": \"object\" for schema {type_name}, got {}",
            schema["type"]
        ));
    }
    let mut fields = Vec::new();
    let empty = serde_json::Map::new();
    let properties = schema["properties"].as_object().unwrap_or(&empty);
    let field = |name: &str, datatype: &str, array: bool| Field {
        name: name.to_owned(),
        datatype: datatype.to_owned(),
        array,
        constant: None,
    };
    for (name, prop) in properties {
        let path = format!("{key_path}.{name}");
        if let Some(alternatives) = prop["oneOf"].as_array() {
            if alternatives.iter().all(|a| a["const"].is_number()) {
                for a in alternatives {
                    fields.push(Field {
                        constant: a["const"].as_i64(),
                        ..field(a["title"].as_str().unwrap_or("undefined"), "uint32", false)
                    });
                }
                fields.push(field(name, "uint32", false));
                continue;
            }
            return Err(format!(
                "Unsupported type for {path}: oneOf alternatives must have number values"
            ));
        }
        let integer = |s: &Value| {
            if s["minimum"].as_f64().is_some_and(|m| m >= 0.0)
                || s["exclusiveMinimum"].as_f64().is_some_and(|m| m >= 0.0)
            {
                "uint32"
            } else {
                "int32"
            }
        };
        match prop["type"].as_str() {
            Some("boolean") => fields.push(field(name, "bool", false)),
            Some("string") => match prop.get("contentEncoding") {
                None => fields.push(field(name, "string", false)),
                Some(e) if e == "base64" => fields.push(field(name, "uint8", true)),
                Some(e) => return Err(format!("Unsupported contentEncoding {e} in {path}")),
            },
            Some("number") => fields.push(field(name, "float64", false)),
            Some("integer") => fields.push(field(name, integer(prop), false)),
            Some("object") => {
                let nested = format!("{type_name}.{name}");
                parse_like_the_viewers(prop, &nested, &path, datatypes)?;
                fields.push(field(name, &nested, false));
            }
            Some("array") => {
                let items = &prop["items"];
                match items["type"].as_str() {
                    Some("boolean") => fields.push(field(name, "bool", true)),
                    Some("string") if items.get("contentEncoding").is_none() => {
                        fields.push(field(name, "string", true));
                    }
                    Some("number") => fields.push(field(name, "float64", true)),
                    Some("integer") => fields.push(field(name, integer(items), true)),
                    Some("object") => {
                        let nested = format!("{type_name}.{name}");
                        parse_like_the_viewers(items, &nested, &path, datatypes)?;
                        fields.push(field(name, &nested, true));
                    }
                    _ => {
                        return Err(format!(
                            "Unsupported type {} for array item {path}",
                            items["type"]
                        ));
                    }
                }
            }
            _ => return Err(format!("Unsupported type {} for {path}", prop["type"])),
        }
    }
    datatypes.insert(type_name.to_owned(), fields);
    Ok(())
}

/// The viewers' datatypes of a schema.
fn datatypes(schema: &Value, name: &str) -> Result<BTreeMap<String, Vec<Field>>, String> {
    let mut types = BTreeMap::new();
    parse_like_the_viewers(schema, name, "", &mut types)?;
    Ok(types)
}

/// Every channel of `path`: its schema checked, each of its messages validated. Returns the
/// message count per topic and the schema per topic.
fn check_recording(path: &Path) -> (BTreeMap<String, usize>, BTreeMap<String, Value>) {
    let buf = std::fs::read(path).unwrap();
    let mut counts = BTreeMap::new();
    let mut schemas = BTreeMap::new();
    let mut validators = BTreeMap::new();
    for message in mcap::MessageStream::new(&buf).unwrap() {
        let message = message.unwrap();
        let topic = message.channel.topic.clone();
        let validator = validators.entry(topic.clone()).or_insert_with(|| {
            assert_eq!(message.channel.message_encoding, "json", "{topic}");
            let schema = message
                .channel
                .schema
                .as_ref()
                .expect("every channel has a schema");
            assert_eq!(schema.encoding, "jsonschema", "{topic}");
            let value: Value = serde_json::from_slice(&schema.data).unwrap();
            if let Err(e) = jsonschema::meta::validate(&value) {
                panic!("{topic}: {} is not a valid JSON Schema: {e}", schema.name);
            }
            if let Err(e) = datatypes(&value, &schema.name) {
                panic!(
                    "{topic}: the Foxglove viewers reject {}: {e}\n{value:#}",
                    schema.name
                );
            }
            schemas.insert(topic.clone(), value.clone());
            jsonschema::validator_for(&value).unwrap()
        });
        let value: Value = serde_json::from_slice(&message.data).unwrap();
        assert_no_program_text(&value, &topic);
        let errors: Vec<String> = validator
            .iter_errors(&value)
            .map(|e| e.to_string())
            .collect();
        assert!(
            errors.is_empty(),
            "{topic} #{}: {errors:?}\n{value}",
            message.sequence
        );
        *counts.entry(topic).or_insert(0) += 1;
    }
    (counts, schemas)
}

/// No Rust `Debug` text in a record: `Some(..)`, `None`, `Identity { .. }`, `InsAzimuth`.
fn assert_no_program_text(value: &Value, topic: &str) {
    match value {
        Value::String(s) => {
            for bad in [
                "Some(",
                "None",
                " { ",
                "InsAzimuth",
                "StarAzimuth",
                "StarPitch",
            ] {
                assert!(!s.contains(bad), "{topic}: program text in {s:?}");
            }
        }
        Value::Array(items) => items.iter().for_each(|v| assert_no_program_text(v, topic)),
        Value::Object(fields) => fields
            .values()
            .for_each(|v| assert_no_program_text(v, topic)),
        _ => {}
    }
}

fn pass() -> RunResult {
    RunResult {
        outcome: Outcome::Pass,
        kind: shaftcal::record::messages::StopKind::Completed,
        reason: None,
        steps_passed: 1,
        steps_failed: 0,
    }
}

/// A recording with one message of each procedure payload, absent optional fields included.
fn procedure_recording(dir: &Path) -> PathBuf {
    let rec = Recorder::create(dir.join("procedure.mcap"), RecorderOptions::default()).unwrap();
    for outcome in [Some(Outcome::Pass), None] {
        rec.log(&ProcedureEvent {
            kind: EventKind::StepEnd,
            step: "6 INS azimuth shaft".into(),
            step_index: 4,
            attempt: 1,
            text: outcome.map(|_| "done".into()),
            outcome,
        })
        .unwrap();
    }
    rec.log(&StepResult {
        step: "6".into(),
        step_index: 0,
        attempt: 1,
        measurement: "ins_shaft_tilt".into(),
        value: Some(3.5),
        unit: "arcsec".into(),
        low: None,
        high: Some(10.0),
        outcome: Outcome::Pass,
    })
    .unwrap();
    rec.log(&StepResult {
        step: "7".into(),
        step_index: 1,
        attempt: 1,
        measurement: "star_shaft_tilt".into(),
        value: None,
        unit: "arcsec".into(),
        low: None,
        high: Some(10.0),
        outcome: Outcome::NotRun,
    })
    .unwrap();
    rec.log(&Estimate {
        estimator: "circle fit with drift".into(),
        step: "6".into(),
        parameters: vec![Parameter {
            name: "t1".into(),
            unit: "arcsec".into(),
            value: 1.0,
            sigma: 0.2,
        }],
        covariance: vec![0.04],
        residuals_arcsec: vec![0.1, -0.1],
        rms_residual_arcsec: 0.1,
        observations: 2,
        degrees_of_freedom: Some(90.0),
        uncertainty_source: Some(UncertaintySource::Combined),
    })
    .unwrap();
    rec.log(&LogLine::new(
        LogLevel::Warning,
        "shaftcal::test",
        "a warning",
    ))
    .unwrap();
    rec.finish(&pass()).unwrap();
    dir.join("procedure.mcap")
}

/// An ad-hoc sweep of the pitch shaft on the simulated bench, in process.
fn sweep_recording(dir: &Path) -> PathBuf {
    shaftcal::record::log::init();
    let cfg = dir.join("default.toml");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml"),
        &cfg,
    )
    .unwrap();
    let args = shaftcal::run::SweepRequest {
        config: cfg,
        axis: shaftcal::gimbal::ShaftId::StarPitch,
        from: -40.0,
        to: 40.0,
        step: 40.0,
        station: "S5".into(),
        out: Some(dir.to_owned()),
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let summary = rt.block_on(shaftcal::run::ad_hoc_sweep(&args)).unwrap();
    let path = summary
        .text
        .lines()
        .find_map(|l| l.trim().strip_suffix(".mcap").map(|p| format!("{p}.mcap")))
        .expect("the summary names the log");
    PathBuf::from(path)
}

#[test]
fn every_message_of_real_recordings_matches_its_schema_and_the_viewers_parse_every_schema() {
    let tmp = tempfile::tempdir().unwrap();
    let (counts, _) = check_recording(&procedure_recording(tmp.path()));
    for topic in ["/procedure/event", "/procedure/result", "/estimate", "/log"] {
        assert!(
            counts.get(topic).is_some_and(|&n| n > 0),
            "{topic}: {counts:?}"
        );
    }
    let sweep = sweep_recording(tmp.path());
    let (counts, schemas) = check_recording(&sweep);
    for topic in [
        "/can/frames",
        "/axis/status",
        "/gimbal/tf",
        "/theodolite/exchange",
        "/theodolite/angle",
        "/procedure/measurement",
        "/log",
    ] {
        assert!(
            counts.get(topic).is_some_and(|&n| n > 0),
            "{topic}: {counts:?}"
        );
    }
    // The measurement's adjacently tagged role is one object for the viewers.
    let role = &schemas["/procedure/measurement"]["properties"]["role"];
    let mut types = BTreeMap::new();
    parse_like_the_viewers(role, "role", "", &mut types).unwrap();
    assert_eq!(
        types["role"]
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>(),
        ["index", "role"]
    );
    // The sweep's log carries the run's metadata.
    let info = shaftcal::record::info(&sweep).unwrap();
    for name in [
        "software",
        "dut",
        "station",
        "foxglove",
        "configuration",
        "result",
    ] {
        assert!(info.metadata(name).is_some(), "no {name} record");
    }
    for record in ["station", "dut"] {
        let map = info.metadata(record).unwrap();
        for v in map.values() {
            let v = serde_json::from_str(v).unwrap_or_else(|_| Value::String(v.clone()));
            assert_no_program_text(&v, record);
        }
    }
    let status = shaftcal::record::read_messages(&sweep, "/axis/status").unwrap();
    for m in &status {
        let state = m.payload["state"].as_str().unwrap();
        assert!(
            state.chars().all(|c| c.is_ascii_lowercase() || c == '_'),
            "{state}"
        );
    }
}

#[test]
fn viewer_rules_reject_what_the_viewers_reject() {
    let nullable = serde_json::json!({"type": "object", "properties": {
        "reply": {"type": ["string", "null"]}}});
    assert!(
        datatypes(&nullable, "t")
            .unwrap_err()
            .contains("Unsupported type")
    );
    let string_one_of = serde_json::json!({"type": "object", "properties": {
        "face": {"oneOf": [{"const": "I"}, {"const": "II"}]}}});
    assert!(
        datatypes(&string_one_of, "t")
            .unwrap_err()
            .contains("oneOf")
    );
    let reference = serde_json::json!({"type": "object", "properties": {
        "stamp": {"$ref": "#/$defs/Time"}}});
    assert!(datatypes(&reference, "t").is_err());
    let not_object = serde_json::json!({"type": "array"});
    assert!(datatypes(&not_object, "t").is_err());
}

/// The published schema of a well-known type.
fn published(name: &str) -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/foxglove-schemas")
        .join(format!("{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn well_known_schemas_match_the_published_ones() {
    use shaftcal::record::messages::schema_of;
    for (ours, theirs) in [
        (schema_of::<LogLine>(), published("Log")),
        (schema_of::<FrameTransform>(), published("FrameTransform")),
    ] {
        assert_eq!(ours["title"], theirs["title"]);
        let name = theirs["title"].as_str().unwrap();
        // Same fields, types, constants, as the viewers see them.
        assert_eq!(datatypes(&ours, name), datatypes(&theirs, name), "{name}");
        let required = |s: &Value| {
            let mut r: Vec<String> = serde_json::from_value(s["required"].clone()).unwrap();
            r.sort();
            r
        };
        assert_eq!(required(&ours), required(&theirs), "{name}");
    }
    // The level constants: UNKNOWN=0 … FATAL=5, as published.
    let log = datatypes(&published("Log"), "foxglove.Log").unwrap();
    let constants: Vec<(String, i64)> = log["foxglove.Log"]
        .iter()
        .filter_map(|f| f.constant.map(|c| (f.name.clone(), c)))
        .collect();
    assert_eq!(
        constants,
        [
            ("UNKNOWN".into(), 0),
            ("DEBUG".into(), 1),
            ("INFO".into(), 2),
            ("WARNING".into(), 3),
            ("ERROR".into(), 4),
            ("FATAL".into(), 5)
        ]
    );
    for (level, code) in [
        (LogLevel::Info, 2),
        (LogLevel::Warning, 3),
        (LogLevel::Fatal, 5),
    ] {
        assert_eq!(level.code(), code);
    }
    // A published message validates against our schema and decodes as our type.
    let tf = serde_json::json!({
        "timestamp": {"sec": 1, "nsec": 2},
        "parent_frame_id": "base", "child_frame_id": "star_azimuth",
        "translation": {"x": 0.0, "y": 0.0, "z": 0.1},
        "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    });
    assert!(jsonschema::is_valid(&schema_of::<FrameTransform>(), &tf));
    assert!(jsonschema::is_valid(&published("FrameTransform"), &tf));
    let _: FrameTransform = serde_json::from_value(tf).unwrap();
}

/// The layout shipped in `docs/foxglove/`: its panels are all placed, and every message path it
/// plots names a topic the recorder writes and fields its schema has.
#[test]
fn the_foxglove_layout_names_real_topics_and_fields() {
    use shaftcal::record::messages::{
        AngleMeasurement, AxisStatus, CanFrame, Payload, TheodoliteExchange, schema_of,
    };
    use shaftcal::run::MeasurementRecord;
    fn entry<T: Payload>() -> (&'static str, Value) {
        (T::TOPIC, schema_of::<T>())
    }
    let schemas: BTreeMap<&str, Value> = [
        entry::<CanFrame>(),
        entry::<AxisStatus>(),
        entry::<FrameTransform>(),
        entry::<AngleMeasurement>(),
        entry::<TheodoliteExchange>(),
        entry::<ProcedureEvent>(),
        entry::<StepResult>(),
        entry::<Estimate>(),
        entry::<LogLine>(),
        entry::<MeasurementRecord>(),
    ]
    .into_iter()
    .collect();
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/foxglove/shaftcal-layout.json"),
    )
    .unwrap();
    let layout: Value = serde_json::from_str(&text).unwrap();
    let configs = layout["configById"].as_object().unwrap();
    fn placed(node: &Value, out: &mut Vec<String>) {
        match node {
            Value::String(id) => out.push(id.clone()),
            Value::Object(split) => {
                placed(&split["first"], out);
                placed(&split["second"], out);
            }
            other => panic!("bad layout node {other}"),
        }
    }
    let mut ids = Vec::new();
    placed(&layout["layout"], &mut ids);
    ids.sort();
    let mut configured: Vec<String> = configs.keys().cloned().collect();
    configured.sort();
    assert_eq!(ids, configured);

    // `/topic{field=="x"}.a.b[0]` → the fields exist in the topic's schema.
    let check_path = |path: &str| {
        let (topic, schema) = schemas
            .iter()
            .filter(|(t, _)| path.starts_with(**t))
            .max_by_key(|(t, _)| t.len())
            .unwrap_or_else(|| panic!("{path}: not a recorded topic"));
        let mut rest = &path[topic.len()..];
        if let Some(filter) = rest.strip_prefix('{') {
            let (cond, after) = filter.split_once('}').unwrap();
            let field = cond.split("==").next().unwrap();
            assert!(
                schema["properties"].get(field).is_some(),
                "{path}: no {field}"
            );
            rest = after;
        }
        let mut node = schema;
        for segment in rest.split('.').filter(|s| !s.is_empty()) {
            let name = segment.split('[').next().unwrap();
            node = node["properties"]
                .get(name)
                .unwrap_or_else(|| panic!("{path}: no field {name} in {topic}"));
            if segment.contains('[') {
                node = &node["items"];
            }
        }
        assert!(!node.is_null(), "{path}");
    };
    let mut checked = 0;
    for (id, config) in configs {
        for p in config["paths"].as_array().into_iter().flatten() {
            check_path(p["value"].as_str().unwrap());
            checked += 1;
        }
        for key in ["topicPath", "topicToRender"] {
            if let Some(p) = config[key].as_str() {
                check_path(p);
                checked += 1;
            }
        }
        for topic in config["topics"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|t| t.0)
        {
            assert!(schemas.contains_key(topic.as_str()), "{id}: {topic}");
        }
    }
    assert!(checked > 10);
}
