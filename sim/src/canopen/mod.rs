//! Simulated gimbal drives: CANopen (CiA 301) nodes with the CiA 402 drive profile, written
//! from `docs/protocols/canopen.md` as the device half of the protocol (this crate never uses the master's
//! code).
//!
//! * [`node::DriveNode`]: one drive, sans-IO (`handle(now, frame)`, `poll(now)`), writing the
//!   shaft angle it reaches to the bench truth ([`crate::bench::ShaftState`]).
//! * [`spawn_drives`]: runs a set of nodes on tokio time as one bus, reachable through
//!   channels ([`DriveLink`]); [`crate::slcan`] puts that bus behind an emulated SLCAN adapter
//!   on any byte stream or on a pseudo-terminal ([`serve_slcan_pty`]).
//!
//! Time: the nodes take communication time (heartbeats, event timers, SDO) from the tokio clock;
//! motion time runs [`DriveConfig::time_scale`] times faster so sweeps can be simulated quickly.

pub mod abort;
pub mod drive;
pub mod node;
pub mod od;
pub mod sdo_server;

use std::path::PathBuf;
use std::time::Duration;

use tokio::sync::{mpsc, oneshot};

use crate::bench::{ShaftId, ShaftState};
pub use node::{DriveNode, DriveStatus, NmtState};

/// A classic CAN frame as the simulated bus carries it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CanFrame {
    /// Identifier (11 or 29 bits).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Remote frame.
    pub rtr: bool,
    /// Data length code.
    pub len: u8,
    /// Payload (first `len` bytes valid).
    pub data: [u8; 8],
}

impl CanFrame {
    /// A standard data frame. At most 8 bytes are taken.
    pub fn standard(id: u16, data: &[u8]) -> Self {
        let n = data.len().min(8);
        let mut d = [0; 8];
        d[..n].copy_from_slice(&data[..n]);
        Self {
            id: u32::from(id & 0x7FF),
            extended: false,
            rtr: false,
            len: n as u8,
            data: d,
        }
    }

    /// The payload.
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len.min(8))]
        }
    }
}

/// Configuration of one simulated drive. Positions in encoder counts, velocities in
/// counts/s, accelerations in counts/s².
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DriveConfig {
    /// CANopen node ID (1..=127).
    pub node_id: u8,
    /// The bench shaft this drive turns.
    pub shaft: ShaftId,
    /// 0x1008 manufacturer device name.
    pub device_name: String,
    /// 0x1018:01.
    pub vendor_id: u32,
    /// 0x1018:02.
    pub product_code: u32,
    /// 0x1018:03.
    pub revision: u32,
    /// 0x1018:04.
    pub serial: u32,
    /// Encoder counts per shaft revolution (gear included).
    pub counts_per_rev: u32,
    /// +1: counts increase with the true angle; −1: the opposite.
    pub direction: i8,
    /// Counts at true angle zero.
    pub zero_offset: i32,
    /// Position at power-on, counts.
    pub initial_counts: i32,
    /// 0x607D default (min, max); (0, 0) = no limits.
    pub soft_limits: (i32, i32),
    /// 0x1017 default, ms.
    pub heartbeat_ms: u16,
    /// Motor velocity limit, counts/s.
    pub max_velocity: f64,
    /// 0x6081 default.
    pub profile_velocity: f64,
    /// 0x6083/0x6084 default (0x6085 is four times this).
    pub profile_acceleration: f64,
    /// 0x6065 default, counts.
    pub following_window: u32,
    /// Servo lag behind the demand, ms of motion time.
    pub lag_ms: f64,
    /// Time from the new-set-point edge to its acknowledgement, ms of motion time.
    pub set_point_latency_ms: f64,
    /// Motion runs this many times faster than communication time.
    pub time_scale: f64,
}

/// Encoder counts per revolution of the default drives (2^20, docs/protocols/canopen.md §2.5).
pub const COUNTS_PER_REV: u32 = 1 << 20;

