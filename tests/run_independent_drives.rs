//! A whole `shaftcal run` with `backend = "hardware"` against drives that are not the project's
//! own: three CiA 402 drives built on python-canopen (`tests/python/canopen_drives.py`) behind
//! an SLCAN adapter on a pseudo-terminal. The theodolites are the simulated ones of
//! `shaftcal sim serve --can none`, which see the shaft angles the Python drives report, and the
//! operator is this test: it answers every console prompt the way a person at the bench would
//! (sets the instrument up with the control command `point`, adjusts the INS with `set_truth`).
//!
//! The run must complete and pass, asking once per set-up (as `shaftcal plan` counts) and never
//! once per reading; and when every drive faults mid-run it must stop in ERROR with the kind
//! `drive_fault`, the log readable. The test needs `python3` with `canopen` and `python-can`, so it is
//! `#[ignore]`d for machines without them; `.ci/run` runs it.

mod python_support;
mod sim_support;

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use shaftcal::procedure::bench::{StationId, Target};
use sim_support::{SimServe, lines_of, next_json};

/// A bound on the whole run, far above what it takes, so a hang fails instead of blocking CI.
const RUN_BOUND: Duration = Duration::from_secs(900);

fn manifest() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The Python drives, on their SLCAN pseudo-terminal.
struct Drives {
    child: Child,
    slcan: String,
    _lines: mpsc::Receiver<String>,
}

impl Drives {
    fn start(shafts_socket: &Path) -> Drives {
        let mut child = Command::new("python3")
            .arg(manifest().join("tests/python/canopen_drives.py"))
            .args([
                "--bus",
                "slcan-pty",
                "--time-scale",
                "50",
                "--shafts-socket",
            ])
            .arg(shafts_socket)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("python3 starts");
        let lines = lines_of(child.stdout.take().unwrap());
        let first = next_json(&lines, "canopen_drives.py");
        let slcan = first["slcan"].as_str().expect("the SLCAN pty").to_string();
        Drives {
            child,
            slcan,
            _lines: lines,
        }
    }
}

impl Drives {
    /// Every drive into Fault (the script's SIGUSR1).
    fn fault_all(&self) {
        let ok = Command::new("kill")
            .args(["-USR1", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
    }
}

impl Drop for Drives {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A client of `sim serve`'s control socket (one of several: the drives hold another).
struct Control {
    wr: UnixStream,
    rd: BufReader<UnixStream>,
    next_id: u64,
}

impl Control {
    fn connect(path: &Path) -> Control {
        let wr = UnixStream::connect(path).expect("the control socket");
        let rd = BufReader::new(wr.try_clone().unwrap());
        Control { wr, rd, next_id: 0 }
    }

    fn ok(&mut self, mut c: Value) -> Value {
        self.next_id += 1;
        c["id"] = json!(format!("operator-{}", self.next_id));
        writeln!(self.wr, "{c}").unwrap();
        let mut line = String::new();
        self.rd.read_line(&mut line).unwrap();
        let r: Value = serde_json::from_str(&line).unwrap();
        assert_eq!(r["id"], c["id"], "{r}");
        assert_eq!(r["ok"], true, "{c} → {r}");
        r
    }
}

/// The word after `marker` in `msg`, without trailing punctuation.
fn word_after<'a>(msg: &'a str, marker: &str) -> Option<&'a str> {
    let rest = &msg[msg.find(marker)? + marker.len()..];
    let w = rest.split_whitespace().next()?;
    Some(w.trim_end_matches([',', '.', ')']))
}

/// The target a prompt names ("… on <its description>").
fn target_in(msg: &str) -> Target {
    Target::all()
        .find(|t| msg.contains(&format!(" on {}", t.describe())))
        .unwrap_or_else(|| panic!("no target in {msg:?}"))
}

/// The signed arcseconds after `name ` in the INS prompt (`roll +12.3"`).
fn arcsec_after(msg: &str, name: &str) -> f64 {
    word_after(msg, &format!("{name} "))
        .and_then(|w| w.trim_end_matches(['"', ',']).parse().ok())
        .unwrap_or_else(|| panic!("no {name} in {msg:?}"))
}

/// What a person at the bench does for one prompt, on the simulated instruments.
fn do_task(ctl: &mut Control, msg: &str) {
    let task = msg
        .split_once("operator task ")
        .and_then(|(_, t)| t.split_once(": "))
        .map_or(msg, |(_, t)| t);
    if task.starts_with("set up ") || task.starts_with("point ") || task.starts_with("re-level ") {
        let name = task
            .split_whitespace()
            .nth(if task.starts_with("set up ") { 2 } else { 1 });
        let station: StationId = serde_json::from_value(json!(
            word_after(task, "at station ").unwrap_or_else(|| panic!("no station in {msg:?}"))
        ))
        .unwrap();
        ctl.ok(json!({
            "cmd": "point",
            "theodolite": name.unwrap(),
            "station": station,
            "target": target_in(task),
        }));
    } else if task.starts_with("adjust the INS case") {
        let truth = ctl.ok(json!({"cmd": "truth"}));
        let mut xi: Vec<f64> =
            serde_json::from_value(truth["truth"]["ins_misalignment_as"].clone()).unwrap();
        for (x, name) in xi.iter_mut().zip(["roll", "pitch", "heading"]) {
            *x += arcsec_after(task, name);
        }
        ctl.ok(json!({"cmd": "set_truth", "truth": {"ins_misalignment_as": xi}}));
    } else {
        panic!("a prompt this operator does not know: {msg:?}");
    }
}

/// The hardware configuration of this bench: the default unit, its theodolites on the
/// simulator's pseudo-terminals, its drives behind the Python SLCAN adapter.
fn hardware_config(dir: &Path, theodolites: &Value, slcan: &str) -> PathBuf {
    use toml::Value as T;
    let mut doc: toml::Table = toml::from_str(
        &std::fs::read_to_string(manifest().join("bench-configs/default.toml")).unwrap(),
    )
    .unwrap();
    doc.insert("backend".into(), T::from("hardware"));
    let table = |doc: &mut toml::Table, key: &str| -> toml::Table {
        doc.get(key).and_then(T::as_table).cloned().unwrap()
    };
    let mut instruments = table(&mut doc, "theodolites");
    for (name, path) in theodolites.as_object().unwrap() {
        let t = instruments.get_mut(name).and_then(T::as_table_mut).unwrap();
        t.insert("port".into(), T::from(path.as_str().unwrap()));
    }
    doc.insert("theodolites".into(), T::Table(instruments));
    let mut can = table(&mut doc, "can");
    can.insert("transport".into(), T::from("slcan"));
    can.insert("port".into(), T::from(slcan));
    doc.insert("can".into(), T::Table(can));
    let path = dir.join("hardware.toml");
    std::fs::write(&path, toml::to_string(&doc).unwrap()).unwrap();
    path
}

/// The bench of these tests: the simulator's theodolites, the Python drives, the hardware
/// configuration that names them.
struct HardwareBench {
    tmp: tempfile::TempDir,
    sim: SimServe,
    drives: Drives,
    socket: PathBuf,
    cfg: PathBuf,
}

impl HardwareBench {
    fn start() -> HardwareBench {
        python_support::require_python_module("canopen", "canopen");
        python_support::require_python_module("can", "python-can");
        let tmp = tempfile::tempdir().unwrap();
        let socket = tmp.path().join("control.sock");
        let default_cfg = manifest().join("bench-configs/default.toml");
        let sim = SimServe::start(
            &[
                default_cfg.to_str().unwrap(),
                "--can",
                "none",
                "--control-socket",
                socket.to_str().unwrap(),
            ],
            false,
        );
        assert_eq!(sim.endpoints["can"], json!({"external": true}));
        let drives = Drives::start(&socket);
        let cfg = hardware_config(tmp.path(), &sim.endpoints["theodolites"], &drives.slcan);
        HardwareBench {
            tmp,
            sim,
            drives,
            socket,
            cfg,
        }
    }

