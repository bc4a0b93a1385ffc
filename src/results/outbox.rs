//! Records that could not be stored wait in their run folder (`results-pending.json`) until
//! `shaftcal results sync`, or the next run, stores them. Written atomically (a temporary file
//! renamed), removed only after the database has committed the run.

use std::path::{Path, PathBuf};

use super::record::RunRecord;
use super::store::Tally;
use super::{ResultsDb, ResultsError};

/// The waiting record's file name in a run folder.
pub const PENDING_FILE: &str = "results-pending.json";

/// Keep `record` in the run folder `dir`; returns the file.
pub fn keep(dir: &Path, record: &RunRecord) -> Result<PathBuf, ResultsError> {
    let path = dir.join(PENDING_FILE);
    let tmp = dir.join(format!("{PENDING_FILE}.tmp"));
    let text = serde_json::to_vec_pretty(record).map_err(|source| ResultsError::Parse {
        path: path.clone(),
        source,
    })?;
    std::fs::write(&tmp, text).map_err(|source| ResultsError::Write {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, &path).map_err(|source| ResultsError::Write {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Read a waiting record.
pub fn read(path: &Path) -> Result<RunRecord, ResultsError> {
    let bytes = std::fs::read(path).map_err(|source| ResultsError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|source| ResultsError::Parse {
        path: path.to_path_buf(),
        source,
    })
}

/// The waiting records under `root`: in `root` itself and in its sub-folders, sorted.
pub fn waiting(root: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if root.join(PENDING_FILE).is_file() {
        out.push(root.join(PENDING_FILE));
    }
    if let Ok(rd) = std::fs::read_dir(root) {
        out.extend(
            rd.filter_map(Result::ok)
                .map(|e| e.path().join(PENDING_FILE))
                .filter(|p| p.is_file()),
        );
    }
    out.sort();
    out
}

/// Store every waiting record under `root`; each one stored (or found already stored) is removed.
pub async fn sync(db: &ResultsDb, root: &Path) -> Tally {
    let mut tally = Tally::default();
    for path in waiting(root) {
        let record = match read(&path) {
            Ok(r) => r,
            Err(e) => {
                tally.failed.push((path, e));
                continue;
            }
        };
        let r = db.store(&record).await;
        if r.is_ok()
            && let Err(source) = std::fs::remove_file(&path)
        {
            tally.failed.push((
                path.clone(),
                ResultsError::Write {
                    path: path.clone(),
                    source,
                },
            ));
        }
        tally.add(path, &record.run_id, r);
    }
    tally
}
