//! `shaftcal sim serve` steered as another team's CI steers it: the control channel (standard
//! input or a Unix socket), scenario files and the MCAP record, each command checked by what it
//! does on the wire (raw GeoCOM lines over TCP, raw CAN frames through the SLCAN adapter), and
//! every refused command checked to change nothing.

mod sim_support;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use shaftcal::can::slcan::{Bitrate, SlcanBus};
use shaftcal::can::{CanBus, CanRx, CanTx, Frame};
use sim_support::SimServe;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader as AsyncBufReader};
use tokio::net::TcpStream;

fn config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("bench-configs/default.toml")
}

/// A running `sim serve` with standard input as its control channel and TCP theodolites.
struct Sim(SimServe);

impl Sim {
    fn start(extra: &[&str]) -> Sim {
        let cfg = config();
        let mut args = vec![cfg.to_str().unwrap(), "--tcp", "127.0.0.1:0"];
        args.extend_from_slice(extra);
        Sim(SimServe::start(&args, true))
    }

    fn endpoints(&self) -> &Value {
        &self.0.endpoints
    }

    fn cmd(&mut self, c: Value) -> Value {
        self.0.cmd(c)
    }

    fn ok(&mut self, c: Value) -> Value {
        self.0.ok(c)
    }

    fn refused(&mut self, c: Value, why: &str) {
        let r = self.cmd(c.clone());
        assert_eq!(r["ok"], false, "{c} → {r}");
        let e = r["error"].as_str().unwrap();
        assert!(e.contains(why), "{c} → {e}");
    }

    fn tcp(&self, name: &str) -> String {
        self.endpoints()["tcp"][name].as_str().unwrap().to_string()
    }

    fn slcan(&self) -> String {
        self.endpoints()["can"]["slcan"]
            .as_str()
            .unwrap()
            .to_string()
    }

    /// SIGTERM, and the exit status.
    fn terminate(self) -> std::process::ExitStatus {
        self.0.signal("TERM")
    }
}

/// A raw GeoCOM line client over TCP.
struct Geocom {
    rd: AsyncBufReader<tokio::net::tcp::OwnedReadHalf>,
    wr: tokio::net::tcp::OwnedWriteHalf,
}

impl Geocom {
    async fn connect(addr: &str) -> Geocom {
        let (rd, wr) = TcpStream::connect(addr).await.unwrap().into_split();
        Geocom {
            rd: AsyncBufReader::new(rd),
            wr,
        }
    }

    async fn send(&mut self, line: &str) {
        self.wr
            .write_all(format!("{line}\r\n").as_bytes())
            .await
            .unwrap();
    }

    /// The next line, or `None` if none comes within `wait` (or the link closed).
    async fn line(&mut self, wait: Duration) -> Option<String> {
        let mut buf = Vec::new();
        match tokio::time::timeout(wait, self.rd.read_until(b'\n', &mut buf)).await {
            Ok(Ok(n)) if n > 0 => Some(String::from_utf8_lossy(&buf).trim_end().to_string()),
            _ => None,
        }
    }

    async fn ask(&mut self, line: &str) -> String {
        self.send(line).await;
        self.line(Duration::from_secs(20))
            .await
            .unwrap_or_else(|| panic!("no reply to {line}"))
    }

    /// Whether the server closed the connection (EOF) within `wait`.
    async fn closed(&mut self, wait: Duration) -> bool {
        let mut buf = Vec::new();
        matches!(
            tokio::time::timeout(wait, self.rd.read_until(b'\n', &mut buf)).await,
            Ok(Ok(0)) | Ok(Err(_))
        )
    }
}

/// The Hz and V of a `TMC_GetAngle1` reply, arcsec.
fn angles_as(reply: &str) -> (f64, f64) {
    let params: Vec<&str> = reply.split(':').nth(1).unwrap().split(',').collect();
    assert_eq!(params[0], "0", "{reply}");
    let f = |i: usize| params[i].parse::<f64>().unwrap().to_degrees() * 3600.0;
    (f(1), f(2))
}

/// The mean Hz and V of `n` readings, arcsec.
async fn mean_angles(g: &mut Geocom, n: usize) -> (f64, f64) {
    let mut s = (0.0, 0.0);
    for _ in 0..n {
        let (hz, v) = angles_as(&g.ask("%R1Q,2003:1").await);
        s.0 += hz;
        s.1 += v;
    }
    (s.0 / n as f64, s.1 / n as f64)
}

