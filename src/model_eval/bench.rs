//! The bench functions of `shaftcal model eval` (docs/method/model-eval-bench.md): the
//! theodolite's observation model, the pentaprism and end-face mappings, each step's reduction,
//! the evaluation of recorded measurements and the whole procedure on a bench truth.
//!
//! Each function is a thin adapter from a case's `inputs` to the code the run itself uses
//! (`shaftcal_sim::theodolite`, `procedure::reduce`, `procedure::evaluate`,
//! `simbench::direct`), so that a cross-check against another implementation checks the run's
//! own arithmetic.

use serde::Deserialize;
use serde_json::{Value, json};
use shaftcal_sim::model::offsets::level_offsets;
use shaftcal_sim::model::rot::{as_to_rad, rad_to_as};
use shaftcal_sim::theodolite::{Face, InstrumentErrors, Pentaprism, observe, observe_first_order};

use super::inputs;
use crate::config::{BenchConfig, SimInstrument, SimTruth};
use crate::procedure::evaluate::{Evaluation, ShaftResult, evaluate};
use crate::procedure::measure::Measurement;
use crate::procedure::reduce::{self, Reduced};

/// The bench configuration a case uses when it gives none: the repository's default bench.
const DEFAULT_CONFIG: &str = include_str!("../../bench-configs/default.toml");

/// The most measurements of one `evaluate` case.
pub const MAX_MEASUREMENTS: usize = 10_000;
/// The most face pairs in all the measurements of one `evaluate` case.
pub const MAX_FACE_PAIRS: usize = 100_000;
/// The most face pairs the plan of one `procedure` case may take (the default bench plans 446,
/// about 0.1 s of computation in a release build).
pub const MAX_PROCEDURE_PAIRS: u64 = 5_000;

/// The functions of this module, in the order of the documentation.
pub const FUNCTIONS: [&str; 8] = [
    "theodolite_two_face",
    "two_face_reduction",
    "pentaprism",
    "end_face_reading",
    "ins_alignment",
    "offsets_reduction",
    "evaluate",
    "procedure",
];

/// Whether `function` answers with values that may be absent (`null`: a step not measured,
/// infinite degrees of freedom), so that its outputs are not checked for `null`s as numbers that
/// could not be computed (the evaluation reports those in `problems`).
pub fn answers_may_be_absent(function: &str) -> bool {
    matches!(function, "evaluate" | "procedure")
}

/// The work of one case of these functions, in the units of `MAX_WORK` (a whole procedure is
/// about a million model evaluations).
pub fn work(function: &str, inputs: Option<&Value>) -> Option<u64> {
    let len = |k: &str| {
        inputs
            .and_then(|i| i.get(k))
            .and_then(Value::as_array)
            .map_or(0, Vec::len) as u64
    };
    match function {
        // A whole default procedure (~0.1 s): at most ten of them in one document; the plan's
        // own size is bounded in the case.
        "procedure" => Some(20_000_000),
        // An evaluation (with V4's Monte Carlo) grows with the run's measurements: a whole run's
        // (~220 sightings) costs about as much as a procedure, so about ten of them.
        "evaluate" => Some(100_000 + len("measurements").saturating_mul(70_000)),
        f if FUNCTIONS.contains(&f) => Some(1),
        _ => None,
    }
}

/// Evaluate `function` if it is one of this module's; `None` otherwise.
pub fn eval(function: &str, case: &Value) -> Option<Result<Value, String>> {
    Some(match function {
        "theodolite_two_face" => two_face(case),
        "two_face_reduction" => two_face_reduction(case),
        "pentaprism" => pentaprism(case),
        "end_face_reading" => end_face_reading(case),
        "ins_alignment" => ins_alignment(case),
        "offsets_reduction" => offsets_reduction(case),
        "evaluate" => evaluate_case(case),
        "procedure" => procedure(case),
        _ => return None,
    })
}

/// A theodolite's own errors, arcsec (the circle zero in degrees); every key optional.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Instrument {
    circle_zero_deg: f64,
    collimation_as: f64,
    tilt_axis_as: f64,
    vertical_index_as: f64,
    standing_axis_tilt_as: [f64; 2],
}

impl Instrument {
    fn errors(&self) -> InstrumentErrors {
        InstrumentErrors {
            circle_zero: self.circle_zero_deg.to_radians(),
            collimation: as_to_rad(self.collimation_as),
            tilt_axis: as_to_rad(self.tilt_axis_as),
            vertical_index: as_to_rad(self.vertical_index_as),
            residual_tilt: self.standing_axis_tilt_as.map(as_to_rad),
            ..Default::default()
        }
    }
}

