//! Fault injection for the simulated bench (`[sim.fault]`): a wrapper around the motion side that,
//! after a number of moves, makes a simulated theodolite fall silent or a simulated drive fault or
//! lose its heartbeat. The real motion path has no fault code; this wraps it.

use shaftcal_sim::bench::ShaftId;

use crate::config::SimFaultAt;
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

/// The fault to inject, after how many moves, and when after them.
pub struct Planned {
    /// After this many moves.
    pub after_moves: u32,
    /// At the start of the next move, or once the last of them has settled.
    pub at: SimFaultAt,
    /// What.
    pub fault: PendingFault,
}

/// Motion `M` with a fault injected after `after_moves` moves: before the next one starts, or
/// once the last has settled.
pub struct FaultInjection<M> {
    inner: M,
    moves: u32,
    fault: Option<Planned>,
}

impl<M> FaultInjection<M> {
    /// Wrap `inner`, to inject `fault`.
    pub fn new(inner: M, fault: Option<Planned>) -> Self {
        Self {
            inner,
            moves: 0,
            fault,
        }
    }

    /// The fault, if it is due now: `settled` after the current move, else before it.
    fn due(&mut self, settled: bool) -> Option<PendingFault> {
        let p = self.fault.as_ref()?;
        let due = match p.at {
            SimFaultAt::Move => !settled && self.moves > p.after_moves,
            SimFaultAt::Reading => settled && self.moves >= p.after_moves,
        };
        if due {
            self.fault.take().map(|p| p.fault)
        } else {
            None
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
        if let Some(f) = self.due(false) {
            inject(f).await;
        }
        let reached = self.inner.move_to(shaft, deg).await?;
        if let Some(f) = self.due(true) {
            inject(f).await;
        }
        Ok(reached)
    }
}

async fn inject(fault: PendingFault) {
    match fault {
        PendingFault::Theodolite(t) => {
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
        PendingFault::Drive(c, node, f) => {
            // False only when the simulated drives are gone: the run is ending anyway.
            let _ = c.inject(node, f).await;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A motion that counts its moves and reaches every target.
    struct Counting(u32);

    impl Motion for Counting {
        async fn move_to(&mut self, _shaft: ShaftId, deg: f64) -> Result<f64, BenchError> {
            self.0 += 1;
            Ok(deg)
        }
    }

    fn silent(
        at: SimFaultAt,
    ) -> (
        FaultInjection<Counting>,
        shaftcal_sim::geocom::SimTheodolite,
    ) {
        let t = shaftcal_sim::geocom::SimTheodolite::new(
            shaftcal_sim::geocom::TheodoliteConfig::default(),
            shaftcal_sim::bench::ShaftState::default(),
        );
        let planned = Planned {
            after_moves: 2,
            at,
            fault: PendingFault::Theodolite(t.clone()),
        };
        (FaultInjection::new(Counting(0), Some(planned)), t)
    }

    /// Whether the fault was injected into the theodolite (it clears what it had scheduled).
    fn injected(t: &shaftcal_sim::geocom::SimTheodolite) -> bool {
        t.clear_faults() > 0
    }

    #[tokio::test]
    async fn a_fault_strikes_before_the_next_move_or_once_the_last_counted_move_settled() {
        let (mut m, t) = silent(SimFaultAt::Move);
        for _ in 0..2 {
            m.move_to(ShaftId::StarPitch, 1.0).await.unwrap();
        }
        assert!(!injected(&t), "not before move 3");
        m.move_to(ShaftId::StarPitch, 1.0).await.unwrap();
        assert!(injected(&t));

        let (mut m, t) = silent(SimFaultAt::Reading);
        m.move_to(ShaftId::StarPitch, 1.0).await.unwrap();
        assert!(!injected(&t));
        m.move_to(ShaftId::StarPitch, 1.0).await.unwrap();
        assert!(injected(&t), "once move 2 has settled");
        assert_eq!(m.inner().0, 2);
    }
}
