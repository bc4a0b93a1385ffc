//! `shaftcal sim serve` and `shaftcal probe` as other programs use them: the simulated bench's
//! devices on real pseudo-terminals, talked to with the real drivers.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

fn config() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("bench-configs/default.toml")
        .display()
        .to_string()
}

#[test]
fn sim_serve_names_its_devices_and_serves_until_stdin_closes() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(["sim", "serve", &config()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let paths: serde_json::Value = serde_json::from_str(&line).expect("one JSON line");
    let t1 = paths["theodolites"]["T1"].as_str().unwrap().to_string();
    let t2 = paths["theodolites"]["T2"].as_str().unwrap().to_string();
    let can = paths["can"]["slcan"].as_str().unwrap().to_string();
    assert!(
        t1.starts_with("/dev/pts/") && can.starts_with("/dev/pts/"),
        "{line}"
    );

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        for (path, crc) in [(&t1, false), (&t2, true)] {
            let opts = shaftcal::geocom::ClientOptions {
                crc,
                ..Default::default()
            };
            let info = tokio::time::timeout(
                Duration::from_secs(20),
                shaftcal::geocom::probe(path, 115_200, opts),
            )
            .await
            .expect("probe in time")
            .expect("the simulated theodolite answers");
            assert_eq!(info.name, "TM30");
        }
        let nodes: Vec<_> = [1, 2, 3]
            .iter()
            .map(|n| shaftcal::canopen::NodeId::new(*n).unwrap())
            .collect();
        // The simulated adapter, opened as `shaftcal check` opens a configured one.
        let bus =
            shaftcal::can::slcan::SlcanBus::open_serial(&can, shaftcal::can::slcan::Bitrate::M1)
                .await
                .expect("the SLCAN adapter opens");
        let reports = tokio::time::timeout(
            Duration::from_secs(20),
            shaftcal::canopen::probe::probe(
                bus,
                &nodes,
                shaftcal::canopen::master::MasterConfig::default(),
            ),
        )
        .await
        .expect("probe in time");
        for r in &reports {
            assert_eq!(r.device_type, Some(0x0002_0192), "{r:?}");
        }
    });

    // Closing standard input stops the server.
    child.stdin.take().unwrap().write_all(b"").unwrap();
    let status = child.wait().unwrap();
    assert!(status.success());
}

/// Run `shaftcal args` (check or probe of the default two-theodolite bench): it succeeds with one
/// JSON line per theodolite and per drive; the lines.
fn check_passes(args: &[&str]) -> Vec<serde_json::Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 5, "{text}");
    lines
}

/// `check` reaches the devices as a run does: with `[sim] transport = "memory"` the simulated
/// bench in its own process, every instrument and drive identified there.
#[test]
fn check_reaches_the_simulated_bench_in_memory_as_a_run_does() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bench.toml");
    let text = std::fs::read_to_string(config()).unwrap();
    std::fs::write(
        &path,
        text.replacen("\n[sim]\n", "\n[sim]\ntransport = \"memory\"\n", 1),
    )
    .unwrap();
    let lines = check_passes(&["check", path.to_str().unwrap()]);
    assert_eq!(lines[0]["port"], "memory:T1", "{lines:?}");
    assert_eq!(lines[0]["info"]["name"], "TM30");
    for l in &lines[2..] {
        assert!(l["can"].as_str().unwrap().contains("in-memory"), "{l}");
        assert!(l["error"].is_null(), "{l}");
    }
}

#[test]
fn probe_reports_every_instrument_and_drive() {
    let lines = check_passes(&["probe", &config()]);
    assert_eq!(lines[0]["info"]["name"], "TM30");
    let names: Vec<&str> = lines[2..]
        .iter()
        .map(|l| l["node"]["device_name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "SimGimbal-INS-Azimuth",
            "SimGimbal-Star-Azimuth",
            "SimGimbal-Star-Pitch"
        ]
    );
    assert!(lines[2]["node"]["nmt_state"].is_string(), "{lines:?}");
}

#[test]
fn bad_config_is_located_and_nothing_starts() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(config()).unwrap().replacen(
        "pitch_to_deg = 80.0",
        "pitch_to_deg = 88.0",
        1,
    );
    std::fs::write(&p, &text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args([
            "run",
            p.to_str().unwrap(),
            "--quiet",
            "--out",
            dir.path().to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    let line = text
        .lines()
        .position(|l| l.starts_with("pitch_to_deg"))
        .unwrap()
        + 1;
    assert!(err.contains(&format!("bad.toml:{line}:")), "{err}");
    assert!(err.contains("outside the star_pitch axis limits"), "{err}");
}

/// `check` names the devices that are not what the configuration says (T2's name, the pitch
/// drive's serial number) and exits 2; the others pass; the right identities pass.
#[test]
fn check_refuses_devices_that_are_not_the_configured_ones() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(config()).unwrap();
    let check = |text: String| {
        let path = dir.path().join("bench.toml");
        std::fs::write(&path, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_shaftcal"))
            .arg("check")
            .arg(&path)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        (out.status.code(), lines)
    };
    let wrong = text
        .replacen("[theodolites.T2]", "[theodolites.T2]\nmodel = \"TS60\"", 1)
        .replacen("[axes.star_pitch]", "[axes.star_pitch]\nserial = 7", 1);
    let (code, lines) = check(wrong);
    assert_eq!(code, Some(2), "{lines:?}");
    let errors: Vec<&str> = lines.iter().filter_map(|l| l["error"].as_str()).collect();
    assert_eq!(errors.len(), 2, "{lines:?}");
    assert!(errors[0].contains("T2") && errors[0].contains("TS60") && errors[0].contains("TM30"));
    assert!(errors[1].contains("star_pitch") && errors[1].contains("expects 7"));
    let right = text
        .replacen(
            "[theodolites.T1]",
            "[theodolites.T1]\nserial = 362514\nmodel = \"TM30\"",
            1,
        )
        .replacen(
            "[axes.star_pitch]",
            "[axes.star_pitch]\nserial = 1358954499\ndevice_name = \"SimGimbal-Star-Pitch\"",
            1,
        );
    let (code, lines) = check(right);
    assert_eq!(code, Some(0), "{lines:?}");
}
