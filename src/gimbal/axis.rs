//! One CiA 402 axis in profile-position mode over the CANopen master.

use std::time::Duration;

use tokio::sync::watch;
use tokio::time::Instant;

use crate::canopen::NodeId;
use crate::canopen::cia402::{State, cw, obj, sw};
use crate::canopen::emcy::Emcy;
use crate::canopen::master::{Master, NodeHealth, PdoSample, SdoError};
use crate::canopen::nmt::{NmtCommand, NmtState};
use crate::canopen::pdo::{MappingEntry, PdoError, TpdoConfig};
use crate::canopen::probe::Identity;
use crate::canopen::sdo::Address;
use crate::record::messages::StopKind;

/// Per-axis configuration: units, limits, motion profile, settle criteria.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AxisConfig {
    /// Name for logs and errors.
    pub name: String,
    /// CANopen node ID.
    pub node_id: u8,
    /// Encoder counts per motor revolution.
    pub counts_per_rev: f64,
    /// Motor revolutions per shaft revolution.
    pub gear_ratio: f64,
    /// +1: counts increase with the shaft angle; −1: they decrease.
    pub direction: i8,
    /// Shaft angle at count 0, degrees.
    pub zero_offset_deg: f64,
    /// Configured lower limit, degrees (`None`: continuous).
    pub min_deg: Option<f64>,
    /// Configured upper limit, degrees.
    pub max_deg: Option<f64>,
    /// Profile velocity, °/s.
    pub velocity_dps: f64,
    /// Profile acceleration and deceleration, °/s².
    pub acceleration_dps2: f64,
    /// 0x6067 position window, counts.
    pub position_window_counts: u32,
    /// 0x6068 position window time, ms.
    pub position_window_ms: u16,
    /// Settled: |actual − target| within this window (degrees) ...
    pub settle_window_deg: f64,
    /// ... for this long (ms), after target reached.
    pub settle_dwell_ms: u64,
    /// 0x1017 producer heartbeat written at connect, ms.
    pub heartbeat_ms: u16,
    /// TPDO1 event timer, ms.
    pub tpdo_period_ms: u16,
    /// Timeout for single state-machine transitions.
    pub transition_timeout_ms: u64,
    /// The drive this axis must be (0x1018:04 serial, 0x1008 name), checked at connect before
    /// anything is written to it; `None`: any.
    #[serde(default)]
    pub expect_serial: Option<u32>,
    /// The device name (0x1008) the drive must report; `None`: any.
    #[serde(default)]
    pub expect_device_name: Option<String>,
}

impl AxisConfig {
    fn base(name: &str, node_id: u8) -> Self {
        Self {
            name: name.to_owned(),
            node_id,
            counts_per_rev: f64::from(1u32 << 20),
            gear_ratio: 1.0,
            direction: 1,
            zero_offset_deg: 0.0,
            min_deg: None,
            max_deg: None,
            velocity_dps: 30.0,
            acceleration_dps2: 60.0,
            position_window_counts: 4,
            position_window_ms: 10,
            settle_window_deg: 0.001,
            settle_dwell_ms: 20,
            heartbeat_ms: 100,
            tpdo_period_ms: 10,
            transition_timeout_ms: 400,
            expect_serial: None,
            expect_device_name: None,
        }
    }

    /// INS azimuth, node 1, continuous.
    pub fn ins_azimuth() -> Self {
        Self::base("ins_azimuth", 1)
    }

    /// Star-sensor azimuth, node 2, continuous.
    pub fn star_azimuth() -> Self {
        Self::base("star_azimuth", 2)
    }

    /// Star-sensor pitch, node 3, −80..+80° (the drive's own limits are ±81°).
    pub fn star_pitch() -> Self {
        let mut c = Self::base("star_pitch", 3);
        c.min_deg = Some(-80.0);
        c.max_deg = Some(80.0);
        c
    }

