//! When the person at the bench is needed: the one rule that the plan counts by and the run
//! prompts by.
//!
//! An instrument set up at a station stays there, and on its target, until a sighting asks for
//! another station (a new set-up: the operator carries and levels it) or another target from the
//! same station (a pointing). The operator points it the first time; the run remembers the
//! direction it read there and turns a motorized instrument back to it by itself later, as long
//! as the shafts that carry the target are where they were when it was read. Re-levelling between
//! the sets of one sighting is the operator's too.

use std::collections::{BTreeMap, HashMap};

use shaftcal_sim::bench::ShaftId;

use super::bench::{StationId, Target};

/// The shafts a target is carried on: its direction depends on their angles, and reading it
/// needs them still.
pub fn carriers(target: Target) -> &'static [ShaftId] {
    match target {
        Target::PPlusX | Target::PTop => &[ShaftId::InsAzimuth],
        Target::C1PlusX | Target::C1PlusY | Target::MTop => {
            &[ShaftId::StarAzimuth, ShaftId::StarPitch]
        }
        // C2 is on the INS case, F and the other station on the bench; the liquid horizon is
        // under the pentaprism.
        Target::C2PlusX
        | Target::C2PlusY
        | Target::TargetF
        | Target::Mutual(_)
        | Target::LiquidHorizon => &[],
    }
}

/// What a sighting needs before its first face pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// The instrument is already at the station on the target.
    Stays,
    /// At the station, the instrument turns by itself onto a target whose direction it read
    /// earlier in this set-up, with the target's shafts where they were then.
    Repoint,
    /// At the station, the operator points the instrument onto the target.
    Point,
    /// The operator sets the instrument up at the station and on the target.
    SetUp,
}

impl Placement {
    /// Whether the operator is asked.
    pub fn needs_operator(self) -> bool {
        matches!(self, Placement::Point | Placement::SetUp)
    }
}

/// The shaft angles a target's direction depends on, in µdeg (so that equal commands compare
/// equal).
fn carrier_key(target: Target, shafts_deg: [f64; 3]) -> Vec<i64> {
    carriers(target)
        .iter()
        .map(|s| (shafts_deg[s.index()] * 1e6).round() as i64)
        .collect()
}

/// Where every instrument stands and which directions it has read there.
#[derive(Debug, Clone, Default)]
pub struct Placements {
    placed: BTreeMap<String, (StationId, Target)>,
    read: HashMap<(String, Target), Vec<i64>>,
    manual: Vec<String>,
}

impl Placements {
    /// Placements where the instruments named in `manual` have no motors: the operator points
    /// them every time (no [`Placement::Repoint`]) and turns them for every face change.
    pub fn with_manual(manual: impl IntoIterator<Item = String>) -> Self {
        Self {
            manual: manual.into_iter().collect(),
            ..Self::default()
        }
    }

    /// Whether `instrument` is turned by the operator.
    pub fn is_manual(&self, instrument: &str) -> bool {
        self.manual.iter().any(|m| m == instrument)
    }

    /// `instrument` counts as nowhere: its next sighting asks for its set-up (the operator did
    /// not set it up as asked, answering "repeat" or "skip" instead).
    pub fn forget(&mut self, instrument: &str) {
        self.placed.remove(instrument);
        self.read.retain(|(i, _), _| i != instrument);
    }

    /// What sighting `target` from `station` with `instrument` needs, the shafts at
    /// `shafts_deg` (β, γ, θ); from then on the instrument counts as there, having read the
    /// target's direction at these shaft angles.
    pub fn next(
        &mut self,
        instrument: &str,
        station: StationId,
        target: Target,
        shafts_deg: [f64; 3],
    ) -> Placement {
        let key = carrier_key(target, shafts_deg);
        let here = self.placed.get(instrument).copied();
        let placement = match here {
            Some((s, t)) if s == station && t == target => Placement::Stays,
            Some((s, _)) if s == station => {
                match self.read.get(&(instrument.to_string(), target)) {
                    Some(k) if *k == key && !self.is_manual(instrument) => Placement::Repoint,
                    _ => Placement::Point,
                }
            }
            _ => {
                self.read.retain(|(i, _), _| i != instrument);
                Placement::SetUp
            }
        };
        self.placed
            .insert(instrument.to_string(), (station, target));
        self.read.insert((instrument.to_string(), target), key);
        placement
    }
}

