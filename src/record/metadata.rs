//! Metadata records: who and what was tested, with what, by which software, and how it ended.
//!
//! MCAP metadata values are strings. A field that is a string is stored as it is; any other
//! field (numbers, lists, nested objects) is stored as compact JSON; absent (`None`) fields are
//! left out. Foxglove shows these records on the recording's Metadata tab.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::messages::{Outcome, StopKind};

/// A metadata record with a fixed name.
pub trait MetadataRecord: Serialize {
    /// The record's name in the file.
    const NAME: &'static str;
}

/// Converts a serde struct into a metadata map (see the module docs).
pub fn to_map<T: Serialize>(value: &T) -> Result<BTreeMap<String, String>, serde_json::Error> {
    let value = serde_json::to_value(value)?;
    let Value::Object(fields) = value else {
        return Err(serde::ser::Error::custom(
            "a metadata record must serialize as an object",
        ));
    };
    Ok(fields
        .into_iter()
        .filter_map(|(k, v)| match v {
            Value::Null => None,
            Value::String(s) => Some((k, s)),
            other => Some((k, other.to_string())),
        })
        .collect())
}

/// The unit under test (record `dut`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct UnitUnderTest {
    /// Serial number.
    pub serial: String,
    /// Part number.
    pub part_number: String,
    /// Hardware revision.
    pub revision: Option<String>,
    /// Firmware version.
    pub firmware: Option<String>,
}

impl MetadataRecord for UnitUnderTest {
    const NAME: &'static str = "dut";
}

/// An instrument of the station, as identified at connect.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Instrument {
    /// Its role on the bench, e.g. `theodolite`, `gimbal_az`.
    pub role: String,
    /// Make and model.
    pub model: String,
    /// Serial number.
    pub serial: String,
    /// Firmware version.
    pub firmware: Option<String>,
    /// Where it is connected, e.g. `/dev/ttyUSB0` or `can0 node 3`.
    pub port: Option<String>,
    /// The calibration due date, ISO 8601.
    pub calibration_due: Option<String>,
}

/// The station and its instruments (record `station`).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Station {
    /// The station's id.
    pub station_id: String,
    /// The host name.
    pub host: Option<String>,
    /// The operator.
    pub operator: Option<String>,
    /// The instruments (stored as a JSON array).
    pub instruments: Vec<Instrument>,
}

impl MetadataRecord for Station {
    const NAME: &'static str = "station";
}

/// The software that made the recording (record `software`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Software {
    /// Program name.
    pub name: String,
    /// Program version.
    pub version: String,
    /// The source revision, if known.
    pub git_revision: Option<String>,
    /// The MCAP library that wrote the file.
    pub mcap_library: String,
}

impl Software {
    /// This crate, as built.
    pub fn this_crate() -> Self {
        Self {
            name: env!("CARGO_PKG_NAME").into(),
            version: env!("CARGO_PKG_VERSION").into(),
            git_revision: option_env!("SHAFTCAL_GIT_REVISION").map(str::to_owned),
            mcap_library: mcap::LIBRARY_IDENTIFIER.into(),
        }
    }
}

impl MetadataRecord for Software {
    const NAME: &'static str = "software";
}

/// The run's configuration (record `configuration`); the file itself goes in as an attachment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Configuration {
    /// The configuration file's name, as attached.
    pub file_name: Option<String>,
    /// The configuration as loaded (stored as JSON).
    pub content: Value,
}

impl MetadataRecord for Configuration {
    const NAME: &'static str = "configuration";
}

/// How the run ended (record `result`, written last).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunResult {
    /// The run's outcome.
    pub outcome: Outcome,
    /// How it ended.
    pub kind: StopKind,
    /// Why, for anything but PASS.
    pub reason: Option<String>,
    /// Steps that passed.
    pub steps_passed: u32,
    /// Steps that failed.
    pub steps_failed: u32,
}

/// The record actually written: the caller's [`RunResult`] plus what only the recorder knows.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct WrittenResult<'a> {
    #[serde(flatten)]
    pub result: &'a RunResult,
    pub messages_written: u64,
    pub messages_dropped: u64,
    pub end_unix_ns: u64,
}

impl MetadataRecord for WrittenResult<'_> {
    const NAME: &'static str = "result";
}

/// Foxglove's import record (record `foxglove`): the device the recording belongs to.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub struct FoxgloveDevice {
    /// Device name (created in Foxglove on import if unknown).
    pub device_name: String,
    /// Device id, if the device is known to Foxglove.
    pub device_id: Option<String>,
    /// Project id.
    pub project_id: Option<String>,
}

impl MetadataRecord for FoxgloveDevice {
    const NAME: &'static str = "foxglove";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strings_stay_strings_and_the_rest_is_json() {
        let station = Station {
            station_id: "bench-1".into(),
            host: None,
            operator: Some("42".into()),
            instruments: vec![Instrument {
                role: "theodolite".into(),
                model: "TS60".into(),
                serial: "123456".into(),
                ..Default::default()
            }],
        };
        let map = to_map(&station).unwrap();
        assert_eq!(map["station_id"], "bench-1");
        assert_eq!(map["operator"], "42");
        assert!(!map.contains_key("host"));
        let instruments: Vec<Instrument> = serde_json::from_str(&map["instruments"]).unwrap();
        assert_eq!(instruments, station.instruments);
    }

    #[test]
    fn foxglove_record_uses_foxglove_keys() {
        let map = to_map(&FoxgloveDevice {
            device_name: "bench-1".into(),
            device_id: None,
            project_id: Some("p".into()),
        })
        .unwrap();
        assert_eq!(map.keys().collect::<Vec<_>>(), ["deviceName", "projectId"]);
    }

    #[test]
    fn result_is_flattened() {
        let result = RunResult {
            outcome: Outcome::Fail,
            kind: StopKind::Completed,
            reason: Some("tilt_x out of limits".into()),
            steps_passed: 3,
            steps_failed: 1,
        };
        let map = to_map(&WrittenResult {
            result: &result,
            messages_written: 10,
            messages_dropped: 0,
            end_unix_ns: 5,
        })
        .unwrap();
        assert_eq!(map["outcome"], "FAIL");
        assert_eq!(map["kind"], "completed");
        assert_eq!(map["steps_failed"], "1");
        assert_eq!(map["messages_written"], "10");
    }

    #[test]
    fn non_objects_are_refused() {
        assert!(to_map(&5u32).is_err());
    }
}
