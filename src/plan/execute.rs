//! The overlapped schedule, run (`[bench_time] schedule = "overlapped"`): the plan's actions
//! after the alignment, each started as soon as every earlier action it conflicts with
//! ([`schedule::conflict`]: a shared instrument, shaft, the drives, the operator or a line of
//! sight, a shaft moving under a target sighted, the bench rule on motion during readings) has
//! ended — the rule [`schedule::schedule`] predicts the bench time by. Conflicting actions keep
//! their plan order, so every instrument takes its readings in the order of the sequential run
//! and every reading sees the shafts where the sequential run has them: the measurements, and
//! the estimates, are the sequential run's (the order they are recorded in aside).
//!
//! Steps 1–3 decide as they go (an attempt, its reduction, the INS adjustment, the next
//! attempt) and the adjustment shakes everything: they run in order before the rest. When the
//! operator answers "repeat" or "skip" to a task of a step, nothing of that step or a later one
//! starts any more; what is under way ends, and the earlier steps go on to their end. Every
//! step not finished sets aside what it measured (the step asked about with the operator's
//! request, a later one cut short to be taken again), and the run goes on one step after the
//! other from the step asked about.

use std::collections::{BTreeSet, HashMap, HashSet};

use futures::StreamExt;
use futures::stream::FuturesUnordered;

use super::Plan;
use super::actions::{Action, Planned};
use super::schedule::{Claims, Rules, claims, conflict};
use crate::config::BenchConfig;
use crate::procedure::acquire::{Acquisition, Progress, procedure_steps};
use crate::procedure::bench::{Bench, BenchError, FacePair, SharedBench, StepRequest};
use crate::procedure::measure::{Measurement, Role, Step};

/// What an action did.
enum Done {
    Moved(f64),
    Placed,
    Read(Vec<FacePair>),
}

/// The acquisition on `acq`'s bench with the plan's actions overlapped (module docs).
pub async fn overlapped<B: Bench + SharedBench>(
    acq: &mut Acquisition<'_, B>,
    cfg: &BenchConfig,
) -> Result<(), BenchError> {
    acq.step(Step::Alignment).await?;
    let attempts = acq
        .measurements
        .iter()
        .filter(|m| matches!(m.role, Role::AlignF(_)))
        .count() as u32;
    let plan = Plan::with_attempts(cfg, attempts.max(1));
    let first = plan
        .actions
        .iter()
        .position(|p| p.step != Step::Alignment)
        .unwrap_or(plan.actions.len());
    let actions = &plan.actions[first..];
    if let Some(again) = run_actions(acq, cfg, actions).await? {
        for (step, attempt) in again {
            acq.step_from(step, attempt).await?;
        }
        acq.home().await?;
    }
    Ok(())
}

/// The actions that must end before each action starts, and those each one releases.
struct Graph {
    waiting: Vec<usize>,
    releases: Vec<Vec<usize>>,
}

fn graph(claims: &[Claims], motion_while_reading: bool) -> Graph {
    let n = claims.len();
    let mut g = Graph {
        waiting: vec![0; n],
        releases: vec![Vec::new(); n],
    };
    for i in 0..n {
        for j in 0..i {
            if conflict(&claims[j], &claims[i], motion_while_reading) {
                g.waiting[i] += 1;
                g.releases[j].push(i);
            }
        }
    }
    g
}

/// Whether `actions[i]` is a sighting whose set-up or pointing is the action before it.
fn placed_before(actions: &[Planned], i: usize) -> bool {
    let (
        Some(Planned {
            action:
                Action::SetUp {
                    instrument: a,
                    station: s,
                    target: t,
                }
                | Action::Point {
                    instrument: a,
                    station: s,
                    target: t,
                    ..
                },
            ..
        }),
        Planned {
            action:
                Action::Sight {
                    instrument,
                    station,
                    target,
                    ..
                },
            ..
        },
    ) = (i.checked_sub(1).map(|k| &actions[k]), &actions[i])
    else {
        return false;
    };
    (a, s, t) == (instrument, station, target)
}

/// The shafts a placement at `i` is made with: those of the sighting it is for.
fn shafts_of_next_sight(actions: &[Planned], i: usize) -> [f64; 3] {
    actions[i..]
        .iter()
        .find_map(|p| match &p.action {
            Action::Sight { shafts_deg, .. } => Some(*shafts_deg),
            _ => None,
        })
        .unwrap_or([0.0; 3])
}