/// The operator's tasks of a sighting: its placement, if the operator does it, a re-levelling
/// before every set after the first, and on a manual instrument the face change of every set
/// (a two-face measurement turns the telescope once; consecutive sets alternate I–II, II–I).
pub fn operator_tasks(placement: Placement, sets: u32, manual: bool) -> u32 {
    let sets = sets.max(1);
    u32::from(placement.needs_operator()) + sets - 1 + if manual { sets } else { 0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sweep_stays_and_a_return_to_a_read_direction_repoints() {
        let mut p = Placements::default();
        let s = StationId::S6;
        assert_eq!(p.next("T1", s, Target::PTop, [0.0; 3]), Placement::SetUp);
        // The sweep turns the shaft under the instrument: it stays on its target.
        assert_eq!(
            p.next("T1", s, Target::PTop, [10.0, 0.0, 0.0]),
            Placement::Stays
        );
        // The liquid horizon is new here: the operator points.
        assert_eq!(
            p.next("T1", s, Target::LiquidHorizon, [10.0, 0.0, 0.0]),
            Placement::Point
        );
        // Back to P at the angle it was last read at: the instrument turns by itself.
        assert_eq!(
            p.next("T1", s, Target::PTop, [10.0, 0.0, 0.0]),
            Placement::Repoint
        );
        // The liquid horizon is on no shaft: wherever the shafts are, its direction holds.
        assert_eq!(
            p.next("T1", s, Target::LiquidHorizon, [50.0, 3.0, 0.0]),
            Placement::Repoint
        );
        // P has turned with its shaft since: the operator points again.
        assert_eq!(
            p.next("T1", s, Target::PTop, [50.0, 3.0, 0.0]),
            Placement::Point
        );
        // The other instrument is independent; a new station forgets what was read.
        assert_eq!(
            p.next("T2", StationId::S7, Target::MTop, [0.0; 3]),
            Placement::SetUp
        );
        assert_eq!(
            p.next("T1", StationId::S1, Target::TargetF, [0.0; 3]),
            Placement::SetUp
        );
        assert_eq!(
            p.next("T1", StationId::S6, Target::LiquidHorizon, [0.0; 3]),
            Placement::SetUp
        );
    }

    #[test]
    fn tasks_count_the_placement_the_relevels_and_a_manual_instruments_face_changes() {
        assert_eq!(operator_tasks(Placement::Stays, 1, false), 0);
        assert_eq!(operator_tasks(Placement::Repoint, 2, false), 1);
        assert_eq!(operator_tasks(Placement::SetUp, 3, false), 3);
        assert_eq!(operator_tasks(Placement::Point, 0, false), 1);
        assert_eq!(operator_tasks(Placement::Stays, 1, true), 1);
        assert_eq!(operator_tasks(Placement::SetUp, 2, true), 4);
    }

    #[test]
    fn a_manual_instrument_is_pointed_by_the_operator_every_time() {
        let mut p = Placements::with_manual(["T2".to_string()]);
        let s = StationId::S2;
        assert_eq!(p.next("T2", s, Target::C1PlusX, [0.0; 3]), Placement::SetUp);
        assert_eq!(
            p.next("T2", s, Target::Mutual(StationId::S1), [0.0; 3]),
            Placement::Point
        );
        assert_eq!(p.next("T2", s, Target::C1PlusX, [0.0; 3]), Placement::Point);
    }
}
