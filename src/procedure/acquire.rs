//! Acquisition: take the bench through the steps of docs/method/bench-layout.md §3 and collect every
//! sighting. Decisions during the run (the alignment loop) use the same reductions as the
//! evaluation afterwards.

use shaftcal_sim::bench::ShaftId;
use shaftcal_sim::model::rot::rad_to_as;

use super::bench::{Bench, BenchError, InsAlignment, StationId, Target};
use super::evaluate::evaluate;
use super::measure::{Measurement, Role, Step};
use super::reduce;
use super::requirements::Verdict;
use crate::config::BenchConfig;

/// The outcomes of the two alignment requirements (heading, level) on the measurements so far.
fn alignment_outcomes(cfg: &BenchConfig, ms: &[Measurement]) -> Vec<Verdict> {
    evaluate(cfg, ms, None)
        .requirements
        .iter()
        .filter(|r| r.id == "ins_heading_alignment" || r.id == "ins_level_alignment")
        .map(|r| r.outcome)
        .collect()
}

/// Progress as the run goes: for bars and the current-step line.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// A step starts; `positions` sightings are planned in it.
    StepStart {
        /// The step.
        step: Step,
        /// Planned sightings.
        positions: u64,
    },
    /// One sighting done.
    Sighted {
        /// The step.
        step: Step,
        /// What was sighted.
        what: String,
    },
    /// A step ended.
    StepEnd {
        /// The step.
        step: Step,
    },
    /// A message for the operator's log.
    Note(String),
}

/// Held-out positions of the verification (V3): azimuths 7.5° + 45° k.
pub fn held_out_azimuths_deg() -> Vec<f64> {
    (0..8).map(|k| 7.5 + 45.0 * k as f64).collect()
}

/// Held-out pitches of the verification (V3).
pub fn held_out_pitches_deg() -> Vec<f64> {
    vec![-75.0, -45.0, -15.0, 15.0, 45.0, 75.0]
}

/// The acquisition state: the measurements so far (kept whatever happens, so that an error or
/// an abort leaves everything measured in the record).
pub struct Acquisition<'a, B: Bench> {
    bench: &'a mut B,
    cfg: &'a BenchConfig,
    shafts_deg: [f64; 3],
    /// Every measurement taken, in order.
    pub measurements: Vec<Measurement>,
    on_progress: &'a mut dyn FnMut(&Progress, Option<&Measurement>),
}

impl<'a, B: Bench> Acquisition<'a, B> {
    /// Start an acquisition on `bench`.
    pub fn new(
        bench: &'a mut B,
        cfg: &'a BenchConfig,
        on_progress: &'a mut dyn FnMut(&Progress, Option<&Measurement>),
    ) -> Self {
        Acquisition {
            bench,
            cfg,
            shafts_deg: [0.0; 3],
            measurements: Vec::new(),
            on_progress,
        }
    }

    fn instrument(&self, station: StationId) -> String {
        self.cfg
            .stations
            .get(station.key())
            .cloned()
            .unwrap_or_default()
    }

