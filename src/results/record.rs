//! The stored record of a run, read from its run folder: `report.json` (header, verdict,
//! evaluation, measurements), `compensation.toml` and the log (`run.mcap`, by path and SHA-256).
//!
//! A finished run and an imported old folder go through the same [`RunRecord::from_run_folder`],
//! so the database holds the same thing whichever way a run arrived.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::ResultsError;
use super::instruments::{self, InstrumentErrors};
use crate::procedure::measure::Measurement;
use crate::procedure::requirements::{Comparison, Requirement, Verdict};

/// The report file of a run folder.
pub const REPORT_FILE: &str = "report.json";
/// The log of a run folder.
pub const LOG_FILE: &str = "run.mcap";
/// The compensation table of a run folder.
pub const COMPENSATION_FILE: &str = "compensation.toml";

pub use crate::record::messages::StopKind;

/// One estimate of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EstimateValue {
    /// Name, e.g. `eps_theta.kappa` (see [`RunRecord::from_report`]).
    pub name: String,
    /// Value.
    pub value: f64,
    /// 1-sigma, where known.
    pub sigma: Option<f64>,
    /// Unit of value and sigma.
    pub unit: String,
}

/// An instrument or drive as it identified itself at connect.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Device {
    /// `theodolite` or `drive`.
    pub kind: String,
    /// Its name in the configuration (`T1`) or its axis (`StarPitch`).
    pub name: String,
    /// Model or device name.
    pub model: String,
    /// Serial number (drives: their CANopen identity).
    pub serial: String,
    /// Firmware version.
    pub firmware: Option<String>,
    /// Port or CANopen node.
    pub port: Option<String>,
}

/// The run's log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogFile {
    /// Path as found (the run folder's).
    pub path: String,
    /// SHA-256 of its bytes, hex.
    pub sha256: String,
}

/// Everything stored about one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Run id (unique).
    pub run_id: String,
    /// Unit model.
    pub unit_model: String,
    /// Unit serial.
    pub unit_serial: String,
    /// Station.
    pub station: String,
    /// Operator.
    pub operator: String,
    /// `sim` or `hardware`.
    pub backend: String,
    /// shaftcal version of the run.
    pub software_version: String,
    /// SHA-256 of the configuration file.
    pub config_sha256: String,
    /// Configuration file path.
    pub config_path: String,
    /// Start, UTC RFC 3339.
    pub started_utc: String,
    /// End, UTC RFC 3339.
    pub finished_utc: String,
    /// Verdict.
    pub verdict: Verdict,
    /// How it ended.
    pub stop_kind: StopKind,
    /// Why it stopped early.
    pub stop_reason: Option<String>,
    /// Every requirement.
    pub requirements: Vec<Requirement>,
    /// Every estimate.
    pub estimates: Vec<EstimateValue>,
    /// Instruments and drives.
    pub devices: Vec<Device>,
    /// The theodolites' own errors.
    pub instrument_errors: Vec<InstrumentErrors>,
    /// The log.
    pub log: Option<LogFile>,
    /// The compensation table (TOML text).
    pub compensation_toml: Option<String>,
}

// What the record needs of report.json (which has more).
#[derive(Deserialize)]
struct ReportDoc {
    header: HeaderDoc,
    verdict: Verdict,
    evaluation: EvaluationDoc,
    #[serde(default)]
    measurements: Vec<Measurement>,
}

#[derive(Deserialize)]
struct HeaderDoc {
    run_id: String,
    unit_model: String,
    unit_serial: String,
    station: String,
    operator: String,
    backend: String,
    software_version: String,
    config_sha256: String,
    config_path: String,
    started_utc: String,
    finished_utc: String,
    #[serde(default)]
    instruments: IdentitiesDoc,
    /// Absent in reports of versions before the stop kinds.
    #[serde(default)]
    stop_kind: Option<String>,
    stop_reason: Option<String>,
}

#[derive(Deserialize, Default)]
struct IdentitiesDoc {
    #[serde(default)]
    theodolites: std::collections::BTreeMap<String, TheodoliteDoc>,
    #[serde(default)]
    ports: std::collections::BTreeMap<String, String>,
    #[serde(default)]
    drives: Vec<DriveDoc>,
}

#[derive(Deserialize)]
struct TheodoliteDoc {
    name: String,
    serial: serde_json::Value,
    firmware: Option<VersionDoc>,
}

