//! The hardware-in-the-loop bench: the procedure's [`Bench`] over the drivers — GeoCOM clients
//! on serial ports and the CiA 402 gimbal on CAN — and an [`Operator`] for what a person does.
//! It is the same for both backends: with `backend = "hardware"` the ports are the configured ones
//! and the operator answers on the console; with `backend = "sim"` the ports are the simulated
//! devices' and the operator is simulated (`simbench::operator`).

pub mod operator;

use std::collections::{BTreeMap, HashMap};
use std::future::Future;

use shaftcal_sim::bench::ShaftId;
use tokio::io::{AsyncRead, AsyncWrite};

pub use self::operator::{Answer, Operator, Task};
use crate::geocom::{Client, Exchange, Face, InclineMode, OperatorError, TwoFace};
use crate::procedure::bench::{
    Bench, BenchError, FacePair, InsAlignment, StationError, StationId, Target,
};
use crate::procedure::setups::{Placement, Placements};

/// The motion side of the bench: move a shaft and wait until it settles.
pub trait Motion {
    /// Move `shaft` to `deg` and wait until settled; the actual position, degrees.
    fn move_to(
        &mut self,
        shaft: ShaftId,
        deg: f64,
    ) -> impl Future<Output = Result<f64, BenchError>>;
}

/// Where the bench sends what it records.
pub type RecordSink = Box<dyn FnMut(BenchRecord) -> Result<(), BenchError> + Send>;

/// What the bench hands to the recorder as it goes.
#[derive(Debug, Clone)]
pub enum BenchRecord {
    /// GeoCOM exchanges of an instrument.
    Exchanges {
        /// Instrument name.
        instrument: String,
        /// The exchanges since the last record.
        exchanges: Vec<Exchange>,
    },
    /// A two-face measurement.
    TwoFace {
        /// Instrument name.
        instrument: String,
        /// Station.
        station: StationId,
        /// Target.
        target: Target,
        /// The readings.
        reading: TwoFace,
    },
    /// An operator prompt or action.
    Operator(String),
    /// The operator's answer to the last prompt.
    Answer(Answer),
}

/// The hardware-in-the-loop bench.
pub struct HilBench<T, M> {
    theodolites: BTreeMap<String, Client<T>>,
    stations: BTreeMap<String, String>,
    operator: Box<dyn Operator>,
    motion: M,
    record: RecordSink,
    measuring: std::time::Duration,
    /// Where each instrument stands ([`Placements`]: the rule the plan counts by).
    placements: Placements,
    /// The commanded shaft angles (β, γ, θ), degrees.
    shafts: [f64; 3],
    /// The face-I direction (Hz, V) each instrument last read of each target, radians.
    directions: HashMap<(String, Target), (f64, f64)>,
    /// The step under way, for the prompts.
    step: String,
    /// Operator tasks asked so far, and how many the plan counts on.
    asked: u32,
    planned: Option<u32>,
}

