//! The gimbal: three CiA 402 axes (INS azimuth, star-sensor azimuth, star-sensor pitch) and
//! the bench procedures on them (moves that wait until settled, pitch sweeps, azimuth turns,
//! park, quick stop).
//!
//! Failure policy: an SDO timeout is retried by the master; a drive fault during a procedure
//! is reset and the move retried once when [`Procedure::retry_after_fault`] allows it;
//! anything else (heartbeat loss, a second fault, a following error, a timeout) quick-stops
//! every axis that still answers and returns the error. Nothing waits without a bound.

pub mod axis;

pub use axis::{AxisConfig, AxisError, AxisStatus, LimitSource, MoveReport};

use std::time::Duration;

use axis::Axis;

use crate::canopen::master::Master;

/// The three shafts: one identifier for the simulator, the drivers, the procedure and the
/// records (`ins_azimuth`, `star_azimuth`, `star_pitch`).
pub use shaftcal_sim::bench::ShaftId;

/// Sense of an azimuth rotation, seen from above (azimuth angles grow clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rotation {
    /// Clockwise: increasing azimuth.
    Clockwise,
    /// Counter-clockwise: decreasing azimuth.
    CounterClockwise,
}

/// Gimbal configuration.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GimbalConfig {
    /// INS azimuth axis.
    pub ins_azimuth: AxisConfig,
    /// Star-sensor azimuth axis.
    pub star_azimuth: AxisConfig,
    /// Star-sensor pitch axis.
    pub star_pitch: AxisConfig,
    /// Park angles (INS azimuth, star azimuth, star pitch), degrees.
    pub park_deg: [f64; 3],
    /// Every target the run will command (INS azimuth, star azimuth, star pitch), degrees:
    /// checked against the drives' own limits (0x607D) right after connect, before anything is
    /// enabled. Empty: nothing to check.
    #[serde(default)]
    pub plan_deg: [Vec<f64>; 3],
}

impl Default for GimbalConfig {
    fn default() -> Self {
        Self {
            ins_azimuth: AxisConfig::ins_azimuth(),
            star_azimuth: AxisConfig::star_azimuth(),
            star_pitch: AxisConfig::star_pitch(),
            park_deg: [0.0; 3],
            plan_deg: Default::default(),
        }
    }
}

/// How long [`Gimbal::teardown`] may take at most.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TeardownBounds {
    /// The whole park (all three axes, one after the other).
    pub park: Duration,
}

impl Default for TeardownBounds {
    fn default() -> Self {
        Self {
            park: Duration::from_secs(120),
        }
    }
}

/// What [`Gimbal::teardown`] did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TeardownReport {
    /// Every axis parked.
    pub parked: bool,
    /// What went wrong (each with what was done instead).
    pub problems: Vec<String>,
}

/// Procedure options.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Procedure {
    /// On a drive fault, reset it, re-enable and retry the move once.
    pub retry_after_fault: bool,
}

impl Default for Procedure {
    fn default() -> Self {
        Self {
            retry_after_fault: true,
        }
    }
}

/// The three axes.
#[derive(Debug)]
pub struct Gimbal {
    axes: [Axis; 3],
    park_deg: [f64; 3],
    procedure: Procedure,
}

impl Gimbal {
    /// Connect the three axes (see [`Axis::connect`]) and enable them.
    pub async fn connect(master: &Master, cfg: GimbalConfig) -> Result<Self, AxisError> {
        let ins = Axis::connect(master, cfg.ins_azimuth).await?;
        let star = Axis::connect(master, cfg.star_azimuth).await?;
        let pitch = Axis::connect(master, cfg.star_pitch).await?;
        let mut g = Self {
            axes: [ins, star, pitch],
            park_deg: cfg.park_deg,
            procedure: Procedure::default(),
        };
        g.check_plan(&cfg.plan_deg)?;
        for a in &mut g.axes {
            a.enable().await?;
        }
        Ok(g)
    }

    /// Check every planned target (and the park angles) against the configured and the drives'
    /// own limits (0x607D as read at connect): a plan that cannot be completed is refused before
    /// the first move.
    pub fn check_plan(&self, plan: &[Vec<f64>; 3]) -> Result<(), AxisError> {
        for (i, targets) in plan.iter().enumerate() {
            let a = &self.axes[i];
            for &t in targets.iter().chain(std::iter::once(&self.park_deg[i])) {
                match a.check_target(t) {
                    Err(AxisError::OutOfLimits {
                        limit: LimitSource::Drive,
                        min_deg,
                        max_deg,
                        ..
                    }) => {
                        return Err(AxisError::PlanOutsideDriveLimits {
                            axis: a.config().name.clone(),
                            target_deg: t,
                            min_deg,
                            max_deg,
                        });
                    }
                    Err(e) => return Err(e),
                    Ok(_) => {}
                }
            }
        }
        Ok(())
    }