    fn counts_per_degree(&self) -> f64 {
        self.counts_per_rev * self.gear_ratio / 360.0
    }

    /// Degrees → counts (rounded). `None` if the result does not fit in an INTEGER32.
    pub fn to_counts(&self, deg: f64) -> Option<i32> {
        let c = f64::from(self.direction.signum())
            * (deg - self.zero_offset_deg)
            * self.counts_per_degree();
        let c = c.round();
        (c.is_finite() && c >= f64::from(i32::MIN) && c <= f64::from(i32::MAX)).then_some(c as i32)
    }

    /// Counts → degrees.
    pub fn to_degrees(&self, counts: i32) -> f64 {
        f64::from(self.direction.signum()) * f64::from(counts) / self.counts_per_degree()
            + self.zero_offset_deg
    }

    fn dps_to_counts(&self, v: f64) -> u32 {
        (v.abs() * self.counts_per_degree())
            .round()
            .min(f64::from(u32::MAX)) as u32
    }
}

/// Where a limit came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum LimitSource {
    /// The axis configuration.
    Config,
    /// The drive's 0x607D software position limit.
    Drive,
}

impl std::fmt::Display for LimitSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            LimitSource::Config => "configured",
            LimitSource::Drive => "drive's own (0x607D)",
        })
    }
}

/// Axis failures.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AxisError {
    /// Refused before anything was sent.
    #[error("{axis}: target {target_deg}° outside the {limit} limits {min_deg}..{max_deg}°")]
    OutOfLimits {
        /// Axis.
        axis: String,
        /// Requested target.
        target_deg: f64,
        /// Lower limit.
        min_deg: f64,
        /// Upper limit.
        max_deg: f64,
        /// Which limit.
        limit: LimitSource,
    },
    /// An SDO transfer failed.
    #[error(transparent)]
    Sdo(#[from] SdoError),
    /// The TPDO configuration is invalid.
    #[error(transparent)]
    Pdo(#[from] PdoError),
    /// The node is not a CiA 402 drive.
    #[error("node {node}: device type {device_type:08X} is not a CiA 402 drive")]
    NotCia402 {
        /// Node.
        node: NodeId,
        /// 0x1000.
        device_type: u32,
    },
    /// The drive at the node is not the one the configuration names: nothing was written to it.
    #[error(
        "{axis}: the drive at node {node} reports {what} {found}, the configuration expects {expected}: nothing was written to it; check that the right unit is mounted and the node ids are right"
    )]
    WrongDevice {
        /// Axis.
        axis: String,
        /// Node.
        node: NodeId,
        /// Which identity field.
        what: &'static str,
        /// Configured.
        expected: String,
        /// Reported.
        found: String,
    },
    /// The drive is in Fault.
    #[error(
        "{axis}: drive fault {error_code:04X} ({}){}: the drive stopped; find the code in the drive's manual and clear its cause before the next run",
        crate::canopen::emcy::class_of(*error_code),
        emcy.filter(|e| e.code != *error_code).map(|e| format!(", last {e}")).unwrap_or_default()
    )]
    Fault {
        /// Axis.
        axis: String,
        /// 0x603F.
        error_code: u16,
        /// The last EMCY, if one came.
        emcy: Option<Emcy>,
    },
    /// The drive reported a following error (statusword bit 13).
    #[error(
        "{axis}: following error: the shaft fell behind its set-point by more than the drive's following-error window (0x6065); check the shaft turns freely and the load, then run again"
    )]
    FollowingError {
        /// Axis.
        axis: String,
    },
    /// The drive clamped the target (statusword bit 11).
    #[error("{axis}: internal limit active, reached {reached_deg}° instead of {target_deg}°")]
    LimitActive {
        /// Axis.
        axis: String,
        /// Requested.
        target_deg: f64,
        /// Reached.
        reached_deg: f64,
    },
    /// The drive left Operation Enabled during a move without a fault (a quick stop, a disable
    /// from elsewhere: another master on the bus, the drive's own enable input or safe torque off).
    #[error(
        "{axis}: the drive left Operation Enabled during the move and is in {state} (statusword {statusword:04X}) without a fault: something else stopped it (its enable or safe-torque-off input, an emergency stop, another master on the bus); check the drive's inputs before the next run"
    )]
    LeftOperationEnabled {
        /// Axis.
        axis: String,
        /// The state it is in.
        state: String,
        /// 0x6041.
        statusword: u16,
    },
    /// The heartbeat timed out.
    #[error("{axis}: heartbeat lost")]
    HeartbeatLost {
        /// Axis.
        axis: String,
    },
    /// The CAN link closed.
    #[error("{axis}: CAN link closed")]
    LinkClosed {
        /// Axis.
        axis: String,
    },
    /// The sweep cannot be planned.
    #[error(transparent)]
    Sweep(#[from] super::SweepError),
    /// The plan leaves the drive's own limits (0x607D), found right after connect.
    #[error(
        "{axis}: the plan moves to {target_deg}°, outside the drive's own limits {min_deg}..{max_deg}° (0x607D): nothing has moved; narrow the plan or the configured limits"
    )]
    PlanOutsideDriveLimits {
        /// Axis.
        axis: String,
        /// The first target outside.
        target_deg: f64,
        /// Drive's lower limit.
        min_deg: f64,
        /// Drive's upper limit.
        max_deg: f64,
    },
    /// A wait did not end in time.
    #[error("{axis}: timed out after {after:?} waiting for {waiting_for}")]
    Timeout {
        /// Axis.
        axis: String,
        /// What.
        waiting_for: &'static str,
        /// How long.
        after: Duration,
    },
}

