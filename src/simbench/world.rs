//! The simulated bench's world: its truth, the instruments' own errors, the station set-ups and
//! the simulated operator, built from the `[sim]` table of a bench configuration. Both the direct
//! simulation and the hardware-in-the-loop simulation (real protocols over pseudo-terminals) use
//! it, so the two see the same bench.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use shaftcal_sim::geocom::SimTheodolite;
use shaftcal_sim::model::rot::as_to_rad;
use shaftcal_sim::theodolite::{BenchTruth, InstrumentErrors, Mirror, Pentaprism, Sighting};

use crate::config::{BenchConfig, SimConfig, SimTruth};
use crate::procedure::bench::{InsAlignment, StationId, Target};

/// Station positions in L, metres (docs/method/bench-layout.md §1.3; z down).
pub fn station_position(s: StationId) -> Vector3<f64> {
    match s {
        StationId::S1 => Vector3::new(1.5, 0.0, -0.30),
        StationId::S2 => Vector3::new(6.0, 1.15, -0.80),
        StationId::S3 => Vector3::new(1.2, 0.2, -0.45),
        StationId::S4 => Vector3::new(0.15, 2.0, -0.45),
        StationId::S5 => Vector3::new(-1.0, 2.5, -0.80),
        StationId::S5r => Vector3::new(-1.0, -1.0, -0.80),
        StationId::S6 => Vector3::new(-0.5, 0.0, -0.60),
        StationId::S7 => Vector3::new(-1.6, 0.9, -1.20),
    }
}

/// The simulated bench's state.
#[derive(Debug)]
pub struct World {
    /// The truth.
    pub truth: BenchTruth,
    /// Each instrument's own errors (circle zero and tilt set per set-up).
    pub instruments: BTreeMap<String, InstrumentErrors>,
    /// Where each instrument stands now.
    pub placed: BTreeMap<String, StationId>,
    /// 1-sigma of the residual standing-axis tilt per set-up, rad.
    residual_tilt: f64,
    operator_sigma: f64,
    target_f: Vector3<f64>,
    s1_offset: f64,
    rng: ChaCha8Rng,
}

fn normal(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    if sigma > 0.0 {
        Normal::new(0.0, sigma).map_or(0.0, |n| n.sample(rng))
    } else {
        0.0
    }
}

impl World {
    /// Build the world of `cfg` (which must have a `[sim]` table).
    pub fn new(cfg: &BenchConfig) -> Self {
        let sim = cfg.sim.clone().unwrap_or_default();
        let mut rng = ChaCha8Rng::seed_from_u64(sim.seed);
        let truth = bench_truth(
            &sim.truth,
            cfg.fixtures.mirror_m_as,
            cfg.fixtures.c1_squareness_as,
        );
        let instruments = cfg
            .theodolites
            .keys()
            .map(|name| (name.clone(), draw_instrument(&sim, &mut rng)))
            .collect();
        let s1 = station_position(StationId::S1);
        let centring = cfg.fixtures.s1_centring_mm * 1e-3;
        // S1 is offset to starboard by the centring error; F stays on the fore-aft line.
        let target_f = Vector3::new(s1.x + cfg.fixtures.target_f_distance_m, 0.0, s1.z);
        World {
            truth,
            instruments,
            placed: BTreeMap::new(),
            residual_tilt: as_to_rad(sim.instrument.residual_tilt_as),
            operator_sigma: as_to_rad(sim.operator_sigma_as),
            target_f,
            s1_offset: centring,
            rng,
        }
    }

    /// The instrument `name` is set up at `station` (if it stands elsewhere) or re-levelled:
    /// a new set-up draws a new circle zero and standing-axis tilt, a re-level a new tilt only.
    /// Returns its errors for this set-up.
    pub fn set_up(&mut self, name: &str, station: StationId, relevel: bool) -> InstrumentErrors {
        let moved = self.placed.get(name) != Some(&station);
        let residual = self.residual_tilt;
        let e = self.instruments.entry(name.to_string()).or_default();
        if moved {
            e.circle_zero = self.rng.random_range(0.0..std::f64::consts::TAU);
        }
        if moved || relevel {
            e.residual_tilt = [
                normal(&mut self.rng, residual),
                normal(&mut self.rng, residual),
            ];
        }
        self.placed.insert(name.to_string(), station);
        e.clone()
    }

    /// What `station` sees when set on `target`.
    pub fn sighting(&self, station: StationId, target: Target) -> Sighting {
        let t = self.truth.clone();
        let prism = Pentaprism::default();
        let here = if station == StationId::S1 {
            station_position(StationId::S1) + Vector3::new(0.0, self.s1_offset, 0.0)
        } else {
            station_position(station)
        };
        match target {
            Target::TargetF => Sighting::point(here, self.target_f),
            Target::PPlusX => Sighting::autocollimation(t, Mirror::PPlusX),
            Target::C2PlusX => Sighting::autocollimation(t, Mirror::C2PlusX),
            Target::C2PlusY => Sighting::autocollimation(t, Mirror::C2PlusY),
            Target::C1PlusX => Sighting::autocollimation(t, Mirror::C1PlusX),
            Target::C1PlusY => Sighting::autocollimation(t, Mirror::C1PlusY),
            Target::PTop => Sighting::through_pentaprism(prism, t, Mirror::PTop),
            Target::MTop => Sighting::through_pentaprism(prism, t, Mirror::MTop),
            Target::LiquidHorizon => Sighting::through_pentaprism(prism, t, Mirror::LiquidHorizon),
            Target::Mutual(other) => Sighting::point(here, station_position(other)),
        }
    }

