//! The questions asked of the database: which runs, a unit's history, a parameter's series.

use std::collections::BTreeMap;

use serde::Serialize;
use sqlx::Row as _;

use super::record::{comparison_of, outcome_of};
use super::spc::SpecLimit;
use super::store::unix_seconds;
use super::{ResultsDb, ResultsError};
use crate::procedure::requirements::Verdict;

/// Rows per table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TableCounts {
    /// Runs.
    pub runs: i64,
    /// Requirements.
    pub requirements: i64,
    /// Estimates.
    pub estimates: i64,
    /// Instruments and drives.
    pub devices: i64,
    /// Instrument error estimates.
    pub instrument_errors: i64,
}

/// Which runs `results list` shows.
#[derive(Debug, Clone, Default)]
pub struct ListFilter {
    /// Unit serial.
    pub serial: Option<String>,
    /// Verdict.
    pub verdict: Option<Verdict>,
    /// Started at or after, Unix seconds.
    pub since_unix: Option<i64>,
    /// Station name.
    pub station: Option<String>,
}

impl ListFilter {
    /// `YYYY-MM-DD` (midnight UTC) or RFC 3339 to Unix seconds.
    pub fn parse_since(text: &str) -> Result<i64, ResultsError> {
        let full = if text.len() == 10 {
            format!("{text}T00:00:00Z")
        } else {
            text.to_string()
        };
        unix_seconds(&full).map_err(|_| ResultsError::BadTime {
            text: text.to_string(),
        })
    }

    /// ` WHERE …` over `runs r` with numbered placeholders, and the values.
    fn sql(&self) -> (String, Vec<FilterValue>) {
        let mut conds = Vec::new();
        let mut vals = Vec::new();
        let mut add = |cond: &str, v: FilterValue| {
            vals.push(v);
            conds.push(cond.replace('?', &format!("${}", vals.len())));
        };
        if let Some(s) = &self.serial {
            add("r.unit_serial = ?", FilterValue::Text(s.clone()));
        }
        if let Some(v) = self.verdict {
            add("r.verdict = ?", FilterValue::Text(v.as_str().into()));
        }
        if let Some(t) = self.since_unix {
            add("r.started_unix >= ?", FilterValue::Int(t));
        }
        if let Some(s) = &self.station {
            add("r.station = ?", FilterValue::Text(s.clone()));
        }
        let sql = if conds.is_empty() {
            String::new()
        } else {
            format!(" WHERE {}", conds.join(" AND "))
        };
        (sql, vals)
    }
}

enum FilterValue {
    Text(String),
    Int(i64),
}

/// One run as listed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRow {
    /// Run id.
    pub run_id: String,
    /// Unit model.
    pub unit_model: String,
    /// Unit serial.
    pub unit_serial: String,
    /// Station.
    pub station: String,
    /// Operator.
    pub operator: String,
    /// Start, UTC.
    pub started_utc: String,
    /// End, UTC.
    pub finished_utc: String,
    /// Verdict.
    pub verdict: String,
    /// `completed`, `error`, `aborted`.
    pub stop_kind: String,
    /// Why it stopped early.
    pub stop_reason: Option<String>,
    /// SHA-256 of the log.
    pub log_sha256: Option<String>,
    /// Requirements that failed.
    pub failed: Vec<String>,
}

const RUN_COLS: &str = "r.run_id, r.unit_model, r.unit_serial, r.station, r.operator, r.started_utc, r.finished_utc, r.verdict, r.stop_kind, r.stop_reason, r.log_sha256";

fn run_row(row: &sqlx::any::AnyRow) -> Result<RunRow, sqlx::Error> {
    Ok(RunRow {
        run_id: row.try_get(0)?,
        unit_model: row.try_get(1)?,
        unit_serial: row.try_get(2)?,
        station: row.try_get(3)?,
        operator: row.try_get(4)?,
        started_utc: row.try_get(5)?,
        finished_utc: row.try_get(6)?,
        verdict: row.try_get(7)?,
        stop_kind: row.try_get(8)?,
        stop_reason: row.try_get(9)?,
        log_sha256: row.try_get(10)?,
        failed: Vec::new(),
    })
}

/// One estimate of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimateRow {
    /// Run id.
    pub run_id: String,
    /// Name.
    pub name: String,
    /// Value.
    pub value: f64,
    /// 1-sigma.
    pub sigma: Option<f64>,
    /// Unit.
    pub unit: String,
}

/// A unit's history.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnitHistory {
    /// The serial.
    pub serial: String,
    /// Every run, oldest first.
    pub runs: Vec<RunRow>,
    /// Every estimate of those runs.
    pub estimates: Vec<EstimateRow>,
}

