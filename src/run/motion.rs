//! The motion side of the bench over the drive guard: moves, and each move's axis status into the
//! log.

use std::sync::Arc;
use std::time::Duration;

use shaftcal_sim::bench::ShaftId;
use tokio::sync::Mutex;

use super::guard::{DriveError, DriveGuard};
use super::link::InMotion;

use crate::hil::Motion;
use crate::procedure::bench::BenchError;
use crate::record::Channel;
use crate::record::messages::{AxisStatus, FrameTransform};

/// Moves through the guard.
pub struct GimbalMotion {
    drives: Arc<Mutex<DriveGuard>>,
    status: Channel<AxisStatus>,
    transforms: Channel<FrameTransform>,
    in_motion: InMotion,
    /// Total time of the moves.
    pub motion: Duration,
}

impl GimbalMotion {
    /// Motion over `drives`, logging each move's status on `status` and the shaft's true and
    /// commanded frames on `transforms`, marking the shaft it moves in `in_motion`.
    pub fn new(
        drives: Arc<Mutex<DriveGuard>>,
        status: Channel<AxisStatus>,
        transforms: Channel<FrameTransform>,
        in_motion: InMotion,
    ) -> Self {
        Self {
            drives,
            status,
            transforms,
            in_motion,
            motion: Duration::ZERO,
        }
    }
}

fn bench_error(shaft: ShaftId, e: DriveError) -> BenchError {
    BenchError::Axis {
        axis: shaft.as_str(),
        kind: e.stop_kind(),
        source: Box::new(e),
    }
}

impl Motion for GimbalMotion {
    async fn move_to(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        let mut g = self.drives.lock().await;
        let moving = self.in_motion.during(shaft);
        let r = g
            .move_axis(shaft, deg)
            .await
            .map_err(|e| bench_error(shaft, e))?;
        drop(moving);
        self.motion += r.duration;
        let st = g
            .gimbal()
            .map(|g| g.axis(shaft).status())
            .ok_or_else(|| bench_error(shaft, DriveError::NotConnected))?;
        let _ = self.status.log(&AxisStatus {
            axis: shaft.as_str().into(),
            actual_deg: r.actual_deg,
            target_deg: Some(r.target_deg),
            velocity_deg_s: None,
            statusword: r.statusword,
            state: st.state.map_or("unknown", |s| s.as_str()).into(),
            target_reached: r.statusword & 0x0400 != 0,
            fault: r.statusword & 0x0008 != 0,
            warning: r.statusword & 0x0080 != 0,
            internal_limit: r.statusword & 0x0800 != 0,
        });
        for (deg, commanded) in [(r.actual_deg, false), (r.target_deg, true)] {
            if let Some(tf) = FrameTransform::shaft(shaft.as_str(), deg, commanded) {
                let _ = self.transforms.log(&tf);
            }
        }
        Ok(r.actual_deg)
    }
}
