//! `shaftcal plan CONFIG`: the plan's set-ups, sightings, bench time and predicted σ, before
//! anything moves.

use std::path::Path;
use std::process::ExitCode;

use super::status;

/// Print the plan (text or `--json`): 0 when it can meet every configured σ limit, 1 otherwise.
pub fn run(config: &Path, json: bool, optimise: bool, simulated: bool) -> anyhow::Result<ExitCode> {
    let out = shaftcal::plan::command(config, json, optimise, simulated)?;
    out!("{}", out.text)?;
    Ok(if out.limits_met {
        ExitCode::SUCCESS
    } else {
        status::not_met()
    })
}
