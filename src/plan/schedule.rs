//! The overlapped schedule: which actions of a plan may run at the same time, and when each
//! starts. Two actions conflict when they share an instrument, a shaft, the operator or a line
//! of sight (a sighting of a manual instrument needs the operator for its face changes), when
//! two are moves (the CAN master moves one shaft at a time), when one moves what the other
//! sights (a shaft carrying its target, the INS case),
//! when the INS adjustment is involved (it acts on the readings before it and shakes the bench),
//! and — unless the bench allows it (`bench_time.motion_while_reading`) — when one is motion and
//! the other a reading. Conflicting actions keep their plan order; every action starts as soon
//! as all earlier actions it conflicts with have ended (list scheduling on the conflict graph in
//! plan order), so the readings, and what each sees, are those of the sequential plan.

use std::collections::{BTreeMap, BTreeSet};

use serde::Serialize;

use super::actions::{Action, Planned, carriers};
use crate::procedure::bench::Target;

/// Something only one action can use at a time.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(tag = "kind", content = "name", rename_all = "snake_case")]
pub enum Resource {
    /// A theodolite.
    Instrument(String),
    /// A shaft, by its axis key.
    Shaft(&'static str),
    /// The operator.
    Operator,
    /// A line of sight between a station and what it sights.
    LineOfSight(String),
    /// The gimbal's drives: the run commands one move at a time (`run::guard::DriveGuard`).
    Drives,
}

impl Resource {
    /// The resource in words ("instrument T1", "shaft star_pitch", "operator", ...).
    pub fn describe(&self) -> String {
        match self {
            Resource::Instrument(n) => format!("instrument {n}"),
            Resource::Shaft(s) => format!("shaft {s}"),
            Resource::Operator => "operator".into(),
            Resource::LineOfSight(l) => format!("line of sight {l}"),
            Resource::Drives => "drives".into(),
        }
    }
}

/// What the bench allows to overlap: who stands where, which instruments the operator turns by
/// hand, and the bench rule on motion during readings.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Rules {
    /// The instrument at each station (for mutual sightings, whose target is the other one).
    pub stations: BTreeMap<String, String>,
    /// The manual instruments: the operator turns them for every face change.
    pub manual: BTreeSet<String>,
    /// Whether any motion may happen while any instrument reads (`bench_time.motion_while_reading`).
    pub motion_while_reading: bool,
}

impl Rules {
    /// The rules of `cfg`.
    pub fn of(cfg: &crate::config::BenchConfig) -> Self {
        Rules {
            stations: cfg.stations.clone(),
            manual: super::actions::manual_instruments(cfg).collect(),
            motion_while_reading: cfg.bench_time.motion_while_reading,
        }
    }
}

/// What moves a target: a shaft, or the INS case (adjusted by the operator).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Carrier {
    Shaft(usize),
    InsCase,
}

fn target_carriers(t: Target) -> Vec<Carrier> {
    let mut c: Vec<Carrier> = carriers(t)
        .iter()
        .map(|&s| Carrier::Shaft(s.index()))
        .collect();
    if matches!(
        t,
        Target::PPlusX | Target::PTop | Target::C2PlusX | Target::C2PlusY
    ) {
        c.push(Carrier::InsCase);
    }
    c
}

/// The line of sight of `station` on `target`: the same mirror face, or the same pair of
/// stations of a mutual sighting, is one line.
fn line_of_sight(station: crate::procedure::bench::StationId, target: Target) -> String {
    match target {
        Target::Mutual(other) => {
            let (a, b) = if station.key() <= other.key() {
                (station, other)
            } else {
                (other, station)
            };
            format!("{}-{}", a.key(), b.key())
        }
        Target::LiquidHorizon => format!("{} liquid horizon", station.key()),
        t => t.key().into_owned(),
    }
}