/// Both halves of a CAN link.
struct Bus<T, R> {
    tx: T,
    rx: R,
}

impl<T: CanTx, R: CanRx> Bus<T, R> {
    async fn send(&mut self, f: Frame) -> Result<(), shaftcal::can::BusError> {
        self.tx.send(f).await
    }

    async fn recv(&mut self) -> Result<Frame, shaftcal::can::BusError> {
        self.rx.recv().await
    }
}

async fn open_bus(path: &str) -> Bus<impl CanTx, impl CanRx> {
    let (tx, rx) = SlcanBus::open_serial(path, Bitrate::M1)
        .await
        .unwrap()
        .split();
    Bus { tx, rx }
}

/// The frames with COB-ID `id` seen within `wait`.
async fn frames_within<T: CanTx, R: CanRx>(
    bus: &mut Bus<T, R>,
    id: u32,
    wait: Duration,
) -> Vec<Frame> {
    let mut seen = Vec::new();
    let until = tokio::time::Instant::now() + wait;
    while let Ok(Ok(f)) = tokio::time::timeout_at(until, bus.recv()).await {
        if f.id().raw() == id {
            seen.push(f);
        }
    }
    seen
}

/// The first frame with COB-ID `id` whose data `pred` accepts, within `wait`.
async fn wait_for<T: CanTx, R: CanRx>(
    bus: &mut Bus<T, R>,
    id: u32,
    pred: impl Fn(&[u8]) -> bool,
    wait: Duration,
) -> Option<Frame> {
    let until = tokio::time::Instant::now() + wait;
    while let Ok(Ok(f)) = tokio::time::timeout_at(until, bus.recv()).await {
        if f.id().raw() == id && pred(f.data()) {
            return Some(f);
        }
    }
    None
}

async fn sdo<T: CanTx, R: CanRx>(bus: &mut Bus<T, R>, node: u16, req: [u8; 8]) -> [u8; 8] {
    bus.send(Frame::standard(0x600 + node, &req).unwrap())
        .await
        .unwrap();
    let until = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let f = tokio::time::timeout_at(until, bus.recv())
            .await
            .expect("an SDO response")
            .unwrap();
        if f.id().raw() == 0x580 + u32::from(node) {
            return f.data().try_into().unwrap();
        }
    }
}

fn read_req(index: u16, sub: u8) -> [u8; 8] {
    let i = index.to_le_bytes();
    [0x40, i[0], i[1], sub, 0, 0, 0, 0]
}

