//! The run folder's reports from real evaluations (the procedure on the direct simulation): the
//! HTML escapes hostile strings, `compensation.toml` reads back, and `junit.xml` validates against
//! the published Ant JUnit schema (tests/data/JUnit.xsd) with `xmllint` (those tests are
//! `#[ignore]`d for machines without it; `.ci/run` installs it and runs them).

use std::path::Path;
use std::process::Command;

use shaftcal::config::BenchConfig;
use shaftcal::procedure::acquire::Acquisition;
use shaftcal::procedure::evaluate::{Evaluation, evaluate};
use shaftcal::procedure::measure::{Measurement, Step};
use shaftcal::procedure::report::{
    CompensationTable, LogFile, RunHeader, StepDuration, write_reports,
};
use shaftcal::procedure::requirements::Verdict;
use shaftcal::record::messages::StopKind;
use shaftcal::simbench::direct::DirectSim;

const HOSTILE: &str = "<script>alert('x')</script> & \"q\" ]]> \u{1}";

fn config(name: &str) -> BenchConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench-configs")
        .join(name);
    BenchConfig::from_file(&path).unwrap()
}

/// The procedure on the direct simulation, stopped after `stop_after` measurements if given.
fn run(cfg: &BenchConfig, stop_after: Option<usize>) -> (Evaluation, Vec<Measurement>) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .build()
        .unwrap();
    let mut bench = DirectSim::new(cfg);
    let mut progress = |_: &_, _: Option<&_>| {};
    let mut ms = rt.block_on(async {
        let mut acq = Acquisition::new(&mut bench, cfg, &mut progress);
        acq.run_all().await.unwrap();
        acq.measurements
    });
    let stopped = stop_after.map(|n| {
        ms.truncate(n);
        Verdict::Error
    });
    (evaluate(cfg, &ms, stopped), ms)
}

fn header(serial: &str, stop_reason: Option<String>) -> RunHeader {
    let stop_kind = if stop_reason.is_some() {
        StopKind::TheodoliteTimeout
    } else {
        StopKind::Completed
    };
    RunHeader {
        run_id: format!("{serial}-20261216T120000Z"),
        unit_model: format!("model {HOSTILE}"),
        unit_serial: serial.into(),
        station: format!("station {HOSTILE}"),
        operator: format!("O'Brien {HOSTILE}"),
        backend: "sim".into(),
        software_version: "0.1.0".into(),
        config_sha256: "ab".repeat(32),
        config_path: "bench-configs/default.toml".into(),
        started_utc: "2026-12-16T12:00:00Z".into(),
        finished_utc: "2026-12-16T12:01:00Z".into(),
        hostname: shaftcal::procedure::report::host_name(),
        duration_s: 60.5,
        step_durations: vec![
            StepDuration {
                step: Step::Alignment,
                seconds: 4.25,
            },
            StepDuration {
                step: Step::PitchShaft,
                seconds: 10.0,
            },
        ],
        instruments: serde_json::json!({
            "theodolites": {"T1": {"serial": HOSTILE, "model": "TM50"}},
            "drives": {"star_pitch": {"vendor_id": 1234, "name": HOSTILE}},
        }),
        log: Some(LogFile {
            name: "run.mcap".into(),
            sha256: "cd".repeat(32),
            bytes: 1234,
        }),
        stop_kind,
        stop_reason,
        plan: None,
    }
}

/// Validates with `xmllint`, which the tests calling this need (they are `#[ignore]`d, and
/// `.ci/run` installs xmllint and runs them).
fn validate(junit: &Path) {
    let xsd = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/JUnit.xsd");
    let out = Command::new("xmllint")
        .arg("--noout")
        .arg("--schema")
        .arg(&xsd)
        .arg(junit)
        .output()
        .expect("xmllint is required: apt-get install libxml2-utils");
    assert!(
        out.status.success(),
        "junit.xml does not validate against JUnit.xsd:\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(junit).unwrap()
    );
}

struct Written {
    html: String,
    junit: String,
    toml: String,
    dir: tempfile::TempDir,
}

fn write(cfg: &BenchConfig, h: &RunHeader, e: &Evaluation, ms: &[Measurement]) -> Written {
    let dir = tempfile::tempdir().unwrap();
    write_reports(dir.path(), h, cfg, e, ms).unwrap();
    let read = |n: &str| std::fs::read_to_string(dir.path().join(n)).unwrap();
    Written {
        html: read("report.html"),
        junit: read("junit.xml"),
        toml: read("compensation.toml"),
        dir,
    }
}

