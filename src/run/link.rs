//! The link-lost signal: resolves as soon as any drive's heartbeat times out or the CAN link
//! closes. The run races every wait (a move, a theodolite measuring, the operator being asked)
//! against it, so a lost drive stops the run wherever it is.

use tokio::sync::watch;

use crate::canopen::NodeId;
use crate::canopen::master::{Master, NodeHealth};

/// A lost link: which axis, and whether the transport closed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LinkLost {
    /// The axis.
    pub axis: String,
    /// The CAN transport closed (rather than the heartbeat timing out).
    pub closed: bool,
}

/// Watches the health of a set of nodes.
#[derive(Debug)]
pub struct LinkWatch {
    links: Vec<(String, watch::Receiver<NodeHealth>)>,
}

impl LinkWatch {
    /// Watch `nodes` (axis name, node) on `master`.
    pub fn new<'a>(master: &Master, nodes: impl IntoIterator<Item = (&'a str, NodeId)>) -> Self {
        Self {
            links: nodes
                .into_iter()
                .map(|(name, n)| (name.to_string(), master.health(n)))
                .collect(),
        }
    }

    /// A watch of nothing: never resolves (a run without drives).
    pub fn none() -> Self {
        Self { links: Vec::new() }
    }

    /// Wait until a link is lost. Cancel-safe.
    pub async fn lost(&mut self) -> LinkLost {
        if self.links.is_empty() {
            return std::future::pending().await;
        }
        loop {
            for (axis, rx) in &mut self.links {
                let h = rx.borrow_and_update();
                if h.heartbeat_lost || h.link_closed {
                    return LinkLost {
                        axis: axis.clone(),
                        closed: h.link_closed,
                    };
                }
            }
            let (closed, k) = {
                let changes = self.links.iter_mut().map(|(_, rx)| Box::pin(rx.changed()));
                let (r, k, _) = futures::future::select_all(changes).await;
                (r.is_err(), k)
            };
            if closed {
                // The master is gone: as good as a closed link.
                return LinkLost {
                    axis: self.links[k].0.clone(),
                    closed: true,
                };
            }
        }
    }
}
