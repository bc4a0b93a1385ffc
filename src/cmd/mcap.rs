//! `shaftcal mcap info|doctor|recover|export`: the run log as a file.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context as _;

use super::args::{CanLogFormat, ExportArgs, McapCommand};
use super::status;

/// Run one `shaftcal mcap` subcommand.
pub fn run(command: McapCommand) -> anyhow::Result<ExitCode> {
    match command {
        McapCommand::Info { file } => {
            let info = shaftcal::record::info(&file)?;
            out!("{info}")?;
            Ok(ExitCode::SUCCESS)
        }
        McapCommand::Doctor { file } => {
            let report = shaftcal::record::doctor(&file)?;
            out!("{report}")?;
            Ok(if report.is_healthy() {
                ExitCode::SUCCESS
            } else {
                status::not_met()
            })
        }
        McapCommand::Recover { file, out } => {
            let out: PathBuf = out.unwrap_or_else(|| file.with_extension("recovered.mcap"));
            let report = shaftcal::record::recover(&file, &out)?;
            out!("{report}")?;
            Ok(status::recovered(&report))
        }
        McapCommand::Export(args) => export(&args),
    }
}

/// Export a log's CAN traffic (candump, ASC) or one topic (CSV), to a file or standard output.
fn export(args: &ExportArgs) -> anyhow::Result<ExitCode> {
    use shaftcal::record::export;
    let mut out: Box<dyn std::io::Write> = match &args.out {
        Some(p) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => Box::new(std::io::stdout().lock()),
    };
    let n = match (args.can, &args.csv) {
        (Some(CanLogFormat::Candump), _) => export::candump(&args.file, &mut out)?,
        (Some(CanLogFormat::Asc), _) => export::asc(&args.file, &mut out)?,
        (None, Some(topic)) => export::csv(&args.file, topic, &mut out)?,
        (None, None) => anyhow::bail!("give --can candump|asc or --csv TOPIC"),
    };
    out.flush()?;
    if args.out.is_some() {
        eprintln!("{n} records exported");
    }
    Ok(ExitCode::SUCCESS)
}
