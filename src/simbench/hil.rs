//! The hardware-in-the-loop bench: the procedure's [`Bench`] over the real drivers — GeoCOM
//! clients on serial ports and the CiA 402 gimbal on CAN. With `backend = "sim"` the ports are
//! the pseudo-terminals of the simulated devices and the operator is simulated; with
//! `backend = "hardware"` they are the configured ports and the operator answers prompts.

use std::collections::{BTreeMap, HashMap};
use std::future::Future;
use std::sync::{Arc, Mutex, PoisonError};

use shaftcal_sim::bench::ShaftId;
use shaftcal_sim::geocom::SimTheodolite;
use tokio::io::{AsyncRead, AsyncWrite};

use super::world::World;
use crate::geocom::{Client, Exchange, Face, InclineMode, OperatorError, TwoFace};
use crate::procedure::bench::{
    Bench, BenchError, FacePair, InsAlignment, StationError, StationId, StepRequest, Target,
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

/// The operator's answer to a prompt (aborting is `Err(BenchError::Aborted)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// Done as asked: the run goes on.
    Done,
    /// Repeat the step from its start; what it measured so far is set aside.
    Repeat,
    /// Skip the step; what it measured so far is set aside, and the skip is recorded.
    Skip,
}

impl Answer {
    /// The answer as recorded: `done`, `repeat`, `skip`.
    pub fn as_str(self) -> &'static str {
        match self {
            Answer::Done => "done",
            Answer::Repeat => "repeat",
            Answer::Skip => "skip",
        }
    }

    /// What the acquisition is asked to do about the step, if anything.
    fn request(self) -> Option<StepRequest> {
        match self {
            Answer::Done => None,
            Answer::Repeat => Some(StepRequest::Repeat),
            Answer::Skip => Some(StepRequest::Skip),
        }
    }
}

impl From<StepRequest> for Answer {
    fn from(r: StepRequest) -> Self {
        match r {
            StepRequest::Repeat => Answer::Repeat,
            StepRequest::Skip => Answer::Skip,
        }
    }
}

/// A question to the person at the bench, answered with an [`Answer`] or `Err(Aborted)` to stop.
/// The answer is awaited, so the run can cancel a pending question (a lost drive, a signal).
pub type Prompt = Box<
    dyn FnMut(String) -> futures::future::BoxFuture<'static, Result<Answer, BenchError>> + Send,
>;

/// Where the bench sends what it records.
pub type RecordSink = Box<dyn FnMut(BenchRecord) -> Result<(), BenchError> + Send>;

/// Who sets the instruments up and adjusts the INS.
pub enum Operator {
    /// The simulated operator: places the simulated instruments and adjusts the simulated INS.
    Simulated {
        /// The simulated world.
        world: Arc<Mutex<World>>,
        /// The simulated instruments by name.
        instruments: BTreeMap<String, SimTheodolite>,
        /// Operator tasks (numbered as the prompts count them) the simulated operator answers
        /// with "repeat" or "skip" instead of doing them (`[sim.operator]`).
        requests: BTreeMap<u32, StepRequest>,
    },
    /// A person at the bench, asked on the console.
    Console(Prompt),
}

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
    operator: Operator,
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

