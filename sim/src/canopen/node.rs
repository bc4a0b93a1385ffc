//! One simulated drive as a CANopen node (sans-IO): NMT slave, heartbeat producer, SDO
//! server, TPDOs, EMCY producer, and the CiA 402 drive attached to the bench truth.

use std::f64::consts::TAU;
use std::time::Duration;

use super::abort::Abort;
use super::drive::{Drive, DriveEvent, Motion, Params, PowerState};
use super::od::{Access, Kind, ObjectDictionary};
use super::sdo_server::{SdoServer, SdoTarget};
use super::{CanFrame, DriveConfig, Fault};
use crate::bench::ShaftState;

/// NMT states of the node (heartbeat byte values of CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NmtState {
    /// 0x00, before the boot-up message.
    Initialising,
    /// 0x04.
    Stopped,
    /// 0x05.
    Operational,
    /// 0x7F.
    PreOperational,
}

impl NmtState {
    fn code(self) -> u8 {
        match self {
            Self::Initialising => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
        }
    }
}

/// A snapshot of one drive for tests and the CLI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStatus {
    /// Node ID.
    pub node_id: u8,
    /// NMT state.
    pub nmt: NmtState,
    /// CiA 402 state.
    pub power: PowerState,
    /// 0x6041.
    pub statusword: u16,
    /// 0x6064, counts.
    pub position: i32,
    /// The true shaft angle written to the bench, radians.
    pub angle: f64,
}

/// Objects that may be mapped into a TPDO, with their length in bits.
const MAPPABLE: &[(u16, u8, u8)] = &[
    (0x1001, 0, 8),
    (0x603F, 0, 16),
    (0x6041, 0, 16),
    (0x6061, 0, 8),
    (0x6062, 0, 32),
    (0x6064, 0, 32),
    (0x606C, 0, 32),
];

/// Number of TPDOs the node implements.
const TPDOS: usize = 2;

#[derive(Debug, Clone, Default)]
struct TpdoState {
    last_sent: Option<Duration>,
    last_payload: Option<Vec<u8>>,
    sync_count: u32,
}

#[derive(Debug, Clone, Default)]
struct Injected {
    silent: bool,
    heartbeat_off: bool,
    abort_next: Option<u32>,
    drop_responses: u32,
}

/// The simulated drive node.
#[derive(Debug)]
pub struct DriveNode {
    cfg: DriveConfig,
    shafts: ShaftState,
    nmt: NmtState,
    od: ObjectDictionary,
    sdo: SdoServer,
    drive: Drive,
    next_heartbeat: Option<Duration>,
    tpdo: [TpdoState; TPDOS],
    faults: Injected,
    last_now: Option<Duration>,
    motion_now: Duration,
    rate: f64,
}

