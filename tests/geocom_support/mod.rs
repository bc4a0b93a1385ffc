//! The simulated theodolite the TCP tests serve: an identity unlike the default one, instrument
//! errors a two-face mean must remove, no noise, and a fixed target in view.

use nalgebra::Vector3;
use shaftcal::sim::geocom::{Identity, TheodoliteConfig};
use shaftcal::sim::model::rot::as_to_rad;
use shaftcal::sim::theodolite::InstrumentErrors;

/// The line of sight to the fixed target, in the station frame.
pub fn target() -> Vector3<f64> {
    Vector3::new(1.0, 0.2, -0.05).normalize()
}

/// A motorized instrument with collimation, tilting-axis and index errors, a tilted set-up and
/// a circle zero of 1°, noise-free, that turns and settles at once.
pub fn config() -> TheodoliteConfig {
    TheodoliteConfig {
        identity: Identity {
            name: "TS60".into(),
            serial: 880_123,
            firmware: [7, 1, 3],
            geocom: [1, 60, 2],
            ..Identity::default()
        },
        errors: InstrumentErrors {
            circle_zero: as_to_rad(3600.0),
            collimation: as_to_rad(12.0),
            tilt_axis: as_to_rad(-7.0),
            vertical_index: as_to_rad(-6.0),
            setup_tilt: [as_to_rad(20.0), as_to_rad(-15.0)],
            sigma: 0.0,
            sigma_incline: 0.0,
            ..InstrumentErrors::default()
        },
        settle_time: 0.0,
        slew_rate: 360f64.to_radians(),
        ..TheodoliteConfig::default()
    }
}
