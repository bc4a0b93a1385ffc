//! Starting the simulated devices of a bench configuration: one simulated GeoCOM theodolite per
//! configured instrument on its own pseudo-terminal, and the three simulated CiA 402 drives
//! behind an emulated SLCAN adapter on another. Used by `shaftcal run` (backend "sim") and
//! `shaftcal sim serve`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use shaftcal_sim::bench::{ShaftId, ShaftState};
use shaftcal_sim::canopen::{BusConfig, DriveConfig, SlcanPtyHandle, serve_slcan_pty};
use shaftcal_sim::geocom::{Identity, PtyServer, TheodoliteConfig, serve_pty};

use super::world::World;
use crate::config::{AxisConfig, BenchConfig};

/// The running simulated devices.
pub struct SimDevices {
    /// The simulated world they share.
    pub world: Arc<Mutex<World>>,
    /// The true shaft angles.
    pub shafts: ShaftState,
    /// Theodolites by name.
    pub theodolites: BTreeMap<String, PtyServer>,
    /// The SLCAN adapter's pseudo-terminal.
    pub can_path: PathBuf,
    /// The drives.
    pub can: SlcanPtyHandle,
}

impl SimDevices {
    /// The paths other programs open, as `shaftcal sim serve` prints them.
    pub fn paths_json(&self) -> serde_json::Value {
        let t: serde_json::Map<String, serde_json::Value> = self
            .theodolites
            .iter()
            .map(|(k, v)| (k.clone(), v.path.display().to_string().into()))
            .collect();
        serde_json::json!({
            "theodolites": t,
            "can": { "slcan": self.can_path.display().to_string() },
        })
    }

    /// Stop every device task.
    pub fn stop(self) {
        for t in self.theodolites.into_values() {
            t.task.abort();
        }
        self.can.task.abort();
    }
}

/// Shaft counts per revolution of an axis (motor counts times gear ratio).
fn shaft_counts(a: &AxisConfig) -> f64 {
    f64::from(a.counts_per_rev) * a.gear_ratio
}

fn drive(shaft: ShaftId, a: &AxisConfig, name: &str, time_scale: f64, serial: u32) -> DriveConfig {
    let mut d = match shaft {
        ShaftId::InsAzimuth => DriveConfig::ins_azimuth(),
        ShaftId::StarAzimuth => DriveConfig::star_azimuth(),
        ShaftId::StarPitch => DriveConfig::star_pitch(),
    };
    let per_rev = shaft_counts(a);
    let per_deg = per_rev / 360.0;
    d.node_id = a.node_id;
    d.device_name = name.to_string();
    d.serial = serial;
    d.counts_per_rev = per_rev.round() as u32;
    d.direction = a.direction;
    d.zero_offset = a.zero_offset_counts as i32;
    // The drive's own software limits sit a degree outside the configured ones.
    d.soft_limits = (
        ((a.min_deg - 1.0) * per_deg) as i32,
        ((a.max_deg + 1.0) * per_deg) as i32,
    );
    d.max_velocity = 2.0 * a.velocity_deg_s * per_deg;
    d.profile_velocity = a.velocity_deg_s * per_deg;
    d.profile_acceleration = a.accel_deg_s2 * per_deg;
    d.following_window = (1.0 * per_deg) as u32;
    d.time_scale = time_scale;
    d
}

/// Start the simulated devices of `cfg`. Must be called inside a tokio runtime.
pub fn start(cfg: &BenchConfig) -> std::io::Result<SimDevices> {
    let sim = cfg.sim.clone().unwrap_or_default();
    let world = World::new(cfg);
    let shafts = ShaftState::default();
    let scale = sim.time_scale.max(1.0);
    let mut theodolites = BTreeMap::new();
    for (k, (name, t)) in cfg.theodolites.iter().enumerate() {
        let errors = world.instruments.get(name).cloned().unwrap_or_default();
        let base = TheodoliteConfig::default();
        let tc = TheodoliteConfig {
            identity: Identity {
                serial: 362_514 + k as u32,
                ..Identity::default()
            },
            motorized: true,
            crc_supported: true,
            errors,
            seed: sim.seed.wrapping_mul(1000) + k as u64,
            // Positioning and settling in simulated time, scaled like the drives.
            slew_rate: base.slew_rate * scale,
            settle_time: base.settle_time / scale,
            measure_time: base.measure_time / scale,
            wire_baud: Some(t.baud),
            ..base
        };
        theodolites.insert(name.clone(), serve_pty(tc, shafts.clone())?);
    }
    let a = &cfg.axes;
    let bus = BusConfig {
        drives: vec![
            drive(
                ShaftId::InsAzimuth,
                &a.ins_azimuth,
                "SimGimbal-INS-Azimuth",
                scale,
                0x5100_0001,
            ),
            drive(
                ShaftId::StarAzimuth,
                &a.star_azimuth,
                "SimGimbal-Star-Azimuth",
                scale,
                0x5100_0002,
            ),
            drive(
                ShaftId::StarPitch,
                &a.star_pitch,
                "SimGimbal-Star-Pitch",
                scale,
                0x5100_0003,
            ),
        ],
        tick_ms: 1.0,
    };
    let (can_path, can) = serve_slcan_pty(bus, shafts.clone())?;
    Ok(SimDevices {
        world: Arc::new(Mutex::new(world)),
        shafts,
        theodolites,
        can_path,
        can,
    })
}

/// The gimbal driver's configuration of an axis from the bench configuration.
pub fn gimbal_axis(name: &str, a: &AxisConfig) -> crate::gimbal::AxisConfig {
    let per_deg = shaft_counts(a) / 360.0;
    crate::gimbal::AxisConfig {
        name: name.to_string(),
        node_id: a.node_id,
        counts_per_rev: f64::from(a.counts_per_rev),
        gear_ratio: a.gear_ratio,
        direction: a.direction,
        zero_offset_deg: -(a.zero_offset_counts as f64) / per_deg * f64::from(a.direction),
        min_deg: Some(a.min_deg),
        max_deg: Some(a.max_deg),
        velocity_dps: a.velocity_deg_s,
        acceleration_dps2: a.accel_deg_s2,
        position_window_counts: ((a.settle_window_as / 3600.0) * per_deg).max(1.0) as u32,
        settle_window_deg: a.settle_window_as / 3600.0,
        settle_dwell_ms: a.settle_dwell_ms,
        ..crate::gimbal::AxisConfig::ins_azimuth()
    }
}

/// The gimbal configuration of a bench.
pub fn gimbal_config(cfg: &BenchConfig) -> crate::gimbal::GimbalConfig {
    let a = &cfg.axes;
    crate::gimbal::GimbalConfig {
        ins_azimuth: gimbal_axis("ins_azimuth", &a.ins_azimuth),
        star_azimuth: gimbal_axis("star_azimuth", &a.star_azimuth),
        star_pitch: gimbal_axis("star_pitch", &a.star_pitch),
        park_deg: [
            a.ins_azimuth.park_deg,
            a.star_azimuth.park_deg,
            a.star_pitch.park_deg,
        ],
        plan_deg: crate::config::validate::planned_targets(cfg),
    }
}
