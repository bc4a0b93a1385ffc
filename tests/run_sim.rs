//! `shaftcal run` end to end on the simulated bench, over the real protocols (GeoCOM on
//! pseudo-terminals, CANopen over SLCAN on a pseudo-terminal): the default unit passes and its
//! log re-analyses to the same estimates; Ctrl-C ends in ABORTED with the axes parked; a
//! theodolite that stops answering on its pseudo-terminal ends in ERROR (exit 2) with the reason,
//! the measurements so far in a readable log, and the drives disabled. The other fault cases run
//! in process on virtual time (`tests/run_memory.rs`).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

mod sim_support;

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_shaftcal")
}

fn default_config() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml"),
    )
    .unwrap()
}

/// Run to completion; (exit code, stdout, run folder).
fn run(config: &Path, out: &Path) -> (i32, String, PathBuf) {
    let o = Command::new(bin())
        .args([
            "run",
            config.to_str().unwrap(),
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let dir = run_folder(&stdout);
    (
        o.status.code().unwrap_or(-1),
        stdout + &String::from_utf8_lossy(&o.stderr),
        dir,
    )
}

fn run_folder(stdout: &str) -> PathBuf {
    stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("run folder: "))
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// The one run folder (it holds `report.json`) under `root`.
fn the_only_run_folder(root: &Path) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("report.json").is_file())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs.into_iter().next().unwrap()
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

/// The operator was asked once per set-up, first pointing, re-levelling and INS adjustment (not
/// once per reading), each prompt numbered "k of N" with N what `shaftcal plan` counts, and the
/// run asked exactly N (the default unit needs the two alignment attempts the plan counts on).
fn assert_one_prompt_per_operator_task(cfg: &Path, dir: &Path) -> Vec<String> {
    let tasks: Vec<String> = sim_support::events(dir)
        .into_iter()
        .filter(|t| t.contains("operator task "))
        .collect();
    sim_support::assert_prompts_follow_the_plan(bin(), cfg, &tasks);
    tasks
}

/// The run ended as `kind`, in the three places a tool reads it: `report.json`, the log's result
/// record and `junit.xml`.
fn assert_stop_kind(dir: &Path, kind: &str) {
    let r = report(dir);
    assert_eq!(r["header"]["stop_kind"], kind, "{}", r["header"]);
    let info = shaftcal::record::info(dir.join("run.mcap")).unwrap();
    let result = info.metadata.iter().find(|m| m.name == "result").unwrap();
    assert_eq!(
        result.values.get("kind").map(String::as_str),
        Some(kind),
        "{:?}",
        result.values
    );
    let junit = std::fs::read_to_string(dir.join("junit.xml")).unwrap();
    assert!(
        junit.contains(&format!("name=\"stop_kind\" value=\"{kind}\"")),
        "{junit}"
    );
}

fn assert_torn_down(dir: &Path) {
    let ev = sim_support::events(dir);
    assert!(
        ev.iter()
            .any(|t| t.contains("disabled") || t.contains("teardown problems")),
        "no teardown record: {ev:?}"
    );
}

#[test]
fn default_unit_passes_and_its_log_reanalyses_identically() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("default.toml");
    std::fs::write(&cfg, default_config()).unwrap();
    let (code, out, dir) = run(&cfg, tmp.path());
    assert_eq!(code, 0, "{out}");
    assert!(out.contains("VERDICT: PASS"), "{out}");
    assert_stop_kind(&dir, "completed");
    let tasks = assert_one_prompt_per_operator_task(&cfg, &dir);
    // Far fewer than the sightings (one prompt per reading was 269).
    let sightings = report(&dir)["measurements"].as_array().unwrap().len();
    assert!(3 * tasks.len() < sightings, "{tasks:#?}");
    assert!(
        out.contains("results: run SIM-0001-"),
        "stored in the results: {out}"
    );
    let r = report(&dir);
    assert_eq!(r["verdict"], "PASS");
    assert!(r["measurements"].as_array().unwrap().len() > 200);
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(html.contains("<div class=\"verdict v-PASS\" id=\"verdict\">PASS</div>"));
    // The plan's predictions next to what the run achieved: every step of the plan timed, every
    // estimate's predicted 1σ beside the run's.
    let plan = &r["header"]["plan"];
    assert!(
        plan["predicted_sequential_s"].as_f64().unwrap() > 3600.0,
        "{plan}"
    );
    let steps = plan["steps"].as_array().unwrap();
    assert!(steps.len() >= 9, "{plan}");
    assert!(
        steps.iter().all(|s| s["achieved_s"].as_f64().is_some()),
        "{plan}"
    );
    for s in plan["sigma"].as_array().unwrap() {
        let (p, a) = (
            s["predicted_as"].as_f64().unwrap(),
            s["achieved_as"].as_f64().unwrap(),
        );
        assert!(a / p > 0.5 && a / p < 2.0, "{s}");
    }
    assert!(html.contains("id=\"plan\""));
    assert!(
        html.matches("<svg").count() >= 10,
        "plots of every sweep, fit and residuals"
    );
    let junit = std::fs::read_to_string(dir.join("junit.xml")).unwrap();
    assert_eq!(
        junit.matches("<testcase").count(),
        r["evaluation"]["requirements"].as_array().unwrap().len()
    );
    assert!(
        std::fs::read_to_string(dir.join("compensation.toml"))
            .unwrap()
            .contains("[eps_theta]")
    );
    sim_support::assert_log_healthy_with_measurements(&dir);
    assert_torn_down(&dir);
    // An instrument left at its station is turned back onto a target it read there by the run
    // itself (AUT_MakePositioning, RPC 9027), on the simulated bench as on a real one.
    let positionings =
        shaftcal::record::read_messages(dir.join("run.mcap"), "/theodolite/exchange")
            .unwrap()
            .into_iter()
            .filter(|m| m.payload["rpc"] == 9027)
            .count();
    assert!(positionings > 0, "no GeoCOM positioning in the log");

    // Re-analysis from the log alone gives the same estimates and verdict.
    let a = Command::new(bin())
        .args(["analyze", dir.join("run.mcap").to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&a.stdout);
    assert_eq!(
        a.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&a.stderr)
    );
    assert!(text.contains("identical to the recorded ones"), "{text}");
    let again = report(&dir.join("analysis"));
    assert_eq!(
        again["evaluation"]["eps_theta"],
        r["evaluation"]["eps_theta"]
    );
    assert_eq!(again["evaluation"]["offsets"], r["evaluation"]["offsets"]);
}

