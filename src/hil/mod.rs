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
    Bench, BenchError, FacePair, InsAlignment, SharedBench, StationError, StationId, Target,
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

/// The hardware-in-the-loop bench. Each instrument, the operator and the motion sit behind their
/// own lock, so that actions on different instruments and shafts can run at the same time (the
/// overlapped schedule drives it through [`SharedBench`]); the [`Bench`] methods are the same
/// actions one after the other.
pub struct HilBench<T, M> {
    theodolites: BTreeMap<String, tokio::sync::Mutex<Client<T>>>,
    stations: BTreeMap<String, String>,
    operator: tokio::sync::Mutex<Box<dyn Operator>>,
    motion: tokio::sync::Mutex<M>,
    record: std::sync::Mutex<RecordSink>,
    state: std::sync::Mutex<State>,
    planned: Option<u32>,
}

/// What the bench keeps track of between actions.
#[derive(Default)]
struct State {
    measuring: std::time::Duration,
    /// Where each instrument stands ([`Placements`]: the rule the plan counts by).
    placements: Placements,
    /// The commanded shaft angles (β, γ, θ), degrees.
    shafts: [f64; 3],
    /// The face-I direction (Hz, V) each instrument last read of each target, radians.
    directions: HashMap<(String, Target), (f64, f64)>,
    /// The step under way (of the [`Bench`] methods), for the prompts.
    step: String,
    /// Operator tasks asked so far.
    asked: u32,
}

