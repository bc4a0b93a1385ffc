//! An emulated SLCAN (Lawicel) USB-CAN adapter: the simulator plays the adapter *and* the bus.
//!
//! The host side speaks SLCAN over any byte stream (docs/protocols/canopen.md §5): `Sn` bit rate, `O` open,
//! `L` listen-only, `C` close, `t/T/r/R` transmit, `V`/`v`/`N` version and serial, `F` status
//! flags, `Zn` timestamps. Each line ends in CR (BEL also accepted); the adapter answers CR to
//! a valid command and BEL to an invalid one, like CANable firmware, unless
//! [`AdapterOptions::acks`] is off (python-can does not need them, and a host must not rely on
//! them). Received bus frames are sent as `tiiiLdd..` lines (with a 4-hex-digit millisecond
//! timestamp in `Z1` mode) while the channel is open.

use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};

use std::path::PathBuf;

use crate::bench::ShaftState;
use crate::canopen::{BusConfig, CanFrame, DriveControl, DriveLink};
use crate::clock::SimClock;

/// Adapter behaviour.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdapterOptions {
    /// Answer CR / BEL to each command (CANable style). Off: never answer (silent adapter).
    pub acks: bool,
    /// Start with the channel open (no `O` needed), for peers that never send one.
    pub open_at_start: bool,
}

impl Default for AdapterOptions {
    fn default() -> Self {
        Self {
            acks: true,
            open_at_start: false,
        }
    }
}

/// Longest command line accepted; longer garbage is dropped up to the next terminator.
const MAX_LINE: usize = 64;

fn hex(s: &[u8]) -> Option<u32> {
    if s.is_empty() {
        return None;
    }
    s.iter()
        .try_fold(0u32, |acc, &c| Some(acc << 4 | (c as char).to_digit(16)?))
}

/// Parse a host transmit line (`t`, `T`, `r`, `R`) into a frame.
pub fn parse_transmit(line: &[u8]) -> Option<CanFrame> {
    let (&kind, rest) = line.split_first()?;
    let (id_len, extended, rtr) = match kind {
        b't' => (3, false, false),
        b'T' => (8, true, false),
        b'r' => (3, false, true),
        b'R' => (8, true, true),
        _ => return None,
    };
    if rest.len() < id_len + 1 {
        return None;
    }
    let id = hex(&rest[..id_len])?;
    if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
        return None;
    }
    let dlc = (rest[id_len] as char).to_digit(10).filter(|&d| d <= 8)? as u8;
    let data = &rest[id_len + 1..];
    let mut frame = CanFrame {
        id,
        extended,
        rtr,
        len: dlc,
        data: [0; 8],
    };
    if rtr {
        return data.is_empty().then_some(frame);
    }
    if data.len() != usize::from(dlc) * 2 {
        return None;
    }
    for (i, pair) in data.chunks_exact(2).enumerate() {
        frame.data[i] = hex(pair)? as u8;
    }
    Some(frame)
}

/// Format a bus frame as a received-frame line, with the optional timestamp, CR-terminated.
pub fn format_frame(f: &CanFrame, timestamp_ms: Option<u16>) -> String {
    use std::fmt::Write as _;
    let mut s = String::with_capacity(32);
    let kind = match (f.extended, f.rtr) {
        (false, false) => 't',
        (true, false) => 'T',
        (false, true) => 'r',
        (true, true) => 'R',
    };
    s.push(kind);
    let _ = if f.extended {
        write!(s, "{:08X}{}", f.id, f.len)
    } else {
        write!(s, "{:03X}{}", f.id, f.len)
    };
    for b in f.data() {
        let _ = write!(s, "{b:02X}");
    }
    if let Some(t) = timestamp_ms {
        let _ = write!(s, "{t:04X}");
    }
    s.push('\r');
    s
}

/// The adapter's command state machine (sans-IO).
#[derive(Debug, Clone)]
pub struct Adapter {
    open: bool,
    timestamps: bool,
    listen_only: bool,
    opts: AdapterOptions,
}

/// What one host line asks of the adapter.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply {
    /// Bytes to write back to the host.
    pub bytes: Vec<u8>,
    /// A frame to put on the bus.
    pub frame: Option<CanFrame>,
}

impl Adapter {
    /// A closed adapter.
    pub fn new(opts: AdapterOptions) -> Self {
        Self {
            open: opts.open_at_start,
            timestamps: false,
            listen_only: false,
            opts,
        }
    }

