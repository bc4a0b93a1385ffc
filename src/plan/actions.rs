//! The actions of a run in the order the acquisition (`procedure::acquire`) takes them: shaft
//! moves, instrument set-ups and pointings, sightings and the INS adjustment, grouped by step.
//! A pure function of the configuration; `tests/plan_direct.rs` checks it against the sightings
//! and moves a direct-simulation run actually makes.

use serde::Serialize;
use shaftcal_sim::bench::ShaftId;

use crate::config::BenchConfig;
use crate::procedure::acquire::{held_out_azimuths_deg, held_out_pitches_deg};
use crate::procedure::bench::{StationId, Target};
use crate::procedure::measure::{Role, Step};
pub use crate::procedure::setups::carriers;
use crate::procedure::setups::{Placement, Placements, operator_tasks};

/// One thing the bench does.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Action {
    /// A shaft moves and settles.
    Move {
        /// The shaft.
        shaft: ShaftId,
        /// From, degrees.
        from_deg: f64,
        /// To, degrees.
        to_deg: f64,
    },
    /// The operator sets an instrument up at a station (it stood elsewhere, or nowhere).
    SetUp {
        /// Instrument.
        instrument: String,
        /// Station.
        station: StationId,
        /// The target it is set on.
        target: Target,
    },
    /// The instrument, already at its station, turns onto another target.
    Point {
        /// Instrument.
        instrument: String,
        /// Station.
        station: StationId,
        /// The new target.
        target: Target,
        /// The operator points it (its first time on this target at this station, or a manual
        /// instrument); otherwise it turns back by itself onto the direction it read there.
        by_operator: bool,
    },
    /// Face pairs on a target (`sets` of them, re-levelled between sets).
    Sight {
        /// Role in the step.
        role: Role,
        /// Instrument.
        instrument: String,
        /// Station.
        station: StationId,
        /// Target.
        target: Target,
        /// Face pairs.
        sets: u32,
        /// Shaft angles (β, γ, θ) while reading, degrees.
        shafts_deg: [f64; 3],
    },
    /// The operator adjusts the INS case by the measured misalignment.
    AdjustIns,
}

/// An action within its step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Planned {
    /// The procedure step.
    pub step: Step,
    /// The action.
    pub action: Action,
}

/// Builds the action list the way `Acquisition` walks the bench.
struct Walker<'a> {
    cfg: &'a BenchConfig,
    shafts: [f64; 3],
    sighted: bool,
    placed: Placements,
    out: Vec<Planned>,
}

