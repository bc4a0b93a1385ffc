//! The command line: flags as typed (clap derive). Validation into run configurations happens
//! in the library, so that parsing stays testable with `try_parse_from`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

/// shaftcal: shaft (axis) calibration of a semi-platform INS/CNS unit on a test bench.
#[derive(Debug, Parser)]
#[command(name = "shaftcal", version, about, long_about = None)]
pub struct Cli {
    /// The subcommand.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
// Parsed once per process: the size difference between variants does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Command {
    /// The error model: batch evaluation and the transfer-error budget.
    #[command(subcommand)]
    Model(ModelCommand),
    /// Run the whole calibration on a bench (real or simulated) and report PASS/FAIL.
    /// Exit status: 0 PASS, 1 FAIL, 2 ERROR, 3 ABORTED, 4 INDETERMINATE.
    Run {
        /// The bench configuration (bench-configs/*.toml).
        config: PathBuf,
        /// Output folder for the run folder (overrides `output_dir`).
        #[arg(long, short)]
        out: Option<PathBuf>,
        /// Operator name (overrides the configuration's).
        #[arg(long)]
        operator: Option<String>,
        /// The serial number of the unit under test (overrides `[unit] serial`): one bench
        /// configuration for every unit.
        #[arg(long)]
        serial: Option<String>,
        /// No progress bars (for logs and CI).
        #[arg(long, short)]
        quiet: bool,
        /// Serve the run live to Foxglove (WebSocket) on ADDR [default: 127.0.0.1:8765]; put
        /// a bare `--live` after the configuration.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = shaftcal::record::live::DEFAULT_ADDR)]
        live: Option<std::net::SocketAddr>,
    },
    /// The plan of a run before anything moves: set-ups, sightings, bench time per step,
    /// the overlapped schedule, the predicted 1-sigma of every estimate.
    /// Exit status: 0 every configured 1-sigma limit is met, 1 not.
    Plan {
        /// The bench configuration.
        config: PathBuf,
        /// JSON on stdout, for scripts.
        #[arg(long)]
        json: bool,
        /// Also propose the quickest plan that meets every 1-sigma limit.
        #[arg(long)]
        optimise: bool,
        /// Time the simulated bench instead of real hardware (instant operator, the simulated
        /// instruments' motor times, motion at `sim.time_scale`).
        #[arg(long)]
        simulated: bool,
    },
    /// The simulated bench.
    #[command(subcommand)]
    Sim(SimCommand),
    /// List this machine's serial ports (USB vendor, product and serial; the stable
    /// /dev/serial/by-id name to configure) and CAN interfaces (state and bit rate).
    Ports {
        /// JSON on stdout, for scripts.
        #[arg(long)]
        json: bool,
    },
    /// Validate a configuration and connect read-only (identify every theodolite and drive;
    /// nothing is enabled or moved): verify a bench before a unit is mounted. Exit status: 0
    /// everything answered and is what the configuration names, 2 otherwise.
    #[command(alias = "probe")]
    Check {
        /// The bench configuration.
        config: PathBuf,
    },
    /// Re-run the estimation and the limit checks from a run's log alone and regenerate its report.
    Analyze {
        /// The run's MCAP log.
        run: PathBuf,
        /// Output folder for the regenerated report (default: beside the log, in `analysis/`).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// MCAP log tools.
    #[command(subcommand)]
    Mcap(McapCommand),
    /// An ad-hoc recorded sweep of one axis with a theodolite reading at each position.
    Sweep(SweepArgs),
    /// Factory results: the database of finished runs (lists, unit histories, trends, bench
    /// health, export, import, sync).
    Results(ResultsArgs),
}

/// `shaftcal results ...`: which database, and the question.
#[derive(Debug, Args)]
pub struct ResultsArgs {
    /// Database URL (postgres://user@host/db or sqlite:FILE). Default: SHAFTCAL_RESULTS_URL,
    /// else the configuration's [results] url, else results.sqlite in the runs folder.
    #[arg(long, global = true)]
    pub db: Option<String>,
    /// A bench configuration: its [results] table and output_dir.
    #[arg(long, short, global = true)]
    pub config: Option<PathBuf>,
    /// The runs folder (run folders and the default database). Default: the configuration's
    /// output_dir, else `runs`.
    #[arg(long, global = true)]
    pub runs: Option<PathBuf>,
    /// Print JSON instead of a table (list, unit, trend, bench).
    #[arg(long, global = true)]
    pub json: bool,
    /// The question.
    #[command(subcommand)]
    pub command: ResultsCommand,
}

/// The `shaftcal results` subcommands.
#[derive(Debug, Subcommand)]
pub enum ResultsCommand {
    /// Stored runs, oldest first.
    List {
        /// Only this unit serial.
        #[arg(long)]
        serial: Option<String>,
        /// Only this verdict: PASS, FAIL, ERROR, ABORTED.
        #[arg(long)]
        verdict: Option<String>,
        /// Only runs started on or after: YYYY-MM-DD (UTC) or an RFC 3339 time.
        #[arg(long)]
        since: Option<String>,
        /// Only this station.
        #[arg(long)]
        station: Option<String>,
    },
    /// A unit's history: every run, retests, the estimates over time.
    Unit {
        /// The unit serial.
        serial: String,
    },
    /// Control chart of a requirement id (e.g. pitch_shaft_tilt) or an estimate (e.g.
    /// eps_theta.kappa) over the production, with rules and Cpk.
    Trend {
        /// Requirement id or estimate name.
        param: String,
        /// Write the self-contained HTML chart here.
        #[arg(long)]
        html: Option<PathBuf>,
        /// Every run (default: each unit's latest PASS).
        #[arg(long)]
        all_runs: bool,
    },
    /// Bench health: each theodolite's own errors over time against its reference. Exit 1 if
    /// one has moved beyond the tolerance.
    Bench {
        /// Tolerance, arcsec (default: [results] instrument_tolerance_as, 5).
        #[arg(long)]
        tolerance_as: Option<f64>,
    },
    /// Every stored value as CSV (long form: one row per run and parameter).
    Export {
        /// CSV (the only format).
        #[arg(long, required = true)]
        csv: bool,
        /// Write to this file (default: standard output).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Store past run folders (a folder of run folders imports each).
    Import {
        /// Run folders, or folders of run folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
    },
    /// Store the records that runs could not store (results-pending.json in the run folders).
    Sync,
}

/// `shaftcal sim ...`
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Start the simulated bench of a configuration, print one JSON line naming every endpoint,
    /// and serve until SIGTERM or SIGINT (or until standard input closes, when it is the control
    /// channel). docs/simulator.md has the devices, the control commands and examples.
    Serve(SimServeArgs),
}

/// Flags of `shaftcal sim serve`.
#[derive(Debug, Args)]
pub struct SimServeArgs {
    /// The bench configuration (its `[sim]` table).
    pub config: PathBuf,
    /// Also serve each theodolite on TCP, HOST:PORT: port 0 picks free ports, any other is
    /// the first of consecutive ports in the order of the theodolites' names.
    #[arg(long, value_name = "HOST:PORT")]
    pub tcp: Option<std::net::SocketAddr>,
    /// Where the drives are: `slcan` (an emulated SLCAN adapter on a pseudo-terminal),
    /// `socketcan:IFACE` (e.g. socketcan:vcan0), or `none` (no simulated drives: other drives
    /// turn the shafts and report their angles with the control command `set_shafts`).
    #[arg(long, value_name = "slcan|socketcan:IFACE|none", default_value = "slcan", value_parser = parse_sim_can)]
    pub can: SimCan,
    /// Take control commands on this Unix socket instead of standard input (which is then
    /// not read at all).
    #[arg(long, value_name = "PATH")]
    pub control_socket: Option<PathBuf>,
    /// Play this scenario (TOML timeline of control commands in simulated time).
    #[arg(long, value_name = "FILE")]
    pub scenario: Option<PathBuf>,
    /// Record every control command and fault to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// The simulation's seed (over the scenario's and the configuration's).
    #[arg(long)]
    pub seed: Option<u64>,
}

/// Where `sim serve` puts the simulated drives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SimCan {
    /// Behind an emulated SLCAN adapter on a pseudo-terminal.
    Slcan,
    /// On a SocketCAN interface.
    SocketCan(String),
    /// No simulated drives.
    None,
}

