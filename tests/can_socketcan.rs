//! SocketCAN: the master and a pitch sweep against the simulated drives on `vcan0`, and an
//! independent CANopen master (Python `python-can` + `canopen`, tests/python/canopen_master.py)
//! against the drives of `shaftcal sim serve --can socketcan:vcan0`.
//!
//! Needs a kernel with CAN and a `vcan0` interface (docs/protocols/socketcan-in-a-vm.md), so the
//! tests are `#[ignore]`d for machines without one; `.ci/run` runs them with `--ignored` in a VM
//! that has vcan0.

mod python_support;
mod sim_support;

use std::io::Write;
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use python_support::require_python_module;
use serde_json::{Value, json};
use shaftcal::config::BenchConfig;
use sim_support::{LONG, SimServe, lines_of, wait_exit};

use shaftcal::can::socketcan::SocketCanBus;
use shaftcal::canopen::master::{Master, MasterConfig};
use shaftcal::gimbal::{AxisConfig, Gimbal, GimbalConfig};
use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::BusConfig;

fn open(ifname: &str) -> SocketCanBus {
    SocketCanBus::open(ifname).unwrap_or_else(|e| {
        panic!("opening {ifname}: {e} (this test needs a vcan0 interface: docs/protocols/socketcan-in-a-vm.md)")
    })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "needs a vcan0 interface; .ci/run runs it in a VM that has one"]
async fn pitch_sweep_on_vcan0() {
    let (sim_bus, host_bus) = (open("vcan0"), open("vcan0"));
    let shafts = ShaftState::default();
    let (_control, sim) =
        shaftcal::can::sim::serve(sim_bus, BusConfig::bench(20.0), shafts.clone());
    let (master, tasks) = Master::start(host_bus, MasterConfig::default());
    let fast = |mut a: AxisConfig| {
        a.velocity_dps = 90.0;
        a.acceleration_dps2 = 360.0;
        a
    };
    let cfg = GimbalConfig {
        ins_azimuth: fast(AxisConfig::ins_azimuth()),
        star_azimuth: fast(AxisConfig::star_azimuth()),
        star_pitch: fast(AxisConfig::star_pitch()),
        park_deg: [0.0; 3],
        plan_deg: Default::default(),
    };
    let run = async {
        let mut g = Gimbal::connect(&master, cfg).await.unwrap();
        let reports = g.pitch_sweep(-80.0, 80.0, 10.0).await.unwrap();
        assert_eq!(reports.len(), 17);
        let t = shafts.snapshot().get(ShaftId::StarPitch).to_degrees();
        assert!((t - 80.0).abs() <= 360.0 / 1_048_576.0, "truth {t}");
    };
    tokio::time::timeout(Duration::from_secs(60), run)
        .await
        .expect("sweep finished");
    tasks.shutdown().await;
    sim.abort();
}

/// The Python master, one phase per line (tests/python/canopen_master.py).
struct Script {
    child: Child,
    stdin: ChildStdin,
    lines: mpsc::Receiver<String>,
}

impl Script {
    fn phase(&mut self, name: &str) -> Value {
        let Ok(line) = self.lines.recv_timeout(LONG) else {
            let status = wait_exit(&mut self.child, "canopen_master.py");
            panic!(
                "canopen_master.py wrote no {name:?} line and ended with {status} (its traceback is above)"
            );
        };
        let v: Value = serde_json::from_str(&line)
            .unwrap_or_else(|e| panic!("canopen_master.py wrote {line:?}: {e}"));
        eprintln!("canopen_master.py: {v}");
        assert_eq!(v["phase"], name, "{v}");
        v
    }

    /// Lets the script go on to its next phase.
    fn go(&mut self) {
        writeln!(self.stdin, "go").unwrap();
        self.stdin.flush().unwrap();
    }
}

fn u64_of(v: &Value, key: &str) -> u64 {
    v[key].as_u64().unwrap_or_else(|| panic!("{key} in {v}"))
}

fn i64_of(v: &Value, key: &str) -> i64 {
    v[key].as_i64().unwrap_or_else(|| panic!("{key} in {v}"))
}