/// Whose values a trend charts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scope {
    /// Each unit's latest PASS (the production as shipped).
    LatestPassPerUnit,
    /// Every run with a value.
    AllRuns,
}

/// One point of a parameter's series.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeriesPoint {
    /// Run id.
    pub run_id: String,
    /// Unit serial.
    pub unit_serial: String,
    /// Station.
    pub station: String,
    /// Start, UTC.
    pub started_utc: String,
    /// Verdict of the run.
    pub verdict: String,
    /// Value.
    pub value: f64,
    /// 1-sigma.
    pub sigma: Option<f64>,
}

/// A parameter over the production, in order of the runs' start.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Series {
    /// Requirement id or estimate name.
    pub param: String,
    /// `requirement` or `estimate`.
    pub kind: &'static str,
    /// Unit.
    pub unit: String,
    /// The specification limit (a requirement's, as of its latest run).
    pub spec: Option<SpecLimit>,
    /// Whose values.
    pub scope: Scope,
    /// The points.
    pub points: Vec<SeriesPoint>,
}

impl ResultsDb {
    /// The runs matching `f`, oldest first.
    pub async fn list(&self, f: &ListFilter) -> Result<Vec<RunRow>, ResultsError> {
        let err = self.err();
        let (cond, vals) = f.sql();
        let sql = format!("SELECT {RUN_COLS} FROM runs r{cond} ORDER BY r.started_unix, r.run_id");
        let rows = bind_filter(sqlx::query(&sql), &vals)
            .fetch_all(&self.pool)
            .await
            .map_err(&err)?;
        let mut runs: Vec<RunRow> = rows
            .iter()
            .map(run_row)
            .collect::<Result<_, _>>()
            .map_err(&err)?;
        let failed_cond = if cond.is_empty() {
            " WHERE q.outcome = 'FAIL'".to_string()
        } else {
            format!("{cond} AND q.outcome = 'FAIL'")
        };
        let sql = format!(
            "SELECT q.run_id, q.req_id FROM requirements q JOIN runs r ON r.run_id = q.run_id{failed_cond} ORDER BY q.run_id, q.ordinal"
        );
        let rows = bind_filter(sqlx::query(&sql), &vals)
            .fetch_all(&self.pool)
            .await
            .map_err(&err)?;
        let mut failed: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for row in rows {
            failed
                .entry(row.try_get(0).map_err(&err)?)
                .or_default()
                .push(row.try_get(1).map_err(&err)?);
        }
        for r in &mut runs {
            if let Some(f) = failed.remove(&r.run_id) {
                r.failed = f;
            }
        }
        Ok(runs)
    }

    /// Every run of a unit with its estimates.
    pub async fn unit_history(&self, serial: &str) -> Result<UnitHistory, ResultsError> {
        let err = self.err();
        let runs = self
            .list(&ListFilter {
                serial: Some(serial.to_string()),
                ..ListFilter::default()
            })
            .await?;
        let rows = sqlx::query(
            "SELECT e.run_id, e.name, e.value, e.sigma, e.unit FROM estimates e JOIN runs r ON r.run_id = e.run_id WHERE r.unit_serial = $1 ORDER BY r.started_unix, r.run_id, e.name",
        )
        .bind(serial.to_string())
        .fetch_all(&self.pool)
        .await
        .map_err(&err)?;
        let estimates = rows
            .iter()
            .map(|row| {
                Ok(EstimateRow {
                    run_id: row.try_get(0)?,
                    name: row.try_get(1)?,
                    value: row.try_get(2)?,
                    sigma: row.try_get(3)?,
                    unit: row.try_get(4)?,
                })
            })
            .collect::<Result<_, sqlx::Error>>()
            .map_err(&err)?;
        Ok(UnitHistory {
            serial: serial.to_string(),
            runs,
            estimates,
        })
    }