fn parse_sim_can(s: &str) -> Result<SimCan, String> {
    match s.split_once(':') {
        None if s == "slcan" => Ok(SimCan::Slcan),
        None if s == "none" => Ok(SimCan::None),
        Some(("socketcan", iface)) if !iface.is_empty() => Ok(SimCan::SocketCan(iface.to_string())),
        _ => Err(format!(
            "{s:?}: write slcan, socketcan:IFACE (e.g. socketcan:vcan0) or none"
        )),
    }
}

/// `shaftcal mcap ...`
#[derive(Debug, Subcommand)]
pub enum McapCommand {
    /// Channels, message counts, time span and metadata.
    Info {
        /// The file.
        file: PathBuf,
    },
    /// Check the structure and every CRC.
    Doctor {
        /// The file.
        file: PathBuf,
    },
    /// Write a valid file with every complete message of a truncated or damaged one.
    Recover {
        /// The damaged file.
        file: PathBuf,
        /// Where to write the recovered file (default: FILE with `.recovered.mcap`).
        #[arg(long, short)]
        out: Option<PathBuf>,
    },
    /// Export for other tools: the CAN frames as a candump or Vector ASC log, or a channel as
    /// CSV.
    Export(ExportArgs),
}

/// Flags of `shaftcal mcap export`.
#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("format").required(true).args(["can", "csv"])))]
pub struct ExportArgs {
    /// The MCAP file.
    pub file: PathBuf,
    /// The CAN frames (`/can/frames`) as a `candump -l` log or a Vector ASCII log.
    #[arg(long, value_enum)]
    pub can: Option<CanLogFormat>,
    /// The JSON channel TOPIC flattened to CSV, one row per message.
    #[arg(long, value_name = "TOPIC")]
    pub csv: Option<String>,
    /// Where to write (default: standard output).
    #[arg(long, short)]
    pub out: Option<PathBuf>,
}