fn write_req(index: u16, sub: u8, v: &[u8]) -> [u8; 8] {
    let i = index.to_le_bytes();
    let mut b = [
        0x23 | ((4 - v.len() as u8) << 2),
        i[0],
        i[1],
        sub,
        0,
        0,
        0,
        0,
    ];
    b[4..4 + v.len()].copy_from_slice(v);
    b
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

#[test]
fn theodolite_commands_show_on_the_wire_and_refused_ones_change_nothing() {
    let mut sim = Sim::start(&[]);
    let before = sim.ok(json!({"id": "s0", "cmd": "status"}));
    let truth_before = sim.ok(json!({"id": "t0", "cmd": "truth"}));
    // Refused: each says why, none changes anything.
    sim.refused(
        json!({"id": 1, "cmd": "inject", "theodolite": "T9", "fault": {"kind": "no_reply"}}),
        "no theodolite \"T9\"",
    );
    sim.refused(
        json!({"id": 2, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "melt"}}),
        "unknown variant `melt`",
    );
    sim.refused(json!({"id": 3, "cmd": "inject", "theodolite": "T1", "node": 3, "fault": {"kind": "no_reply"}}), "either");
    sim.refused(json!({"id": 4, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "garbage", "len": 0}}), "1 to 4096");
    sim.refused(
        json!({"id": 5, "cmd": "set_truth", "truth": {"eps_theta_as": [1.0, 2.0], "tilt": 3}}),
        "no field \"tilt\"",
    );
    sim.refused(
        json!({"id": 6, "cmd": "set_truth", "truth": {"eps_theta_as": [1.0]}}),
        "bad truth",
    );
    sim.refused(
        json!({"id": 7, "cmd": "time", "rate": -1.0}),
        "from 0 (paused) to 1000",
    );
    sim.refused(
        json!({"id": 8, "cmd": "point", "theodolite": "T1", "station": "S9", "target": "p_plus_x"}),
        "unknown variant `S9`",
    );
    sim.refused(json!({"id": 9, "cmd": "fly"}), "unknown variant `fly`");
    sim.refused(
        json!({"id": "9b", "cmd": "set_shafts", "star_pitch_deg": 10.0}),
        "the simulated drives turn the shafts",
    );
    sim.refused(
        json!({"id": 10, "cmd": "status", "verbose": true}),
        "unknown field `verbose`",
    );
    let r = sim.cmd(json!("not an object"));
    assert_eq!(r["ok"], false);
    let after = sim.ok(json!({"id": "s0", "cmd": "status"}));
    assert_eq!(
        after["theodolites"], before["theodolites"],
        "no fault scheduled"
    );
    assert_eq!(after["drives"], before["drives"]);
    assert_eq!(after["rate"], 1.0);
    assert_eq!(
        sim.ok(json!({"id": "t0", "cmd": "truth"})),
        truth_before,
        "truth unchanged"
    );

    let addr = sim.tcp("T1");
    rt().block_on(async {
        let mut g = Geocom::connect(&addr).await;
        // Nothing in view: the readings are the circle readings of where it points. Set up at S1
        // on the INS mirror P, then change the INS heading by 100″ under it.
        let p = sim.ok(json!({"id": 11, "cmd": "point", "theodolite": "T1", "station": "S1", "target": "p_plus_x"}));
        assert_eq!(p["face"], "I");
        let (hz0, v0) = mean_angles(&mut g, 8).await;
        assert!((hz0 - p["hz_deg"].as_f64().unwrap() * 3600.0).abs() < 3.0, "{hz0} {p}");
        let mut t = truth_before["truth"]["ins_misalignment_as"].clone();
        t[2] = json!(t[2].as_f64().unwrap() + 100.0);
        sim.ok(json!({"id": 12, "cmd": "set_truth", "truth": {"ins_misalignment_as": t}}));
        let (hz1, v1) = mean_angles(&mut g, 8).await;
        // Autocollimation on a mirror turned 100″ in azimuth: Hz moves by 100″ (sign by the
        // conventions of docs/method/error-model.md §1), V stays.
        assert!(((hz1 - hz0).abs() - 100.0).abs() < 2.0, "ΔHz {}", hz1 - hz0);
        assert!((v1 - v0).abs() < 2.0, "ΔV {}", v1 - v0);
        let truth = sim.ok(json!({"id": 13, "cmd": "truth"}));
        assert_eq!(truth["truth"]["ins_misalignment_as"], t);
        assert_eq!(truth["theodolites"]["T1"]["station"], "S1");
        assert_eq!(truth["theodolites"]["T1"]["target"], "p_plus_x");

        // wrong_tr_id: the reply carries the request's id + 1.
        sim.ok(json!({"id": 20, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "wrong_tr_id"}}));
        assert_eq!(g.ask("%R1Q,5004,7:").await, "%R1P,0,8:0,\"TM30\"");
        assert_eq!(g.ask("%R1Q,5004,7:").await, "%R1P,0,7:0,\"TM30\"", "one-shot");
        // after: two requests pass, the third gets the return code.
        sim.ok(json!({"id": 21, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "return_code", "code": 2}, "after": 2}));
        let st = sim.ok(json!({"id": 22, "cmd": "status"}));
        assert_eq!(st["theodolites"]["T1"]["scheduled_faults"].as_array().unwrap().len(), 1);
        for _ in 0..2 {
            assert_eq!(g.ask("%R1Q,5004:").await, "%R1P,0,0:0,\"TM30\"");
        }
        assert_eq!(g.ask("%R1Q,5004:").await, "%R1P,0,0:2");
        // garbage on its own line, then the reply.
        sim.ok(json!({"id": 23, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "garbage", "len": 12, "terminated": true}}));
        g.send("%R1Q,5004:").await;
        let noise = g.line(Duration::from_secs(20)).await.unwrap();
        assert!(!noise.starts_with("%R1P") && !noise.is_empty(), "{noise:?}");
        assert_eq!(g.line(Duration::from_secs(20)).await.unwrap(), "%R1P,0,0:0,\"TM30\"");
        // late: nothing within a second, the reply after 3 s.
        sim.ok(json!({"id": 24, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "late", "delay": 3.0}}));
        g.send("%R1Q,5004:").await;
        assert_eq!(g.line(Duration::from_secs(1)).await, None, "early");
        assert_eq!(g.line(Duration::from_secs(20)).await.unwrap(), "%R1P,0,0:0,\"TM30\"");
        // silent (no_reply on every request) until cleared.
        sim.ok(json!({"id": 25, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "no_reply"}, "every": true}));
        for _ in 0..3 {
            g.send("%R1Q,5004:").await;
            assert_eq!(g.line(Duration::from_millis(500)).await, None);
        }
        let c = sim.ok(json!({"id": 26, "cmd": "clear", "theodolite": "T1"}));
        assert_eq!(c["scheduled_faults_removed"]["theodolite T1"], 1);
        assert_eq!(g.ask("%R1Q,5004:").await, "%R1P,0,0:0,\"TM30\"");
        // disconnect: the server closes the connection; a new one is served.
        sim.ok(json!({"id": 27, "cmd": "inject", "theodolite": "T1", "fault": {"kind": "disconnect"}}));
        g.send("%R1Q,5004:").await;
        assert!(g.closed(Duration::from_secs(20)).await, "connection closed");
        let mut g = Geocom::connect(&addr).await;
        assert_eq!(g.ask("%R1Q,5004:").await, "%R1P,0,0:0,\"TM30\"");
        // T2 never saw any of it.
        let mut g2 = Geocom::connect(&sim.tcp("T2")).await;
        assert_eq!(g2.ask("%R1Q,5004,3:").await, "%R1P,0,3:0,\"TM30\"");
    });
    assert!(sim.terminate().success());
}

