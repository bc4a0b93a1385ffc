//! The overlapped schedule over random plans: it never overlaps two actions that share an
//! instrument, a shaft, the drives (one move at a time), the operator (a manual instrument's
//! face changes among its tasks) or a line of sight, never moves a shaft while an instrument reads a target
//! on it, keeps the bench rule on motion during readings, keeps conflicting actions in plan order,
//! and its makespan lies between the lower bound and the sequential time.

use std::collections::{BTreeMap, BTreeSet};

use proptest::prelude::*;
use shaftcal::plan::schedule::{Rules, schedule};
use shaftcal::plan::{Action, Planned};
use shaftcal::procedure::bench::{StationId, Target};
use shaftcal::procedure::measure::{Role, Step};
use shaftcal::sim::bench::ShaftId;

const INSTRUMENTS: [&str; 3] = ["T1", "T2", "T3"];
const SHAFTS: [ShaftId; 3] = [
    ShaftId::InsAzimuth,
    ShaftId::StarAzimuth,
    ShaftId::StarPitch,
];
const TARGETS: [Target; 9] = [
    Target::TargetF,
    Target::PPlusX,
    Target::C2PlusX,
    Target::C1PlusX,
    Target::C1PlusY,
    Target::PTop,
    Target::MTop,
    Target::LiquidHorizon,
    Target::Mutual(StationId::S2),
];

/// The shafts whose motion moves a target (written out here, independently of the planner).
fn on_shaft(t: Target, s: ShaftId) -> bool {
    matches!(
        (t, s),
        (Target::PPlusX | Target::PTop, ShaftId::InsAzimuth)
            | (
                Target::C1PlusX | Target::C1PlusY | Target::MTop,
                ShaftId::StarAzimuth | ShaftId::StarPitch
            )
    )
}

fn action() -> impl Strategy<Value = Action> {
    let station = (0..StationId::ALL.len()).prop_map(|k| StationId::ALL[k]);
    let target = (0..TARGETS.len()).prop_map(|k| TARGETS[k]);
    let instrument = (0..INSTRUMENTS.len()).prop_map(|k| INSTRUMENTS[k].to_string());
    prop_oneof![
        4 => ((0..3usize), -90.0..90.0f64, -90.0..90.0f64).prop_map(|(s, a, b)| Action::Move {
            shaft: SHAFTS[s],
            from_deg: a,
            to_deg: b
        }),
        1 => (instrument.clone(), station.clone(), target.clone()).prop_map(|(instrument, station, target)| {
            Action::SetUp { instrument, station, target }
        }),
        1 => (instrument.clone(), station.clone(), target.clone(), any::<bool>()).prop_map(|(instrument, station, target, by_operator)| {
            Action::Point { instrument, station, target, by_operator }
        }),
        5 => (instrument, station, target, 1..4u32).prop_map(|(instrument, station, target, sets)| {
            Action::Sight {
                role: Role::Sweep(0),
                instrument,
                station,
                target,
                sets,
                shafts_deg: [0.0; 3],
            }
        }),
        1 => Just(Action::AdjustIns),
    ]
}

/// The instruments an action occupies: its own, and the other one of a mutual sighting.
fn instruments(a: &Action, stations: &BTreeMap<String, String>) -> Vec<String> {
    match a {
        Action::SetUp { instrument, .. } | Action::Point { instrument, .. } => {
            vec![instrument.clone()]
        }
        Action::Sight {
            instrument, target, ..
        } => {
            let mut v = vec![instrument.clone()];
            if let Target::Mutual(s) = target {
                v.extend(stations.get(s.key()).cloned());
            }
            v
        }
        _ => vec![],
    }
}

fn line(a: &Action) -> Option<(StationId, Target)> {
    match a {
        Action::SetUp {
            station, target, ..
        }
        | Action::Point {
            station, target, ..
        }
        | Action::Sight {
            station, target, ..
        } => Some((*station, *target)),
        _ => None,
    }
}

fn same_line(a: (StationId, Target), b: (StationId, Target)) -> bool {
    match (a, b) {
        ((sa, Target::Mutual(ta)), (sb, Target::Mutual(tb))) => {
            (sa, ta) == (sb, tb) || (sa, ta) == (tb, sb)
        }
        ((_, Target::LiquidHorizon), (_, Target::LiquidHorizon)) => a.0 == b.0,
        _ => a.1 == b.1,
    }
}

/// Whether the operator takes part in an action: a set-up, a pointing of theirs, the INS
/// adjustment, a sighting of
/// several sets (re-levelled between them) or with a manual instrument (its face changes).
fn needs_operator(a: &Action, rules: &Rules) -> bool {
    match a {
        Action::SetUp { .. }
        | Action::AdjustIns
        | Action::Point {
            by_operator: true, ..
        } => true,
        Action::Sight {
            instrument, sets, ..
        } => *sets > 1 || rules.manual.contains(instrument),
        _ => false,
    }
}