/// Whether the drive at `node`, reporting `serial` (0x1018:04) and `device_name` (0x1008), is
/// the one `cfg` expects ([`AxisConfig::expect_serial`], [`AxisConfig::expect_device_name`]).
pub fn check_identity(
    cfg: &AxisConfig,
    node: NodeId,
    serial: Option<u32>,
    device_name: Option<&str>,
) -> Result<(), AxisError> {
    let wrong = |what: &'static str, expected: String, found: String| AxisError::WrongDevice {
        axis: cfg.name.clone(),
        node,
        what,
        expected,
        found,
    };
    if let Some(want) = cfg.expect_serial.filter(|w| Some(*w) != serial) {
        return Err(wrong(
            "serial number (0x1018:04)",
            want.to_string(),
            serial.map_or_else(|| "none".into(), |s| s.to_string()),
        ));
    }
    match (&cfg.expect_device_name, device_name) {
        (Some(want), found) if found != Some(want.as_str()) => Err(wrong(
            "device name (0x1008)",
            want.clone(),
            found.unwrap_or("").to_string(),
        )),
        _ => Ok(()),
    }
}

impl AxisError {
    /// The stable kind of a run stopped by this error.
    pub fn stop_kind(&self) -> StopKind {
        match self {
            AxisError::OutOfLimits { .. }
            | AxisError::LimitActive { .. }
            | AxisError::Sweep(_)
            | AxisError::PlanOutsideDriveLimits { .. } => StopKind::MotionRefused,
            AxisError::Sdo(e) => e.stop_kind(),
            AxisError::Pdo(_) | AxisError::NotCia402 { .. } | AxisError::WrongDevice { .. } => {
                StopKind::ConnectFailed
            }
            AxisError::Fault { .. }
            | AxisError::FollowingError { .. }
            | AxisError::LeftOperationEnabled { .. } => StopKind::DriveFault,
            AxisError::HeartbeatLost { .. } => StopKind::HeartbeatLost,
            AxisError::LinkClosed { .. } => StopKind::CanLinkClosed,
            AxisError::Timeout { .. } => StopKind::DriveTimeout,
        }
    }
}

