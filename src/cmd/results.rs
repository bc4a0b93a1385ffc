//! `shaftcal results ...`: from its flags (`args::ResultsArgs`) to the library
//! (`shaftcal::results`) and the terminal.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;

use super::args::{ResultsArgs, ResultsCommand};
use super::status;
use shaftcal::config::BenchConfig;
use shaftcal::config::results::ResultsConfig;
use shaftcal::results::query::{ListFilter, Scope};
use shaftcal::results::record::outcome_of;
use shaftcal::results::{ResultsDb, ResultsUrl, chart, import, outbox, render, spc};

fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    outln!("{}", serde_json::to_string_pretty(v)?)?;
    Ok(())
}

/// Run one `shaftcal results` subcommand.
pub async fn run(args: ResultsArgs) -> anyhow::Result<ExitCode> {
    let cfg = match &args.config {
        Some(p) => Some(BenchConfig::from_file(p)?),
        None => None,
    };
    let results_cfg = cfg
        .as_ref()
        .map_or_else(ResultsConfig::default, |c| c.results.clone());
    let runs: PathBuf = args
        .runs
        .clone()
        .or_else(|| cfg.as_ref().map(|c| c.output_dir.clone()))
        .unwrap_or_else(|| PathBuf::from("runs"));
    let url = match &args.db {
        Some(u) => ResultsUrl::parse(u)?,
        None => ResultsUrl::resolve(results_cfg.url.as_deref(), &runs)?,
    };
    let db = ResultsDb::open(&url, Duration::from_millis(results_cfg.connect_timeout_ms)).await?;
    let code = match args.command {
        ResultsCommand::List {
            serial,
            verdict,
            since,
            station,
        } => {
            let verdict = verdict
                .map(|v| {
                    outcome_of(&v)
                        .with_context(|| format!("--verdict {v}: use PASS, FAIL, ERROR or ABORTED"))
                })
                .transpose()?;
            let since_unix = since.as_deref().map(ListFilter::parse_since).transpose()?;
            let rows = db
                .list(&ListFilter {
                    serial,
                    verdict,
                    since_unix,
                    station,
                })
                .await?;
            if args.json {
                print_json(&rows)?;
            } else {
                out!("{}", render::runs_table(&rows))?;
            }
            ExitCode::SUCCESS
        }
        ResultsCommand::Unit { serial } => {
            let h = db.unit_history(&serial).await?;
            if args.json {
                print_json(&h)?;
            } else {
                out!("{}", render::unit_history(&h))?;
            }
            if h.runs.is_empty() {
                status::not_met()
            } else {
                ExitCode::SUCCESS
            }
        }
        ResultsCommand::Trend {
            param,
            html,
            all_runs,
        } => {
            let scope = if all_runs {
                Scope::AllRuns
            } else {
                Scope::LatestPassPerUnit
            };
            let series = db.series(&param, scope).await?;
            let values: Vec<f64> = series.points.iter().map(|p| p.value).collect();
            let c = spc::control_chart(&values, series.spec);
            if let Some(path) = &html {
                std::fs::write(path, chart::html_page(&series, c.as_ref()))
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            if args.json {
                print_json(&serde_json::json!({ "series": series, "chart": c }))?;
            } else {
                out!("{}", render::trend(&series, c.as_ref()))?;
                if let Some(path) = &html {
                    outln!("  chart: {}", path.display())?;
                }
            }
            ExitCode::SUCCESS
        }
        ResultsCommand::Bench { tolerance_as } => {
            let tol = tolerance_as.unwrap_or(results_cfg.instrument_tolerance_as);
            anyhow::ensure!(
                tol > 0.0 && tol.is_finite(),
                "--tolerance-as {tol}: give a positive number of arcseconds"
            );
            let h = db.bench_health(&results_cfg, tol, None).await?;
            if args.json {
                print_json(&h)?;
            } else {
                out!("{}", render::bench(&h))?;
            }
            if h.iter().any(|i| !i.warnings.is_empty()) {
                status::not_met()
            } else {
                ExitCode::SUCCESS
            }
        }
        ResultsCommand::Export { csv: _, out } => {
            let n = match &out {
                Some(p) => {
                    let f = std::fs::File::create(p)
                        .with_context(|| format!("cannot create {}", p.display()))?;
                    db.export_csv(std::io::BufWriter::new(f)).await?
                }
                None => db.export_csv(std::io::stdout().lock()).await?,
            };
            if let Some(p) = &out {
                eprintln!("{n} rows written to {}", p.display());
            }
            ExitCode::SUCCESS
        }
        ResultsCommand::Import { dirs } => {
            let t = import::import(&db, &dirs).await;
            out!("{}", render::tally("import", &t))?;
            if t.is_ok() {
                ExitCode::SUCCESS
            } else {
                status::not_met()
            }
        }
        ResultsCommand::Sync => {
            let t = outbox::sync(&db, &runs).await;
            out!(
                "{}",
                render::tally(&format!("sync of {} into {}", runs.display(), db.url()), &t)
            )?;
            if t.is_ok() {
                ExitCode::SUCCESS
            } else {
                status::not_met()
            }
        }
    };
    db.close().await;
    Ok(code)
}
