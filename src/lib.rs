//! # shaftcal
//!
//! Hardware-in-the-loop test-bench driver for calibrating the shafts of a semi-platform INS/CNS
//! unit. See `README.md` for the operator's view and `docs/architecture.md` for the layout.
//!
//! * [`calibration`]: the shaft-tilt estimators of docs/method/error-model.md §8.
//! * [`model_eval`]: the JSON batch interface of the model (`shaftcal model eval`).
//! * [`budget`]: the error budget of the paper's section 5 and its Monte Carlo extension.
//! * [`plot`]: dependency-free SVG line plots and histograms for reports.
//! * [`results`]: every finished run in a database (SQLite or PostgreSQL), trends, bench health.

#![warn(missing_docs)]

pub use shaftcal_sim as sim;

pub mod budget;
pub mod calibration;
pub mod can;
pub mod canopen;
pub mod config;
pub mod geocom;
pub mod gimbal;
pub mod hil;
pub mod model_eval;
pub mod plan;
pub mod plot;
pub mod ports;
pub mod procedure;
pub mod record;
pub mod results;
pub mod run;
pub mod simbench;