/// The unit line of sight in L (x fore, y starboard, z down) of an azimuth and an elevation.
fn direction(az: f64, el: f64) -> nalgebra::Vector3<f64> {
    nalgebra::Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
}

fn az_el(d: &nalgebra::Vector3<f64>) -> (f64, f64) {
    let d = d.normalize();
    (
        d.y.atan2(d.x).to_degrees(),
        (-d.z).clamp(-1.0, 1.0).asin().to_degrees(),
    )
}

fn reduced_json(r: &Reduced) -> Value {
    json!({
        "hz_deg": r.hz.to_degrees(),
        "zenith_deg": r.zenith.to_degrees(),
        "collimation_term_as": rad_to_as(r.collimation_term),
        "index_as": rad_to_as(r.index),
        "normal_elevation_as": rad_to_as(r.normal_elevation()),
    })
}

fn finite(name: &str, values: &[f64]) -> Result<(), String> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(format!("inputs.{name}: must be finite numbers"))
    }
}

fn two_face(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        az_deg: f64,
        el_deg: f64,
        #[serde(default)]
        instrument: Instrument,
    }
    let i: In = inputs(case)?;
    finite("az_deg/el_deg", &[i.az_deg, i.el_deg])?;
    if i.el_deg.abs() >= 90.0 {
        return Err(format!(
            "inputs.el_deg: is {}, the line of sight must be below the zenith and above the nadir (|el| < 90)",
            i.el_deg
        ));
    }
    let d = direction(i.az_deg.to_radians(), i.el_deg.to_radians());
    let e = i.instrument.errors();
    let w = e.residual_tilt;
    let read = |face| {
        observe(&d, face, &e, w).ok_or_else(|| {
            "inputs.el_deg: the telescope cannot reach this line of sight with these errors \
             (too close to the zenith or nadir)"
                .to_string()
        })
    };
    let (hz1, v1) = read(Face::I)?;
    let (hz2, v2) = read(Face::II)?;
    let (fh1, fv1) = observe_first_order(&d, Face::I, &e, w);
    let (fh2, fv2) = observe_first_order(&d, Face::II, &e, w);
    let face = |hz: f64, v: f64| json!({"hz_deg": hz.to_degrees(), "v_deg": v.to_degrees()});
    Ok(json!({
        "face_I": face(hz1, v1),
        "face_II": face(hz2, v2),
        "reduced": reduced_json(&Reduced::from_faces(hz1, v1, hz2, v2)),
        "first_order": {"face_I": face(fh1, fv1), "face_II": face(fh2, fv2)},
    }))
}

fn two_face_reduction(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Set {
        #[serde(rename = "hz_I_deg")]
        hz1: f64,
        #[serde(rename = "v_I_deg")]
        v1: f64,
        #[serde(rename = "hz_II_deg")]
        hz2: f64,
        #[serde(rename = "v_II_deg")]
        v2: f64,
    }
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        sets: Vec<Set>,
    }
    let i: In = inputs(case)?;
    if i.sets.is_empty() || i.sets.len() > super::MAX_READINGS {
        return Err(format!(
            "inputs.sets: {} sets, must be 1 … {}",
            i.sets.len(),
            super::MAX_READINGS
        ));
    }
    let sets: Vec<Reduced> = i
        .sets
        .iter()
        .map(|s| {
            Reduced::from_faces(
                s.hz1.to_radians(),
                s.v1.to_radians(),
                s.hz2.to_radians(),
                s.v2.to_radians(),
            )
        })
        .collect();
    let mean = Reduced::mean(&sets).ok_or("inputs.sets: no set")?;
    Ok(json!({
        "sets": sets.iter().map(reduced_json).collect::<Vec<_>>(),
        "mean": reduced_json(&mean),
    }))
}

