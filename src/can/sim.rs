//! Put the simulated drives of `shaftcal-sim` on any transport of this module: the in-memory
//! bus in tests, a SocketCAN interface (`vcan0`) where the kernel has one, or an SLCAN stream.
//!
//! The simulator has its own frame type (it is written from the spec, independently of this
//! crate); this bridge converts between the two.

use shaftcal_sim::bench::ShaftState;
use shaftcal_sim::canopen::{BusConfig, CanFrame, DriveControl, DriveLink, spawn_drives};

use super::{CanBus, CanId, CanRx, CanTx, Frame};

/// This crate's frame as the simulator's.
pub fn to_sim(f: &Frame) -> CanFrame {
    let mut data = [0u8; 8];
    data[..f.data().len()].copy_from_slice(f.data());
    CanFrame {
        id: f.id().raw(),
        extended: f.id().is_extended(),
        rtr: f.is_remote(),
        len: f.dlc(),
        data,
    }
}

/// The simulator's frame as this crate's; `None` for out-of-range ids or lengths.
pub fn from_sim(f: &CanFrame) -> Option<Frame> {
    let id = if f.extended {
        CanId::extended(f.id)?
    } else {
        CanId::standard(u16::try_from(f.id).ok()?)?
    };
    if f.rtr {
        Frame::remote(id, f.len)
    } else {
        Frame::new(id, f.data())
    }
}

/// Connect a running set of drives to `bus`. The task ends when either side closes.
pub fn attach<B: CanBus>(bus: B, mut link: DriveLink) -> tokio::task::JoinHandle<()> {
    let (mut tx, mut rx) = bus.split();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                f = rx.recv() => match f {
                    Ok(f) => {
                        if link.to_drives.send(to_sim(&f)).await.is_err() {
                            return;
                        }
                    }
                    Err(e) if e.is_fatal() => return,
                    Err(e) => tracing::warn!(%e, "simulated drives: bus error"),
                },
                f = link.from_drives.recv() => {
                    let Some(f) = f else { return };
                    if let Some(f) = from_sim(&f)
                        && let Err(e) = tx.send(f).await
                    {
                        tracing::warn!(%e, "simulated drives: send failed");
                        if e.is_fatal() {
                            return;
                        }
                    }
                }
            }
        }
    })
}

/// Start the drives of `config` on `bus` (for `shaftcal sim serve` on SocketCAN:
/// `serve(SocketCanBus::open("vcan0")?, config, shafts)`).
pub fn serve<B: CanBus>(
    bus: B,
    config: BusConfig,
    shafts: ShaftState,
) -> (DriveControl, tokio::task::JoinHandle<()>) {
    let (link, control, drives) = spawn_drives(config, shafts);
    let bridge = attach(bus, link);
    let task = tokio::spawn(async move {
        let _ = bridge.await;
        drives.abort();
    });
    (control, task)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversion_round_trip() {
        for f in [
            Frame::standard(0x605, &[1, 2, 3]).unwrap(),
            Frame::new(CanId::Extended(0x1234_5678), &[]).unwrap(),
            Frame::remote(CanId::Standard(0x705), 1).unwrap(),
        ] {
            assert_eq!(from_sim(&to_sim(&f)), Some(f));
        }
    }
}
