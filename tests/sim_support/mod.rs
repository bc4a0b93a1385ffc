//! `shaftcal sim serve` as the tests start it: the child process, its endpoints line, its
//! control channel on standard input, and a bounded wait for its end.

#![allow(dead_code)] // each test binary uses a part

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use serde_json::Value;

/// An upper bound for anything that must happen (a line, an exit): far above what it takes in
/// the slowest (emulated) VM, so it only ends a run that would otherwise hang.
pub const LONG: Duration = Duration::from_secs(120);

/// The lines a child writes, read on a thread of their own.
pub fn lines_of(out: impl std::io::Read + Send + 'static) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// The next line of `lines` as JSON.
pub fn next_json(lines: &mpsc::Receiver<String>, who: &str) -> Value {
    let line = lines
        .recv_timeout(LONG)
        .unwrap_or_else(|e| panic!("no line from {who}: {e}"));
    serde_json::from_str(&line).unwrap_or_else(|e| panic!("{who} wrote {line:?}: {e}"))
}

/// Waits (bounded) for `child` to exit.
pub fn wait_exit(child: &mut Child, who: &str) -> ExitStatus {
    let end = Instant::now() + LONG;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status;
        }
        if Instant::now() > end {
            let _ = child.kill();
            panic!("{who} did not exit within {LONG:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A running `shaftcal sim serve`.
pub struct SimServe {
    /// The process.
    pub child: Child,
    stdin: Option<ChildStdin>,
    lines: mpsc::Receiver<String>,
    /// Its first line: every endpoint.
    pub endpoints: Value,
}

impl SimServe {
    /// `shaftcal sim serve ARGS`, standard input piped (its control channel unless ARGS name a
    /// control socket) or closed, standard error inherited.
    pub fn start(args: &[&str], stdin_open: bool) -> SimServe {
        let mut child = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
            .args(["sim", "serve"])
            .args(args)
            .stdin(if stdin_open {
                Stdio::piped()
            } else {
                Stdio::null()
            })
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let stdin = child.stdin.take();
        let lines = lines_of(child.stdout.take().unwrap());
        let endpoints = next_json(&lines, "sim serve");
        SimServe {
            child,
            stdin,
            lines,
            endpoints,
        }
    }

    /// Sends one control command on standard input and returns its reply (whose id it checks).
    pub fn cmd(&mut self, c: Value) -> Value {
        let stdin = self
            .stdin
            .as_mut()
            .expect("standard input is the control channel");
        writeln!(stdin, "{c}").unwrap();
        stdin.flush().unwrap();
        let reply = next_json(&self.lines, "sim serve");
        assert_eq!(
            reply["id"],
            c.get("id").cloned().unwrap_or(Value::Null),
            "reply {reply} to {c}"
        );
        reply
    }

    /// [`cmd`](Self::cmd), which must succeed.
    pub fn ok(&mut self, c: Value) -> Value {
        let r = self.cmd(c.clone());
        assert_eq!(r["ok"], true, "{c} → {r}");
        r
    }

    /// Sends `signal` (`TERM`, `INT`) and returns the exit status (bounded wait).
    pub fn signal(mut self, signal: &str) -> ExitStatus {
        let pid = self.child.id().to_string();
        let sent = Command::new("kill")
            .args([&format!("-{signal}"), &pid])
            .status()
            .unwrap();
        assert!(sent.success(), "kill -{signal} {pid}");
        wait_exit(&mut self.child, "sim serve")
    }
}

/// The operator was asked once per operator task of the plan: as many prompts as
/// `shaftcal plan` counts (N), numbered "operator task k of N", and one set-up prompt per set-up
/// it lists. `bin` is the `shaftcal` binary, `prompts` the prompt texts in order. Returns the plan
/// (`shaftcal plan --json`).
pub fn assert_prompts_follow_the_plan(
    bin: &str,
    cfg: &std::path::Path,
    prompts: &[String],
) -> Value {
    let plan = Command::new(bin)
        .args(["plan", "--json"])
        .arg(cfg)
        .output()
        .unwrap();
    let plan: Value = serde_json::from_slice(&plan.stdout).unwrap();
    let n = plan["plan"]["operator_prompts"].as_u64().unwrap();
    assert_eq!(prompts.len() as u64, n, "{prompts:#?}");
    for (k, p) in prompts.iter().enumerate() {
        assert!(
            p.contains(&format!("operator task {} of {n}: ", k + 1)),
            "{p}"
        );
    }
    let set_ups = prompts.iter().filter(|p| p.contains(": set up ")).count();
    assert_eq!(set_ups, plan["plan"]["setups"].as_array().unwrap().len());
    plan
}

/// The texts of the procedure events in the log of run folder `dir`.
pub fn events(dir: &std::path::Path) -> Vec<String> {
    shaftcal::record::read_messages(dir.join("run.mcap"), "/procedure/event")
        .unwrap()
        .into_iter()
        .filter_map(|m| m.payload["text"].as_str().map(String::from))
        .collect()
}

/// The log of run folder `dir` is healthy and holds measurements; how many.
pub fn assert_log_healthy_with_measurements(dir: &std::path::Path) -> usize {
    let doctor = shaftcal::record::doctor(dir.join("run.mcap")).unwrap();
    assert!(doctor.is_healthy(), "{doctor}");
    let n = shaftcal::record::read_messages(dir.join("run.mcap"), "/procedure/measurement")
        .unwrap()
        .len();
    assert!(n > 0, "no measurement in the log");
    n
}
