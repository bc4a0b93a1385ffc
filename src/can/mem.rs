//! An in-memory CAN bus for tests: every port sees every frame sent by the other ports, in
//! order, and not its own (the SocketCAN default, `recv_own_msgs` off).

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::broadcast;

use super::{BusError, CanBus, CanRx, CanTx, Frame};

/// A shared in-memory bus. Clone it or call [`MemBus::port`] to attach more nodes.
#[derive(Debug, Clone)]
pub struct MemBus {
    tx: broadcast::Sender<(u64, Frame)>,
    next_port: Arc<AtomicU64>,
}

impl MemBus {
    /// A bus whose slowest receiver may fall `capacity` frames behind before it loses frames
    /// (reported as [`BusError::Lagged`]).
    pub fn new(capacity: usize) -> Self {
        let (tx, _) = broadcast::channel(capacity.max(1));
        Self {
            tx,
            next_port: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Attach a new port (a node on the bus).
    pub fn port(&self) -> MemPort {
        let id = self.next_port.fetch_add(1, Ordering::Relaxed);
        MemPort {
            tx: MemTx {
                id,
                tx: self.tx.clone(),
            },
            rx: MemRx {
                id,
                rx: self.tx.subscribe(),
            },
        }
    }
}

impl Default for MemBus {
    fn default() -> Self {
        Self::new(4096)
    }
}

/// One node's attachment to a [`MemBus`].
#[derive(Debug)]
pub struct MemPort {
    tx: MemTx,
    rx: MemRx,
}

impl CanBus for MemPort {
    type Tx = MemTx;
    type Rx = MemRx;
    fn split(self) -> (MemTx, MemRx) {
        (self.tx, self.rx)
    }
}

/// Sending half of a [`MemPort`].
#[derive(Debug, Clone)]
pub struct MemTx {
    id: u64,
    tx: broadcast::Sender<(u64, Frame)>,
}

impl CanTx for MemTx {
    async fn send(&mut self, frame: Frame) -> Result<(), BusError> {
        // With no other receiver the frame is simply not seen, as on an idle bus; broadcast
        // reports that as an error which we ignore. Our own receiver keeps the channel alive.
        let _ = self.tx.send((self.id, frame));
        Ok(())
    }
}

/// Receiving half of a [`MemPort`].
#[derive(Debug)]
pub struct MemRx {
    id: u64,
    rx: broadcast::Receiver<(u64, Frame)>,
}

impl CanRx for MemRx {
    async fn recv(&mut self) -> Result<Frame, BusError> {
        loop {
            match self.rx.recv().await {
                Ok((from, frame)) if from != self.id => return Ok(frame),
                Ok(_) => {}
                Err(broadcast::error::RecvError::Lagged(n)) => return Err(BusError::Lagged(n)),
                Err(broadcast::error::RecvError::Closed) => return Err(BusError::Closed),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn frames_reach_others_not_self() {
        let bus = MemBus::new(16);
        let (mut a_tx, mut a_rx) = bus.port().split();
        let (mut b_tx, mut b_rx) = bus.port().split();
        let f1 = Frame::standard(0x123, &[1, 2]).unwrap();
        let f2 = Frame::standard(0x456, &[3]).unwrap();
        a_tx.send(f1).await.unwrap();
        b_tx.send(f2).await.unwrap();
        assert_eq!(b_rx.recv().await.unwrap(), f1);
        assert_eq!(a_rx.recv().await.unwrap(), f2);
    }

    #[tokio::test]
    async fn lag_is_reported() {
        let bus = MemBus::new(2);
        let (mut a_tx, _a_rx) = bus.port().split();
        let (_b_tx, mut b_rx) = bus.port().split();
        for i in 0..5u8 {
            a_tx.send(Frame::standard(0x100, &[i]).unwrap())
                .await
                .unwrap();
        }
        assert!(matches!(b_rx.recv().await, Err(BusError::Lagged(3))));
        assert_eq!(b_rx.recv().await.unwrap().data(), &[3]);
    }
}
