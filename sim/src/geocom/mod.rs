//! The simulated Leica GeoCOM theodolite: the device half of the protocol, written from
//! `geocom.md` (this crate never uses the driver's code), served on any byte stream or on a
//! pseudo-terminal.
//!
//! Layers:
//! * [`wire`]: line assembly, request parsing, reply formatting, CRC-16/ARC;
//! * [`device`]: the instrument as a sans-IO state machine (`handle_line(line, now)` → timed
//!   writes), with its optics from [`crate::theodolite`] and faults from [`fault`];
//! * [`serve`] / [`serve_pty`]: the only code here that touches I/O or clocks.
//!
//! ```no_run
//! # async fn demo() -> std::io::Result<()> {
//! use shaftcal_sim::bench::ShaftState;
//! use shaftcal_sim::geocom::{TheodoliteConfig, serve_pty};
//! use shaftcal_sim::theodolite::{BenchTruth, Mirror, Sighting};
//!
//! let shafts = ShaftState::default();
//! let server = serve_pty(TheodoliteConfig::default(), shafts)?;
//! server
//!     .theodolite
//!     .set_target(Some(Sighting::autocollimation(BenchTruth::default(), Mirror::PPlusX)));
//! println!("theodolite on {}", server.path.display());
//! # Ok(()) }
//! ```

pub mod config;
pub mod device;
pub mod fault;
pub mod wire;

use std::io;
use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

use bytes::BytesMut;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::task::JoinHandle;
use tokio::time::{Instant, sleep_until};
use tokio_util::codec::Decoder;

pub use config::{Identity, TheodoliteConfig};
pub use device::{Device, Emit, Reading};
pub use fault::{Fault, ScheduledFault, Trigger};

use crate::bench::ShaftState;
use crate::pty::Pty;
use crate::theodolite::{Face, Sighting};

/// A cloneable handle on one simulated theodolite, shared by its server task and the bench (or
/// the simulated operator).
#[derive(Debug, Clone)]
pub struct SimTheodolite(Arc<Mutex<Device>>);

impl SimTheodolite {
    /// A new instrument watching the shafts `shafts`.
    pub fn new(config: TheodoliteConfig, shafts: ShaftState) -> Self {
        Self(Arc::new(Mutex::new(Device::new(config, shafts))))
    }

    /// Run `f` on the device state.
    pub fn with<R>(&self, f: impl FnOnce(&mut Device) -> R) -> R {
        f(&mut self.0.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// Put a target in view and set the telescope on it in the current face.
    pub fn set_target(&self, target: Option<Sighting>) {
        self.with(|d| d.set_target(target));
    }

    /// The operator turns a non-motorized instrument to the other face.
    pub fn operator_change_face(&self) {
        self.with(Device::operator_change_face);
    }

    /// The current face.
    pub fn face(&self) -> Face {
        self.with(|d| d.face())
    }

    /// Add a fault to the schedule.
    pub fn inject(&self, fault: ScheduledFault) {
        self.with(|d| d.config_mut().faults.push(fault));
    }
}

/// Why [`serve`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServeEnd {
    /// The client closed the stream.
    Eof,
    /// An injected [`Fault::Disconnect`] dropped the link.
    Disconnected,
}

/// The wire time of `n` bytes at `baud` (8N1: 10 bits per byte).
pub fn wire_time(n: usize, baud: u32) -> Duration {
    Duration::from_secs_f64(n as f64 * 10.0 / f64::from(baud.max(1)))
}

/// Serve GeoCOM on any byte stream until the peer closes it or a fault drops the link.
///
/// Requests are handled one at a time, like the instrument (geocom.md §2.1). Simulated time is
/// tokio time since the call, so paused-clock tests run positioning and late replies instantly.
/// With wire-time emulation a request is handled only once its last byte would have arrived, and
/// a reply is written once its last byte would have been sent.
pub async fn serve<T: AsyncRead + AsyncWrite + Unpin>(
    mut io: T,
    sim: SimTheodolite,
) -> io::Result<ServeEnd> {
    let start = Instant::now();
    let (max_line, baud) = sim.with(|d| (d.config().max_line, d.config().wire_baud));
    let mut lines = wire::LineAssembler::new(max_line);
    let mut buf = BytesMut::with_capacity(4096);
    // Wire-time bookkeeping: when the first byte of the pending line arrived, when the last
    // received byte would have finished arriving, and when the transmitter is free again.
    let mut head_arrival = start;
    let mut last_read = start;
    let mut rx_clock = start;
    let mut tx_free = start;
    loop {
        loop {
            let before = buf.len();
            let Some(line) = lines.decode(&mut buf)? else {
                break;
            };
            let mut now = Instant::now();
            if let Some(baud) = baud {
                rx_clock = rx_clock.max(head_arrival) + wire_time(before - buf.len(), baud);
                head_arrival = last_read;
                now = now.max(rx_clock);
                sleep_until(now).await;
            }
            let emits = sim.with(|d| d.handle_line(&line, now - start));
            for emit in emits {
                match emit {
                    Emit::Write { at, bytes } => {
                        let mut deadline = start + at;
                        if let Some(baud) = baud {
                            deadline = deadline.max(tx_free) + wire_time(bytes.len(), baud);
                            tx_free = deadline;
                        }
                        sleep_until(deadline).await;
                        io.write_all(&bytes).await?;
                        io.flush().await?;
                    }
                    Emit::Disconnect { at } => {
                        sleep_until(start + at).await;
                        return Ok(ServeEnd::Disconnected);
                    }
                }
            }
        }
        let was_empty = buf.is_empty();
        if io.read_buf(&mut buf).await? == 0 {
            return Ok(ServeEnd::Eof);
        }
        last_read = Instant::now();
        if was_empty {
            head_arrival = last_read;
        }
    }
}

/// A simulated theodolite served on a pseudo-terminal.
#[derive(Debug)]
pub struct PtyServer {
    /// The device path clients open (e.g. `/dev/pts/5`).
    pub path: PathBuf,
    /// The instrument, for the bench and the simulated operator.
    pub theodolite: SimTheodolite,
    /// The server task; it ends when a fault drops the link, or on an I/O error. Abort it to stop.
    pub task: JoinHandle<io::Result<ServeEnd>>,
}

/// Create a pseudo-terminal and serve a new simulated theodolite on it. Must be called inside a
/// tokio runtime.
pub fn serve_pty(config: TheodoliteConfig, shafts: ShaftState) -> io::Result<PtyServer> {
    serve_pty_with(SimTheodolite::new(config, shafts))
}

/// [`serve_pty`] for an existing instrument handle.
pub fn serve_pty_with(theodolite: SimTheodolite) -> io::Result<PtyServer> {
    let Pty {
        master,
        path,
        keepalive,
    } = Pty::open()?;
    let sim = theodolite.clone();
    let task = tokio::spawn(async move {
        let end = serve(master, sim).await;
        drop(keepalive);
        end
    });
    Ok(PtyServer {
        path,
        theodolite,
        task,
    })
}