fn default_od(cfg: &DriveConfig) -> ObjectDictionary {
    use Access::*;
    use Kind::*;
    let n = i64::from(cfg.node_id);
    let mut od = ObjectDictionary::default();
    od.insert(0x1000, 0, Const, U32, 0x0002_0192);
    od.insert(0x1001, 0, Ro, U8, 0);
    od.insert_str(0x1008, 0, Const, 64, &cfg.device_name);
    od.insert_str(0x1009, 0, Const, 16, "1.0");
    od.insert_str(
        0x100A,
        0,
        Const,
        32,
        concat!("shaftcal-sim ", env!("CARGO_PKG_VERSION")),
    );
    od.insert(0x1017, 0, Rw, U16, i64::from(cfg.heartbeat_ms));
    od.insert(0x1018, 0, Const, U8, 4);
    od.insert(0x1018, 1, Ro, U32, i64::from(cfg.vendor_id));
    od.insert(0x1018, 2, Ro, U32, i64::from(cfg.product_code));
    od.insert(0x1018, 3, Ro, U32, i64::from(cfg.revision));
    od.insert(0x1018, 4, Ro, U32, i64::from(cfg.serial));
    for i in 0..TPDOS as u16 {
        let base = [0x180i64, 0x280][usize::from(i)];
        od.insert(0x1800 + i, 0, Const, U8, 5);
        // TPDO1 valid by default with the statusword; TPDO2 not valid.
        let invalid = if i == 0 { 0 } else { 1i64 << 31 };
        od.insert(0x1800 + i, 1, Rw, U32, (base + n) | invalid);
        od.insert(0x1800 + i, 2, Rw, U8, 255);
        od.insert(0x1800 + i, 3, Rw, U16, 0);
        od.insert(0x1800 + i, 5, Rw, U16, 0);
        od.insert(0x1A00 + i, 0, Rw, U8, if i == 0 { 1 } else { 0 });
        for s in 1..=8 {
            od.insert(0x1A00 + i, s, Rw, U32, 0);
        }
    }
    od.set(0x1A00, 1, 0x6041_0010);
    od.insert_str(0x2001, 0, Rw, 32, "");
    od.insert(0x603F, 0, Ro, U16, 0);
    od.insert(0x6040, 0, Rw, U16, 0);
    od.insert(0x6041, 0, Ro, U16, 0);
    od.insert(0x605A, 0, Rw, I16, 2);
    od.insert(0x6060, 0, Rw, I8, 0);
    od.insert(0x6061, 0, Ro, I8, 0);
    od.insert(0x6062, 0, Ro, I32, 0);
    od.insert(0x6064, 0, Ro, I32, 0);
    od.insert(0x6065, 0, Rw, U32, i64::from(cfg.following_window));
    od.insert(0x6066, 0, Rw, U16, 50);
    od.insert(0x6067, 0, Rw, U32, 4);
    od.insert(0x6068, 0, Rw, U16, 10);
    od.insert(0x606C, 0, Ro, I32, 0);
    od.insert(0x607A, 0, Rw, I32, 0);
    od.insert(0x607D, 0, Const, U8, 2);
    od.insert(0x607D, 1, Rw, I32, i64::from(cfg.soft_limits.0));
    od.insert(0x607D, 2, Rw, I32, i64::from(cfg.soft_limits.1));
    od.insert(0x6081, 0, Rw, U32, cfg.profile_velocity as i64);
    od.insert(0x6083, 0, Rw, U32, cfg.profile_acceleration as i64);
    od.insert(0x6084, 0, Rw, U32, cfg.profile_acceleration as i64);
    od.insert(0x6085, 0, Rw, U32, (cfg.profile_acceleration * 4.0) as i64);
    od.insert(0x6502, 0, Ro, U32, 1);
    od
}

struct Target<'a> {
    od: &'a mut ObjectDictionary,
    drive: &'a mut Drive,
    motion_now: Duration,
    lag: Duration,
    max_velocity: f64,
    events: &'a mut Vec<DriveEvent>,
}

fn params(od: &ObjectDictionary, lag: Duration, max_velocity: f64) -> Params {
    let u = |i, s| od.get(i, s) as f64;
    Params {
        motion: Motion {
            velocity: u(0x6081, 0),
            acceleration: u(0x6083, 0),
            deceleration: u(0x6084, 0),
            quick_stop_deceleration: u(0x6085, 0),
        },
        max_velocity,
        soft_limits: (od.get(0x607D, 1) as i32, od.get(0x607D, 2) as i32),
        position_window: od.get(0x6067, 0) as u32,
        position_window_time: Duration::from_millis(od.get(0x6068, 0) as u64),
        following_window: od.get(0x6065, 0) as u32,
        following_timeout: Duration::from_millis(od.get(0x6066, 0) as u64),
        quick_stop_option: od.get(0x605A, 0) as i16,
        mode: od.get(0x6060, 0) as i8,
        lag,
    }
}

fn le_i64(kind: Kind, v: &[u8]) -> i64 {
    let mut b = [0u8; 8];
    b[..v.len().min(8)].copy_from_slice(&v[..v.len().min(8)]);
    let u = u64::from_le_bytes(b);
    match kind {
        Kind::I8 => i64::from(u as u8 as i8),
        Kind::I16 => i64::from(u as u16 as i16),
        Kind::I32 => i64::from(u as u32 as i32),
        _ => u as i64,
    }
}

