//! The direct simulation: the procedure against the simulated bench's optics without protocols
//! or timing. It runs a whole calibration in milliseconds, which makes the statistical checks
//! (recovery over many seeds) affordable; the hardware-in-the-loop simulation runs the same
//! procedure over the real wire protocols.

use shaftcal_sim::bench::{ShaftAngles, ShaftId};
use shaftcal_sim::theodolite::{Face, observe};

use super::world::World;
use crate::config::BenchConfig;
use crate::procedure::bench::{
    Bench, BenchError, FacePair, InsAlignment, StationError, StationId, Target,
};

/// A bench made of the simulated world alone.
#[derive(Debug)]
pub struct DirectSim {
    /// The world.
    pub world: World,
    shafts: ShaftAngles,
    stations: std::collections::BTreeMap<String, String>,
}

impl DirectSim {
    /// The direct simulation of `cfg`.
    pub fn new(cfg: &BenchConfig) -> Self {
        DirectSim {
            world: World::new(cfg),
            shafts: ShaftAngles::default(),
            stations: cfg.stations.clone(),
        }
    }
}

impl Bench for DirectSim {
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
            .unwrap_or_default();
        let sighting = self.world.sighting(station, target);
        let mut pairs = Vec::new();
        for set in 0..sets.max(1) {
            let e = self.world.set_up(&name, station, set > 0);
            let d = sighting
                .direction(&self.shafts)
                .ok_or_else(|| BenchError::station(&name, station, StationError::NotInView))?;
            let mut read = |face| -> Result<(f64, f64), BenchError> {
                let (hz, v) = observe(&d, face, &e, e.residual_tilt)
                    .ok_or_else(|| BenchError::station(&name, station, StationError::AtZenith))?;
                let sz = e.sigma / v.sin().abs().max(1e-3);
                Ok((hz + self.world.gauss(sz), v + self.world.gauss(e.sigma)))
            };
            let (hz1, v1) = read(Face::I)?;
            let (hz2, v2) = read(Face::II)?;
            pairs.push(FacePair { hz1, v1, hz2, v2 });
        }
        Ok(pairs)
    }

    async fn move_shaft(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        self.shafts.set(shaft, deg.to_radians());
        Ok(deg)
    }

    async fn adjust_ins(&mut self, measured: InsAlignment) -> Result<(), BenchError> {
        self.world.adjust_ins(measured);
        Ok(())
    }

    async fn step_boundary(&mut self, _step: &str) -> Result<(), BenchError> {
        Ok(())
    }
}

/// The whole procedure on the direct simulation of `cfg`, evaluated: acquisition and evaluation
/// in one blocking call (the direct simulation never waits, so a plain executor runs it). Used by
/// the statistical tests and `examples/verdict_rates.rs`.
pub fn run_direct(cfg: &BenchConfig) -> Result<crate::procedure::evaluate::Evaluation, BenchError> {
    run_direct_measured(cfg).map(|(evaluation, _)| evaluation)
}

/// [`run_direct`] with the measurements it evaluated (`shaftcal model eval`'s `procedure`).
pub fn run_direct_measured(
    cfg: &BenchConfig,
) -> Result<
    (
        crate::procedure::evaluate::Evaluation,
        Vec<crate::procedure::measure::Measurement>,
    ),
    BenchError,
> {
    let mut bench = DirectSim::new(cfg);
    let mut progress = |_: &_, _: Option<&_>| {};
    let ms = futures::executor::block_on(async {
        let mut acq = crate::procedure::acquire::Acquisition::new(&mut bench, cfg, &mut progress);
        acq.run_all().await.map(|_| acq.measurements)
    })?;
    Ok((crate::procedure::evaluate::evaluate(cfg, &ms, None), ms))
}