    /// Teardown in bounded time: quick stop every enabled axis (each bounded by its transition
    /// timeout), re-enable and park them within `bounds.park` in all, then disable every axis,
    /// always, whatever happened before. A park that does not settle in time is abandoned: the
    /// axis is disabled where it stands and the report says so.
    pub async fn teardown(&mut self, bounds: TeardownBounds) -> TeardownReport {
        let mut report = TeardownReport {
            parked: true,
            problems: Vec::new(),
        };
        self.quick_stop_all().await;
        let deadline = tokio::time::Instant::now() + bounds.park;
        for (i, id) in ShaftId::ALL.into_iter().enumerate() {
            let park = self.park_deg[i];
            let a = self.axis_mut(id);
            let name = a.config().name.clone();
            let step = async {
                a.enable().await?;
                a.move_to(park).await
            };
            match tokio::time::timeout_at(deadline, step).await {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => {
                    report.parked = false;
                    report
                        .problems
                        .push(format!("park {name}: {e}; disabled where it stands"));
                }
                Err(_) => {
                    report.parked = false;
                    report.problems.push(format!(
                        "park {name}: not settled within the teardown bound of {:?}; disabled where it stands",
                        bounds.park
                    ));
                }
            }
        }
        for id in ShaftId::ALL {
            let a = self.axis_mut(id);
            if let Err(e) = a.disable().await {
                report
                    .problems
                    .push(format!("disable {}: {e}", a.config().name));
            }
        }
        report
    }

    /// Change the failure policy.
    pub fn set_procedure(&mut self, p: Procedure) {
        self.procedure = p;
    }

    /// One axis.
    pub fn axis(&self, id: ShaftId) -> &Axis {
        &self.axes[id.index()]
    }

    /// One axis, mutable.
    pub fn axis_mut(&mut self, id: ShaftId) -> &mut Axis {
        &mut self.axes[id.index()]
    }

    /// Status of every axis.
    pub fn status(&self) -> Vec<AxisStatus> {
        self.axes.iter().map(Axis::status).collect()
    }

    /// Quick-stop every axis that is enabled; errors are logged, not returned, because this is
    /// the reaction to another error.
    pub async fn quick_stop_all(&mut self) {
        for a in &mut self.axes {
            let st = a.status();
            // Nothing goes to a drive whose heartbeat is lost (it would only time out).
            if st.state == Some(crate::canopen::cia402::State::OperationEnabled)
                && !st.heartbeat_lost
                && let Err(e) = a.quick_stop().await
            {
                tracing::error!(axis = %a.config().name, %e, "quick stop failed");
            }
        }
    }

    /// Move one axis and wait until settled, with the failure policy.
    pub async fn move_axis(&mut self, id: ShaftId, deg: f64) -> Result<MoveReport, AxisError> {
        let r = self.move_once(id, deg).await;
        match r {
            Err(AxisError::OutOfLimits { .. }) => r,
            Err(AxisError::Fault { .. }) if self.procedure.retry_after_fault => {
                tracing::warn!(axis = %id, "drive fault during move: reset and retry once");
                let a = self.axis_mut(id);
                let retry = async {
                    a.fault_reset().await?;
                    a.enable().await?;
                    a.move_to(deg).await
                }
                .await;
                if retry.is_err() {
                    self.quick_stop_all().await;
                }
                retry
            }
            Err(e) => {
                self.quick_stop_all().await;
                Err(e)
            }
            ok => ok,
        }
    }

    async fn move_once(&mut self, id: ShaftId, deg: f64) -> Result<MoveReport, AxisError> {
        self.axis_mut(id).move_to(deg).await
    }

    /// Pitch sweep from `from` to `to` in steps of `step` degrees (both ends included), for
    /// example −80 → +80 by 10. Every target is checked before the first move.
    pub async fn pitch_sweep(
        &mut self,
        from: f64,
        to: f64,
        step: f64,
    ) -> Result<Vec<MoveReport>, AxisError> {
        let targets = sweep_targets(from, to, step)?;
        for &t in &targets {
            self.axis(ShaftId::StarPitch).check_target(t)?;
        }
        let mut out = Vec::with_capacity(targets.len());
        for t in targets {
            out.push(self.move_axis(ShaftId::StarPitch, t).await?);
        }
        Ok(out)
    }

    /// Rotate an azimuth axis `turns` full turns in `rotation`, stopping every `step` degrees,
    /// starting from its present position.
    pub async fn azimuth_turns(
        &mut self,
        id: ShaftId,
        rotation: Rotation,
        turns: u32,
        step: f64,
    ) -> Result<Vec<MoveReport>, AxisError> {
        let start = self.axis(id).status().position_deg.unwrap_or(0.0);
        let sign = match rotation {
            Rotation::Clockwise => 1.0,
            Rotation::CounterClockwise => -1.0,
        };
        let total = 360.0 * f64::from(turns);
        let targets: Vec<f64> = sweep_targets(0.0, total, step)?
            .into_iter()
            .skip(1)
            .map(|d| start + sign * d)
            .collect();
        for &t in &targets {
            self.axis(id).check_target(t)?;
        }
        let mut out = Vec::with_capacity(targets.len());
        for t in targets {
            out.push(self.move_axis(id, t).await?);
        }
        Ok(out)
    }