#[derive(Deserialize)]
struct VersionDoc {
    version: u32,
    release: u32,
    subversion: u32,
}

#[derive(Deserialize)]
struct DriveDoc {
    axis: String,
    node_id: serde_json::Value,
    device_name: String,
    identity: IdentityDoc,
}

/// A drive's CANopen identity (object 0x1018) as report.json holds it: its fields; reports
/// written before the fields were recorded hold one line of text instead.
#[derive(Deserialize)]
#[serde(untagged)]
enum IdentityDoc {
    Fields { serial: u32 },
    Text(String),
}

impl IdentityDoc {
    /// The drive's serial number as the results store it.
    fn serial(&self) -> String {
        match self {
            IdentityDoc::Fields { serial } => serial.to_string(),
            IdentityDoc::Text(t) => t.clone(),
        }
    }
}

#[derive(Deserialize)]
struct EvaluationDoc {
    #[serde(default)]
    alignment: Vec<AlignmentDoc>,
    offsets: Option<OffsetsDoc>,
    offsets_repeat: Option<OffsetsDoc>,
    ins_shaft: Option<ShaftDoc>,
    star_shaft: Option<ShaftDoc>,
    pitch_shaft: Option<ShaftDoc>,
    pitch_reversal: Option<ShaftDoc>,
    eps_theta: Option<Estimate2Doc>,
    return_to_zero_as: Option<f64>,
    requirements: Vec<Requirement>,
}

#[derive(Deserialize)]
struct AlignmentDoc {
    roll_as: f64,
    pitch_as: f64,
    heading_as: f64,
}

#[derive(Deserialize)]
struct OffsetsDoc {
    dh1_as: f64,
    dh_z_deg: f64,
    rho_x_as: f64,
    rho_y_as: f64,
    dh_sigma_as: f64,
    rho_x_sigma_as: f64,
    rho_y_sigma_as: f64,
}

#[derive(Deserialize)]
struct ShaftDoc {
    tilt: Estimate2Doc,
    fit: FitDoc,
}

#[derive(Deserialize)]
struct FitDoc {
    rms_as: f64,
}