    /// Replace the truth (a controller of `sim serve` changed it); the sightings made from now
    /// on see it.
    pub fn set_truth(&mut self, truth: &SimTruth, mirror_m_as: [f64; 2], c1_squareness_as: f64) {
        self.truth = bench_truth(truth, mirror_m_as, c1_squareness_as);
    }

    /// The simulated operator takes out the measured INS misalignment, with a realistic residual.
    pub fn adjust_ins(&mut self, measured: InsAlignment) {
        let s = self.operator_sigma;
        let x = &mut self.truth.xi_ins;
        x[0] += -measured.roll + normal(&mut self.rng, s);
        x[1] += -measured.pitch + normal(&mut self.rng, s);
        x[2] += -measured.heading + normal(&mut self.rng, s);
    }

    /// A draw for noise on a reading (the direct simulation's instrument noise).
    pub fn gauss(&mut self, sigma: f64) -> f64 {
        normal(&mut self.rng, sigma)
    }
}

/// The bench truth of the `[sim.truth]` figures (arcsec; ΔH_z in degrees) and the fixtures.
fn bench_truth(t: &SimTruth, mirror_m_as: [f64; 2], c1_squareness_as: f64) -> BenchTruth {
    let a = |v: f64| as_to_rad(v);
    BenchTruth {
        xi_ins: t.ins_misalignment_as.map(a),
        c2_azimuth: 0.0,
        t_beta: t.eps_beta_as.map(a),
        mu_p: [0.0, 0.0],
        calib: [a(t.calib[0]), a(t.calib[1]), t.calib[2].to_radians()],
        t_gamma: t.eps_gamma_as.map(a),
        pitch: t.eps_theta_as.map(a),
        sigma_xy: a(c1_squareness_as),
        mu_m: mirror_m_as.map(a),
    }
}

/// Set a simulated instrument up with the errors of its new set-up and on `sighting`, as the
/// operator does (the telescope is turned onto the target).
pub fn apply_set_up(t: &SimTheodolite, errors: &InstrumentErrors, sighting: Option<Sighting>) {
    t.with(|d| {
        let cfg = d.config_mut();
        cfg.errors.circle_zero = errors.circle_zero;
        cfg.errors.residual_tilt = errors.residual_tilt;
        cfg.errors.collimation = errors.collimation;
        cfg.errors.tilt_axis = errors.tilt_axis;
        cfg.errors.vertical_index = errors.vertical_index;
        d.set_target(sighting);
    });
}

fn draw_instrument(sim: &SimConfig, rng: &mut ChaCha8Rng) -> InstrumentErrors {
    let i = &sim.instrument;
    InstrumentErrors {
        circle_zero: 0.0,
        collimation: normal(rng, as_to_rad(i.collimation_as)),
        tilt_axis: normal(rng, as_to_rad(i.tilt_axis_as)),
        vertical_index: normal(rng, as_to_rad(i.vertical_index_as)),
        residual_tilt: [0.0; 2],
        setup_tilt: [0.0; 2],
        sigma: as_to_rad(sim.noise_as),
        ..Default::default()
    }
}

/// What is in view from each station: every target the procedure of a configuration sights from
/// it (docs/method/bench-layout.md §1.3), so that the run can turn an instrument from one to
/// another.
#[derive(Debug, Clone, Default)]
pub struct InView(BTreeMap<StationId, Vec<Target>>);

impl InView {
    /// The targets in view in the procedure of `cfg`.
    pub fn of(cfg: &BenchConfig) -> Self {
        let mut view: BTreeMap<StationId, Vec<Target>> = BTreeMap::new();
        for p in crate::plan::actions::actions(cfg, 1) {
            if let crate::plan::actions::Action::Sight {
                station, target, ..
            } = p.action
            {
                let at = view.entry(station).or_default();
                if !at.contains(&target) {
                    at.push(target);
                }
            }
        }
        InView(view)
    }

    /// The targets in view from `station` other than `target`.
    pub fn others(
        &self,
        station: StationId,
        target: Option<Target>,
    ) -> impl Iterator<Item = Target> + '_ {
        self.0
            .get(&station)
            .into_iter()
            .flatten()
            .copied()
            .filter(move |&tg| Some(tg) != target)
    }
}

/// Set the simulated instrument `t` (named `name`) up at `station` as an operator leaves it: its
/// errors there (drawn anew at a new station or when re-levelled), set on `target`, and every
/// other target in view from the station in its scene (positioning onto one sets it on that one).
#[allow(clippy::too_many_arguments)] // the set-up as the operator does it
pub fn place(
    world: &mut World,
    view: &InView,
    t: &SimTheodolite,
    name: &str,
    station: StationId,
    target: Option<Target>,
    relevel: bool,
) {
    let errors = world.set_up(name, station, relevel);
    apply_set_up(t, &errors, target.map(|tg| world.sighting(station, tg)));
    let others = view
        .others(station, target)
        .map(|tg| world.sighting(station, tg))
        .collect();
    t.with(|d| d.set_scene(others));
}