/// Something the bench needs the operator for before a sighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Task {
    SetUp,
    Point,
    Relevel { set: u32, sets: u32 },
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
        operator: Operator,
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

    /// Ask the operator for `task` (the simulated operator does it), recorded in the log.
    async fn perform(
        &mut self,
        task: Task,
        name: &str,
        station: StationId,
        target: Target,
    ) -> Result<(), BenchError> {
        let what = match task {
            Task::SetUp => format!(
                "set up {name} at station {} and set it on {}",
                station.key(),
                target.describe()
            ),
            Task::Point => format!(
                "point {name} (at station {}) on {}",
                station.key(),
                target.describe()
            ),
            Task::Relevel { set, sets } => format!(
                "re-level {name} at station {} and set it on {} again (set {} of {sets})",
                station.key(),
                target.describe(),
                set + 1
            ),
        };
        let msg = format!("{}{what}.", self.task_heading());
        (self.record)(BenchRecord::Operator(msg.clone()))?;
        let answer = match &mut self.operator {
            Operator::Simulated {
                world,
                instruments,
                requests,
            } => match requests.get(&self.asked) {
                Some(&r) => r.into(),
                None => {
                    let relevel = matches!(task, Task::Relevel { .. });
                    place_simulated(world, instruments, name, station, target, relevel);
                    Answer::Done
                }
            },
            Operator::Console(ask) => ask(msg).await?,
        };
        if answer != Answer::Done {
            // Not set up as asked: the step's next sighting with it asks for its set-up again.
            self.placements.forget(name);
        }
        answered(&mut self.record, answer)
    }

    /// Turn an instrument, still at its station, back onto a target it read there before.
    async fn repoint(
        &mut self,
        name: &str,
        station: StationId,
        target: Target,
    ) -> Result<(), BenchError> {
        match &mut self.operator {
            Operator::Simulated {
                world, instruments, ..
            } => {
                // The simulated instrument is turned onto the target's sighting (the set-up,
                // unchanged, draws nothing).
                place_simulated(world, instruments, name, station, target, false);
                Ok(())
            }
            Operator::Console(_) => {
                let Some(&(hz, v)) = self.directions.get(&(name.to_string(), target)) else {
                    return self.perform(Task::Point, name, station, target).await;
                };
                let client = self.theodolites.get_mut(name).ok_or_else(|| {
                    BenchError::station(name, station, StationError::NotConnected)
                })?;
                let r = client.position(hz, v).await;
                self.flush_exchanges(name)?;
                r.map_err(|e| BenchError::Theodolite {
                    instrument: name.to_string(),
                    station: station.key(),
                    kind: e.stop_kind(),
                    source: Box::new(e),
                })
            }
        }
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

/// Record the operator's `answer`; an answer other than done interrupts the step.
fn answered(record: &mut RecordSink, answer: Answer) -> Result<(), BenchError> {
    record(BenchRecord::Answer(answer))?;
    match answer.request() {
        None => Ok(()),
        Some(r) => Err(BenchError::StepInterrupted(r)),
    }
}

/// The person who turns a manual instrument to its other face in a two-face measurement: a task
/// like the others (counted, recorded, asked on the console or done by the simulated operator).
struct FaceTurner<'a> {
    operator: &'a mut Operator,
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
        let msg = format!(
            "{}turn {} to face {} and set it on {} again.",
            task_heading(self.asked, self.planned, self.step),
            self.instrument,
            match face {
                Face::I => "I",
                Face::II => "II",
            },
            self.target.describe()
        );
        let failed = |e: &BenchError| OperatorError(e.to_string());
        (self.record)(BenchRecord::Operator(msg.clone())).map_err(|e| failed(&e))?;
        let answer = match self.operator {
            Operator::Simulated {
                instruments,
                requests,
                ..
            } => match requests.get(self.asked) {
                Some(&r) => Ok(r.into()),
                None => {
                    if let Some(t) = instruments.get(self.instrument) {
                        t.operator_change_face();
                    }
                    Ok(Answer::Done)
                }
            },
            Operator::Console(ask) => ask(msg).await,
        };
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

/// The simulated operator's set-up (or re-levelling) of `name` at `station` on `target`.
fn place_simulated(
    world: &Mutex<World>,
    instruments: &BTreeMap<String, SimTheodolite>,
    name: &str,
    station: StationId,
    target: Target,
    relevel: bool,
) {
    let mut w = world.lock().unwrap_or_else(PoisonError::into_inner);
    let errors = w.set_up(name, station, relevel);
    let sighting = w.sighting(station, target);
    if let Some(t) = instruments.get(name) {
        super::world::apply_set_up(t, &errors, Some(sighting));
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
                (0, Placement::Point) => self.perform(Task::Point, &name, station, target).await?,
                (0, Placement::SetUp) => self.perform(Task::SetUp, &name, station, target).await?,
                _ => {
                    self.perform(Task::Relevel { set, sets }, &name, station, target)
                        .await?
                }
            }
            let client = self
                .theodolites
                .get_mut(&name)
                .ok_or_else(|| BenchError::station(&name, station, StationError::NotConnected))?;
            let t0 = std::time::Instant::now();
            let mut turner = FaceTurner {
                operator: &mut self.operator,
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
        use shaftcal_sim::model::rot::rad_to_as;
        let msg = format!(
            "adjust the INS case by roll {:+.1}\", pitch {:+.1}\", heading {:+.1}\" (take out the measured misalignment).",
            -rad_to_as(measured.roll),
            -rad_to_as(measured.pitch),
            -rad_to_as(measured.heading)
        );
        let msg = format!("{}{msg}", self.task_heading());
        (self.record)(BenchRecord::Operator(msg.clone()))?;
        let answer = match &mut self.operator {
            Operator::Simulated {
                world, requests, ..
            } => match requests.get(&self.asked) {
                Some(&r) => r.into(),
                None => {
                    world
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .adjust_ins(measured);
                    Answer::Done
                }
            },
            Operator::Console(ask) => ask(msg).await?,
        };
        answered(&mut self.record, answer)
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
