//! Storing a run's record: one transaction per run, idempotent by run id.
//!
//! The run row goes in first with `ON CONFLICT (run_id) DO NOTHING`; if it was already there the
//! transaction is rolled back and the stored record's SHA-256 compared with the one offered:
//! equal, nothing to do ([`Stored::AlreadyStored`]); different, [`ResultsError::Conflict`]. A
//! second writer of the same run on PostgreSQL waits on the first one's row and then finds it.

use std::path::PathBuf;

use super::record::{RunRecord, comparison_str};
use super::{ResultsDb, ResultsError};

/// What storing a record did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stored {
    /// The run is now in the database.
    Inserted,
    /// The same record was already there; nothing changed.
    AlreadyStored,
}

/// One value bound to a statement.
enum Val {
    Text(String),
    OptText(Option<String>),
    Int(i64),
    Real(f64),
    OptReal(Option<f64>),
}

/// `INSERT INTO table (cols) VALUES ($1, …), (…)` for `rows` rows.
fn insert_sql(table: &str, cols: &[&str], rows: usize) -> String {
    let mut s = format!("INSERT INTO {table} ({}) VALUES ", cols.join(", "));
    let mut n = 0;
    for r in 0..rows {
        if r > 0 {
            s.push_str(", ");
        }
        s.push('(');
        for c in 0..cols.len() {
            if c > 0 {
                s.push_str(", ");
            }
            n += 1;
            s.push_str(&format!("${n}"));
        }
        s.push(')');
    }
    s
}

async fn insert_rows(
    tx: &mut sqlx::Transaction<'_, sqlx::Any>,
    table: &str,
    cols: &[&str],
    rows: Vec<Vec<Val>>,
) -> Result<u64, sqlx::Error> {
    if rows.is_empty() {
        return Ok(0);
    }
    let sql = insert_sql(table, cols, rows.len());
    let q = bind_all(sqlx::query(&sql), rows.into_iter().flatten());
    Ok(q.execute(&mut **tx).await?.rows_affected())
}

type AnyQuery<'q> = sqlx::query::Query<'q, sqlx::Any, sqlx::any::AnyArguments<'q>>;

fn bind_all<'q>(mut q: AnyQuery<'q>, values: impl IntoIterator<Item = Val>) -> AnyQuery<'q> {
    for v in values {
        q = match v {
            Val::Text(s) => q.bind(s),
            Val::OptText(s) => q.bind(s),
            Val::Int(i) => q.bind(i),
            Val::Real(x) => q.bind(x),
            Val::OptReal(x) => q.bind(x),
        };
    }
    q
}

/// Unix seconds of an RFC 3339 time.
pub fn unix_seconds(rfc3339: &str) -> Result<i64, ResultsError> {
    humantime::parse_rfc3339_weak(rfc3339.trim_end_matches('Z'))
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_secs() as i64)
        .ok_or_else(|| ResultsError::BadTime {
            text: rfc3339.to_string(),
        })
}