impl Target<'_> {
    fn pdo_valid(&self, n: u16) -> bool {
        self.od.get(0x1800 + n, 1) & (1 << 31) == 0
    }

    fn check(&self, index: u16, sub: u8, value: i64) -> Result<(), Abort> {
        match (index, sub) {
            (0x6060, 0) if value != 1 => Err(Abort::InvalidValue),
            (0x605A, 0) if ![0, 1, 2, 5, 6].contains(&value) => Err(Abort::InvalidValue),
            (0x607D, 1) => {
                let max = self.od.get(0x607D, 2);
                if value > max && !(value == 0 && max == 0) {
                    Err(Abort::MaxLessThanMin)
                } else {
                    Ok(())
                }
            }
            (0x607D, 2) => {
                let min = self.od.get(0x607D, 1);
                if value < min {
                    Err(Abort::MaxLessThanMin)
                } else {
                    Ok(())
                }
            }
            (0x1800..=0x1801, 1) => {
                let n = index - 0x1800;
                let old = self.od.get(index, 1);
                let new_valid = value & (1 << 31) == 0;
                // A valid PDO's COB-ID cannot change; extended ids and id 0 are not allowed.
                let changes_valid_id =
                    self.pdo_valid(n) && new_valid && (old & 0x7FF) != (value & 0x7FF);
                let bad_id = value & (1 << 29) != 0 || (new_valid && value & 0x7FF == 0);
                if changes_valid_id || bad_id {
                    Err(Abort::InvalidValue)
                } else {
                    Ok(())
                }
            }
            (0x1800..=0x1801, 2) if !(value <= 240 || value >= 254) => Err(Abort::InvalidValue),
            (0x1A00..=0x1A01, s) => {
                let n = index - 0x1A00;
                if self.pdo_valid(n) {
                    return Err(Abort::UnsupportedAccess);
                }
                if s == 0 {
                    if value > 8 {
                        return Err(Abort::ValueTooHigh);
                    }
                    let mut bits = 0;
                    for e in 1..=value as u8 {
                        bits += self.od.get(index, e) & 0xFF;
                    }
                    if bits > 64 {
                        return Err(Abort::PdoLength);
                    }
                    Ok(())
                } else {
                    if self.od.get(index, 0) != 0 {
                        return Err(Abort::UnsupportedAccess);
                    }
                    let (i, si, b) = ((value >> 16) as u16, (value >> 8) as u8, value as u8);
                    if value != 0 && !MAPPABLE.contains(&(i, si, b)) {
                        return Err(Abort::CannotMap);
                    }
                    Ok(())
                }
            }
            _ => Ok(()),
        }
    }
}

impl SdoTarget for Target<'_> {
    fn sdo_read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, Abort> {
        self.od.read(index, sub)
    }

    fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), Abort> {
        let kind = self.od.entry(index, sub)?.kind;
        // e=1, s=0 carries 4 bytes even for smaller objects: take the type's size.
        let data = match kind.size() {
            Some(n) if data.len() == 4 && n < 4 && data[n..].iter().all(|&b| b == 0) => &data[..n],
            _ => data,
        };
        let v = self.od.check_write(index, sub, data)?;
        if kind.size().is_some() {
            self.check(index, sub, le_i64(kind, &v))?;
        }
        self.od.set_raw(index, sub, v);
        if (index, sub) == (0x6040, 0) {
            let p = params(self.od, self.lag, self.max_velocity);
            let cw = self.od.get(0x6040, 0) as u16;
            let ev = self.drive.write_controlword(cw, self.motion_now, &p);
            self.drive.latch_target(self.od.get(0x607A, 0) as i32);
            self.events.extend(ev);
        }
        Ok(())
    }
}

