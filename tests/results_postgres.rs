//! The results database on a real PostgreSQL server: every scenario of `results_support`, each
//! in a new database. `.ci/run` installs and starts the server and runs these with the URL set;
//! elsewhere they are ignored (set SHAFTCAL_TEST_PG_URL to a role that may CREATE DATABASE).

mod results_support;

use results_support as s;
use shaftcal::results::ResultsUrl;
use sqlx::{Connection as _, Executor as _};

/// A new, empty database on the test server, named after the test.
async fn fresh(name: &str) -> ResultsUrl {
    ResultsUrl::parse(&fresh_url(name).await).unwrap()
}

/// The same, as the URL text a bench configuration would hold.
async fn fresh_url(name: &str) -> String {
    let base = std::env::var(s::PG_ENV)
        .unwrap_or_else(|_| panic!("needs PostgreSQL: set {} (see .ci/run)", s::PG_ENV));
    sqlx::any::install_default_drivers();
    let db = format!("shaftcal_t_{name}_{}", std::process::id());
    let mut c = sqlx::AnyConnection::connect(&base).await.unwrap();
    c.execute(format!("DROP DATABASE IF EXISTS {db}").as_str())
        .await
        .unwrap();
    c.execute(format!("CREATE DATABASE {db}").as_str())
        .await
        .unwrap();
    c.close().await.unwrap();
    let (head, query) = base
        .split_once('?')
        .map_or((base.as_str(), None), |(h, q)| (h, Some(q)));
    let server = head.rsplit_once('/').map_or(head, |(s, _)| s);
    match query {
        Some(q) => format!("{server}/{db}?{q}"),
        None => format!("{server}/{db}"),
    }
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_migrations_from_empty() {
    s::migrations_from_empty(&fresh("migrations").await).await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_store_and_idempotence() {
    s::store_and_idempotence(&fresh("store").await).await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_nothing_stored_half() {
    s::nothing_stored_half(&fresh("half").await).await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_unreachable_then_synced() {
    let good = fresh("unreachable").await;
    let d = tempfile::tempdir().unwrap();
    // Nothing listens on port 1 of the loopback interface.
    s::unreachable_then_synced(
        "postgres://shaftcal@127.0.0.1:1/shaftcal",
        &good,
        &d.path().join("runs"),
    )
    .await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_next_run_stores_waiting() {
    let url = fresh_url("next_run").await;
    let d = tempfile::tempdir().unwrap();
    s::next_run_stores_waiting(&url, &d.path().join("runs")).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_concurrent_writers() {
    s::concurrent_writers(&fresh("concurrent").await, 8, 25).await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_import_run_folders() {
    let d = tempfile::tempdir().unwrap();
    s::import_run_folders(&fresh("import").await, d.path()).await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_factory_questions() {
    s::factory_questions(&fresh("questions").await).await;
}

#[tokio::test]
#[ignore = "needs PostgreSQL: set SHAFTCAL_TEST_PG_URL (.ci/run does)"]
async fn pg_bench_health() {
    s::bench_health(&fresh("bench").await).await;
}
