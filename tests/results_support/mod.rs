//! The results scenarios, run against SQLite (`results_sqlite.rs`) and a real PostgreSQL server
//! (`results_postgres.rs`): the same code, the same assertions, two back ends.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use shaftcal::config::results::ResultsConfig;
use shaftcal::procedure::requirements::Verdict;
use shaftcal::results::query::{ListFilter, Scope};
use shaftcal::results::record::RunRecord;
use shaftcal::results::{ResultsDb, ResultsError, ResultsUrl, Stored, hook, import, outbox, spc};

/// The committed run folder (a real simulated run of bench-configs/default.toml, its
/// `report.json` without the Monte Carlo prediction).
pub const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/data/results/SIM-0001-20261216T153814Z"
);

/// The environment variable naming the PostgreSQL server for the tests.
pub const PG_ENV: &str = "SHAFTCAL_TEST_PG_URL";

pub const TIMEOUT: Duration = Duration::from_secs(10);

/// A copy of the fixture run folder under `root`, with a log of known bytes.
pub fn run_folder(root: &Path) -> PathBuf {
    let dir = root.join("SIM-0001-20261216T153814Z");
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["report.json", "compensation.toml"] {
        std::fs::copy(Path::new(FIXTURE).join(f), dir.join(f)).unwrap();
    }
    std::fs::write(dir.join("run.mcap"), b"\x89MCAP0\r\nnot a real log").unwrap();
    dir
}

pub fn base_record() -> RunRecord {
    RunRecord::from_run_folder(Path::new(FIXTURE)).unwrap()
}

/// Run `k` of unit `unit` at `station`: the fixture's record with its own id, serial, time, and
/// the pitch tilt requirement and estimate set to `pitch`.
pub fn variant(base: &RunRecord, station: &str, unit: u32, k: u32, pitch: f64) -> RunRecord {
    let mut r = base.clone();
    r.unit_serial = format!("U{unit:04}");
    r.station = station.to_string();
    r.run_id = format!("{}-{}-{k:05}", r.unit_serial, station.replace(' ', "_"));
    let t = 1_800_000_000 + u64::from(k) * 3600 + u64::from(unit);
    r.started_utc =
        humantime::format_rfc3339_seconds(std::time::UNIX_EPOCH + Duration::from_secs(t))
            .to_string();
    r.finished_utc = r.started_utc.clone();
    let fail = pitch > 30.0;
    for q in &mut r.requirements {
        if q.id == "pitch_shaft_tilt" {
            q.measured = Some(pitch);
            q.outcome = if fail { Verdict::Fail } else { Verdict::Pass };
        }
    }
    r.verdict = if fail { Verdict::Fail } else { Verdict::Pass };
    for e in &mut r.estimates {
        if e.name == "eps_theta.kappa" {
            e.value = pitch;
        }
    }
    r
}

/// Migrations from an empty database; opening again changes nothing.
pub async fn migrations_from_empty(url: &ResultsUrl) {
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    assert_eq!(db.count_runs().await.unwrap(), 0);
    let versions = db.migration_versions().await.unwrap();
    assert_eq!(versions, vec![20261216000001], "{versions:?}");
    db.close().await;
    let again = ResultsDb::open(url, TIMEOUT).await.unwrap();
    assert_eq!(again.migration_versions().await.unwrap(), versions);
    again.close().await;
}

/// Store, idempotence, a conflicting record refused, all in one transaction each.
pub async fn store_and_idempotence(url: &ResultsUrl) {
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    let rec = base_record();
    assert_eq!(rec.requirements.len(), 13);
    assert!(rec.estimates.len() >= 20, "{:?}", rec.estimates);
    assert_eq!(db.store(&rec).await.unwrap(), Stored::Inserted);
    let before = db.table_counts().await.unwrap();
    assert_eq!(before.runs, 1);
    assert_eq!(before.requirements, 13);
    assert_eq!(before.estimates, rec.estimates.len() as i64);
    assert_eq!(before.instrument_errors, rec.instrument_errors.len() as i64);
    assert_eq!(before.devices, 5);
    assert_eq!(db.store(&rec).await.unwrap(), Stored::AlreadyStored);
    // The same run found in another folder (moved to an archive) is the same record.
    let mut moved = rec.clone();
    if let Some(l) = moved.log.as_mut() {
        l.path = "/archive/2026/run.mcap".into();
    }
    assert_eq!(db.store(&moved).await.unwrap(), Stored::AlreadyStored);
    let mut other = rec.clone();
    other.verdict = Verdict::Fail;
    match db.store(&other).await {
        Err(ResultsError::Conflict { run_id, .. }) => assert_eq!(run_id, rec.run_id),
        r => panic!("a different record under the same id was not refused: {r:?}"),
    }
    assert_eq!(db.table_counts().await.unwrap(), before);
    assert_eq!(db.count_runs().await.unwrap(), 1);
    let runs = db.list(&ListFilter::default()).await.unwrap();
    assert_eq!(runs.len(), 1);
    assert_eq!(runs[0].run_id, rec.run_id);
    assert_eq!(runs[0].verdict, "PASS");
    // A second pool on the same database reads what the first committed.
    let other = ResultsDb::open(url, TIMEOUT).await.unwrap();
    assert_eq!(other.table_counts().await.unwrap(), before);
    other.close().await;
    db.close().await;
}

