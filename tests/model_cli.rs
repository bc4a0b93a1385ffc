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

#[test]
fn worked_examples_reproduce_within_their_tolerances() {
    let path = reference("model-eval-examples.json");
    let text = std::fs::read_to_string(&path).expect("tests/data/model-eval-examples.json in the repository");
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
        let tol = want["tol"].as_f64().unwrap();
        for (key, value) in want["expected"].as_object().unwrap() {
            let h = &have["outputs"][key];
            let pairs: Vec<(f64, f64)> = match value {
                serde_json::Value::Array(v) => v
                    .iter()
                    .zip(h.as_array().unwrap())
                    .map(|(a, b)| (a.as_f64().unwrap(), b.as_f64().unwrap()))
                    .collect(),
                v => vec![(v.as_f64().unwrap(), h.as_f64().unwrap())],
            };
            for (a, b) in pairs {
                assert!((a - b).abs() <= tol, "{} {key}: {a} vs {b}", want["id"]);
            }
        }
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
