//! `shaftcal plan --optimise`: the plan with the least predicted bench time (the overlapped
//! schedule) that still meets every configured 1-sigma limit. A coordinate search, bounded and
//! deterministic: from the configured plan, each knob in turn takes the value that shortens the
//! run most while every limit is still met, until a whole round changes nothing (at most
//! [`MAX_ROUNDS`] rounds). The knobs: face pairs per sighting (2…4: a single set leaves the
//! offsets without a measured scatter), the azimuth step (15°…30°, error-model §8.1: coarser
//! steps alias), the pitch step (at least 8 intervals over the sweep), and which instrument
//! stands at each station (S1 and S2 must differ). The procedure's steps stay as they are.

use serde::Serialize;

use super::Plan;
use super::sigma::{self, EstimateSigma};
use crate::config::BenchConfig;
use crate::procedure::bench::StationId;

/// Rounds of the coordinate search.
pub const MAX_ROUNDS: usize = 6;

/// A plan's figures of merit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Merit {
    /// Sequential bench time, s.
    pub sequential_s: f64,
    /// Overlapped bench time, s.
    pub overlapped_s: f64,
    /// Every limit met.
    pub meets_limits: bool,
    /// The predicted 1-sigma.
    pub sigma: Vec<EstimateSigma>,
}

/// One change the search made.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Change {
    /// The configuration key.
    pub key: String,
    /// Its value before.
    pub from: String,
    /// Its value after.
    pub to: String,
}

/// The result of the search.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Optimised {
    /// The configured plan.
    pub before: Merit,
    /// The proposed plan.
    pub after: Merit,
    /// What changed.
    pub changes: Vec<Change>,
    /// Plans evaluated.
    pub evaluated: usize,
    /// The proposed configuration.
    #[serde(skip)]
    pub config: BenchConfig,
}

/// The figures of `cfg`'s plan; `None` if its uncertainty cannot be predicted (a singular sweep).
pub fn merit(cfg: &BenchConfig) -> Option<Merit> {
    let plan = Plan::new(cfg);
    let sigma = plan.sigma(cfg).ok()?;
    let schedule = plan.schedule(cfg);
    Some(Merit {
        sequential_s: schedule.sequential_s,
        overlapped_s: schedule.makespan_s,
        meets_limits: sigma.iter().all(EstimateSigma::meets_limit),
        sigma,
    })
}

type Knob = (String, Vec<(String, Box<dyn Fn(&mut BenchConfig)>)>);

fn knobs(cfg: &BenchConfig) -> Vec<Knob> {
    let mut k: Vec<Knob> = Vec::new();
    k.push((
        "plan.sets".into(),
        (2..=4u32)
            .map(|n| {
                let f: Box<dyn Fn(&mut BenchConfig)> = Box::new(move |c| c.plan.sets = n);
                (n.to_string(), f)
            })
            .collect(),
    ));
    k.push((
        "plan.azimuth_step_deg".into(),
        [15.0, 18.0, 20.0, 22.5, 24.0, 30.0]
            .into_iter()
            .map(|d: f64| {
                let f: Box<dyn Fn(&mut BenchConfig)> =
                    Box::new(move |c| c.plan.azimuth_step_deg = d);
                (d.to_string(), f)
            })
            .collect(),
    ));
    let span = cfg.plan.pitch_to_deg - cfg.plan.pitch_from_deg;
    k.push((
        "plan.pitch_step_deg".into(),
        [2.5, 4.0, 5.0, 8.0, 10.0, 16.0, 20.0]
            .into_iter()
            .filter(|d: &f64| {
                let n = span / d;
                (n - n.round()).abs() < 1e-9 && n >= 8.0
            })
            .map(|d| {
                let f: Box<dyn Fn(&mut BenchConfig)> = Box::new(move |c| c.plan.pitch_step_deg = d);
                (d.to_string(), f)
            })
            .collect(),
    ));
    for s in StationId::ALL {
        k.push((
            format!("stations.{}", s.key()),
            cfg.theodolites
                .keys()
                .map(|name| {
                    let n = name.clone();
                    let f: Box<dyn Fn(&mut BenchConfig)> = Box::new(move |c| {
                        c.stations.insert(s.key().to_string(), n.clone());
                    });
                    (format!("\"{name}\""), f)
                })
                .collect(),
        ));
    }
    k
}

