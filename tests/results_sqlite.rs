//! The results database on SQLite (the embedded default): every scenario of
//! `results_support`, each in a new database file.

mod results_support;

use results_support as s;
use shaftcal::results::ResultsUrl;

fn fresh(dir: &tempfile::TempDir) -> ResultsUrl {
    ResultsUrl::sqlite_file(&dir.path().join("db").join("results.sqlite"))
}

#[tokio::test]
async fn migrations_from_empty() {
    let d = tempfile::tempdir().unwrap();
    s::migrations_from_empty(&fresh(&d)).await;
}

#[tokio::test]
async fn store_and_idempotence() {
    let d = tempfile::tempdir().unwrap();
    s::store_and_idempotence(&fresh(&d)).await;
}

#[tokio::test]
async fn nothing_stored_half() {
    let d = tempfile::tempdir().unwrap();
    s::nothing_stored_half(&fresh(&d)).await;
}

#[tokio::test]
async fn unreachable_then_synced() {
    let d = tempfile::tempdir().unwrap();
    // A database in a folder that cannot be created (under a regular file).
    std::fs::write(d.path().join("file"), b"").unwrap();
    let unreachable = format!("sqlite:{}/file/results.sqlite", d.path().display());
    s::unreachable_then_synced(&unreachable, &fresh(&d), &d.path().join("runs")).await;
}

#[tokio::test]
async fn next_run_stores_waiting() {
    let d = tempfile::tempdir().unwrap();
    let url = format!("sqlite:{}/results.sqlite", d.path().display());
    s::next_run_stores_waiting(&url, &d.path().join("runs")).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_writers() {
    let d = tempfile::tempdir().unwrap();
    s::concurrent_writers(&fresh(&d), 4, 25).await;
}

#[tokio::test]
async fn import_run_folders() {
    let d = tempfile::tempdir().unwrap();
    s::import_run_folders(&fresh(&d), d.path()).await;
}

#[tokio::test]
async fn factory_questions() {
    let d = tempfile::tempdir().unwrap();
    s::factory_questions(&fresh(&d)).await;
}

#[tokio::test]
async fn bench_health() {
    let d = tempfile::tempdir().unwrap();
    s::bench_health(&fresh(&d)).await;
}

/// The instruments' own errors estimated from the fixture's two-face readings agree with the
/// simulated bench's truth (the world of bench-configs/default.toml, seed 1).
#[test]
fn instrument_errors_match_the_simulated_truth() {
    let cfg = shaftcal::config::BenchConfig::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/bench-configs/default.toml"
    )))
    .unwrap();
    let world = shaftcal::simbench::world::World::new(&cfg);
    let rec = s::base_record();
    assert_eq!(rec.instrument_errors.len(), 2);
    let as_ = |r: f64| r.to_degrees() * 3600.0;
    for e in &rec.instrument_errors {
        let truth = &world.instruments[&e.name];
        let (c, i) = (as_(truth.collimation), as_(truth.vertical_index));
        let sc = e.collimation_sigma_as.unwrap();
        assert!(
            (e.collimation_as - c).abs() < 4.0 * sc + 0.05,
            "{}: c {} ± {sc} vs {c}",
            e.name,
            e.collimation_as
        );
        let si = e.index_sigma_as.unwrap();
        assert!(
            (e.index_as - i).abs() < 4.0 * si + 0.05,
            "{}: i {} ± {si} vs {i}",
            e.name,
            e.index_as
        );
        if let (Some(a), Some(sa)) = (e.tilt_axis_as, e.tilt_axis_sigma_as) {
            let ta = as_(truth.tilt_axis);
            assert!(
                (a - ta).abs() < 4.0 * sa + 0.05,
                "{}: a {a} ± {sa} vs {ta}",
                e.name
            );
        }
    }
}
