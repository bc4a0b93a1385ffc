//! `shaftcal sim serve CONFIG`: the simulated bench's devices on real OS transports, for other
//! programs to connect to.

use std::process::ExitCode;

use shaftcal::simbench::devices::DriveTransport;

use super::args::{SimCan, SimServeArgs};

/// Serve until interrupted.
pub fn serve(args: SimServeArgs) -> anyhow::Result<ExitCode> {
    let SimServeArgs {
        config,
        tcp,
        can,
        control_socket,
        scenario,
        record,
        seed,
    } = args;
    let cfg = shaftcal::config::BenchConfig::from_file(&config)?;
    let scenario = scenario
        .map(|p| shaftcal::simbench::scenario::Scenario::load_for(&p, &cfg))
        .transpose()?;
    let opts = shaftcal::simbench::serve::ServeOptions {
        devices: shaftcal::simbench::devices::DeviceOptions {
            tcp,
            drives: match can {
                SimCan::Slcan => DriveTransport::Slcan,
                SimCan::SocketCan(i) => DriveTransport::SocketCan(i),
                SimCan::None => DriveTransport::External,
            },
        },
        control_socket,
        scenario,
        record,
        seed,
    };
    super::runtime()?.block_on(shaftcal::simbench::serve::run(cfg, opts))?;
    Ok(ExitCode::SUCCESS)
}
