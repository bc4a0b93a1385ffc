//! Bench health: each theodolite's own errors (collimation, index, tilting axis) over time, by
//! serial number, against its reference value: the certificate's (`[results.reference.SERIAL]`)
//! or else its first stored run. An instrument that has moved beyond the tolerance since needs
//! service before more units are calibrated on its bench.

use serde::Serialize;
use sqlx::Row as _;

use super::{ResultsDb, ResultsError};
use crate::config::results::ResultsConfig;

/// One run's estimate of an instrument's errors, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InstrumentPoint {
    /// Run id.
    pub run_id: String,
    /// Start of the run, UTC.
    pub started_utc: String,
    /// Station of the run.
    pub station: String,
    /// Face pairs used.
    pub face_pairs: i64,
    /// Collimation c.
    pub collimation_as: f64,
    /// Vertical index i.
    pub index_as: f64,
    /// Tilting-axis error a.
    pub tilt_axis_as: Option<f64>,
}

/// Where the reference values come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "source", content = "run_id")]
pub enum ReferenceSource {
    /// `[results.reference.SERIAL]` (the calibration certificate).
    Configured,
    /// The instrument's first stored run.
    FirstRun(String),
}

/// The values an instrument is compared with, arcsec.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reference {
    /// Where from.
    pub source: ReferenceSource,
    /// Collimation c.
    pub collimation_as: f64,
    /// Vertical index i.
    pub index_as: f64,
    /// Tilting-axis error a.
    pub tilt_axis_as: Option<f64>,
}

/// One instrument's health.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InstrumentHealth {
    /// Serial number.
    pub serial: String,
    /// Model.
    pub model: String,
    /// Station of its latest run.
    pub station: String,
    /// The reference.
    pub reference: Reference,
    /// Its runs, oldest first.
    pub points: Vec<InstrumentPoint>,
    /// The tolerance applied, arcsec.
    pub tolerance_as: f64,
    /// What has moved beyond the tolerance (empty: healthy).
    pub warnings: Vec<String>,
}

/// Compare the latest point with the reference.
pub fn assess(
    serial: &str,
    model: &str,
    reference: &Reference,
    latest: &InstrumentPoint,
    tolerance_as: f64,
) -> Vec<String> {
    let from = match &reference.source {
        ReferenceSource::Configured => "its certificate".to_string(),
        ReferenceSource::FirstRun(id) => format!("its first stored run {id}"),
    };
    let mut out = Vec::new();
    for (what, now, then) in [
        (
            "collimation",
            Some(latest.collimation_as),
            Some(reference.collimation_as),
        ),
        (
            "vertical index",
            Some(latest.index_as),
            Some(reference.index_as),
        ),
        (
            "tilting-axis error",
            latest.tilt_axis_as,
            reference.tilt_axis_as,
        ),
    ] {
        if let (Some(now), Some(then)) = (now, then) {
            let moved = now - then;
            if moved.abs() > tolerance_as {
                out.push(format!(
                    "theodolite {serial} ({model}): {what} {now:.1}\" in run {} has moved {moved:+.1}\" from {then:.1}\" of {from}, beyond the {tolerance_as}\" tolerance: service or re-calibrate the instrument before more units are calibrated on {}",
                    latest.run_id, latest.station
                ));
            }
        }
    }
    out
}

impl ResultsDb {
    /// Every instrument's health; only those last used at `station`, if given.
    pub async fn bench_health(
        &self,
        cfg: &ResultsConfig,
        tolerance_as: f64,
        station: Option<&str>,
    ) -> Result<Vec<InstrumentHealth>, ResultsError> {
        let err = self.err();
        let rows = sqlx::query(
            "SELECT e.instrument_serial, e.instrument_model, r.run_id, r.started_utc, r.station, e.face_pairs, e.collimation_as, e.index_as, e.tilt_axis_as \
             FROM instrument_errors e JOIN runs r ON r.run_id = e.run_id \
             ORDER BY e.instrument_serial, r.started_unix, r.run_id",
        )
        .fetch_all(&self.pool)
        .await
        .map_err(&err)?;
        let mut out: Vec<InstrumentHealth> = Vec::new();
        for row in rows {
            let serial: String = row.try_get(0).map_err(&err)?;
            let model: String = row.try_get(1).map_err(&err)?;
            let p = InstrumentPoint {
                run_id: row.try_get(2).map_err(&err)?,
                started_utc: row.try_get(3).map_err(&err)?,
                station: row.try_get(4).map_err(&err)?,
                face_pairs: row.try_get(5).map_err(&err)?,
                collimation_as: row.try_get(6).map_err(&err)?,
                index_as: row.try_get(7).map_err(&err)?,
                tilt_axis_as: row.try_get(8).map_err(&err)?,
            };
            match out.last_mut() {
                Some(h) if h.serial == serial => {
                    h.station = p.station.clone();
                    h.points.push(p);
                }
                _ => {
                    let reference = match cfg.reference.get(&serial) {
                        Some(r) => Reference {
                            source: ReferenceSource::Configured,
                            collimation_as: r.collimation_as,
                            index_as: r.index_as,
                            tilt_axis_as: r.tilt_axis_as,
                        },
                        None => Reference {
                            source: ReferenceSource::FirstRun(p.run_id.clone()),
                            collimation_as: p.collimation_as,
                            index_as: p.index_as,
                            tilt_axis_as: p.tilt_axis_as,
                        },
                    };
                    out.push(InstrumentHealth {
                        serial,
                        model,
                        station: p.station.clone(),
                        reference,
                        points: vec![p],
                        tolerance_as,
                        warnings: Vec::new(),
                    });
                }
            }
        }
        out.retain(|h| station.is_none_or(|s| h.station == s));
        for h in &mut out {
            if let Some(last) = h.points.last() {
                h.warnings = assess(&h.serial, &h.model, &h.reference, last, tolerance_as);
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warns_only_beyond_the_tolerance() {
        let reference = Reference {
            source: ReferenceSource::FirstRun("R0".into()),
            collimation_as: 3.0,
            index_as: -2.0,
            tilt_axis_as: Some(1.0),
        };
        let mut p = InstrumentPoint {
            run_id: "R9".into(),
            started_utc: String::new(),
            station: "Bench 2".into(),
            face_pairs: 100,
            collimation_as: 7.9,
            index_as: -6.9,
            tilt_axis_as: None,
        };
        assert!(assess("362514", "TM30", &reference, &p, 5.0).is_empty());
        p.collimation_as = 8.5;
        p.tilt_axis_as = Some(-5.0);
        let w = assess("362514", "TM30", &reference, &p, 5.0);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].contains("collimation") && w[0].contains("+5.5\""),
            "{w:?}"
        );
        assert!(w[0].contains("first stored run R0") && w[0].contains("Bench 2"));
        assert!(w[1].contains("tilting-axis error") && w[1].contains("-6.0\""));
    }
}
