//! The motion side of the bench over the drive guard: moves, and each move's axis status into the
//! log.

use std::sync::Arc;
use std::time::Duration;

use shaftcal_sim::bench::ShaftId;
use tokio::sync::Mutex;

use super::guard::{DriveError, DriveGuard};

use crate::procedure::bench::BenchError;
use crate::record::Channel;
use crate::record::messages::{AxisStatus, FrameTransform};
use crate::simbench::hil::Motion;

/// Moves through the guard.
pub struct GimbalMotion {
    drives: Arc<Mutex<DriveGuard>>,
    status: Channel<AxisStatus>,
    transforms: Channel<FrameTransform>,
    /// Total time of the moves.
    pub motion: Duration,
}

pub(crate) fn axis_id(shaft: ShaftId) -> ShaftId {
    match shaft {
        ShaftId::InsAzimuth => ShaftId::InsAzimuth,
        ShaftId::StarAzimuth => ShaftId::StarAzimuth,
        ShaftId::StarPitch => ShaftId::StarPitch,
    }
}

pub(crate) fn axis_key(shaft: ShaftId) -> &'static str {
    match shaft {
        ShaftId::InsAzimuth => "ins_azimuth",
        ShaftId::StarAzimuth => "star_azimuth",
        ShaftId::StarPitch => "star_pitch",
    }
}

impl GimbalMotion {
    /// Motion over `drives`, logging each move's status on `status` and the shaft's true and
    /// commanded frames on `transforms`.
    pub fn new(
        drives: Arc<Mutex<DriveGuard>>,
        status: Channel<AxisStatus>,
        transforms: Channel<FrameTransform>,
    ) -> Self {
        Self {
            drives,
            status,
            transforms,
            motion: Duration::ZERO,
        }
    }
}

fn bench_error(shaft: ShaftId, e: DriveError) -> BenchError {
    BenchError::Axis {
        axis: axis_key(shaft),
        kind: e.stop_kind(),
        source: Box::new(e),
    }
}

impl Motion for GimbalMotion {
    async fn move_to(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        let mut g = self.drives.lock().await;
        let r = g
            .move_axis(axis_id(shaft), deg)
            .await
            .map_err(|e| bench_error(shaft, e))?;
        self.motion += r.duration;
        let st = g
            .gimbal()
            .map(|g| g.axis(axis_id(shaft)).status())
            .ok_or_else(|| bench_error(shaft, DriveError::NotConnected))?;
        let _ = self.status.log(&AxisStatus {
            axis: axis_key(shaft).into(),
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
            if let Some(tf) = FrameTransform::shaft(axis_key(shaft), deg, commanded) {
                let _ = self.transforms.log(&tf);
            }
        }
        Ok(r.actual_deg)
    }
}
