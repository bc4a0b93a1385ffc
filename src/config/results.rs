//! `[results]`: where finished runs are stored, and the bench-health tolerances.
//!
//! ```toml
//! [results]
//! url = "postgres://shaftcal@db.factory.lan/shaftcal"  # default: SQLite in the output folder
//! connect_timeout_ms = 5000
//! instrument_tolerance_as = 5.0
//!
//! [results.reference.362514]       # a theodolite's own errors from its calibration certificate
//! collimation_as = 3.2
//! index_as = -4.1
//! tilt_axis_as = 2.0
//! ```
//!
//! The environment variable `SHAFTCAL_RESULTS_URL` overrides `url` (see `crate::results`).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize, Serializer};

/// The `[results]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResultsConfig {
    /// Database URL: `postgres://user@host/db` or `sqlite:path`. None: `results.sqlite` in the
    /// output folder. A password in it is never written to the run log.
    #[serde(serialize_with = "redacted")]
    pub url: Option<String>,
    /// How long to wait for the database server before keeping the record in the run folder, ms.
    pub connect_timeout_ms: u64,
    /// A theodolite whose collimation, index or tilt-axis error has moved by more than this from
    /// its reference value needs service before more units are calibrated, arcsec.
    pub instrument_tolerance_as: f64,
    /// Reference values of instruments by serial number (from their calibration certificates).
    /// An instrument without one is compared with its first stored run.
    pub reference: BTreeMap<String, InstrumentReference>,
}

impl Default for ResultsConfig {
    fn default() -> Self {
        ResultsConfig {
            url: None,
            connect_timeout_ms: 5000,
            instrument_tolerance_as: 5.0,
            reference: BTreeMap::new(),
        }
    }
}

/// A theodolite's own errors as certified, arcsec.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstrumentReference {
    /// Collimation error c.
    pub collimation_as: f64,
    /// Vertical index error i.
    pub index_as: f64,
    /// Tilting-axis error a, if certified.
    #[serde(default)]
    pub tilt_axis_as: Option<f64>,
}

/// The URL with its password replaced, for records people read.
pub fn redact_url(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((userinfo, host)) => match userinfo.split_once(':') {
            Some((user, _)) => format!("{scheme}://{user}:***@{host}{path}"),
            None => url.to_string(),
        },
        None => url.to_string(),
    }
}

fn redacted<S: Serializer>(url: &Option<String>, s: S) -> Result<S::Ok, S::Error> {
    url.as_deref().map(redact_url).serialize(s)
}

impl ResultsConfig {
    /// Check every value. On error: the dotted key and what to do.
    pub fn validate(&self) -> Result<(), (String, String)> {
        if let Some(url) = &self.url {
            let known = ["sqlite:", "postgres://", "postgresql://"];
            if !known.iter().any(|p| url.starts_with(p)) {
                return Err((
                    "results.url".into(),
                    format!(
                        "`{}` is not a results database URL: use postgres://user@host/database or sqlite:path/results.sqlite",
                        redact_url(url)
                    ),
                ));
            }
        }
        if self.connect_timeout_ms == 0 {
            return Err((
                "results.connect_timeout_ms".into(),
                "must be > 0 (e.g. 5000)".into(),
            ));
        }
        if !(self.instrument_tolerance_as > 0.0) || !self.instrument_tolerance_as.is_finite() {
            return Err((
                "results.instrument_tolerance_as".into(),
                format!(
                    "{} is not a possible tolerance: give a positive number of arcseconds",
                    self.instrument_tolerance_as
                ),
            ));
        }
        for (serial, r) in &self.reference {
            let finite = r.collimation_as.is_finite()
                && r.index_as.is_finite()
                && r.tilt_axis_as.is_none_or(f64::is_finite);
            if !finite {
                return Err((
                    format!("results.reference.{serial}"),
                    "reference values must be finite numbers of arcseconds".into(),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passwords_are_redacted() {
        assert_eq!(
            redact_url("postgres://qa:s3cret@db.lan:5432/shaftcal"),
            "postgres://qa:***@db.lan:5432/shaftcal"
        );
        assert_eq!(redact_url("postgres://qa@db/x"), "postgres://qa@db/x");
        assert_eq!(
            redact_url("sqlite:runs/results.sqlite"),
            "sqlite:runs/results.sqlite"
        );
        let cfg = ResultsConfig {
            url: Some("postgres://qa:s3cret@db/x".into()),
            ..ResultsConfig::default()
        };
        let json = serde_json::to_string(&cfg).unwrap();
        assert!(!json.contains("s3cret"), "{json}");
    }
}