#[derive(Deserialize)]
struct Estimate2Doc {
    value_as: [f64; 2],
    sigma_as: [f64; 2],
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

impl RunRecord {
    /// The record of the run folder `dir`: its `report.json`, `compensation.toml` and log.
    pub fn from_run_folder(dir: &Path) -> Result<RunRecord, ResultsError> {
        let path = dir.join(REPORT_FILE);
        let text = std::fs::read(&path).map_err(|source| ResultsError::Read {
            path: path.clone(),
            source,
        })?;
        let comp_path = dir.join(COMPENSATION_FILE);
        let compensation = match std::fs::read_to_string(&comp_path) {
            Ok(t) => Some(t),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(source) => {
                return Err(ResultsError::Read {
                    path: comp_path,
                    source,
                });
            }
        };
        let log_path = dir.join(LOG_FILE);
        let log = match sha256_file(&log_path) {
            Ok(sha256) => Some(LogFile {
                path: log_path.display().to_string(),
                sha256,
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(source) => {
                return Err(ResultsError::Read {
                    path: log_path,
                    source,
                });
            }
        };
        Self::from_report(&text, log, compensation).map_err(|source| ResultsError::Parse {
            path: path.clone(),
            source,
        })
    }

    /// The record from the text of a `report.json`.
    ///
    /// Estimates, arcsec unless named: `alignment.roll|pitch|heading` (the last attempt),
    /// `dh1`, `dh_z` (deg), `rho_x`, `rho_y` and `repeat.*` of the same (V2), `eps_beta.t1|t2`
    /// (step 6), `eps_gamma.t1|t2` (step 7), `pitch_8a.kappa|i`, `pitch_8b.kappa|i`,
    /// `eps_theta.kappa|i` (combined), `*.fit_rms` of each sweep, `return_to_zero`.
    pub fn from_report(
        report_json: &[u8],
        log: Option<LogFile>,
        compensation_toml: Option<String>,
    ) -> Result<RunRecord, serde_json::Error> {
        let doc: ReportDoc = serde_json::from_slice(report_json)?;
        let h = doc.header;
        let e = doc.evaluation;
        let mut est = Vec::new();
        let mut put = |name: &str, value: f64, sigma: Option<f64>, unit: &str| {
            if let Some(value) = finite(value) {
                est.push(EstimateValue {
                    name: name.into(),
                    value,
                    sigma: sigma.and_then(finite),
                    unit: unit.into(),
                });
            }
        };
        if let Some(a) = e.alignment.last() {
            put("alignment.roll", a.roll_as, None, "arcsec");
            put("alignment.pitch", a.pitch_as, None, "arcsec");
            put("alignment.heading", a.heading_as, None, "arcsec");
        }
        for (prefix, o) in [("", &e.offsets), ("repeat.", &e.offsets_repeat)] {
            if let Some(o) = o {
                put(
                    &format!("{prefix}dh1"),
                    o.dh1_as,
                    Some(o.dh_sigma_as),
                    "arcsec",
                );
                put(
                    &format!("{prefix}dh_z"),
                    o.dh_z_deg,
                    Some(o.dh_sigma_as / 3600.0),
                    "deg",
                );
                put(
                    &format!("{prefix}rho_x"),
                    o.rho_x_as,
                    Some(o.rho_x_sigma_as),
                    "arcsec",
                );
                put(
                    &format!("{prefix}rho_y"),
                    o.rho_y_as,
                    Some(o.rho_y_sigma_as),
                    "arcsec",
                );
            }
        }
        for (prefix, comps, shaft) in [
            ("eps_beta", ["t1", "t2"], &e.ins_shaft),
            ("eps_gamma", ["t1", "t2"], &e.star_shaft),
            ("pitch_8a", ["kappa", "i"], &e.pitch_shaft),
            ("pitch_8b", ["kappa", "i"], &e.pitch_reversal),
        ] {
            if let Some(s) = shaft {
                for (k, comp) in comps.iter().enumerate() {
                    put(
                        &format!("{prefix}.{comp}"),
                        s.tilt.value_as[k],
                        Some(s.tilt.sigma_as[k]),
                        "arcsec",
                    );
                }
                put(&format!("{prefix}.fit_rms"), s.fit.rms_as, None, "arcsec");
            }
        }
        if let Some(t) = &e.eps_theta {
            put(
                "eps_theta.kappa",
                t.value_as[0],
                Some(t.sigma_as[0]),
                "arcsec",
            );
            put("eps_theta.i", t.value_as[1], Some(t.sigma_as[1]), "arcsec");
        }
        if let Some(v) = e.return_to_zero_as {
            put("return_to_zero", v, None, "arcsec");
        }
        let serial_text = |v: &serde_json::Value| match v {
            serde_json::Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        let mut devices = Vec::new();
        let mut instrument_errors = Vec::new();
        for (name, t) in &h.instruments.theodolites {
            let serial = serial_text(&t.serial);
            devices.push(Device {
                kind: "theodolite".into(),
                name: name.clone(),
                model: t.name.clone(),
                serial: serial.clone(),
                firmware: t
                    .firmware
                    .as_ref()
                    .map(|f| format!("{}.{}.{}", f.release, f.version, f.subversion)),
                port: h.instruments.ports.get(name).cloned(),
            });
            if let Some(x) = instruments::estimate(&instruments::pairs_of(&doc.measurements, name))
            {
                instrument_errors.push(InstrumentErrors {
                    serial,
                    name: name.clone(),
                    model: t.name.clone(),
                    face_pairs: x.face_pairs,
                    collimation_as: x.collimation_as,
                    collimation_sigma_as: x.collimation_sigma_as,
                    index_as: x.index_as,
                    index_sigma_as: x.index_sigma_as,
                    tilt_axis_as: x.tilt_axis_as,
                    tilt_axis_sigma_as: x.tilt_axis_sigma_as,
                });
            }
        }
        for d in &h.instruments.drives {
            devices.push(Device {
                kind: "drive".into(),
                name: d.axis.clone(),
                model: d.device_name.clone(),
                serial: d.identity.serial(),
                firmware: None,
                port: Some(format!("CANopen node {}", serial_text(&d.node_id))),
            });
        }
        let stop_kind = match (h.stop_kind.as_deref(), &h.stop_reason, doc.verdict) {
            (Some(k), _, _) => k.parse().unwrap_or(StopKind::Unclassified),
            (None, None, _) => StopKind::Completed,
            (None, Some(_), Verdict::Aborted) => StopKind::Aborted,
            (None, Some(_), _) => StopKind::Unclassified,
        };
        let requirements = e
            .requirements
            .into_iter()
            .map(|mut r| {
                r.measured = r.measured.and_then(finite);
                r.sigma = r.sigma.and_then(finite);
                r
            })
            .collect();
        Ok(RunRecord {
            run_id: h.run_id,
            unit_model: h.unit_model,
            unit_serial: h.unit_serial,
            station: h.station,
            operator: h.operator,
            backend: h.backend,
            software_version: h.software_version,
            config_sha256: h.config_sha256,
            config_path: h.config_path,
            started_utc: h.started_utc,
            finished_utc: h.finished_utc,
            verdict: doc.verdict,
            stop_kind,
            stop_reason: h.stop_reason,
            requirements,
            estimates: est,
            devices,
            instrument_errors,
            log,
            compensation_toml,
        })
    }

    /// SHA-256 of the record's JSON form without the log's path, hex: the same run gives the
    /// same hash wherever its folder has been moved to.
    pub fn sha256(&self) -> String {
        let mut r = self.clone();
        if let Some(l) = r.log.as_mut() {
            l.path.clear();
        }
        let bytes = serde_json::to_vec(&r).unwrap_or_default();
        hex(&Sha256::digest(bytes))
    }
}

/// The stored word of a comparison.
pub fn comparison_str(c: Comparison) -> &'static str {
    match c {
        Comparison::AbsAtMost => "abs_at_most",
        Comparison::AtMost => "at_most",
    }
}

/// The comparison of a stored word.
pub fn comparison_of(s: &str) -> Option<Comparison> {
    match s {
        "abs_at_most" => Some(Comparison::AbsAtMost),
        "at_most" => Some(Comparison::AtMost),
        _ => None,
    }
}

/// The outcome of a stored word.
pub fn outcome_of(s: &str) -> Option<Verdict> {
    [
        Verdict::Pass,
        Verdict::Fail,
        Verdict::Error,
        Verdict::Aborted,
    ]
    .into_iter()
    .find(|o| o.as_str().eq_ignore_ascii_case(s))
}

fn sha256_file(path: &Path) -> std::io::Result<String> {
    let mut f = std::fs::File::open(path)?;
    let mut h = Sha256::new();
    std::io::copy(&mut f, &mut h)?;
    Ok(hex(&h.finalize()))
}

fn hex(bytes: &[u8]) -> String {
    use std::fmt::Write as _;
    bytes.iter().fold(String::new(), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// The run folders under `dir`: `dir` itself if it holds a `report.json`, else its sub-folders
/// that do, sorted.
pub fn run_folders(dir: &Path) -> Result<Vec<PathBuf>, ResultsError> {
    if dir.join(REPORT_FILE).is_file() {
        return Ok(vec![dir.to_path_buf()]);
    }
    let rd = std::fs::read_dir(dir).map_err(|source| ResultsError::Read {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.join(REPORT_FILE).is_file())
        .collect();
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outcome_and_comparison_words_round_trip() {
        for o in [
            Verdict::Pass,
            Verdict::Fail,
            Verdict::Error,
            Verdict::Aborted,
        ] {
            assert_eq!(outcome_of(o.as_str()), Some(o));
        }
        assert_eq!(outcome_of("fail"), Some(Verdict::Fail));
        for c in [Comparison::AbsAtMost, Comparison::AtMost] {
            assert_eq!(comparison_of(comparison_str(c)), Some(c));
        }
    }

    #[test]
    fn a_drive_identity_reads_from_its_fields_and_from_the_older_text() {
        let fields: DriveDoc = serde_json::from_value(serde_json::json!({
            "axis": "star_pitch", "node_id": 3, "device_name": "D",
            "identity": {"vendor_id": 1447, "product_code": 7, "revision": 1, "serial": 42}
        }))
        .unwrap();
        assert_eq!(fields.identity.serial(), "42");
        let text: DriveDoc = serde_json::from_value(serde_json::json!({
            "axis": "StarPitch", "node_id": 3, "device_name": "D",
            "identity": "serial 42"
        }))
        .unwrap();
        assert_eq!(text.identity.serial(), "serial 42");
    }
}
