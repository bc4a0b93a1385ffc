//! The bench truth shared by the simulated devices: the shaft angles the simulated drives have
//! reached, which the simulated theodolites see.
//!
//! Contract between the simulated drives (writers) and the simulated instruments (readers):
//! angles are the *true* mechanical shaft angles in radians, in the conventions of
//! docs/method/error-model.md §1 (azimuth positive clockwise seen from above, pitch positive boresight up).

use std::sync::{Arc, Mutex, PoisonError};

/// One of the three shafts of the unit under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ShaftId {
    /// INS azimuth shaft, angle β.
    InsAzimuth,
    /// Star-sensor azimuth shaft, angle γ.
    StarAzimuth,
    /// Star-sensor pitch shaft, angle θ.
    StarPitch,
}

/// The true shaft angles, radians.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShaftAngles {
    /// INS azimuth β.
    pub beta: f64,
    /// Star azimuth γ.
    pub gamma: f64,
    /// Star pitch θ.
    pub theta: f64,
}

impl ShaftAngles {
    /// The angle of one shaft.
    pub fn get(&self, shaft: ShaftId) -> f64 {
        match shaft {
            ShaftId::InsAzimuth => self.beta,
            ShaftId::StarAzimuth => self.gamma,
            ShaftId::StarPitch => self.theta,
        }
    }

    /// Set the angle of one shaft.
    pub fn set(&mut self, shaft: ShaftId, angle: f64) {
        match shaft {
            ShaftId::InsAzimuth => self.beta = angle,
            ShaftId::StarAzimuth => self.gamma = angle,
            ShaftId::StarPitch => self.theta = angle,
        }
    }
}

/// A cheap, cloneable handle on the live shaft angles of one simulated bench.
#[derive(Debug, Clone, Default)]
pub struct ShaftState(Arc<Mutex<ShaftAngles>>);

impl ShaftState {
    /// A snapshot of all three angles.
    pub fn snapshot(&self) -> ShaftAngles {
        *self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Move one shaft (called by the simulated drive as its motion profile advances).
    pub fn set(&self, shaft: ShaftId, angle: f64) {
        self.0
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .set(shaft, angle);
    }
}