/// The claims of one action on the bench.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Claims {
    /// Exclusive resources.
    pub resources: BTreeSet<Resource>,
    moves: Vec<Carrier>,
    sights: Vec<Carrier>,
    /// It reads an instrument.
    pub reads: bool,
    /// It is motion (a shaft move or the INS adjustment).
    pub motion: bool,
    /// It is a barrier (the INS adjustment): it conflicts with everything.
    pub barrier: bool,
}

/// The claims of `p` on a bench with `rules`.
pub fn claims(p: &Planned, rules: &Rules) -> Claims {
    let mut c = Claims::default();
    match &p.action {
        Action::Move { shaft, .. } => {
            c.resources.insert(Resource::Shaft(shaft.as_str()));
            c.resources.insert(Resource::Drives);
            c.moves.push(Carrier::Shaft(shaft.index()));
            c.motion = true;
        }
        Action::SetUp {
            instrument,
            station,
            target,
        }
        | Action::Point {
            instrument,
            station,
            target,
            ..
        } => {
            c.resources.insert(Resource::Instrument(instrument.clone()));
            if matches!(
                p.action,
                Action::SetUp { .. }
                    | Action::Point {
                        by_operator: true,
                        ..
                    }
            ) {
                c.resources.insert(Resource::Operator);
            }
            c.resources
                .insert(Resource::LineOfSight(line_of_sight(*station, *target)));
            c.sights = target_carriers(*target);
        }
        Action::Sight {
            instrument,
            station,
            target,
            sets,
            ..
        } => {
            c.resources.insert(Resource::Instrument(instrument.clone()));
            c.resources
                .insert(Resource::LineOfSight(line_of_sight(*station, *target)));
            if let Target::Mutual(other) = target
                && let Some(i) = rules.stations.get(other.key())
            {
                c.resources.insert(Resource::Instrument(i.clone()));
            }
            if *sets > 1 || rules.manual.contains(instrument) {
                // The operator re-levels between sets, and turns a manual instrument's faces.
                c.resources.insert(Resource::Operator);
            }
            c.sights = target_carriers(*target);
            c.reads = true;
        }
        Action::AdjustIns => {
            c.resources.insert(Resource::Operator);
            c.moves.push(Carrier::InsCase);
            c.motion = true;
            c.barrier = true;
        }
    }
    c
}

/// Whether two actions may not overlap.
pub fn conflict(a: &Claims, b: &Claims, motion_while_reading: bool) -> bool {
    a.barrier
        || b.barrier
        || !a.resources.is_disjoint(&b.resources)
        || a.moves.iter().any(|m| b.sights.contains(m))
        || b.moves.iter().any(|m| a.sights.contains(m))
        || (!motion_while_reading && ((a.motion && b.reads) || (b.motion && a.reads)))
}

/// One action's slot.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Slot {
    /// Start, s from the start of the run.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
}

/// The lower bound of any schedule of a plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LowerBound {
    /// Seconds.
    pub seconds: f64,
    /// What sets it: the busiest resource, or all motion and reading (bench rule).
    pub set_by: String,
}

/// A schedule of a plan.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Schedule {
    /// One slot per action, in plan order.
    pub slots: Vec<Slot>,
    /// The end of the last action, s.
    pub makespan_s: f64,
    /// The sum of all durations (the sequential plan), s.
    pub sequential_s: f64,
    /// The lower bound.
    pub lower_bound: LowerBound,
    /// Busy time per resource, s.
    pub busy_s: BTreeMap<String, f64>,
}