/// Live status of an axis, from the latest TPDO.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AxisStatus {
    /// Axis name.
    pub name: String,
    /// Node.
    pub node: NodeId,
    /// 0x6041.
    pub statusword: Option<u16>,
    /// Decoded CiA 402 state.
    pub state: Option<State>,
    /// 0x6064, counts.
    pub position_counts: Option<i32>,
    /// Position, degrees.
    pub position_deg: Option<f64>,
    /// Time of the sample (since the master started).
    pub sample_time: Option<Duration>,
    /// NMT state from the heartbeat.
    pub nmt: Option<NmtState>,
    /// Heartbeat lost.
    pub heartbeat_lost: bool,
    /// Last EMCY.
    pub emcy: Option<Emcy>,
}

/// The result of one move.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct MoveReport {
    /// Axis.
    pub axis: String,
    /// Requested angle.
    pub target_deg: f64,
    /// Requested counts.
    pub target_counts: i32,
    /// Actual position at the end of the dwell.
    pub actual_counts: i32,
    /// Actual angle.
    pub actual_deg: f64,
    /// Statusword at the end.
    pub statusword: u16,
    /// Time from the first command to settled.
    pub duration: Duration,
}

const TPDO: u8 = 1;

/// One CiA 402 axis.
#[derive(Debug)]
pub struct Axis {
    master: Master,
    node: NodeId,
    cfg: AxisConfig,
    identity: Identity,
    device_type: u32,
    device_name: String,
    drive_limits: Option<(i32, i32)>,
    tpdo: watch::Receiver<Option<PdoSample>>,
    health: watch::Receiver<NodeHealth>,
    mapping: Vec<MappingEntry>,
}

#[derive(Debug, Clone, Copy)]
struct Sample {
    statusword: u16,
    position: i32,
    time: Duration,
}

impl Axis {
    /// Connect: check the device type, read identity and 0x607D, set heartbeat, motion
    /// profile and windows, map statusword + position actual into TPDO1, select profile
    /// position, start the node.
    pub async fn connect(master: &Master, cfg: AxisConfig) -> Result<Self, AxisError> {
        let node = NodeId::new(cfg.node_id).ok_or(AxisError::NotCia402 {
            node: NodeId::new(1).expect("1 is valid"),
            device_type: 0,
        })?;
        let m = master;
        let a = Address::new;
        m.nmt(NmtCommand::EnterPreOperational, Some(node)).await?;
        let device_type = m.read_u32(node, a(obj::DEVICE_TYPE, 0)).await?;
        if device_type & 0xFFFF != 402 {
            return Err(AxisError::NotCia402 { node, device_type });
        }
        let mut id = [0u32; 4];
        for (i, v) in id.iter_mut().enumerate() {
            *v = m.read_u32(node, a(obj::IDENTITY, i as u8 + 1)).await?;
        }
        let identity = Identity {
            vendor_id: id[0],
            product_code: id[1],
            revision: id[2],
            serial: id[3],
        };
        let device_name = m.read_string(node, a(obj::DEVICE_NAME, 0)).await?;
        check_identity(&cfg, node, Some(identity.serial), Some(&device_name))?;
        let lo = m.read_i32(node, a(obj::SOFTWARE_POSITION_LIMIT, 1)).await?;
        let hi = m.read_i32(node, a(obj::SOFTWARE_POSITION_LIMIT, 2)).await?;
        let drive_limits = (lo != 0 || hi != 0).then_some((lo, hi));
        m.write_u16(node, a(obj::HEARTBEAT_TIME, 0), cfg.heartbeat_ms)
            .await?;
        let v = cfg.dps_to_counts(cfg.velocity_dps);
        let acc = cfg.dps_to_counts(cfg.acceleration_dps2);
        m.write_u32(node, a(obj::PROFILE_VELOCITY, 0), v).await?;
        m.write_u32(node, a(obj::PROFILE_ACCELERATION, 0), acc)
            .await?;
        m.write_u32(node, a(obj::PROFILE_DECELERATION, 0), acc)
            .await?;
        m.write_u32(node, a(obj::POSITION_WINDOW, 0), cfg.position_window_counts)
            .await?;
        m.write_u16(
            node,
            a(obj::POSITION_WINDOW_TIME, 0),
            cfg.position_window_ms,
        )
        .await?;
        let tpdo_cfg = TpdoConfig {
            number: TPDO,
            transmission_type: 255,
            inhibit_100us: 0,
            event_timer_ms: cfg.tpdo_period_ms,
            mapping: vec![
                MappingEntry::new(obj::STATUSWORD, 0, 16),
                MappingEntry::new(obj::POSITION_ACTUAL, 0, 32),
            ],
        };
        for (addr, data) in tpdo_cfg.sdo_writes(node)? {
            m.download(node, addr, &data).await?;
        }
        m.write_i8(node, a(obj::MODES_OF_OPERATION, 0), 1).await?;
        let tpdo = m.tpdo(node, TPDO).expect("TPDO 1 exists");
        let health = m.health(node);
        m.nmt(NmtCommand::Start, Some(node)).await?;
        let axis = Self {
            master: m.clone(),
            node,
            cfg,
            identity,
            device_type,
            device_name,
            drive_limits,
            tpdo,
            health,
            mapping: tpdo_cfg.mapping,
        };
        axis.wait_sample(
            Duration::ZERO,
            "first TPDO",
            |_| true,
            Duration::from_secs(1),
        )
        .await?;
        Ok(axis)
    }