impl ResultsDb {
    /// Store one run's record (one transaction).
    pub async fn store(&self, r: &RunRecord) -> Result<Stored, ResultsError> {
        let err = self.err();
        let sha = r.sha256();
        let started_unix = unix_seconds(&r.started_utc)?;
        let mut tx = self.pool.begin().await.map_err(&err)?;
        let run_cols = [
            "run_id",
            "unit_model",
            "unit_serial",
            "station",
            "operator",
            "backend",
            "software_version",
            "config_sha256",
            "config_path",
            "started_utc",
            "finished_utc",
            "started_unix",
            "verdict",
            "stop_kind",
            "stop_reason",
            "log_path",
            "log_sha256",
            "compensation_toml",
            "record_sha256",
            "stored_utc",
        ];
        let run_row = vec![
            Val::Text(r.run_id.clone()),
            Val::Text(r.unit_model.clone()),
            Val::Text(r.unit_serial.clone()),
            Val::Text(r.station.clone()),
            Val::Text(r.operator.clone()),
            Val::Text(r.backend.clone()),
            Val::Text(r.software_version.clone()),
            Val::Text(r.config_sha256.clone()),
            Val::Text(r.config_path.clone()),
            Val::Text(r.started_utc.clone()),
            Val::Text(r.finished_utc.clone()),
            Val::Int(started_unix),
            Val::Text(r.verdict.as_str().into()),
            Val::Text(r.stop_kind.as_str().into()),
            Val::OptText(r.stop_reason.clone()),
            Val::OptText(r.log.as_ref().map(|l| l.path.clone())),
            Val::OptText(r.log.as_ref().map(|l| l.sha256.clone())),
            Val::OptText(r.compensation_toml.clone()),
            Val::Text(sha.clone()),
            Val::Text(humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string()),
        ];
        let sql = format!(
            "{} ON CONFLICT (run_id) DO NOTHING",
            insert_sql("runs", &run_cols, 1)
        );
        let q = bind_all(sqlx::query(&sql), run_row);
        let inserted = q.execute(&mut *tx).await.map_err(&err)?.rows_affected();
        if inserted == 0 {
            let stored: Option<String> =
                sqlx::query_scalar("SELECT record_sha256 FROM runs WHERE run_id = $1")
                    .bind(r.run_id.clone())
                    .fetch_optional(&mut *tx)
                    .await
                    .map_err(&err)?;
            tx.rollback().await.map_err(&err)?;
            return match stored {
                Some(s) if s == sha => Ok(Stored::AlreadyStored),
                Some(stored) => Err(ResultsError::Conflict {
                    run_id: r.run_id.clone(),
                    stored,
                    offered: sha,
                }),
                None => Err(err(sqlx::Error::RowNotFound)),
            };
        }
        let id = || Val::Text(r.run_id.clone());
        let mut seen = std::collections::BTreeSet::new();
        let reqs: Vec<Vec<Val>> = r
            .requirements
            .iter()
            .enumerate()
            .filter(|(_, q)| seen.insert(q.id.clone()))
            .map(|(k, q)| {
                vec![
                    id(),
                    Val::Int(k as i64),
                    Val::Text(q.id.clone()),
                    Val::Text(q.name.clone()),
                    Val::Text(q.step.clone()),
                    Val::OptReal(q.measured),
                    Val::OptReal(q.sigma),
                    Val::Real(q.limit),
                    Val::Text(comparison_str(q.comparison).into()),
                    Val::Text(q.unit.clone()),
                    Val::Text(q.outcome.as_str().into()),
                    Val::Text(q.detail.clone()),
                ]
            })
            .collect();
        let req_cols = [
            "run_id",
            "ordinal",
            "req_id",
            "name",
            "step",
            "value",
            "sigma",
            "limit_value",
            "comparison",
            "unit",
            "outcome",
            "detail",
        ];
        let mut seen = std::collections::BTreeSet::new();
        let ests: Vec<Vec<Val>> = r
            .estimates
            .iter()
            .filter(|e| seen.insert(e.name.clone()))
            .map(|e| {
                vec![
                    id(),
                    Val::Text(e.name.clone()),
                    Val::Real(e.value),
                    Val::OptReal(e.sigma),
                    Val::Text(e.unit.clone()),
                ]
            })
            .collect();
        let mut seen = std::collections::BTreeSet::new();
        let devs: Vec<Vec<Val>> = r
            .devices
            .iter()
            .filter(|d| seen.insert((d.kind.clone(), d.name.clone())))
            .map(|d| {
                vec![
                    id(),
                    Val::Text(d.kind.clone()),
                    Val::Text(d.name.clone()),
                    Val::Text(d.model.clone()),
                    Val::Text(d.serial.clone()),
                    Val::OptText(d.firmware.clone()),
                    Val::OptText(d.port.clone()),
                ]
            })
            .collect();
        let mut seen = std::collections::BTreeSet::new();
        let instr: Vec<Vec<Val>> = r
            .instrument_errors
            .iter()
            .filter(|i| seen.insert(i.serial.clone()))
            .map(|i| {
                vec![
                    id(),
                    Val::Text(i.serial.clone()),
                    Val::Text(i.name.clone()),
                    Val::Text(i.model.clone()),
                    Val::Int(i64::from(i.face_pairs)),
                    Val::Real(i.collimation_as),
                    Val::OptReal(i.collimation_sigma_as),
                    Val::Real(i.index_as),
                    Val::OptReal(i.index_sigma_as),
                    Val::OptReal(i.tilt_axis_as),
                    Val::OptReal(i.tilt_axis_sigma_as),
                ]
            })
            .collect();
        let children = async {
            insert_rows(&mut tx, "requirements", &req_cols, reqs).await?;
            insert_rows(
                &mut tx,
                "estimates",
                &["run_id", "name", "value", "sigma", "unit"],
                ests,
            )
            .await?;
            insert_rows(
                &mut tx,
                "devices",
                &[
                    "run_id", "kind", "name", "model", "serial", "firmware", "port",
                ],
                devs,
            )
            .await?;
            insert_rows(
                &mut tx,
                "instrument_errors",
                &[
                    "run_id",
                    "instrument_serial",
                    "instrument_name",
                    "instrument_model",
                    "face_pairs",
                    "collimation_as",
                    "collimation_sigma_as",
                    "index_as",
                    "index_sigma_as",
                    "tilt_axis_as",
                    "tilt_axis_sigma_as",
                ],
                instr,
            )
            .await?;
            Ok::<_, sqlx::Error>(())
        };
        // On error the transaction is dropped, which rolls it back: nothing is stored half.
        children.await.map_err(&err)?;
        tx.commit().await.map_err(&err)?;
        Ok(Stored::Inserted)
    }
}

/// The tally of storing many records (sync, import).
#[derive(Debug, Default)]
pub struct Tally {
    /// Run ids newly stored.
    pub stored: Vec<String>,
    /// Run ids that were already stored.
    pub already: Vec<String>,
    /// Folders or files that could not be stored, and why.
    pub failed: Vec<(PathBuf, ResultsError)>,
}

impl Tally {
    /// Count one result.
    pub fn add(&mut self, path: PathBuf, run_id: &str, r: Result<Stored, ResultsError>) {
        match r {
            Ok(Stored::Inserted) => self.stored.push(run_id.to_string()),
            Ok(Stored::AlreadyStored) => self.already.push(run_id.to_string()),
            Err(e) => self.failed.push((path, e)),
        }
    }

    /// Nothing failed.
    pub fn is_ok(&self) -> bool {
        self.failed.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_placeholders() {
        assert_eq!(
            insert_sql("t", &["a", "b"], 2),
            "INSERT INTO t (a, b) VALUES ($1, $2), ($3, $4)"
        );
        assert_eq!(unix_seconds("1970-01-01T00:01:00Z").unwrap(), 60);
        assert!(unix_seconds("yesterday").is_err());
    }
}
