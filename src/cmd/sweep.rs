//! `shaftcal sweep`: an ad-hoc recorded sweep of one axis (see [`shaftcal::run::ad_hoc_sweep`]).

use std::io::Write as _;
use std::process::ExitCode;

use super::args::SweepArgs;
use super::status;

/// `shaftcal sweep`: see [`shaftcal::run::ad_hoc_sweep`].
pub async fn run(args: SweepArgs) -> anyhow::Result<ExitCode> {
    let request = shaftcal::run::SweepRequest {
        config: args.config,
        axis: args.axis,
        from: args.from,
        to: args.to,
        step: args.step,
        station: args.station,
        out: args.out,
    };
    let report = shaftcal::run::ad_hoc_sweep(&request).await?;
    // The outcome is the exit code even if nobody reads standard output any more.
    let _ = write!(std::io::stdout().lock(), "{}", report.text);
    Ok(status::verdict(report.outcome))
}