    /// The configuration.
    pub fn config(&self) -> &AxisConfig {
        &self.cfg
    }

    /// Node ID.
    pub fn node(&self) -> NodeId {
        self.node
    }

    /// 0x1018 as read at connect.
    pub fn identity(&self) -> Identity {
        self.identity
    }

    /// 0x1000 as read at connect.
    pub fn device_type(&self) -> u32 {
        self.device_type
    }

    /// 0x1008 as read at connect.
    pub fn device_name(&self) -> &str {
        &self.device_name
    }

    /// 0x607D as read at connect, degrees (min, max); `None` if the drive has none.
    pub fn drive_limits_deg(&self) -> Option<(f64, f64)> {
        self.drive_limits.map(|(lo, hi)| {
            let (a, b) = (self.cfg.to_degrees(lo), self.cfg.to_degrees(hi));
            (a.min(b), a.max(b))
        })
    }

    fn decode(&self, s: &PdoSample) -> Option<Sample> {
        let v = crate::canopen::pdo::decode_mapped(&self.mapping, s.frame.data()).ok()?;
        Some(Sample {
            statusword: v[0].1 as u16,
            position: v[1].1 as u32 as i32,
            time: s.time,
        })
    }

    /// The status from the latest TPDO and heartbeat.
    pub fn status(&self) -> AxisStatus {
        let s = self.tpdo.borrow().as_ref().and_then(|s| self.decode(s));
        let h = self.health.borrow().clone();
        AxisStatus {
            name: self.cfg.name.clone(),
            node: self.node,
            statusword: s.map(|s| s.statusword),
            state: s.and_then(|s| State::decode(s.statusword)),
            position_counts: s.map(|s| s.position),
            position_deg: s.map(|s| self.cfg.to_degrees(s.position)),
            sample_time: s.map(|s| s.time),
            nmt: h.nmt,
            heartbeat_lost: h.heartbeat_lost,
            emcy: h.emcy,
        }
    }

