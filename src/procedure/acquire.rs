//! Acquisition: take the bench through the steps of docs/method/bench-layout.md §3 and collect every
//! sighting. Decisions during the run (the alignment loop) use the same reductions as the
//! evaluation afterwards.

use shaftcal_sim::bench::ShaftId;
use shaftcal_sim::model::rot::rad_to_as;

use super::bench::{Bench, BenchError, InsAlignment, StationId, StepRequest, Target};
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
        /// The attempt, 1-based (a step the operator repeats starts again as the next).
        attempt: u32,
        /// Planned sightings.
        positions: u64,
    },
    /// The operator asked to repeat or skip the step: what this attempt of it measured is set
    /// aside (a [`Progress::StepEnd`] follows).
    SetAside {
        /// The step.
        step: Step,
        /// The attempt set aside.
        attempt: u32,
        /// Repeat or skip.
        request: StepRequest,
        /// How many sightings were set aside.
        sightings: usize,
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

/// An attempt of a step the operator repeated or skipped, with what it had measured.
#[derive(Debug, Clone, PartialEq)]
pub struct SetAside {
    /// The step.
    pub step: Step,
    /// The attempt.
    pub attempt: u32,
    /// Repeat or skip.
    pub request: StepRequest,
    /// What it had measured (logged as measured; left out of the evaluation).
    pub measurements: Vec<Measurement>,
}

/// The steps a run takes, in the order of docs/method/bench-layout.md §3.
pub fn procedure_steps(cfg: &BenchConfig) -> Vec<Step> {
    Step::PROCEDURE
        .into_iter()
        .filter(|s| *s != Step::PitchReversal || cfg.plan.pitch_reversal)
        .collect()
}

/// The steps skipped in `set_aside` (a step repeated and then done is not among them).
pub fn skipped_steps(set_aside: &[SetAside]) -> Vec<Step> {
    set_aside
        .iter()
        .filter(|a| a.request == StepRequest::Skip)
        .map(|a| a.step)
        .collect()
}

/// The acquisition state: the measurements so far (kept whatever happens, so that an error or
/// an abort leaves everything measured in the record).
pub struct Acquisition<'a, B: Bench> {
    bench: &'a mut B,
    cfg: &'a BenchConfig,
    shafts_deg: [f64; 3],
    /// The attempt of the step under way.
    attempt: u32,
    /// Every measurement taken and kept, in order.
    pub measurements: Vec<Measurement>,
    /// The attempts of steps the operator repeated or skipped.
    pub set_aside: Vec<SetAside>,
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
            attempt: 1,
            measurements: Vec::new(),
            set_aside: Vec::new(),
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

    /// The shaft angles (β, γ, θ) the last moves reached, degrees.
    pub fn shafts_deg(&self) -> [f64; 3] {
        self.shafts_deg
    }

    /// Where the shafts are after moves made past the acquisition (the overlapped schedule).
    pub fn set_shafts_deg(&mut self, deg: [f64; 3]) {
        self.shafts_deg = deg;
    }

    /// The bench, shared, and what keeps the measurements: for actions run side by side.
    pub fn split(&mut self) -> (&B, Keeper<'_>) {
        (
            &*self.bench,
            Keeper {
                measurements: &mut self.measurements,
                on_progress: &mut *self.on_progress,
            },
        )
    }

    /// Set aside what attempt `attempt` of `step` measured from measurement `from` on, as the
    /// operator's `request` (or as cut short by it), and end the step.
    pub fn set_aside_attempt(
        &mut self,
        step: Step,
        attempt: u32,
        request: StepRequest,
        from: usize,
    ) {
        let tail = self
            .measurements
            .split_off(from.min(self.measurements.len()));
        let (measurements, kept): (Vec<Measurement>, Vec<Measurement>) = tail
            .into_iter()
            .partition(|m| m.step == step && m.attempt == attempt);
        self.measurements.extend(kept);
        (self.on_progress)(
            &Progress::SetAside {
                step,
                attempt,
                request,
                sightings: measurements.len(),
            },
            None,
        );
        (self.on_progress)(&Progress::StepEnd { step }, None);
        self.set_aside.push(SetAside {
            step,
            attempt,
            request,
            measurements,
        });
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
            attempt: self.attempt,
            pairs,
        };
        self.split().1.keep(m);
        Ok(self.measurements.last().expect("just pushed"))
    }

    async fn begin(&mut self, step: Step, positions: u64) -> Result<(), BenchError> {
        let attempt = self.attempt;
        (self.on_progress)(
            &Progress::StepStart {
                step,
                attempt,
                positions,
            },
            None,
        );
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

    /// The mutual sighting of step 4 (or of its repeat, V2): S1 on P +x and on S2, S2 on C1 +x
    /// and on S1, the shafts at zero.
    async fn mutual_sighting(&mut self, step: Step) -> Result<(), BenchError> {
        let sets = self.cfg.plan.sets;
        self.shafts(0.0, 0.0, 0.0).await?;
        self.sight(step, Role::S1OnP, StationId::S1, Target::PPlusX, sets, 0)
            .await?;
        self.sight(
            step,
            Role::S1OnS2,
            StationId::S1,
            Target::Mutual(StationId::S2),
            sets,
            0,
        )
        .await?;
        self.sight(step, Role::S2OnC1, StationId::S2, Target::C1PlusX, sets, 0)
            .await?;
        self.sight(
            step,
            Role::S2OnS1,
            StationId::S2,
            Target::Mutual(StationId::S1),
            sets,
            0,
        )
        .await?;
        Ok(())
    }

    /// The cube-normal elevations of step 5 (or of its repeat, V2).
    async fn cube_elevations(&mut self, step: Step) -> Result<(), BenchError> {
        let sets = self.cfg.plan.sets;
        self.sight(step, Role::ElevC2x, StationId::S3, Target::C2PlusX, sets, 0)
            .await?;
        self.sight(step, Role::ElevC2y, StationId::S4, Target::C2PlusY, sets, 0)
            .await?;
        self.sight(step, Role::ElevC1x, StationId::S2, Target::C1PlusX, sets, 0)
            .await?;
        self.sight(step, Role::ElevC1y, StationId::S5, Target::C1PlusY, sets, 0)
            .await?;
        Ok(())
    }

    /// Step 4, step 5, or both as their repeat (V2).
    pub async fn offsets(&mut self, step: Step) -> Result<(), BenchError> {
        match step {
            Step::DeltaH => {
                self.begin(step, 4).await?;
                self.mutual_sighting(step).await?;
            }
            Step::LevelOffsets => {
                self.begin(step, 4).await?;
                self.cube_elevations(step).await?;
            }
            _ => {
                self.begin(Step::Repeat, 8).await?;
                self.mutual_sighting(Step::Repeat).await?;
                self.cube_elevations(Step::Repeat).await?;
            }
        }
        self.end(step).await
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

    /// One attempt of `step`.
    async fn step_once(&mut self, step: Step) -> Result<(), BenchError> {
        match step {
            Step::Alignment => self.alignment().await.map(drop),
            Step::DeltaH | Step::LevelOffsets | Step::Repeat => self.offsets(step).await,
            Step::InsShaft | Step::StarShaft => self.azimuth_shaft(step).await,
            Step::PitchShaft | Step::PitchReversal => self.pitch_shaft(step).await,
            Step::ReturnToZero => self.return_to_zero().await,
            Step::AdHoc => Ok(()),
        }
    }

    /// `step`, again from its start each time the operator answers "repeat", or given up when
    /// they answer "skip"; what an attempt so ended measured is set aside (and stays in the log).
    pub async fn step(&mut self, step: Step) -> Result<(), BenchError> {
        self.step_from(step, 1).await
    }

    /// [`Acquisition::step`] from attempt `attempt` (earlier attempts were set aside).
    pub async fn step_from(&mut self, step: Step, attempt: u32) -> Result<(), BenchError> {
        self.attempt = attempt.max(1);
        loop {
            let kept = self.measurements.len();
            match self.step_once(step).await {
                Err(BenchError::StepInterrupted(request)) => {
                    let measurements = self.measurements.split_off(kept);
                    (self.on_progress)(
                        &Progress::SetAside {
                            step,
                            attempt: self.attempt,
                            request,
                            sightings: measurements.len(),
                        },
                        None,
                    );
                    self.set_aside.push(SetAside {
                        step,
                        attempt: self.attempt,
                        request,
                        measurements,
                    });
                    self.end(step).await?;
                    if request == StepRequest::Skip {
                        return Ok(());
                    }
                    self.attempt += 1;
                }
                r => return r,
            }
        }
    }

    /// The shafts back to zero, where a run ends.
    pub async fn home(&mut self) -> Result<(), BenchError> {
        self.shafts(0.0, 0.0, 0.0).await
    }

    /// The whole acquisition, in the order of docs/method/bench-layout.md §3.
    pub async fn run_all(&mut self) -> Result<(), BenchError> {
        for step in procedure_steps(self.cfg) {
            self.step(step).await?;
        }
        self.home().await
    }
}

/// Keeps the measurements of an acquisition and reports progress, apart from its bench.
pub struct Keeper<'a> {
    measurements: &'a mut Vec<Measurement>,
    on_progress: &'a mut dyn FnMut(&Progress, Option<&Measurement>),
}

impl Keeper<'_> {
    /// Keep `m`, reported as sighted.
    pub fn keep(&mut self, m: Measurement) {
        (self.on_progress)(
            &Progress::Sighted {
                step: m.step,
                what: format!("{} → {}", m.station.key(), m.target.describe()),
            },
            Some(&m),
        );
        self.measurements.push(m);
    }

    /// Report `p`.
    pub fn progress(&mut self, p: &Progress) {
        (self.on_progress)(p, None);
    }
}