impl DriveConfig {
    fn base(node_id: u8, shaft: ShaftId, name: &str) -> Self {
        let deg = f64::from(COUNTS_PER_REV) / 360.0;
        Self {
            node_id,
            shaft,
            device_name: name.to_owned(),
            vendor_id: 0x0000_05A7,
            product_code: 0x0402_0001,
            revision: 0x0001_0000,
            serial: 0x5100_0000 + u32::from(node_id),
            counts_per_rev: COUNTS_PER_REV,
            direction: 1,
            zero_offset: 0,
            initial_counts: 0,
            soft_limits: (0, 0),
            heartbeat_ms: 100,
            max_velocity: 180.0 * deg,
            profile_velocity: 30.0 * deg,
            profile_acceleration: 60.0 * deg,
            following_window: (5.0 * deg) as u32,
            lag_ms: 1.0,
            set_point_latency_ms: 2.0,
            time_scale: 1.0,
        }
    }

    /// INS azimuth drive, node 1, continuous.
    pub fn ins_azimuth() -> Self {
        Self::base(1, ShaftId::InsAzimuth, "SimGimbal-INS-Azimuth")
    }

    /// Star-sensor azimuth drive, node 2, continuous.
    pub fn star_azimuth() -> Self {
        Self::base(2, ShaftId::StarAzimuth, "SimGimbal-Star-Azimuth")
    }

    /// Star-sensor pitch drive, node 3, software limits ±81° (docs/protocols/canopen.md §2.6).
    pub fn star_pitch() -> Self {
        let mut c = Self::base(3, ShaftId::StarPitch, "SimGimbal-Star-Pitch");
        c.soft_limits = (-235_930, 235_930);
        c
    }

    /// The three bench drives.
    pub fn bench() -> Vec<Self> {
        vec![
            Self::ins_azimuth(),
            Self::star_azimuth(),
            Self::star_pitch(),
        ]
    }

    fn lag(&self) -> Duration {
        Duration::from_secs_f64(self.lag_ms.max(0.0) / 1000.0)
    }

    fn set_point_latency(&self) -> Duration {
        Duration::from_secs_f64(self.set_point_latency_ms.max(0.0) / 1000.0)
    }
}

/// Fault injection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The drive faults now with this error code (EMCY, fault reaction, Fault).
    DriveFault(u16),
    /// The load stalls: the actual position stops following the demand, which ends in a
    /// following-error fault (0x8611) after 0x6066.
    Stall,
    /// The node goes silent (`true`) or talks again (`false`): no heartbeat, no responses.
    Silence(bool),
    /// Only the heartbeat producer stops (`true`) or resumes (`false`).
    HeartbeatStop(bool),
    /// The next SDO request is answered with this abort code.
    AbortNextSdo(u32),
    /// The next `n` SDO responses are lost.
    DropSdoResponses(u32),
}

/// How a set of drives runs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BusConfig {
    /// The drives on the bus.
    pub drives: Vec<DriveConfig>,
    /// Poll period (communication time), ms.
    pub tick_ms: f64,
}

impl BusConfig {
    /// The three bench drives, 1 ms tick, motion `time_scale` times real time.
    pub fn bench(time_scale: f64) -> Self {
        let mut drives = DriveConfig::bench();
        for d in &mut drives {
            d.time_scale = time_scale;
        }
        Self {
            drives,
            tick_ms: 1.0,
        }
    }
}

enum Command {
    Inject(u8, Fault),
    Status(u8, oneshot::Sender<Option<DriveStatus>>),
}

/// The bus side of a running set of drives.
#[derive(Debug)]
pub struct DriveLink {
    /// Frames put on the bus by the host (the drives see them).
    pub to_drives: mpsc::Sender<CanFrame>,
    /// Frames the drives put on the bus.
    pub from_drives: mpsc::Receiver<CanFrame>,
}

/// Control of a running set of drives (fault injection, status). Cheap to clone.
#[derive(Debug, Clone)]
pub struct DriveControl {
    cmd: mpsc::Sender<Command>,
}

impl std::fmt::Debug for Command {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Inject(n, x) => write!(f, "Inject({n}, {x:?})"),
            Self::Status(n, _) => write!(f, "Status({n})"),
        }
    }
}

