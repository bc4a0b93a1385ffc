//! CAN transports: one small frame type, a small async frame trait and three implementations.
//!
//! * [`mem`]: an in-memory bus for tests (no echo of a sender's own frames, like SocketCAN).
//! * [`slcan`]: SLCAN (Lawicel ASCII) over any `AsyncRead + AsyncWrite` byte stream (USB-CAN
//!   adapters on a serial port, a pseudo-terminal, a TCP stream). It never waits for
//!   acknowledgements, because peers such as python-can never send them (docs/protocols/canopen.md §5.3).
//! * [`socketcan`]: Linux SocketCAN through the `socketcan` 4.0 crate (tokio).
//! * [`sim`]: the simulated drives of `shaftcal-sim` on any of these transports.
//!
//! The CANopen layer ([`crate::canopen`]) only sees [`Frame`], [`CanTx`] and [`CanRx`].

pub mod mem;
pub mod sim;
pub mod slcan;
pub mod socketcan;

use std::fmt;
use std::future::Future;

/// A CAN identifier: 11-bit standard or 29-bit extended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum CanId {
    /// 11-bit identifier (0..=0x7FF).
    Standard(u16),
    /// 29-bit identifier (0..=0x1FFF_FFFF).
    Extended(u32),
}

impl CanId {
    /// Largest standard identifier.
    pub const MAX_STANDARD: u16 = 0x7FF;
    /// Largest extended identifier.
    pub const MAX_EXTENDED: u32 = 0x1FFF_FFFF;

    /// A standard identifier, or `None` when `id` does not fit in 11 bits.
    pub fn standard(id: u16) -> Option<Self> {
        (id <= Self::MAX_STANDARD).then_some(Self::Standard(id))
    }

    /// An extended identifier, or `None` when `id` does not fit in 29 bits.
    pub fn extended(id: u32) -> Option<Self> {
        (id <= Self::MAX_EXTENDED).then_some(Self::Extended(id))
    }

    /// The raw identifier value.
    pub fn raw(self) -> u32 {
        match self {
            Self::Standard(id) => u32::from(id),
            Self::Extended(id) => id,
        }
    }

    /// True for 29-bit identifiers.
    pub fn is_extended(self) -> bool {
        matches!(self, Self::Extended(_))
    }
}

impl fmt::Display for CanId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Standard(id) => write!(f, "{id:03X}"),
            Self::Extended(id) => write!(f, "{id:08X}"),
        }
    }
}

/// A classic CAN frame (CANopen here never needs CAN FD): data or remote, 0..=8 bytes.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: CanId,
    rtr: bool,
    len: u8,
    data: [u8; 8],
}