fn pentaprism(case: &Value) -> Result<Value, String> {
    #[derive(Debug, Default, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Prism {
        deviation_as: f64,
        misorientation_as: [f64; 3],
    }
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        a_p_deg: f64,
        #[serde(default)]
        prism: Prism,
        normal_as: [f64; 2],
    }
    let i: In = inputs(case)?;
    finite(
        "a_p_deg/normal_as",
        &[i.a_p_deg, i.normal_as[0], i.normal_as[1]],
    )?;
    let a_p = i.a_p_deg.to_radians();
    let prism = Pentaprism {
        azimuth: a_p,
        deviation: as_to_rad(i.prism.deviation_as),
        misorientation: i.prism.misorientation_as.map(as_to_rad),
    };
    let u = i.normal_as.map(as_to_rad);
    let nu = nalgebra::Vector3::new(u[0].tan(), u[1].tan(), 1.0).normalize();
    let d = prism.line_of_sight(&nu);
    let (az, el) = az_el(&d);
    // The reading of that line of sight by an error-free instrument with its circle zeroed on
    // the prism's input azimuth, mapped back through the nominal prism.
    let r = Reduced {
        hz: az.to_radians().rem_euclid(std::f64::consts::TAU),
        zenith: std::f64::consts::FRAC_PI_2 - el.to_radians(),
        collimation_term: 0.0,
        index: 0.0,
    };
    let back = reduce::pentaprism_u(&r, a_p.rem_euclid(std::f64::consts::TAU), a_p);
    Ok(json!({
        "line_of_sight": {"az_deg": az, "el_deg": el},
        "u_nominal_as": back.map(rad_to_as),
    }))
}

fn end_face_reading(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        hz_deg: f64,
        zenith_deg: f64,
        hz_first_deg: f64,
    }
    let i: In = inputs(case)?;
    let r = Reduced {
        hz: i.hz_deg.to_radians(),
        zenith: i.zenith_deg.to_radians(),
        collimation_term: 0.0,
        index: 0.0,
    };
    Ok(json!({ "p_as": reduce::end_face_p(&r, i.hz_first_deg.to_radians()).map(rad_to_as) }))
}

fn ins_alignment(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        p_plus_x_hz_deg: f64,
        target_f_hz_deg: f64,
        #[serde(default)]
        a_f_as: f64,
        c2x_zenith_deg: f64,
        c2y_zenith_deg: f64,
    }
    let i: In = inputs(case)?;
    let r = |hz: f64, z: f64| Reduced {
        hz: hz.to_radians(),
        zenith: z.to_radians(),
        collimation_term: 0.0,
        index: 0.0,
    };
    let heading = reduce::ins_heading(
        &r(i.p_plus_x_hz_deg, 90.0),
        &r(i.target_f_hz_deg, 90.0),
        as_to_rad(i.a_f_as),
    );
    let (pitch, roll) = reduce::ins_level(&r(0.0, i.c2x_zenith_deg), &r(0.0, i.c2y_zenith_deg));
    Ok(json!({
        "heading_as": rad_to_as(heading),
        "pitch_as": rad_to_as(pitch),
        "roll_as": rad_to_as(roll),
    }))
}

fn offsets_reduction(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        #[serde(rename = "dH1_as")]
        dh1_as: f64,
        e_x_ins_as: f64,
        e_y_ins_as: f64,
        e_x_star_as: f64,
        e_y_star_as: f64,
        #[serde(default)]
        sigma_xy_as: f64,
    }
    let i: In = inputs(case)?;
    let o = reduce::offsets(
        as_to_rad(i.dh1_as),
        as_to_rad(i.e_x_ins_as),
        as_to_rad(i.e_y_ins_as),
        as_to_rad(i.e_x_star_as),
        as_to_rad(i.e_y_star_as),
        as_to_rad(i.sigma_xy_as),
    );
    let (fx, fy) = level_offsets(i.e_x_ins_as, i.e_x_star_as, i.e_y_ins_as, i.e_y_star_as);
    Ok(json!({
        "exact": {
            "rho_x_as": rad_to_as(o.rho_x),
            "rho_y_as": rad_to_as(o.rho_y),
            "dH_z_deg": o.dh_z.to_degrees(),
        },
        "first_order": {
            "rho_x_as": fx,
            "rho_y_as": fy,
            "dH_z_deg": -i.dh1_as / 3600.0,
        },
    }))
}

/// A bench configuration given as TOML text in the case (`inputs.config`), or the default bench.
fn config(text: Option<&str>) -> Result<BenchConfig, String> {
    let (text, name) = match text {
        Some(t) => (t, "inputs.config"),
        None => (DEFAULT_CONFIG, "bench-configs/default.toml"),
    };
    BenchConfig::from_toml(text, name).map_err(|e| e.to_string())
}