/// Start a run, wait for the INS azimuth sweep, send `signals` (one after the other, 30 ms
/// apart) and check that it ends ABORTED with every axis parked and disabled.
/// Start a default run with its folder under `root` and wait for the INS azimuth sweep to start
/// (the plain step lines on standard error). Returns the child, the rest of its standard error
/// and the lines seen so far.
fn run_until_the_ins_sweep(
    root: &Path,
) -> (
    std::process::Child,
    BufReader<std::process::ChildStderr>,
    Vec<String>,
) {
    let cfg = root.join("default.toml");
    std::fs::write(&cfg, default_config()).unwrap();
    let mut child = Command::new(bin())
        .args([
            "run",
            cfg.to_str().unwrap(),
            "--out",
            root.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut seen = Vec::new();
    for line in (&mut stderr).lines() {
        let line = line.unwrap();
        seen.push(line.clone());
        if line.starts_with("step: 6 INS azimuth shaft") {
            break;
        }
    }
    assert!(seen.last().unwrap().starts_with("step: 6"), "{seen:?}");
    (child, stderr, seen)
}

fn signalled_during_a_sweep(signals: &[&str]) {
    signalled(signals, false);
}

/// As [`signalled_during_a_sweep`]; with `console_gone` nobody reads the run's standard output
/// and error any more when the signal arrives (a terminal closed: what SIGHUP means).
fn signalled(signals: &[&str], console_gone: bool) {
    let tmp = tempfile::tempdir().unwrap();
    let (mut child, stderr, mut seen) = run_until_the_ins_sweep(tmp.path());
    // Keep reading standard error so the child never blocks on a full pipe, and so a failure
    // shows what it said; or close it, and standard output with it.
    let rest = if console_gone {
        drop(stderr);
        drop(child.stdout.take());
        None
    } else {
        Some(std::thread::spawn(move || {
            stderr.lines().map_while(Result::ok).collect::<Vec<_>>()
        }))
    };
    for (k, sig) in signals.iter().enumerate() {
        if k > 0 {
            std::thread::sleep(std::time::Duration::from_millis(30));
        }
        let status = Command::new("kill")
            .args([&format!("-{sig}"), &child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
    }
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    if let Some(rest) = rest {
        seen.extend(rest.join().unwrap());
    }
    let stderr = seen.join("\n");
    assert_eq!(out.status.code(), Some(3), "{stdout}\n{stderr}");
    let dir = if console_gone {
        the_only_run_folder(tmp.path())
    } else {
        assert!(stdout.contains("VERDICT: ABORTED"), "{stdout}");
        run_folder(&stdout)
    };
    assert_eq!(report(&dir)["verdict"], "ABORTED");
    assert_stop_kind(&dir, "aborted");
    sim_support::assert_log_healthy_with_measurements(&dir);
    let ev = sim_support::events(&dir);
    assert!(
        ev.iter()
            .any(|t| t.ends_with("parked; disabled ins_azimuth, star_azimuth, star_pitch")),
        "{ev:?}"
    );
}

#[test]
fn ctrl_c_during_a_sweep_ends_aborted_with_the_axes_parked() {
    signalled_during_a_sweep(&["INT"]);
}

#[test]
fn a_second_ctrl_c_during_the_teardown_does_not_skip_the_disable() {
    signalled_during_a_sweep(&["INT", "INT", "INT"]);
}

#[test]
fn a_hang_up_with_the_console_gone_still_parks_disables_and_reports() {
    signalled(&["HUP"], true);
}

#[test]
fn sigterm_and_sighup_end_a_run_like_ctrl_c() {
    signalled_during_a_sweep(&["TERM"]);
    signalled_during_a_sweep(&["HUP"]);
}

fn faulted(fault: &str) -> (serde_json::Value, String, PathBuf, tempfile::TempDir) {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("fault.toml");
    std::fs::write(
        &cfg,
        format!("{}\n[sim.fault]\n{fault}\n", default_config()),
    )
    .unwrap();
    let (code, out, dir) = run(&cfg, tmp.path());
    assert_eq!(code, 2, "{out}");
    assert!(out.contains("VERDICT: ERROR"), "{out}");
    let r = report(&dir);
    assert_eq!(r["verdict"], "ERROR");
    sim_support::assert_log_healthy_with_measurements(&dir);
    assert_torn_down(&dir);
    (r, out, dir, tmp)
}

#[test]
fn a_theodolite_that_stops_answering_ends_in_error() {
    let (r, out, dir, _tmp) =
        faulted("kind = \"theodolite_silent\"\nafter_moves = 20\ninstrument = \"T1\"");
    assert_stop_kind(&dir, "theodolite_timeout");
    let why = r["header"]["stop_reason"].as_str().unwrap();
    assert!(why.contains("theodolite T1"), "{why}\n{out}");
}

#[test]
fn out_of_spec_unit_fails_on_the_pitch_shaft_tilt() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/out-of-spec.toml");
    let (code, out, dir) = run(&cfg, tmp.path());
    assert_eq!(code, 1, "{out}");
    assert!(out.contains("VERDICT: FAIL"), "{out}");
    let r = report(&dir);
    let failed: Vec<&str> = r["evaluation"]["requirements"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|q| q["outcome"] == "FAIL")
        .map(|q| q["id"].as_str().unwrap())
        .collect();
    assert_eq!(failed, ["pitch_shaft_tilt"], "{out}");
    let junit = std::fs::read_to_string(dir.join("junit.xml")).unwrap();
    assert_eq!(junit.matches("<failure").count(), 1);
}

#[test]
fn ad_hoc_sweep_is_recorded() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("default.toml");
    std::fs::write(&cfg, default_config()).unwrap();
    let o = Command::new(bin())
        .args([
            "sweep",
            cfg.to_str().unwrap(),
            "--axis",
            "star_pitch",
            "--from",
            "-80",
            "--to",
            "80",
            "--step",
            "40",
            "--station",
            "S5",
            "--out",
            tmp.path().to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains(": 5 positions"), "{text}");
    let csv_path = text
        .lines()
        .find_map(|l| {
            l.trim()
                .strip_suffix("sweep.csv")
                .map(|d| format!("{d}sweep.csv"))
        })
        .unwrap();
    let csv = std::fs::read_to_string(&csv_path).unwrap();
    assert_eq!(csv.lines().count(), 6, "{csv}");
    // The reached positions are the commanded ones.
    for (line, want) in csv.lines().skip(1).zip([-80.0, -40.0, 0.0, 40.0, 80.0]) {
        let actual: f64 = line.split(',').nth(1).unwrap().parse().unwrap();
        assert!((actual - want).abs() < 1e-3, "{line}");
    }
    // Refused before anything moves: outside the axis limits.
    let o = Command::new(bin())
        .args([
            "sweep",
            cfg.to_str().unwrap(),
            "--axis",
            "star_pitch",
            "--from",
            "-89",
            "--to",
            "0",
            "--step",
            "10",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("outside the star_pitch limits"));
}

/// An ad-hoc sweep is one step: the operator who answers its set-up with "skip the step" stops
/// it, and it ends ABORTED (exit 3) with the stop kind `aborted`, after the teardown.
#[test]
fn a_sweep_the_operator_skips_ends_aborted() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("default.toml");
    std::fs::write(&cfg, default_config() + "\n[sim.operator]\nskip_at = [1]\n").unwrap();
    let o = Command::new(bin())
        .args(["sweep", cfg.to_str().unwrap(), "--axis", "star_pitch"])
        .args([
            "--from",
            "-40",
            "--to",
            "40",
            "--step",
            "40",
            "--station",
            "S5",
        ])
        .args(["--out", tmp.path().to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains(": 0 positions"), "{text}");
    assert!(text.contains("teardown: "), "{text}");
    let log = text
        .lines()
        .find_map(|l| l.trim().strip_suffix(".mcap").map(|p| format!("{p}.mcap")))
        .unwrap();
    let info = shaftcal::record::info(&log).unwrap();
    let result = info.metadata.iter().find(|m| m.name == "result").unwrap();
    assert_eq!(
        result.values.get("kind").map(String::as_str),
        Some("aborted")
    );
    assert_eq!(
        result.values.get("outcome").map(String::as_str),
        Some("ABORTED"),
        "{:?}",
        result.values
    );
}

/// Over several seeds, every injected tilt and offset is recovered within three reported
/// standard deviations, and the reported standard deviations agree with the scatter (within
/// 30 %), end to end over the protocols. The runs go in parallel: they mostly wait on the
/// emulated wire time.
#[test]
fn estimates_are_recovered_within_their_sigmas_over_seeds() {
    let tmp = tempfile::tempdir().unwrap();
    let seeds = [2u64, 3, 4, 5];
    let handles: Vec<_> = seeds
        .iter()
        .map(|&seed| {
            let cfg = tmp.path().join(format!("seed{seed}.toml"));
            let text = default_config().replacen("\nseed = 1\n", &format!("\nseed = {seed}\n"), 1);
            assert!(text.contains(&format!("\nseed = {seed}\n")));
            std::fs::write(&cfg, text).unwrap();
            let out = tmp.path().join(format!("out{seed}"));
            std::thread::spawn(move || run(&cfg, &out))
        })
        .collect();
    let truth = shaftcal::config::BenchConfig::from_toml(&default_config(), "default.toml")
        .unwrap()
        .sim
        .unwrap()
        .truth;
    let mut z = Vec::new();
    for (seed, h) in seeds.iter().zip(handles) {
        let (code, out, dir) = h.join().unwrap();
        assert_eq!(code, 0, "seed {seed}: {out}");
        let e = &report(&dir)["evaluation"];
        let f = |v: &serde_json::Value| v.as_f64().unwrap();
        let mut push = |what: &str, est: f64, sigma: f64, truth: f64| {
            let zk = (est - truth) / sigma;
            assert!(
                zk.abs() < 3.0,
                "seed {seed} {what}: {est} ± {sigma} vs {truth}"
            );
            z.push(zk);
        };
        for (key, truth) in [
            ("ins_shaft", truth.eps_beta_as),
            ("star_shaft", truth.eps_gamma_as),
        ] {
            let t = &e[key]["tilt"];
            for k in 0..2 {
                push(key, f(&t["value_as"][k]), f(&t["sigma_as"][k]), truth[k]);
            }
        }
        for (k, truth) in truth.eps_theta_as.into_iter().enumerate() {
            push(
                "eps_theta",
                f(&e["eps_theta"]["value_as"][k]),
                f(&e["eps_theta"]["sigma_as"][k]),
                truth,
            );
        }
        let o = &e["offsets"];
        push("rho_x", f(&o["rho_x_as"]), f(&o["rho_x_sigma_as"]), 35.0);
        push("rho_y", f(&o["rho_y_as"]), f(&o["rho_y_sigma_as"]), -20.0);
        push(
            "dH_z",
            f(&o["dh_z_deg"]) * 3600.0,
            f(&o["dh_sigma_as"]),
            0.6 * 3600.0,
        );
    }
    let rms = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    assert!(
        (0.7..=1.3).contains(&rms),
        "RMS of the normalised errors {rms}: {z:?}"
    );
}

/// Bench health at the start of a run: a theodolite whose collimation in the last stored run has
/// moved beyond the tolerance from its certified value is named before anything moves.
#[test]
fn a_theodolite_moved_from_its_certificate_is_warned_at_the_start_of_the_next_run() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("default.toml");
    // The simulated T1 (serial 362514) has a collimation error of a few arcseconds; its
    // "certificate" says 60" more.
    let certified = "\n[results.reference.362514]\ncollimation_as = 60.0\nindex_as = 0.0\n";
    std::fs::write(&cfg, format!("{}{certified}", default_config())).unwrap();
    let (code, first, _) = run(&cfg, tmp.path());
    assert_eq!(code, 0, "{first}");
    assert!(
        !first.contains("warning: theodolite"),
        "nothing stored yet: {first}"
    );
    let (code, second, _) = run(&cfg, tmp.path());
    assert_eq!(code, 0, "a warning does not stop the run: {second}");
    let warning = second
        .lines()
        .find(|l| l.starts_with("warning: theodolite 362514 (TM30): collimation"))
        .unwrap_or_else(|| panic!("no bench-health warning: {second}"));
    assert!(
        warning.contains("beyond the 5\" tolerance: service or re-calibrate"),
        "{warning}"
    );
    assert!(!second.contains("warning: theodolite 362515"), "{second}");
}

/// A run killed in step 6 (no teardown, no summary) leaves `run.mcap.part`; `mcap recover` makes
/// it a valid log, and `analyze` evaluates what it measured: the steps before the kill, the rest
/// reported as not measured, the verdict ERROR.
#[test]
fn a_killed_runs_recovered_log_is_analysed_for_what_it_measured() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("default.toml");
    std::fs::write(&cfg, default_config()).unwrap();
    let mut child = Command::new(bin())
        .args(["run", cfg.to_str().unwrap(), "--out"])
        .arg(tmp.path())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    for line in (&mut stderr).lines() {
        if line.unwrap().starts_with("step: 6 INS azimuth shaft") {
            break;
        }
    }
    // Let a few sightings of step 6 reach the log (it flushes every second).
    std::thread::sleep(std::time::Duration::from_millis(2500));
    child.kill().unwrap();
    child.wait().unwrap();
    let part = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().path().join("run.mcap.part"))
        .find(|p| p.is_file())
        .expect("the killed run left run.mcap.part");
    let recovered = tmp.path().join("recovered.mcap");
    let o = Command::new(bin())
        .args(["mcap", "recover"])
        .arg(&part)
        .arg("--out")
        .arg(&recovered)
        .output()
        .unwrap();
    // Exit 3: recovered, with the killed writer's unfinished chunk lost.
    assert!(
        matches!(o.status.code(), Some(0 | 3)) && recovered.is_file(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let out = tmp.path().join("analysis");
    let a = Command::new(bin())
        .arg("analyze")
        .arg(&recovered)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&a.stdout);
    let err = String::from_utf8_lossy(&a.stderr);
    assert_eq!(a.status.code(), Some(2), "ERROR: {text}\n{err}");
    assert!(text.contains("the run was interrupted: "), "{text}\n{err}");
    assert!(
        text.contains("not measured: 7 star azimuth shaft"),
        "{text}"
    );
    assert!(!text.contains("not measured: 1-3"), "{text}");
    let r = report(&out);
    assert_eq!(r["verdict"], "ERROR");
    assert_eq!(r["header"]["stop_kind"], "interrupted");
    assert!(
        r["header"]["stop_reason"]
            .as_str()
            .unwrap()
            .contains("interrupted"),
        "{}",
        r["header"]["stop_reason"]
    );
    // What was measured is evaluated: the alignment and the offsets.
    assert!(
        r["evaluation"]["offsets"].is_object(),
        "{}",
        r["evaluation"]
    );
}

/// A host stall (the whole process stopped for 1.5 s, as a swapping or debugged machine does,
/// here with SIGSTOP/SIGCONT in the INS azimuth sweep) is detected by the CANopen master's
/// watchdog and recorded in the run's log as a warning with how late it woke; the heartbeats that
/// waited meanwhile are judged only after they are read, so no drive is declared lost, and the
/// run goes on to its verdict.
#[test]
fn a_host_stall_is_recorded_and_loses_no_drive() {
    let tmp = tempfile::tempdir().unwrap();
    let (child, stderr, mut seen) = run_until_the_ins_sweep(tmp.path());
    let rest = std::thread::spawn(move || stderr.lines().map_while(Result::ok).collect::<Vec<_>>());
    let pid = child.id().to_string();
    let kill = |sig: &str| {
        assert!(
            Command::new("kill")
                .args([sig, &pid])
                .status()
                .unwrap()
                .success()
        );
    };
    kill("-STOP");
    std::thread::sleep(std::time::Duration::from_millis(1500));
    kill("-CONT");
    let out = child.wait_with_output().unwrap();
    seen.extend(rest.join().unwrap());
    let stdout = String::from_utf8_lossy(&out.stdout);
    let all = format!("{stdout}\n{}", seen.join("\n"));
    let dir = run_folder(&stdout);
    let logs = shaftcal::record::read_messages(dir.join("run.mcap"), "/log").unwrap();
    let stalls: Vec<f64> = logs
        .iter()
        .filter(|m| {
            m.payload["message"]
                .as_str()
                .unwrap_or_default()
                .contains("host stall")
        })
        .map(|m| {
            assert_eq!(m.payload["level"], 3, "a warning: {}", m.payload);
            // "host stall: this process was not scheduled late_ms=1501.2"
            let text = m.payload["message"].as_str().unwrap_or_default();
            text.split_once("late_ms=")
                .and_then(|(_, v)| v.split_whitespace().next()?.parse::<f64>().ok())
                .unwrap_or_else(|| panic!("no late_ms in {text:?}"))
        })
        .collect();
    assert!(
        stalls.iter().any(|&l| l >= 1000.0),
        "no host stall of ≥ 1 s in /log: {stalls:?}\n{all}"
    );
    assert!(
        !all.contains("heartbeat lost"),
        "a drive was declared lost: {all}"
    );
    assert_eq!(out.status.code(), Some(0), "{all}");
    assert_eq!(report(&dir)["verdict"], "PASS");
}

/// The unit serial from the command line names the run, its reports and log; an instrument that
/// is not the one the configuration names (here T2's serial number configured for T1) stops the
/// run at the connect, before anything moves.
#[test]
fn the_serial_comes_from_the_command_line_and_a_wrong_instrument_refuses_to_start() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("wrong.toml");
    let text = default_config().replacen(
        "[theodolites.T1]",
        "[theodolites.T1]\nserial = 362515\nmodel = \"TM30\"",
        1,
    );
    assert_ne!(
        text,
        default_config(),
        "the configuration has a [theodolites.T1] table"
    );
    std::fs::write(&cfg, text).unwrap();
    let o = Command::new(bin())
        .args([
            "run",
            cfg.to_str().unwrap(),
            "--quiet",
            "--serial",
            "UNIT-0042",
        ])
        .arg("--out")
        .arg(tmp.path())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{out}");
    let dir = run_folder(&out);
    assert!(
        dir.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("UNIT-0042-"),
        "{out}"
    );
    let r = report(&dir);
    assert_eq!(r["header"]["unit_serial"], "UNIT-0042");
    assert_stop_kind(&dir, "connect_failed");
    let why = r["header"]["stop_reason"].as_str().unwrap();
    assert!(
        why.contains("theodolite T1") && why.contains("362514") && why.contains("362515"),
        "{why}"
    );
    assert!(r["measurements"].as_array().unwrap().is_empty());
    // A serial that is not one is refused before anything starts.
    let o = Command::new(bin())
        .args([
            "run",
            cfg.to_str().unwrap(),
            "--quiet",
            "--serial",
            "unit 42; rm",
        ])
        .arg("--out")
        .arg(tmp.path())
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--serial"));
}

/// A manual (non-motorized) theodolite: the operator is asked for every face change and every
/// pointing of it, the angles are read over GeoCOM, and the simulated operator turns the
/// simulated instrument; the run passes with the plan's count of operator tasks.
#[test]
fn a_manual_theodolite_is_turned_by_the_operator() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("manual.toml");
    let text =
        default_config().replacen("[theodolites.T2]", "[theodolites.T2]\nmotorized = false", 1);
    assert_ne!(text, default_config());
    std::fs::write(&cfg, text).unwrap();
    let (code, out, dir) = run(&cfg, tmp.path());
    assert_eq!(code, 0, "{out}");
    let tasks = assert_one_prompt_per_operator_task(&cfg, &dir);
    let turns = tasks
        .iter()
        .filter(|t| t.contains(": turn T2 to face "))
        .count();
    let t2_pairs: usize = report(&dir)["measurements"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["instrument"] == "T2")
        .map(|m| m["pairs"].as_array().map_or(1, Vec::len))
        .sum();
    assert!(
        turns > 0 && !tasks.iter().any(|t| t.contains(": turn T1 ")),
        "{tasks:#?}"
    );
    // One face change per face pair of T2.
    if t2_pairs > 0 {
        assert_eq!(turns, t2_pairs, "{tasks:#?}");
    }
}