    /// `shaftcal run` with this test as the operator, who answers the k-th prompt (1-based) with
    /// what `answers` gives for k and every other with Enter (done); `after_prompt(k, drives)` runs
    /// after the k-th prompt was answered.
    fn run(
        &mut self,
        answers: &[(usize, &str)],
        mut after_prompt: impl FnMut(usize, &Drives),
    ) -> RunOutcome {
        let mut run = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
            .arg("run")
            .arg(&self.cfg)
            .args(["--quiet", "--out"])
            .arg(self.tmp.path().join("runs"))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = lines_of(run.stdout.take().unwrap());
        let stderr = lines_of(run.stderr.take().unwrap());
        let mut console_in = run.stdin.take().unwrap();
        let mut ctl = Control::connect(&self.socket);
        let mut prompts = Vec::new();
        let mut console = Vec::new();
        let end = Instant::now() + RUN_BOUND;
        loop {
            match stderr.recv_timeout(Duration::from_millis(200)) {
                Ok(line) => {
                    if let Some(msg) = line.strip_prefix(">>> ") {
                        do_task(&mut ctl, msg);
                        prompts.push(msg.to_string());
                        let answer = answers
                            .iter()
                            .find(|(k, _)| *k == prompts.len())
                            .map_or("", |(_, a)| *a);
                        // A run that already stopped reads no more answers.
                        let _ = writeln!(console_in, "{answer}").and_then(|()| console_in.flush());
                        after_prompt(prompts.len(), &self.drives);
                    }
                    console.push(line);
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            if Instant::now() > end {
                let _ = run.kill();
                panic!("the run did not end within {RUN_BOUND:?}: {console:#?}");
            }
        }
        let status = run.wait().unwrap();
        let stdout: Vec<String> = stdout.try_iter().collect();
        let dir = stdout
            .iter()
            .find_map(|l| l.trim().strip_prefix("run folder: "))
            .map(PathBuf::from)
            .unwrap_or_else(|| panic!("no run folder in {stdout:#?}\n{console:#?}"));
        let report: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap())
                .unwrap();
        RunOutcome {
            code: status.code(),
            prompts,
            console,
            stdout,
            report,
            dir,
        }
    }

    fn stop(self) {
        drop(self.drives);
        assert!(self.sim.signal("TERM").success());
    }
}

/// What a run left.
struct RunOutcome {
    code: Option<i32>,
    prompts: Vec<String>,
    console: Vec<String>,
    stdout: Vec<String>,
    report: Value,
    dir: PathBuf,
}

impl RunOutcome {
    /// The run exited with `code`; else its standard output and console in the failure.
    fn assert_exit(&self, code: i32) {
        assert_eq!(
            self.code,
            Some(code),
            "stdout {:#?}\nconsole {:#?}",
            self.stdout,
            self.console
        );
    }
}

#[test]
#[ignore = "needs python3 with canopen and python-can (pip install canopen python-can); .ci/run runs it"]
fn a_hardware_run_against_python_canopen_drives_asks_once_per_set_up_and_passes() {
    let mut bench = HardwareBench::start();
    let run = bench.run(&[], |_, _| {});
    run.assert_exit(0);

    // One prompt per operator task, numbered "k of N" with N what `shaftcal plan` counts.
    let prompts = &run.prompts;
    let plan = sim_support::assert_prompts_follow_the_plan(
        env!("CARGO_BIN_EXE_shaftcal"),
        &bench.cfg,
        prompts,
    );
    let set_ups = plan["plan"]["setups"].as_array().map_or(0, Vec::len);
    eprintln!(
        "{} prompts, {set_ups} of them set-ups, for {} steps",
        prompts.len(),
        plan["plan"]["steps"].as_array().map_or(0, Vec::len)
    );

    // The run completed and the unit passed: the readings followed the Python drives' shafts.
    assert_eq!(run.report["verdict"], "PASS", "{}", run.report["header"]);
    let doctor = shaftcal::record::doctor(run.dir.join("run.mcap")).unwrap();
    assert!(doctor.is_healthy(), "{doctor}");
    bench.stop();
}

#[test]
#[ignore = "needs python3 with canopen and python-can (pip install canopen python-can); .ci/run runs it"]
fn every_python_drive_faulting_mid_run_stops_it_in_error_with_the_others_disabled() {
    let mut bench = HardwareBench::start();
    // Once the INS alignment is under way (its first set-up answered), every drive faults at
    // once (SIGUSR1: error code 0x1000 and an EMCY from each).
    let run = bench.run(&[], |k, drives| {
        if k == 2 {
            std::thread::sleep(Duration::from_millis(300));
            drives.fault_all();
        }
    });
    run.assert_exit(2);
    assert_eq!(run.report["verdict"], "ERROR");
    assert_eq!(
        run.report["header"]["stop_kind"], "drive_fault",
        "{}",
        run.report["header"]
    );
    let doctor = shaftcal::record::doctor(run.dir.join("run.mcap")).unwrap();
    assert!(doctor.is_healthy(), "{doctor}");
    // The teardown is in the log: the drives that could be were disabled.
    let events: Vec<String> =
        shaftcal::record::read_messages(run.dir.join("run.mcap"), "/procedure/event")
            .unwrap()
            .into_iter()
            .filter_map(|m| m.payload["text"].as_str().map(String::from))
            .collect();
    assert!(
        events
            .iter()
            .any(|t| t.contains("disabled") || t.contains("teardown problems")),
        "no teardown record: {events:#?}"
    );
    // The run asked nothing more after the fault than the prompt it was at.
    assert!(run.prompts.len() <= 3, "{:#?}", run.prompts);
    bench.stop();
}

#[test]
#[ignore = "needs python3 with canopen and python-can (pip install canopen python-can); .ci/run runs it"]
fn an_operator_at_the_console_repeats_a_step_and_the_unit_still_passes() {
    let mut bench = HardwareBench::start();
    // "r" at the 4th prompt (a set-up of the INS alignment): the step starts again.
    let run = bench.run(&[(4, "r")], |_, _| {});
    run.assert_exit(0);
    assert_eq!(run.report["verdict"], "PASS");
    let log = run.dir.join("run.mcap");
    let events = shaftcal::record::read_messages(&log, "/procedure/event").unwrap();
    let kinds: Vec<&str> = events
        .iter()
        .map(|e| e.payload["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds.iter().filter(|k| **k == "step_repeated").count(), 1);
    let answers: Vec<&str> = events
        .iter()
        .filter(|e| e.payload["kind"] == "answer")
        .map(|e| e.payload["text"].as_str().unwrap())
        .collect();
    assert_eq!(answers[3], "repeat", "{answers:?}");
    assert_eq!(answers.len(), run.prompts.len());
    // The repeated step asked again: past the plan's count, shown as such.
    assert!(
        run.prompts.last().unwrap().contains("planned)"),
        "{:#?}",
        run.prompts
    );
    // The log alone reproduces the run, the set-aside attempt left out.
    let a = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(["analyze", log.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&a.stdout);
    assert!(text.contains("identical to the recorded ones"), "{text}");
    assert!(text.contains("set aside, as in the run"), "{text}");
    bench.stop();
}
