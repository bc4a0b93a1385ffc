//! Simulated gimbal drives: CANopen (CiA 301) nodes with the CiA 402 drive profile, written
//! from `docs/protocols/canopen.md` as the device half of the protocol (this crate never uses the master's
//! code).
//!
//! * [`node::DriveNode`]: one drive, sans-IO (`handle(now, frame)`, `poll(now)`), writing the
//!   shaft angle it reaches to the bench truth ([`crate::bench::ShaftState`]).
//! * [`spawn_drives`]: runs a set of nodes on tokio time as one bus, reachable through
//!   channels ([`DriveLink`]); [`crate::slcan`] puts that bus behind an emulated SLCAN adapter
//!   on any byte stream or on a pseudo-terminal ([`crate::slcan::serve_pty`]).
//!
//! Time: the nodes take communication time (heartbeats, event timers, SDO) from the tokio clock;
//! motion time runs [`DriveConfig::time_scale`] times faster so sweeps can be simulated quickly.

pub mod abort;
pub mod drive;
pub mod node;
pub mod od;
pub mod sdo_server;

use std::time::Duration;

use tokio::sync::{mpsc, oneshot};

use crate::bench::{ShaftId, ShaftState};
use crate::clock::SimClock;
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
    InjectAfter(u8, u64, Fault),
    Clear(Option<u8>),
    Pending(oneshot::Sender<Vec<PendingFault>>),
    ReportTo(FaultSink),
    Status(u8, oneshot::Sender<Option<DriveStatus>>),
}

/// A fault scheduled to be injected into a drive after more frames addressed to it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PendingFault {
    /// The drive's node id.
    pub node: u8,
    /// Frames from the host addressed to the node still to pass.
    pub frames_left: u64,
    /// The fault.
    pub fault: Fault,
}

/// A fault applied to a drive, as reported to a [`FaultSink`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppliedFault {
    /// The drive's node id.
    pub node: u8,
    /// Communication time since the drives started.
    pub at: Duration,
    /// The fault.
    pub fault: Fault,
}

/// Where the drives report each fault as it is applied.
pub type FaultSink = mpsc::UnboundedSender<AppliedFault>;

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
            Self::InjectAfter(n, k, x) => write!(f, "InjectAfter({n}, {k}, {x:?})"),
            Self::Clear(n) => write!(f, "Clear({n:?})"),
            Self::Pending(_) => write!(f, "Pending"),
            Self::ReportTo(_) => write!(f, "ReportTo"),
            Self::Status(n, _) => write!(f, "Status({n})"),
        }
    }
}

impl DriveControl {
    /// Inject a fault into drive `node`. Returns false if the drives stopped.
    pub async fn inject(&self, node: u8, fault: Fault) -> bool {
        self.cmd.send(Command::Inject(node, fault)).await.is_ok()
    }

    /// Inject `fault` into drive `node` once `frames` more frames from the host addressed to it
    /// (its NMT, SYNC, SDO and RPDO frames) have been handled; 0 injects now. Returns false if
    /// the drives stopped.
    pub async fn inject_after(&self, node: u8, frames: u64, fault: Fault) -> bool {
        self.cmd
            .send(Command::InjectAfter(node, frames, fault))
            .await
            .is_ok()
    }

    /// Drop the scheduled faults of drive `node` (`None`: of every drive) and clear what
    /// persists of the injected ones ([`DriveNode::clear_faults`]).
    pub async fn clear(&self, node: Option<u8>) -> bool {
        self.cmd.send(Command::Clear(node)).await.is_ok()
    }

    /// The faults scheduled and not yet injected.
    pub async fn pending(&self) -> Vec<PendingFault> {
        let (tx, rx) = oneshot::channel();
        if self.cmd.send(Command::Pending(tx)).await.is_err() {
            return Vec::new();
        }
        rx.await.unwrap_or_default()
    }