fn current(cfg: &BenchConfig, key: &str) -> String {
    match key {
        "plan.sets" => cfg.plan.sets.to_string(),
        "plan.azimuth_step_deg" => cfg.plan.azimuth_step_deg.to_string(),
        "plan.pitch_step_deg" => cfg.plan.pitch_step_deg.to_string(),
        k => k
            .strip_prefix("stations.")
            .and_then(|s| cfg.stations.get(s))
            .map_or(String::new(), |n| format!("\"{n}\"")),
    }
}

/// Search for the quickest plan that meets every limit. If the configured plan does not meet
/// them, the search first looks for one that does (the quickest of those).
pub fn optimise(cfg: &BenchConfig) -> Option<Optimised> {
    let before = merit(cfg)?;
    let better = |a: &Merit, b: &Merit| {
        // Meeting the limits first, then time (overlapped, then sequential), with a margin
        // against rounding so the search is deterministic.
        (a.meets_limits && !b.meets_limits)
            || (a.meets_limits == b.meets_limits
                && (a.overlapped_s < b.overlapped_s - 1e-6
                    || ((a.overlapped_s - b.overlapped_s).abs() <= 1e-6
                        && a.sequential_s < b.sequential_s - 1e-6)))
    };
    let mut best_cfg = cfg.clone();
    let mut best = before.clone();
    let mut evaluated = 1;
    for _ in 0..MAX_ROUNDS {
        let mut changed = false;
        for (_, values) in knobs(&best_cfg) {
            for (_, set) in &values {
                let mut c = best_cfg.clone();
                set(&mut c);
                if c == best_cfg || c.validate().is_err() {
                    continue;
                }
                evaluated += 1;
                if let Some(m) = merit(&c)
                    && better(&m, &best)
                {
                    best = m;
                    best_cfg = c;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    let changes = knobs(cfg)
        .into_iter()
        .filter_map(|(key, _)| {
            let (from, to) = (current(cfg, &key), current(&best_cfg, &key));
            (from != to).then_some(Change { key, from, to })
        })
        .collect();
    Some(Optimised {
        before,
        after: best,
        changes,
        evaluated,
        config: best_cfg,
    })
}

impl Optimised {
    /// For a terminal.
    pub fn text(&self) -> String {
        use super::report::hms;
        use std::fmt::Write as _;
        let mut o = String::new();
        let line = |m: &Merit| {
            format!(
                "sequential {}, overlapped {}, limits {}",
                hms(m.sequential_s),
                hms(m.overlapped_s),
                if m.meets_limits { "met" } else { "NOT met" }
            )
        };
        let _ = writeln!(o, "Optimised plan ({} plans evaluated)", self.evaluated);
        let _ = writeln!(o, "  configured: {}", line(&self.before));
        let _ = writeln!(o, "  proposed:   {}", line(&self.after));
        if self.changes.is_empty() {
            let _ = writeln!(o, "  no change shortens the run within the limits");
        } else {
            let _ = writeln!(o, "  changes (put them in the configuration):");
            for c in &self.changes {
                let _ = writeln!(o, "    {} = {}    (was {})", c.key, c.to, c.from);
            }
        }
        let _ = writeln!(o, "  predicted 1-sigma of the proposed plan:");
        for e in &self.after.sigma {
            let _ = writeln!(
                o,
                "    {:<36} worst {:.3}\"{}",
                e.name,
                e.worst_as(),
                e.limit_as
                    .map_or(String::new(), |l| format!(" (limit {l:.2}\")"))
            );
        }
        let w = sigma::warnings(&self.after.sigma);
        for w in w {
            let _ = writeln!(o, "WARNING: {w}");
        }
        o
    }
}
