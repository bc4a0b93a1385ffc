//! `shaftcal model eval`: the model's JSON batch interface (docs/method/model-eval.md).
//!
//! One document in, one document out; each case is evaluated on its own, so a malformed case gets
//! an error naming the field while the others are still evaluated.

use serde::Deserialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value, json};

use shaftcal_sim::model::chain::{Carrier, Chain, ParamsArcsec, Pose};
use shaftcal_sim::model::observe::{AzimuthMirrorTruth, PitchAxisTruth};
use shaftcal_sim::model::offsets::{delta_h_eq1, delta_h_from_raw, level_offsets};
use shaftcal_sim::model::rot::{as_to_rad, rad_to_as};
use shaftcal_sim::model::shaft::{ShaftKind, base_error_exact, base_error_first_order};
use shaftcal_sim::model::sweep::{PitchGrid, Schedule};

use crate::calibration::{AzimuthFitOptions, fit_azimuth_tilt, fit_pitch_axis};

pub mod bench;

/// The document as a whole could not be read (exit status 2).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DocumentError {
    /// Not JSON.
    #[error("not a JSON document: {0} (line {line}, column {column})", line = .0.line(), column = .0.column())]
    Json(#[from] serde_json::Error),
    /// JSON, but without a `cases` array.
    #[error(
        "the document has no `cases` array: expected {{\"cases\": [{{\"id\": ..., \"function\": ..., \"inputs\": {{...}}}}]}}"
    )]
    NoCases,
    /// Larger than the interface accepts.
    #[error("the {what} is too large: {got} {unit}, at most {max}")]
    TooLarge {
        /// What.
        what: &'static str,
        /// Its size.
        got: usize,
        /// The bound.
        max: usize,
        /// Of what.
        unit: &'static str,
    },
}

/// An estimate of the work of one case, for [`MAX_WORK`] (0 for malformed cases: they are
/// answered with their error).
fn work_of(case: &Value) -> u64 {
    let inputs = case.get("inputs");
    let field = |k: &str| inputs.and_then(|i| i.get(k));
    let len = |k: &str| field(k).and_then(Value::as_array).map_or(0, Vec::len) as u64;
    match case.get("function").and_then(Value::as_str) {
        Some("paper_sweep_summary") => field("n")
            .and_then(Value::as_u64)
            .unwrap_or(0)
            .min(MAX_SWEEP_POSES as u64 + 1),
        Some("fit_azimuth_tilt") => {
            let h = field("n_harmonics")
                .and_then(Value::as_u64)
                .unwrap_or(1)
                .min(u64::from(MAX_HARMONICS) + 1);
            let p = 2 + 2 * h + 4;
            len("readings_as").saturating_mul(2 * p * p)
        }
        Some("fit_pitch_axis") => len("thetas_deg").saturating_mul(25),
        Some(f) => bench::work(f, inputs).unwrap_or(1),
        None => 1,
    }
}

/// A number of the answer that is not finite (NaN or infinite: the inputs are out of range) is
/// an error of the case, never a `null`.
fn finite_outputs(v: &Value, path: &str, nullable: &[&str]) -> Result<(), String> {
    match v {
        Value::Null if !nullable.contains(&path) => Err(format!(
            "outputs.{path}: the result is not a finite number (the inputs are out of the model's range)"
        )),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .try_for_each(|(i, x)| finite_outputs(x, &format!("{path}.{i}"), nullable)),
        Value::Object(o) => o.iter().try_for_each(|(k, x)| {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            finite_outputs(x, &p, nullable)
        }),
        _ => Ok(()),
    }
}

/// The evaluated document and whether any case failed.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOutcome {
    /// `{"cases": [...]}`.
    pub document: Value,
    /// Number of cases answered with an error.
    pub failed: usize,
}

