//! `shaftcal results import DIR...`: past run folders into the database, from their
//! `report.json` and log. A folder of run folders (such as `runs/`) imports each of them. A run
//! already stored is counted, not changed; a waiting record of an imported run is removed.

use std::path::PathBuf;

use super::outbox::PENDING_FILE;
use super::record::{RunRecord, run_folders};
use super::store::Tally;
use super::{ResultsDb, ResultsError};

/// Import every run folder in or under `dirs`.
pub async fn import(db: &ResultsDb, dirs: &[PathBuf]) -> Tally {
    let mut tally = Tally::default();
    for dir in dirs {
        let folders = match run_folders(dir) {
            Ok(f) if f.is_empty() => {
                tally
                    .failed
                    .push((dir.clone(), ResultsError::NoRun { path: dir.clone() }));
                continue;
            }
            Ok(f) => f,
            Err(e) => {
                tally.failed.push((dir.clone(), e));
                continue;
            }
        };
        for folder in folders {
            let record = match RunRecord::from_run_folder(&folder) {
                Ok(r) => r,
                Err(e) => {
                    tally.failed.push((folder, e));
                    continue;
                }
            };
            let r = db.store(&record).await;
            if r.is_ok() {
                // Best effort: a leftover waiting record of a stored run is harmless to sync.
                let _ = std::fs::remove_file(folder.join(PENDING_FILE));
            }
            tally.add(folder, &record.run_id, r);
        }
    }
    tally
}
