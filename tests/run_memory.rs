//! The whole run in this test's process on virtual time (`[sim] transport = "memory"` on a paused
//! tokio clock): connect, every step, teardown, evaluation, reports and log, over in-memory byte
//! pipes to the simulated theodolites and the in-memory CAN bus to the simulated drives, the same
//! GeoCOM and CANopen bytes as on pseudo-terminals. The fault cases end as their stop kind says,
//! with the measurements so far in a readable log and the drives torn down. Exit codes, signals
//! and real pseudo-terminals stay in the process-level tests (`tests/run_sim.rs`).
//!
//! The results database is not reached on the paused clock (the sqlite pool's connect timeout is
//! a tokio timer, which a paused clock runs out while the database's own thread opens the file),
//! so these runs keep their record in `results-pending.json` and warn, as a run does when its
//! database is away; storing is tested by the process-level runs and `tests/results*.rs`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use shaftcal::procedure::bench::StopKind;
use shaftcal::procedure::requirements::Verdict;
use shaftcal::run::{RunOptions, RunSummary, run};

mod sim_support;

fn default_config() -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml"),
    )
    .unwrap()
}

/// The default bench in memory, with `extra` tables appended.
fn in_memory(extra: &str) -> String {
    let text = default_config();
    let with = text.replacen(
        "\n[sim]\n",
        "\n[sim]\ntransport = \"memory\"                        # in this process\n",
        1,
    );
    assert_ne!(with, text, "default.toml has a [sim] table");
    format!("{with}\n{extra}\n")
}

/// The table that makes a run take the overlapped schedule.
const OVERLAPPED: &str = "[bench_time]\nschedule = \"overlapped\"";

/// Run `config` in process on the paused clock; the summary, the config's path and the folder
/// that holds both.
async fn run_in_memory(config: &str) -> (RunSummary, PathBuf, tempfile::TempDir) {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("bench.toml");
    std::fs::write(&cfg, config).unwrap();
    let wall = Instant::now();
    let virtual_start = tokio::time::Instant::now();
    let summary = run(
        &cfg,
        RunOptions {
            out: Some(tmp.path().to_path_buf()),
            ..RunOptions::default()
        },
    )
    .await
    .unwrap();
    eprintln!(
        "{:?} run in {:.1} s of virtual time, {:.1} s of wall time",
        summary.stop_kind,
        virtual_start.elapsed().as_secs_f64(),
        wall.elapsed().as_secs_f64()
    );
    (summary, cfg, tmp)
}