/// The largest document accepted, bytes.
pub const MAX_DOCUMENT_BYTES: usize = 16 << 20;
/// The most cases in one document.
pub const MAX_CASES: usize = 10_000;
/// The most poses of a `paper_sweep_summary` (`n`).
pub const MAX_SWEEP_POSES: usize = 100_000;
/// The most readings of one fit.
pub const MAX_READINGS: usize = 20_000;
/// The highest harmonic order of an azimuth fit (`n_harmonics`, and the `sim.harmonics_as`
/// orders).
pub const MAX_HARMONICS: u32 = 32;
/// The most work one document may ask for, in units of one model evaluation (a pose of a sweep,
/// or a reading times the squared number of fit parameters): beyond it the document is refused
/// before anything is computed rather than left to run for minutes.
pub const MAX_WORK: u64 = 200_000_000;

/// Evaluate a whole document.
pub fn eval_document(text: &str) -> Result<EvalOutcome, DocumentError> {
    eval_document_within(text, MAX_WORK)
}

/// Evaluate a whole document that asks for at most `max_work` units of work (see [`MAX_WORK`]);
/// a tighter bound serves callers that must answer quickly, e.g. a fuzzer's instrumented build, in
/// which one whole procedure takes minutes.
pub fn eval_document_within(text: &str, max_work: u64) -> Result<EvalOutcome, DocumentError> {
    if text.len() > MAX_DOCUMENT_BYTES {
        return Err(DocumentError::TooLarge {
            what: "document",
            got: text.len(),
            max: MAX_DOCUMENT_BYTES,
            unit: "bytes",
        });
    }
    let doc: Value = serde_json::from_str(text)?;
    let cases = doc
        .get("cases")
        .and_then(Value::as_array)
        .ok_or(DocumentError::NoCases)?;
    if cases.len() > MAX_CASES {
        return Err(DocumentError::TooLarge {
            what: "document",
            got: cases.len(),
            max: MAX_CASES,
            unit: "cases",
        });
    }
    let work: u64 = cases.iter().map(work_of).fold(0, u64::saturating_add);
    if work > max_work {
        return Err(DocumentError::TooLarge {
            what: "document's computation",
            got: usize::try_from(work).unwrap_or(usize::MAX),
            max: usize::try_from(max_work).unwrap_or(usize::MAX),
            unit: "units of work (split it into several documents)",
        });
    }
    let mut failed = 0;
    let out: Vec<Value> = cases
        .iter()
        .enumerate()
        .map(|(k, case)| {
            let id = case.get("id").cloned().unwrap_or(Value::Null);
            let mut obj = Map::new();
            obj.insert("id".into(), id);
            let answer = eval_case(case, k).and_then(|v| {
                if case
                    .get("function")
                    .and_then(Value::as_str)
                    .is_some_and(bench::answers_may_be_absent)
                {
                    // An evaluation's `null`s are values that are absent (a step not measured,
                    // infinite degrees of freedom), documented as such.
                    return Ok(v);
                }
                // `v_as` of a pitch fit is null when one face only was measured.
                finite_outputs(&v, "", &["v_as"]).map(|()| v)
            });
            match answer {
                Ok(outputs) => {
                    obj.insert("outputs".into(), outputs);
                }
                Err(e) => {
                    failed += 1;
                    obj.insert("error".into(), Value::String(e));
                }
            }
            Value::Object(obj)
        })
        .collect();
    Ok(EvalOutcome {
        document: json!({ "cases": out }),
        failed,
    })
}

/// Parse the `inputs` of a case, naming the offending field on error.
fn inputs<T: DeserializeOwned>(case: &Value) -> Result<T, String> {
    let inputs = case
        .get("inputs")
        .ok_or_else(|| "missing field `inputs`".to_string())?;
    serde_path_to_error::deserialize(inputs).map_err(|e| {
        let path = e.path().to_string();
        if path == "." {
            format!("inputs: {}", e.inner())
        } else {
            format!("inputs.{path}: {}", e.inner())
        }
    })
}