impl DriveNode {
    /// A node for `cfg`, writing its shaft angle to `shafts`. Call [`DriveNode::power_on`].
    pub fn new(cfg: DriveConfig, shafts: ShaftState) -> Self {
        let od = default_od(&cfg);
        let drive = Drive::new(cfg.initial_counts, cfg.set_point_latency());
        let n = Self {
            cfg,
            shafts,
            nmt: NmtState::Initialising,
            od,
            sdo: SdoServer::default(),
            drive,
            next_heartbeat: None,
            tpdo: Default::default(),
            faults: Injected::default(),
            last_now: None,
            motion_now: Duration::ZERO,
            rate: 1.0,
        };
        n.write_truth();
        n
    }

    /// The configuration.
    pub fn config(&self) -> &DriveConfig {
        &self.cfg
    }

    /// Node ID.
    pub fn node_id(&self) -> u8 {
        self.cfg.node_id
    }

    /// A status snapshot.
    pub fn status(&self) -> DriveStatus {
        DriveStatus {
            node_id: self.cfg.node_id,
            nmt: self.nmt,
            power: self.drive.state(),
            statusword: self.drive.statusword(self.od.get(0x6060, 0) as i8),
            position: self.drive.position_actual(),
            angle: self.angle(),
        }
    }

    fn angle(&self) -> f64 {
        f64::from(self.cfg.direction.signum())
            * (self.drive.position_exact() - f64::from(self.cfg.zero_offset))
            / f64::from(self.cfg.counts_per_rev)
            * TAU
    }

    fn write_truth(&self) {
        self.shafts.set(self.cfg.shaft, self.angle());
    }

    fn emit(&self, out: &mut Vec<CanFrame>, frame: CanFrame) {
        if !self.faults.silent {
            out.push(frame);
        }
    }

    fn boot(&mut self, now: Duration, out: &mut Vec<CanFrame>) {
        self.nmt = NmtState::PreOperational;
        self.sdo.reset();
        self.tpdo = Default::default();
        let id = 0x700 + u16::from(self.cfg.node_id);
        self.emit(out, CanFrame::standard(id, &[0x00]));
        let period = self.od.get(0x1017, 0) as u64;
        self.next_heartbeat = (period > 0).then(|| now + Duration::from_millis(period));
    }

    /// Power on: boot-up message and pre-operational.
    pub fn power_on(&mut self, now: Duration, out: &mut Vec<CanFrame>) {
        self.advance_clock(now);
        self.boot(now, out);
    }

    /// Apply a fault injection.
    pub fn inject(&mut self, fault: Fault, out: &mut Vec<CanFrame>) {
        match fault {
            Fault::DriveFault(code) => {
                if let Some(ev) = self.drive.fault(code) {
                    self.on_drive_event(ev, out);
                }
            }
            Fault::Stall => self.drive.set_stalled(true),
            Fault::Silence(on) => self.faults.silent = on,
            Fault::HeartbeatStop(on) => self.faults.heartbeat_off = on,
            Fault::AbortNextSdo(code) => self.faults.abort_next = Some(code),
            Fault::DropSdoResponses(n) => self.faults.drop_responses = n,
        }
    }

    /// Clear every injected fault that persists: the node talks and beats again, a pending SDO
    /// abort or response loss is dropped, a stalled load is released. A latched drive fault stays
    /// until the master resets it, as on a real drive.
    pub fn clear_faults(&mut self) {
        self.faults = Injected::default();
        self.drive.set_stalled(false);
    }

    /// Run motion at `rate` times its configured speed from the next clock step on (the
    /// simulation's clock rate; 0 freezes motion where it is). Communication keeps its timing.
    pub fn set_rate(&mut self, rate: f64, now: Duration) {
        self.advance_clock(now);
        self.rate = rate.max(0.0);
    }

    /// Whether a frame from the host is addressed to this node: its NMT commands (and NMT
    /// broadcasts), SYNC, its SDO requests and its receive PDOs.
    pub fn addressed_by(&self, frame: &CanFrame) -> bool {
        let id = u32::from(self.cfg.node_id);
        if frame.extended {
            return false;
        }
        match frame.id {
            0 => matches!(frame.data().get(1), Some(&n) if n == 0 || u32::from(n) == id),
            0x080 => true,
            x => x == 0x600 + id || [0x200, 0x300, 0x400, 0x500].iter().any(|b| x == b + id),
        }
    }