#[test]
fn reports_of_a_failing_unit_escape_validate_and_read_back() {
    let cfg = config("out-of-spec.toml");
    let (e, ms) = run(&cfg, None);
    assert_eq!(e.verdict, Verdict::Fail);
    let h = header(HOSTILE, None);
    let w = write(&cfg, &h, &e, &ms);

    // HTML: every hostile string escaped, nothing executable, the failure summarised.
    assert!(
        !w.html.contains("<script>"),
        "unescaped markup in report.html"
    );
    assert!(w.html.contains("&lt;script&gt;alert('x')&lt;/script&gt;"));
    assert!(w.html.contains("ρx") && w.html.contains("ΔH"));
    let failed = e
        .requirements
        .iter()
        .find(|r| r.outcome == Verdict::Fail)
        .unwrap();
    assert!(
        w.html
            .contains(&format!("tr class=\"row-FAIL\" id=\"req-{}\"", failed.id)),
        "the failing row is highlighted"
    );
    let summary = &w.html
        [w.html.find("id=\"summary\"").unwrap()..w.html.find("id=\"requirements\"").unwrap()];
    assert!(summary.contains("pitch-shaft tilt |(κ, i)|"), "{summary}");
    assert!(summary.contains("″ &gt; 30″"), "{summary}");
    assert!(w.html.contains("SHA-256 ") && w.html.contains(&"cd".repeat(32)));
    assert!(w.html.contains("Reviewed by"));
    assert!(!w.html.contains("Some(") && !w.html.contains("None"));
    // Every estimate row has a 1σ: the offsets' σ are printed.
    let o = e.offsets.unwrap();
    assert!(w.html.contains(&format!("{:.2}″", o.rho_x_sigma_as)));

    // compensation.toml reads back with the serial as written.
    let t: CompensationTable = toml::from_str(&w.toml).unwrap();
    assert_eq!(t.unit_serial, HOSTILE);
    let c = t.calib.unwrap();
    assert!(c.rho_x_sigma_as > 0.0 && c.dh_z_sigma_as > 0.0);
    assert!(t.eps_theta.unwrap().sigma_as[0] > 0.0);

    // JUnit: times, types, properties, the real host name; valid against the schema.
    assert!(w.junit.contains("type=\"out_of_limit\""));
    assert!(w.junit.contains(&format!(
        "hostname=\"{}\"",
        shaftcal::procedure::report::host_name()
    )));
    for p in [
        "unit_serial",
        "software_version",
        "config_sha256",
        "operator",
    ] {
        assert!(w.junit.contains(&format!("<property name=\"{p}\"")), "{p}");
    }
    let cases = w.junit.matches("<testcase ").count();
    assert_eq!(cases, e.requirements.len());
    assert_eq!(
        w.junit
            .lines()
            .filter(|l| l.contains("<testcase ") && l.contains(" time=\""))
            .count(),
        cases
    );
    assert!(
        w.junit
            .contains("classname=\"shaftcal.step1-3\" time=\"4.250\"")
    );
}

#[test]
#[ignore = "needs xmllint (apt-get install libxml2-utils); .ci/run runs it"]
fn junit_of_a_failing_unit_validates_against_the_xsd() {
    let cfg = config("out-of-spec.toml");
    let (e, ms) = run(&cfg, None);
    let w = write(&cfg, &header(HOSTILE, None), &e, &ms);
    validate(&w.dir.path().join("junit.xml"));
}

/// The default unit's run stopped 20 positions into step 8a's sweep.
fn stopped_in_step_8a(cfg: &BenchConfig) -> (Evaluation, Vec<Measurement>) {
    let (full, ms_all) = run(cfg, None);
    assert_eq!(full.verdict, Verdict::Pass);
    let cut = ms_all
        .iter()
        .position(|m| m.step == Step::PitchShaft)
        .unwrap()
        + 20;
    run(cfg, Some(cut))
}

#[test]
fn a_stopped_run_marks_its_incomplete_sweep() {
    let cfg = config("default.toml");
    let (e, ms) = stopped_in_step_8a(&cfg);
    assert_eq!(e.verdict, Verdict::Error);
    let fits_8a = e.pitch_shaft.as_ref().expect("the partial sweep is fitted");
    assert_eq!(fits_8a.angles_deg.len(), 20);
    let pitch = e
        .requirements
        .iter()
        .find(|r| r.id == "pitch_shaft_tilt")
        .unwrap();
    assert_ne!(pitch.outcome, Verdict::Pass, "{}", pitch.detail);
    assert!(
        pitch.detail.contains("incomplete sweep"),
        "{}",
        pitch.detail
    );
    // pitch_shaft_tilt rests on 8a and 8b: 20 measured of the two sweeps' positions.
    assert!(cfg.plan.pitch_reversal);
    let planned = 2 * cfg.plan.pitch_stations_deg().len();
    let h = header("SIM-0001", Some("theodolite T1 did not answer".into()));
    let w = write(&cfg, &h, &e, &ms);
    assert!(
        w.html
            .contains(&format!("incomplete: 20 of {planned} measured")),
        "positions measured of planned in the requirements table"
    );
    assert!(w.html.contains(
        "Why the run stopped (<code>theodolite_timeout</code>): theodolite T1 did not answer"
    ));
    // Unmeasured rows show the limit form of the measured ones.
    let row = |id: &str| {
        let start = w.html.find(&format!("id=\"req-{id}\"")).unwrap();
        let end = start + w.html[start..].find("</tr>").unwrap();
        w.html[start..end].to_owned()
    };
    let rtz = row("return_to_zero");
    assert!(rtz.contains("not measured"), "{rtz}");
    assert!(rtz.contains("≤ 3″") && !rtz.contains("|x|"), "{rtz}");
    // A prediction from the partial sweep is measured, marked, and does not pass.
    let predicted = row("predicted_heading_to_ins");
    assert!(predicted.contains("incomplete: "), "{predicted}");
    assert!(!predicted.contains("o-PASS"), "{predicted}");
    assert!(row("ins_heading_alignment").contains("|x| ≤ 20″"));
    assert!(w.junit.contains("type=\"incomplete_sweep\""));
    // The requirements the stop left unmeasured carry the run's stop kind, not a generic type.
    assert!(w.junit.contains("type=\"theodolite_timeout\""));
    assert!(!w.junit.contains("type=\"not_measured\""));
    assert!(
        w.junit
            .contains("name=\"stop_kind\" value=\"theodolite_timeout\"")
    );
}

#[test]
#[ignore = "needs xmllint (apt-get install libxml2-utils); .ci/run runs it"]
fn junit_of_a_stopped_run_validates_against_the_xsd() {
    let cfg = config("default.toml");
    let (e, ms) = stopped_in_step_8a(&cfg);
    let h = header("SIM-0001", Some("theodolite T1 did not answer".into()));
    let w = write(&cfg, &h, &e, &ms);
    validate(&w.dir.path().join("junit.xml"));
}