fn eval_case(case: &Value, index: usize) -> Result<Value, String> {
    let function = case
        .get("function")
        .and_then(Value::as_str)
        .ok_or_else(|| format!("case {index}: missing string field `function`"))?;
    match function {
        "delta_h_eq1" => {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct In {
                #[serde(rename = "H1_deg")]
                h1: f64,
                #[serde(rename = "H2_deg")]
                h2: f64,
            }
            let i: In = inputs(case)?;
            Ok(json!({ "dH_as": delta_h_eq1(i.h1, i.h2) * 3600.0 }))
        }
        "delta_h_from_raw" => {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct In {
                #[serde(rename = "H1_mirror_deg")]
                h1m: f64,
                #[serde(rename = "H1_mutual_deg")]
                h1u: f64,
                #[serde(rename = "H2_mirror_deg")]
                h2m: f64,
                #[serde(rename = "H2_mutual_deg")]
                h2u: f64,
            }
            let i: In = inputs(case)?;
            Ok(json!({ "dH_as": delta_h_from_raw(i.h1m, i.h1u, i.h2m, i.h2u) * 3600.0 }))
        }
        "level_offsets" => {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct In {
                #[serde(rename = "Vx_ins_as")]
                vx_ins: f64,
                #[serde(rename = "Vx_star_as")]
                vx_star: f64,
                #[serde(rename = "Vy_ins_as")]
                vy_ins: f64,
                #[serde(rename = "Vy_star_as")]
                vy_star: f64,
            }
            let i: In = inputs(case)?;
            let (rho_x, rho_y) = level_offsets(i.vx_ins, i.vx_star, i.vy_ins, i.vy_star);
            Ok(json!({ "rho_x_as": rho_x, "rho_y_as": rho_y }))
        }
        "shaft_error" => {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct In {
                kind: ShaftKind,
                angle_deg: f64,
                tilt_as: [f64; 2],
            }
            let i: In = inputs(case)?;
            let tilt = i.tilt_as.map(as_to_rad);
            let a = i.angle_deg.to_radians();
            let ex = base_error_exact(i.kind, tilt, a).map(rad_to_as);
            let fo = base_error_first_order(i.kind, tilt, a).map(rad_to_as);
            Ok(json!({
                "e_base_exact_as": [ex.x, ex.y, ex.z],
                "e_base_first_order_as": [fo.x, fo.y, fo.z],
            }))
        }
        "transfer_exact" | "transfer_first_order" => {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct In {
                beta_deg: f64,
                gamma_deg: f64,
                theta_deg: f64,
                #[serde(default)]
                carrier_deg: [f64; 3],
                params: ParamsArcsec,
            }
            let i: In = inputs(case)?;
            let carrier = Carrier::from_deg(i.carrier_deg);
            let chain = Chain::new(&i.params.to_rad(), &carrier);
            let pose = Pose::from_deg(i.beta_deg, i.gamma_deg, i.theta_deg);
            let e = if function == "transfer_exact" {
                chain.eval(&pose)
            } else {
                chain.eval_first_order(&pose, &carrier)
            };
            serde_json::to_value(e.to_arcsec()).map_err(|e| e.to_string())
        }
        "paper_sweep_summary" => {
            #[derive(Deserialize)]
            #[serde(deny_unknown_fields)]
            struct In {
                params: ParamsArcsec,
                n: usize,
                turns_scale: f64,
                #[serde(default)]
                carrier_deg: [f64; 3],
            }
            let i: In = inputs(case)?;
            if i.n < 2 || i.n > MAX_SWEEP_POSES {
                return Err(format!(
                    "inputs.n: is {}, must be 2 … {MAX_SWEEP_POSES}",
                    i.n
                ));
            }
            if !i.turns_scale.is_finite() {
                return Err("inputs.turns_scale: must be a finite number".into());
            }
            let chain = Chain::new(&i.params.to_rad(), &Carrier::from_deg(i.carrier_deg));
            let schedule = Schedule {
                name: "custom".into(),
                turns_scale: i.turns_scale,
                beta_sign: 1.0,
                gamma_sign: -1.0,
            };
            let grid = PitchGrid {
                n: i.n,
                ..Default::default()
            };
            let (mut h, mut l, mut y, mut a) = (0f64, 0f64, 0f64, 0f64);
            for pose in grid.poses(&schedule) {
                let e = chain.eval(&pose);
                h = h.max(e.nav.heading_to_ins().abs());
                l = l.max(e.nav.level_to_star());
                y = y.max(e.euler_s[0].abs());
                a = a.max(e.los_s[0].abs());
            }
            Ok(json!({
                "max_abs_heading_B_as": rad_to_as(h),
                "max_level_A_as": rad_to_as(l),
                "max_abs_euler_yaw_s_as": rad_to_as(y),
                "max_abs_los_az_s_as": rad_to_as(a),
            }))
        }
        "fit_azimuth_tilt" => fit_azimuth_case(case),
        "fit_pitch_axis" => fit_pitch_case(case),
        other => bench::eval(other, case).unwrap_or_else(|| {
            Err(format!(
                "unknown function `{other}`: expected one of delta_h_eq1, delta_h_from_raw, level_offsets, shaft_error, transfer_exact, transfer_first_order, paper_sweep_summary, fit_azimuth_tilt, fit_pitch_axis, {}",
                bench::FUNCTIONS.join(", ")
            ))
        }),
    }
}

