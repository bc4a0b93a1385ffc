//! Factory results: every finished run in a database, and the questions a QA manager asks of it.
//!
//! One code path for both back ends (`sqlx`'s `Any` driver): SQLite embedded by default
//! (`results.sqlite` in the output folder, nothing to set up), PostgreSQL for a factory whose
//! benches all write to one server. The schema is versioned by the migrations in `migrations/`,
//! which run whenever a database is opened.
//!
//! | module | concern |
//! |---|---|
//! | [`db`] | the database URL (config, `SHAFTCAL_RESULTS_URL`, default), opening, migrations |
//! | [`record`] | the stored record of a run, read from its run folder (`report.json`, log) |
//! | [`instruments`] | a theodolite's own errors (collimation, index, tilt axis) from two-face readings |
//! | [`store`] | storing a record: one transaction, idempotent by run id |
//! | [`query`] | lists, unit histories, parameter series, export rows |
//! | [`spc`] | individuals control chart, Western Electric / Nelson rules, Cpk |
//! | [`chart`] | the self-contained HTML control chart |
//! | [`bench`] | bench health: each instrument's errors over time against its reference |
//! | [`outbox`] | records that could not be stored wait in their run folder; sync |
//! | [`import`] | past run folders into the database |
//! | [`export`] | CSV |
//! | [`render`] | plain-text tables for the terminal |
//! | [`hook`] | what a run does with the database at its start and end |

pub mod bench;
pub mod chart;
pub mod db;
mod error;
pub mod export;
pub mod hook;
pub mod import;
pub mod instruments;
pub mod outbox;
pub mod query;
pub mod record;
pub mod render;
pub mod spc;
pub mod store;

pub use db::{ResultsDb, ResultsUrl};
pub use error::ResultsError;
pub use record::RunRecord;
pub use store::Stored;