fn locked<X>(m: &std::sync::Mutex<X>) -> std::sync::MutexGuard<'_, X> {
    // A panic elsewhere while it was held leaves nothing half-written worth refusing.
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl<T, M> HilBench<T, M>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    M: Motion + Send,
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
            theodolites: theodolites
                .into_iter()
                .map(|(n, c)| (n, tokio::sync::Mutex::new(c)))
                .collect(),
            stations,
            operator: tokio::sync::Mutex::new(operator),
            motion: tokio::sync::Mutex::new(motion),
            record: std::sync::Mutex::new(record),
            state: std::sync::Mutex::new(State::default()),
            planned: None,
        }
    }

    /// The number of operator tasks the plan counts on (`plan::actions::operator_prompts`),
    /// shown as "k of N" in every prompt; `park_deg` are the shafts' starting angles (β, γ, θ).
    pub fn with_plan(mut self, planned: u32, park_deg: [f64; 3]) -> Self {
        self.planned = Some(planned);
        locked(&self.state).shafts = park_deg;
        self
    }

    /// Which instruments are manual ([`Placements::with_manual`]); their clients are told so.
    pub fn with_placements(mut self, placements: Placements) -> Self {
        for (name, c) in &mut self.theodolites {
            if placements.is_manual(name) {
                c.get_mut().assume_manual();
            }
        }
        locked(&self.state).placements = placements;
        self
    }

    /// Wall time spent in two-face measurements (GeoCOM exchanges, face changes).
    pub fn measuring(&self) -> std::time::Duration {
        locked(&self.state).measuring
    }

    /// `f` of the motion side; `None` while a move holds it.
    pub fn with_motion<R>(&self, f: impl FnOnce(&M) -> R) -> Option<R> {
        self.motion.try_lock().ok().map(|m| f(&m))
    }

    fn record(&self, r: BenchRecord) -> Result<(), BenchError> {
        (locked(&self.record))(r)
    }

    /// Ask the operator for `task` during `step`, recorded in the log with the answer. One task
    /// at a time: a second waits until the first is answered.
    async fn perform(&self, step: &str, task: Task<'_>) -> Result<(), BenchError> {
        let mut operator = self.operator.lock().await;
        let (number, msg) = {
            let mut st = locked(&self.state);
            let heading = task_heading(&mut st.asked, self.planned, step);
            (st.asked, format!("{heading}{}.", describe(task)))
        };
        self.record(BenchRecord::Operator(msg.clone()))?;
        let answer = operator.perform(number, task, msg).await?;
        drop(operator);
        if let (
            Answer::Repeat | Answer::Skip,
            Task::SetUp { instrument, .. }
            | Task::Point { instrument, .. }
            | Task::Relevel { instrument, .. },
        ) = (answer, task)
        {
            // Not set up as asked: the step's next sighting with it asks for its set-up again.
            locked(&self.state).placements.forget(instrument);
        }
        self.record(BenchRecord::Answer(answer))?;
        match answer.request() {
            None => Ok(()),
            Some(r) => Err(BenchError::StepInterrupted(r)),
        }
    }

    fn instrument(&self, station: StationId) -> Result<String, BenchError> {
        self.stations
            .get(station.key())
            .cloned()
            .ok_or_else(|| BenchError::station("", station, StationError::NotAssigned))
    }

    fn client(
        &self,
        name: &str,
        station: StationId,
    ) -> Result<&tokio::sync::Mutex<Client<T>>, BenchError> {
        self.theodolites
            .get(name)
            .ok_or_else(|| BenchError::station(name, station, StationError::NotConnected))
    }

    /// Turn an instrument, still at its station, back onto a target it read there before
    /// (GeoCOM positioning onto the direction it read).
    async fn repoint(
        &self,
        step: &str,
        name: &str,
        station: StationId,
        target: Target,
    ) -> Result<(), BenchError> {
        let known = locked(&self.state)
            .directions
            .get(&(name.to_string(), target))
            .copied();
        let Some((hz, v)) = known else {
            return self
                .perform(
                    step,
                    Task::Point {
                        instrument: name,
                        station,
                        target,
                    },
                )
                .await;
        };
        let mut client = self.client(name, station)?.lock().await;
        let r = client.position(hz, v).await;
        self.flush_exchanges(name, &mut client)?;
        r.map_err(|e| BenchError::Theodolite {
            instrument: name.to_string(),
            station: station.key(),
            kind: e.stop_kind(),
            source: Box::new(e),
        })
    }

    fn flush_exchanges(&self, name: &str, client: &mut Client<T>) -> Result<(), BenchError> {
        let (exchanges, _dropped) = client.take_exchanges();
        if !exchanges.is_empty() {
            self.record(BenchRecord::Exchanges {
                instrument: name.to_string(),
                exchanges,
            })?;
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

/// The person who turns a manual instrument to its other face in a two-face measurement: a task
/// like the others (counted, recorded, asked of the operator).
struct FaceTurner<'a, T, M> {
    bench: &'a HilBench<T, M>,
    step: &'a str,
    instrument: &'a str,
    target: Target,
    /// Why the operator did not turn it (aborted, or asked to repeat or skip the step): the
    /// driver only sees an operator error.
    stopped: Option<BenchError>,
}

impl<T, M> crate::geocom::Operator for FaceTurner<'_, T, M>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    M: Motion + Send,
{
    async fn turn_to_face(&mut self, face: Face) -> Result<(), OperatorError> {
        let task = Task::TurnFace {
            instrument: self.instrument,
            target: self.target,
            face,
        };
        match self.bench.perform(self.step, task).await {
            Ok(()) => Ok(()),
            Err(e) => {
                let err = OperatorError(e.to_string());
                self.stopped = Some(e);
                Err(err)
            }
        }
    }
}

impl<T, M> SharedBench for HilBench<T, M>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    M: Motion + Send,
{
    async fn place(
        &self,
        step: &str,
        station: StationId,
        target: Target,
        shafts_deg: [f64; 3],
    ) -> Result<(), BenchError> {
        let name = self.instrument(station)?;
        let placement = locked(&self.state)
            .placements
            .next(&name, station, target, shafts_deg);
        match placement {
            Placement::Stays => Ok(()),
            Placement::Repoint => self.repoint(step, &name, station, target).await,
            Placement::Point => {
                self.perform(
                    step,
                    Task::Point {
                        instrument: &name,
                        station,
                        target,
                    },
                )
                .await
            }
            Placement::SetUp => {
                self.perform(
                    step,
                    Task::SetUp {
                        instrument: &name,
                        station,
                        target,
                    },
                )
                .await
            }
        }
    }

    async fn read(
        &self,
        step: &str,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> Result<Vec<FacePair>, BenchError> {
        let name = self.instrument(station)?;
        let mut pairs = Vec::new();
        let sets = sets.max(1);
        for set in 0..sets {
            if set > 0 {
                self.perform(
                    step,
                    Task::Relevel {
                        instrument: &name,
                        station,
                        target,
                        set,
                        sets,
                    },
                )
                .await?;
            }
            let mut client = self.client(&name, station)?.lock().await;
            let t0 = tokio::time::Instant::now();
            let mut turner = FaceTurner {
                bench: self,
                step,
                instrument: &name,
                target,
                stopped: None,
            };
            let result = client
                .measure_two_face(InclineMode::Measure, &mut turner)
                .await;
            if let Some(e) = turner.stopped {
                if matches!(e, BenchError::StepInterrupted(_)) {
                    locked(&self.state).placements.forget(&name);
                }
                self.flush_exchanges(&name, &mut client)?;
                return Err(e);
            }
            locked(&self.state).measuring += t0.elapsed();
            self.flush_exchanges(&name, &mut client)?;
            drop(client);
            let reading = result.map_err(|e| BenchError::Theodolite {
                instrument: name.clone(),
                station: station.key(),
                kind: e.stop_kind(),
                source: Box::new(e),
            })?;
            if set == 0 {
                locked(&self.state).directions.insert(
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
            self.record(BenchRecord::TwoFace {
                instrument: name.clone(),
                station,
                target,
                reading,
            })?;
        }
        Ok(pairs)
    }

    async fn move_shaft(&self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        let actual = self.motion.lock().await.move_to(shaft, deg).await?;
        locked(&self.state).shafts[shaft.index()] = deg;
        Ok(actual)
    }

    async fn flush(&self) -> Result<(), BenchError> {
        for (name, client) in &self.theodolites {
            let mut c = client.lock().await;
            self.flush_exchanges(name, &mut c)?;
        }
        Ok(())
    }
}

impl<T, M> Bench for HilBench<T, M>
where
    T: AsyncRead + AsyncWrite + Unpin + Send,
    M: Motion + Send,
{
    async fn sight(
        &mut self,
        station: StationId,
        target: Target,
        sets: u32,
    ) -> Result<Vec<FacePair>, BenchError> {
        let (step, shafts) = {
            let st = locked(&self.state);
            (st.step.clone(), st.shafts)
        };
        self.place(&step, station, target, shafts).await?;
        self.read(&step, station, target, sets).await
    }

    async fn move_shaft(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        SharedBench::move_shaft(self, shaft, deg).await
    }

    async fn adjust_ins(&mut self, measured: InsAlignment) -> Result<(), BenchError> {
        let step = locked(&self.state).step.clone();
        self.perform(&step, Task::AdjustIns(measured)).await
    }

    async fn step_boundary(&mut self, step: &str) -> Result<(), BenchError> {
        locked(&self.state).step = step.to_string();
        self.flush().await
    }
}
