//! The drive guard: owns the gimbal from the moment the CAN master runs, refuses to send anything
//! to a drive whose link is lost or that is not Operation Enabled, and tears down every axis it may
//! have enabled (quick stop, park, disable), also after a half-finished connect.
//!
//! The guard is the only way the run reaches the drives, so a path out of the run that forgets the
//! teardown is caught here: dropping an armed guard disables every drive that still answers.

use crate::canopen::NodeId;
use crate::canopen::cia402::{State, cw, obj};
use crate::canopen::master::{Master, NodeHealth};
use crate::canopen::nmt::NmtState;
use crate::canopen::sdo::Address;
use crate::gimbal::{AxisError, Gimbal, GimbalConfig, MoveReport, ShaftId};
use crate::record::messages::StopKind;

/// Why the guard refused or failed a move.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriveError {
    /// The drive driver failed.
    #[error(transparent)]
    Axis(#[from] AxisError),
    /// A drive's link is lost: nothing more is sent to it, and the run stops.
    #[error(
        "{axis}: {}: nothing was sent to it; check its power, cable and termination",
        if *.closed { "the CAN link closed" } else { "heartbeat lost" }
    )]
    LinkLost {
        /// The axis whose link is lost.
        axis: String,
        /// The transport closed (rather than the heartbeat timing out).
        closed: bool,
    },
    /// The drive is not in Operation Enabled: no set-point is sent.
    #[error("{axis}: the drive is {state}, not Operation Enabled: no set-point was sent")]
    NotEnabled {
        /// The axis.
        axis: String,
        /// Its state as last reported.
        state: String,
    },
    /// The drives are not connected.
    #[error("the drives are not connected")]
    NotConnected,
    /// A drive sent no heartbeat after its connect: its link could not be watched.
    #[error(
        "{axis} (node {node}): no heartbeat within {waited_ms} ms after the connect; check that the drive produces heartbeats (0x1017) and the bitrate"
    )]
    NoHeartbeat {
        /// The axis.
        axis: String,
        /// Its node.
        node: NodeId,
        /// How long was waited.
        waited_ms: u64,
    },
}

impl DriveError {
    /// The stable kind of a run stopped by this error.
    pub fn stop_kind(&self) -> StopKind {
        match self {
            DriveError::Axis(e) => e.stop_kind(),
            DriveError::LinkLost { closed: true, .. } => StopKind::CanLinkClosed,
            DriveError::LinkLost { closed: false, .. } | DriveError::NoHeartbeat { .. } => {
                StopKind::HeartbeatLost
            }
            DriveError::NotEnabled { .. } => StopKind::MotionRefused,
            DriveError::NotConnected => StopKind::ConnectFailed,
        }
    }
}

/// What a teardown did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TeardownReport {
    /// Axes quick-stopped (they were in Operation Enabled).
    pub quick_stopped: Vec<String>,
    /// Every axis was moved to its park angle.
    pub parked: bool,
    /// Axes sent Disable Voltage.
    pub disabled: Vec<String>,
    /// Axes nothing was sent to, with the reason.
    pub skipped: Vec<(String, String)>,
    /// What went wrong.
    pub problems: Vec<String>,
}

impl TeardownReport {
    /// One line for the log and the operator.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        if !self.quick_stopped.is_empty() {
            parts.push(format!("quick-stopped {}", self.quick_stopped.join(", ")));
        }
        parts.push(if self.parked {
            "parked".to_string()
        } else {
            "not parked".to_string()
        });
        parts.push(format!("disabled {}", list(&self.disabled)));
        for (axis, why) in &self.skipped {
            parts.push(format!("{axis} skipped ({why})"));
        }
        if !self.problems.is_empty() {
            parts.push(format!("teardown problems: {}", self.problems.join("; ")));
        }
        parts.join("; ")
    }
}

