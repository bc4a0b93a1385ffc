//! Results database figures on both back ends:
//!
//! * runs stored per second, one writer and four concurrent writers (each a transaction of a
//!   whole run record: 13 requirements, its estimates, devices and instrument errors);
//! * the time of `shaftcal results trend PARAM` (query, control chart, HTML page) over a
//!   database of 100 000 stored runs, for each unit's latest PASS and for every run.
//!
//! ```sh
//! cargo bench --bench results                                  # SQLite only
//! SHAFTCAL_TEST_PG_URL=postgres://... cargo bench --bench results   # and PostgreSQL
//! cargo bench --bench results -- 20000                         # a smaller database
//! ```
//!
//! The PostgreSQL database named in the URL is emptied first (its tables are dropped).

#[path = "../tests/results_support/mod.rs"]
mod support;

use std::time::{Duration, Instant};

use shaftcal::results::query::Scope;
use shaftcal::results::{ResultsDb, ResultsUrl, chart, spc};
use sqlx::{Connection as _, Executor as _};

const WRITERS: u32 = 4;

fn pitch(k: u32) -> f64 {
    // A deterministic spread around 7" with a slow drift; 1 run in 50 beyond the 30" limit.
    let h = k.wrapping_mul(2_654_435_761) % 1000;
    if h < 20 {
        31.0 + f64::from(h) / 10.0
    } else {
        7.0 + f64::from(h) / 500.0 + f64::from(k) * 1e-5
    }
}

/// Store runs `from..to` with `writers` concurrent writers; returns runs per second.
async fn fill(url: &ResultsUrl, from: u32, to: u32, writers: u32) -> f64 {
    let base = support::base_record();
    let t0 = Instant::now();
    let mut tasks = Vec::new();
    for w in 0..writers {
        let (url, base) = (url.clone(), base.clone());
        tasks.push(tokio::spawn(async move {
            let db = ResultsDb::open(&url, Duration::from_secs(60))
                .await
                .unwrap();
            let mut k = from + w;
            while k < to {
                // Two runs per unit on average: unit k/2.
                let r = support::variant(&base, &format!("Bench {}", k % 6), k / 2, k, pitch(k));
                db.store(&r).await.unwrap();
                k += writers;
            }
            db.close().await;
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    f64::from(to - from) / t0.elapsed().as_secs_f64()
}

async fn trend_time(url: &ResultsUrl, scope: Scope) -> (Duration, usize) {
    let db = ResultsDb::open(url, Duration::from_secs(60)).await.unwrap();
    let mut times = Vec::new();
    let mut n = 0;
    for _ in 0..5 {
        let t0 = Instant::now();
        let series = db.series("pitch_shaft_tilt", scope).await.unwrap();
        let values: Vec<f64> = series.points.iter().map(|p| p.value).collect();
        let c = spc::control_chart(&values, series.spec);
        let page = chart::html_page(&series, c.as_ref());
        times.push(t0.elapsed());
        n = series.points.len();
        assert!(page.len() > 1000);
    }
    db.close().await;
    times.sort();
    (times[times.len() / 2], n)
}

async fn bench(name: &str, url: ResultsUrl, total: u32) {
    let one = fill(&url, 0, 2000, 1).await;
    println!("{name}: {one:.0} runs/s stored, one writer (2000 runs)");
    let four = fill(&url, 2000, 6000, WRITERS).await;
    println!("{name}: {four:.0} runs/s stored, {WRITERS} concurrent writers (4000 runs)");
    if total > 6000 {
        let rest = fill(&url, 6000, total, WRITERS).await;
        println!("{name}: {rest:.0} runs/s while filling to {total} runs");
    }
    for scope in [Scope::LatestPassPerUnit, Scope::AllRuns] {
        let (t, n) = trend_time(&url, scope).await;
        println!(
            "{name}: results trend pitch_shaft_tilt over {total} runs ({scope:?}, {n} points): {:.0} ms (median of 5)",
            t.as_secs_f64() * 1e3
        );
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 4)]
async fn main() {
    let total: u32 = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(100_000);
    let dir = tempfile::tempdir().unwrap();
    let sqlite = ResultsUrl::sqlite_file(&dir.path().join("results.sqlite"));
    bench("SQLite", sqlite, total).await;
    if let Ok(base) = std::env::var(support::PG_ENV) {
        sqlx::any::install_default_drivers();
        let mut c = sqlx::AnyConnection::connect(&base).await.unwrap();
        c.execute(
            "DROP TABLE IF EXISTS instrument_errors, devices, estimates, requirements, runs, _sqlx_migrations",
        )
        .await
        .unwrap();
        c.close().await.unwrap();
        bench("PostgreSQL", ResultsUrl::parse(&base).unwrap(), total).await;
    } else {
        println!(
            "PostgreSQL: skipped (set {} to measure it)",
            support::PG_ENV
        );
    }
}