    /// Move every axis to its park angle.
    pub async fn park(&mut self) -> Result<Vec<MoveReport>, AxisError> {
        let mut out = Vec::new();
        for (i, id) in ShaftId::ALL.into_iter().enumerate() {
            out.push(self.move_axis(id, self.park_deg[i]).await?);
        }
        Ok(out)
    }
}

/// The most positions a sweep may have.
pub const MAX_SWEEP_POSITIONS: usize = 10_000;
/// The finest sweep step, degrees (well below any encoder's resolution of a shaft).
pub const MIN_SWEEP_STEP_DEG: f64 = 1e-4;

/// A sweep that cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A bound or the step is NaN or infinite.
    #[error("the sweep {from}° … {to}° by {step}° needs finite numbers")]
    NotFinite {
        /// From.
        from: f64,
        /// To.
        to: f64,
        /// Step.
        step: f64,
    },
    /// The step is not positive or finer than [`MIN_SWEEP_STEP_DEG`].
    #[error("a sweep step of {step}° is not possible: give a step ≥ {MIN_SWEEP_STEP_DEG}°")]
    Step {
        /// Step.
        step: f64,
    },
    /// More than [`MAX_SWEEP_POSITIONS`] positions.
    #[error(
        "the sweep {from}° … {to}° by {step}° has {positions:.0} positions, at most {MAX_SWEEP_POSITIONS}: use a larger step"
    )]
    TooManyPositions {
        /// From.
        from: f64,
        /// To.
        to: f64,
        /// Step.
        step: f64,
        /// How many it would have.
        positions: f64,
    },
}

/// `from`, `from ± step`, …, `to` (the last step may be shorter). The numbers must be finite,
/// the step positive and not finer than [`MIN_SWEEP_STEP_DEG`], and the sweep at most
/// [`MAX_SWEEP_POSITIONS`] long.
pub fn sweep_targets(from: f64, to: f64, step: f64) -> Result<Vec<f64>, SweepError> {
    if !(from.is_finite() && to.is_finite() && step.is_finite()) {
        return Err(SweepError::NotFinite { from, to, step });
    }
    if !(step >= MIN_SWEEP_STEP_DEG) {
        return Err(SweepError::Step { step });
    }
    let span = to - from;
    if span == 0.0 {
        return Ok(vec![from]);
    }
    let positions = (span.abs() / step - 1e-9).ceil() + 1.0;
    if !(positions <= MAX_SWEEP_POSITIONS as f64) {
        return Err(SweepError::TooManyPositions {
            from,
            to,
            step,
            positions,
        });
    }
    let n = positions as usize - 1;
    let s = step * span.signum();
    Ok((0..n)
        .map(|k| from + s * k as f64)
        .chain(std::iter::once(to))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweeps() {
        let t = sweep_targets(-80.0, 80.0, 10.0).unwrap();
        assert_eq!(t.len(), 17);
        assert_eq!((t[0], t[8], t[16]), (-80.0, 0.0, 80.0));
        assert_eq!(
            sweep_targets(0.0, 25.0, 10.0).unwrap(),
            vec![0.0, 10.0, 20.0, 25.0]
        );
        assert_eq!(sweep_targets(10.0, 0.0, 5.0).unwrap(), vec![10.0, 5.0, 0.0]);
        assert_eq!(sweep_targets(1.0, 1.0, 5.0).unwrap(), vec![1.0]);
    }

    /// `sweep --step 1e-300` panicked, `1e-9` aborted, `inf` was accepted (issue 12).
    #[test]
    fn hostile_steps_are_refused() {
        for step in [1e-300, 1e-9, 0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(sweep_targets(-80.0, 80.0, step).is_err(), "{step}");
        }
        assert!(matches!(
            sweep_targets(-80.0, 80.0, 1e-3),
            Err(SweepError::TooManyPositions { .. })
        ));
        assert!(sweep_targets(f64::NEG_INFINITY, 80.0, 1.0).is_err());
        assert_eq!(sweep_targets(0.0, 0.5, 1e-4).unwrap().len(), 5_001);
    }

    #[test]
    fn units() {
        let c = AxisConfig::star_pitch();
        assert_eq!(c.to_counts(80.0), Some(233_017));
        assert_eq!(c.to_counts(-80.0), Some(-233_017));
        assert!((c.to_degrees(233_017) - 80.0).abs() < 360.0 / f64::from(1 << 20));
        let mut r = c.clone();
        r.direction = -1;
        r.gear_ratio = 2.0;
        r.zero_offset_deg = 10.0;
        assert_eq!(r.to_counts(10.0), Some(0));
        assert_eq!(r.to_counts(100.0), Some(-524_288));
        assert!((r.to_degrees(-524_288) - 100.0).abs() < 1e-9);
        assert_eq!(c.to_counts(1e9), None);
    }
}