/// A record whose rows fail half-way leaves nothing behind (one transaction per run), and the
/// good record is stored afterwards as if nothing had happened.
pub async fn nothing_stored_half(url: &ResultsUrl) {
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    let good = base_record();
    let mut bad = good.clone();
    // The run and requirement rows go in first; then an estimate that both back ends refuse:
    // SQLite binds NaN as NULL (a NOT NULL column), PostgreSQL refuses NUL in text.
    bad.estimates[3].value = f64::NAN;
    bad.estimates[3].name = "broken\0name".into();
    assert!(matches!(
        db.store(&bad).await,
        Err(ResultsError::Query { .. })
    ));
    let c = db.table_counts().await.unwrap();
    assert_eq!((c.runs, c.requirements, c.estimates), (0, 0, 0), "{c:?}");
    let mut late = good.clone();
    late.started_utc = "not a time".into();
    assert!(matches!(
        db.store(&late).await,
        Err(ResultsError::BadTime { .. })
    ));
    assert_eq!(db.store(&good).await.unwrap(), Stored::Inserted);
    db.close().await;
}

/// The database cannot be reached at the end of a run: the record waits in the run folder, the
/// run goes on; a later sync stores it once, and removes the waiting file.
pub async fn unreachable_then_synced(unreachable: &str, good: &ResultsUrl, root: &Path) {
    let dir = run_folder(root);
    let cfg = ResultsConfig {
        url: Some(unreachable.to_string()),
        connect_timeout_ms: 1500,
        ..ResultsConfig::default()
    };
    let t0 = std::time::Instant::now();
    let after = hook::after_run(&cfg, root, &dir).await;
    let pending = dir.join(outbox::PENDING_FILE);
    assert_eq!(after.files, vec![pending.clone()], "{:?}", after.notes);
    assert!(
        after.notes.iter().any(|n| n.contains("results sync")),
        "{:?}",
        after.notes
    );
    assert!(t0.elapsed() < Duration::from_secs(30));
    let kept = outbox::read(&pending).unwrap();
    assert_eq!(kept, RunRecord::from_run_folder(&dir).unwrap());
    let db = ResultsDb::open(good, TIMEOUT).await.unwrap();
    let t = outbox::sync(&db, root).await;
    assert!(t.is_ok(), "{:?}", t.failed);
    assert_eq!(t.stored, vec![kept.run_id.clone()]);
    assert!(!pending.exists());
    let t = outbox::sync(&db, root).await;
    assert!(t.stored.is_empty() && t.already.is_empty() && t.is_ok());
    assert_eq!(db.count_runs().await.unwrap(), 1);
    let runs = db.list(&ListFilter::default()).await.unwrap();
    let log_sha = runs[0].log_sha256.clone().unwrap();
    use sha2::Digest as _;
    let expect: String = sha2::Sha256::digest(std::fs::read(dir.join("run.mcap")).unwrap())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    assert_eq!(log_sha, expect);
    db.close().await;
}