/// The log is healthy and holds measurements; the teardown is in it and says `teardown`.
fn assert_log_healthy_and_torn_down(dir: &Path, teardown: &str) {
    sim_support::assert_log_healthy_with_measurements(dir);
    let ev = sim_support::events(dir);
    let record = ev
        .iter()
        .find(|t| t.contains("disabled "))
        .unwrap_or_else(|| panic!("no teardown record: {ev:?}"));
    assert!(record.contains(teardown), "{record}");
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

#[tokio::test(start_paused = true)]
async fn the_default_unit_passes_in_process_on_virtual_time() {
    let (s, cfg, _tmp) = run_in_memory(&in_memory("")).await;
    assert_eq!(s.verdict, Verdict::Pass, "{:?}", s.evaluation.problems);
    assert_eq!(s.stop_kind, StopKind::Completed);
    assert_log_healthy_and_torn_down(&s.dir, ALL_PARKED);
    let tasks: Vec<String> = sim_support::events(&s.dir)
        .into_iter()
        .filter(|t| t.contains("operator task "))
        .collect();
    sim_support::assert_prompts_follow_the_plan(env!("CARGO_BIN_EXE_shaftcal"), &cfg, &tasks);
    let r = report(&s.dir);
    assert_eq!(r["verdict"], "PASS");
    assert_eq!(r["header"]["stop_kind"], "completed");
    // The instruments were reached in memory, and the log says so.
    let ports = &r["header"]["instruments"]["ports"];
    assert_eq!(ports["T1"], "memory:T1", "{}", r["header"]);
    // The CANopen traffic went over the in-memory bus like over SLCAN: every frame in the log.
    let frames = shaftcal::record::read_messages(s.dir.join("run.mcap"), "/can/frames")
        .unwrap()
        .len();
    assert!(frames > 1000, "{frames} CAN frames");
}

/// Every axis parked and disabled, without a problem.
const ALL_PARKED: &str = "quick-stopped ins_azimuth, star_azimuth, star_pitch; parked; disabled ins_azimuth, star_azimuth, star_pitch";

/// Runs `fault` (a `[sim.fault]` body) in process: it ends ERROR with `kind`, the teardown
/// record saying `teardown`; the reason.
async fn faulted(fault: &str, kind: StopKind, teardown: &str) -> String {
    let (s, _cfg, _tmp) = run_in_memory(&in_memory(&format!("[sim.fault]\n{fault}"))).await;
    assert_eq!(s.verdict, Verdict::Error, "{:?}", s.stop_reason);
    assert_eq!(s.stop_kind, kind, "{:?}", s.stop_reason);
    assert_log_healthy_and_torn_down(&s.dir, teardown);
    let r = report(&s.dir);
    assert_eq!(r["verdict"], "ERROR");
    assert_eq!(r["header"]["stop_kind"], kind.as_str());
    s.stop_reason.unwrap_or_default()
}

#[tokio::test(start_paused = true)]
async fn a_theodolite_that_stops_answering_ends_in_error() {
    let why = faulted(
        "kind = \"theodolite_silent\"\nafter_moves = 20\ninstrument = \"T1\"",
        StopKind::TheodoliteTimeout,
        ALL_PARKED,
    )
    .await;
    assert!(why.contains("theodolite T1"), "{why}");
}

#[tokio::test(start_paused = true)]
async fn a_drive_fault_ends_in_error() {
    let why = faulted(
        "kind = \"drive_fault\"\nafter_moves = 20\naxis = \"ins_azimuth\"",
        StopKind::DriveFault,
        // The stalled shaft cannot be parked; it is disabled with the others.
        "not parked; disabled ins_azimuth, star_azimuth, star_pitch; teardown problems: park: ins_azimuth: following error",
    )
    .await;
    // The message names the axis and what the drive reported (the simulated stall is a
    // following error), with what to check.
    assert!(why.contains("axis ins_azimuth"), "{why}");
    assert!(why.contains("following error: "), "{why}");
}

#[tokio::test(start_paused = true)]
async fn heartbeat_loss_ends_in_error() {
    let why = faulted(
        "kind = \"heartbeat_loss\"\nafter_moves = 20\naxis = \"star_pitch\"",
        StopKind::HeartbeatLost,
        // Nothing more is sent to the lost drive; the others stop at once and are disabled.
        "quick-stopped ins_azimuth, star_azimuth; not parked; disabled ins_azimuth, star_azimuth; star_pitch skipped (heartbeat lost)",
    )
    .await;
    assert!(why.contains("star_pitch"), "{why}");
}

/// A drive lost between moves, while an instrument reads at the position the last move reached
/// (at real speed, so that the two-face reading takes seconds): the reading is abandoned, the
/// run stops with the lost drive named, nothing more goes to it, the others stop.
#[tokio::test(start_paused = true)]
async fn heartbeat_loss_while_an_instrument_reads_abandons_the_reading() {
    let text = in_memory(
        "[sim.fault]\nkind = \"heartbeat_loss\"\nafter_moves = 20\nat = \"reading\"\naxis = \"star_pitch\"",
    )
    .replacen("time_scale = 50.0", "time_scale = 1.0", 1);
    let (s, _cfg, _tmp) = run_in_memory(&text).await;
    assert_eq!(s.verdict, Verdict::Error, "{:?}", s.stop_reason);
    assert_eq!(s.stop_kind, StopKind::HeartbeatLost, "{:?}", s.stop_reason);
    let why = s.stop_reason.unwrap_or_default();
    assert!(why.contains("axis star_pitch: heartbeat lost"), "{why}");
    assert_log_healthy_and_torn_down(
        &s.dir,
        "quick-stopped ins_azimuth, star_azimuth; not parked; disabled ins_azimuth, star_azimuth; star_pitch skipped (heartbeat lost)",
    );
    // The 20th move reached its position and the run stopped there, in the reading: nothing was
    // measured at that position, and no 21st move was commanded.
    let log = s.dir.join("run.mcap");
    let status = shaftcal::record::read_messages(&log, "/axis/status").unwrap();
    let last = &status.last().unwrap().payload;
    assert_eq!(last["target_reached"], true, "{last}");
    let reached = last["actual_deg"].as_f64().unwrap();
    let measured = shaftcal::record::read_messages(&log, "/procedure/measurement").unwrap();
    let at = |m: &shaftcal::record::RecordedMessage| m.payload["shafts_deg"][0].as_f64().unwrap();
    assert!(!measured.is_empty());
    assert!(
        measured.iter().all(|m| (at(m) - reached).abs() > 1e-3),
        "a measurement at {reached}° although the run stopped in that reading"
    );
}

/// At real speed (`time_scale = 1`) with the simulated operator and instruments taking the
/// configured times (`paced`), the run takes the bench time `shaftcal plan` predicts for real
/// hardware: the whole run within 5 %. On the paused clock the run's own computing takes no
/// time, so this compares the model of the bench time (motion profiles, settling, face changes,
/// measuring, wire, operator) with the simulated devices that keep those times themselves.
#[tokio::test(start_paused = true)]
async fn a_paced_run_at_real_speed_takes_the_predicted_bench_time() {
    let text = in_memory("").replacen("time_scale = 50.0", "time_scale = 1.0\npaced = true", 1);
    let (s, _cfg, _tmp) = run_in_memory(&text).await;
    assert_eq!(s.verdict, Verdict::Pass, "{:?}", s.evaluation.problems);
    let plan = &report(&s.dir)["header"]["plan"];
    let predicted = plan["predicted_sequential_s"].as_f64().unwrap();
    let steps = plan["steps"].as_array().unwrap();
    let achieved: f64 = steps.iter().filter_map(|s| s["achieved_s"].as_f64()).sum();
    for st in steps {
        eprintln!(
            "{:<24} predicted {:>8.1} s, achieved {:>8.1} s",
            st["step"].as_str().unwrap_or(""),
            st["predicted_s"].as_f64().unwrap_or(0.0),
            st["achieved_s"].as_f64().unwrap_or(0.0)
        );
    }
    eprintln!(
        "predicted {predicted:.1} s, achieved {achieved:.1} s in the steps, {:.1} s in all",
        s.wall.as_secs_f64()
    );
    assert!(
        (achieved / predicted - 1.0).abs() < 0.05,
        "predicted {predicted:.1} s, achieved {achieved:.1} s"
    );
    assert!(
        plan["time_basis"]
            .as_str()
            .unwrap()
            .contains("at real speed")
    );
}

/// The overlapped schedule at real speed, paced like the test above: the whole run (connect and
/// teardown included) takes the overlapped bench time `shaftcal plan` predicts, within 5 %.
#[tokio::test(start_paused = true)]
async fn a_paced_overlapped_run_at_real_speed_takes_the_predicted_overlapped_bench_time() {
    let text =
        in_memory(OVERLAPPED).replacen("time_scale = 50.0", "time_scale = 1.0\npaced = true", 1);
    let (s, _cfg, _tmp) = run_in_memory(&text).await;
    assert_eq!(s.verdict, Verdict::Pass, "{:?}", s.evaluation.problems);
    let plan = &report(&s.dir)["header"]["plan"];
    assert_eq!(plan["schedule"], "overlapped");
    let predicted = plan["predicted_overlapped_s"].as_f64().unwrap();
    let sequential = plan["predicted_sequential_s"].as_f64().unwrap();
    let run = s.wall.as_secs_f64();
    eprintln!(
        "overlapped: predicted {predicted:.1} s, the whole run {run:.1} s (sequential predicted {sequential:.1} s)"
    );
    assert!(
        (run / predicted - 1.0).abs() < 0.05,
        "predicted {predicted:.1} s, ran {run:.1} s"
    );
    assert!(
        run < sequential,
        "{run:.1} s is not shorter than the sequential {sequential:.1} s"
    );
}

/// `[bench_time] schedule = "overlapped"`: the run takes the plan's actions side by side where
/// the schedule lets it, and with the same seed it measures and estimates exactly what the
/// sequential run does (only the order the sightings were taken in differs); the operator is
/// asked as often.
#[tokio::test(start_paused = true)]
async fn an_overlapped_run_measures_and_estimates_what_the_sequential_run_does() {
    let (seq, _c1, _t1) = run_in_memory(&in_memory("")).await;
    let (ovl, _c2, _t2) = run_in_memory(&in_memory(OVERLAPPED)).await;
    assert_eq!(ovl.verdict, Verdict::Pass, "{:?}", ovl.evaluation.problems);
    let (rs, ro) = (report(&seq.dir), report(&ovl.dir));
    let (ms, mo) = (
        rs["measurements"].as_array().unwrap(),
        ro["measurements"].as_array().unwrap(),
    );
    assert_eq!(ms.len(), mo.len());
    for (a, b) in ms.iter().zip(mo) {
        assert_eq!(a, b, "a measurement differs");
    }
    assert_eq!(rs["evaluation"], ro["evaluation"]);
    let asked = |dir: &Path| {
        sim_support::events(dir)
            .into_iter()
            .filter(|t| t.contains("operator task "))
            .count()
    };
    assert_eq!(asked(&seq.dir), asked(&ovl.dir));
    // The log holds them in the order taken: not the sequential order.
    let logged = |dir: &Path| -> Vec<serde_json::Value> {
        shaftcal::record::read_messages(dir.join("run.mcap"), "/procedure/measurement")
            .unwrap()
            .into_iter()
            .map(|m| m.payload)
            .collect()
    };
    let (ls, lo) = (logged(&seq.dir), logged(&ovl.dir));
    assert_eq!(ls.len(), lo.len());
    assert_ne!(
        ls, lo,
        "the overlapped run took its sightings in the sequential order"
    );
    assert!(ovl.wall < seq.wall, "{:?} vs {:?}", ovl.wall, seq.wall);
}

/// The procedure events of a run, in order.
fn procedure_events(dir: &Path) -> Vec<serde_json::Value> {
    shaftcal::record::read_messages(dir.join("run.mcap"), "/procedure/event")
        .unwrap()
        .into_iter()
        .map(|m| m.payload)
        .collect()
}

/// The prompts of a run, in order.
fn prompts(dir: &Path) -> Vec<String> {
    sim_support::events(dir)
        .into_iter()
        .filter(|t| t.contains("operator task "))
        .collect()
}

/// The number of the prompt that asks for the set-up of T2 for step 7 in an overlapped run of
/// the default unit, checked to come while step 6 still sweeps with T1.
async fn step_7_setup_while_step_6_sweeps() -> usize {
    let (first, _c, _t) = run_in_memory(&in_memory(OVERLAPPED)).await;
    let k = 1 + prompts(&first.dir)
        .iter()
        .position(|t| t.contains("set up T2 at station S7"))
        .expect("the set-up for step 7");
    let ev = procedure_events(&first.dir);
    let setup = ev
        .iter()
        .position(|p| {
            p["text"]
                .as_str()
                .unwrap_or("")
                .contains("set up T2 at station S7")
        })
        .unwrap();
    let step6_end = ev
        .iter()
        .position(|p| p["kind"] == "step_end" && p["step"] == "6 INS azimuth shaft")
        .unwrap();
    assert!(
        setup < step6_end,
        "asked at event {setup}, step 6 ended at {step6_end}"
    );
    k
}

/// The attempts of the report's measurements of `step` (its JSON key).
fn attempts(report: &serde_json::Value, step: &str) -> Vec<u64> {
    report["measurements"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| m["step"] == step)
        .map(|m| m["attempt"].as_u64().unwrap())
        .collect()
}

/// The operator answers "repeat" to the set-up of T2 for step 7 while step 6 sweeps with T1 (an
/// overlapped run starts it there): step 7 is set aside and taken again whole as attempt 2,
/// after step 6, which goes on to its end and is not taken again; every step is measured once
/// in the report, and the unit passes.
#[tokio::test(start_paused = true)]
async fn an_overlapped_run_repeats_the_step_asked_about_and_finishes_the_one_under_way() {
    let k = step_7_setup_while_step_6_sweeps().await;
    let (s, _c2, _t2) = run_in_memory(&in_memory(&format!(
        "{OVERLAPPED}\n[sim.operator]\nrepeat_at = [{k}]"
    )))
    .await;
    assert_eq!(s.verdict, Verdict::Pass, "{:?}", s.evaluation.problems);
    assert_eq!(s.stop_kind, StopKind::Completed);
    let events = procedure_events(&s.dir);
    let of_kind = |kind: &str, step: &str| -> Vec<serde_json::Value> {
        events
            .iter()
            .filter(|p| p["kind"] == kind && p["step"] == step)
            .cloned()
            .collect()
    };
    let (s6, s7) = ("6 INS azimuth shaft", "7 star azimuth shaft");
    let repeated = of_kind("step_repeated", s7);
    assert_eq!(repeated.len(), 1, "{repeated:?}");
    assert_eq!(repeated[0]["attempt"], 1);
    assert!(of_kind("step_repeated", s6).is_empty());
    assert_eq!(of_kind("step_start", s6).len(), 1);
    let starts = of_kind("step_start", s7);
    assert_eq!(starts.len(), 2);
    assert_eq!(starts[1]["attempt"], 2);
    // Every step after the alignment measured once, whole; step 7 as its attempt 2.
    let r = report(&s.dir);
    for (step, n, attempt) in [
        ("delta_h", 4, 1),
        ("level_offsets", 4, 1),
        ("ins_shaft", 58, 1),
        ("star_shaft", 58, 2),
        ("pitch_shaft", 40, 1),
        ("pitch_reversal", 40, 1),
        ("return_to_zero", 3, 1),
        ("repeat", 8, 1),
    ] {
        assert_eq!(attempts(&r, step), vec![attempt; n], "{step}");
    }
}

/// The same set-up answered "skip": step 7 is left out and recorded, step 6 keeps everything it
/// measured, the steps after step 7 are taken one after the other, and the run ends ERROR (step
/// 7's requirements are not measured), as a sequential run with a step skipped does.
#[tokio::test(start_paused = true)]
async fn an_overlapped_run_skips_the_step_asked_about_and_takes_the_rest_in_order() {
    let k = step_7_setup_while_step_6_sweeps().await;
    let (s, _c, _t) = run_in_memory(&in_memory(&format!(
        "{OVERLAPPED}\n[sim.operator]\nskip_at = [{k}]"
    )))
    .await;
    assert_eq!(s.verdict, Verdict::Error, "{:?}", s.stop_reason);
    assert_eq!(s.stop_kind, StopKind::Completed);
    let events = procedure_events(&s.dir);
    let skipped: Vec<&serde_json::Value> = events
        .iter()
        .filter(|p| p["kind"] == "step_skipped")
        .collect();
    assert_eq!(skipped.len(), 1, "{skipped:?}");
    assert_eq!(skipped[0]["step"], "7 star azimuth shaft");
    assert!(!events.iter().any(|p| p["kind"] == "step_repeated"));
    let r = report(&s.dir);
    assert_eq!(attempts(&r, "ins_shaft"), vec![1; 58]);
    assert!(attempts(&r, "star_shaft").is_empty());
    assert_eq!(attempts(&r, "pitch_shaft"), vec![1; 40]);
    assert_eq!(attempts(&r, "repeat"), vec![1; 8]);
}
