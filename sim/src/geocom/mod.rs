//! The simulated Leica GeoCOM theodolite: the device half of the protocol, written from
//! `docs/protocols/geocom.md` (this crate never uses the driver's code), served on any byte stream or on a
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
pub mod tcp;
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
pub use fault::{Fault, FiredFault, ScheduledFault, Trigger};
pub use tcp::{TcpServer, bind_tcp};

use crate::bench::ShaftState;
use crate::clock::SimClock;
use crate::pty::Pty;
use crate::theodolite::{Face, Sighting};

/// A cloneable handle on one simulated theodolite, shared by its server tasks (one per
/// transport or connection) and the bench (or the simulated operator).
#[derive(Debug, Clone)]
pub struct SimTheodolite {
    device: Arc<Mutex<Device>>,
    clock: SimClock,
    fired: Arc<Mutex<Option<FaultSink>>>,
}

/// Where a theodolite reports the faults that fired (see [`SimTheodolite::report_faults`]).
pub type FaultSink = tokio::sync::mpsc::UnboundedSender<FiredFault>;

impl SimTheodolite {
    /// A new instrument watching the shafts `shafts`, on its own simulated clock.
    pub fn new(config: TheodoliteConfig, shafts: ShaftState) -> Self {
        Self::with_clock(config, shafts, SimClock::new())
    }

    /// A new instrument on the simulated clock `clock` (shared with the rest of a bench, so
    /// that a pause or a change of rate applies to all of it).
    pub fn with_clock(config: TheodoliteConfig, shafts: ShaftState, clock: SimClock) -> Self {
        Self {
            device: Arc::new(Mutex::new(Device::new(config, shafts))),
            clock,
            fired: Arc::new(Mutex::new(None)),
        }
    }

    /// Run `f` on the device state.
    pub fn with<R>(&self, f: impl FnOnce(&mut Device) -> R) -> R {
        f(&mut self.device.lock().unwrap_or_else(PoisonError::into_inner))
    }

    /// The instrument's simulated clock.
    pub fn clock(&self) -> &SimClock {
        &self.clock
    }

    /// Send every fault that fires from now on to `sink` (replacing an earlier one).
    pub fn report_faults(&self, sink: FaultSink) {
        *self.fired.lock().unwrap_or_else(PoisonError::into_inner) = Some(sink);
    }

