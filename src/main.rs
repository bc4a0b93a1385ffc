//! The `shaftcal` command: the flags parsed, one command run, its outcome the exit status;
//! `anyhow` at this edge only. The commands are in `cmd/`, one file each.

use std::process::ExitCode;

use clap::Parser as _;

/// `print!` that returns the error instead of panicking, so that a reader who closes the pipe
/// (`shaftcal results list | head`) ends the command quietly (see `main`).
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

mod cmd;

use cmd::args::{Cli, Command, ModelCommand, SimCommand};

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
            cmd::status::error()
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
        Command::Model(ModelCommand::Eval { file }) => cmd::model::eval(file),
        Command::Model(ModelCommand::Budget(args)) => cmd::model::budget(args),
        Command::Run {
            config,
            out,
            operator,
            serial,
            quiet,
            live,
        } => cmd::runtime()?.block_on(cmd::run::run(config, out, operator, serial, quiet, live)),
        Command::Plan {
            config,
            json,
            optimise,
            simulated,
        } => cmd::plan::run(&config, json, optimise, simulated),
        Command::Sim(SimCommand::Serve(args)) => cmd::sim::serve(args),
        Command::Ports { json } => cmd::ports::run(json),
        Command::Check { config } => cmd::runtime()?.block_on(cmd::check::run(&config)),
        Command::Analyze { run, out } => cmd::analyze::run(&run, out.as_deref()),
        Command::Mcap(command) => cmd::mcap::run(command),
        Command::Sweep(args) => cmd::runtime()?.block_on(cmd::sweep::run(args)),
        Command::Results(args) => cmd::runtime()?.block_on(cmd::results::run(args)),
    }
}