impl Walker<'_> {
    fn push(&mut self, step: Step, action: Action) {
        self.out.push(Planned { step, action });
    }

    fn shafts(&mut self, step: Step, want: [f64; 3]) {
        for (k, shaft) in ShaftId::ALL.into_iter().enumerate() {
            if (self.shafts[k] - want[k]).abs() > 1e-9 || !self.sighted {
                self.push(
                    step,
                    Action::Move {
                        shaft,
                        from_deg: self.shafts[k],
                        to_deg: want[k],
                    },
                );
                self.shafts[k] = want[k];
            }
        }
    }

    fn sight(&mut self, step: Step, role: Role, station: StationId, target: Target, sets: u32) {
        let instrument = self
            .cfg
            .stations
            .get(station.key())
            .cloned()
            .unwrap_or_default();
        match self.placed.next(&instrument, station, target, self.shafts) {
            Placement::Stays => {}
            p @ (Placement::Point | Placement::Repoint) => self.push(
                step,
                Action::Point {
                    instrument: instrument.clone(),
                    station,
                    target,
                    by_operator: p.needs_operator(),
                },
            ),
            Placement::SetUp => self.push(
                step,
                Action::SetUp {
                    instrument: instrument.clone(),
                    station,
                    target,
                },
            ),
        }
        self.push(
            step,
            Action::Sight {
                role,
                instrument,
                station,
                target,
                sets: sets.max(1),
                shafts_deg: self.shafts,
            },
        );
        self.sighted = true;
    }

    fn alignment(&mut self, attempts: u32) {
        let (step, sets) = (Step::Alignment, self.cfg.plan.sets);
        self.shafts(step, [0.0; 3]);
        for a in 1..=attempts {
            self.sight(step, Role::AlignF(a), StationId::S1, Target::TargetF, sets);
            self.sight(step, Role::AlignP(a), StationId::S1, Target::PPlusX, sets);
            self.sight(
                step,
                Role::AlignC2x(a),
                StationId::S3,
                Target::C2PlusX,
                sets,
            );
            self.sight(
                step,
                Role::AlignC2y(a),
                StationId::S4,
                Target::C2PlusY,
                sets,
            );
            if a < attempts {
                self.push(step, Action::AdjustIns);
            }
        }
    }

    fn offsets(&mut self, repeat: bool) {
        let sets = self.cfg.plan.sets;
        let (s4, s5) = if repeat {
            (Step::Repeat, Step::Repeat)
        } else {
            (Step::DeltaH, Step::LevelOffsets)
        };
        self.shafts(s4, [0.0; 3]);
        self.sight(s4, Role::S1OnP, StationId::S1, Target::PPlusX, sets);
        self.sight(
            s4,
            Role::S1OnS2,
            StationId::S1,
            Target::Mutual(StationId::S2),
            sets,
        );
        self.sight(s4, Role::S2OnC1, StationId::S2, Target::C1PlusX, sets);
        self.sight(
            s4,
            Role::S2OnS1,
            StationId::S2,
            Target::Mutual(StationId::S1),
            sets,
        );
        self.sight(s5, Role::ElevC2x, StationId::S3, Target::C2PlusX, sets);
        self.sight(s5, Role::ElevC2y, StationId::S4, Target::C2PlusY, sets);
        self.sight(s5, Role::ElevC1x, StationId::S2, Target::C1PlusX, sets);
        self.sight(s5, Role::ElevC1y, StationId::S5, Target::C1PlusY, sets);
    }

    fn azimuth_shaft(&mut self, step: Step) {
        let (station, target, shaft) = match step {
            Step::InsShaft => (StationId::S6, Target::PTop, 0),
            _ => (StationId::S7, Target::MTop, 1),
        };
        let at = |a: f64| {
            let mut s = [0.0; 3];
            s[shaft] = a;
            s
        };
        self.shafts(step, [0.0; 3]);
        self.sight(
            step,
            Role::LiquidHorizon(0),
            station,
            Target::LiquidHorizon,
            1,
        );
        for (k, a) in self.cfg.plan.azimuth_stations_deg().into_iter().enumerate() {
            self.shafts(step, at(a));
            self.sight(step, Role::Sweep(k as u32), station, target, 1);
        }
        for (k, a) in held_out_azimuths_deg().into_iter().enumerate() {
            self.shafts(step, at(a));
            self.sight(step, Role::HeldOut(k as u32), station, target, 1);
        }
        self.shafts(step, [0.0; 3]);
        self.sight(
            step,
            Role::LiquidHorizon(1),
            station,
            Target::LiquidHorizon,
            1,
        );
    }

    fn pitch_shaft(&mut self, step: Step) {
        let (station, gamma) = match step {
            Step::PitchShaft => (StationId::S5, 0.0),
            _ => (StationId::S5r, 180.0),
        };
        let positions = self.cfg.plan.pitch_stations_deg();
        let held = held_out_pitches_deg();
        for (k, t) in positions.into_iter().enumerate() {
            self.shafts(step, [0.0, gamma, t]);
            self.sight(step, Role::Sweep(k as u32), station, Target::C1PlusY, 1);
        }
        for (k, t) in held.into_iter().enumerate() {
            self.shafts(step, [0.0, gamma, t]);
            self.sight(step, Role::HeldOut(k as u32), station, Target::C1PlusY, 1);
        }
        self.shafts(step, [0.0; 3]);
    }

    fn return_to_zero(&mut self) {
        let (step, sets) = (Step::ReturnToZero, self.cfg.plan.sets);
        self.shafts(step, [0.0; 3]);
        self.sight(step, Role::S1OnP, StationId::S1, Target::PPlusX, sets);
        self.sight(step, Role::ElevC1x, StationId::S2, Target::C1PlusX, sets);
        self.sight(step, Role::ElevC1y, StationId::S5, Target::C1PlusY, sets);
    }
}