/// CAN log formats of `shaftcal mcap export --can`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CanLogFormat {
    /// can-utils `candump -l` (also python-can's `.log`).
    Candump,
    /// Vector ASCII (`.asc`).
    Asc,
}

/// Flags of `shaftcal sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The bench configuration.
    pub config: PathBuf,
    /// The axis: ins_azimuth, star_azimuth or star_pitch.
    #[arg(long)]
    pub axis: shaftcal::gimbal::ShaftId,
    /// First position, degrees.
    #[arg(long, allow_hyphen_values = true)]
    pub from: f64,
    /// Last position, degrees.
    #[arg(long, allow_hyphen_values = true)]
    pub to: f64,
    /// Step, degrees.
    #[arg(long)]
    pub step: f64,
    /// Station whose theodolite reads at each position (e.g. S6).
    #[arg(long, default_value = "S5")]
    pub station: String,
    /// Output folder.
    #[arg(long, short)]
    pub out: Option<PathBuf>,
}

/// `shaftcal model ...`
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Evaluate a JSON batch of model cases (docs/method/model-eval.md); FILE or standard input.
    Eval {
        /// The JSON document; `-` or absent reads standard input.
        file: Option<PathBuf>,
    },
    /// The paper's section-5 budget with the corrected model, and an optional Monte Carlo.
    Budget(BudgetArgs),
}

