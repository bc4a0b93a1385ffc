//! An independent GeoCOM client agrees with the simulated theodolite over TCP: the PyPI package
//! `geocompy` (`pip install geocompy`), driven by `tests/python/geocompy_client.py`, connects to
//! the instrument served by `shaftcal_sim::geocom::tcp::bind_tcp` in this process, reads its
//! name, serial number, firmware and GeoCOM versions and double precision, sets the precision,
//! measures in face I, changes face and measures in face II. Every value is checked against the
//! simulated instrument's configuration and the observation model it was built with.
//!
//! The test needs `python3` with the package, so it is `#[ignore]`d for machines without it;
//! `.ci/run` installs both and runs it.

mod geocom_support;
mod python_support;

use std::f64::consts::TAU;
use std::path::Path;

use geocom_support::{config, target};
use python_support::require_python_module;
use serde_json::Value;
use shaftcal::sim::bench::ShaftState;
use shaftcal::sim::geocom::tcp::bind_tcp;
use shaftcal::sim::geocom::{SimTheodolite, TheodoliteConfig};
use shaftcal::sim::model::rot::{rad_to_as, wrap_pi};
use shaftcal::sim::theodolite::{Face, Sighting, compensator_reading, ideal_angles, observe};

/// `out[key]`, which must have return code `GRC_OK`, and its value.
fn ok<'a>(out: &'a Value, key: &str) -> &'a Value {
    let r = &out[key];
    assert_eq!(r["code"], "OK", "{key}: {r}");
    &r["value"]
}

fn num(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` missing: {v}"))
}

/// An angle read by the client agrees with the expected one to 0.001″.
fn close(what: &str, got: f64, want: f64) {
    let d = rad_to_as(wrap_pi(got - want));
    assert!(d.abs() < 1e-3, "{what}: {got} vs {want} ({d}″)");
}

/// One face reading of geocompy against the instrument's observation model.
fn check_face(reading: &Value, face: Face, cfg: &TheodoliteConfig) {
    let e = &cfg.errors;
    let (hz, v) = observe(&target(), face, e, e.residual_tilt).expect("the target is observable");
    let name = match face {
        Face::I => "F1",
        Face::II => "F2",
    };
    assert_eq!(reading["face"], name, "{reading}");
    close("Hz", num(reading, "hz"), hz);
    close("V", num(reading, "v"), v);
    let (cross, length) = compensator_reading(e.setup_tilt, e.circle_zero, hz);
    close("cross incline", num(reading, "cross"), cross);
    close("length incline", num(reading, "length"), length);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs Python with geocompy; .ci/run runs it"]
async fn geocompy_reads_the_simulated_theodolite_over_tcp() {
    require_python_module("geocompy", "geocompy");
    let cfg = config();
    let sim = SimTheodolite::new(cfg.clone(), ShaftState::default());
    sim.set_target(Some(Sighting::fixed(target())));
    let server = bind_tcp("127.0.0.1:0", sim).await.unwrap();

    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/geocompy_client.py");
    let run = tokio::process::Command::new("python3")
        .arg(&script)
        .arg(server.addr.ip().to_string())
        .arg(server.addr.port().to_string())
        .output()
        .await
        .expect("run python3");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "geocompy client failed: {stderr}");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let out: Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("not one JSON line ({e}): {stdout}\n{stderr}"));

    let id = &cfg.identity;
    assert_eq!(ok(&out, "name"), id.name.as_str());
    assert_eq!(ok(&out, "serial"), &Value::from(id.serial));
    assert_eq!(ok(&out, "firmware"), &Value::from(id.firmware.to_vec()));
    assert_eq!(ok(&out, "geocom"), &Value::from(id.geocom.to_vec()));
    // The session starts at the instrument's 15 digits, and a set precision is kept.
    assert_eq!(out["synced_precision"], 15, "{out}");
    assert_eq!(ok(&out, "precision"), 15);
    ok(&out, "set_precision");
    assert_eq!(ok(&out, "precision_after"), 12);

    // Face I: TMC_GetAngle5 and TMC_GetAngle1 read the target through the instrument's errors.
    let face_one = ok(&out, "face_one");
    check_face(face_one, Face::I, &cfg);
    let angle = ok(&out, "angle");
    close(
        "GetAngle5 Hz",
        angle[0].as_f64().unwrap(),
        num(face_one, "hz"),
    );
    close(
        "GetAngle5 V",
        angle[1].as_f64().unwrap(),
        num(face_one, "v"),
    );

    // The simulator is motorized: AUT_ChangeFace turns it, and face II reads the same target.
    assert!(cfg.motorized);
    ok(&out, "change_face");
    assert_eq!(ok(&out, "face_after"), "F2");
    assert_eq!(server.theodolite.face(), Face::II);
    let face_two = ok(&out, "face_two");
    check_face(face_two, Face::II, &cfg);

    // The two-face mean is free of collimation, tilting-axis and index errors.
    let (h1, v1) = (num(face_one, "hz"), num(face_one, "v"));
    let (h2, v2) = (num(face_two, "hz"), num(face_two, "v"));
    let hz = (h1 + 0.5 * wrap_pi(h2 - h1 - TAU / 2.0)).rem_euclid(TAU);
    let zenith = 0.5 * (v1 - v2 + TAU);
    let (want_hz, want_z) = ideal_angles(&target(), cfg.errors.circle_zero);
    assert!(
        rad_to_as(wrap_pi(hz - want_hz)).abs() < 0.01,
        "Hz {hz} vs {want_hz}"
    );
    assert!(
        rad_to_as(zenith - want_z).abs() < 0.01,
        "Z {zenith} vs {want_z}"
    );
    assert!(rad_to_as(0.5 * (v1 + v2 - TAU) - cfg.errors.vertical_index).abs() < 0.01);
    server.task.abort();
}
