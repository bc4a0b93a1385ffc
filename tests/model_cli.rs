//! The `shaftcal model` subcommands as a test engineer runs them: exit codes, files, messages.

use std::path::Path;
use std::process::{Command, Output, Stdio};

fn shaftcal(args: &[&str], stdin: Option<&str>) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_shaftcal"));
    cmd.args(args)
        .stdin(if stdin.is_some() {
            Stdio::piped()
        } else {
            Stdio::null()
        })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("spawn shaftcal");
    if let Some(text) = stdin {
        use std::io::Write as _;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(text.as_bytes())
            .unwrap();
    }
    child.wait_with_output().unwrap()
}

fn reference(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// Every number of `want` (nested objects and arrays) is within `tol` of the same place in
/// `have`; strings and booleans are equal.
fn assert_close(want: &serde_json::Value, have: &serde_json::Value, tol: f64, path: &str) {
    use serde_json::Value;
    match want {
        Value::Object(o) => {
            for (k, w) in o {
                assert_close(w, &have[k], tol, &format!("{path}.{k}"));
            }
        }
        Value::Array(a) => {
            let h = have.as_array().unwrap_or_else(|| panic!("{path}: {have}"));
            assert_eq!(a.len(), h.len(), "{path}: length");
            for (i, (w, h)) in a.iter().zip(h).enumerate() {
                assert_close(w, h, tol, &format!("{path}[{i}]"));
            }
        }
        Value::Number(n) => {
            let (a, b) = (n.as_f64().unwrap(), have.as_f64());
            let b = b.unwrap_or_else(|| panic!("{path}: expected {a}, got {have}"));
            assert!((a - b).abs() <= tol, "{path}: {a} vs {b} (tol {tol})");
        }
        other => assert_eq!(other, have, "{path}"),
    }
}

/// Run a file of worked examples through the binary and check every `expected` output within
/// its `tol` (a number, or an object giving the tolerance of each output key).
fn check_worked_examples(name: &str) {
    let path = reference(name);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("tests/data/{name} in the repository: {e}"));
    let input: serde_json::Value = serde_json::from_str(&text).unwrap();
    let out = shaftcal(&["model", "eval", path.to_str().unwrap()], None);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cases = input["cases"].as_array().unwrap();
    assert_eq!(got["cases"].as_array().unwrap().len(), cases.len());
    for (want, have) in cases.iter().zip(got["cases"].as_array().unwrap()) {
        assert_eq!(want["id"], have["id"]);
        let id = want["id"].as_str().unwrap();
        for (key, value) in want["expected"].as_object().unwrap() {
            let tol = want["tol"]
                .as_f64()
                .or_else(|| want["tol"][key].as_f64())
                .unwrap_or_else(|| panic!("{id}: no tol for {key}"));
            assert_close(value, &have["outputs"][key], tol, &format!("{id}.{key}"));
        }
    }
}

#[test]
fn worked_examples_reproduce_within_their_tolerances() {
    check_worked_examples("model-eval-examples.json");
}

#[test]
fn worked_bench_examples_reproduce_within_their_tolerances() {
    check_worked_examples("model-eval-bench-examples.json");
}

fn eval_one(case: serde_json::Value) -> serde_json::Value {
    let doc = serde_json::json!({ "cases": [case] }).to_string();
    let out = shaftcal(&["model", "eval", "-"], Some(&doc));
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    got["cases"][0].clone()
}

#[test]
fn a_seeded_procedure_reports_sigmas_that_cover_the_truth_and_re_evaluates_identically() {
    let run = eval_one(serde_json::json!({
        "id": "seeded", "function": "procedure",
        "inputs": {"seed": 7, "include_measurements": true}
    }));
    let o = &run["outputs"];
    assert!(o.is_object(), "{run}");
    let e = &o["estimates"];
    let truth = &o["truth"];
    // Each estimate within 4.5 of its reported σ of the truth (9 components: a false alarm
    // about once in 2 000 seeds for this fixed seed's check), and every σ from the data.
    let within = |est: &serde_json::Value, t: &serde_json::Value, what: &str| {
        for k in 0..2 {
            let (v, s) = (
                est["value_as"][k].as_f64().unwrap(),
                est["sigma_as"][k].as_f64().unwrap(),
            );
            let t = t[k].as_f64().unwrap();
            assert!(s > 0.01 && s < 1.0, "{what}[{k}]: σ {s}");
            assert!(
                (v - t).abs() < 4.5 * s,
                "{what}[{k}]: {v} vs truth {t} (σ {s})"
            );
        }
        assert_eq!(est["source"], "data", "{what}");
    };
    within(&e["ins_shaft"]["tilt"], &truth["eps_beta_as"], "eps_beta");
    within(
        &e["star_shaft"]["tilt"],
        &truth["eps_gamma_as"],
        "eps_gamma",
    );
    within(&e["eps_theta"], &truth["eps_theta_as"], "eps_theta");
    let off = &e["offsets"];
    for (key, sigma, t) in [
        (
            "rho_x_as",
            "rho_x_sigma_as",
            truth["calib"][0].as_f64().unwrap(),
        ),
        (
            "rho_y_as",
            "rho_y_sigma_as",
            truth["calib"][1].as_f64().unwrap(),
        ),
        (
            "dh_z_deg",
            "dh_sigma_as",
            truth["calib"][2].as_f64().unwrap(),
        ),
    ] {
        let scale = if key == "dh_z_deg" { 3600.0 } else { 1.0 };
        let v = off[key].as_f64().unwrap() * scale;
        let s = off[sigma].as_f64().unwrap();
        assert!(s > 0.1 && s < 2.0, "{key}: σ {s}");
        assert!((v - t * scale).abs() < 4.5 * s, "{key}: {v} vs {t} (σ {s})");
    }
    assert_eq!(o["verdict"], "PASS", "{}", o["requirements"]);

    // The recorded measurements evaluated on their own give the same estimates, bit for bit.
    let again = eval_one(serde_json::json!({
        "id": "again", "function": "evaluate",
        "inputs": {"measurements": o["measurements"]}
    }));
    assert_eq!(again["outputs"]["estimates"], o["estimates"]);
    assert_eq!(again["outputs"]["verdict"], o["verdict"]);

    // A different seed gives different readings.
    let other = eval_one(serde_json::json!({
        "id": "other", "function": "procedure", "inputs": {"seed": 8}
    }));
    assert_ne!(other["outputs"]["estimates"], o["estimates"]);
}