#[test]
fn with_external_drives_the_theodolites_see_the_shafts_they_report() {
    let mut sim = Sim::start(&["--can", "none"]);
    assert_eq!(sim.endpoints()["can"], json!({"external": true}));
    sim.refused(
        json!({"id": 1, "cmd": "inject", "node": 3, "fault": {"kind": "heartbeat_loss"}}),
        "the drives are external",
    );
    sim.refused(json!({"id": 2, "cmd": "clear", "node": 3}), "external");
    let status = sim.ok(json!({"id": 3, "cmd": "status"}));
    assert_eq!(status["drives"], json!({}), "{status}");
    sim.ok(json!({"id": 4, "cmd": "clear"}));

    let addr = sim.tcp("T1");
    rt().block_on(async {
        let mut g = Geocom::connect(&addr).await;
        // T1 on the INS mirror P: turning the INS azimuth shaft turns the mirror under it.
        sim.ok(json!({"id": 5, "cmd": "point", "theodolite": "T1", "station": "S1", "target": "p_plus_x"}));
        let (hz0, _) = mean_angles(&mut g, 8).await;
        let r = sim.ok(json!({"id": 6, "cmd": "set_shafts", "ins_azimuth_deg": 0.01}));
        assert_eq!(r["ins_azimuth_deg"], 0.01, "{r}");
        assert_eq!(r["star_pitch_deg"], 0.0, "the others unchanged: {r}");
        let (hz1, _) = mean_angles(&mut g, 8).await;
        // 0.01° is 36″; an autocollimation reading follows the mirror's angle one to one.
        let moved = (hz1 - hz0).abs();
        assert!((moved - 36.0).abs() < 3.0, "moved {moved}″");
        let shafts = sim.ok(json!({"id": 7, "cmd": "shafts"}));
        assert_eq!(shafts["ins_azimuth_deg"], 0.01);
    });
    assert!(sim.terminate().success());
}

