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

impl ShaftId {
    /// All three, in the order of the angles (β, γ, θ).
    pub const ALL: [ShaftId; 3] = [Self::InsAzimuth, Self::StarAzimuth, Self::StarPitch];

    /// The shaft's name as configurations and records write it (its serde name), e.g.
    /// `star_pitch`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::InsAzimuth => "ins_azimuth",
            Self::StarAzimuth => "star_azimuth",
            Self::StarPitch => "star_pitch",
        }
    }

    /// The shaft's place in (β, γ, θ) arrays.
    pub fn index(self) -> usize {
        match self {
            Self::InsAzimuth => 0,
            Self::StarAzimuth => 1,
            Self::StarPitch => 2,
        }
    }
}

/// A shaft name that is none of `ins_azimuth`, `star_azimuth`, `star_pitch`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnknownShaft(pub String);

impl std::fmt::Display for UnknownShaft {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "unknown shaft `{}`: use ins_azimuth, star_azimuth or star_pitch",
            self.0
        )
    }
}

impl std::error::Error for UnknownShaft {}

impl std::str::FromStr for ShaftId {
    type Err = UnknownShaft;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|id| id.as_str() == s)
            .ok_or_else(|| UnknownShaft(s.to_string()))
    }
}

impl std::fmt::Display for ShaftId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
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
