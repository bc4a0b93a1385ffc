//! The hardware-in-the-loop bench: the procedure's [`Bench`] over the real drivers — GeoCOM
//! clients on serial ports and the CiA 402 gimbal on CAN. With `backend = "sim"` the ports are
//! the pseudo-terminals of the simulated devices and the operator is simulated; with
//! `backend = "hardware"` they are the configured ports and the operator answers prompts.

use std::collections::BTreeMap;
use std::future::Future;
use std::sync::{Arc, Mutex, PoisonError};

use shaftcal_sim::bench::ShaftId;
use shaftcal_sim::geocom::SimTheodolite;
use tokio::io::{AsyncRead, AsyncWrite};

use super::world::World;
use crate::geocom::{Client, Exchange, InclineMode, NoOperator, TwoFace};
use crate::procedure::bench::{
    Bench, BenchError, FacePair, InsAlignment, StationError, StationId, Target,
};

/// The motion side of the bench: move a shaft and wait until it settles.
pub trait Motion {
    /// Move `shaft` to `deg` and wait until settled; the actual position, degrees.
    fn move_to(
        &mut self,
        shaft: ShaftId,
        deg: f64,
    ) -> impl Future<Output = Result<f64, BenchError>>;
}

/// A question to the person at the bench; `Ok` when they confirm, `Err(Aborted)` to stop. The
/// answer is awaited, so the run can cancel a pending question (a lost drive, a signal).
pub type Prompt =
    Box<dyn FnMut(String) -> futures::future::BoxFuture<'static, Result<(), BenchError>> + Send>;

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
}

/// The hardware-in-the-loop bench.
pub struct HilBench<T, M> {
    theodolites: BTreeMap<String, Client<T>>,
    stations: BTreeMap<String, String>,
    operator: Operator,
    motion: M,
    record: RecordSink,
    measuring: std::time::Duration,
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
        }
    }

    /// Wall time spent in two-face measurements (GeoCOM exchanges, face changes).
    pub fn measuring(&self) -> std::time::Duration {
        self.measuring
    }

    /// The motion side.
    pub fn motion(&self) -> &M {
        &self.motion
    }

    async fn place(
        &mut self,
        name: &str,
        station: StationId,
        target: Target,
        set: u32,
    ) -> Result<(), BenchError> {
        match &mut self.operator {
            Operator::Simulated { world, instruments } => {
                let mut w = world.lock().unwrap_or_else(PoisonError::into_inner);
                let errors = w.set_up(name, station, set > 0);
                let sighting = w.sighting(station, target);
                if let Some(t) = instruments.get(name) {
                    super::world::apply_set_up(t, &errors, Some(sighting));
                }
                Ok(())
            }
            Operator::Console(ask) => {
                let msg = if set == 0 {
                    format!(
                        "Set up {name} at station {} and set it on {}; press Enter when ready.",
                        station.key(),
                        target.describe()
                    )
                } else {
                    format!(
                        "Re-level {name} at {} and set it on {} again; press Enter.",
                        station.key(),
                        target.describe()
                    )
                };
                (self.record)(BenchRecord::Operator(msg.clone()))?;
                ask(msg).await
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
        for set in 0..sets.max(1) {
            self.place(&name, station, target, set).await?;
            let client = self
                .theodolites
                .get_mut(&name)
                .ok_or_else(|| BenchError::station(&name, station, StationError::NotConnected))?;
            let t0 = std::time::Instant::now();
            let result = client
                .measure_two_face(InclineMode::Measure, &mut NoOperator)
                .await;
            self.measuring += t0.elapsed();
            self.flush_exchanges(&name)?;
            let reading = result.map_err(|e| BenchError::Theodolite {
                instrument: name.clone(),
                station: station.key(),
                kind: e.stop_kind(),
                source: Box::new(e),
            })?;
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
        self.motion.move_to(shaft, deg).await
    }

    async fn adjust_ins(&mut self, measured: InsAlignment) -> Result<(), BenchError> {
        use shaftcal_sim::model::rot::rad_to_as;
        let msg = format!(
            "Adjust the INS case by roll {:+.1}\", pitch {:+.1}\", heading {:+.1}\" (take out the measured misalignment).",
            -rad_to_as(measured.roll),
            -rad_to_as(measured.pitch),
            -rad_to_as(measured.heading)
        );
        (self.record)(BenchRecord::Operator(msg.clone()))?;
        match &mut self.operator {
            Operator::Simulated { world, .. } => {
                world
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .adjust_ins(measured);
                Ok(())
            }
            Operator::Console(ask) => ask(format!("{msg} Press Enter when done.")).await,
        }
    }

    async fn step_boundary(&mut self, _step: &str) -> Result<(), BenchError> {
        let names: Vec<String> = self.theodolites.keys().cloned().collect();
        for n in names {
            self.flush_exchanges(&n)?;
        }
        Ok(())
    }
}