    /// Check a target against the configured and the drive's limits; the counts to send.
    pub fn check_target(&self, deg: f64) -> Result<i32, AxisError> {
        let out = |min_deg: f64, max_deg: f64, source| AxisError::OutOfLimits {
            axis: self.cfg.name.clone(),
            target_deg: deg,
            min_deg,
            max_deg,
            limit: source,
        };
        let (cmin, cmax) = (
            self.cfg.min_deg.unwrap_or(f64::NEG_INFINITY),
            self.cfg.max_deg.unwrap_or(f64::INFINITY),
        );
        if !deg.is_finite() || deg < cmin || deg > cmax {
            return Err(out(cmin, cmax, LimitSource::Config));
        }
        let counts = self
            .cfg
            .to_counts(deg)
            .ok_or_else(|| out(cmin, cmax, LimitSource::Config))?;
        if let Some((lo, hi)) = self.drive_limits
            && (counts < lo || counts > hi)
        {
            let (a, b) = self.drive_limits_deg().unwrap_or_default();
            return Err(out(a, b, LimitSource::Drive));
        }
        Ok(counts)
    }

    fn link_error(&self, h: &NodeHealth) -> Option<AxisError> {
        if h.link_closed {
            Some(AxisError::LinkClosed {
                axis: self.cfg.name.clone(),
            })
        } else if h.heartbeat_lost {
            Some(AxisError::HeartbeatLost {
                axis: self.cfg.name.clone(),
            })
        } else {
            None
        }
    }

    /// Wait for a TPDO sample newer than `after` that satisfies `pred`, failing on heartbeat
    /// loss, link loss or `timeout`.
    async fn wait_sample(
        &self,
        after: Duration,
        what: &'static str,
        mut pred: impl FnMut(&Sample) -> bool,
        timeout: Duration,
    ) -> Result<Sample, AxisError> {
        let mut tpdo = self.tpdo.clone();
        let mut health = self.health.clone();
        let now = Instant::now();
        // A year stands for "no bound worth the name"; it keeps the addition from overflowing.
        let deadline = now
            .checked_add(timeout)
            .unwrap_or_else(|| now + Duration::from_secs(365 * 86_400));
        loop {
            if let Some(e) = self.link_error(&health.borrow_and_update()) {
                return Err(e);
            }
            let s = tpdo
                .borrow_and_update()
                .as_ref()
                .and_then(|s| self.decode(s));
            if let Some(s) = s
                && s.time >= after
                && pred(&s)
            {
                return Ok(s);
            }
            tokio::select! {
                r = tpdo.changed() => if r.is_err() {
                    return Err(AxisError::LinkClosed { axis: self.cfg.name.clone() });
                },
                r = health.changed() => if r.is_err() {
                    return Err(AxisError::LinkClosed { axis: self.cfg.name.clone() });
                },
                _ = tokio::time::sleep_until(deadline) => {
                    return Err(AxisError::Timeout {
                        axis: self.cfg.name.clone(),
                        waiting_for: what,
                        after: timeout,
                    });
                }
            }
        }
    }

    async fn write_cw(&self, v: u16) -> Result<Duration, AxisError> {
        self.master
            .write_u16(self.node, Address::new(obj::CONTROLWORD, 0), v)
            .await?;
        Ok(self.master.now())
    }

    async fn fault_error(&self) -> AxisError {
        let code = self
            .master
            .read_u16(self.node, Address::new(obj::ERROR_CODE, 0))
            .await
            .unwrap_or(0);
        AxisError::Fault {
            axis: self.cfg.name.clone(),
            error_code: code,
            emcy: self.health.borrow().emcy,
        }
    }

    fn transition_timeout(&self) -> Duration {
        Duration::from_millis(self.cfg.transition_timeout_ms)
    }