/// The actions of the whole run, in the order of `Acquisition::run_all`, with
/// `alignment_attempts` attempts of steps 1–3 (the run decides how many it needs; see
/// [`expected_alignment_attempts`]). The shafts start at their park positions.
pub fn actions(cfg: &BenchConfig, alignment_attempts: u32) -> Vec<Planned> {
    let a = &cfg.axes;
    let mut w = Walker {
        cfg,
        shafts: [
            a.ins_azimuth.park_deg,
            a.star_azimuth.park_deg,
            a.star_pitch.park_deg,
        ],
        sighted: false,
        placed: placements(cfg),
        out: Vec::new(),
    };
    w.alignment(alignment_attempts.clamp(1, cfg.plan.alignment_attempts.max(1)));
    w.offsets(false);
    w.azimuth_shaft(Step::InsShaft);
    w.azimuth_shaft(Step::StarShaft);
    w.pitch_shaft(Step::PitchShaft);
    if cfg.plan.pitch_reversal {
        w.pitch_shaft(Step::PitchReversal);
    }
    w.return_to_zero();
    w.offsets(true);
    w.shafts(Step::Repeat, [0.0; 3]);
    w.out
}

/// The configured instruments without motors (the operator turns them).
pub fn manual_instruments(cfg: &BenchConfig) -> impl Iterator<Item = String> + '_ {
    cfg.theodolites
        .iter()
        .filter(|(_, t)| !t.motorized)
        .map(|(n, _)| n.clone())
}

/// The placements of the configured instruments (which of them are manual).
pub fn placements(cfg: &BenchConfig) -> Placements {
    Placements::with_manual(manual_instruments(cfg))
}

/// How many times a run of these actions asks the operator for something: a set-up, a first
/// pointing at a station (later ones the instrument makes by itself, see
/// [`crate::procedure::setups`]), a re-levelling between sets, the INS adjustment. The run's
/// prompts say "k of N" with this N.
pub fn operator_prompts(cfg: &BenchConfig, actions: &[Planned]) -> u32 {
    let mut placed = placements(cfg);
    actions
        .iter()
        .map(|p| match &p.action {
            Action::Sight {
                instrument,
                station,
                target,
                sets,
                shafts_deg,
                ..
            } => operator_tasks(
                placed.next(instrument, *station, *target, *shafts_deg),
                *sets,
                placed.is_manual(instrument),
            ),
            Action::AdjustIns => 1,
            _ => 0,
        })
        .sum()
}

/// The alignment attempts a plan counts on: one to measure the case as mounted and one to
/// confirm it after the operator's adjustment (a unit mounted within tolerance needs one; a
/// poor adjustment needs more, up to `plan.alignment_attempts`).
pub fn expected_alignment_attempts(cfg: &BenchConfig) -> u32 {
    cfg.plan.alignment_attempts.min(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_of_the_default_plan() {
        let c = BenchConfig::default_bench();
        let acts = actions(&c, 2);
        let sights = acts
            .iter()
            .filter(|p| matches!(p.action, Action::Sight { .. }))
            .count();
        // 8 alignment + 4 + 4 + 2 × (48 + 8 + 2) + 2 × (34 + 6) + 3 + 8.
        assert_eq!(sights, 8 + 8 + 2 * 58 + 2 * 40 + 3 + 8);
        assert_eq!(
            acts.iter()
                .filter(|p| matches!(p.action, Action::AdjustIns))
                .count(),
            1
        );
        // Every sighting is preceded, for its instrument, by a set-up or pointing on its target.
        let mut at = std::collections::BTreeMap::new();
        for p in &acts {
            match &p.action {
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
                    at.insert(instrument.clone(), (*station, *target));
                }
                Action::Sight {
                    instrument,
                    station,
                    target,
                    ..
                } => assert_eq!(at.get(instrument), Some(&(*station, *target))),
                _ => {}
            }
        }
    }
}
