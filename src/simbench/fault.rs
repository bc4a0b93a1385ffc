//! Fault injection for the simulated bench (`[sim.fault]`): a wrapper around the motion side that,
//! after a number of moves, makes a simulated theodolite fall silent or a simulated drive fault or
//! lose its heartbeat. The real motion path has no fault code; this wraps it.

use shaftcal_sim::bench::ShaftId;

use crate::hil::Motion;
use crate::procedure::bench::BenchError;

/// The fault to inject.
pub enum PendingFault {
    /// The theodolite stops answering angle and face requests.
    Theodolite(shaftcal_sim::geocom::SimTheodolite),
    /// A drive fault on a node.
    Drive(
        shaftcal_sim::canopen::DriveControl,
        u8,
        shaftcal_sim::canopen::Fault,
    ),
}

/// Motion `M` with a fault injected before move `after_moves + 1`.
pub struct FaultInjection<M> {
    inner: M,
    moves: u32,
    fault: Option<(u32, PendingFault)>,
}

impl<M> FaultInjection<M> {
    /// Wrap `inner`; `fault` is (after how many moves, what).
    pub fn new(inner: M, fault: Option<(u32, PendingFault)>) -> Self {
        Self {
            inner,
            moves: 0,
            fault,
        }
    }

    /// The wrapped motion.
    pub fn inner(&self) -> &M {
        &self.inner
    }
}

impl<M: Motion> Motion for FaultInjection<M> {
    async fn move_to(&mut self, shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
        self.moves += 1;
        if self.fault.as_ref().is_some_and(|(n, _)| self.moves > *n) {
            match self.fault.take().map(|f| f.1) {
                Some(PendingFault::Theodolite(t)) => {
                    for rpc in [
                        crate::geocom::rpc::TMC_GET_ANGLE1,
                        crate::geocom::rpc::TMC_GET_FACE,
                    ] {
                        t.inject(shaftcal_sim::geocom::ScheduledFault {
                            trigger: shaftcal_sim::geocom::Trigger::EveryRpc { rpc },
                            fault: shaftcal_sim::geocom::Fault::NoReply,
                        });
                    }
                }
                Some(PendingFault::Drive(c, node, f)) => {
                    c.inject(node, f).await;
                }
                None => {}
            }
        }
        self.inner.move_to(shaft, deg).await
    }
}