/// The next run stores what an earlier run left waiting.
pub async fn next_run_stores_waiting(good: &str, root: &Path) {
    let dir = run_folder(root);
    let mut waiting = base_record();
    waiting.run_id = "EARLIER-RUN".into();
    std::fs::create_dir_all(root.join("earlier")).unwrap();
    outbox::keep(&root.join("earlier"), &waiting).unwrap();
    let cfg = ResultsConfig {
        url: Some(good.to_string()),
        ..ResultsConfig::default()
    };
    let after = hook::after_run(&cfg, root, &dir).await;
    assert!(after.files.is_empty(), "{:?}", after.notes);
    assert!(!root.join("earlier").join(outbox::PENDING_FILE).exists());
    let db = ResultsDb::open(&ResultsUrl::parse(good).unwrap(), TIMEOUT)
        .await
        .unwrap();
    assert_eq!(db.count_runs().await.unwrap(), 2);
    db.close().await;
}

/// N benches × M runs at once, each bench with its own connection pool, each run offered twice
/// (by its bench and by a neighbour): every run stored exactly once, with all its rows.
pub async fn concurrent_writers(url: &ResultsUrl, benches: u32, runs: u32) {
    let base = base_record();
    let mut tasks = Vec::new();
    for b in 0..benches {
        let url = url.clone();
        let base = base.clone();
        tasks.push(tokio::spawn(async move {
            let db = ResultsDb::open(&url, Duration::from_secs(60))
                .await
                .unwrap();
            let mut inserted = 0u32;
            for k in 0..runs {
                for bench in [b, (b + 1) % benches] {
                    let rec = variant(&base, &format!("Bench {bench}"), bench * 1000 + k, k, 5.0);
                    if db.store(&rec).await.unwrap() == Stored::Inserted {
                        inserted += 1;
                    }
                }
            }
            db.close().await;
            inserted
        }));
    }
    let mut inserted = 0;
    for t in tasks {
        inserted += t.await.unwrap();
    }
    let n = i64::from(benches * runs);
    assert_eq!(
        i64::from(inserted),
        n,
        "each run inserted by exactly one writer"
    );
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    assert_eq!(db.count_runs().await.unwrap(), n);
    let c = db.table_counts().await.unwrap();
    assert_eq!(c.requirements, 13 * n);
    assert_eq!(c.estimates, base.estimates.len() as i64 * n);
    db.close().await;
}

/// Import of run folders: a folder of run folders, again (already stored), and a folder
/// without runs (refused by name).
pub async fn import_run_folders(url: &ResultsUrl, root: &Path) {
    let runs = root.join("runs");
    let dir = run_folder(&runs);
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    let t = import::import(&db, std::slice::from_ref(&runs)).await;
    assert!(t.is_ok(), "{:?}", t.failed);
    assert_eq!(t.stored.len(), 1);
    let t = import::import(&db, std::slice::from_ref(&dir)).await;
    assert_eq!((t.stored.len(), t.already.len()), (0, 1));
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let t = import::import(&db, &[empty]).await;
    assert!(matches!(t.failed[0].1, ResultsError::NoRun { .. }));
    let h = db.unit_history("SIM-0001").await.unwrap();
    assert_eq!(h.runs.len(), 1);
    assert!(h.estimates.iter().any(|e| e.name == "eps_theta.kappa"));
    db.close().await;
}