    /// True while the channel is open.
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// The line to send the host for a bus frame, if the channel is open.
    pub fn on_bus_frame(&self, f: &CanFrame, elapsed: Duration) -> Option<String> {
        let ts = self
            .timestamps
            .then_some((elapsed.as_millis() % 60_000) as u16);
        self.open.then(|| format_frame(f, ts))
    }

    /// Handle one host line (without terminator).
    pub fn on_line(&mut self, line: &[u8]) -> Reply {
        let ok = |extra: &str| Reply {
            bytes: format!("{extra}\r").into_bytes(),
            frame: None,
        };
        let mut reply = match line {
            [] => Reply {
                bytes: Vec::new(),
                frame: None,
            },
            [b'S', b'0'..=b'8'] => ok(""),
            [b's', ..] if line.len() == 5 || line.len() == 7 => ok(""),
            [b'O'] => {
                self.open = true;
                self.listen_only = false;
                ok("")
            }
            [b'L'] => {
                self.open = true;
                self.listen_only = true;
                ok("")
            }
            [b'C'] => {
                self.open = false;
                ok("")
            }
            [b'V'] => ok("V1013"),
            [b'v'] => ok("v0101"),
            [b'N'] => ok("NSIM1"),
            [b'F'] => ok("F00"),
            [b'Z', b'0'] => {
                self.timestamps = false;
                ok("")
            }
            [b'Z', b'1'] => {
                self.timestamps = true;
                ok("")
            }
            [b'M' | b'm', ..] if line.len() == 9 => ok(""),
            [b't' | b'T' | b'r' | b'R', ..] => match parse_transmit(line) {
                // CANable answers a bare CR (Lawicel-type adapters `z`/`Z` + CR; hosts
                // must accept either, or nothing).
                Some(f) if self.open && !self.listen_only => Reply {
                    bytes: b"\r".to_vec(),
                    frame: Some(f),
                },
                _ => Reply {
                    bytes: vec![0x07],
                    frame: None,
                },
            },
            _ => Reply {
                bytes: vec![0x07],
                frame: None,
            },
        };
        if !self.opts.acks {
            reply.bytes.clear();
        }
        reply
    }
}

/// Serve `link` as an SLCAN adapter on `stream` until the stream closes (EOF or EIO, which a
/// pseudo-terminal master reports when the last slave closes) or the drives stop.
pub async fn serve<S>(stream: S, mut link: DriveLink, opts: AdapterOptions) -> std::io::Result<()>
where
    S: AsyncRead + AsyncWrite + Unpin,
{
    let (mut r, mut w) = tokio::io::split(stream);
    let mut adapter = Adapter::new(opts);
    let start = tokio::time::Instant::now();
    let mut buf = Vec::with_capacity(MAX_LINE);
    let mut discarding = false;
    let mut chunk = [0u8; 512];
    loop {
        tokio::select! {
            n = r.read(&mut chunk) => {
                let n = match n {
                    Ok(0) => return Ok(()),
                    Ok(n) => n,
                    Err(e) if e.raw_os_error() == Some(5) => return Ok(()),
                    Err(e) => return Err(e),
                };
                let mut out = Vec::new();
                for &b in &chunk[..n] {
                    if b == b'\r' || b == 0x07 {
                        if !std::mem::take(&mut discarding) {
                            let line: Vec<u8> =
                                buf.iter().copied().filter(|&c| c != b'\n').collect();
                            let reply = adapter.on_line(&line);
                            out.extend_from_slice(&reply.bytes);
                            if let Some(f) = reply.frame
                                && link.to_drives.send(f).await.is_err()
                            {
                                return Ok(());
                            }
                        }
                        buf.clear();
                    } else if buf.len() >= MAX_LINE {
                        buf.clear();
                        discarding = true;
                    } else if !discarding {
                        buf.push(b);
                    }
                }
                if !out.is_empty() {
                    w.write_all(&out).await?;
                    w.flush().await?;
                }
            }
            f = link.from_drives.recv() => {
                let Some(f) = f else { return Ok(()) };
                let mut out = String::new();
                if let Some(l) = adapter.on_bus_frame(&f, start.elapsed()) {
                    out.push_str(&l);
                }
                // Drain what is already queued into one write.
                while let Ok(f) = link.from_drives.try_recv() {
                    if let Some(l) = adapter.on_bus_frame(&f, start.elapsed()) {
                        out.push_str(&l);
                    }
                }
                if !out.is_empty() {
                    w.write_all(out.as_bytes()).await?;
                    w.flush().await?;
                }
            }
        }
    }
}

