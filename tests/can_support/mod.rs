//! Shared harness for the CAN integration tests: the simulated drives (shaftcal-sim, written
//! from the spec) on the root crate's in-memory bus, and test gimbal configurations.

#![allow(dead_code)]

use shaftcal::can::mem::MemBus;
use shaftcal::gimbal::{AxisConfig, GimbalConfig};
use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::{BusConfig, DriveControl};

/// Attach the simulated drives of `config` to `bus`.
pub fn attach_drives(bus: &MemBus, config: BusConfig, shafts: ShaftState) -> DriveControl {
    shaftcal::can::sim::serve(bus.port(), config, shafts).0
}

/// Fast profiles so sweeps take little (virtual or real) time.
pub fn fast(mut a: AxisConfig) -> AxisConfig {
    a.velocity_dps = 90.0;
    a.acceleration_dps2 = 360.0;
    a
}

/// The bench gimbal with fast profiles.
pub fn gimbal_config() -> GimbalConfig {
    GimbalConfig {
        ins_azimuth: fast(AxisConfig::ins_azimuth()),
        star_azimuth: fast(AxisConfig::star_azimuth()),
        star_pitch: fast(AxisConfig::star_pitch()),
        park_deg: [0.0; 3],
        plan_deg: Default::default(),
    }
}

/// Degrees of a true shaft angle.
pub fn deg(rad: f64) -> f64 {
    rad.to_degrees()
}

/// One encoder count at 2^20 counts per revolution, in degrees.
pub const COUNT_DEG: f64 = 360.0 / 1_048_576.0;