    /// The series of a requirement id or an estimate name.
    pub async fn series(&self, param: &str, scope: Scope) -> Result<Series, ResultsError> {
        let err = self.err();
        let pts = |rows: Vec<sqlx::any::AnyRow>| -> Result<Vec<(SeriesPoint, sqlx::any::AnyRow)>, sqlx::Error> {
            rows.into_iter()
                .map(|row| {
                    Ok((
                        SeriesPoint {
                            run_id: row.try_get(0)?,
                            unit_serial: row.try_get(1)?,
                            station: row.try_get(2)?,
                            started_utc: row.try_get(3)?,
                            verdict: row.try_get(4)?,
                            value: row.try_get(5)?,
                            sigma: row.try_get(6)?,
                        },
                        row,
                    ))
                })
                .collect()
        };
        let head = "SELECT r.run_id, r.unit_serial, r.station, r.started_utc, r.verdict, x.value, x.sigma, x.unit";
        let order = "ORDER BY r.started_unix, r.run_id";
        let rows = sqlx::query(&format!(
            "{head}, x.limit_value, x.comparison FROM requirements x JOIN runs r ON r.run_id = x.run_id WHERE x.req_id = $1 AND x.value IS NOT NULL {order}"
        ))
        .bind(param.to_string())
        .fetch_all(&self.pool)
        .await
        .map_err(&err)?;
        let (kind, rows) = if rows.is_empty() {
            let rows = sqlx::query(&format!(
                "{head} FROM estimates x JOIN runs r ON r.run_id = x.run_id WHERE x.name = $1 {order}"
            ))
            .bind(param.to_string())
            .fetch_all(&self.pool)
            .await
            .map_err(&err)?;
            ("estimate", rows)
        } else {
            ("requirement", rows)
        };
        let all = pts(rows).map_err(&err)?;
        let Some((_, last)) = all.last() else {
            return Err(ResultsError::UnknownParameter {
                param: param.to_string(),
            });
        };
        let unit: String = last.try_get(7).map_err(&err)?;
        let spec = if kind == "requirement" {
            let limit: f64 = last.try_get(8).map_err(&err)?;
            let cmp: String = last.try_get(9).map_err(&err)?;
            comparison_of(&cmp).map(|comparison| SpecLimit { limit, comparison })
        } else {
            None
        };
        let mut points: Vec<SeriesPoint> = all.into_iter().map(|(p, _)| p).collect();
        if scope == Scope::LatestPassPerUnit {
            let mut latest: BTreeMap<&str, usize> = BTreeMap::new();
            for (k, p) in points.iter().enumerate() {
                if outcome_of(&p.verdict) == Some(Verdict::Pass) {
                    latest.insert(&p.unit_serial, k);
                }
            }
            let mut keep: Vec<usize> = latest.into_values().collect();
            keep.sort_unstable();
            points = keep.into_iter().map(|k| points[k].clone()).collect();
        }
        Ok(Series {
            param: param.to_string(),
            kind,
            unit,
            spec,
            scope,
            points,
        })
    }

    /// How many rows each table holds.
    pub async fn table_counts(&self) -> Result<TableCounts, ResultsError> {
        let mut n = [0i64; 5];
        for (k, t) in [
            "runs",
            "requirements",
            "estimates",
            "devices",
            "instrument_errors",
        ]
        .iter()
        .enumerate()
        {
            n[k] = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {t}"))
                .fetch_one(&self.pool)
                .await
                .map_err(self.err())?;
        }
        Ok(TableCounts {
            runs: n[0],
            requirements: n[1],
            estimates: n[2],
            devices: n[3],
            instrument_errors: n[4],
        })
    }

    /// The schema migrations applied, oldest first.
    pub async fn migration_versions(&self) -> Result<Vec<i64>, ResultsError> {
        sqlx::query_scalar("SELECT version FROM _sqlx_migrations WHERE success ORDER BY version")
            .fetch_all(&self.pool)
            .await
            .map_err(self.err())
    }

    /// How many runs are stored.
    pub async fn count_runs(&self) -> Result<i64, ResultsError> {
        sqlx::query_scalar("SELECT COUNT(*) FROM runs")
            .fetch_one(&self.pool)
            .await
            .map_err(self.err())
    }
}

fn bind_filter<'q>(
    mut q: sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments<'q>>,
    vals: &[FilterValue],
) -> sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments<'q>> {
    for v in vals {
        q = match v {
            FilterValue::Text(s) => q.bind(s.clone()),
            FilterValue::Int(i) => q.bind(*i),
        };
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filters_number_their_placeholders() {
        let f = ListFilter {
            serial: Some("U1".into()),
            verdict: Some(Verdict::Fail),
            since_unix: Some(5),
            station: Some("B2".into()),
        };
        let (sql, vals) = f.sql();
        assert_eq!(
            sql,
            " WHERE r.unit_serial = $1 AND r.verdict = $2 AND r.started_unix >= $3 AND r.station = $4"
        );
        assert_eq!(vals.len(), 4);
        assert_eq!(ListFilter::default().sql().0, "");
        assert_eq!(ListFilter::parse_since("1970-01-02").unwrap(), 86_400);
        assert!(ListFilter::parse_since("last week").is_err());
    }
}
