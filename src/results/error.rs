//! The errors of the results layer: what failed, where, and what to do.

use std::path::PathBuf;

/// Something the results database or a run folder could not do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ResultsError {
    /// The URL names no supported database.
    #[error(
        "`{url}` is not a results database URL: use postgres://user@host/database or sqlite:path/results.sqlite"
    )]
    BadUrl {
        /// The URL (password redacted).
        url: String,
    },
    /// The database could not be reached or opened.
    #[error(
        "cannot open the results database {url}: {source} (is the server running and reachable? check [results] url or SHAFTCAL_RESULTS_URL)"
    )]
    Open {
        /// The URL (password redacted).
        url: String,
        /// Why.
        source: sqlx::Error,
    },
    /// The schema could not be brought up to date.
    #[error(
        "cannot migrate the results database {url}: {source} (was it written by a newer shaftcal?)"
    )]
    Migrate {
        /// The URL (password redacted).
        url: String,
        /// Why.
        source: sqlx::migrate::MigrateError,
    },
    /// A statement failed.
    #[error("results database {url}: {source}")]
    Query {
        /// The URL (password redacted).
        url: String,
        /// Why.
        source: sqlx::Error,
    },
    /// A different record is already stored under the same run id.
    #[error(
        "run {run_id} is already stored with different content (stored record SHA-256 {stored}, this one {offered}): nothing was changed; a run id names one run, investigate which folder is the original"
    )]
    Conflict {
        /// The run id.
        run_id: String,
        /// SHA-256 of the stored record.
        stored: String,
        /// SHA-256 of the record offered.
        offered: String,
    },
    /// A file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A `report.json` or pending record that is not what shaftcal writes.
    #[error("{path} is not a shaftcal run record: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        source: serde_json::Error,
    },
    /// A time stamp that is not RFC 3339.
    #[error("`{text}` is not a date: use YYYY-MM-DD or an RFC 3339 time (2026-12-01T08:00:00Z)")]
    BadTime {
        /// The text.
        text: String,
    },
    /// A folder without a run in it.
    #[error("{path} holds no run folder (no report.json in it or in its sub-folders)")]
    NoRun {
        /// The folder.
        path: PathBuf,
    },
    /// A trend of a parameter nothing measured.
    #[error(
        "no stored run has the parameter `{param}`: name a requirement id (e.g. pitch_shaft_tilt) or an estimate (e.g. eps_theta.kappa); `shaftcal results unit SERIAL` lists them"
    )]
    UnknownParameter {
        /// The parameter asked for.
        param: String,
    },
    /// The CSV writer failed.
    #[error("cannot write the CSV: {0}")]
    Csv(#[from] csv::Error),
}