    /// Drive the state machine to Operation Enabled. A Fault is reported, not reset: call
    /// [`Axis::fault_reset`] first if the procedure allows it.
    pub async fn enable(&mut self) -> Result<(), AxisError> {
        for _ in 0..8 {
            let s = self
                .wait_sample(
                    Duration::ZERO,
                    "statusword",
                    |_| true,
                    self.transition_timeout(),
                )
                .await?;
            let state = State::decode(s.statusword);
            match state {
                Some(State::OperationEnabled) => return Ok(()),
                Some(State::Fault) | Some(State::FaultReactionActive) => {
                    return Err(self.fault_error().await);
                }
                _ => {}
            }
            let Some(cmd) = state.and_then(State::step_to_enabled) else {
                // Not ready to switch on: wait for the automatic transition.
                self.wait_sample(
                    s.time + Duration::from_nanos(1),
                    "automatic transition",
                    |n| State::decode(n.statusword) != state,
                    self.transition_timeout(),
                )
                .await?;
                continue;
            };
            let t = self.write_cw(cmd).await?;
            self.wait_sample(
                t,
                "state transition",
                |n| State::decode(n.statusword) != state,
                self.transition_timeout(),
            )
            .await?;
        }
        Err(AxisError::Timeout {
            axis: self.cfg.name.clone(),
            waiting_for: "operation enabled",
            after: self.transition_timeout() * 8,
        })
    }

    /// Fault reset: a controlword with bit 7 cleared, then the rising edge (transition 15).
    /// The fault reaction (braking) is waited out first: the drive ignores the controlword
    /// until it is in Fault.
    pub async fn fault_reset(&mut self) -> Result<(), AxisError> {
        let reacting = |s: &Sample| State::decode(s.statusword) == Some(State::FaultReactionActive);
        self.wait_sample(
            Duration::ZERO,
            "end of the fault reaction",
            |s| !reacting(s),
            self.move_timeout(0.0),
        )
        .await?;
        self.write_cw(cw::DISABLE_VOLTAGE).await?;
        let t = self.write_cw(cw::FAULT_RESET).await?;
        self.wait_sample(
            t,
            "fault reset",
            |s| !matches!(State::decode(s.statusword), Some(State::Fault)) && !reacting(s),
            self.transition_timeout(),
        )
        .await?;
        Ok(())
    }

    /// Quick stop (controlword 0x0002); waits until the drive left Operation Enabled.
    pub async fn quick_stop(&mut self) -> Result<(), AxisError> {
        let t = self.write_cw(cw::QUICK_STOP).await?;
        self.wait_sample(
            t,
            "quick stop",
            |s| State::decode(s.statusword) != Some(State::OperationEnabled),
            self.transition_timeout(),
        )
        .await?;
        Ok(())
    }

    /// Worst-case duration of a move from the present position to `deg` (the bound
    /// [`Axis::move_to`] waits at most, per phase).
    pub fn move_bound(&self, deg: f64) -> Duration {
        let from = self.status().position_deg.unwrap_or(deg);
        self.move_timeout(deg - from)
    }

    /// Disable voltage (controlword 0x0000).
    pub async fn disable(&mut self) -> Result<(), AxisError> {
        self.write_cw(cw::DISABLE_VOLTAGE).await?;
        Ok(())
    }

    /// Position actual value by SDO, degrees.
    pub async fn read_position_deg(&self) -> Result<f64, AxisError> {
        let c = self
            .master
            .read_i32(self.node, Address::new(obj::POSITION_ACTUAL, 0))
            .await?;
        Ok(self.cfg.to_degrees(c))
    }

    /// Worst-case duration of a trapezoidal move over `dist_deg`, with margin.
    fn move_timeout(&self, dist_deg: f64) -> Duration {
        let v = self.cfg.velocity_dps.max(1e-3);
        let a = self.cfg.acceleration_dps2.max(1e-3);
        let t = dist_deg.abs() / v + v / a;
        // Saturating: a hostile profile gives a long bound, never an overflow.
        Duration::try_from_secs_f64(t * 1.5 + 1.0)
            .unwrap_or(Duration::MAX)
            .saturating_add(Duration::from_millis(
                self.cfg
                    .settle_dwell_ms
                    .saturating_add(u64::from(self.cfg.position_window_ms)),
            ))
    }

    fn check_sample(&self, s: &Sample) -> Option<Result<(), ()>> {
        match State::decode(s.statusword) {
            Some(State::Fault | State::FaultReactionActive) => Some(Err(())),
            Some(State::OperationEnabled) => None,
            _ => Some(Err(())),
        }
    }

