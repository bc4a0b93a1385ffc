//! Linux SocketCAN through the `socketcan` 4.0 crate (tokio).
//!
//! Error frames are enabled (`ERR_MASK_ALL`, docs/protocols/canopen.md §3.2: they are off by default) and
//! turned into [`BusError::BusOff`] / [`BusError::Controller`]. Every wait is bounded: the
//! async API has no timeout of its own (§3.4). A full transmit queue reports ENOBUFS instead
//! of blocking (§3.5); we back off and retry until the transmit timeout.
//!
//! On a kernel without CAN, [`SocketCanBus::open`] fails with ENODEV (19) or EAFNOSUPPORT (97);
//! [`is_unavailable`] recognises both, telling a machine without CAN from a failing interface
//! (§3.6).

use std::sync::Arc;
use std::time::Duration;

use socketcan::{EmbeddedFrame as _, ExtendedId, Id, SocketOptions as _, StandardId};

use super::{BusError, CanBus, CanId, CanRx, CanTx, Frame};

const ENOBUFS: i32 = 105;

/// True for the errors `open` gives where the kernel has no CAN or no such interface.
pub fn is_unavailable(e: &std::io::Error) -> bool {
    matches!(e.raw_os_error(), Some(19) | Some(97))
}

/// The bit rate `ifname` runs at, read over netlink (what `ip -details link show` prints);
/// `None` for an interface without one (a virtual `vcan`).
pub fn bitrate(ifname: &str) -> Result<Option<u32>, socketcan::Error> {
    socketcan::CanInterface::open(ifname)?.bit_rate()
}

/// A SocketCAN interface (for example `can0`, `vcan0`).
#[derive(Debug, Clone)]
pub struct SocketCanBus {
    sock: Arc<socketcan::tokio::CanSocket>,
    tx_timeout: Duration,
}

impl SocketCanBus {
    /// Open `ifname` with error frames enabled.
    pub fn open(ifname: &str) -> std::io::Result<Self> {
        let sock = socketcan::tokio::CanSocket::open(ifname)?;
        sock.set_error_filter_accept_all()?;
        Ok(Self {
            sock: Arc::new(sock),
            tx_timeout: Duration::from_millis(500),
        })
    }

    /// Bound on one transmission including ENOBUFS retries (default 500 ms).
    pub fn with_tx_timeout(mut self, timeout: Duration) -> Self {
        self.tx_timeout = timeout;
        self
    }
}

/// Convert to the crate's frame type.
pub fn to_socketcan(frame: &Frame) -> Option<socketcan::CanFrame> {
    let id: Id = match frame.id() {
        CanId::Standard(id) => Id::Standard(StandardId::new(id)?),
        CanId::Extended(id) => Id::Extended(ExtendedId::new(id)?),
    };
    if frame.is_remote() {
        socketcan::CanFrame::new_remote(id, usize::from(frame.dlc()))
    } else {
        socketcan::CanFrame::new(id, frame.data())
    }
}

/// Convert from the crate's frame type; `Err` carries the decoded controller error.
pub fn from_socketcan(frame: &socketcan::CanFrame) -> Result<Frame, BusError> {
    let id = match frame.id() {
        Id::Standard(id) => CanId::Standard(id.as_raw()),
        Id::Extended(id) => CanId::Extended(id.as_raw()),
    };
    match frame {
        socketcan::CanFrame::Data(d) => {
            Frame::new(id, d.data()).ok_or(BusError::Controller("oversized frame".into()))
        }
        socketcan::CanFrame::Remote(r) => {
            Frame::remote(id, r.dlc() as u8).ok_or(BusError::Controller("bad DLC".into()))
        }
        socketcan::CanFrame::Error(e) => {
            let err = e.into_error();
            if err.is_bus_off() {
                Err(BusError::BusOff)
            } else {
                Err(BusError::Controller(err.to_string()))
            }
        }
    }
}

impl CanBus for SocketCanBus {
    type Tx = SocketCanTx;
    type Rx = SocketCanRx;
    fn split(self) -> (SocketCanTx, SocketCanRx) {
        (
            SocketCanTx {
                sock: self.sock.clone(),
                timeout: self.tx_timeout,
            },
            SocketCanRx { sock: self.sock },
        )
    }
}

/// Sending half of a [`SocketCanBus`].
#[derive(Debug)]
pub struct SocketCanTx {
    sock: Arc<socketcan::tokio::CanSocket>,
    timeout: Duration,
}

impl CanTx for SocketCanTx {
    async fn send(&mut self, frame: Frame) -> Result<(), BusError> {
        let f = to_socketcan(&frame).ok_or(BusError::Controller("unencodable frame".into()))?;
        let sock = &self.sock;
        let attempt = async {
            let mut backoff = Duration::from_micros(200);
            loop {
                match sock.write_frame(f).await {
                    Err(e) if e.raw_os_error() == Some(ENOBUFS) => {
                        tokio::time::sleep(backoff).await;
                        backoff = (backoff * 2).min(Duration::from_millis(20));
                    }
                    other => return other,
                }
            }
        };
        match tokio::time::timeout(self.timeout, attempt).await {
            Ok(r) => r.map_err(BusError::Io),
            Err(_) => Err(BusError::TxTimeout(self.timeout)),
        }
    }
}

/// Receiving half of a [`SocketCanBus`].
#[derive(Debug)]
pub struct SocketCanRx {
    sock: Arc<socketcan::tokio::CanSocket>,
}

impl CanRx for SocketCanRx {
    async fn recv(&mut self) -> Result<Frame, BusError> {
        let f = self.sock.read_frame().await?;
        from_socketcan(&f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_conversion_round_trip() {
        for f in [
            Frame::standard(0x605, &[0x40, 0, 0x10, 0, 0, 0, 0, 0]).unwrap(),
            Frame::new(CanId::Extended(0x1ABC_DEF0), &[1, 2, 3]).unwrap(),
            Frame::remote(CanId::Standard(0x705), 1).unwrap(),
        ] {
            let s = to_socketcan(&f).unwrap();
            assert_eq!(from_socketcan(&s).unwrap(), f);
        }
    }

    #[tokio::test]
    async fn open_missing_interface_is_unavailable() {
        // No interface of this name exists anywhere; the kernel answers ENODEV, or
        // EAFNOSUPPORT without CAN support.
        let err = SocketCanBus::open("nocan_xq7").unwrap_err();
        assert!(is_unavailable(&err), "{err}");
    }
}