#[test]
fn bench_functions_name_the_bad_field() {
    let cases = [
        (
            serde_json::json!({"function": "procedure", "inputs": {"truth": {"eps_beta_as": [1.0]}}}),
            "inputs.truth.eps_beta_as",
        ),
        (
            serde_json::json!({"function": "procedure", "inputs": {"seed": 1, "noise": 0}}),
            "unknown field `noise`",
        ),
        (
            serde_json::json!({"function": "procedure", "inputs": {"config": "[plan]\nsets = 0\n"}}),
            "inputs.config:",
        ),
        (
            serde_json::json!({"function": "evaluate", "inputs": {"measurements": [{"step": "delta_h"}]}}),
            "inputs.measurements[0]",
        ),
        (
            serde_json::json!({"function": "theodolite_two_face", "inputs": {"az_deg": 0, "el_deg": 90}}),
            "inputs.el_deg",
        ),
        (
            serde_json::json!({"function": "pentaprism", "inputs": {"a_p_deg": 0, "normal_as": [1, "x"]}}),
            "inputs.normal_as[1]",
        ),
    ];
    for (case, want) in cases {
        let got = eval_one(case.clone());
        let err = got["error"]
            .as_str()
            .unwrap_or_else(|| panic!("{case}: {got}"));
        assert!(err.contains(want), "{case}: {err}");
    }
}

#[test]
fn stdin_and_failed_cases_set_the_exit_status() {
    let doc = r#"{"cases": [
        {"id": "good", "function": "level_offsets", "inputs": {"Vx_ins_as": 1, "Vx_star_as": 4, "Vy_ins_as": 2, "Vy_star_as": -3}},
        {"id": "bad", "function": "shaft_error", "inputs": {"kind": "roll", "angle_deg": 1, "tilt_as": [0, 1]}}
    ]}"#;
    let out = shaftcal(&["model", "eval", "-"], Some(doc));
    assert_eq!(out.status.code(), Some(1));
    let got: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(got["cases"][0]["outputs"]["rho_y_as"], 3.0);
    assert_eq!(got["cases"][0]["outputs"]["rho_x_as"], 5.0);
    let err = got["cases"][1]["error"].as_str().unwrap();
    assert!(err.contains("inputs.kind"), "{err}");

    let out = shaftcal(&["model", "eval"], Some("not json"));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a JSON document"));
}

#[test]
fn budget_writes_curves_plots_and_the_claim_check() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/budget-paper.toml");
    let out = shaftcal(
        &[
            "model",
            "budget",
            "-c",
            cfg.to_str().unwrap(),
            "--out",
            dir.path().to_str().unwrap(),
            "--monte-carlo",
            "500",
            "--threads",
            "2",
        ],
        None,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("6.894\""), "{stdout}");
    assert!(stdout.contains("does not reach 10\""), "{stdout}");
    for f in [
        "budget.csv",
        "budget.json",
        "fig5_level_to_star.svg",
        "fig6_heading_to_ins.svg",
        "fig7_carrier_tilt.svg",
        "monte_carlo_heading.svg",
        "monte_carlo_level.svg",
        "monte_carlo_draws.csv",
        "summary.txt",
    ] {
        let p = dir.path().join(f);
        assert!(p.metadata().map(|m| m.len() > 100).unwrap_or(false), "{f}");
    }
    let csv = std::fs::read_to_string(dir.path().join("budget.csv")).unwrap();
    assert_eq!(csv.lines().count(), 162);
    let draws = std::fs::read_to_string(dir.path().join("monte_carlo_draws.csv")).unwrap();
    assert_eq!(draws.lines().count(), 501);
}

#[test]
fn bad_toml_names_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(
        &cfg,
        "[params]\neps_beta_as = [0.0, 6.0]\neps_theta_as = [0.0, \"7\"]\n",
    )
    .unwrap();
    let out = shaftcal(
        &[
            "model",
            "budget",
            "-c",
            cfg.to_str().unwrap(),
            "--out",
            dir.path().to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml:3:"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_flag_is_a_clear_message_not_a_panic() {
    let out = shaftcal(&["model", "budget", "--points", "1"], None);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("grid.n"), "{err}");
    let out = shaftcal(&["model", "budget", "--eps-theta-as", "7"], None);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("expected 2"));
}

/// A reader who closes the pipe early (`shaftcal model eval doc.json | head -1`) ends the command
/// quietly, not with a panic.
#[test]
fn a_closed_output_pipe_ends_the_command_quietly() {
    // An answer far larger than a pipe holds (64 KiB): whenever the reader closes its end, a
    // write of the answer meets it closed (EPIPE).
    let examples: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(reference("model-eval-examples.json")).unwrap(),
    )
    .unwrap();
    let cases: Vec<serde_json::Value> = (0..200)
        .flat_map(|_| examples["cases"].as_array().unwrap().clone())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let doc = dir.path().join("many.json");
    std::fs::write(&doc, serde_json::json!({ "cases": cases }).to_string()).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(["model", "eval", doc.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn shaftcal");
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
}