fn fit_azimuth_case(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Sim {
        #[serde(default)]
        tilt_as: [f64; 2],
        #[serde(default)]
        mirror_as: [f64; 2],
        #[serde(default)]
        zero_as: [f64; 2],
        #[serde(default)]
        harmonics_as: std::collections::BTreeMap<String, [f64; 4]>,
    }
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        angles_deg: Vec<f64>,
        readings_as: Vec<[f64; 2]>,
        #[serde(default = "one")]
        n_harmonics: u32,
        #[serde(default)]
        retrograde: bool,
        /// Extension: fit a linear drift over `times`.
        #[serde(default)]
        drift: bool,
        #[serde(default)]
        times: Option<Vec<f64>>,
        #[serde(default)]
        sim: Option<Sim>,
    }
    fn one() -> u32 {
        1
    }
    let i: In = inputs(case)?;
    if i.n_harmonics > MAX_HARMONICS {
        return Err(format!(
            "inputs.n_harmonics: is {}, at most {MAX_HARMONICS}",
            i.n_harmonics
        ));
    }
    for (key, n) in [
        ("angles_deg", i.angles_deg.len()),
        ("readings_as", i.readings_as.len()),
    ] {
        if n > MAX_READINGS {
            return Err(format!("inputs.{key}: {n} values, at most {MAX_READINGS}"));
        }
    }
    let angles: Vec<f64> = i.angles_deg.iter().map(|a| a.to_radians()).collect();
    let sim_readings = match &i.sim {
        None => None,
        Some(sim) => {
            let mut harmonics = Vec::new();
            for (k, v) in &sim.harmonics_as {
                let order: u32 = k
                    .parse()
                    .ok()
                    .filter(|k| (2..=MAX_HARMONICS).contains(k))
                    .ok_or_else(|| {
                        format!(
                            "inputs.sim.harmonics_as: key `{k}` must be a harmonic order 2 … {MAX_HARMONICS}"
                        )
                    })?;
                harmonics.push((order, v.map(as_to_rad)));
            }
            let truth = AzimuthMirrorTruth {
                tilt: sim.tilt_as.map(as_to_rad),
                mirror: sim.mirror_as.map(as_to_rad),
                zero: sim.zero_as.map(as_to_rad),
                harmonics,
            };
            Some(
                angles
                    .iter()
                    .map(|&a| truth.reading(a).map(rad_to_as))
                    .collect::<Vec<_>>(),
            )
        }
    };
    let opts = AzimuthFitOptions {
        n_harmonics: i.n_harmonics,
        retrograde: i.retrograde,
        drift: i.drift,
    };
    let fit = fit_azimuth_tilt(&angles, &i.readings_as, i.times.as_deref(), opts)
        .map_err(|e| format!("inputs: {e}"))?;
    let mut out = json!({
        "tilt_as": fit.tilt,
        "center_as": fit.center,
        "extra_as": fit.extra,
        "sigma_unit": fit.sigma_unit,
        "cond": fit.cond,
        "rms_as": fit.rms,
    });
    if let Some(r) = sim_readings {
        out["sim_readings_as"] = json!(r);
    }
    Ok(out)
}

