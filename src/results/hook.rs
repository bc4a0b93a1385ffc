//! What a run does with the results database: at its start, warn of instruments that need
//! service ([`bench_warnings`]); at its end, store its record or keep it in the run folder, and
//! store any records earlier runs left waiting ([`after_run`]). Neither can fail the run: a
//! database that cannot be reached is reported as a warning, and nothing is lost.

use std::path::{Path, PathBuf};
use std::time::Duration;

use super::record::RunRecord;
use super::{ResultsDb, ResultsError, ResultsUrl, Stored, outbox};
use crate::config::results::ResultsConfig;

async fn open(cfg: &ResultsConfig, out_root: &Path) -> Result<ResultsDb, ResultsError> {
    let url = ResultsUrl::resolve(cfg.url.as_deref(), out_root)?;
    ResultsDb::open(&url, Duration::from_millis(cfg.connect_timeout_ms)).await
}

/// The bench-health warnings for the instruments last used at `station` (printed at the start
/// of a run). A database that cannot be read gives one warning saying so.
pub async fn bench_warnings(cfg: &ResultsConfig, out_root: &Path, station: &str) -> Vec<String> {
    let health = match open(cfg, out_root).await {
        Ok(db) => {
            let h = db
                .bench_health(cfg, cfg.instrument_tolerance_as, Some(station))
                .await;
            db.close().await;
            h
        }
        Err(e) => Err(e),
    };
    match health {
        Ok(h) => h.into_iter().flat_map(|h| h.warnings).collect(),
        Err(e) => vec![format!("bench health not checked: {e}")],
    }
}

/// What [`after_run`] did.
#[derive(Debug)]
pub struct AfterRun {
    /// Lines for the operator.
    pub notes: Vec<String>,
    /// Files written into the run folder (the waiting record, when the database was not reached).
    pub files: Vec<PathBuf>,
}

/// Store the finished run in `run_dir` (whose output folder is `out_root`); if that fails, keep
/// its record in the run folder. Then store the records earlier runs left waiting.
pub async fn after_run(cfg: &ResultsConfig, out_root: &Path, run_dir: &Path) -> AfterRun {
    let mut notes = Vec::new();
    let mut files = Vec::new();
    let record = match RunRecord::from_run_folder(run_dir) {
        Ok(r) => r,
        Err(e) => {
            notes.push(format!(
                "warning: the run was not stored in the results database: {e} (`shaftcal results import {}` stores it once fixed)",
                run_dir.display()
            ));
            return AfterRun { notes, files };
        }
    };
    let stored = match open(cfg, out_root).await {
        Ok(db) => {
            let r = db.store(&record).await;
            if r.is_ok() {
                let synced = outbox::sync(&db, out_root).await;
                if !synced.stored.is_empty() {
                    notes.push(format!(
                        "results: {} record(s) that earlier runs left waiting are now stored",
                        synced.stored.len()
                    ));
                }
                for (p, e) in &synced.failed {
                    notes.push(format!("warning: {} still waits: {e}", p.display()));
                }
            }
            let url = db.url().to_string();
            db.close().await;
            r.map(|s| (s, url))
        }
        Err(e) => Err(e),
    };
    match stored {
        Ok((Stored::Inserted | Stored::AlreadyStored, url)) => {
            notes.push(format!("results: run {} stored in {url}", record.run_id));
        }
        Err(e) => match outbox::keep(run_dir, &record) {
            Ok(p) => {
                notes.push(format!(
                    "warning: the results database was not reached: {e}\n  the record waits in {}; `shaftcal results sync` or the next run stores it",
                    p.display()
                ));
                files.push(p);
            }
            Err(keep_err) => notes.push(format!(
                "warning: the results database was not reached ({e}) and the record could not be kept ({keep_err}); `shaftcal results import {}` stores the run later",
                run_dir.display()
            )),
        },
    }
    AfterRun { notes, files }
}
