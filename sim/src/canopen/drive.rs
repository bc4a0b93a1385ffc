//! The simulated CiA 402 drive: power state machine, profile-position mode with the
//! set-point handshake, a trapezoidal motion profile, following error, software limits.
//!
//! Written from docs/protocols/canopen.md §2 (statusword/controlword tables §2.2–2.4, handshake §2.5). Sans-IO:
//! time comes in as `now` (motion time, already scaled by the caller).

use std::time::Duration;

/// CiA 402 power states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PowerState {
    /// Not ready to switch on (SW xx00).
    NotReadyToSwitchOn,
    /// Switch on disabled (SW xx40).
    SwitchOnDisabled,
    /// Ready to switch on (SW xx21).
    ReadyToSwitchOn,
    /// Switched on (SW xx23).
    SwitchedOn,
    /// Operation enabled (SW xx27).
    OperationEnabled,
    /// Quick stop active (SW xx07).
    QuickStopActive,
    /// Fault reaction active (SW xx0F).
    FaultReactionActive,
    /// Fault (SW xx08).
    Fault,
}

/// Motion parameters in counts, counts/s, counts/s².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// 0x6081 profile velocity.
    pub velocity: f64,
    /// 0x6083 profile acceleration.
    pub acceleration: f64,
    /// 0x6084 profile deceleration.
    pub deceleration: f64,
    /// 0x6085 quick stop deceleration.
    pub quick_stop_deceleration: f64,
}

/// Drive parameters taken from the object dictionary at each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Motion profile.
    pub motion: Motion,
    /// Motor velocity limit, counts/s (the profile velocity is clamped to it).
    pub max_velocity: f64,
    /// 0x607D software limits (min, max); (0, 0) disables.
    pub soft_limits: (i32, i32),
    /// 0x6067 position window, counts; `u32::MAX` disables.
    pub position_window: u32,
    /// 0x6068 position window time.
    pub position_window_time: Duration,
    /// 0x6065 following error window; `u32::MAX` disables.
    pub following_window: u32,
    /// 0x6066 following error time out.
    pub following_timeout: Duration,
    /// 0x605A quick stop option code.
    pub quick_stop_option: i16,
    /// 0x6060 modes of operation.
    pub mode: i8,
    /// Servo lag: actual = demand − velocity × lag.
    pub lag: Duration,
}

/// Emergency error codes the drive raises (CiA 301/402).
pub mod error_code {
    /// Following error.
    pub const FOLLOWING_ERROR: u16 = 0x8611;
    /// Generic error (used by fault injection without a code).
    pub const GENERIC: u16 = 0x1000;
}

/// What the drive wants the node to report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveEvent {
    /// Entered Fault reaction with this error code: send EMCY.
    Fault(u16),
    /// Fault reset: send EMCY 0000.
    FaultCleared,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingSetPoint {
    target: f64,
    relative: bool,
    immediate: bool,
    at: Duration,
}

/// The drive.
#[derive(Debug, Clone)]
pub struct Drive {
    state: PowerState,
    controlword: u16,
    /// Position demand, counts.
    demand: f64,
    /// Demand velocity, counts/s.
    velocity: f64,
    /// Actual position, counts.
    actual: f64,
    target: f64,
    moving_to_target: bool,
    buffered: Option<f64>,
    pending: Option<PendingSetPoint>,
    ack: bool,
    target_reached: bool,
    in_window_since: Option<Duration>,
    limit_active: bool,
    following_error: bool,
    following_since: Option<Duration>,
    stalled: bool,
    error_code: u16,
    last: Option<Duration>,
    set_point_latency: Duration,
}

impl Drive {
    /// A powered drive at `position` counts, in Switch on disabled (transitions 0 and 1 are
    /// automatic).
    pub fn new(position: i32, set_point_latency: Duration) -> Self {
        let p = f64::from(position);
        Self {
            state: PowerState::SwitchOnDisabled,
            controlword: 0,
            demand: p,
            velocity: 0.0,
            actual: p,
            target: p,
            moving_to_target: false,
            buffered: None,
            pending: None,
            ack: false,
            target_reached: true,
            in_window_since: None,
            limit_active: false,
            following_error: false,
            following_since: None,
            stalled: false,
            error_code: 0,
            last: None,
            set_point_latency,
        }
    }

    /// The power state.
    pub fn state(&self) -> PowerState {
        self.state
    }

    /// The last controlword written.
    pub fn controlword(&self) -> u16 {
        self.controlword
    }

