//! Bench time of each action on real hardware: trapezoidal moves with the settle dwell, the
//! instruments' face-change, positioning and measuring times, the wire time of every GeoCOM
//! exchange at the configured baud rate, and the operator's set-up, re-level and adjustment
//! times.

use serde::Serialize;

use super::actions::{Action, Planned};
use super::wire;
use crate::config::{AxisConfig, BenchConfig, TheodoliteConfig};

/// Time of a trapezoidal (or, for short moves, triangular) profile over `dist_deg`, s.
pub fn trapezoid_s(dist_deg: f64, velocity: f64, accel: f64) -> f64 {
    let d = dist_deg.abs();
    if d == 0.0 {
        return 0.0;
    }
    let (v, a) = (velocity.max(1e-9), accel.max(1e-9));
    // Distance to reach full speed and brake again.
    if d >= v * v / a {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// A move of `axis` from `from` to `to` and its settling, s.
pub fn move_s(axis: &AxisConfig, from: f64, to: f64) -> f64 {
    trapezoid_s(to - from, axis.velocity_deg_s, axis.accel_deg_s2)
        + axis.settle_dwell_ms as f64 * 1e-3
}

/// One two-face measurement: two angle measurements, a face change, five exchanges on the wire, s.
pub fn two_face_s(t: &TheodoliteConfig) -> f64 {
    2.0 * t.measure_s + t.face_change_s + wire::two_face_wire_s(t)
}

/// The duration of an action on the configured bench, s.
pub fn duration_s(cfg: &BenchConfig, p: &Planned) -> f64 {
    let theodolite = |name: &str| cfg.theodolites.get(name);
    let bt = &cfg.bench_time;
    match &p.action {
        Action::Move {
            shaft,
            from_deg,
            to_deg,
        } => {
            let axes = cfg.axes.iter();
            move_s(axes[shaft.index()].1, *from_deg, *to_deg)
        }
        Action::SetUp { .. } => bt.setup_s,
        Action::Point { instrument, .. } => theodolite(instrument).map_or(0.0, |t| t.positioning_s),
        Action::Sight {
            instrument, sets, ..
        } => {
            let per_set = theodolite(instrument).map_or(0.0, two_face_s);
            f64::from(*sets) * per_set + f64::from(sets.saturating_sub(1)) * bt.relevel_s
        }
        Action::AdjustIns => bt.adjust_ins_s,
    }
}

/// What the bench time of a step is spent on, s.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Breakdown {
    /// Shaft moves and settling.
    pub motion_s: f64,
    /// Operator: set-ups, re-levelling, INS adjustment.
    pub operator_s: f64,
    /// Instrument positioning onto another target.
    pub pointing_s: f64,
    /// Measuring and face changes (motor and compensator time).
    pub measuring_s: f64,
    /// GeoCOM bytes on the wire.
    pub wire_s: f64,
}

impl Breakdown {
    /// The sum.
    pub fn total_s(&self) -> f64 {
        self.motion_s + self.operator_s + self.pointing_s + self.measuring_s + self.wire_s
    }

    /// Add an action's time to its categories.
    pub fn add(&mut self, cfg: &BenchConfig, p: &Planned) {
        let d = duration_s(cfg, p);
        match &p.action {
            Action::Move { .. } => self.motion_s += d,
            Action::SetUp { .. } | Action::AdjustIns => self.operator_s += d,
            Action::Point { .. } => self.pointing_s += d,
            Action::Sight {
                instrument, sets, ..
            } => {
                let relevel = f64::from(sets.saturating_sub(1)) * cfg.bench_time.relevel_s;
                let wire = cfg
                    .theodolites
                    .get(instrument)
                    .map_or(0.0, |t| f64::from(*sets) * wire::two_face_wire_s(t));
                self.operator_s += relevel;
                self.wire_s += wire;
                self.measuring_s += d - relevel - wire;
            }
        }
    }
}

/// The configuration whose plan times the simulated bench (`backend = "sim"`): motion runs
/// `sim.time_scale` times faster and the run shortens the settle dwell by the same factor (to no
/// less than 2 ms); the wire (emulated at the configured baud rate) is not scaled. By default the
/// simulated operator acts at once and the simulated instruments turn at their motor rate and
/// measure at once; with `sim.paced` both take the configured times, `time_scale` times faster.
/// `None` without a `[sim]` table.
pub fn as_simulated(cfg: &BenchConfig) -> Option<BenchConfig> {
    let sim = cfg.sim.as_ref()?;
    let scale = sim.time_scale.max(1.0);
    let device = shaftcal_sim::geocom::TheodoliteConfig::default();
    let mut c = cfg.clone();
    let bt = &mut c.bench_time;
    for s in [&mut bt.setup_s, &mut bt.relevel_s, &mut bt.adjust_ins_s] {
        *s = if sim.paced { *s / scale } else { 0.0 };
    }
    for t in c.theodolites.values_mut() {
        if sim.paced {
            t.face_change_s /= scale;
            t.measure_s /= scale;
            t.positioning_s /= scale;
        } else {
            // A face change turns both circles by 180° at the slew rate, then settles.
            t.face_change_s =
                (std::f64::consts::PI / device.slew_rate.max(1e-9) + device.settle_time) / scale;
            t.measure_s = device.measure_time / scale;
            // The simulated operator sets each station on its target at once.
            t.positioning_s = 0.0;
        }
    }
    for a in [
        &mut c.axes.ins_azimuth,
        &mut c.axes.star_azimuth,
        &mut c.axes.star_pitch,
    ] {
        a.velocity_deg_s *= scale;
        a.accel_deg_s2 *= scale * scale;
        a.settle_dwell_ms = sim.settle_dwell_ms(a.settle_dwell_ms);
    }
    Some(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_and_triangle() {
        // 360° at 30°/s with 60°/s²: 12 s cruising-equivalent plus 0.5 s for the ramps.
        assert!((trapezoid_s(360.0, 30.0, 60.0) - 12.5).abs() < 1e-12);
        // 10° never reaches 30°/s (it needs 15°): triangle, 2·sqrt(10/60).
        assert!((trapezoid_s(-10.0, 30.0, 60.0) - 2.0 * (10.0f64 / 60.0).sqrt()).abs() < 1e-12);
        // Continuous at the switch-over d = v²/a.
        let d = 15.0;
        assert!((trapezoid_s(d, 30.0, 60.0) - 2.0 * (d / 60.0f64).sqrt()).abs() < 1e-12);
        assert_eq!(trapezoid_s(0.0, 30.0, 60.0), 0.0);
    }
}