impl DriveControl {
    /// Inject a fault into drive `node`. Returns false if the drives stopped.
    pub async fn inject(&self, node: u8, fault: Fault) -> bool {
        self.cmd.send(Command::Inject(node, fault)).await.is_ok()
    }

    /// A status snapshot of drive `node`.
    pub async fn status(&self, node: u8) -> Option<DriveStatus> {
        let (tx, rx) = oneshot::channel();
        self.cmd.send(Command::Status(node, tx)).await.ok()?;
        rx.await.ok().flatten()
    }
}

/// Start the drives of `config` on the current tokio runtime. They power on at once (boot-up
/// messages are the first frames on `from_drives`). The task ends when `to_drives` is
/// dropped or `from_drives` is closed.
pub fn spawn_drives(
    config: BusConfig,
    shafts: ShaftState,
) -> (DriveLink, DriveControl, tokio::task::JoinHandle<()>) {
    let (to_drives, mut rx) = mpsc::channel::<CanFrame>(256);
    let (tx, from_drives) = mpsc::channel::<CanFrame>(1024);
    let (cmd, mut cmd_rx) = mpsc::channel::<Command>(16);
    let tick = Duration::from_secs_f64(config.tick_ms.max(0.05) / 1000.0);
    let mut nodes: Vec<DriveNode> = config
        .drives
        .into_iter()
        .map(|c| DriveNode::new(c, shafts.clone()))
        .collect();
    let task = tokio::spawn(async move {
        let start = tokio::time::Instant::now();
        let mut out = Vec::new();
        for n in &mut nodes {
            n.power_on(Duration::ZERO, &mut out);
        }
        let mut interval = tokio::time::interval(tick);
        interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut commands_open = true;
        loop {
            for f in out.drain(..) {
                if tx.send(f).await.is_err() {
                    return;
                }
            }
            // Commands first: a fault injected before a frame was sent applies to that frame.
            tokio::select! {
                biased;
                c = cmd_rx.recv(), if commands_open => match c {
                    Some(Command::Inject(id, fault)) => {
                        for n in nodes.iter_mut().filter(|n| n.node_id() == id) {
                            n.inject(fault, &mut out);
                        }
                    }
                    Some(Command::Status(id, reply)) => {
                        let s = nodes.iter().find(|n| n.node_id() == id).map(DriveNode::status);
                        let _ = reply.send(s);
                    }
                    None => commands_open = false,
                },
                f = rx.recv() => {
                    let Some(f) = f else { return };
                    let now = start.elapsed();
                    for n in &mut nodes {
                        n.handle(now, &f, &mut out);
                    }
                }
                _ = interval.tick() => {
                    let now = start.elapsed();
                    for n in &mut nodes {
                        n.poll(now, &mut out);
                    }
                }
            }
        }
    });
    (
        DriveLink {
            to_drives,
            from_drives,
        },
        DriveControl { cmd },
        task,
    )
}

/// A running simulated CAN link on a pseudo-terminal.
#[derive(Debug)]
pub struct SlcanPtyHandle {
    /// Fault injection and status.
    pub control: DriveControl,
    /// The adapter task (ends when the drives stop or the pseudo-terminal fails).
    pub task: tokio::task::JoinHandle<std::io::Result<()>>,
}

/// Serve the drives of `config` behind an emulated SLCAN adapter on a new pseudo-terminal.
/// Returns the slave path (what `shaftcal` or python-can open, e.g. `/dev/pts/7`) and the
/// handle. The pseudo-terminal stays open until the task is aborted.
pub fn serve_slcan_pty(
    config: BusConfig,
    shafts: ShaftState,
) -> std::io::Result<(PathBuf, SlcanPtyHandle)> {
    let pty = crate::pty::Pty::open()?;
    let path = pty.path.clone();
    let (link, control, drives) = spawn_drives(config, shafts);
    let task = tokio::spawn(async move {
        let keepalive = pty.keepalive;
        let r =
            crate::slcan::serve(pty.master, link, crate::slcan::AdapterOptions::default()).await;
        drives.abort();
        drop(keepalive);
        r
    });
    Ok((path, SlcanPtyHandle { control, task }))
}