    fn forward_fired(&self, fired: Vec<FiredFault>) {
        if fired.is_empty() {
            return;
        }
        if let Some(sink) = &*self.fired.lock().unwrap_or_else(PoisonError::into_inner) {
            for f in fired {
                let _ = sink.send(f);
            }
        }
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

    /// Remove every scheduled fault; returns how many there were.
    pub fn clear_faults(&self) -> usize {
        self.with(|d| std::mem::take(&mut d.config_mut().faults).len())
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
/// Requests are handled one at a time, like the instrument (docs/protocols/geocom.md §2.1). The
/// instrument's own time (positioning, measuring, late replies) is the theodolite's
/// [`SimClock`], so paused-clock tests run it instantly and a paused simulation holds every reply
/// not yet scheduled; a reply already scheduled keeps its time.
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
                // The request is complete once its last byte would have arrived; the instrument
                // starts on it then. No need to wait here: the reply's deadline includes it.
                rx_clock = rx_clock.max(head_arrival) + wire_time(before - buf.len(), baud);
                head_arrival = last_read;
                now = now.max(rx_clock);
            }
            let sim_now = sim.clock.at(now);
            let (emits, fired) = sim.with(|d| (d.handle_line(&line, sim_now), d.take_fired()));
            sim.forward_fired(fired);
            for emit in emits {
                match emit {
                    Emit::Write { at, bytes } => {
                        let mut deadline = match sim.clock.real_at(at) {
                            Some(real) => real,
                            None => {
                                sim.clock.sleep_until(at).await;
                                Instant::now()
                            }
                        };
                        if let Some(baud) = baud {
                            deadline = deadline.max(tx_free) + wire_time(bytes.len(), baud);
                            tx_free = deadline;
                        }
                        wait_until(deadline, baud.is_some()).await;
                        io.write_all(&bytes).await?;
                        io.flush().await?;
                    }
                    Emit::Disconnect { at } => {
                        sim.clock.sleep_until(at).await;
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

/// Wait until `deadline` (tokio time). Deadlines already passed return at once (a tokio sleep
/// would still wait for the next timer tick). With `precise`, the last 2 ms are slept on a
/// blocking thread, because tokio's timer fires up to a millisecond late, which is 8 % of a
/// GetAngle exchange at 115200 baud.
async fn wait_until(deadline: Instant, precise: bool) {
    const FINE: Duration = Duration::from_millis(2);
    let now = Instant::now();
    if deadline <= now {
        return;
    }
    if !precise {
        sleep_until(deadline).await;
        return;
    }
    if deadline - now > FINE {
        sleep_until(deadline - FINE).await;
    }
    let rest = deadline.saturating_duration_since(Instant::now());
    if !rest.is_zero() {
        let _ = tokio::task::spawn_blocking(move || std::thread::sleep(rest)).await;
    }
    // In real time the deadline has passed now. Under a paused test clock the blocking sleep did
    // not move tokio's clock, so finish on it (this also never spins).
    if Instant::now() < deadline {
        sleep_until(deadline).await;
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

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::AsyncBufReadExt;

    #[tokio::test(start_paused = true)]
    async fn wire_time_emulation_in_virtual_time() {
        let cfg = TheodoliteConfig {
            wire_baud: Some(9600),
            ..TheodoliteConfig::default()
        };
        let (client, server) = tokio::io::duplex(1024);
        tokio::spawn(serve(
            server,
            SimTheodolite::new(cfg, ShaftState::default()),
        ));
        let (rd, mut wr) = tokio::io::split(client);
        let mut rd = tokio::io::BufReader::new(rd);
        let request = b"\n%R1Q,5004,1:\r\n";
        let t0 = Instant::now();
        wr.write_all(request).await.unwrap();
        let mut line = String::new();
        rd.read_line(&mut line).await.unwrap();
        assert_eq!(line, "%R1P,0,1:0,\"TM30\"\r\n");
        let expect = wire_time(request.len() + line.len(), 9600);
        let got = Instant::now() - t0;
        assert!(
            got >= expect && got < expect + Duration::from_millis(2),
            "{got:?} vs {expect:?}"
        );
    }

    #[tokio::test(start_paused = true)]
    async fn a_paused_clock_holds_the_measurement_and_a_silent_fault_lasts_until_cleared() {
        let cfg = TheodoliteConfig {
            measure_time: 1.0,
            ..TheodoliteConfig::default()
        };
        let sim = SimTheodolite::new(cfg, ShaftState::default());
        let (sink, mut fired) = tokio::sync::mpsc::unbounded_channel();
        sim.report_faults(sink);
        let (client, server) = tokio::io::duplex(4096);
        tokio::spawn(serve(server, sim.clone()));
        let (rd, mut wr) = tokio::io::split(client);
        let mut rd = tokio::io::BufReader::new(rd);
        sim.clock().set_rate(0.0).unwrap();
        // TMC_GetAngle1 takes the instrument's measuring time: held while paused.
        wr.write_all(b"%R1Q,2003:1\r\n").await.unwrap();
        let mut line = String::new();
        let held = tokio::time::timeout(Duration::from_secs(30), rd.read_line(&mut line)).await;
        assert!(held.is_err(), "answered while paused: {line}");
        sim.clock().set_rate(1.0).unwrap();
        rd.read_line(&mut line).await.unwrap();
        assert!(line.starts_with("%R1P,0,0:0,"), "{line}");
        // Silent from the next request on, until cleared.
        let next = sim.with(|d| d.lines()) + 1;
        sim.inject(ScheduledFault {
            trigger: Trigger::From { n: next },
            fault: Fault::NoReply,
        });
        for _ in 0..3 {
            wr.write_all(b"%R1Q,5004:\r\n").await.unwrap();
            line.clear();
            let r = tokio::time::timeout(Duration::from_secs(5), rd.read_line(&mut line)).await;
            assert!(r.is_err(), "silent: {line}");
        }
        assert_eq!(fired.recv().await.unwrap().line, next);
        assert_eq!(sim.clear_faults(), 1);
        wr.write_all(b"%R1Q,5004:\r\n").await.unwrap();
        line.clear();
        rd.read_line(&mut line).await.unwrap();
        assert_eq!(line, "%R1P,0,0:0,\"TM30\"\r\n");
    }

    #[tokio::test(start_paused = true)]
    async fn serve_ends_on_eof() {
        let (client, server) = tokio::io::duplex(64);
        let task = tokio::spawn(serve(
            server,
            SimTheodolite::new(TheodoliteConfig::default(), ShaftState::default()),
        ));
        drop(client);
        assert_eq!(task.await.unwrap().unwrap(), ServeEnd::Eof);
    }
}