/// `python-can` and `canopen` drive node 3 (star pitch) through NMT, SDO (expedited and
/// segmented), the CiA 402 state machine and a profile-position move, then see an injected drive
/// fault as an EMCY and the statusword's Fault, an injected heartbeat loss as canopen's heartbeat
/// wait timing out, and the heartbeat again after `clear`; everything read agrees with the
/// bench configuration and docs/simulator.md §5.
#[test]
#[ignore = "needs a vcan0 interface and Python with python-can and canopen; .ci/run runs it in a VM that has one"]
fn python_canopen_master_on_vcan0() {
    require_python_module("can", "python-can");
    require_python_module("canopen", "canopen");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let config_path = root.join("bench-configs/default.toml");
    let cfg = BenchConfig::from_file(&config_path).unwrap();
    let axis = &cfg.axes.star_pitch;
    // The script talks to node 3.
    assert_eq!(axis.node_id, 3, "[axes.star_pitch] node_id");
    let per_rev = f64::from(axis.counts_per_rev) * axis.gear_ratio;
    let direction = f64::from(axis.direction);
    let zero = axis.zero_offset_counts as f64;
    let counts_of = |deg: f64| (direction * deg / 360.0 * per_rev + zero).round() as i64;
    let deg_of = |counts: i64| direction * (counts as f64 - zero) / per_rev * 360.0;
    let target = counts_of(12.5);

    let config_arg = config_path.display().to_string();
    let mut server = SimServe::start(&[&config_arg, "--can", "socketcan:vcan0"], true);
    let endpoints = server.endpoints.clone();
    assert_eq!(
        endpoints["can"],
        json!({"socketcan": "vcan0"}),
        "{endpoints}"
    );
    assert_eq!(endpoints["control"], "stdin", "{endpoints}");

    let mut child = Command::new("python3")
        .arg(root.join("tests/python/canopen_master.py"))
        .arg("vcan0")
        .arg(target.to_string())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut script = Script {
        stdin: child.stdin.take().unwrap(),
        lines: lines_of(child.stdout.take().unwrap()),
        child,
    };

    // Phase 1: identification, the state machine and a move.
    let m = script.phase("move");
    assert_eq!(m["heartbeat_state"], "PRE-OPERATIONAL", "{m}");
    assert_eq!(m["nmt_state"], "OPERATIONAL", "{m}");
    assert_eq!(u64_of(&m, "device_type"), 0x0002_0192, "{m}");
    let name = "SimGimbal-Star-Pitch";
    assert_eq!(m["device_name"], name, "{m}");
    // Segmented upload: the initiate response is 0x41 (segmented, size indicated), then
    // 7 bytes per segment.
    assert_eq!(u64_of(&m, "device_name_initiate_scs"), 0x41, "{m}");
    assert_eq!(
        u64_of(&m, "device_name_segments"),
        name.len().div_ceil(7) as u64,
        "{m}"
    );
    assert_eq!(u64_of(&m, "identity_entries"), 4, "{m}");
    let serial = 0x5100_0000 + u64::from(axis.node_id);
    assert_eq!(
        m["identity"],
        json!([0x0000_05A7, 0x0402_0001, 0x0001_0000, serial]),
        "{m}"
    );
    assert_eq!(u64_of(&m, "statusword_initial"), 0x0640, "{m}");
    assert_eq!(i64_of(&m, "mode_display"), 1, "{m}");
    assert_eq!(
        m["statusword_steps"],
        json!([0x0631, 0x0633, 0x0637]),
        "{m}"
    );
    assert_eq!(i64_of(&m, "target"), target, "{m}");
    assert_eq!(u64_of(&m, "statusword_reached") & 0x046F, 0x0427, "{m}");
    assert_eq!(i64_of(&m, "position_actual"), target, "{m}");
    assert_eq!(i64_of(&m, "position_demand"), target, "{m}");
    assert_eq!(u64_of(&m, "statusword_disabled"), 0x0640, "{m}");
    assert_eq!(i64_of(&m, "position_after_disable"), target, "{m}");
    assert_eq!(m["emcy_before_fault"], json!([]), "{m}");

    // The simulator's truth: the angle those counts mean on the pitch shaft.
    let shafts = server.ok(json!({"id": 0, "cmd": "shafts"}));
    let pitch = shafts["star_pitch_deg"].as_f64().unwrap();
    let want = deg_of(target);
    assert!((want - 12.5).abs() < 360.0 / per_rev, "{want}");
    assert!(
        (pitch - want).abs() < 1e-9,
        "star_pitch_deg {pitch}, counts {target} mean {want}"
    );

    // Phase 2: a drive fault, 0x5080, seen as canopen's EMCY and the statusword's Fault.
    let code = 0x5080;
    server.ok(json!({"id": 1, "cmd": "inject", "node": 3,
        "fault": {"kind": "drive_fault", "code": code}}));
    script.go();
    let f = script.phase("fault");
    // Error register 0x01 (generic) for a code that is not 0x8xxx; 5 zero bytes of vendor data.
    assert_eq!(f["emcy"], json!([[code, 0x01, "0000000000"]]), "{f}");
    assert_eq!(f["emcy_active"], json!([code]), "{f}");
    assert_eq!(u64_of(&f, "statusword"), 0x0608, "{f}");
    assert_eq!(u64_of(&f, "error_code"), code, "{f}");
    assert_eq!(u64_of(&f, "error_register"), 0x01, "{f}");

    // Phase 3: the heartbeat stops; SDO still answers.
    server.ok(json!({"id": 2, "cmd": "inject", "node": 3,
        "fault": {"kind": "heartbeat_loss"}}));
    script.go();
    let h = script.phase("heartbeat_loss");
    assert_eq!(h["timed_out"], true, "{h}");
    assert_eq!(u64_of(&h, "statusword"), 0x0608, "{h}");

    // Phase 4: `clear` brings the heartbeat back, the fault stays latched until the master's
    // fault reset, which sends the EMCY error reset.
    server.ok(json!({"id": 3, "cmd": "clear", "node": 3}));
    script.go();
    let c = script.phase("cleared");
    assert_eq!(c["heartbeat_state"], "OPERATIONAL", "{c}");
    assert_eq!(u64_of(&c, "statusword_before_reset"), 0x0608, "{c}");
    assert_eq!(u64_of(&c, "statusword"), 0x0640, "{c}");
    assert_eq!(c["emcy_after_reset"], json!([[0, 0, "0000000000"]]), "{c}");
    assert_eq!(c["emcy_active"], json!([]), "{c}");
    assert_eq!(u64_of(&c, "error_code"), 0, "{c}");
    assert_eq!(u64_of(&c, "error_register"), 0, "{c}");

    let status = wait_exit(&mut script.child, "canopen_master.py");
    assert!(status.success(), "canopen_master.py: {status}");

    let status = server.signal("TERM");
    assert!(status.success(), "sim serve after SIGTERM: {status}");
}