impl<T, M> HilBench<T, M>
where
    T: AsyncRead + AsyncWrite + Unpin,
    M: Motion,
{
    /// A bench from connected clients, the station assignment, the operator and the motion.
    pub fn new(
        theodolites: BTreeMap<String, Client<T>>,
        stations: BTreeMap<String, String>,
        operator: Box<dyn Operator>,
        motion: M,
        record: RecordSink,
    ) -> Self {
        HilBench {
            theodolites,
            stations,
            operator,
            motion,
            record,
            measuring: std::time::Duration::ZERO,
            placements: Placements::default(),
            shafts: [0.0; 3],
            directions: HashMap::new(),
            step: String::new(),
            asked: 0,
            planned: None,
        }
    }

    /// The number of operator tasks the plan counts on (`plan::actions::operator_prompts`),
    /// shown as "k of N" in every prompt; `park_deg` are the shafts' starting angles (β, γ, θ).
    pub fn with_plan(mut self, planned: u32, park_deg: [f64; 3]) -> Self {
        self.planned = Some(planned);
        self.shafts = park_deg;
        self
    }

    /// Which instruments are manual ([`Placements::with_manual`]); their clients are told so.
    pub fn with_placements(mut self, placements: Placements) -> Self {
        for (name, c) in &mut self.theodolites {
            if placements.is_manual(name) {
                c.assume_manual();
            }
        }
        self.placements = placements;
        self
    }

    fn task_heading(&mut self) -> String {
        task_heading(&mut self.asked, self.planned, &self.step)
    }

    /// Wall time spent in two-face measurements (GeoCOM exchanges, face changes).
    pub fn measuring(&self) -> std::time::Duration {
        self.measuring
    }

    /// The motion side.
    pub fn motion(&self) -> &M {
        &self.motion
    }

    /// Ask the operator for `task`, recorded in the log with the answer.
    async fn perform(&mut self, task: Task<'_>) -> Result<(), BenchError> {
        let msg = format!("{}{}.", self.task_heading(), describe(task));
        (self.record)(BenchRecord::Operator(msg.clone()))?;
        let answer = self.operator.perform(self.asked, task, msg).await?;
        if let (
            Answer::Repeat | Answer::Skip,
            Task::SetUp { instrument, .. }
            | Task::Point { instrument, .. }
            | Task::Relevel { instrument, .. },
        ) = (answer, task)
        {
            // Not set up as asked: the step's next sighting with it asks for its set-up again.
            self.placements.forget(instrument);
        }
        answered(&mut self.record, answer)
    }

    /// Turn an instrument, still at its station, back onto a target it read there before
    /// (GeoCOM positioning onto the direction it read).
    async fn repoint(
        &mut self,
        name: &str,
        station: StationId,
        target: Target,
    ) -> Result<(), BenchError> {
        let Some(&(hz, v)) = self.directions.get(&(name.to_string(), target)) else {
            return self
                .perform(Task::Point {
                    instrument: name,
                    station,
                    target,
                })
                .await;
        };
        let client = self
            .theodolites
            .get_mut(name)
            .ok_or_else(|| BenchError::station(name, station, StationError::NotConnected))?;
        let r = client.position(hz, v).await;
        self.flush_exchanges(name)?;
        r.map_err(|e| BenchError::Theodolite {
            instrument: name.to_string(),
            station: station.key(),
            kind: e.stop_kind(),
            source: Box::new(e),
        })
    }

    fn flush_exchanges(&mut self, name: &str) -> Result<(), BenchError> {
        if let Some(c) = self.theodolites.get_mut(name) {
            let (exchanges, _dropped) = c.take_exchanges();
            if !exchanges.is_empty() {
                (self.record)(BenchRecord::Exchanges {
                    instrument: name.to_string(),
                    exchanges,
                })?;
            }
        }
        Ok(())
    }
}

/// "6 INS azimuth shaft, operator task 3 of 41: " (or "3 (41 planned)" past the plan), counting
/// the task in `asked`.
fn task_heading(asked: &mut u32, planned: Option<u32>, step: &str) -> String {
    *asked += 1;
    let k = *asked;
    let count = match planned {
        Some(n) if k <= n => format!("{k} of {n}"),
        Some(n) => format!("{k} ({n} planned)"),
        None => k.to_string(),
    };
    if step.is_empty() {
        format!("operator task {count}: ")
    } else {
        format!("{step}, operator task {count}: ")
    }
}

/// What the operator is asked to do, in words.
fn describe(task: Task<'_>) -> String {
    use shaftcal_sim::model::rot::rad_to_as;
    match task {
        Task::SetUp {
            instrument,
            station,
            target,
        } => format!(
            "set up {instrument} at station {} and set it on {}",
            station.key(),
            target.describe()
        ),
        Task::Point {
            instrument,
            station,
            target,
        } => format!(
            "point {instrument} (at station {}) on {}",
            station.key(),
            target.describe()
        ),
        Task::Relevel {
            instrument,
            station,
            target,
            set,
            sets,
        } => format!(
            "re-level {instrument} at station {} and set it on {} again (set {} of {sets})",
            station.key(),
            target.describe(),
            set + 1
        ),
        Task::TurnFace {
            instrument,
            target,
            face,
        } => format!(
            "turn {instrument} to face {} and set it on {} again",
            match face {
                Face::I => "I",
                Face::II => "II",
            },
            target.describe()
        ),
        Task::AdjustIns(m) => format!(
            "adjust the INS case by roll {:+.1}\", pitch {:+.1}\", heading {:+.1}\" (take out the measured misalignment)",
            -rad_to_as(m.roll),
            -rad_to_as(m.pitch),
            -rad_to_as(m.heading)
        ),
    }
}

/// Record the operator's `answer`; an answer other than done interrupts the step.
fn answered(record: &mut RecordSink, answer: Answer) -> Result<(), BenchError> {
    record(BenchRecord::Answer(answer))?;
    match answer.request() {
        None => Ok(()),
        Some(r) => Err(BenchError::StepInterrupted(r)),
    }
}