#[cfg(test)]
mod tests {
    use super::*;

    const N3: u8 = 3;

    fn sdo(req: &[u8; 8]) -> CanFrame {
        CanFrame::standard(0x600 + u16::from(N3), req)
    }

    async fn expect(link: &mut DriveLink, id: u32) -> CanFrame {
        loop {
            let f = link.from_drives.recv().await.unwrap();
            if f.id == id {
                return f;
            }
        }
    }

    async fn write(link: &mut DriveLink, index: u16, sub: u8, v: &[u8]) -> [u8; 8] {
        let mut b = [0u8; 8];
        b[0] = 0x23 | ((4 - v.len() as u8) << 2);
        b[1..3].copy_from_slice(&index.to_le_bytes());
        b[3] = sub;
        b[4..4 + v.len()].copy_from_slice(v);
        link.to_drives.send(sdo(&b)).await.unwrap();
        expect(link, 0x583).await.data
    }

    /// [`write`], also returning the other frames that arrived before the response (an EMCY
    /// can come before the SDO response that caused it).
    async fn write_seen(
        link: &mut DriveLink,
        index: u16,
        sub: u8,
        v: &[u8],
    ) -> ([u8; 8], Vec<CanFrame>) {
        let mut b = [0u8; 8];
        b[0] = 0x23 | ((4 - v.len() as u8) << 2);
        b[1..3].copy_from_slice(&index.to_le_bytes());
        b[3] = sub;
        b[4..4 + v.len()].copy_from_slice(v);
        link.to_drives.send(sdo(&b)).await.unwrap();
        let mut seen = Vec::new();
        loop {
            let f = link.from_drives.recv().await.unwrap();
            if f.id == 0x583 {
                return (f.data, seen);
            }
            seen.push(f);
        }
    }

    async fn read(link: &mut DriveLink, index: u16, sub: u8) -> [u8; 8] {
        let mut b = [0x40, 0, 0, sub, 0, 0, 0, 0];
        b[1..3].copy_from_slice(&index.to_le_bytes());
        link.to_drives.send(sdo(&b)).await.unwrap();
        expect(link, 0x583).await.data
    }

    #[tokio::test(start_paused = true)]
    async fn boot_heartbeat_and_pp_move_reach_the_truth() {
        let shafts = ShaftState::default();
        let mut cfg = BusConfig::bench(1.0);
        cfg.drives.retain(|d| d.node_id == N3);
        let (mut link, control, _task) = spawn_drives(cfg, shafts.clone());
        assert_eq!(expect(&mut link, 0x703).await.data(), &[0x00]);
        assert_eq!(expect(&mut link, 0x703).await.data(), &[0x7F]);
        // Enable: 6, 7, F; mode 1.
        assert_eq!(write(&mut link, 0x6060, 0, &[1]).await[0], 0x60);
        for cw in [0x06u8, 0x07, 0x0F] {
            assert_eq!(write(&mut link, 0x6040, 0, &[cw, 0]).await[0], 0x60);
        }
        assert_eq!(
            &read(&mut link, 0x6041, 0).await[..6],
            &[0x4B, 0x41, 0x60, 0, 0x37, 0x06]
        );
        // +80° = 233017 counts.
        write(&mut link, 0x607A, 0, &233_017i32.to_le_bytes()).await;
        write(&mut link, 0x6040, 0, &[0x2F, 0]).await;
        write(&mut link, 0x6040, 0, &[0x3F, 0]).await;
        // Bit 10 is still set right after the edge (set-point not yet processed).
        let sw = read(&mut link, 0x6041, 0).await;
        assert_eq!(sw[5] & 0x14, 0x04, "{sw:02X?}");
        tokio::time::sleep(Duration::from_millis(5)).await;
        let sw = read(&mut link, 0x6041, 0).await;
        assert_eq!(sw[5] & 0x14, 0x10, "acknowledged, not reached: {sw:02X?}");
        write(&mut link, 0x6040, 0, &[0x2F, 0]).await;
        // 80° at 30°/s, 60°/s²: 0.5 s ramps + 2.17 s cruise ≈ 3.2 s.
        tokio::time::sleep(Duration::from_secs(4)).await;
        let sw = read(&mut link, 0x6041, 0).await;
        assert_eq!(sw[5] & 0x34, 0x04, "reached, no limit, no following error");
        let pos = read(&mut link, 0x6064, 0).await;
        assert_eq!(i32::from_le_bytes(pos[4..8].try_into().unwrap()), 233_017);
        let truth = shafts.snapshot().theta.to_degrees();
        assert!((truth - 80.0).abs() < 0.001, "{truth}");
        let st = control.status(N3).await.unwrap();
        assert_eq!(st.position, 233_017);
    }

