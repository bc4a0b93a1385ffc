//! The simulated operator: does each task on the simulated bench (sets the simulated
//! instruments up, turns a manual one to its other face, adjusts the simulated INS) and answers
//! "done", or "repeat"/"skip" at the tasks `[sim.operator]` names; with `[sim] paced` it takes
//! the bench's configured time for each task.

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, PoisonError};

use futures::future::BoxFuture;
use shaftcal_sim::geocom::SimTheodolite;

use super::world::{InView, World, place};
use crate::config::BenchConfig;
use crate::hil::operator::{Answer, Operator, Task};
use crate::procedure::bench::{BenchError, StepRequest};

/// The simulated operator of a simulated bench.
pub struct SimOperator {
    world: Arc<Mutex<World>>,
    instruments: BTreeMap<String, SimTheodolite>,
    view: InView,
    /// Tasks answered with "repeat" or "skip" instead of being done.
    requests: BTreeMap<u32, StepRequest>,
    /// With `[sim] paced`: the bench's times, and how much faster the simulation runs.
    pace: Option<Pace>,
}

/// The configured times the simulated operator takes (`[sim] paced`).
struct Pace {
    bench: crate::config::bench_time::BenchTime,
    theodolites: BTreeMap<String, crate::config::TheodoliteConfig>,
    time_scale: f64,
}

impl Pace {
    /// How long `task` takes at the bench, s (the plan's figure for it).
    fn seconds(&self, task: &Task<'_>) -> f64 {
        let t = |name: &str| self.theodolites.get(name);
        match task {
            Task::SetUp { .. } => self.bench.setup_s,
            Task::Point { instrument, .. } => t(instrument).map_or(0.0, |t| t.positioning_s),
            Task::Relevel { .. } => self.bench.relevel_s,
            Task::TurnFace { instrument, .. } => t(instrument).map_or(0.0, |t| t.face_change_s),
            Task::AdjustIns(_) => self.bench.adjust_ins_s,
        }
    }
}

impl SimOperator {
    /// The operator of the simulated `world` and its `instruments`, answering as `cfg`'s
    /// `[sim.operator]` says.
    pub fn new(
        cfg: &BenchConfig,
        world: Arc<Mutex<World>>,
        instruments: BTreeMap<String, SimTheodolite>,
    ) -> Self {
        let mut requests = BTreeMap::new();
        if let Some(o) = cfg.sim.as_ref().map(|s| &s.operator) {
            requests.extend(o.repeat_at.iter().map(|&k| (k, StepRequest::Repeat)));
            requests.extend(o.skip_at.iter().map(|&k| (k, StepRequest::Skip)));
        }
        let pace = cfg.sim.as_ref().filter(|s| s.paced).map(|s| Pace {
            bench: cfg.bench_time.clone(),
            theodolites: cfg.theodolites.clone(),
            time_scale: s.time_scale.max(1.0),
        });
        SimOperator {
            world,
            instruments,
            view: InView::of(cfg),
            requests,
            pace,
        }
    }

    fn act(&mut self, task: Task<'_>) {
        let mut w = self.world.lock().unwrap_or_else(PoisonError::into_inner);
        let mut set_up = |name: &str, station, target, relevel| {
            if let Some(t) = self.instruments.get(name) {
                place(&mut w, &self.view, t, name, station, Some(target), relevel);
            }
        };
        match task {
            Task::SetUp {
                instrument,
                station,
                target,
            }
            | Task::Point {
                instrument,
                station,
                target,
            } => set_up(instrument, station, target, false),
            Task::Relevel {
                instrument,
                station,
                target,
                ..
            } => set_up(instrument, station, target, true),
            Task::TurnFace { instrument, .. } => {
                if let Some(t) = self.instruments.get(instrument) {
                    t.operator_change_face();
                }
            }
            Task::AdjustIns(measured) => w.adjust_ins(measured),
        }
    }
}

impl Operator for SimOperator {
    fn perform(
        &mut self,
        number: u32,
        task: Task<'_>,
        _prompt: String,
    ) -> BoxFuture<'static, Result<Answer, BenchError>> {
        let (answer, took) = match self.requests.get(&number) {
            Some(&r) => (r.into(), 0.0),
            None => {
                let took = self
                    .pace
                    .as_ref()
                    .map_or(0.0, |p| p.seconds(&task) / p.time_scale);
                self.act(task);
                (Answer::Done, took)
            }
        };
        Box::pin(async move {
            if took > 0.0 {
                tokio::time::sleep(std::time::Duration::from_secs_f64(took)).await;
            }
            Ok(answer)
        })
    }
}