    /// 0x6064 position actual value, counts.
    pub fn position_actual(&self) -> i32 {
        self.actual
            .round()
            .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// Exact actual position, counts.
    pub fn position_exact(&self) -> f64 {
        self.actual
    }

    /// 0x6062 position demand value, counts.
    pub fn position_demand(&self) -> i32 {
        self.demand
            .round()
            .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// 0x606C velocity actual value, counts/s.
    pub fn velocity_actual(&self) -> i32 {
        if self.stalled {
            0
        } else {
            self.velocity.round() as i32
        }
    }

    /// 0x603F error code.
    pub fn error_code(&self) -> u16 {
        self.error_code
    }

    /// True while the demand is moving.
    pub fn is_moving(&self) -> bool {
        self.velocity != 0.0 || self.moving_to_target || self.pending.is_some()
    }

    /// 0x6041 statusword with the exact bits of docs/protocols/canopen.md §2.3.
    pub fn statusword(&self, mode: i8) -> u16 {
        let base: u16 = match self.state {
            PowerState::NotReadyToSwitchOn => 0x0000,
            PowerState::SwitchOnDisabled => 0x0040,
            // bit 4 voltage enabled, bit 5 quick stop (not active)
            PowerState::ReadyToSwitchOn => 0x0031,
            PowerState::SwitchedOn => 0x0033,
            PowerState::OperationEnabled => 0x0037,
            PowerState::QuickStopActive => 0x0017,
            PowerState::FaultReactionActive => 0x001F,
            PowerState::Fault => 0x0008,
        };
        let mut sw = base | 1 << 9; // remote: the controlword is processed
        let halted = self.controlword & 0x0100 != 0;
        let reached = if halted && self.state == PowerState::OperationEnabled {
            self.velocity == 0.0
        } else {
            self.target_reached
        };
        if reached {
            sw |= 1 << 10;
        }
        if self.limit_active {
            sw |= 1 << 11;
        }
        if mode == 1 && self.state == PowerState::OperationEnabled {
            if self.ack {
                sw |= 1 << 12;
            }
            if self.following_error {
                sw |= 1 << 13;
            }
        }
        sw
    }

    /// Make the load stall (fault injection): the actual position stops following the demand.
    pub fn set_stalled(&mut self, stalled: bool) {
        self.stalled = stalled;
    }

    /// Enter the fault reaction with `code` (fault injection or internal monitoring).
    pub fn fault(&mut self, code: u16) -> Option<DriveEvent> {
        if matches!(
            self.state,
            PowerState::Fault | PowerState::FaultReactionActive
        ) {
            return None;
        }
        self.error_code = code;
        self.state = PowerState::FaultReactionActive;
        self.pending = None;
        self.buffered = None;
        self.moving_to_target = false;
        self.ack = false;
        Some(DriveEvent::Fault(code))
    }

    fn disable(&mut self) {
        // Power stage off: the demand follows the actual position, motion stops.
        self.demand = self.actual;
        self.velocity = 0.0;
        self.target = self.actual;
        self.moving_to_target = false;
        self.pending = None;
        self.buffered = None;
        self.ack = false;
        self.target_reached = true;
        self.following_error = false;
        self.following_since = None;
    }

    /// Process a controlword write (§2.4 transitions, PP bits §2.2).
    pub fn write_controlword(&mut self, cw: u16, now: Duration, p: &Params) -> Option<DriveEvent> {
        let prev = std::mem::replace(&mut self.controlword, cw);
        let rising = |bit: u16| cw & bit != 0 && prev & bit == 0;
        use PowerState::*;
        if matches!(self.state, Fault) {
            if rising(0x0080) {
                // Transition 15.
                // A stalled load is mechanical: a fault reset clears the fault, not the stall.
                self.state = SwitchOnDisabled;
                self.error_code = 0;
                self.disable();
                return Some(DriveEvent::FaultCleared);
            }
            return None;
        }
        if matches!(self.state, FaultReactionActive | NotReadyToSwitchOn) {
            return None;
        }
        let enable_voltage = cw & 0x0002 != 0;
        let quick_stop = cw & 0x0004 == 0;
        let switch_on = cw & 0x0001 != 0;
        let enable_op = cw & 0x0008 != 0;
        let before = self.state;
        self.state = if !enable_voltage {
            // Disable voltage: 7, 9, 10, 12.
            SwitchOnDisabled
        } else if quick_stop {
            match self.state {
                OperationEnabled => {
                    if p.quick_stop_option == 0 {
                        SwitchOnDisabled
                    } else {
                        QuickStopActive
                    }
                }
                QuickStopActive => QuickStopActive,
                _ => SwitchOnDisabled,
            }
        } else if !switch_on {
            // Shutdown: 2, 6, 8.
            match self.state {
                QuickStopActive => QuickStopActive,
                _ => ReadyToSwitchOn,
            }
        } else if !enable_op {
            // Switch on: 3; disable operation: 5.
            match self.state {
                ReadyToSwitchOn | SwitchedOn | OperationEnabled => SwitchedOn,
                s => s,
            }
        } else {
            // Enable operation: 4 (also 3+4 from Ready to switch on), 16.
            match self.state {
                ReadyToSwitchOn | SwitchedOn | OperationEnabled => OperationEnabled,
                QuickStopActive if matches!(p.quick_stop_option, 5..=8) => OperationEnabled,
                s => s,
            }
        };
        if before == OperationEnabled
            && self.state != OperationEnabled
            && self.state != QuickStopActive
        {
            self.disable();
        }
        if before != OperationEnabled && self.state == OperationEnabled {
            self.disable();
        }
        if self.state == OperationEnabled && p.mode == 1 {
            if rising(0x0010) {
                self.pending = Some(PendingSetPoint {
                    target: 0.0,
                    relative: cw & 0x0040 != 0,
                    immediate: cw & 0x0020 != 0,
                    at: now,
                });
            }
            if cw & 0x0010 == 0 && self.pending.is_none() && self.buffered.is_none() {
                self.ack = false;
            }
        }
        None
    }

    /// Latch 0x607A for a pending set-point. Called by the node with the current target
    /// position object at the time of the rising edge.
    pub fn latch_target(&mut self, target: i32) {
        if let Some(p) = &mut self.pending {
            p.target = f64::from(target);
        }
    }

    fn clamp_limits(&mut self, t: f64, p: &Params) -> f64 {
        let (lo, hi) = p.soft_limits;
        if lo == 0 && hi == 0 {
            self.limit_active = false;
            return t;
        }
        let c = t.clamp(f64::from(lo), f64::from(hi.max(lo)));
        self.limit_active = c != t;
        c
    }

    fn accept(&mut self, target: f64, now: Duration) {
        self.target = target;
        self.moving_to_target = true;
        self.target_reached = false;
        self.in_window_since = None;
        let _ = now;
    }

    /// Advance to `now` (motion time). Returns an event when monitoring raises a fault.
    pub fn step(&mut self, now: Duration, p: &Params) -> Option<DriveEvent> {
        let dt = match self.last.replace(now) {
            Some(l) => now.saturating_sub(l).as_secs_f64(),
            None => 0.0,
        };
        use PowerState::*;
        // Process a set-point whose latency has elapsed: until then the statusword still shows
        // the old target-reached bit (the pitfall of §2.5).
        if let Some(sp) = self.pending
            && now >= sp.at + self.set_point_latency
            && self.state == OperationEnabled
        {
            self.pending = None;
            let base = if sp.relative { self.target } else { 0.0 };
            let t = self.clamp_limits(base + sp.target, p);
            if sp.immediate || !self.moving_to_target {
                self.accept(t, now);
            } else {
                self.buffered = Some(t);
            }
            self.ack = true;
            if self.controlword & 0x0010 == 0 && self.buffered.is_none() {
                self.ack = false;
            }
        }
        let halted = self.controlword & 0x0100 != 0;
        let mut event = None;
        match self.state {
            OperationEnabled if halted => {
                self.velocity = toward_stop(self.velocity, p.motion.deceleration, dt);
                self.demand += self.velocity * dt;
            }
            OperationEnabled if self.moving_to_target => {
                let vmax = p.motion.velocity.min(p.max_velocity).max(0.0);
                let (pos, vel, done) = trapezoid(
                    self.demand,
                    self.velocity,
                    self.target,
                    vmax,
                    p.motion.acceleration,
                    p.motion.deceleration,
                    dt,
                );
                self.demand = pos;
                self.velocity = vel;
                if done {
                    self.moving_to_target = false;
                    if let Some(next) = self.buffered.take() {
                        self.accept(next, now);
                        if self.controlword & 0x0010 == 0 {
                            self.ack = false;
                        }
                    }
                }
            }
            QuickStopActive | FaultReactionActive => {
                self.velocity = toward_stop(self.velocity, p.motion.quick_stop_deceleration, dt);
                self.demand += self.velocity * dt;
                if self.velocity == 0.0 {
                    if self.state == FaultReactionActive {
                        self.state = Fault;
                        self.disable();
                    } else if matches!(p.quick_stop_option, 1 | 2) {
                        self.state = SwitchOnDisabled;
                        self.disable();
                    } else {
                        self.target = self.demand;
                        self.moving_to_target = false;
                    }
                }
            }
            _ => {
                self.velocity = 0.0;
            }
        }
        if !self.stalled {
            let lag = self.velocity * p.lag.as_secs_f64();
            self.actual = self.demand - lag;
        }
        // Following error monitoring.
        let err = (self.demand - self.actual).abs();
        let over = p.following_window != u32::MAX && err > f64::from(p.following_window);
        if over && self.state == OperationEnabled {
            self.following_error = true;
            let since = *self.following_since.get_or_insert(now);
            if now.saturating_sub(since) >= p.following_timeout {
                event = self.fault(error_code::FOLLOWING_ERROR);
            }
        } else {
            self.following_error = false;
            self.following_since = None;
        }
        // Target reached: inside the window for the window time, with no set-point pending.
        if self.state == OperationEnabled && self.pending.is_none() && !self.moving_to_target {
            let inside = p.position_window == u32::MAX
                || (self.actual - self.target).abs() <= f64::from(p.position_window);
            if inside {
                let since = *self.in_window_since.get_or_insert(now);
                if now.saturating_sub(since) >= p.position_window_time {
                    self.target_reached = true;
                }
            } else {
                self.in_window_since = None;
                self.target_reached = false;
            }
        }
        event
    }
}

fn toward_stop(v: f64, dec: f64, dt: f64) -> f64 {
    let dv = dec.max(1.0) * dt;
    if v.abs() <= dv {
        0.0
    } else {
        v - dv * v.signum()
    }
}

/// One step of a trapezoidal profile towards `target`: accelerate at `acc` up to `vmax`,
/// brake at `dec` so as to stop on the target. Returns (position, velocity, arrived).
pub fn trapezoid(
    pos: f64,
    vel: f64,
    target: f64,
    vmax: f64,
    acc: f64,
    dec: f64,
    dt: f64,
) -> (f64, f64, bool) {
    let d = target - pos;
    if d == 0.0 && vel == 0.0 {
        return (target, 0.0, true);
    }
    if dt <= 0.0 {
        return (pos, vel, false);
    }
    let (acc, dec) = (acc.max(1.0), dec.max(1.0));
    let dir = if d != 0.0 { d.signum() } else { -vel.signum() };
    if vel * dir < 0.0 {
        // Moving away from the target: brake first.
        let v = toward_stop(vel, dec, dt);
        return (pos + v * dt, v, false);
    }
    let s = vel.abs();
    let up = if s < vmax {
        (s + acc * dt).min(vmax)
    } else {
        (s - dec * dt).max(vmax)
    };
    let allowed = (2.0 * dec * d.abs()).sqrt();
    let s_new = up.min(allowed);
    if s_new * dt >= d.abs() {
        (target, 0.0, true)
    } else {
        let v = dir * s_new;
        (pos + v * dt, v, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        Params {
            motion: Motion {
                velocity: 10_000.0,
                acceleration: 20_000.0,
                deceleration: 20_000.0,
                quick_stop_deceleration: 100_000.0,
            },
            max_velocity: 1e9,
            soft_limits: (-50_000, 50_000),
            position_window: 10,
            position_window_time: Duration::from_millis(10),
            following_window: 5_000,
            following_timeout: Duration::from_millis(20),
            quick_stop_option: 2,
            mode: 1,
            lag: Duration::from_millis(1),
        }
    }

    const MS: fn(u64) -> Duration = Duration::from_millis;

    fn enabled() -> Drive {
        let p = params();
        let mut d = Drive::new(0, MS(2));
        for cw in [0x06, 0x07, 0x0F] {
            d.write_controlword(cw, MS(0), &p);
        }
        assert_eq!(d.state(), PowerState::OperationEnabled);
        d
    }

    fn run(d: &mut Drive, from: u64, to: u64, p: &Params) -> Vec<DriveEvent> {
        (from..=to).filter_map(|t| d.step(MS(t), p)).collect()
    }

    #[test]
    fn statusword_per_state() {
        let p = params();
        let mut d = Drive::new(0, MS(2));
        assert_eq!(d.statusword(1) & !0x0400, 0x0240);
        d.write_controlword(0x06, MS(0), &p);
        assert_eq!(d.statusword(1) & !0x0400, 0x0231);
        d.write_controlword(0x07, MS(0), &p);
        assert_eq!(d.statusword(1) & !0x0400, 0x0233);
        d.write_controlword(0x0F, MS(0), &p);
        assert_eq!(d.statusword(1), 0x0637);
        d.write_controlword(0x02, MS(0), &p);
        assert_eq!(d.state(), PowerState::QuickStopActive);
        assert_eq!(d.statusword(1) & 0x6F, 0x07);
        d.step(MS(1), &p);
        assert_eq!(
            d.state(),
            PowerState::SwitchOnDisabled,
            "option 2 ends disabled"
        );
    }

    #[test]
    fn set_point_handshake_and_profile() {
        let p = params();
        let mut d = enabled();
        d.write_controlword(0x2F, MS(0), &p);
        d.write_controlword(0x3F, MS(0), &p);
        d.latch_target(10_000);
        // Before the set-point is processed, bit 10 still shows the old "reached".
        assert_eq!(d.statusword(1) & 0x1400, 0x0400);
        d.step(MS(1), &p);
        assert_eq!(d.statusword(1) & 0x1400, 0x0400);
        d.step(MS(2), &p);
        assert_eq!(d.statusword(1) & 0x1400, 0x1000, "acknowledged, moving");
        d.write_controlword(0x2F, MS(2), &p);
        assert_eq!(d.statusword(1) & 0x1000, 0);
        // 10 000 counts at 10 000 c/s, 20 000 c/s²: 0.5 s ramps + 0.5 s cruise = 1.5 s.
        run(&mut d, 3, 1490, &p);
        assert_eq!(d.statusword(1) & 0x0400, 0);
        run(&mut d, 1491, 1530, &p);
        assert_eq!(d.statusword(1) & 0x0400, 0x0400);
        assert_eq!(d.position_actual(), 10_000);
    }

    #[test]
    fn limits_are_clamped_and_flagged() {
        let p = params();
        let mut d = enabled();
        d.write_controlword(0x2F, MS(0), &p);
        d.write_controlword(0x3F, MS(0), &p);
        d.latch_target(80_000);
        run(&mut d, 1, 10_000, &p);
        assert_eq!(d.position_actual(), 50_000);
        assert_ne!(d.statusword(1) & 0x0800, 0);
    }

    #[test]
    fn stall_gives_following_error_fault() {
        let p = params();
        let mut d = enabled();
        d.write_controlword(0x2F, MS(0), &p);
        d.write_controlword(0x3F, MS(0), &p);
        d.latch_target(40_000);
        run(&mut d, 1, 200, &p);
        d.set_stalled(true);
        let ev = run(&mut d, 201, 3000, &p);
        assert_eq!(ev, vec![DriveEvent::Fault(error_code::FOLLOWING_ERROR)]);
        assert_eq!(d.state(), PowerState::Fault);
        assert_eq!(d.statusword(1) & 0x4F, 0x08);
        assert_eq!(d.error_code(), 0x8611);
        // Fault reset needs a rising edge of bit 7.
        assert_eq!(
            d.write_controlword(0x80, MS(3001), &p),
            Some(DriveEvent::FaultCleared)
        );
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
        // The stall persists: enabled again and moved, the drive faults again.
        d.write_controlword(0x06, MS(3002), &p);
        d.write_controlword(0x07, MS(3002), &p);
        d.write_controlword(0x0F, MS(3002), &p);
        assert_eq!(d.state(), PowerState::OperationEnabled);
        d.write_controlword(0x2F, MS(3003), &p);
        d.write_controlword(0x3F, MS(3003), &p);
        d.latch_target(80_000);
        let ev = run(&mut d, 3004, 6000, &p);
        assert_eq!(ev, vec![DriveEvent::Fault(error_code::FOLLOWING_ERROR)]);
    }

    #[test]
    fn fault_reset_on_rising_edge() {
        let p = params();
        let mut d = enabled();
        d.fault(0x5000);
        run(&mut d, 1, 5, &p);
        assert_eq!(d.state(), PowerState::Fault);
        d.write_controlword(0x00, MS(6), &p);
        assert_eq!(d.state(), PowerState::Fault);
        assert_eq!(
            d.write_controlword(0x80, MS(6), &p),
            Some(DriveEvent::FaultCleared)
        );
        assert_eq!(d.state(), PowerState::SwitchOnDisabled);
    }

    #[test]
    fn trapezoid_reaches_target_exactly() {
        let (mut pos, mut vel) = (0.0, 0.0);
        let mut peak: f64 = 0.0;
        for _ in 0..100_000 {
            let (p, v, done) = trapezoid(pos, vel, -1234.5, 500.0, 1000.0, 2000.0, 0.001);
            pos = p;
            vel = v;
            peak = peak.max(v.abs());
            if done {
                break;
            }
        }
        assert_eq!((pos, vel), (-1234.5, 0.0));
        assert!(peak <= 500.0 + 1e-9);
    }
}