/// The QA manager's questions over a small production.
pub async fn factory_questions(url: &ResultsUrl) {
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    let base = base_record();
    // 12 units, each run once; unit 3 fails the pitch tilt and passes on a retest; the pitch
    // tilt drifts upwards over the last units.
    let mut k = 0;
    for u in 0..12u32 {
        let pitch = 7.0 + 0.05 * f64::from(u % 3) + if u >= 6 { f64::from(u - 5) } else { 0.0 };
        let pitch = if u == 3 { 31.0 } else { pitch };
        db.store(&variant(&base, "Bench A", u, k, pitch))
            .await
            .unwrap();
        k += 1;
    }
    db.store(&variant(&base, "Bench B", 3, k, 7.1))
        .await
        .unwrap();
    let fails = db
        .list(&ListFilter {
            verdict: Some(Verdict::Fail),
            ..ListFilter::default()
        })
        .await
        .unwrap();
    assert_eq!(fails.len(), 1);
    assert_eq!(fails[0].unit_serial, "U0003");
    assert_eq!(fails[0].failed, vec!["pitch_shaft_tilt".to_string()]);
    let at_b = db
        .list(&ListFilter {
            station: Some("Bench B".into()),
            ..ListFilter::default()
        })
        .await
        .unwrap();
    assert_eq!(at_b.len(), 1);
    let since = ListFilter::parse_since("2027-01-15T12:00:00Z").unwrap();
    let recent = db
        .list(&ListFilter {
            since_unix: Some(since),
            ..ListFilter::default()
        })
        .await
        .unwrap();
    assert!(
        recent
            .iter()
            .all(|r| r.started_utc.as_str() >= "2027-01-15T12:00:00Z")
    );
    assert_eq!(recent.len(), 9);
    let h = db.unit_history("U0003").await.unwrap();
    assert_eq!(h.runs.len(), 2);
    assert_eq!(
        (h.runs[0].verdict.as_str(), h.runs[1].verdict.as_str()),
        ("FAIL", "PASS")
    );
    // Latest PASS per unit: 12 points, unit 3's retest among them.
    let s = db
        .series("pitch_shaft_tilt", Scope::LatestPassPerUnit)
        .await
        .unwrap();
    assert_eq!(s.points.len(), 12);
    assert!(
        s.points
            .iter()
            .any(|p| p.unit_serial == "U0003" && p.value == 7.1)
    );
    let spec = s.spec.unwrap();
    assert_eq!(spec.limit, 30.0);
    let all = db.series("pitch_shaft_tilt", Scope::AllRuns).await.unwrap();
    assert_eq!(all.points.len(), 13);
    let values: Vec<f64> = s.points.iter().map(|p| p.value).collect();
    let chart = spc::control_chart(&values, s.spec).unwrap();
    assert!(
        chart
            .signals
            .iter()
            .any(|x| x.rule == spc::Rule::SixTrending),
        "{:?}",
        chart.signals
    );
    assert!(chart.capability.is_some());
    let est = db.series("eps_theta.kappa", Scope::AllRuns).await.unwrap();
    assert_eq!(est.kind, "estimate");
    assert!(est.spec.is_none());
    assert!(matches!(
        db.series("no_such_thing", Scope::AllRuns).await,
        Err(ResultsError::UnknownParameter { .. })
    ));
    // Export: every requirement, estimate and instrument value of every run.
    let mut csv = Vec::new();
    let rows = db.export_csv(&mut csv).await.unwrap();
    let per_run = 13 + base.estimates.len() as u64 + instrument_values(&base);
    assert_eq!(rows, 13 * per_run);
    let text = String::from_utf8(csv).unwrap();
    assert!(text.starts_with("run_id,unit_model,unit_serial,"));
    db.close().await;
}

fn instrument_values(r: &RunRecord) -> u64 {
    r.instrument_errors
        .iter()
        .map(|i| 2 + u64::from(i.tilt_axis_as.is_some()))
        .sum()
}

/// Bench health: an instrument that drifts beyond the tolerance is reported for its station.
pub async fn bench_health(url: &ResultsUrl) {
    let db = ResultsDb::open(url, TIMEOUT).await.unwrap();
    let base = base_record();
    let serial = base.instrument_errors[0].serial.clone();
    for k in 0..5u32 {
        let mut r = variant(&base, "Bench A", k, k, 5.0);
        r.instrument_errors[0].collimation_as += 2.0 * f64::from(k);
        db.store(&r).await.unwrap();
    }
    let cfg = ResultsConfig::default();
    let h = db.bench_health(&cfg, 5.0, None).await.unwrap();
    let moved = h.iter().find(|i| i.serial == serial).unwrap();
    assert_eq!(moved.points.len(), 5);
    assert_eq!(moved.warnings.len(), 1, "{:?}", moved.warnings);
    assert!(moved.warnings[0].contains("collimation"));
    let steady: Vec<_> = h.iter().filter(|i| i.serial != serial).collect();
    assert!(steady.iter().all(|i| i.warnings.is_empty()));
    assert!(
        db.bench_health(&cfg, 5.0, Some("Bench Z"))
            .await
            .unwrap()
            .is_empty()
    );
    // With the certificate as reference, the same history is within tolerance of it.
    let mut cfg = ResultsConfig::default();
    let last = &moved.points[4];
    cfg.reference.insert(
        serial.clone(),
        shaftcal::config::results::InstrumentReference {
            collimation_as: last.collimation_as - 1.0,
            index_as: last.index_as,
            tilt_axis_as: None,
        },
    );
    let h = db.bench_health(&cfg, 5.0, Some("Bench A")).await.unwrap();
    assert!(h.iter().all(|i| i.warnings.is_empty()), "{h:?}");
    db.close().await;
}