/// Whether the earlier action `a` must end before the later `b` starts.
fn must_not_overlap(a: &Action, b: &Action, rules: &Rules) -> Option<&'static str> {
    let (stations, motion_while_reading) = (&rules.stations, rules.motion_while_reading);
    let ia = instruments(a, stations);
    if instruments(b, stations).iter().any(|i| ia.contains(i)) {
        return Some("an instrument");
    }
    if let (Action::Move { .. }, Action::Move { .. }) = (a, b) {
        return Some("the drives");
    }
    if needs_operator(a, rules) && needs_operator(b, rules) {
        return Some("the operator");
    }
    if let (Some(la), Some(lb)) = (line(a), line(b))
        && same_line(la, lb)
    {
        return Some("a line of sight");
    }
    for (m, s) in [(a, b), (b, a)] {
        if let (Action::Move { shaft, .. }, Some((_, t))) = (m, line(s))
            && on_shaft(t, *shaft)
        {
            return Some("a shaft moving under a target sighted");
        }
        if let (Action::Move { .. }, Action::Sight { .. }) = (m, s)
            && !motion_while_reading
        {
            return Some("the bench rule: motion while reading");
        }
    }
    if matches!(a, Action::AdjustIns) || matches!(b, Action::AdjustIns) {
        return Some("the INS adjustment");
    }
    None
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn schedule_keeps_every_rule(
        acts in prop::collection::vec((action(), 0.0..100.0f64), 1..60),
        assign in prop::collection::vec(0..3usize, 8),
        manual in prop::collection::vec(any::<bool>(), 3),
        motion_while_reading in any::<bool>(),
    ) {
        let stations: BTreeMap<String, String> = StationId::ALL
            .iter()
            .zip(&assign)
            .map(|(s, &k)| (s.key().to_string(), INSTRUMENTS[k].to_string()))
            .collect();
        let (plan, durations): (Vec<Planned>, Vec<f64>) = acts
            .into_iter()
            .map(|(action, d)| (Planned { step: Step::AdHoc, action }, d))
            .unzip();
        let rules = Rules {
            stations,
            manual: INSTRUMENTS
                .iter()
                .zip(&manual)
                .filter(|(_, m)| **m)
                .map(|(n, _)| n.to_string())
                .collect::<BTreeSet<String>>(),
            motion_while_reading,
        };
        let s = schedule(&plan, &durations, &rules);
        let stations = &rules.stations;
        prop_assert_eq!(s.slots.len(), plan.len());
        for (slot, d) in s.slots.iter().zip(&durations) {
            prop_assert!(slot.start_s >= 0.0);
            prop_assert!((slot.end_s - slot.start_s - d).abs() < 1e-9);
        }
        for i in 0..plan.len() {
            for j in i + 1..plan.len() {
                if let Some(why) =
                    must_not_overlap(&plan[i].action, &plan[j].action, &rules)
                {
                    prop_assert!(
                        s.slots[j].start_s >= s.slots[i].end_s - 1e-9,
                        "actions {} and {} share {}: {:?} {:?} vs {:?} {:?}",
                        i, j, why, plan[i].action, s.slots[i], plan[j].action, s.slots[j]
                    );
                }
            }
        }
        let sequential: f64 = durations.iter().sum();
        prop_assert!((s.sequential_s - sequential).abs() < 1e-6);
        prop_assert!(s.makespan_s <= sequential + 1e-6);
        prop_assert!(s.makespan_s >= s.lower_bound.seconds - 1e-6);
        // The lower bound is at least the busy time of every instrument and shaft.
        for name in INSTRUMENTS {
            let busy: f64 = plan
                .iter()
                .zip(&durations)
                .filter(|(p, _)| instruments(&p.action, stations).iter().any(|i| i == name))
                .map(|(_, d)| d)
                .sum();
            prop_assert!(s.lower_bound.seconds >= busy - 1e-6);
        }
        for shaft in SHAFTS {
            let busy: f64 = plan
                .iter()
                .zip(&durations)
                .filter(|(p, _)| matches!(p.action, Action::Move { shaft: x, .. } if x == shaft))
                .map(|(_, d)| d)
                .sum();
            prop_assert!(s.lower_bound.seconds >= busy - 1e-6);
        }
    }
}

#[test]
fn the_default_plan_overlaps_and_keeps_its_order_of_readings() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml");
    let cfg = shaftcal::config::BenchConfig::from_file(&path).unwrap();
    let plan = shaftcal::plan::Plan::new(&cfg);
    let s = plan.schedule(&cfg);
    assert!(
        s.makespan_s < s.sequential_s,
        "{} vs {}",
        s.makespan_s,
        s.sequential_s
    );
    assert!(s.makespan_s >= s.lower_bound.seconds);
    // Allowing motion during readings can only shorten it.
    let mut relaxed = cfg.clone();
    relaxed.bench_time.motion_while_reading = true;
    assert!(plan.schedule(&relaxed).makespan_s <= s.makespan_s + 1e-9);
}
