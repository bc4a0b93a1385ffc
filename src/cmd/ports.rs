//! `shaftcal ports`: the serial ports and CAN interfaces of this machine.

use std::process::ExitCode;

/// List them, as text or `--json`.
pub fn run(json: bool) -> anyhow::Result<ExitCode> {
    let ports = shaftcal::ports::list();
    if json {
        outln!("{}", serde_json::to_string_pretty(&ports)?)?;
    } else {
        out!("{}", ports.text())?;
    }
    Ok(ExitCode::SUCCESS)
}