    async fn abnormal(&self, s: &Sample) -> AxisError {
        match State::decode(s.statusword) {
            Some(State::Fault | State::FaultReactionActive) => self.fault_error().await,
            state => AxisError::LeftOperationEnabled {
                axis: self.cfg.name.clone(),
                state: state.map_or("an unknown state", State::as_str).to_string(),
                statusword: s.statusword,
            },
        }
    }

    /// Move to `deg` and wait until settled: set-point handshake (docs/protocols/canopen.md §2.5), target
    /// reached (bit 10, trusted only after the acknowledge of bit 12), then the actual position
    /// inside the settle window for the dwell time. Checks bits 13 and 11.
    pub async fn move_to(&mut self, deg: f64) -> Result<MoveReport, AxisError> {
        let counts = self.check_target(deg)?;
        let start = Instant::now();
        let from = self.status().position_deg.unwrap_or(deg);
        let a = Address::new;
        self.master
            .write_i32(self.node, a(obj::TARGET_POSITION, 0), counts)
            .await?;
        let base = cw::ENABLE_OPERATION | cw::CHANGE_IMMEDIATELY;
        self.write_cw(base).await?;
        let t = self.write_cw(base | cw::NEW_SET_POINT).await?;
        let s = self
            .wait_sample(
                t,
                "set-point acknowledge",
                |s| s.statusword & sw::SET_POINT_ACK != 0 || self.check_sample(s).is_some(),
                self.transition_timeout(),
            )
            .await?;
        if self.check_sample(&s).is_some() {
            return Err(self.abnormal(&s).await);
        }
        let t = self.write_cw(base).await?;
        let timeout = self.move_timeout(deg - from);
        let s = self
            .wait_sample(
                t,
                "target reached",
                |s| {
                    s.statusword & (sw::TARGET_REACHED | sw::FOLLOWING_ERROR) != 0
                        || self.check_sample(s).is_some()
                },
                timeout,
            )
            .await?;
        if self.check_sample(&s).is_some() {
            return Err(self.abnormal(&s).await);
        }
        if s.statusword & sw::FOLLOWING_ERROR != 0 {
            return Err(AxisError::FollowingError {
                axis: self.cfg.name.clone(),
            });
        }
        if s.statusword & sw::INTERNAL_LIMIT != 0 {
            return Err(AxisError::LimitActive {
                axis: self.cfg.name.clone(),
                target_deg: deg,
                reached_deg: self.cfg.to_degrees(s.position),
            });
        }
        // Dwell: every sample for `settle_dwell_ms` must be inside the window.
        let window = self.cfg.settle_window_deg;
        let dwell = Duration::from_millis(self.cfg.settle_dwell_ms);
        let mut inside_since: Option<Duration> = None;
        let cfg = self.cfg.clone();
        let last = self
            .wait_sample(
                s.time,
                "settled",
                |n| {
                    let ok = (cfg.to_degrees(n.position) - deg).abs() <= window
                        && n.statusword & sw::TARGET_REACHED != 0;
                    if !ok {
                        inside_since = None;
                        return false;
                    }
                    let since = *inside_since.get_or_insert(n.time);
                    n.time.saturating_sub(since) >= dwell
                },
                timeout,
            )
            .await?;
        Ok(MoveReport {
            axis: self.cfg.name.clone(),
            target_deg: deg,
            target_counts: counts,
            actual_counts: last.position,
            actual_deg: self.cfg.to_degrees(last.position),
            statusword: last.statusword,
            duration: start.elapsed(),
        })
    }

    /// The master this axis uses.
    pub fn master(&self) -> &Master {
        &self.master
    }

    /// The node's NMT state as last seen.
    pub fn nmt_state(&self) -> Option<NmtState> {
        self.health.borrow().nmt
    }
}
