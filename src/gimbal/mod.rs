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

use axis::Axis;

use crate::canopen::master::Master;

/// The three shafts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AxisId {
    /// INS azimuth β.
    InsAzimuth,
    /// Star-sensor azimuth γ.
    StarAzimuth,
    /// Star-sensor pitch θ.
    StarPitch,
}

impl AxisId {
    /// All axes.
    pub const ALL: [AxisId; 3] = [Self::InsAzimuth, Self::StarAzimuth, Self::StarPitch];
}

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
}

impl Default for GimbalConfig {
    fn default() -> Self {
        Self {
            ins_azimuth: AxisConfig::ins_azimuth(),
            star_azimuth: AxisConfig::star_azimuth(),
            star_pitch: AxisConfig::star_pitch(),
            park_deg: [0.0; 3],
        }
    }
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

fn index(id: AxisId) -> usize {
    match id {
        AxisId::InsAzimuth => 0,
        AxisId::StarAzimuth => 1,
        AxisId::StarPitch => 2,
    }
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
        for a in &mut g.axes {
            a.enable().await?;
        }
        Ok(g)
    }

    /// Change the failure policy.
    pub fn set_procedure(&mut self, p: Procedure) {
        self.procedure = p;
    }

    /// One axis.
    pub fn axis(&self, id: AxisId) -> &Axis {
        &self.axes[index(id)]
    }

    /// One axis, mutable.
    pub fn axis_mut(&mut self, id: AxisId) -> &mut Axis {
        &mut self.axes[index(id)]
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
    pub async fn move_axis(&mut self, id: AxisId, deg: f64) -> Result<MoveReport, AxisError> {
        let r = self.move_once(id, deg).await;
        match r {
            Err(AxisError::OutOfLimits { .. }) => r,
            Err(AxisError::Fault { .. }) if self.procedure.retry_after_fault => {
                tracing::warn!(?id, "drive fault during move: reset and retry once");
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

    async fn move_once(&mut self, id: AxisId, deg: f64) -> Result<MoveReport, AxisError> {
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
        let targets = sweep_targets(from, to, step);
        for &t in &targets {
            self.axis(AxisId::StarPitch).check_target(t)?;
        }
        let mut out = Vec::with_capacity(targets.len());
        for t in targets {
            out.push(self.move_axis(AxisId::StarPitch, t).await?);
        }
        Ok(out)
    }

    /// Rotate an azimuth axis `turns` full turns in `rotation`, stopping every `step` degrees,
    /// starting from its present position.
    pub async fn azimuth_turns(
        &mut self,
        id: AxisId,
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
        let targets: Vec<f64> = sweep_targets(0.0, total, step)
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
        for (i, id) in AxisId::ALL.into_iter().enumerate() {
            out.push(self.move_axis(id, self.park_deg[i]).await?);
        }
        Ok(out)
    }
}

/// `from`, `from ± step`, …, `to` (the last step may be shorter). A zero or non-finite step
/// gives just the two ends.
pub fn sweep_targets(from: f64, to: f64, step: f64) -> Vec<f64> {
    let span = to - from;
    if !step.is_finite() || step == 0.0 || span == 0.0 {
        return if span == 0.0 {
            vec![from]
        } else {
            vec![from, to]
        };
    }
    let n = (span.abs() / step.abs() - 1e-9).ceil() as usize;
    let s = step.abs() * span.signum();
    (0..n)
        .map(|k| from + s * k as f64)
        .chain(std::iter::once(to))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweeps() {
        let t = sweep_targets(-80.0, 80.0, 10.0);
        assert_eq!(t.len(), 17);
        assert_eq!((t[0], t[8], t[16]), (-80.0, 0.0, 80.0));
        assert_eq!(sweep_targets(0.0, 25.0, 10.0), vec![0.0, 10.0, 20.0, 25.0]);
        assert_eq!(sweep_targets(10.0, 0.0, 5.0), vec![10.0, 5.0, 0.0]);
        assert_eq!(sweep_targets(1.0, 1.0, 5.0), vec![1.0]);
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