/// Flags of `shaftcal model budget`. Each overrides the TOML file, which overrides the defaults
/// (the paper's section-5 parameters).
#[derive(Debug, Args, Default)]
pub struct BudgetArgs {
    /// TOML file with the budget parameters (see bench-configs/budget-paper.toml).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// Output folder for CSV, JSON, SVG plots and summary.txt.
    #[arg(long, short, default_value = "out/budget")]
    pub out: PathBuf,
    /// INS azimuth shaft tilt t1,t2 [arcsec].
    #[arg(long, value_name = "T1,T2", value_parser = parse_vec::<2>, allow_hyphen_values = true)]
    pub eps_beta_as: Option<[f64; 2]>,
    /// Star azimuth shaft tilt t1,t2 [arcsec].
    #[arg(long, value_name = "T1,T2", value_parser = parse_vec::<2>, allow_hyphen_values = true)]
    pub eps_gamma_as: Option<[f64; 2]>,
    /// Pitch shaft tilt kappa,i [arcsec].
    #[arg(long, value_name = "KAPPA,I", value_parser = parse_vec::<2>, allow_hyphen_values = true)]
    pub eps_theta_as: Option<[f64; 2]>,
    /// INS mount residual x,y,z [arcsec].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec::<3>, allow_hyphen_values = true)]
    pub mount_ins_as: Option<[f64; 3]>,
    /// Star mount residual x,y,z [arcsec].
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec::<3>, allow_hyphen_values = true)]
    pub mount_star_as: Option<[f64; 3]>,
    /// Known calibration offsets rho_x [arcsec], rho_y [arcsec], dH_z [deg].
    #[arg(long, value_name = "RHOX,RHOY,DHZ", value_parser = parse_vec::<3>, allow_hyphen_values = true)]
    pub calib: Option<[f64; 3]>,
    /// Static carrier attitude roll,pitch,heading [deg].
    #[arg(long, value_name = "R,P,H", value_parser = parse_vec::<3>, allow_hyphen_values = true)]
    pub carrier_deg: Option<[f64; 3]>,
    /// Points of the pitch sweep.
    #[arg(long)]
    pub points: Option<usize>,
    /// Pitch sweep range FROM,TO [deg].
    #[arg(long, value_name = "FROM,TO", value_parser = parse_vec::<2>, allow_hyphen_values = true)]
    pub theta_range_deg: Option<[f64; 2]>,
    /// Azimuth schedules as turns scales k (s = k (theta - theta0)), e.g. `1,2.25`; named A, B, ...
    #[arg(long, value_name = "K,...", value_delimiter = ',')]
    pub turns_scale: Option<Vec<f64>>,
    /// Carrier roll = pitch values for Fig. 7 [deg], e.g. `0,10,20,30`.
    #[arg(long, value_name = "DEG,...", value_delimiter = ',')]
    pub carrier_tilts_deg: Option<Vec<f64>>,
    /// The schedule (by name) for Fig. 7 and the Monte Carlo.
    #[arg(long)]
    pub reference_schedule: Option<String>,
    /// Run a Monte Carlo of N draws.
    #[arg(long, value_name = "N")]
    pub monte_carlo: Option<usize>,
    /// Monte Carlo seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Monte Carlo 1-sigma of the INS azimuth tilt t1,t2 [arcsec].
    #[arg(long, value_name = "S1,S2", value_parser = parse_vec::<2>)]
    pub sigma_eps_beta_as: Option<[f64; 2]>,
    /// Monte Carlo 1-sigma of the star azimuth tilt t1,t2 [arcsec].
    #[arg(long, value_name = "S1,S2", value_parser = parse_vec::<2>)]
    pub sigma_eps_gamma_as: Option<[f64; 2]>,
    /// Monte Carlo 1-sigma of the pitch tilt kappa,i [arcsec].
    #[arg(long, value_name = "S1,S2", value_parser = parse_vec::<2>)]
    pub sigma_eps_theta_as: Option<[f64; 2]>,
    /// Monte Carlo 1-sigma of the INS mount residual [arcsec].
    #[arg(long, value_name = "SX,SY,SZ", value_parser = parse_vec::<3>)]
    pub sigma_mount_ins_as: Option<[f64; 3]>,
    /// Monte Carlo 1-sigma of the star mount residual [arcsec].
    #[arg(long, value_name = "SX,SY,SZ", value_parser = parse_vec::<3>)]
    pub sigma_mount_star_as: Option<[f64; 3]>,
    /// Threads for the Monte Carlo (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print the result as JSON on standard output instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Parse `a,b[,c]` into a fixed-size array of finite numbers.
fn parse_vec<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "expected {N} comma-separated numbers, got {} in `{s}`",
            parts.len()
        ));
    }
    let mut out = [0.0; N];
    for (k, p) in parts.iter().enumerate() {
        let v: f64 = p
            .parse()
            .map_err(|_| format!("`{p}` is not a number (in `{s}`)"))?;
        if !v.is_finite() {
            return Err(format!("`{p}` is not a finite number"));
        }
        out[k] = v;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_flags_parse() {
        let cli = Cli::try_parse_from([
            "shaftcal",
            "model",
            "budget",
            "--eps-theta-as",
            "-3,7",
            "--turns-scale",
            "1,2.25",
            "--monte-carlo",
            "1000",
        ])
        .unwrap();
        let Command::Model(ModelCommand::Budget(b)) = cli.command else {
            panic!("not budget")
        };
        assert_eq!(b.eps_theta_as, Some([-3.0, 7.0]));
        assert_eq!(b.turns_scale, Some(vec![1.0, 2.25]));
        assert_eq!(b.monte_carlo, Some(1000));
    }

    #[test]
    fn bad_vector_is_a_clear_error() {
        let err = Cli::try_parse_from(["shaftcal", "model", "budget", "--eps-beta-as", "1,x"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("`x` is not a number"), "{err}");
        let err = Cli::try_parse_from(["shaftcal", "model", "budget", "--calib", "1,2"])
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected 3"), "{err}");
    }
}