    fn on_drive_event(&mut self, ev: DriveEvent, out: &mut Vec<CanFrame>) {
        let (code, reg) = match ev {
            DriveEvent::Fault(code) => (code, 0x01u8 | if code >> 12 == 8 { 0x80 } else { 0 }),
            DriveEvent::FaultCleared => (0, 0),
        };
        self.od.set(0x1001, 0, i64::from(reg));
        if matches!(self.nmt, NmtState::PreOperational | NmtState::Operational) {
            let c = code.to_le_bytes();
            let id = 0x080 + u16::from(self.cfg.node_id);
            self.emit(
                out,
                CanFrame::standard(id, &[c[0], c[1], reg, 0, 0, 0, 0, 0]),
            );
        }
    }

    fn advance_clock(&mut self, now: Duration) {
        if let Some(last) = self.last_now.replace(now) {
            let dt =
                now.saturating_sub(last).as_secs_f64() * self.cfg.time_scale.max(0.0) * self.rate;
            self.motion_now += Duration::from_secs_f64(dt);
        }
    }

    fn sync_od(&mut self) {
        let mode = self.od.get(0x6060, 0) as i8;
        let d = &self.drive;
        let vals = [
            (0x6041, i64::from(d.statusword(mode))),
            (0x6064, i64::from(d.position_actual())),
            (0x6062, i64::from(d.position_demand())),
            (0x606C, i64::from(d.velocity_actual())),
            (0x603F, i64::from(d.error_code())),
            (0x6061, i64::from(mode)),
        ];
        for (i, v) in vals {
            self.od.set(i, 0, v);
        }
    }

    /// Handle a received frame at `now` (communication time).
    pub fn handle(&mut self, now: Duration, frame: &CanFrame, out: &mut Vec<CanFrame>) {
        if frame.extended || frame.rtr {
            return;
        }
        self.advance_clock(now);
        let me = self.cfg.node_id;
        match frame.id {
            0x000 => {
                let [cmd, target] = frame.data() else { return };
                if *target != 0 && *target != me {
                    return;
                }
                match cmd {
                    0x01 if self.nmt != NmtState::Initialising => self.nmt = NmtState::Operational,
                    0x02 => self.nmt = NmtState::Stopped,
                    0x80 => self.nmt = NmtState::PreOperational,
                    0x81 => {
                        // Reset application: defaults again; the absolute encoder keeps its
                        // position.
                        let pos = self.drive.position_actual();
                        self.od = default_od(&self.cfg);
                        self.drive = Drive::new(pos, self.cfg.set_point_latency());
                        self.boot(now, out);
                    }
                    0x82 => {
                        let fresh = default_od(&self.cfg);
                        for idx in [0x1017u16, 0x1800, 0x1801, 0x1A00, 0x1A01] {
                            for s in 0..=8 {
                                if let Ok(e) = fresh.entry(idx, s) {
                                    self.od.set_raw(idx, s, e.value.clone());
                                }
                            }
                        }
                        self.boot(now, out);
                    }
                    _ => {}
                }
            }
            0x080 if frame.len == 0 => self.on_sync(out),
            id if id == 0x600 + u32::from(me) => {
                if !matches!(self.nmt, NmtState::PreOperational | NmtState::Operational) {
                    return;
                }
                let resp = if let Some(code) = self.faults.abort_next.take() {
                    let d = frame.data();
                    let mut b = [0x80, 0, 0, 0, 0, 0, 0, 0];
                    if d.len() >= 4 {
                        b[1..4].copy_from_slice(&d[1..4]);
                    }
                    b[4..8].copy_from_slice(&code.to_le_bytes());
                    self.sdo.reset();
                    Some(b)
                } else {
                    self.sync_od();
                    let mut events = Vec::new();
                    let mut t = Target {
                        od: &mut self.od,
                        drive: &mut self.drive,
                        motion_now: self.motion_now,
                        lag: self.cfg.lag(),
                        max_velocity: self.cfg.max_velocity,
                        events: &mut events,
                    };
                    let r = self.sdo.handle(frame.data(), &mut t);
                    for ev in events {
                        self.on_drive_event(ev, out);
                    }
                    r
                };
                if let Some(r) = resp {
                    if self.faults.drop_responses > 0 {
                        self.faults.drop_responses -= 1;
                    } else {
                        let id = 0x580 + u16::from(me);
                        self.emit(out, CanFrame::standard(id, &r));
                    }
                }
            }
            _ => {}
        }
    }

