//! A whole run at real speed on a paused (virtual) clock: the bench time a configuration takes on
//! the simulated bench, against the bench time `shaftcal plan` predicts for it, step by step.
//!
//! The configuration's simulated bench runs in this process (`[sim] transport = "memory"`), at
//! `time_scale = 1`, with the simulated operator and instruments taking the configured times
//! (`paced = true`); those three keys are set here, whatever the file says. On the paused clock
//! the computing takes no time, so the figures are the simulated bench's own: motion, settling,
//! face changes, measuring, the emulated wire and the operator.
//!
//! With `--overlapped` the run takes the overlapped schedule (`[bench_time] schedule =
//! "overlapped"`), whose whole run is compared with the overlapped prediction.
//!
//! `cargo run --release --example bench_day CONFIG [OUT_DIR] [--overlapped]`

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (flags, mut args): (Vec<_>, Vec<_>) = std::env::args_os()
        .skip(1)
        .partition(|a| a == "--overlapped");
    let overlapped = !flags.is_empty();
    args.reverse();
    let usage = "usage: bench_day CONFIG [OUT_DIR] [--overlapped]";
    let config = PathBuf::from(args.pop().ok_or(usage)?);
    let out = args.pop().map(PathBuf::from);
    let mut doc: toml::Table = std::fs::read_to_string(&config)?.parse()?;
    if overlapped {
        doc.entry("bench_time")
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
            .ok_or("[bench_time] is not a table")?
            .insert("schedule".into(), "overlapped".into());
    }
    let sim = doc
        .entry("sim")
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .ok_or("[sim] is not a table")?;
    sim.insert("transport".into(), "memory".into());
    sim.insert("time_scale".into(), 1.0.into());
    sim.insert("paced".into(), true.into());
    let dir = tempfile::tempdir()?;
    let paced = dir.path().join("bench-day.toml");
    std::fs::write(&paced, toml::to_string(&doc)?)?;
    let out = out.unwrap_or_else(|| dir.path().to_path_buf());

    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .start_paused(true)
        .build()?;
    let wall = std::time::Instant::now();
    let summary = runtime.block_on(shaftcal::run::run(
        &paced,
        shaftcal::run::RunOptions {
            out: Some(out),
            ..Default::default()
        },
    ))?;
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(summary.dir.join("report.json"))?)?;
    let plan = &report["header"]["plan"];
    println!("{}: verdict {:?}", config.display(), summary.verdict);
    println!(
        "{:<24} {:>12} {:>12} {:>8}",
        "step", "predicted", "simulated", "ratio"
    );
    let (mut predicted, mut achieved) = (0.0, 0.0);
    for s in plan["steps"].as_array().into_iter().flatten() {
        let p = s["predicted_s"].as_f64().unwrap_or(0.0);
        let a = s["achieved_s"].as_f64().unwrap_or(0.0);
        predicted += p;
        achieved += a;
        println!(
            "{:<24} {:>10.1} s {:>10.1} s {:>8.4}",
            s["step"].as_str().unwrap_or(""),
            p,
            a,
            a / p
        );
    }
    println!(
        "{:<24} {predicted:>10.1} s {achieved:>10.1} s {:>8.4}",
        "all steps",
        achieved / predicted
    );
    let schedule = plan["schedule"].as_str().unwrap_or("sequential");
    let predicted_run = plan[format!("predicted_{schedule}_s")]
        .as_f64()
        .unwrap_or(f64::NAN);
    println!(
        "whole run ({schedule}; connect and teardown included): {:.1} s simulated, {predicted_run:.1} s predicted, ratio {:.4}; sequential {:.1} s, overlapped {:.1} s, lower bound {:.1} s predicted; {:.1} s of computing",
        summary.wall.as_secs_f64(),
        summary.wall.as_secs_f64() / predicted_run,
        plan["predicted_sequential_s"].as_f64().unwrap_or(0.0),
        plan["predicted_overlapped_s"].as_f64().unwrap_or(0.0),
        plan["lower_bound_s"].as_f64().unwrap_or(0.0),
        wall.elapsed().as_secs_f64()
    );
    Ok(())
}