impl Frame {
    /// A data frame; `None` if `data` is longer than 8 bytes.
    pub fn new(id: CanId, data: &[u8]) -> Option<Self> {
        if data.len() > 8 {
            return None;
        }
        let mut buf = [0; 8];
        buf[..data.len()].copy_from_slice(data);
        Some(Self {
            id,
            rtr: false,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A data frame with a standard identifier. Panics never: callers inside this crate only
    /// pass COB-IDs, which are 11-bit, and at most 8 bytes.
    ///
    /// Returns `None` when the id or the length is out of range.
    pub fn standard(id: u16, data: &[u8]) -> Option<Self> {
        Self::new(CanId::standard(id)?, data)
    }

    /// A remote (RTR) frame requesting `dlc` bytes; `None` if `dlc > 8`.
    pub fn remote(id: CanId, dlc: u8) -> Option<Self> {
        (dlc <= 8).then_some(Self {
            id,
            rtr: true,
            len: dlc,
            data: [0; 8],
        })
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// True for a remote (RTR) frame.
    pub fn is_remote(&self) -> bool {
        self.rtr
    }

    /// The data length code (for a remote frame: the requested length).
    pub fn dlc(&self) -> u8 {
        self.len
    }

    /// The payload (empty for a remote frame).
    pub fn data(&self) -> &[u8] {
        if self.rtr {
            &[]
        } else {
            &self.data[..usize::from(self.len)]
        }
    }
}

impl fmt::Debug for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // candump style: 605#2B40600006000000, remote: 705#R1
        write!(f, "{}#", self.id)?;
        if self.rtr {
            write!(f, "R{}", self.len)
        } else {
            self.data().iter().try_for_each(|b| write!(f, "{b:02X}"))
        }
    }
}

impl fmt::Display for Frame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

/// Transport errors. "The peer answered with an error" lives in the CANopen layer, not here.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BusError {
    /// The other end went away (EOF, EIO on a pseudo-terminal whose slave closed, bus dropped).
    #[error("CAN link closed")]
    Closed,
    /// An I/O error from the underlying device or stream.
    #[error("CAN I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// A frame could not be sent within the transmit timeout.
    #[error("CAN transmit timed out after {0:?}")]
    TxTimeout(std::time::Duration),
    /// The controller reported bus-off (SocketCAN error frame or SLCAN state line `sb...`).
    #[error("CAN controller is bus-off")]
    BusOff,
    /// A non-fatal controller error (error frame, SLCAN `e` line, no-ack, error passive).
    #[error("CAN controller error: {0}")]
    Controller(String),
    /// The receiver fell behind and `0` frames were lost (in-memory bus only).
    #[error("CAN receiver lagged, {0} frames lost")]
    Lagged(u64),
    /// A malformed line from an SLCAN adapter (skipped; reported so it can be logged).
    #[error("malformed SLCAN line {line:?}: {reason}")]
    Slcan {
        /// The offending line, lossily decoded.
        line: String,
        /// Why it was rejected.
        reason: slcan::LineError,
    },
}

impl BusError {
    /// True when the link cannot deliver any more frames and the reader should stop.
    pub fn is_fatal(&self) -> bool {
        matches!(self, Self::Closed | Self::Io(_))
    }
}

/// The sending half of a CAN transport.
pub trait CanTx: Send + 'static {
    /// Queue one frame for transmission.
    fn send(&mut self, frame: Frame) -> impl Future<Output = Result<(), BusError>> + Send;

    /// Leave the bus as found when done with it: an SLCAN adapter's channel is closed (`C`), so
    /// that it stops acknowledging frames on the bus; a socket needs nothing.
    fn close(&mut self) -> impl Future<Output = Result<(), BusError>> + Send {
        async { Ok(()) }
    }
}

/// The receiving half of a CAN transport. Exactly one task should own it and dispatch by COB-ID
/// (concurrent readers on one SocketCAN socket each get a disjoint subset of frames, docs/protocols/canopen.md §3.4).
pub trait CanRx: Send + 'static {
    /// The next received frame. Non-fatal errors ([`BusError::is_fatal`] false) may be skipped.
    ///
    /// Must be cancel-safe: dropping the future loses no frame.
    fn recv(&mut self) -> impl Future<Output = Result<Frame, BusError>> + Send;
}

/// A transport that can be split into a sending and a receiving half.
pub trait CanBus {
    /// Sending half.
    type Tx: CanTx;
    /// Receiving half.
    type Rx: CanRx;
    /// Split into halves.
    fn split(self) -> (Self::Tx, Self::Rx);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_limits() {
        assert!(Frame::standard(0x800, &[]).is_none());
        assert!(Frame::standard(0x7FF, &[0; 9]).is_none());
        let f = Frame::standard(0x605, &[0x2B, 0x40, 0x60, 0, 6, 0, 0, 0]).unwrap();
        assert_eq!(format!("{f:?}"), "605#2B40600006000000");
        assert_eq!(f.dlc(), 8);
        let r = Frame::remote(CanId::Extended(0x12ABCDEF), 2).unwrap();
        assert_eq!(format!("{r}"), "12ABCDEF#R2");
        assert!(r.data().is_empty());
        assert!(CanId::extended(0x2000_0000).is_none());
    }
}