/// A running simulated CAN link on a pseudo-terminal.
#[derive(Debug)]
pub struct PtyHandle {
    /// Fault injection and status.
    pub control: DriveControl,
    /// The adapter task (ends when the drives stop or the pseudo-terminal fails).
    pub task: tokio::task::JoinHandle<std::io::Result<()>>,
}

/// Serve the drives of `config` behind an emulated SLCAN adapter on a new pseudo-terminal.
/// Returns the slave path (what `shaftcal` or python-can open, e.g. `/dev/pts/7`) and the
/// handle. The pseudo-terminal stays open until the task is aborted.
pub fn serve_pty(config: BusConfig, shafts: ShaftState) -> std::io::Result<(PathBuf, PtyHandle)> {
    serve_pty_with_clock(config, shafts, SimClock::new())
}

/// [`serve_pty`] on the simulated clock `clock` ([`spawn_drives_with_clock`](crate::canopen::spawn_drives_with_clock)).
pub fn serve_pty_with_clock(
    config: BusConfig,
    shafts: ShaftState,
    clock: SimClock,
) -> std::io::Result<(PathBuf, PtyHandle)> {
    let pty = crate::pty::Pty::open()?;
    let path = pty.path.clone();
    let (link, control, drives) = crate::canopen::spawn_drives_with_clock(config, shafts, clock);
    let task = tokio::spawn(async move {
        let keepalive = pty.keepalive;
        let r = serve(pty.master, link, AdapterOptions::default()).await;
        drives.abort();
        drop(keepalive);
        r
    });
    Ok((path, PtyHandle { control, task }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn commands_and_acks() {
        let mut a = Adapter::new(AdapterOptions::default());
        assert_eq!(a.on_line(b"t00020105").bytes, b"\x07", "closed: refused");
        assert_eq!(a.on_line(b"C").bytes, b"\r");
        assert_eq!(a.on_line(b"S8").bytes, b"\r");
        assert_eq!(a.on_line(b"S9").bytes, b"\x07");
        assert_eq!(a.on_line(b"O").bytes, b"\r");
        assert_eq!(a.on_line(b"O").bytes, b"\r", "repeated O tolerated");
        assert_eq!(a.on_line(b"").bytes, b"", "empty line tolerated");
        assert_eq!(a.on_line(b"V").bytes, b"V1013\r");
        let r = a.on_line(b"t00020105");
        assert_eq!(r.bytes, b"\r");
        assert_eq!(r.frame, Some(CanFrame::standard(0, &[1, 5])));
        assert_eq!(a.on_line(b"t0002010").frame, None, "odd data length");
        assert_eq!(a.on_line(b"t8000").frame, None, "id out of range");
        let r = a.on_line(b"R1ABCDEF02");
        assert!(r.frame.unwrap().rtr && r.frame.unwrap().extended);
        let mut quiet = Adapter::new(AdapterOptions {
            acks: false,
            open_at_start: true,
        });
        let r = quiet.on_line(b"t705100");
        assert!(r.bytes.is_empty());
        assert_eq!(r.frame.unwrap().id, 0x705);
    }

    #[test]
    fn frame_lines() {
        let f = CanFrame::standard(0x585, &[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]);
        assert_eq!(format_frame(&f, None), "t58584300100092010200\r");
        assert_eq!(
            format_frame(&f, Some(0xEA5F)),
            "t58584300100092010200EA5F\r"
        );
        let mut a = Adapter::new(AdapterOptions::default());
        assert_eq!(a.on_bus_frame(&f, Duration::ZERO), None, "closed");
        a.on_line(b"O");
        a.on_line(b"Z1");
        assert_eq!(
            a.on_bus_frame(
                &CanFrame::standard(0x705, &[0x7F]),
                Duration::from_millis(60_001)
            ),
            Some("t70517F0001\r".to_owned())
        );
    }

    proptest! {
        #[test]
        fn never_panics(line in proptest::collection::vec(any::<u8>(), 0..40)) {
            let mut a = Adapter::new(AdapterOptions::default());
            a.on_line(b"O");
            let _ = a.on_line(&line);
        }

        #[test]
        fn round_trip(id in 0u16..0x800, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let f = CanFrame::standard(id, &data);
            let line = format_frame(&f, None);
            prop_assert_eq!(parse_transmit(line.trim_end().as_bytes()), Some(f));
        }
    }
}
