//! The plan of a calibration run as a first-class object, before anything moves
//! (`shaftcal plan`): the set-ups and sightings of every step in the order the acquisition takes
//! them, the bench time each step and the whole run will take on real hardware, the 1-sigma each
//! estimate will reach, the overlapped schedule the bench would allow, and a search for the
//! quickest plan that still meets every configured 1-sigma limit.
//!
//! - [`actions`]: the run's actions, mirroring `procedure::acquire`.
//! - [`timing`], [`wire`]: the bench time of each action.
//! - [`sigma`]: the predicted uncertainty of the estimates.
//! - [`schedule`]: which actions may overlap, and the makespan and its lower bound.
//! - [`execute`]: the run taking the plan's actions overlapped, as the schedule says.
//! - [`optimise`]: the search over the plan's knobs.
//! - [`report`]: the summary `shaftcal plan` prints (text or JSON).
//! - [`achieved`]: the predictions next to what a run achieved, for the run report.

pub mod achieved;
pub mod actions;
pub mod execute;
pub mod optimise;
pub mod report;
pub mod schedule;
pub mod sigma;
pub mod timing;
pub mod wire;

use crate::config::BenchConfig;
pub use actions::{Action, Planned};
pub use report::PlanReport;
pub use schedule::Schedule;
pub use sigma::EstimateSigma;

/// A plan: the actions of a run with their predicted durations.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The actions in run order.
    pub actions: Vec<Planned>,
    /// The duration of each action on real hardware, s.
    pub durations_s: Vec<f64>,
    /// The alignment attempts counted on.
    pub alignment_attempts: u32,
}

impl Plan {
    /// The plan of `cfg` with the alignment attempts a run usually needs.
    pub fn new(cfg: &BenchConfig) -> Self {
        Self::with_attempts(cfg, actions::expected_alignment_attempts(cfg))
    }

    /// The plan of `cfg` with `attempts` alignment attempts.
    pub fn with_attempts(cfg: &BenchConfig, attempts: u32) -> Self {
        let actions = actions::actions(cfg, attempts);
        let durations_s = actions.iter().map(|p| timing::duration_s(cfg, p)).collect();
        Plan {
            actions,
            durations_s,
            alignment_attempts: attempts,
        }
    }

    /// The sequential bench time, s.
    pub fn sequential_s(&self) -> f64 {
        self.durations_s.iter().sum()
    }

    /// The overlapped schedule under the configured bench rule.
    pub fn schedule(&self, cfg: &BenchConfig) -> Schedule {
        schedule::schedule(&self.actions, &self.durations_s, &schedule::Rules::of(cfg))
    }

    /// The predicted 1-sigma of every estimate.
    pub fn sigma(&self, cfg: &BenchConfig) -> Result<Vec<EstimateSigma>, sigma::SigmaError> {
        sigma::predict(cfg, &self.actions)
    }
}

/// Why `shaftcal plan` could not plan.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The configuration is not usable.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The plan's sweeps do not determine their parameters.
    #[error(transparent)]
    Sigma(#[from] sigma::SigmaError),
    /// `--simulated` on a configuration without a simulated bench.
    #[error("--simulated needs a [sim] table in the configuration")]
    NoSim,
    /// The JSON could not be written.
    #[error("cannot write the plan as JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// What `shaftcal plan` prints, and whether every configured 1-sigma limit is met (by the
/// proposed plan, with `optimise`).
#[derive(Debug, Clone, PartialEq)]
pub struct CommandOutput {
    /// Text or JSON.
    pub text: String,
    /// Every limit met.
    pub limits_met: bool,
}

/// `shaftcal plan CONFIG [--json] [--optimise] [--simulated]`.
pub fn command(
    config: &std::path::Path,
    json: bool,
    optimise: bool,
    simulated: bool,
) -> Result<CommandOutput, PlanError> {
    let mut cfg = BenchConfig::from_file(config)?;
    if simulated {
        cfg = timing::as_simulated(&cfg).ok_or(PlanError::NoSim)?;
    }
    let report = PlanReport::new(&cfg)?;
    let proposed = if optimise {
        optimise::optimise(&cfg)
    } else {
        None
    };
    let limits_met = proposed
        .as_ref()
        .map_or(report.sigma.iter().all(|e| e.meets_limit()), |o| {
            o.after.meets_limits
        });
    let text = if json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            plan: &'a PlanReport,
            #[serde(skip_serializing_if = "Option::is_none")]
            optimised: Option<&'a optimise::Optimised>,
        }
        let mut s = serde_json::to_string_pretty(&Out {
            plan: &report,
            optimised: proposed.as_ref(),
        })?;
        s.push('\n');
        s
    } else {
        let mut s = report.text();
        if let Some(o) = &proposed {
            s.push('\n');
            s.push_str(&o.text());
        }
        s
    };
    Ok(CommandOutput { text, limits_met })
}
