//! Calibration estimators (docs/method/error-model.md §8, docs/method/bench-layout.md §3): the shaft-tilt fits the
//! calibration procedure runs on the recorded readings.

pub mod azimuth;
pub mod lsq;
pub mod pitch;

pub use azimuth::{AzimuthFit, AzimuthFitOptions, fit_azimuth_tilt};
pub use pitch::{PitchFit, fit_pitch_axis};

/// Why a fit could not be computed. Each variant says what to change in the sweep.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FitError {
    /// Two inputs that must pair up have different lengths.
    #[error("`{what}` has {got} entries but {expected} are needed (one per position)")]
    LengthMismatch {
        /// The input that does not match.
        what: &'static str,
        /// Its required length.
        expected: usize,
        /// Its length.
        got: usize,
    },
    /// Fewer readings than parameters.
    #[error(
        "{got} reading components for {needed} parameters: measure more positions or fit fewer harmonics"
    )]
    TooFewObservations {
        /// Parameters in the model.
        needed: usize,
        /// Reading components available.
        got: usize,
    },
    /// The positions do not separate the parameters.
    #[error(
        "the positions do not separate the parameters (condition number {cond:.3e}): use more, evenly spread positions, or fit fewer terms"
    )]
    Singular {
        /// The condition number of the design.
        cond: f64,
    },
    /// A reading is NaN or infinite.
    #[error("reading row {row} is not a finite number")]
    NonFinite {
        /// Row of the design.
        row: usize,
    },
    /// An input value is out of its domain.
    #[error("`{what}`: {why}")]
    BadInput {
        /// The input.
        what: String,
        /// What is wrong with it.
        why: String,
    },
}
