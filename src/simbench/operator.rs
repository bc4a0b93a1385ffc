//! The simulated operator: does each task on the simulated bench (sets the simulated
//! instruments up, turns a manual one to its other face, adjusts the simulated INS) and answers
//! "done", or "repeat"/"skip" at the tasks `[sim.operator]` names.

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
        SimOperator {
            world,
            instruments,
            view: InView::of(cfg),
            requests,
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
        let answer = match self.requests.get(&number) {
            Some(&r) => r.into(),
            None => {
                self.act(task);
                Answer::Done
            }
        };
        Box::pin(std::future::ready(Ok(answer)))
    }
}