    async fn shafts(&mut self, beta: f64, gamma: f64, theta: f64) -> Result<(), BenchError> {
        let want = [beta, gamma, theta];
        for (k, shaft) in [
            ShaftId::InsAzimuth,
            ShaftId::StarAzimuth,
            ShaftId::StarPitch,
        ]
        .into_iter()
        .enumerate()
        {
            if (self.shafts_deg[k] - want[k]).abs() > 1e-9 || self.measurements.is_empty() {
                self.shafts_deg[k] = self.bench.move_shaft(shaft, want[k]).await?;
            }
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    async fn sight(
        &mut self,
        step: Step,
        role: Role,
        station: StationId,
        target: Target,
        sets: u32,
        index: u32,
    ) -> Result<&Measurement, BenchError> {
        let pairs = self.bench.sight(station, target, sets).await?;
        let m = Measurement {
            step,
            role,
            station,
            instrument: self.instrument(station),
            target,
            shafts_deg: self.shafts_deg,
            index,
            pairs,
        };
        (self.on_progress)(
            &Progress::Sighted {
                step,
                what: format!("{} → {}", station.key(), target.describe()),
            },
            Some(&m),
        );
        self.measurements.push(m);
        Ok(self.measurements.last().expect("just pushed"))
    }

    async fn begin(&mut self, step: Step, positions: u64) -> Result<(), BenchError> {
        (self.on_progress)(&Progress::StepStart { step, positions }, None);
        self.bench.step_boundary(step.title()).await
    }

    async fn end(&mut self, step: Step) -> Result<(), BenchError> {
        (self.on_progress)(&Progress::StepEnd { step }, None);
        self.bench.step_boundary(step.title()).await
    }

    /// Steps 1–3. Returns the final alignment estimate and whether it was within tolerance.
    pub async fn alignment(&mut self) -> Result<(InsAlignment, bool), BenchError> {
        let sets = self.cfg.plan.sets;
        let attempts = self.cfg.plan.alignment_attempts;
        self.begin(Step::Alignment, 4 * u64::from(attempts)).await?;
        self.shafts(0.0, 0.0, 0.0).await?;
        let a_f = -self.cfg.fixtures.s1_centring_mm * 1e-3 / self.cfg.fixtures.target_f_distance_m;
        let mut last = None;
        for attempt in 1..=attempts {
            let f = self
                .sight(
                    Step::Alignment,
                    Role::AlignF(attempt),
                    StationId::S1,
                    Target::TargetF,
                    sets,
                    0,
                )
                .await?
                .reduced();
            let p = self
                .sight(
                    Step::Alignment,
                    Role::AlignP(attempt),
                    StationId::S1,
                    Target::PPlusX,
                    sets,
                    0,
                )
                .await?
                .reduced();
            let x = self
                .sight(
                    Step::Alignment,
                    Role::AlignC2x(attempt),
                    StationId::S3,
                    Target::C2PlusX,
                    sets,
                    0,
                )
                .await?
                .reduced();
            let y = self
                .sight(
                    Step::Alignment,
                    Role::AlignC2y(attempt),
                    StationId::S4,
                    Target::C2PlusY,
                    sets,
                    0,
                )
                .await?
                .reduced();
            let heading = reduce::ins_heading(&p, &f, a_f);
            let (pitch, roll) = reduce::ins_level(&x, &y);
            let est = InsAlignment {
                roll,
                pitch,
                heading,
            };
            // Accepted as the report will decide it: the alignment requirements under their
            // configured decision rule with this attempt's uncertainty. An attempt inside the
            // limit but within its guard band (INDETERMINATE) is adjusted again while attempts
            // remain, rather than left to end the run INDETERMINATE.
            let outcomes = alignment_outcomes(self.cfg, &self.measurements);
            let within = outcomes.iter().all(|o| *o == Verdict::Pass);
            (self.on_progress)(
                &Progress::Note(format!(
                    "alignment attempt {attempt}: heading {:+.1}\", pitch {:+.1}\", roll {:+.1}\" ({})",
                    rad_to_as(heading),
                    rad_to_as(pitch),
                    rad_to_as(roll),
                    if within {
                        "accepted"
                    } else if outcomes.contains(&Verdict::Fail) {
                        "out of tolerance"
                    } else {
                        "within tolerance but not with its uncertainty"
                    }
                )),
                None,
            );
            last = Some((est, within));
            if within {
                break;
            }
            if attempt < attempts {
                self.bench.adjust_ins(est).await?;
            }
        }
        self.end(Step::Alignment).await?;
        Ok(last.expect("at least one attempt"))
    }

    /// Steps 4 and 5 (or their repeat, V2).
    pub async fn offsets(&mut self, repeat: bool) -> Result<(), BenchError> {
        let sets = self.cfg.plan.sets;
        let (s4, s5) = if repeat {
            (Step::Repeat, Step::Repeat)
        } else {
            (Step::DeltaH, Step::LevelOffsets)
        };
        if !repeat {
            self.begin(s4, 4).await?;
        } else {
            self.begin(s4, 8).await?;
        }
        self.shafts(0.0, 0.0, 0.0).await?;
        self.sight(s4, Role::S1OnP, StationId::S1, Target::PPlusX, sets, 0)
            .await?;
        self.sight(
            s4,
            Role::S1OnS2,
            StationId::S1,
            Target::Mutual(StationId::S2),
            sets,
            0,
        )
        .await?;
        self.sight(s4, Role::S2OnC1, StationId::S2, Target::C1PlusX, sets, 0)
            .await?;
        self.sight(
            s4,
            Role::S2OnS1,
            StationId::S2,
            Target::Mutual(StationId::S1),
            sets,
            0,
        )
        .await?;
        if !repeat {
            self.end(s4).await?;
            self.begin(s5, 4).await?;
        }
        self.sight(s5, Role::ElevC2x, StationId::S3, Target::C2PlusX, sets, 0)
            .await?;
        self.sight(s5, Role::ElevC2y, StationId::S4, Target::C2PlusY, sets, 0)
            .await?;
        self.sight(s5, Role::ElevC1x, StationId::S2, Target::C1PlusX, sets, 0)
            .await?;
        self.sight(s5, Role::ElevC1y, StationId::S5, Target::C1PlusY, sets, 0)
            .await?;
        self.end(s5).await
    }

    /// Steps 6 and 7: an azimuth shaft swept over a full turn forward and back through its
    /// pentaprism, with liquid-horizon readings before and after, then the held-out positions.
    pub async fn azimuth_shaft(&mut self, step: Step) -> Result<(), BenchError> {
        let (station, target, shaft) = match step {
            Step::InsShaft => (StationId::S6, Target::PTop, 0),
            _ => (StationId::S7, Target::MTop, 1),
        };
        let plan = self.cfg.plan.azimuth_stations_deg();
        let held = held_out_azimuths_deg();
        self.begin(step, (plan.len() + held.len() + 2) as u64)
            .await?;
        self.shafts(0.0, 0.0, 0.0).await?;
        self.sight(
            step,
            Role::LiquidHorizon(0),
            station,
            Target::LiquidHorizon,
            1,
            0,
        )
        .await?;
        let at = |a: f64| {
            let mut s = [0.0; 3];
            s[shaft] = a;
            s
        };
        for (k, &a) in plan.iter().enumerate() {
            let s = at(a);
            self.shafts(s[0], s[1], s[2]).await?;
            self.sight(step, Role::Sweep(k as u32), station, target, 1, k as u32)
                .await?;
        }
        let n = plan.len() as u32;
        for (k, &a) in held.iter().enumerate() {
            let s = at(a);
            self.shafts(s[0], s[1], s[2]).await?;
            self.sight(
                step,
                Role::HeldOut(k as u32),
                station,
                target,
                1,
                n + k as u32,
            )
            .await?;
        }
        self.shafts(0.0, 0.0, 0.0).await?;
        self.sight(
            step,
            Role::LiquidHorizon(1),
            station,
            Target::LiquidHorizon,
            1,
            0,
        )
        .await?;
        self.end(step).await
    }

    /// Step 8a (γ = 0, S5) or 8b (γ = 180°, S5r): the pitch shaft swept from −80° to +80° and back
    /// with autocollimation on C1 +y, then the held-out pitches.
    pub async fn pitch_shaft(&mut self, step: Step) -> Result<(), BenchError> {
        let (station, gamma) = match step {
            Step::PitchShaft => (StationId::S5, 0.0),
            _ => (StationId::S5r, 180.0),
        };
        let plan = self.cfg.plan.pitch_stations_deg();
        let held = held_out_pitches_deg();
        self.begin(step, (plan.len() + held.len()) as u64).await?;
        for (k, &t) in plan.iter().enumerate() {
            self.shafts(0.0, gamma, t).await?;
            self.sight(
                step,
                Role::Sweep(k as u32),
                station,
                Target::C1PlusY,
                1,
                k as u32,
            )
            .await?;
        }
        let n = plan.len() as u32;
        for (k, &t) in held.iter().enumerate() {
            self.shafts(0.0, gamma, t).await?;
            self.sight(
                step,
                Role::HeldOut(k as u32),
                station,
                Target::C1PlusY,
                1,
                n + k as u32,
            )
            .await?;
        }
        self.shafts(0.0, 0.0, 0.0).await?;
        self.end(step).await
    }

    /// V1: re-read P +x, C1 +x and C1 +y at zero.
    pub async fn return_to_zero(&mut self) -> Result<(), BenchError> {
        let sets = self.cfg.plan.sets;
        self.begin(Step::ReturnToZero, 3).await?;
        self.shafts(0.0, 0.0, 0.0).await?;
        self.sight(
            Step::ReturnToZero,
            Role::S1OnP,
            StationId::S1,
            Target::PPlusX,
            sets,
            0,
        )
        .await?;
        self.sight(
            Step::ReturnToZero,
            Role::ElevC1x,
            StationId::S2,
            Target::C1PlusX,
            sets,
            0,
        )
        .await?;
        self.sight(
            Step::ReturnToZero,
            Role::ElevC1y,
            StationId::S5,
            Target::C1PlusY,
            sets,
            0,
        )
        .await?;
        self.end(Step::ReturnToZero).await
    }

    /// The whole acquisition, in the order of docs/method/bench-layout.md §3.
    pub async fn run_all(&mut self) -> Result<(), BenchError> {
        self.alignment().await?;
        self.offsets(false).await?;
        self.azimuth_shaft(Step::InsShaft).await?;
        self.azimuth_shaft(Step::StarShaft).await?;
        self.pitch_shaft(Step::PitchShaft).await?;
        if self.cfg.plan.pitch_reversal {
            self.pitch_shaft(Step::PitchReversal).await?;
        }
        self.return_to_zero().await?;
        self.offsets(true).await?;
        self.shafts(0.0, 0.0, 0.0).await
    }
}
