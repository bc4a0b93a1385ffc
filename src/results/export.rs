//! `shaftcal results export --csv`: every stored value in long form, one row per run and
//! parameter (requirements, estimates, the instruments' own errors), so that a spreadsheet or
//! pandas can pivot it any way. Streamed: the whole database never sits in memory.

use std::io::Write;

use futures::TryStreamExt as _;
use sqlx::Row as _;

use super::{ResultsDb, ResultsError};

/// The CSV columns.
pub const COLUMNS: [&str; 18] = [
    "run_id",
    "unit_model",
    "unit_serial",
    "station",
    "operator",
    "started_utc",
    "finished_utc",
    "verdict",
    "stop_kind",
    "kind",
    "name",
    "instrument_serial",
    "value",
    "sigma",
    "unit",
    "limit",
    "comparison",
    "outcome",
];

const RUN: &str = "r.run_id, r.unit_model, r.unit_serial, r.station, r.operator, r.started_utc, r.finished_utc, r.verdict, r.stop_kind";

impl ResultsDb {
    /// Write the CSV to `out`; returns the number of data rows.
    pub async fn export_csv<W: Write>(&self, out: W) -> Result<u64, ResultsError> {
        let err = self.err();
        let mut w = csv::Writer::from_writer(out);
        w.write_record(COLUMNS)?;
        let order = "ORDER BY r.started_unix, r.run_id";
        let queries = [
            format!(
                "SELECT {RUN}, CAST('requirement' AS TEXT), x.req_id, CAST('' AS TEXT), x.value, x.sigma, x.unit, x.limit_value, x.comparison, x.outcome FROM requirements x JOIN runs r ON r.run_id = x.run_id {order}, x.ordinal"
            ),
            format!(
                "SELECT {RUN}, CAST('estimate' AS TEXT), x.name, CAST('' AS TEXT), x.value, x.sigma, x.unit, CAST(NULL AS DOUBLE PRECISION), CAST('' AS TEXT), CAST('' AS TEXT) FROM estimates x JOIN runs r ON r.run_id = x.run_id {order}, x.name"
            ),
            format!(
                "SELECT {RUN}, CAST('instrument' AS TEXT), CAST('collimation' AS TEXT), x.instrument_serial, x.collimation_as, x.collimation_sigma_as, CAST('arcsec' AS TEXT), CAST(NULL AS DOUBLE PRECISION), CAST('' AS TEXT), CAST('' AS TEXT) FROM instrument_errors x JOIN runs r ON r.run_id = x.run_id {order}, x.instrument_serial"
            ),
            format!(
                "SELECT {RUN}, CAST('instrument' AS TEXT), CAST('vertical_index' AS TEXT), x.instrument_serial, x.index_as, x.index_sigma_as, CAST('arcsec' AS TEXT), CAST(NULL AS DOUBLE PRECISION), CAST('' AS TEXT), CAST('' AS TEXT) FROM instrument_errors x JOIN runs r ON r.run_id = x.run_id {order}, x.instrument_serial"
            ),
            format!(
                "SELECT {RUN}, CAST('instrument' AS TEXT), CAST('tilt_axis' AS TEXT), x.instrument_serial, x.tilt_axis_as, x.tilt_axis_sigma_as, CAST('arcsec' AS TEXT), CAST(NULL AS DOUBLE PRECISION), CAST('' AS TEXT), CAST('' AS TEXT) FROM instrument_errors x JOIN runs r ON r.run_id = x.run_id WHERE x.tilt_axis_as IS NOT NULL {order}, x.instrument_serial"
            ),
        ];
        let num = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
        let mut n = 0;
        for sql in &queries {
            let mut rows = sqlx::query(sql).fetch(&self.pool);
            while let Some(row) = rows.try_next().await.map_err(&err)? {
                let mut rec: Vec<String> = Vec::with_capacity(COLUMNS.len());
                for k in 0..12 {
                    rec.push(row.try_get::<String, _>(k).map_err(&err)?);
                }
                rec.push(num(row.try_get(12).map_err(&err)?));
                rec.push(num(row.try_get(13).map_err(&err)?));
                rec.push(row.try_get::<String, _>(14).map_err(&err)?);
                rec.push(num(row.try_get(15).map_err(&err)?));
                rec.push(row.try_get::<String, _>(16).map_err(&err)?);
                rec.push(row.try_get::<String, _>(17).map_err(&err)?);
                w.write_record(&rec)?;
                n += 1;
            }
        }
        w.flush().map_err(|e| ResultsError::Csv(e.into()))?;
        Ok(n)
    }
}