    /// Report every fault applied from now on to `sink`.
    pub async fn report_faults(&self, sink: FaultSink) -> bool {
        self.cmd.send(Command::ReportTo(sink)).await.is_ok()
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
    spawn_drives_with_clock(config, shafts, SimClock::new())
}

/// [`spawn_drives`] on the simulated clock `clock`: its rate scales the drives' motion (0
/// freezes it), while heartbeats, SDO and PDO timing stay on the tokio clock.
pub fn spawn_drives_with_clock(
    config: BusConfig,
    shafts: ShaftState,
    clock: SimClock,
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
        let mut pending: Vec<PendingFault> = Vec::new();
        let mut sink: Option<FaultSink> = None;
        let mut rate = 1.0;
        let apply = |nodes: &mut Vec<DriveNode>,
                     out: &mut Vec<CanFrame>,
                     sink: &Option<FaultSink>,
                     id: u8,
                     fault: Fault| {
            for n in nodes.iter_mut().filter(|n| n.node_id() == id) {
                n.inject(fault, out);
                if let Some(s) = sink {
                    let _ = s.send(AppliedFault {
                        node: id,
                        at: start.elapsed(),
                        fault,
                    });
                }
            }
        };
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
                    Some(Command::Inject(id, fault)) => apply(&mut nodes, &mut out, &sink, id, fault),
                    Some(Command::InjectAfter(id, 0, fault)) => {
                        apply(&mut nodes, &mut out, &sink, id, fault);
                    }
                    Some(Command::InjectAfter(node, frames_left, fault)) => {
                        pending.push(PendingFault { node, frames_left, fault });
                    }
                    Some(Command::Clear(which)) => {
                        pending.retain(|p| which.is_some_and(|w| w != p.node));
                        for n in nodes.iter_mut().filter(|n| which.is_none_or(|w| w == n.node_id())) {
                            n.clear_faults();
                        }
                    }
                    Some(Command::Pending(reply)) => {
                        let _ = reply.send(pending.clone());
                    }
                    Some(Command::ReportTo(s)) => sink = Some(s),
                    Some(Command::Status(id, reply)) => {
                        let s = nodes.iter().find(|n| n.node_id() == id).map(DriveNode::status);
                        let _ = reply.send(s);
                    }
                    None => commands_open = false,
                },
                f = rx.recv() => {
                    let Some(f) = f else { return };
                    let now = start.elapsed();
                    // A change of rate applies before the frame (a burst of frames can keep
                    // the poll tick waiting).
                    follow_rate(&clock, &mut rate, &mut nodes, now);
                    for n in &mut nodes {
                        n.handle(now, &f, &mut out);
                    }
                    // Count the frame for the faults waiting on it; inject those now due.
                    let mut due = Vec::new();
                    pending.retain_mut(|p| {
                        if nodes.iter().any(|n| n.node_id() == p.node && n.addressed_by(&f)) {
                            p.frames_left -= 1;
                        }
                        if p.frames_left == 0 {
                            due.push((p.node, p.fault));
                            false
                        } else {
                            true
                        }
                    });
                    for (id, fault) in due {
                        apply(&mut nodes, &mut out, &sink, id, fault);
                    }
                }
                _ = interval.tick() => {
                    let now = start.elapsed();
                    follow_rate(&clock, &mut rate, &mut nodes, now);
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

/// Give the nodes the clock's rate if it changed since `rate`.
fn follow_rate(clock: &SimClock, rate: &mut f64, nodes: &mut [DriveNode], now: Duration) {
    let r = clock.rate();
    if r != *rate {
        *rate = r;
        for n in nodes {
            n.set_rate(r, now);
        }
    }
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
    async fn a_fault_waits_for_its_frames_and_clear_undoes_what_persists() {
        let mut cfg = BusConfig::bench(1.0);
        cfg.drives.retain(|d| d.node_id == N3);
        let (mut link, control, _task) = spawn_drives(cfg, ShaftState::default());
        let (sink, mut applied) = mpsc::unbounded_channel();
        control.report_faults(sink).await;
        expect(&mut link, 0x703).await;
        // Abort the third SDO request: two pass untouched.
        control
            .inject_after(N3, 2, Fault::AbortNextSdo(0x0800_0000))
            .await;
        assert_eq!(control.pending().await.len(), 1);
        assert_eq!(read(&mut link, 0x1000, 0).await[0], 0x43);
        assert!(applied.try_recv().is_err(), "one frame of two has passed");
        // A frame for another node does not count.
        link.to_drives
            .send(CanFrame::standard(0x601, &[0x40, 0, 0x10, 0, 0, 0, 0, 0]))
            .await
            .unwrap();
        assert_eq!(read(&mut link, 0x1000, 0).await[0], 0x43);
        let r = read(&mut link, 0x1000, 0).await;
        assert_eq!(r, [0x80, 0x00, 0x10, 0, 0, 0, 0, 0x08]);
        assert_eq!(
            applied.recv().await.unwrap().fault,
            Fault::AbortNextSdo(0x0800_0000)
        );
        assert!(control.pending().await.is_empty());
        // Silence, then clear: the heartbeat comes back.
        control.inject(N3, Fault::Silence(true)).await;
        control.inject_after(N3, 5, Fault::Stall).await;
        let quiet =
            tokio::time::timeout(Duration::from_millis(500), expect(&mut link, 0x703)).await;
        assert!(quiet.is_err(), "silent");
        control.clear(Some(N3)).await;
        assert!(
            control.pending().await.is_empty(),
            "scheduled faults dropped"
        );
        expect(&mut link, 0x703).await;
    }

    #[tokio::test(start_paused = true)]
    async fn a_paused_clock_freezes_motion_but_not_the_heartbeat() {
        let shafts = ShaftState::default();
        let mut cfg = BusConfig::bench(1.0);
        cfg.drives.retain(|d| d.node_id == N3);
        let clock = SimClock::new();
        let (mut link, _control, _task) =
            spawn_drives_with_clock(cfg, shafts.clone(), clock.clone());
        expect(&mut link, 0x703).await;
        // Paused before the move: nothing moves.
        clock.set_rate(0.0).unwrap();
        tokio::time::sleep(Duration::from_millis(5)).await;
        write(&mut link, 0x6060, 0, &[1]).await;
        for cw in [0x06u8, 0x07, 0x0F] {
            write(&mut link, 0x6040, 0, &[cw, 0]).await;
        }
        write(&mut link, 0x607A, 0, &233_017i32.to_le_bytes()).await;
        write(&mut link, 0x6040, 0, &[0x2F, 0]).await;
        write(&mut link, 0x6040, 0, &[0x3F, 0]).await;
        tokio::time::sleep(Duration::from_millis(1000)).await;
        assert_eq!(shafts.snapshot().theta, 0.0, "paused before the move");
        clock.set_rate(1.0).unwrap();
        tokio::time::sleep(Duration::from_millis(1000)).await;
        clock.set_rate(0.0).unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
        let held = shafts.snapshot().theta;
        assert!(held > 0.0);
        tokio::time::sleep(Duration::from_secs(10)).await;
        assert_eq!(shafts.snapshot().theta, held, "frozen while paused");
        expect(&mut link, 0x703).await;
        let sw = read(&mut link, 0x6041, 0).await;
        assert_eq!(sw[5] & 0x04, 0, "target not reached");
        clock.set_rate(1.0).unwrap();
        tokio::time::sleep(Duration::from_secs(4)).await;
        let truth = shafts.snapshot().theta.to_degrees();
        assert!((truth - 80.0).abs() < 0.001, "{truth}");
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