fn fit_pitch_case(case: &Value) -> Result<Value, String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Sim {
        #[serde(default)]
        kappa_as: f64,
        #[serde(default)]
        i_as: f64,
        #[serde(default, rename = "A0_deg")]
        a0_deg: f64,
        #[serde(default)]
        base_tilt_as: [f64; 2],
    }
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    struct In {
        thetas_deg: Vec<f64>,
        faces: Vec<i8>,
        az_readings_deg: Vec<f64>,
        #[serde(default)]
        sim: Option<Sim>,
    }
    let i: In = inputs(case)?;
    if i.thetas_deg.len() > MAX_READINGS {
        return Err(format!(
            "inputs.thetas_deg: {} values, at most {MAX_READINGS}",
            i.thetas_deg.len()
        ));
    }
    let thetas: Vec<f64> = i.thetas_deg.iter().map(|a| a.to_radians()).collect();
    let sim_readings = i.sim.as_ref().map(|s| {
        let truth = PitchAxisTruth {
            kappa: as_to_rad(s.kappa_as),
            i: as_to_rad(s.i_as),
            a0_deg: s.a0_deg,
            base_tilt: s.base_tilt_as.map(as_to_rad),
        };
        thetas
            .iter()
            .zip(&i.faces)
            .map(|(&t, &f)| truth.reading_deg(t, f))
            .collect::<Vec<_>>()
    });
    let fit = fit_pitch_axis(&thetas, &i.faces, &i.az_readings_deg)
        .map_err(|e| format!("inputs: {e}"))?;
    let mut out = json!({
        "A0p_deg": fit.a0p_deg,
        "kappa_as": fit.kappa_as,
        "i_as": fit.i_as,
        "v_as": fit.v_as,
        "sigma_unit": fit.sigma_unit,
        "cond": fit.cond,
        "rms_as": fit.rms_as,
    });
    if let Some(r) = sim_readings {
        out["sim_az_readings_deg"] = json!(r);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn malformed_case_is_answered_and_others_still_run() {
        let doc = r#"{"cases": [
            {"id": "ok", "function": "delta_h_eq1", "inputs": {"H1_deg": 359.995, "H2_deg": 180.0}},
            {"id": "bad", "function": "delta_h_eq1", "inputs": {"H1_deg": "x", "H2_deg": 180.0}},
            {"id": "deep", "function": "transfer_exact", "inputs": {"beta_deg": 0, "gamma_deg": 0, "theta_deg": 0,
                "params": {"eps_beta_as": [0, "six"]}}},
            {"id": "typo", "function": "transfer_exact", "inputs": {"beta_deg": 0, "gamma_deg": 0, "theta_deg": 0,
                "params": {"eps_beta": [0, 6]}}},
            {"id": "fn", "function": "nope", "inputs": {}},
            {"id": "faces", "function": "fit_pitch_axis", "inputs": {"thetas_deg": [1, 2, 3], "faces": [1, 2, 1], "az_readings_deg": [0, 0, 0]}}
        ]}"#;
        let out = eval_document(doc).unwrap();
        assert_eq!(out.failed, 5);
        let cases = out.document["cases"].as_array().unwrap();
        assert!((cases[0]["outputs"]["dH_as"].as_f64().unwrap() - 18.0).abs() < 1e-6);
        let err = |k: usize| cases[k]["error"].as_str().unwrap().to_string();
        assert!(err(1).contains("H1_deg"), "{}", err(1));
        assert!(err(2).contains("params.eps_beta_as[1]"), "{}", err(2));
        assert!(err(3).contains("eps_beta"), "{}", err(3));
        assert!(err(4).contains("unknown function `nope`"), "{}", err(4));
        assert!(err(5).contains("faces[1]"), "{}", err(5));
        assert_eq!(cases[4]["id"], "fn");
    }

    #[test]
    fn unreadable_documents_are_document_errors() {
        assert!(matches!(eval_document("{"), Err(DocumentError::Json(_))));
        assert!(matches!(
            eval_document(r#"{"case": []}"#),
            Err(DocumentError::NoCases)
        ));
    }

    proptest::proptest! {
        /// Arbitrary text never panics the decoder: it is a document error or an answered case.
        #[test]
        fn arbitrary_text_never_panics(text in ".{0,200}") {
            let _ = eval_document(&text);
        }

        /// Arbitrary inputs for every function are answered, never a panic, and the answer keeps
        /// the case order.
        #[test]
        fn arbitrary_inputs_are_answered(
            function in proptest::sample::select(vec![
                "delta_h_eq1", "delta_h_from_raw", "level_offsets", "shaft_error", "transfer_exact",
                "transfer_first_order", "paper_sweep_summary", "fit_azimuth_tilt", "fit_pitch_axis", "x",
            ]),
            keys in proptest::collection::vec(proptest::sample::select(vec![
                "H1_deg", "H2_deg", "kind", "angle_deg", "tilt_as", "beta_deg", "gamma_deg", "theta_deg",
                "params", "n", "turns_scale", "angles_deg", "readings_as", "thetas_deg", "faces",
                "az_readings_deg", "sim", "bogus",
            ]), 0..8),
            values in proptest::collection::vec(r#"-?[1-9]?[0-9](\.[0-9])?|\[(-?[1-9]?[0-9], ?){0,3}-?[0-9]\]|\[\[1, 2\]\]|"(azimuth|pitch|x)"|true|null|\{\}"#, 8),

        ) {
            let body: Vec<String> = keys.iter().zip(&values).map(|(k, v)| format!("\"{k}\": {v}")).collect();
            let doc = format!(r#"{{"cases": [{{"id": 7, "function": "{function}", "inputs": {{{}}}}}]}}"#, body.join(", "));
            let out = eval_document(&doc);
            proptest::prop_assert!(out.is_ok(), "{doc}");
            let out = out.unwrap();
            proptest::prop_assert_eq!(out.document["cases"][0]["id"].as_i64(), Some(7));
        }
    }

    #[test]
    fn one_face_pitch_fit_has_null_v() {
        let doc = r#"{"cases": [{"id": "p", "function": "fit_pitch_axis", "inputs": {
            "thetas_deg": [-80, -40, 0, 40, 80], "faces": [1, 1, 1, 1, 1], "az_readings_deg": [0, 0, 0, 0, 0],
            "sim": {"kappa_as": 3, "i_as": 5}}}]}"#;
        let out = eval_document(doc).unwrap();
        let o = &out.document["cases"][0]["outputs"];
        assert!(o["v_as"].is_null());
        assert_eq!(o["sim_az_readings_deg"].as_array().unwrap().len(), 5);
        assert_eq!(o["sigma_unit"].as_array().unwrap().len(), 3);
    }

    fn error_of(doc: &str) -> String {
        let out = eval_document(doc).unwrap();
        assert_eq!(out.failed, 1, "{}", out.document);
        out.document["cases"][0]["error"]
            .as_str()
            .unwrap()
            .to_string()
    }

    /// The hostile documents of issue 12 get a clear error, not a panic, an abort, an
    /// exhausted memory, a computation of minutes or a `null`.
    #[test]
    fn hostile_sizes_are_refused() {
        let params = r#""params": {}"#;
        for n in ["18446744073709551615", "1000000000000", "100001"] {
            let e = error_of(&format!(
                r#"{{"cases": [{{"id": 1, "function": "paper_sweep_summary", "inputs": {{{params}, "n": {n}, "turns_scale": 1}}}}]}}"#
            ));
            assert!(e.contains("inputs.n"), "{e}");
        }
        let e = error_of(
            r#"{"cases": [{"id": 1, "function": "fit_azimuth_tilt", "inputs": {"angles_deg": [0, 90, 180, 270], "readings_as": [[0, 0], [0, 0], [0, 0], [0, 0]], "n_harmonics": 4294967295}}]}"#,
        );
        assert!(e.contains("n_harmonics"), "{e}");
        let e = error_of(
            r#"{"cases": [{"id": 1, "function": "fit_azimuth_tilt", "inputs": {"angles_deg": [0, 90, 180, 270], "readings_as": [[0, 0], [0, 0], [0, 0], [0, 0]], "sim": {"harmonics_as": {"4294967295": [1, 1, 1, 1]}}}}]}"#,
        );
        assert!(e.contains("harmonic order"), "{e}");
        // Many big fits in one document: refused before anything is computed.
        let readings: Vec<String> = (0..MAX_READINGS).map(|_| "[0.5, 0.25]".into()).collect();
        let angles: Vec<String> = (0..MAX_READINGS)
            .map(|k| format!("{}", k as f64 * 0.01))
            .collect();
        let case = format!(
            r#"{{"function": "fit_azimuth_tilt", "inputs": {{"angles_deg": [{}], "readings_as": [{}], "n_harmonics": 32}}}}"#,
            angles.join(","),
            readings.join(",")
        );
        let cases = vec![case; 20].join(",");
        let doc = format!(r#"{{"cases": [{cases}]}}"#);
        assert!(matches!(
            eval_document(&doc),
            Err(DocumentError::TooLarge { .. })
        ));
        let many = vec![
            r#"{"function": "delta_h_eq1", "inputs": {"H1_deg": 1, "H2_deg": 2}}"#;
            MAX_CASES + 1
        ]
        .join(",");
        assert!(matches!(
            eval_document(&format!(r#"{{"cases": [{many}]}}"#)),
            Err(DocumentError::TooLarge { .. })
        ));
    }

    /// A caller's tighter bound refuses what the default takes, before computing; cases within
    /// it are answered as usual.
    #[test]
    fn a_tighter_work_bound_refuses_a_procedure_and_answers_small_cases() {
        let procedure = r#"{"cases": [{"function": "procedure", "inputs": {"seed": 1}}]}"#;
        assert!(matches!(
            eval_document_within(procedure, 1_000_000),
            Err(DocumentError::TooLarge { max: 1_000_000, .. })
        ));
        let small =
            r#"{"cases": [{"function": "delta_h_eq1", "inputs": {"H1_deg": 1, "H2_deg": 2}}]}"#;
        let out = eval_document_within(small, 1_000_000).unwrap();
        assert_eq!(out.failed, 0, "{}", out.document);
    }

    #[test]
    fn non_finite_results_are_errors_not_null() {
        let e = error_of(
            r#"{"cases": [{"id": 1, "function": "level_offsets", "inputs": {"Vx_ins_as": 1.7e308, "Vx_star_as": -1.7e308, "Vy_ins_as": 0, "Vy_star_as": 0}}]}"#,
        );
        assert!(e.contains("not a finite number"), "{e}");
    }
}