/// The person who turns a manual instrument to its other face in a two-face measurement: a task
/// like the others (counted, recorded, asked of the operator).
struct FaceTurner<'a> {
    operator: &'a mut dyn Operator,
    record: &'a mut RecordSink,
    asked: &'a mut u32,
    planned: Option<u32>,
    step: &'a str,
    instrument: &'a str,
    target: Target,
    /// Why the operator did not turn it (aborted, or asked to repeat or skip the step): the
    /// driver only sees an operator error.
    stopped: Option<BenchError>,
}

impl crate::geocom::Operator for FaceTurner<'_> {
    async fn turn_to_face(&mut self, face: Face) -> Result<(), OperatorError> {
        let task = Task::TurnFace {
            instrument: self.instrument,
            target: self.target,
            face,
        };
        let msg = format!(
            "{}{}.",
            task_heading(self.asked, self.planned, self.step),
            describe(task)
        );
        let failed = |e: &BenchError| OperatorError(e.to_string());
        (self.record)(BenchRecord::Operator(msg.clone())).map_err(|e| failed(&e))?;
        let answer = self.operator.perform(*self.asked, task, msg).await;
        match answer.and_then(|a| answered(self.record, a)) {
            Ok(()) => Ok(()),
            Err(e) => {
                let err = failed(&e);
                self.stopped = Some(e);
                Err(err)
            }
        }
    }
}

impl<T, M> Bench for HilBench<T, M>
where
    T: AsyncRead + AsyncWrite + Unpin,
    M: Motion,
{
    async fn sight(
        &mut self,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> Result<Vec<FacePair>, BenchError> {
        let name = self
            .stations
            .get(station.key())
            .cloned()
            .ok_or_else(|| BenchError::station("", station, StationError::NotAssigned))?;
        let mut pairs = Vec::new();
        let sets = sets.max(1);
        let placement = self.placements.next(&name, station, target, self.shafts);
        for set in 0..sets {
            match (set, placement) {
                (0, Placement::Stays) => {}
                (0, Placement::Repoint) => self.repoint(&name, station, target).await?,
                (0, Placement::Point) => {
                    self.perform(Task::Point {
                        instrument: &name,
                        station,
                        target,
                    })
                    .await?
                }
                (0, Placement::SetUp) => {
                    self.perform(Task::SetUp {
                        instrument: &name,
                        station,
                        target,
                    })
                    .await?
                }
                _ => {
                    self.perform(Task::Relevel {
                        instrument: &name,
                        station,
                        target,
                        set,
                        sets,
                    })
                    .await?
                }
            }
            let client = self
                .theodolites
                .get_mut(&name)
                .ok_or_else(|| BenchError::station(&name, station, StationError::NotConnected))?;
            let t0 = tokio::time::Instant::now();
            let mut turner = FaceTurner {
                operator: self.operator.as_mut(),
                record: &mut self.record,
                asked: &mut self.asked,
                planned: self.planned,
                step: &self.step,
                instrument: &name,
                target,
                stopped: None,
            };
            let result = client
                .measure_two_face(InclineMode::Measure, &mut turner)
                .await;
            if let Some(e) = turner.stopped {
                if matches!(e, BenchError::StepInterrupted(_)) {
                    self.placements.forget(&name);
                }
                self.flush_exchanges(&name)?;
                return Err(e);
            }
            self.measuring += t0.elapsed();
            self.flush_exchanges(&name)?;
            let reading = result.map_err(|e| BenchError::Theodolite {
                instrument: name.clone(),
                station: station.key(),
                kind: e.stop_kind(),
                source: Box::new(e),
            })?;
            if set == 0 {
                self.directions.insert(
                    (name.clone(), target),
                    (reading.face_one.hz, reading.face_one.v),
                );
            }
            pairs.push(FacePair {
                hz1: reading.face_one.hz,
                v1: reading.face_one.v,
                hz2: reading.face_two.hz,
                v2: reading.face_two.v,
            });
            (self.record)(BenchRecord::TwoFace {
                instrument: name.clone(),
                station,
                target,
                reading,
            })?;
        }
        Ok(pairs)
    }

    async fn move_shaft(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        let actual = self.motion.move_to(shaft, deg).await?;
        self.shafts[shaft.index()] = deg;
        Ok(actual)
    }

    async fn adjust_ins(&mut self, measured: InsAlignment) -> Result<(), BenchError> {
        self.perform(Task::AdjustIns(measured)).await
    }

    async fn step_boundary(&mut self, step: &str) -> Result<(), BenchError> {
        self.step = step.to_string();
        let names: Vec<String> = self.theodolites.keys().cloned().collect();
        for n in names {
            self.flush_exchanges(&n)?;
        }
        Ok(())
    }
}
