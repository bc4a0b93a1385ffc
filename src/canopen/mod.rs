//! A small CANopen (CiA 301) master with the CiA 402 drive-profile helpers.
//!
//! The protocol modules are sans-IO: they turn bytes into typed messages and back, and keep
//! transfer state, but never read a clock or touch a socket ([`nmt`], [`sdo`], [`emcy`],
//! [`pdo`], [`cia402`]). [`master`] is the thin async driver over any [`crate::can::CanTx`] /
//! [`crate::can::CanRx`] pair: one dispatcher task routes received frames by COB-ID.

pub mod cia402;
pub mod emcy;
pub mod master;
pub mod nmt;
pub mod pdo;
pub mod probe;
pub mod sdo;

use crate::can::{CanId, Frame};

/// A CANopen node ID, 1..=127.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(transparent)]
pub struct NodeId(u8);

impl NodeId {
    /// A node ID, or `None` outside 1..=127.
    pub const fn new(id: u8) -> Option<Self> {
        if id >= 1 && id <= 127 {
            Some(Self(id))
        } else {
            None
        }
    }

    /// The raw value.
    pub const fn get(self) -> u8 {
        self.0
    }
}

impl std::fmt::Display for NodeId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// COB-IDs of the predefined connection set (docs/protocols/canopen.md §1.1, CANopenNode `CO_CAN_ID_*`).
pub mod cob {
    use super::NodeId;

    /// NMT command, master → all.
    pub const NMT: u16 = 0x000;
    /// SYNC.
    pub const SYNC: u16 = 0x080;
    /// EMCY base (+ node).
    pub const EMCY: u16 = 0x080;
    /// TIME.
    pub const TIME: u16 = 0x100;
    /// TPDO1..4 bases (+ node), drive → master.
    pub const TPDO: [u16; 4] = [0x180, 0x280, 0x380, 0x480];
    /// RPDO1..4 bases (+ node), master → drive.
    pub const RPDO: [u16; 4] = [0x200, 0x300, 0x400, 0x500];
    /// SDO server → client base (+ node).
    pub const SDO_TX: u16 = 0x580;
    /// SDO client → server base (+ node).
    pub const SDO_RX: u16 = 0x600;
    /// Heartbeat / boot-up base (+ node).
    pub const HEARTBEAT: u16 = 0x700;

    /// `base + node`.
    pub const fn of(base: u16, node: NodeId) -> u16 {
        base + node.get() as u16
    }
}

/// What a received 11-bit frame is, by the predefined connection set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message<'a> {
    /// NMT command (`[command, node]`).
    Nmt(&'a [u8]),
    /// SYNC.
    Sync,
    /// EMCY from a node.
    Emcy(NodeId, &'a [u8]),
    /// TIME stamp.
    Time(&'a [u8]),
    /// TPDO `n` (1..=4) from a node.
    Tpdo(u8, NodeId, &'a [u8]),
    /// RPDO `n` (1..=4) to a node.
    Rpdo(u8, NodeId, &'a [u8]),
    /// SDO server → client (response).
    SdoResponse(NodeId, &'a [u8]),
    /// SDO client → server (request).
    SdoRequest(NodeId, &'a [u8]),
    /// Heartbeat or boot-up.
    Heartbeat(NodeId, &'a [u8]),
    /// Anything else (extended ids, LSS, unknown function codes).
    Other,
}

impl<'a> Message<'a> {
    /// Classify a frame. Remote frames are `Other` (node guarding is not used here).
    pub fn classify(frame: &'a Frame) -> Self {
        let CanId::Standard(id) = frame.id() else {
            return Self::Other;
        };
        if frame.is_remote() {
            return Self::Other;
        }
        let data = frame.data();
        let function = id & 0x780;
        let node = NodeId::new((id & 0x7F) as u8);
        match (function, node) {
            (0x000, None) if id == 0 => Self::Nmt(data),
            (0x080, None) if id == 0x080 => Self::Sync,
            (0x080, Some(n)) => Self::Emcy(n, data),
            (0x100, None) if id == 0x100 => Self::Time(data),
            (0x180, Some(n)) => Self::Tpdo(1, n, data),
            (0x280, Some(n)) => Self::Tpdo(2, n, data),
            (0x380, Some(n)) => Self::Tpdo(3, n, data),
            (0x480, Some(n)) => Self::Tpdo(4, n, data),
            (0x200, Some(n)) => Self::Rpdo(1, n, data),
            (0x300, Some(n)) => Self::Rpdo(2, n, data),
            (0x400, Some(n)) => Self::Rpdo(3, n, data),
            (0x500, Some(n)) => Self::Rpdo(4, n, data),
            (0x580, Some(n)) => Self::SdoResponse(n, data),
            (0x600, Some(n)) => Self::SdoRequest(n, data),
            (0x700, Some(n)) => Self::Heartbeat(n, data),
            _ => Self::Other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn node_ids() {
        assert!(NodeId::new(0).is_none());
        assert!(NodeId::new(128).is_none());
        assert_eq!(NodeId::new(127).unwrap().get(), 127);
        assert_eq!(cob::of(cob::SDO_RX, NodeId::new(5).unwrap()), 0x605);
    }

    #[test]
    fn classify_predefined_set() {
        let n5 = NodeId::new(5).unwrap();
        let f = |id, d: &[u8]| Frame::standard(id, d).unwrap();
        assert_eq!(Message::classify(&f(0x000, &[1, 5])), Message::Nmt(&[1, 5]));
        assert_eq!(Message::classify(&f(0x080, &[])), Message::Sync);
        assert_eq!(
            Message::classify(&f(0x085, &[0; 8])),
            Message::Emcy(n5, &[0; 8])
        );
        assert_eq!(
            Message::classify(&f(0x185, &[1])),
            Message::Tpdo(1, n5, &[1])
        );
        assert_eq!(
            Message::classify(&f(0x485, &[1])),
            Message::Tpdo(4, n5, &[1])
        );
        assert_eq!(
            Message::classify(&f(0x505, &[1])),
            Message::Rpdo(4, n5, &[1])
        );
        assert_eq!(
            Message::classify(&f(0x585, &[0; 8])),
            Message::SdoResponse(n5, &[0; 8])
        );
        assert_eq!(
            Message::classify(&f(0x605, &[0; 8])),
            Message::SdoRequest(n5, &[0; 8])
        );
        assert_eq!(
            Message::classify(&f(0x705, &[0x7F])),
            Message::Heartbeat(n5, &[0x7F])
        );
        assert_eq!(Message::classify(&f(0x7E5, &[0])), Message::Other);
        assert_eq!(Message::classify(&f(0x700, &[0])), Message::Other);
    }

    proptest! {
        #[test]
        fn classify_never_panics(id in 0u16..0x800, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let f = Frame::standard(id, &data).unwrap();
            let _ = Message::classify(&f);
        }
    }
}