fn shaft_json(s: &Option<ShaftResult>) -> Value {
    match s {
        None => Value::Null,
        Some(s) => json!({
            "tilt": s.tilt,
            "tie": s.tie,
            "fit": {
                "center_as": s.fit.center_as,
                "radius_as": s.fit.radius_as,
                "drift_as": s.fit.drift_as,
                "sigma_reading_as": s.fit.sigma_reading_as,
                "dof": s.fit.dof,
                "rms_as": s.fit.rms_as,
                "cond": s.fit.cond,
                "n_used": s.fit.n_used,
                "rejected": s.fit.rejected.len(),
            },
        }),
    }
}

/// The estimates, their uncertainties, the requirements and the verdict of an evaluation.
fn evaluation_json(e: &Evaluation) -> Value {
    json!({
        "estimates": {
            "alignment": e.alignment,
            "sighting_noise": e.sighting_noise,
            "offsets": e.offsets,
            "offsets_repeat": e.offsets_repeat,
            "ins_shaft": shaft_json(&e.ins_shaft),
            "star_shaft": shaft_json(&e.star_shaft),
            "pitch_shaft": shaft_json(&e.pitch_shaft),
            "pitch_reversal": shaft_json(&e.pitch_reversal),
            "eps_theta": e.eps_theta,
            "return_to_zero": e.return_to_zero,
        },
        "requirements": e.requirements,
        "verdict": e.verdict,
        "risk": e.risk,
        "problems": e.problems,
    })
}

fn evaluate_case(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        #[serde(default)]
        config: Option<String>,
        measurements: Vec<Measurement>,
    }
    let i: In = inputs(case)?;
    if i.measurements.len() > MAX_MEASUREMENTS {
        return Err(format!(
            "inputs.measurements: {} measurements, at most {MAX_MEASUREMENTS}",
            i.measurements.len()
        ));
    }
    let pairs: usize = i.measurements.iter().map(|m| m.pairs.len()).sum();
    if pairs > MAX_FACE_PAIRS {
        return Err(format!(
            "inputs.measurements: {pairs} face pairs in all, at most {MAX_FACE_PAIRS}"
        ));
    }
    let cfg = config(i.config.as_deref())?;
    Ok(evaluation_json(&evaluate(&cfg, &i.measurements, None)))
}

fn procedure(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        #[serde(default)]
        config: Option<String>,
        #[serde(default)]
        truth: Option<SimTruth>,
        #[serde(default)]
        seed: Option<u64>,
        #[serde(default)]
        noise_free: bool,
        #[serde(default)]
        include_measurements: bool,
    }
    let i: In = inputs(case)?;
    let mut cfg = config(i.config.as_deref())?;
    let mut sim = cfg.sim.take().unwrap_or_default();
    if let Some(t) = i.truth {
        sim.truth = t;
    }
    if let Some(s) = i.seed {
        sim.seed = s;
    }
    if i.noise_free {
        sim.noise_as = 0.0;
        sim.operator_sigma_as = 0.0;
        sim.instrument = SimInstrument {
            collimation_as: 0.0,
            tilt_axis_as: 0.0,
            vertical_index_as: 0.0,
            residual_tilt_as: 0.0,
        };
    }
    sim.fault = None;
    // The truth and the seed changed after the file's validation: validate the result again.
    let truth = sim.truth.clone();
    let seed = sim.seed;
    cfg.sim = Some(sim);
    cfg.validate()
        .map_err(|(key, message)| format!("inputs.truth: {key}: {message}"))?;
    let attempts = crate::plan::actions::expected_alignment_attempts(&cfg);
    let pairs: u64 = crate::plan::actions::actions(&cfg, attempts)
        .iter()
        .map(|p| match &p.action {
            crate::plan::actions::Action::Sight { sets, .. } => u64::from(*sets),
            _ => 0,
        })
        .sum();
    if pairs > MAX_PROCEDURE_PAIRS {
        return Err(format!(
            "inputs.config: the plan takes {pairs} face pairs, at most {MAX_PROCEDURE_PAIRS} \
             in a `procedure` case (fewer sets or coarser sweep steps)"
        ));
    }
    let (evaluation, measurements) =
        crate::simbench::direct::run_direct_measured(&cfg).map_err(|e| e.to_string())?;
    let mut out = evaluation_json(&evaluation);
    out["truth"] = json!(truth);
    out["seed"] = json!(seed);
    if i.include_measurements {
        out["measurements"] = json!(measurements);
    }
    Ok(out)
}