#[test]
fn drive_commands_show_on_the_bus_and_time_can_be_paused() {
    let mut sim = Sim::start(&[]);
    let cfg = shaftcal::config::BenchConfig::from_file(&config()).unwrap();
    let pitch = &cfg.axes.star_pitch;
    let node = u16::from(pitch.node_id);
    let counts_per_deg = f64::from(pitch.counts_per_rev) * pitch.gear_ratio / 360.0;
    sim.refused(
        json!({"id": 1, "cmd": "inject", "node": 9, "fault": {"kind": "silent"}}),
        "no drive with node id 9",
    );
    sim.refused(
        json!({"id": 2, "cmd": "inject", "node": node, "fault": {"kind": "silent"}, "every": true}),
        "for theodolites",
    );
    sim.refused(
        json!({"id": 3, "cmd": "inject", "node": node, "fault": {"kind": "sdo_abort"}}),
        "missing field `code`",
    );
    let st = sim.ok(json!({"id": 4, "cmd": "status"}));
    assert!(
        st["drives"]
            .as_object()
            .unwrap()
            .values()
            .all(|d| d["scheduled_faults"] == json!([]))
    );
    let path = sim.slcan();
    rt().block_on(async {
        let mut bus = open_bus(&path).await;
        let hb = 0x700 + u32::from(node);
        assert!(wait_for(&mut bus, hb, |_| true, Duration::from_secs(20)).await.is_some(), "heartbeat");
        // heartbeat_loss until clear.
        sim.ok(json!({"id": 10, "cmd": "inject", "node": node, "fault": {"kind": "heartbeat_loss"}}));
        assert!(frames_within(&mut bus, hb, Duration::from_secs(1)).await.is_empty(), "heartbeat lost");
        sim.ok(json!({"id": 11, "cmd": "clear", "node": node}));
        assert!(wait_for(&mut bus, hb, |_| true, Duration::from_secs(20)).await.is_some(), "heartbeat back");
        // sdo_abort after one frame: the first read answers, the second is aborted.
        sim.ok(json!({"id": 12, "cmd": "inject", "node": node, "fault": {"kind": "sdo_abort", "code": 0x0800_0020u32}, "after": 1}));
        assert_eq!(sdo(&mut bus, node, read_req(0x1000, 0)).await[0], 0x43);
        let r = sdo(&mut bus, node, read_req(0x1000, 0)).await;
        assert_eq!(r, [0x80, 0x00, 0x10, 0x00, 0x20, 0x00, 0x00, 0x08]);
        // A paused simulation does not move: enable, command +10°, nothing moves until resumed.
        sim.ok(json!({"id": 13, "cmd": "pause"}));
        assert_eq!(sdo(&mut bus, node, write_req(0x6060, 0, &[1])).await[0], 0x60);
        for cw in [0x06u8, 0x07, 0x0F] {
            assert_eq!(sdo(&mut bus, node, write_req(0x6040, 0, &[cw, 0])).await[0], 0x60);
        }
        let target = (10.0 * counts_per_deg).round() as i32;
        sdo(&mut bus, node, write_req(0x607A, 0, &target.to_le_bytes())).await;
        sdo(&mut bus, node, write_req(0x6040, 0, &[0x1F, 0])).await;
        sdo(&mut bus, node, write_req(0x6040, 0, &[0x0F, 0])).await;
        tokio::time::sleep(Duration::from_secs(1)).await;
        let q = sim.ok(json!({"id": 14, "cmd": "shafts"}));
        assert_eq!(q["star_pitch_deg"], 0.0, "paused: {q}");
        let sw = sdo(&mut bus, node, read_req(0x6041, 0)).await;
        assert_eq!(sw[5] & 0x10, 0, "the set-point is not acknowledged while paused");
        sim.ok(json!({"id": 15, "cmd": "resume"}));
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let pos = sdo(&mut bus, node, read_req(0x6064, 0)).await;
            let sw = sdo(&mut bus, node, read_req(0x6041, 0)).await;
            if i32::from_le_bytes(pos[4..].try_into().unwrap()) == target && sw[5] & 0x04 != 0 {
                break;
            }
            assert!(Instant::now() < until, "the move did not finish after resume");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let q = sim.ok(json!({"id": 16, "cmd": "shafts"}));
        let want = f64::from(target) / counts_per_deg * f64::from(pitch.direction);
        let got = q["star_pitch_deg"].as_f64().unwrap();
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        // following_error: the next move stalls and the drive faults with 0x8611.
        sim.ok(json!({"id": 17, "cmd": "inject", "node": node, "fault": {"kind": "following_error"}}));
        sdo(&mut bus, node, write_req(0x607A, 0, &0i32.to_le_bytes())).await;
        sdo(&mut bus, node, write_req(0x6040, 0, &[0x1F, 0])).await;
        let emcy = 0x080 + u32::from(node);
        let stall = wait_for(&mut bus, emcy, |d| d[..2] == [0x11, 0x86], Duration::from_secs(20)).await;
        assert!(stall.is_some(), "no following-error EMCY");
        // drive_fault with its code, at once.
        sim.ok(json!({"id": 18, "cmd": "clear"}));
        // Reset the following-error fault (once its fault reaction has ended) and enable again.
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let sw = sdo(&mut bus, node, read_req(0x6041, 0)).await;
            if sw[4] & 0x6F == 0x27 {
                break;
            }
            assert!(Instant::now() < until, "the drive did not come back: {sw:02X?}");
            if sw[4] & 0x08 != 0 {
                sdo(&mut bus, node, write_req(0x6040, 0, &[0x00, 0])).await;
                sdo(&mut bus, node, write_req(0x6040, 0, &[0x80, 0])).await;
            }
            for cw in [0x06u8, 0x07, 0x0F] {
                sdo(&mut bus, node, write_req(0x6040, 0, &[cw, 0])).await;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        sim.ok(json!({"id": 19, "cmd": "inject", "node": node, "fault": {"kind": "drive_fault", "code": 0x5080}}));
        let fault = wait_for(&mut bus, emcy, |d| d[..3] == [0x80, 0x50, 0x01], Duration::from_secs(20)).await;
        assert!(fault.is_some(), "no EMCY 0x5080");
        // Fault reaction active (0x0F), then Fault (0x08) once stopped.
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let sw = sdo(&mut bus, node, read_req(0x6041, 0)).await;
            if sw[4] & 0x4F == 0x08 {
                break;
            }
            assert_eq!(sw[4] & 0x4F, 0x0F, "fault reaction: {sw:02X?}");
            assert!(Instant::now() < until, "no Fault state");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    });
    assert!(sim.terminate().success());
}

#[test]
fn a_scenario_plays_in_simulated_time_is_recorded_and_is_repeatable_by_seed() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("faults.toml");
    std::fs::write(
        &scenario,
        r#"
seed = 5

[[step]]
at_s = 0.0
cmd = "inject"
theodolite = "T1"
fault = { kind = "garbage", len = 24, terminated = true }
every = true

[[step]]
at_s = 0.5
cmd = "inject"
node = 3
fault = { kind = "heartbeat_loss" }

[[step]]
at_s = 2.0
cmd = "clear"
node = 3
"#,
    )
    .unwrap();
    let noise = |seed: Option<&str>, record: Option<&Path>| {
        let mut args = vec!["--scenario", scenario.to_str().unwrap()];
        if let Some(s) = seed {
            args.extend(["--seed", s]);
        }
        if let Some(r) = record {
            args.extend(["--record", r.to_str().unwrap()]);
        }
        let mut sim = Sim::start(&args);
        // The first step (at 0 s) is in before the first request.
        let until = Instant::now() + Duration::from_secs(20);
        while sim.ok(json!({"cmd": "status"}))["theodolites"]["T1"]["scheduled_faults"] == json!([])
        {
            assert!(
                Instant::now() < until,
                "the scenario's first step did not run"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let addr = sim.tcp("T1");
        let slcan = sim.slcan();
        let (lines, gap) = rt().block_on(async {
            let mut bus = open_bus(&slcan).await;
            let mut g = Geocom::connect(&addr).await;
            let mut lines = Vec::new();
            for _ in 0..2 {
                g.send("%R1Q,5004:").await;
                lines.push(g.line(Duration::from_secs(20)).await.unwrap());
                assert_eq!(
                    g.line(Duration::from_secs(20)).await.unwrap(),
                    "%R1P,0,0:0,\"TM30\""
                );
            }
            // Heartbeats of node 3 over 3 s: the longest gap spans the loss (0.5 s to 2 s).
            let mut last = tokio::time::Instant::now();
            let mut gap = Duration::ZERO;
            let until = last + Duration::from_secs(3);
            while let Ok(Ok(f)) = tokio::time::timeout_at(until, bus.recv()).await {
                if f.id().raw() == 0x703 {
                    gap = gap.max(last.elapsed());
                    last = tokio::time::Instant::now();
                }
            }
            (lines, gap)
        });
        assert!(sim.endpoints()["seed"].as_u64().is_some());
        assert!(sim.terminate().success());
        (lines, gap)
    };
    let record = dir.path().join("sim.mcap");
    let (a, gap) = noise(None, Some(&record));
    assert!(
        gap >= Duration::from_secs(1),
        "no heartbeat loss: longest gap {gap:?}"
    );
    let (b, _) = noise(None, None);
    let (c, _) = noise(Some("6"), None);
    assert_eq!(a, b, "the same seed gives the same line noise");
    assert_ne!(a, c, "another seed, other noise");
    assert!(a.iter().all(|l| !l.starts_with("%R1P")));

    // The record: each step with its reply, each fault injected, fired and cleared.
    let bytes = std::fs::read(&record).unwrap();
    let mut control = Vec::new();
    let mut faults = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: Value = serde_json::from_slice(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/sim/control" => control.push(v),
            "/sim/fault" => faults.push(v),
            t => panic!("unexpected topic {t}"),
        }
    }
    let sources: Vec<&str> = control
        .iter()
        .map(|c| c["source"].as_str().unwrap())
        .filter(|s| *s != "stdin")
        .collect();
    // Each step by the line of its [[step]] header.
    assert_eq!(sources, ["scenario:4", "scenario:11", "scenario:17"]);
    assert!(control.iter().all(|c| c["ok"] == true), "{control:?}");
    let events: Vec<(String, String)> = faults
        .iter()
        .map(|f| {
            (
                f["event"].as_str().unwrap().into(),
                f["device"].as_str().unwrap().into(),
            )
        })
        .collect();
    for want in [
        ("injected", "theodolite T1"),
        ("fired", "theodolite T1"),
        ("injected", "node 3"),
        ("fired", "node 3"),
        ("cleared", "node 3"),
    ] {
        assert!(
            events.contains(&(want.0.to_string(), want.1.to_string())),
            "{want:?} not in {events:?}"
        );
    }
}

#[test]
fn sigterm_ends_it_with_standard_input_still_open() {
    let sim = Sim::start(&[]);
    assert!(sim.terminate().success());
}

#[test]
fn a_control_socket_path_that_holds_a_file_is_refused_and_the_file_kept() {
    let dir = tempfile::tempdir().unwrap();
    let precious = dir.path().join("report.json");
    std::fs::write(&precious, "{}").unwrap();
    let cfg = config();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_shaftcal"))
        .args(["sim", "serve", cfg.to_str().unwrap(), "--control-socket"])
        .arg(&precious)
        .stdin(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("not a socket"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&precious).unwrap(),
        "{}",
        "the file is kept"
    );
}

#[test]
fn a_control_socket_serves_with_standard_input_closed() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("control.sock");
    let cfg = config();
    let sim = SimServe::start(
        &[
            cfg.to_str().unwrap(),
            "--control-socket",
            sock.to_str().unwrap(),
        ],
        false,
    );
    let endpoints = sim.endpoints.clone();
    assert_eq!(endpoints["control"], sock.to_str().unwrap());
    rt().block_on(async {
        let s = tokio::net::UnixStream::connect(&sock).await.unwrap();
        let (rd, mut wr) = s.into_split();
        let mut rd = AsyncBufReader::new(rd);
        wr.write_all(b"{\"id\":1,\"cmd\":\"time\",\"rate\":0.25}\n\n{\"id\":2,\"cmd\":\"nope\"}\n")
            .await
            .unwrap();
        let mut l = String::new();
        rd.read_line(&mut l).await.unwrap();
        let r: Value = serde_json::from_str(&l).unwrap();
        assert_eq!(
            (r["id"].clone(), r["ok"].clone(), r["rate"].clone()),
            (json!(1), json!(true), json!(0.25))
        );
        l.clear();
        rd.read_line(&mut l).await.unwrap();
        let r: Value = serde_json::from_str(&l).unwrap();
        assert_eq!((r["id"].clone(), r["ok"].clone()), (json!(2), json!(false)));
    });
    assert!(sim.signal("INT").success());
    assert!(!sock.exists(), "the socket is removed at the end");
}