/// The operator answers "repeat" at one prompt and "skip" at another (`[sim.operator]`): the
/// step of the first starts again and is measured whole as attempt 2, the step of the second is
/// left out and recorded; what both set aside is in the log and out of the evaluation, the run
/// ends ERROR (a skipped step's requirements are not measured), and `analyze` of the log gives
/// the same estimates and verdict.
#[test]
fn an_operator_who_repeats_one_step_and_skips_another_is_recorded_and_reanalysed() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("answers.toml");
    let text = default_config() + "\n[sim.operator]\nrepeat_at = [9]\nskip_at = [30]\n";
    std::fs::write(&cfg, text).unwrap();
    let (code, out, dir) = run(&cfg, tmp.path());
    assert_eq!(code, 2, "{out}");
    assert_stop_kind(&dir, "completed");
    let log = dir.join("run.mcap");
    let events = shaftcal::record::read_messages(&log, "/procedure/event").unwrap();
    // Each answer follows its prompt; the step each one interrupted, from the step starts.
    let (mut step, mut repeated, mut skipped) = (String::new(), None, None);
    let mut answers = Vec::new();
    for e in &events {
        let p = &e.payload;
        let text = p["text"].as_str().unwrap_or_default();
        match p["kind"].as_str().unwrap() {
            "step_start" => step = p["step"].as_str().unwrap().to_string(),
            "answer" => answers.push(text.to_string()),
            "step_repeated" => {
                assert_eq!(p["step"], step.as_str(), "{p}");
                assert_eq!(answers.len(), 9, "repeat answered at task 9: {answers:?}");
                assert_eq!(p["attempt"], 1);
                repeated = Some(step.clone());
            }
            "step_skipped" => {
                assert_eq!(p["step"], step.as_str(), "{p}");
                assert_eq!(answers.len(), 30, "skip answered at task 30: {answers:?}");
                skipped = Some(step.clone());
            }
            _ => {}
        }
    }
    let (repeated, skipped) = (
        repeated.expect("a step repeated"),
        skipped.expect("skipped"),
    );
    assert_ne!(repeated, skipped);
    assert_eq!(answers[8], "repeat");
    assert_eq!(answers[29], "skip");
    assert_eq!(
        answers.iter().filter(|a| *a == "done").count(),
        answers.len() - 2
    );
    let restarted = events.iter().any(|e| {
        e.payload["kind"] == "step_start"
            && e.payload["step"] == repeated.as_str()
            && e.payload["attempt"] == 2
    });
    assert!(restarted, "{repeated} started again as attempt 2");

    // The log keeps every sighting; the report only those kept.
    let logged = shaftcal::record::read_messages(&log, "/procedure/measurement").unwrap();
    let r = report(&dir);
    let kept = r["measurements"].as_array().unwrap();
    let set_aside = logged.len() - kept.len();
    assert!(set_aside > 0, "something was set aside");
    let title_of = |m: &serde_json::Value| {
        let key = m["step"].as_str().unwrap().to_string();
        serde_json::from_value::<shaftcal::procedure::measure::Step>(key.into())
            .unwrap()
            .title()
    };
    assert!(kept.iter().all(|m| title_of(m) != skipped), "{skipped}");
    assert!(
        kept.iter()
            .filter(|m| title_of(m) == repeated)
            .all(|m| m["attempt"] == 2)
    );
    assert!(
        logged
            .iter()
            .any(|m| title_of(&m.payload) == repeated && m.payload["attempt"] == 1)
    );
    assert_eq!(r["verdict"], "ERROR");
    let e = &r["evaluation"];
    assert_eq!(e["skipped_steps"].as_array().unwrap().len(), 1, "{e}");
    let not_measured: Vec<_> = e["requirements"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|q| {
            q["detail"]
                .as_str()
                .unwrap()
                .contains("the operator skipped step")
        })
        .collect();
    assert!(!not_measured.is_empty(), "{}", e["requirements"]);
    assert!(not_measured.iter().all(|q| q["outcome"] == "ERROR"));
    sim_support::assert_log_healthy_with_measurements(&dir);
    assert_torn_down(&dir);

    let a = Command::new(bin())
        .args(["analyze", log.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&a.stdout);
    assert!(text.contains("identical to the recorded ones"), "{text}");
    assert!(
        text.contains(&format!(
            "{set_aside} sightings of repeated or skipped steps set aside"
        )),
        "{text}"
    );
    let again = report(&dir.join("analysis"));
    assert_eq!(again["verdict"], "ERROR");
    assert_eq!(again["evaluation"]["skipped_steps"], e["skipped_steps"]);
    assert_eq!(again["evaluation"]["requirements"], e["requirements"]);
}