fn list(v: &[String]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

fn link_lost(h: &NodeHealth) -> Option<bool> {
    (h.heartbeat_lost || h.link_closed).then_some(h.link_closed)
}

/// Owns the gimbal; see the module documentation.
#[derive(Debug)]
pub struct DriveGuard {
    master: Master,
    nodes: Vec<(ShaftId, String, NodeId)>,
    gimbal: Option<Gimbal>,
    armed: bool,
}

impl DriveGuard {
    /// A guard over the nodes of `cfg` on `master`; nothing is sent yet.
    pub fn new(master: Master, cfg: &GimbalConfig) -> Self {
        let nodes = ShaftId::ALL
            .into_iter()
            .zip([&cfg.ins_azimuth, &cfg.star_azimuth, &cfg.star_pitch])
            .filter_map(|(id, a)| NodeId::new(a.node_id).map(|n| (id, a.name.clone(), n)))
            .collect();
        Self {
            master,
            nodes,
            gimbal: None,
            armed: false,
        }
    }

    /// The configured axes: id, name, node.
    pub fn nodes(&self) -> &[(ShaftId, String, NodeId)] {
        &self.nodes
    }

    /// Connect and enable the three axes. From the first frame on the guard is armed: a failure
    /// half-way (the third axis does not enable) leaves the first two to [`DriveGuard::teardown`].
    ///
    /// Then every drive's first heartbeat is awaited (1.5 periods and a margin): a drive whose
    /// heartbeat never came could not be watched for a lost link.
    pub async fn connect(&mut self, cfg: GimbalConfig) -> Result<(), DriveError> {
        self.armed = true;
        let periods: Vec<u16> = [&cfg.ins_azimuth, &cfg.star_azimuth, &cfg.star_pitch]
            .iter()
            .map(|a| a.heartbeat_ms)
            .collect();
        self.gimbal = Some(Gimbal::connect(&self.master, cfg).await?);
        for ((_, name, node), hb) in self.nodes.iter().zip(periods) {
            let waited_ms = u64::from(hb) * 3 / 2 + 50;
            let mut h = self.master.health(*node);
            let seen = tokio::time::timeout(
                std::time::Duration::from_millis(waited_ms),
                h.wait_for(|h| h.nmt.is_some_and(|s| s != NmtState::BootUp) && !h.heartbeat_lost),
            )
            .await;
            if !matches!(seen, Ok(Ok(_))) {
                return Err(DriveError::NoHeartbeat {
                    axis: name.clone(),
                    node: *node,
                    waited_ms,
                });
            }
        }
        Ok(())
    }

    /// The connected gimbal.
    pub fn gimbal(&self) -> Option<&Gimbal> {
        self.gimbal.as_ref()
    }

    fn lost(&self, node: NodeId) -> Option<bool> {
        link_lost(&self.master.health(node).borrow())
    }

    /// The first axis whose link is lost.
    pub fn first_lost(&self) -> Option<DriveError> {
        self.nodes.iter().find_map(|(_, name, node)| {
            self.lost(*node).map(|closed| DriveError::LinkLost {
                axis: name.clone(),
                closed,
            })
        })
    }

    /// Move one axis and wait until settled. Refused, with nothing sent, while any drive's link is
    /// lost or when the axis is not in Operation Enabled.
    pub async fn move_axis(&mut self, id: ShaftId, deg: f64) -> Result<MoveReport, DriveError> {
        if let Some(e) = self.first_lost() {
            return Err(e);
        }
        let g = self.gimbal.as_mut().ok_or(DriveError::NotConnected)?;
        let st = g.axis(id).status();
        if st.state != Some(State::OperationEnabled) {
            return Err(DriveError::NotEnabled {
                axis: st.name,
                state: st
                    .state
                    .map_or_else(|| "silent".to_string(), |s| s.as_str().to_string()),
            });
        }
        Ok(g.move_axis(id, deg).await?)
    }

    /// Quick stop every enabled axis that answers, park (only when every link is up and the axes
    /// re-enable), disable every axis that answers. Nothing is sent to an axis whose link is lost.
    /// Without a connected gimbal (a half-finished connect), Disable Voltage goes to every
    /// configured node that answers.
    pub async fn teardown(&mut self) -> TeardownReport {
        let mut rep = TeardownReport::default();
        if !self.armed {
            return rep;
        }
        let lost: Vec<Option<bool>> = self.nodes.iter().map(|(_, _, n)| self.lost(*n)).collect();
        for ((_, name, _), l) in self.nodes.iter().zip(&lost) {
            if let Some(closed) = l {
                rep.skipped.push((
                    name.clone(),
                    if *closed {
                        "CAN link closed".into()
                    } else {
                        "heartbeat lost".into()
                    },
                ));
            }
        }
        let healthy = |k: usize| lost[k].is_none();
        match self.gimbal.as_mut() {
            Some(g) => {
                for (k, (id, name, _)) in self.nodes.iter().enumerate() {
                    let ax = g.axis_mut(*id);
                    if healthy(k) && ax.status().state == Some(State::OperationEnabled) {
                        match ax.quick_stop().await {
                            Ok(()) => rep.quick_stopped.push(name.clone()),
                            Err(e) => rep.problems.push(format!("quick stop {name}: {e}")),
                        }
                    }
                }
                if rep.skipped.is_empty() {
                    let mut enabled = true;
                    for (id, name, _) in &self.nodes {
                        if let Err(e) = g.axis_mut(*id).enable().await {
                            rep.problems.push(format!("re-enable {name} to park: {e}"));
                            enabled = false;
                        }
                    }
                    if enabled {
                        // A drive that never settles cannot hold the teardown: the park has a
                        // bound, after which the axes are disabled where they stand.
                        let bound = crate::gimbal::TeardownBounds::default().park;
                        match tokio::time::timeout(bound, g.park()).await {
                            Ok(Ok(_)) => rep.parked = true,
                            Ok(Err(e)) => rep.problems.push(format!("park: {e}")),
                            Err(_) => rep.problems.push(format!(
                                "park did not finish within {} s: the axes are disabled where \
                                 they stand",
                                bound.as_secs()
                            )),
                        }
                    }
                }
                for (k, (id, name, _)) in self.nodes.iter().enumerate() {
                    if healthy(k) {
                        match g.axis_mut(*id).disable().await {
                            Ok(()) => rep.disabled.push(name.clone()),
                            Err(e) => rep.problems.push(format!("disable {name}: {e}")),
                        }
                    }
                }
            }
            None => {
                for (k, (_, name, node)) in self.nodes.iter().enumerate() {
                    if healthy(k) {
                        match disable_node(&self.master, *node).await {
                            Ok(()) => rep.disabled.push(name.clone()),
                            Err(e) => rep.problems.push(format!("disable {name}: {e}")),
                        }
                    }
                }
            }
        }
        self.armed = false;
        rep
    }
}

async fn disable_node(master: &Master, node: NodeId) -> Result<(), AxisError> {
    master
        .write_u16(node, Address::new(obj::CONTROLWORD, 0), cw::DISABLE_VOLTAGE)
        .await?;
    Ok(())
}

impl Drop for DriveGuard {
    /// The last line of defence: an armed guard dropped without its teardown (a path that
    /// forgot it) disables every drive that still answers, on the runtime it was dropped in.
    fn drop(&mut self) {
        if !self.armed {
            return;
        }
        tracing::error!("drive guard dropped without teardown: disabling every drive");
        let Ok(rt) = tokio::runtime::Handle::try_current() else {
            return;
        };
        let master = self.master.clone();
        let nodes: Vec<NodeId> = self
            .nodes
            .iter()
            .map(|(_, _, n)| *n)
            .filter(|n| link_lost(&master.health(*n).borrow()).is_none())
            .collect();
        rt.spawn(async move {
            for n in nodes {
                if let Err(e) = disable_node(&master, n).await {
                    tracing::error!(%n, %e, "disable after a dropped guard failed");
                }
            }
        });
    }
}
