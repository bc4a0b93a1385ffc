//! The binary's commands, one file each (not part of the library): each turns its flags
//! ([`args`]) into calls of the library, prints what it found and says its exit status through
//! [`status`], the one place that maps outcomes to statuses.

pub mod analyze;
pub mod args;
pub mod check;
pub mod mcap;
pub mod model;
pub mod plan;
pub mod ports;
pub mod results;
pub mod run;
pub mod sim;
pub mod status;
pub mod sweep;

use anyhow::Context as _;

/// The async runtime of the commands that talk to devices or a database.
pub fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}
