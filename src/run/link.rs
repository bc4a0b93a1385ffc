//! The drive-stop signal: resolves as soon as any drive's heartbeat times out, the CAN link
//! closes, or a drive that is not being moved reports a fault (EMCY). The run races every wait (a
//! move, a theodolite measuring, the operator being asked) against it, so a lost or faulted drive
//! stops the run wherever it is. (A fault of the drive being moved is that move's to handle: the
//! gimbal resets it and retries once, or the move fails.)

use std::sync::{Arc, Mutex, PoisonError};

use tokio::sync::watch;

use crate::canopen::NodeId;
use crate::canopen::emcy::Emcy;
use crate::canopen::master::{Master, NodeHealth};
use crate::gimbal::ShaftId;
use crate::procedure::bench::{BenchError, StopKind};

/// A lost link: which axis, and whether the transport closed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkLost {
    /// The axis.
    pub axis: String,
    /// The CAN transport closed (rather than the heartbeat timing out).
    pub closed: bool,
}

/// A drive that faulted while it was not being moved: it holds no torque any more.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "drive fault while the axis was not being moved: {emcy}; the run stopped and the other axes were quick-stopped. The faulted axis holds no torque: secure it, find the cause (the code's class above), then reset the drive and check the bench with `shaftcal check`"
)]
pub struct DriveFaulted {
    /// The axis.
    pub axis: ShaftId,
    /// The drive's emergency message.
    pub emcy: Emcy,
}

/// Why the drive watch stopped the run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DriveStop {
    /// A drive's heartbeat was lost or the CAN transport closed.
    Link(LinkLost),
    /// A drive not being moved faulted.
    Fault(DriveFaulted),
}

impl From<DriveStop> for BenchError {
    fn from(s: DriveStop) -> Self {
        match s {
            DriveStop::Link(l) => BenchError::LinkLost {
                axis: l.axis,
                closed: l.closed,
            },
            DriveStop::Fault(f) => BenchError::Axis {
                axis: f.axis.as_str(),
                kind: StopKind::DriveFault,
                source: Box::new(f),
            },
        }
    }
}

/// The shaft being moved, shared by the motion (which marks it) and the watch (which leaves a
/// fault of that drive to the move).
#[derive(Debug, Clone, Default)]
pub struct InMotion(Arc<Mutex<Option<ShaftId>>>);

impl InMotion {
    /// Mark `shaft` as moving until the returned mark is dropped (also when the move is
    /// cancelled).
    pub fn during(&self, shaft: ShaftId) -> MovingMark {
        *self.0.lock().unwrap_or_else(PoisonError::into_inner) = Some(shaft);
        MovingMark(self.clone())
    }

    /// The shaft being moved, if any.
    pub fn shaft(&self) -> Option<ShaftId> {
        *self.0.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// A shaft marked as moving; dropping it clears the mark.
#[derive(Debug)]
pub struct MovingMark(InMotion);

impl Drop for MovingMark {
    fn drop(&mut self) {
        *self.0.0.lock().unwrap_or_else(PoisonError::into_inner) = None;
    }
}

/// One watched drive.
#[derive(Debug)]
struct Watched {
    shaft: ShaftId,
    health: watch::Receiver<NodeHealth>,
    /// EMCYs counted so far (only a new one can stop the run).
    emcy_seen: u64,
}

/// Watches the health of a set of drives.
#[derive(Debug)]
pub struct LinkWatch {
    links: Vec<Watched>,
    in_motion: InMotion,
}

impl LinkWatch {
    /// Watch the drives of `nodes` on `master`; a fault of any of them stops the run.
    pub fn new(master: &Master, nodes: impl IntoIterator<Item = (ShaftId, NodeId)>) -> Self {
        Self::with_motion(master, nodes, InMotion::default())
    }

    /// Watch the drives of `nodes` on `master`, leaving a fault of the drive `in_motion` marks
    /// to its move.
    pub fn with_motion(
        master: &Master,
        nodes: impl IntoIterator<Item = (ShaftId, NodeId)>,
        in_motion: InMotion,
    ) -> Self {
        Self {
            links: nodes
                .into_iter()
                .map(|(shaft, n)| {
                    let health = master.health(n);
                    let emcy_seen = health.borrow().emcy_count;
                    Watched {
                        shaft,
                        health,
                        emcy_seen,
                    }
                })
                .collect(),
            in_motion,
        }
    }

    /// A watch of nothing: never resolves (a run without drives).
    pub fn none() -> Self {
        Self {
            links: Vec::new(),
            in_motion: InMotion::default(),
        }
    }

    /// Wait until a drive is lost or a drive not being moved faults. Cancel-safe.
    pub async fn lost(&mut self) -> DriveStop {
        if self.links.is_empty() {
            return std::future::pending().await;
        }
        loop {
            let moving = self.in_motion.shaft();
            for w in &mut self.links {
                let h = w.health.borrow_and_update();
                if h.heartbeat_lost || h.link_closed {
                    return DriveStop::Link(LinkLost {
                        axis: w.shaft.as_str().to_string(),
                        closed: h.link_closed,
                    });
                }
                let new_emcy = h.emcy_count > w.emcy_seen;
                w.emcy_seen = h.emcy_count;
                if let Some(emcy) = h.emcy.filter(|_| new_emcy && moving != Some(w.shaft)) {
                    return DriveStop::Fault(DriveFaulted {
                        axis: w.shaft,
                        emcy,
                    });
                }
            }
            let (closed, k) = {
                let changes = self.links.iter_mut().map(|w| Box::pin(w.health.changed()));
                let (r, k, _) = futures::future::select_all(changes).await;
                (r.is_err(), k)
            };
            if closed {
                // The master is gone: as good as a closed link.
                return DriveStop::Link(LinkLost {
                    axis: self.links[k].shaft.as_str().to_string(),
                    closed: true,
                });
            }
        }
    }
}