async fn act<B: SharedBench>(
    bench: &B,
    i: usize,
    p: &Planned,
    placed: bool,
    place_shafts: [f64; 3],
) -> (usize, Result<Done, BenchError>) {
    let step = p.step.title();
    let r = match &p.action {
        Action::Move { shaft, to_deg, .. } => {
            bench.move_shaft(*shaft, *to_deg).await.map(Done::Moved)
        }
        Action::SetUp {
            station, target, ..
        }
        | Action::Point {
            station, target, ..
        } => bench
            .place(step, *station, *target, place_shafts)
            .await
            .map(|()| Done::Placed),
        Action::Sight {
            station,
            target,
            sets,
            shafts_deg,
            ..
        } => {
            let placement = if placed {
                Ok(())
            } else {
                bench.place(step, *station, *target, *shafts_deg).await
            };
            match placement {
                Ok(()) => bench
                    .read(step, *station, *target, *sets)
                    .await
                    .map(Done::Read),
                Err(e) => Err(e),
            }
        }
        // Planned only within steps 1–3, which run in order before.
        Action::AdjustIns => Ok(Done::Placed),
    };
    (i, r)
}

/// The sweep index of a sighting (the drift regressor): a sweep station's own, a held-out
/// position's after the step's sweep stations.
fn sweep_index(role: Role, sweep_stations: u32) -> u32 {
    match role {
        Role::Sweep(k) => k,
        Role::HeldOut(k) => sweep_stations + k,
        _ => 0,
    }
}

/// The steps to take one after the other when the operator interrupted one, each with the
/// attempt it starts at.
type Again = Vec<(Step, u32)>;