    fn tpdo_payload(&self, n: usize) -> Vec<u8> {
        let idx = 0x1A00 + n as u16;
        let count = self.od.get(idx, 0).clamp(0, 8) as u8;
        let mut out = Vec::with_capacity(8);
        for s in 1..=count {
            let m = self.od.get(idx, s);
            let (i, si, bits) = ((m >> 16) as u16, (m >> 8) as u8, (m & 0xFF) as usize);
            let v = self.od.get(i, si).to_le_bytes();
            out.extend_from_slice(&v[..bits / 8]);
        }
        out.truncate(8);
        out
    }

    fn on_sync(&mut self, out: &mut Vec<CanFrame>) {
        if self.nmt != NmtState::Operational {
            return;
        }
        self.sync_od();
        for n in 0..TPDOS {
            let cob = self.od.get(0x1800 + n as u16, 1);
            let ty = self.od.get(0x1800 + n as u16, 2) as u32;
            if cob & (1 << 31) != 0 || !(1..=240).contains(&ty) {
                continue;
            }
            self.tpdo[n].sync_count += 1;
            if self.tpdo[n].sync_count >= ty {
                self.tpdo[n].sync_count = 0;
                let p = self.tpdo_payload(n);
                self.emit(out, CanFrame::standard((cob & 0x7FF) as u16, &p));
            }
        }
    }

    /// Advance time: motion, truth, heartbeat, event-driven TPDOs.
    pub fn poll(&mut self, now: Duration, out: &mut Vec<CanFrame>) {
        self.advance_clock(now);
        let p = params(&self.od, self.cfg.lag(), self.cfg.max_velocity);
        if let Some(ev) = self.drive.step(self.motion_now, &p) {
            self.on_drive_event(ev, out);
        }
        self.write_truth();
        if self.nmt == NmtState::Initialising {
            return;
        }
        let period = self.od.get(0x1017, 0) as u64;
        if period == 0 {
            self.next_heartbeat = None;
        } else {
            let due = *self.next_heartbeat.get_or_insert(now);
            if now >= due {
                let period = Duration::from_millis(period);
                // Keep the cadence; skip missed beats instead of bursting.
                let mut next = due + period;
                if next <= now {
                    next = now + period;
                }
                self.next_heartbeat = Some(next);
                if !self.faults.heartbeat_off {
                    let id = 0x700 + u16::from(self.cfg.node_id);
                    self.emit(out, CanFrame::standard(id, &[self.nmt.code()]));
                }
            }
        }
        if self.nmt != NmtState::Operational {
            return;
        }
        self.sync_od();
        for n in 0..TPDOS {
            let comm = 0x1800 + n as u16;
            let cob = self.od.get(comm, 1);
            let ty = self.od.get(comm, 2);
            if cob & (1 << 31) != 0 || !(254..=255).contains(&ty) {
                continue;
            }
            let inhibit = Duration::from_micros(self.od.get(comm, 3) as u64 * 100);
            let timer = Duration::from_millis(self.od.get(comm, 5) as u64);
            let payload = self.tpdo_payload(n);
            let st = &self.tpdo[n];
            let since = st.last_sent.map(|t| now.saturating_sub(t));
            let changed = st.last_payload.as_deref() != Some(&payload[..]);
            let timer_due = !timer.is_zero() && since.is_none_or(|s| s >= timer);
            let change_due = changed && since.is_none_or(|s| s >= inhibit);
            if timer_due || change_due {
                self.tpdo[n].last_sent = Some(now);
                self.tpdo[n].last_payload = Some(payload.clone());
                self.emit(out, CanFrame::standard((cob & 0x7FF) as u16, &payload));
            }
        }
    }
}
