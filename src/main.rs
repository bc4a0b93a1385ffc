//! The `shaftcal` command: one exit point, `anyhow` at the edge.

use std::io::Read as _;
use std::process::ExitCode;

use anyhow::Context as _;
use clap::Parser as _;

use shaftcal::budget::{self, BudgetConfig};
use shaftcal::cli::{BudgetArgs, Cli, Command, McapCommand, ModelCommand, SimCommand};
use shaftcal::procedure::requirements::Outcome;

/// `print!` that returns the error instead of panicking, so that a reader who closes the pipe
/// (`shaftcal results runs | head`) ends the command quietly (see `main`).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($arg)*)
    }};
}

/// `println!` that returns the error instead of panicking.
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($arg)*)
    }};
}

mod results_cmd;

fn main() -> ExitCode {
    let cli = Cli::parse();
    shaftcal::record::log::init();
    match run(cli) {
        Ok(code) => code,
        // The reader of the output went away (`| head`): nothing to tell it, as with any
        // command-line tool whose output is cut short.
        Err(e) if closed_output(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// Whether `e` is a write to a pipe whose reader has closed it.
fn closed_output(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Model(ModelCommand::Eval { file }) => model_eval(file),
        Command::Model(ModelCommand::Budget(args)) => model_budget(args),
        Command::Run {
            config,
            out,
            operator,
            serial,
            quiet,
            live,
        } => runtime()?.block_on(calibration_run(config, out, operator, serial, quiet, live)),
        Command::Plan {
            config,
            json,
            optimise,
            simulated,
        } => {
            let out = shaftcal::plan::command(&config, json, optimise, simulated)?;
            out!("{}", out.text)?;
            Ok(ExitCode::from(u8::from(!out.limits_met)))
        }
        Command::Sim(SimCommand::Serve {
            config,
            tcp,
            can,
            control_socket,
            scenario,
            record,
            seed,
        }) => {
            let cfg = shaftcal::config::BenchConfig::from_file(&config)?;
            let scenario = scenario
                .map(|p| shaftcal::simbench::scenario::Scenario::load_for(&p, &cfg))
                .transpose()?;
            let opts = shaftcal::simbench::serve::ServeOptions {
                devices: shaftcal::simbench::devices::DeviceOptions {
                    tcp,
                    socketcan: match can {
                        shaftcal::cli::SimCan::Slcan => None,
                        shaftcal::cli::SimCan::SocketCan(i) => Some(i),
                    },
                },
                control_socket,
                scenario,
                record,
                seed,
            };
            runtime()?.block_on(shaftcal::simbench::serve::run(cfg, opts))?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Ports { json } => {
            let ports = shaftcal::ports::list();
            if json {
                outln!("{}", serde_json::to_string_pretty(&ports)?)?;
            } else {
                out!("{}", ports.text())?;
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Check { config } => runtime()?.block_on(shaftcal::tools::probe(&config)),
        Command::Analyze { run, out } => shaftcal::tools::analyze(&run, out.as_deref()),
        Command::Mcap(McapCommand::Info { file }) => {
            let info = shaftcal::record::info(&file)?;
            out!("{info}")?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Mcap(McapCommand::Doctor { file }) => {
            let report = shaftcal::record::doctor(&file)?;
            out!("{report}")?;
            Ok(if report.is_healthy() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            })
        }
        Command::Mcap(McapCommand::Recover { file, out }) => {
            let out = out.unwrap_or_else(|| file.with_extension("recovered.mcap"));
            let report = shaftcal::record::recover(&file, &out)?;
            out!("{report}")?;
            // As `mcap recover` does: 0 nothing lost, 3 something lost, 1 nothing recovered.
            Ok(if report.messages_recovered == 0 {
                ExitCode::from(1)
            } else if report.is_lossless() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(3)
            })
        }
        Command::Mcap(McapCommand::Export(args)) => mcap_export(&args),
        Command::Sweep(args) => runtime()?.block_on(shaftcal::tools::sweep(args)),
        Command::Results(args) => runtime()?.block_on(results_cmd::run(args)),
    }
}

fn mcap_export(args: &shaftcal::cli::ExportArgs) -> anyhow::Result<ExitCode> {
    use shaftcal::cli::CanLogFormat;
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

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

async fn calibration_run(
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
    use shaftcal::run::progress::say;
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
            return Ok(ExitCode::from(Outcome::Error.exit_code()));
        }
    };
    // The verdict is the exit code whether or not anyone still reads standard output (a closed
    // pipe or terminal must not turn a finished run into a panic).
    let _ = print_summary(&summary);
    Ok(ExitCode::from(summary.verdict.exit_code()))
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

fn model_eval(file: Option<std::path::PathBuf>) -> anyhow::Result<ExitCode> {
    let text = match file.as_deref() {
        None => read_stdin()?,
        Some(p) if p.as_os_str() == "-" => read_stdin()?,
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?
        }
    };
    match shaftcal::model_eval::eval_document(&text) {
        Ok(out) => {
            outln!("{}", serde_json::to_string_pretty(&out.document)?)?;
            if out.failed > 0 {
                eprintln!("{} case(s) failed: see their \"error\" fields", out.failed);
                Ok(ExitCode::from(1))
            } else {
                Ok(ExitCode::SUCCESS)
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            Ok(ExitCode::from(2))
        }
    }
}

fn read_stdin() -> anyhow::Result<String> {
    let mut s = String::new();
    std::io::stdin()
        .read_to_string(&mut s)
        .context("cannot read standard input")?;
    Ok(s)
}

fn model_budget(args: BudgetArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = match &args.config {
        Some(p) => BudgetConfig::from_file(p)?,
        None => BudgetConfig::default(),
    };
    apply_overrides(&mut cfg, &args);
    cfg.validate()?;
    let result = budget::compute(&cfg);
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
    });
    let mc = (cfg.monte_carlo.draws > 0).then(|| budget::monte_carlo::run(&cfg, threads));
    let written = budget::report::write_all(&args.out, &cfg, &result, mc.as_ref())?;
    if args.json {
        let doc = serde_json::json!({ "budget": result, "monte_carlo": mc, "files": written });
        outln!("{}", serde_json::to_string_pretty(&doc)?)?;
    } else {
        out!("{}", budget::report::summary_text(&result, mc.as_ref()))?;
        outln!()?;
        outln!("Wrote {} files to {}:", written.len(), args.out.display())?;
        for p in &written {
            outln!("  {}", p.display())?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn apply_overrides(cfg: &mut BudgetConfig, a: &BudgetArgs) {
    let p = &mut cfg.params;
    if let Some(v) = a.eps_beta_as {
        p.eps_beta_as = v;
    }
    if let Some(v) = a.eps_gamma_as {
        p.eps_gamma_as = v;
    }
    if let Some(v) = a.eps_theta_as {
        p.eps_theta_as = v;
    }
    if let Some(v) = a.mount_ins_as {
        p.mount_ins_as = v;
    }
    if let Some(v) = a.mount_star_as {
        p.mount_star_as = v;
    }
    if let Some(v) = a.calib {
        p.calib = v;
    }
    if let Some(v) = a.carrier_deg {
        cfg.carrier_deg = v;
    }
    if let Some(n) = a.points {
        cfg.grid.n = n;
    }
    if let Some([from, to]) = a.theta_range_deg {
        cfg.grid.from_deg = from;
        cfg.grid.to_deg = to;
    }
    if let Some(ks) = &a.turns_scale {
        cfg.schedules = ks
            .iter()
            .enumerate()
            .map(|(i, &k)| shaftcal::sim::model::sweep::Schedule {
                name: char::from(b'A' + (i % 26) as u8).to_string(),
                turns_scale: k,
                beta_sign: 1.0,
                gamma_sign: -1.0,
            })
            .collect();
        if !cfg
            .schedules
            .iter()
            .any(|s| s.name == cfg.reference_schedule)
        {
            cfg.reference_schedule = cfg
                .schedules
                .last()
                .map(|s| s.name.clone())
                .unwrap_or_default();
        }
    }
    if let Some(t) = &a.carrier_tilts_deg {
        cfg.carrier_tilts_deg = t.clone();
    }
    if let Some(r) = &a.reference_schedule {
        cfg.reference_schedule = r.clone();
    }
    let mc = &mut cfg.monte_carlo;
    if let Some(n) = a.monte_carlo {
        mc.draws = n;
    }
    if let Some(s) = a.seed {
        mc.seed = s;
    }
    let s = &mut mc.sigma;
    if let Some(v) = a.sigma_eps_beta_as {
        s.eps_beta_as = v;
    }
    if let Some(v) = a.sigma_eps_gamma_as {
        s.eps_gamma_as = v;
    }
    if let Some(v) = a.sigma_eps_theta_as {
        s.eps_theta_as = v;
    }
    if let Some(v) = a.sigma_mount_ins_as {
        s.mount_ins_as = v;
    }
    if let Some(v) = a.sigma_mount_star_as {
        s.mount_star_as = v;
    }
}