/// Run `actions` overlapped; `Some` when the operator interrupted a step.
async fn run_actions<B: Bench + SharedBench>(
    acq: &mut Acquisition<'_, B>,
    cfg: &BenchConfig,
    actions: &[Planned],
) -> Result<Option<Again>, BenchError> {
    let rules = Rules::of(cfg);
    let claims: Vec<Claims> = actions.iter().map(|p| claims(p, &rules)).collect();
    let Graph {
        mut waiting,
        releases,
    } = graph(&claims, rules.motion_while_reading);
    let n = actions.len();
    let mut left: HashMap<Step, usize> = HashMap::new();
    let mut sightings: HashMap<Step, u64> = HashMap::new();
    let mut sweep_stations: HashMap<Step, u32> = HashMap::new();
    for p in actions {
        *left.entry(p.step).or_default() += 1;
        if let Action::Sight { role, .. } = &p.action {
            *sightings.entry(p.step).or_default() += 1;
            if matches!(role, Role::Sweep(_)) {
                *sweep_stations.entry(p.step).or_default() += 1;
            }
        }
    }
    // The shafts each sighting reads at: the actual position of the last move of each shaft
    // before it in plan order (the target's own shafts' moves have ended by conflict).
    let start = acq.shafts_deg();
    let mut moved: Vec<Option<f64>> = vec![None; n];
    let mut last_move: [Option<usize>; 3] = [None; 3];
    let mut moves_before: Vec<[Option<usize>; 3]> = Vec::with_capacity(n);
    for (i, p) in actions.iter().enumerate() {
        moves_before.push(last_move);
        if let Action::Move { shaft, .. } = &p.action {
            last_move[shaft.index()] = Some(i);
        }
    }
    let planned_to = |k: usize| match &actions[k].action {
        Action::Move { to_deg, .. } => *to_deg,
        _ => f64::NAN,
    };
    // Where the shafts are: each shaft's moves end in plan order (they conflict).
    let mut now = start;
    let first_measurement = acq.measurements.len();
    let mut order: Vec<usize> = Vec::new();
    let mut started: HashSet<Step> = HashSet::new();
    let mut ready: BTreeSet<usize> = (0..n).filter(|&i| waiting[i] == 0).collect();
    let mut requests: HashMap<Step, StepRequest> = HashMap::new();
    // Once interrupted: the first action of the step asked about; nothing from it on starts.
    let mut cut = n;
    let mut first_of: HashMap<Step, usize> = HashMap::new();
    for (i, p) in actions.iter().enumerate() {
        first_of.entry(p.step).or_insert(i);
    }
    let (bench, mut keep) = acq.split();
    let mut running = FuturesUnordered::new();
    loop {
        {
            let held = ready.split_off(&cut);
            for i in std::mem::replace(&mut ready, held) {
                let p = &actions[i];
                if started.insert(p.step) {
                    keep.progress(&Progress::StepStart {
                        step: p.step,
                        attempt: 1,
                        positions: sightings.get(&p.step).copied().unwrap_or(0),
                    });
                }
                running.push(act(
                    bench,
                    i,
                    p,
                    placed_before(actions, i),
                    shafts_of_next_sight(actions, i),
                ));
            }
        }
        let Some((i, result)) = running.next().await else {
            break;
        };
        let p = &actions[i];
        match result {
            Ok(done) => {
                match done {
                    Done::Moved(actual) => {
                        moved[i] = Some(actual);
                        if let Action::Move { shaft, .. } = &p.action {
                            now[shaft.index()] = actual;
                        }
                    }
                    Done::Placed => {}
                    Done::Read(pairs) => {
                        let Action::Sight {
                            role,
                            instrument,
                            station,
                            target,
                            ..
                        } = &p.action
                        else {
                            unreachable!("only a sighting reads")
                        };
                        let mut shafts_deg = start;
                        for (k, m) in moves_before[i].iter().enumerate() {
                            if let Some(m) = *m {
                                shafts_deg[k] = moved[m].unwrap_or_else(|| planned_to(m));
                            }
                        }
                        order.push(i);
                        keep.keep(Measurement {
                            step: p.step,
                            role: *role,
                            station: *station,
                            instrument: instrument.clone(),
                            target: *target,
                            shafts_deg,
                            index: sweep_index(
                                *role,
                                sweep_stations.get(&p.step).copied().unwrap_or(0),
                            ),
                            attempt: 1,
                            pairs,
                        });
                    }
                }
                for &j in &releases[i] {
                    waiting[j] -= 1;
                    if waiting[j] == 0 {
                        ready.insert(j);
                    }
                }
                let l = left.get_mut(&p.step).expect("counted");
                *l -= 1;
                if *l == 0 {
                    keep.progress(&Progress::StepEnd { step: p.step });
                }
            }
            Err(BenchError::StepInterrupted(request)) => {
                cut = cut.min(first_of[&p.step]);
                requests.insert(p.step, request);
            }
            Err(e) => return Err(e),
        }
    }
    drop(running);
    acq.set_shafts_deg(now);
    if requests.is_empty() {
        // In plan order, as the sequential run has them.
        let mut tail: Vec<(usize, Measurement)> = order
            .into_iter()
            .zip(acq.measurements.split_off(first_measurement))
            .collect();
        tail.sort_by_key(|(i, _)| *i);
        acq.measurements.extend(tail.into_iter().map(|(_, m)| m));
        return Ok(None);
    }
    let mut again = Vec::new();
    for step in procedure_steps(cfg) {
        if left.get(&step).is_none_or(|l| *l == 0) {
            continue;
        }
        if !started.contains(&step) {
            again.push((step, 1));
            continue;
        }
        // Asked about, or a later step cut short.
        let request = requests.get(&step).copied().unwrap_or(StepRequest::Repeat);
        acq.set_aside_attempt(step, 1, request, first_measurement);
        if request == StepRequest::Repeat {
            again.push((step, 2));
        }
    }
    Ok(Some(again))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_sighting_of_the_default_plan_after_the_alignment_is_placed_or_stays() {
        let c = BenchConfig::default_bench();
        let plan = Plan::new(&c);
        let rest: Vec<Planned> = plan
            .actions
            .into_iter()
            .filter(|p| p.step != Step::Alignment)
            .collect();
        let placed = (0..rest.len()).filter(|&i| placed_before(&rest, i)).count();
        let placements = rest
            .iter()
            .filter(|p| matches!(p.action, Action::SetUp { .. } | Action::Point { .. }))
            .count();
        assert_eq!(placed, placements);
        assert!(!rest.iter().any(|p| matches!(p.action, Action::AdjustIns)));
    }

    #[test]
    fn the_graph_waits_for_every_earlier_conflicting_action() {
        let c = BenchConfig::default_bench();
        let plan = Plan::new(&c);
        let rules = Rules::of(&c);
        let cl: Vec<Claims> = plan.actions.iter().map(|p| claims(p, &rules)).collect();
        let g = graph(&cl, false);
        for (j, rel) in g.releases.iter().enumerate() {
            for &i in rel {
                assert!(i > j);
                assert!(conflict(&cl[j], &cl[i], false));
            }
        }
        let total: usize = g.waiting.iter().sum();
        assert_eq!(total, g.releases.iter().map(Vec::len).sum::<usize>());
        // Some actions overlap: not every action waits for the one before it.
        assert!((1..cl.len()).any(|i| !g.releases[i - 1].contains(&i)));
    }

    #[test]
    fn held_out_positions_follow_the_sweep_stations() {
        assert_eq!(sweep_index(Role::Sweep(3), 48), 3);
        assert_eq!(sweep_index(Role::HeldOut(2), 48), 50);
        assert_eq!(sweep_index(Role::LiquidHorizon(1), 48), 0);
    }
}