    #[tokio::test(start_paused = true)]
    async fn tpdo_and_faults() {
        let shafts = ShaftState::default();
        let mut cfg = BusConfig::bench(1.0);
        cfg.drives.retain(|d| d.node_id == N3);
        let (mut link, control, _task) = spawn_drives(cfg, shafts);
        expect(&mut link, 0x703).await;
        // Map SW + position into TPDO1 (disable, count 0, entries, count, timer, enable).
        assert_eq!(
            write(&mut link, 0x1800, 1, &0x8000_0183u32.to_le_bytes()).await[0],
            0x60
        );
        // Mapping while valid is refused; an unmappable object too.
        assert_eq!(write(&mut link, 0x1A00, 0, &[0]).await[0], 0x60);
        let r = write(&mut link, 0x1A00, 1, &0x6040_0010u32.to_le_bytes()).await;
        assert_eq!(&r[4..], &0x0604_0041u32.to_le_bytes());
        write(&mut link, 0x1A00, 1, &0x6041_0010u32.to_le_bytes()).await;
        write(&mut link, 0x1A00, 2, &0x6064_0020u32.to_le_bytes()).await;
        write(&mut link, 0x1A00, 0, &[2]).await;
        write(&mut link, 0x1800, 5, &20u16.to_le_bytes()).await;
        write(&mut link, 0x1800, 1, &0x0000_0183u32.to_le_bytes()).await;
        let r = write(&mut link, 0x1A00, 0, &[0]).await;
        assert_eq!(&r[4..], &0x0601_0000u32.to_le_bytes());
        link.to_drives
            .send(CanFrame::standard(0, &[1, N3]))
            .await
            .unwrap();
        let p = expect(&mut link, 0x183).await;
        assert_eq!(
            p.data(),
            &[0x40, 0x06, 0, 0, 0, 0],
            "switch on disabled, at 0"
        );
        // Injected abort, then a drive fault with EMCY.
        control.inject(N3, Fault::AbortNextSdo(0x0606_0000)).await;
        let r = read(&mut link, 0x6041, 0).await;
        assert_eq!(r, [0x80, 0x41, 0x60, 0, 0, 0, 0x06, 0x06]);
        for cw in [0x06u8, 0x07, 0x0F] {
            write(&mut link, 0x6040, 0, &[cw, 0]).await;
        }
        control.inject(N3, Fault::DriveFault(0x5080)).await;
        let e = expect(&mut link, 0x083).await;
        assert_eq!(e.data(), &[0x80, 0x50, 0x01, 0, 0, 0, 0, 0]);
        tokio::time::sleep(Duration::from_millis(50)).await;
        let r = read(&mut link, 0x6041, 0).await;
        assert_eq!(r[4] & 0x4F, 0x08, "fault");
        let (_, seen) = write_seen(&mut link, 0x6040, 0, &[0x80, 0]).await;
        let e = match seen.into_iter().find(|f| f.id == 0x083) {
            Some(f) => f,
            None => expect(&mut link, 0x083).await,
        };
        assert_eq!(e.data(), &[0; 8]);
        // Silence: no heartbeat for a second.
        control.inject(N3, Fault::Silence(true)).await;
        let quiet = tokio::time::timeout(Duration::from_secs(1), expect(&mut link, 0x703)).await;
        assert!(quiet.is_err());
    }
}
