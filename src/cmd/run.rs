//! `shaftcal run CONFIG`: the calibration run, its summary on standard output, its verdict as
//! the exit status.

use std::process::ExitCode;

use shaftcal::procedure::requirements::Verdict;
use shaftcal::run::progress::say;

use super::status;

/// The whole run: see [`shaftcal::run::run`].
pub async fn run(
    config: std::path::PathBuf,
    out: Option<std::path::PathBuf>,
    operator: Option<String>,
    serial: Option<String>,
    quiet: bool,
    live: Option<std::net::SocketAddr>,
) -> anyhow::Result<ExitCode> {
    use std::io::IsTerminal as _;
    let tty = std::io::stderr().is_terminal();
    let opts = shaftcal::run::RunOptions {
        out,
        operator,
        serial,
        progress: !quiet && tty,
        step_lines: !quiet && !tty,
        live,
    };
    if let Some(addr) = live {
        say(format_args!(
            "live view: ws://{addr} (Foxglove: Open connection, Foxglove WebSocket)"
        ));
    }
    say(format_args!(
        "shaftcal {}: calibration run of {}",
        env!("CARGO_PKG_VERSION"),
        config.display()
    ));
    let summary = match shaftcal::run::run(&config, opts).await {
        Ok(s) => s,
        Err(e) => {
            say(format_args!("error: {e}"));
            say("VERDICT: ERROR (nothing was measured)");
            return Ok(status::verdict(Verdict::Error));
        }
    };
    // The verdict is the exit code whether or not anyone still reads standard output (a closed
    // pipe or terminal must not turn a finished run into a panic).
    let _ = print_summary(&summary);
    Ok(status::verdict(summary.verdict))
}

fn print_summary(summary: &shaftcal::run::RunSummary) -> std::io::Result<()> {
    use std::io::Write as _;
    let mut o = std::io::stdout().lock();
    writeln!(o)?;
    for r in &summary.evaluation.requirements {
        writeln!(o, "  {:<8} {:<34} {}", r.outcome.as_str(), r.id, r.detail)?;
    }
    if let Some(why) = &summary.stop_reason {
        writeln!(o, "\n  stopped: {why}")?;
    }
    let wall = summary.wall.as_secs_f64();
    let motion = summary.motion.as_secs_f64();
    let measuring = summary.measuring.as_secs_f64();
    let rest = wall - motion - measuring;
    writeln!(
        o,
        "\n  wall time {wall:.1} s: moves (commanded to settled) {motion:.1} s, theodolite measurements {measuring:.1} s, everything else {rest:.1} s ({:.0}%)",
        100.0 * rest / wall.max(1e-9)
    )?;
    writeln!(o, "  run folder: {}", summary.dir.display())?;
    for f in &summary.files {
        writeln!(o, "    {}", f.display())?;
    }
    writeln!(o, "\nVERDICT: {}", summary.verdict.as_str())?;
    o.flush()
}