/// Schedule `actions` with `durations` (s, one per action).
///
/// Each action starts at the latest end of the earlier actions it [`conflict`]s with. The
/// conflict relation is a union of classes (a shared resource, a carrier moved or sighted, motion
/// or reading, a barrier), so the latest end per class gives that start in one pass.
pub fn schedule(actions: &[Planned], durations: &[f64], rules: &Rules) -> Schedule {
    let motion_while_reading = rules.motion_while_reading;
    let claims: Vec<Claims> = actions.iter().map(|p| claims(p, rules)).collect();
    let mut slots: Vec<Slot> = Vec::with_capacity(actions.len());
    let mut by_resource: BTreeMap<&Resource, f64> = BTreeMap::new();
    let mut moving: BTreeMap<Carrier, f64> = BTreeMap::new();
    let mut sighting: BTreeMap<Carrier, f64> = BTreeMap::new();
    let (mut motion, mut reads, mut any, mut barrier) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    for (c, &d) in claims.iter().zip(durations) {
        fn latest<K: Ord>(map: &BTreeMap<K, f64>, keys: impl Iterator<Item = K>) -> f64 {
            keys.map(|k| map.get(&k).copied().unwrap_or(0.0))
                .fold(0.0, f64::max)
        }
        let mut start = barrier
            .max(latest(&by_resource, c.resources.iter()))
            .max(latest(&sighting, c.moves.iter().copied()))
            .max(latest(&moving, c.sights.iter().copied()));
        if !motion_while_reading {
            if c.motion {
                start = start.max(reads);
            }
            if c.reads {
                start = start.max(motion);
            }
        }
        if c.barrier {
            start = start.max(any);
        }
        let end = start + d;
        fn bump<K: Ord>(map: &mut BTreeMap<K, f64>, keys: impl Iterator<Item = K>, end: f64) {
            for k in keys {
                let e = map.entry(k).or_insert(0.0);
                *e = e.max(end);
            }
        }
        bump(&mut by_resource, c.resources.iter(), end);
        bump(&mut moving, c.moves.iter().copied(), end);
        bump(&mut sighting, c.sights.iter().copied(), end);
        for (flag, latest) in [
            (c.motion, &mut motion),
            (c.reads, &mut reads),
            (c.barrier, &mut barrier),
        ] {
            if flag {
                *latest = latest.max(end);
            }
        }
        any = any.max(end);
        slots.push(Slot {
            start_s: start,
            end_s: end,
        });
    }
    let mut busy: BTreeMap<String, f64> = BTreeMap::new();
    for (c, d) in claims.iter().zip(durations) {
        for r in &c.resources {
            *busy.entry(r.describe()).or_default() += d;
        }
    }
    let mut lower = busy
        .iter()
        .filter(|(k, _)| !k.starts_with("line of sight"))
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(
            LowerBound {
                seconds: 0.0,
                set_by: String::new(),
            },
            |(k, v)| LowerBound {
                seconds: *v,
                set_by: format!("the busiest resource, {k}"),
            },
        );
    if !motion_while_reading {
        // Motion and reading never overlap, and the INS adjustment overlaps nothing: the busiest
        // shaft's moves, the busiest instrument's readings and the adjustments follow each other.
        let mut moves: BTreeMap<&Resource, f64> = BTreeMap::new();
        let mut reading: BTreeMap<&Resource, f64> = BTreeMap::new();
        let mut barriers = 0.0;
        for (c, d) in claims.iter().zip(durations) {
            if c.barrier {
                barriers += d;
                continue;
            }
            let into = if c.motion {
                &mut moves
            } else if c.reads {
                &mut reading
            } else {
                continue;
            };
            for r in c.resources.iter().filter(|r| {
                matches!(
                    r,
                    Resource::Shaft(_) | Resource::Drives | Resource::Instrument(_)
                )
            }) {
                *into.entry(r).or_default() += d;
            }
        }
        let max = |m: &BTreeMap<&Resource, f64>| m.values().copied().fold(0.0, f64::max);
        let exclusive = barriers + max(&moves) + max(&reading);
        if exclusive > lower.seconds {
            lower = LowerBound {
                seconds: exclusive,
                set_by: "the bench rule: the busiest shaft's moves, the busiest instrument's readings and the INS adjustments cannot overlap".into(),
            };
        }
    }
    Schedule {
        makespan_s: slots.iter().map(|s| s.end_s).fold(0.0, f64::max),
        sequential_s: durations.iter().sum(),
        slots,
        lower_bound: lower,
        busy_s: busy,
    }
}
