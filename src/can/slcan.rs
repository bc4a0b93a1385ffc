//! SLCAN (Lawicel serial-line CAN ASCII) host over any byte stream.
//!
//! Line formats (docs/protocols/canopen.md §5.1–5.2), each line terminated by CR (0x0D) or BEL (0x07):
//!
//! ```text
//! tiiiL dd..      11-bit data frame, 3 hex digits id, DLC '0'..'8', 2 hex digits per byte
//! TiiiiiiiiL dd.. 29-bit data frame, 8 hex digits id
//! riiiL / RiiiiiiiiL   remote frames (no data)
//! [ssss]          optional trailing 4-hex-digit timestamp on received frames (ms, Z1 mode)
//! e<len><codes>   error line (newer adapters), s<a|w|p|b><rx3><tx3> state line
//! ```
//!
//! The host never waits for acknowledgements: CANable firmware answers CR after every line,
//! python-can answers nothing (§5.3). Lines of at most 4 characters (`z`, `Z`, empty acks) and
//! any line that is not a frame, error or state line (echoed `O`, `S6`, version replies) are
//! skipped, following the Linux kernel's `slc_bump`.

use std::time::Duration;

use bytes::{Buf, BytesMut};
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, ReadHalf, WriteHalf};

use super::{BusError, CanBus, CanId, CanRx, CanTx, Frame};

/// Longest line we accept. The longest valid one is `T` + 8 + 1 + 16 + 4 = 30 characters;
/// anything longer is garbage and is discarded up to the next terminator (bounded buffer).
pub const MAX_LINE: usize = 64;

/// Standard SLCAN bit rates (`S0`..`S8`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bitrate {
    /// `S0`, 10 kbit/s.
    K10,
    /// `S1`, 20 kbit/s.
    K20,
    /// `S2`, 50 kbit/s.
    K50,
    /// `S3`, 100 kbit/s.
    K100,
    /// `S4`, 125 kbit/s.
    K125,
    /// `S5`, 250 kbit/s.
    K250,
    /// `S6`, 500 kbit/s.
    K500,
    /// `S7`: 800 kbit/s on Lawicel adapters and the Linux kernel, 750 kbit/s on CANable
    /// firmware and in python-can (§5.1).
    K800,
    /// `S8`, 1 Mbit/s.
    M1,
}

impl Bitrate {
    /// The `Sn` command without terminator.
    pub fn command(self) -> &'static str {
        match self {
            Self::K10 => "S0",
            Self::K20 => "S1",
            Self::K50 => "S2",
            Self::K100 => "S3",
            Self::K125 => "S4",
            Self::K250 => "S5",
            Self::K500 => "S6",
            Self::K800 => "S7",
            Self::M1 => "S8",
        }
    }

    /// Every rate, `S0` … `S8`.
    pub const ALL: [Bitrate; 9] = [
        Self::K10,
        Self::K20,
        Self::K50,
        Self::K100,
        Self::K125,
        Self::K250,
        Self::K500,
        Self::K800,
        Self::M1,
    ];

    /// Every rate in bit/s, comma-separated, for messages.
    pub fn list() -> String {
        Self::ALL.map(|b| b.bps().to_string()).join(", ")
    }

    /// The nominal rate, bit/s (`S7` as 800 kbit/s).
    pub fn bps(self) -> u32 {
        match self {
            Self::K10 => 10_000,
            Self::K20 => 20_000,
            Self::K50 => 50_000,
            Self::K100 => 100_000,
            Self::K125 => 125_000,
            Self::K250 => 250_000,
            Self::K500 => 500_000,
            Self::K800 => 800_000,
            Self::M1 => 1_000_000,
        }
    }

    /// The bit rate for a bits-per-second value, if it is one of the standard codes.
    pub fn from_bps(bps: u32) -> Option<Self> {
        Some(match bps {
            10_000 => Self::K10,
            20_000 => Self::K20,
            50_000 => Self::K50,
            100_000 => Self::K100,
            125_000 => Self::K125,
            250_000 => Self::K250,
            500_000 => Self::K500,
            750_000 | 800_000 => Self::K800,
            1_000_000 => Self::M1,
            _ => return None,
        })
    }
}

/// Why a line was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    /// Shorter than the frame kind needs.
    #[error("line too short")]
    TooShort,
    /// Longer than [`MAX_LINE`].
    #[error("line longer than {MAX_LINE} characters")]
    TooLong,
    /// A character that is not a hex digit where one is required.
    #[error("invalid hex digit")]
    BadHex,
    /// DLC outside '0'..'8'.
    #[error("invalid DLC")]
    BadDlc,
    /// Identifier out of range for its kind.
    #[error("identifier out of range")]
    BadId,
    /// Characters after the data that are not a 4-digit timestamp.
    #[error("trailing characters")]
    Trailing,
}

/// What one received line means.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Event {
    /// A received CAN frame.
    Frame(Frame),
    /// The adapter reports bus-off (`sb...`).
    BusOff,
    /// The adapter reports a controller error or a warning/passive state.
    Controller(String),
}

fn hex_val(c: u8) -> Result<u32, LineError> {
    (c as char).to_digit(16).ok_or(LineError::BadHex)
}

fn hex_num(s: &[u8]) -> Result<u32, LineError> {
    s.iter()
        .try_fold(0u32, |acc, &c| Ok(acc << 4 | hex_val(c)?))
}

/// Parse one line (without its terminator). `Ok(None)` for lines that are skipped (acks,
/// echoed commands, version replies).
pub fn parse_line(line: &[u8]) -> Result<Option<Event>, LineError> {
    if line.len() > MAX_LINE {
        return Err(LineError::TooLong);
    }
    let Some(&kind) = line.first() else {
        return Ok(None);
    };
    let (id_len, remote, extended) = match kind {
        b't' => (3, false, false),
        b'T' => (8, false, true),
        b'r' => (3, true, false),
        b'R' => (8, true, true),
        b'e' if line.len() > 1 => {
            return Ok(Some(Event::Controller(
                String::from_utf8_lossy(line).into_owned(),
            )));
        }
        b's' if line.len() > 1 => {
            return Ok(Some(match line[1] {
                b'b' => Event::BusOff,
                b'a' => return Ok(None),
                _ => Event::Controller(String::from_utf8_lossy(line).into_owned()),
            }));
        }
        _ => return Ok(None),
    };
    // Kernel rule: lines of at most 4 characters are acks or noise, never frames.
    if line.len() <= 4 {
        return Ok(None);
    }
    if line.len() < 1 + id_len + 1 {
        return Err(LineError::TooShort);
    }
    let raw = hex_num(&line[1..1 + id_len])?;
    let id = if extended {
        CanId::extended(raw)
    } else {
        u16::try_from(raw).ok().and_then(CanId::standard)
    }
    .ok_or(LineError::BadId)?;
    let dlc_c = line[1 + id_len];
    if !(b'0'..=b'8').contains(&dlc_c) {
        return Err(LineError::BadDlc);
    }
    let dlc = dlc_c - b'0';
    let mut rest = &line[2 + id_len..];
    let frame = if remote {
        Frame::remote(id, dlc).ok_or(LineError::BadDlc)?
    } else {
        let n = usize::from(dlc) * 2;
        if rest.len() < n {
            return Err(LineError::TooShort);
        }
        let mut data = [0u8; 8];
        for (i, pair) in rest[..n].chunks_exact(2).enumerate() {
            data[i] = (hex_num(pair)?) as u8;
        }
        rest = &rest[n..];
        Frame::new(id, &data[..usize::from(dlc)]).ok_or(LineError::BadDlc)?
    };
    match rest.len() {
        0 => {}
        4 => {
            hex_num(rest)?;
        }
        _ => return Err(LineError::Trailing),
    }
    Ok(Some(Event::Frame(frame)))
}

/// Encode a frame as an SLCAN transmit line, CR-terminated, upper-case hex.
pub fn encode_frame(frame: &Frame, out: &mut Vec<u8>) {
    use std::io::Write as _;
    let (kind, id) = match (frame.id(), frame.is_remote()) {
        (CanId::Standard(id), false) => ('t', format!("{id:03X}")),
        (CanId::Extended(id), false) => ('T', format!("{id:08X}")),
        (CanId::Standard(id), true) => ('r', format!("{id:03X}")),
        (CanId::Extended(id), true) => ('R', format!("{id:08X}")),
    };
    // Writing to a Vec cannot fail.
    let _ = write!(out, "{kind}{id}{}", frame.dlc());
    for b in frame.data() {
        let _ = write!(out, "{b:02X}");
    }
    out.push(b'\r');
}

/// Splits a byte stream into lines at CR or BEL, with a bounded buffer.
#[derive(Debug, Default)]
pub struct LineSplitter {
    buf: BytesMut,
    discarding: bool,
}

impl LineSplitter {
    /// Append received bytes.
    pub fn extend(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete line, `Err(TooLong)` once per over-long line, `None` if more bytes
    /// are needed.
    pub fn next_line(&mut self) -> Option<Result<BytesMut, LineError>> {
        loop {
            match self.buf.iter().position(|&b| b == b'\r' || b == b'\x07') {
                Some(pos) => {
                    let line = self.buf.split_to(pos);
                    self.buf.advance(1);
                    if std::mem::take(&mut self.discarding) {
                        continue;
                    }
                    if line.len() > MAX_LINE {
                        return Some(Err(LineError::TooLong));
                    }
                    // Tolerate LF from CR-LF peers.
                    let mut line = line;
                    while line.first() == Some(&b'\n') {
                        line.advance(1);
                    }
                    return Some(Ok(line));
                }
                None if self.buf.len() > MAX_LINE => {
                    self.buf.clear();
                    if !self.discarding {
                        self.discarding = true;
                        return Some(Err(LineError::TooLong));
                    }
                    return None;
                }
                None => return None,
            }
        }
    }
}

/// An SLCAN adapter on a byte stream.
#[derive(Debug)]
pub struct SlcanBus<S> {
    stream: S,
    tx_timeout: Duration,
}

impl<S: AsyncRead + AsyncWrite + Send + 'static> SlcanBus<S> {
    /// Configure and open the channel: writes `C`, `S<n>`, `O` (each CR-terminated) and does
    /// not wait for any acknowledgement (docs/protocols/canopen.md §5.2, `slc_open`).
    pub async fn open(mut stream: S, bitrate: Bitrate) -> Result<Self, BusError>
    where
        S: Unpin,
    {
        let init = format!("C\r{}\rO\r", bitrate.command());
        stream.write_all(init.as_bytes()).await?;
        stream.flush().await?;
        Ok(Self {
            stream,
            tx_timeout: Duration::from_secs(1),
        })
    }

    /// Take a stream whose adapter is already open (no bytes written).
    pub fn attach(stream: S) -> Self {
        Self {
            stream,
            tx_timeout: Duration::from_secs(1),
        }
    }

    /// Bound on every write (default 1 s, like the kernel's `slcan_transmit_cmd`).
    pub fn with_tx_timeout(mut self, timeout: Duration) -> Self {
        self.tx_timeout = timeout;
        self
    }
}

impl SlcanBus<tokio_serial::SerialStream> {
    /// Open a serial port (USB CDC adapter or pseudo-terminal) at `path` and the adapter on it.
    pub async fn open_serial(path: &str, bitrate: Bitrate) -> Result<Self, BusError> {
        use tokio_serial::SerialPortBuilderExt as _;
        let port = tokio_serial::new(path, 115_200)
            .open_native_async()
            .map_err(std::io::Error::from)?;
        Self::open(port, bitrate).await
    }
}

impl<S: AsyncRead + AsyncWrite + Send + 'static> CanBus for SlcanBus<S> {
    type Tx = SlcanTx<S>;
    type Rx = SlcanRx<S>;
    fn split(self) -> (SlcanTx<S>, SlcanRx<S>) {
        let (r, w) = tokio::io::split(self.stream);
        (
            SlcanTx {
                w,
                timeout: self.tx_timeout,
                buf: Vec::with_capacity(32),
            },
            SlcanRx {
                r,
                lines: LineSplitter::default(),
            },
        )
    }
}

/// Sending half of an [`SlcanBus`].
#[derive(Debug)]
pub struct SlcanTx<S> {
    w: WriteHalf<S>,
    timeout: Duration,
    buf: Vec<u8>,
}

impl<S: AsyncRead + AsyncWrite + Send + 'static> SlcanTx<S> {
    async fn write_raw(&mut self, bytes: &[u8]) -> Result<(), BusError> {
        let w = &mut self.w;
        let io = async {
            w.write_all(bytes).await?;
            w.flush().await
        };
        match tokio::time::timeout(self.timeout, io).await {
            Ok(r) => r.map_err(map_io),
            Err(_) => Err(BusError::TxTimeout(self.timeout)),
        }
    }
}

impl<S: AsyncRead + AsyncWrite + Send + 'static> CanTx for SlcanTx<S> {
    async fn send(&mut self, frame: Frame) -> Result<(), BusError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        encode_frame(&frame, &mut buf);
        let r = self.write_raw(&buf).await;
        self.buf = buf;
        r
    }

    /// Close the channel (`C`).
    async fn close(&mut self) -> Result<(), BusError> {
        self.write_raw(b"C\r").await
    }
}

/// Receiving half of an [`SlcanBus`].
#[derive(Debug)]
pub struct SlcanRx<S> {
    r: ReadHalf<S>,
    lines: LineSplitter,
}

fn map_io(e: std::io::Error) -> BusError {
    // EIO: the last slave fd of a pseudo-terminal closed (docs/protocols/canopen.md §5.4).
    if e.raw_os_error() == Some(5) || e.kind() == std::io::ErrorKind::BrokenPipe {
        BusError::Closed
    } else {
        BusError::Io(e)
    }
}

impl<S: AsyncRead + AsyncWrite + Send + 'static> CanRx for SlcanRx<S> {
    async fn recv(&mut self) -> Result<Frame, BusError> {
        let mut chunk = [0u8; 256];
        loop {
            while let Some(line) = self.lines.next_line() {
                let line = line.map_err(|reason| BusError::Slcan {
                    line: String::new(),
                    reason,
                })?;
                match parse_line(&line) {
                    Ok(Some(Event::Frame(f))) => return Ok(f),
                    Ok(Some(Event::BusOff)) => return Err(BusError::BusOff),
                    Ok(Some(Event::Controller(s))) => return Err(BusError::Controller(s)),
                    Ok(None) => {}
                    Err(reason) => {
                        return Err(BusError::Slcan {
                            line: String::from_utf8_lossy(&line).into_owned(),
                            reason,
                        });
                    }
                }
            }
            // `read` is cancel-safe: bytes are only consumed when the future completes.
            let n = self.r.read(&mut chunk).await.map_err(map_io)?;
            if n == 0 {
                return Err(BusError::Closed);
            }
            self.lines.extend(&chunk[..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn frame(line: &str) -> Frame {
        match parse_line(line.as_bytes()) {
            Ok(Some(Event::Frame(f))) => f,
            other => panic!("{line}: {other:?}"),
        }
    }

    #[test]
    fn kernel_examples() {
        assert_eq!(frame("t1230"), Frame::standard(0x123, &[]).unwrap());
        assert_eq!(
            frame("t4563112233"),
            Frame::standard(0x456, &[0x11, 0x22, 0x33]).unwrap()
        );
        assert_eq!(
            frame("T12ABCDEF2AA55"),
            Frame::new(CanId::Extended(0x12AB_CDEF), &[0xAA, 0x55]).unwrap()
        );
        assert_eq!(
            frame("r1230"),
            Frame::remote(CanId::Standard(0x123), 0).unwrap()
        );
        assert_eq!(
            frame("R12ABCDEF3"),
            Frame::remote(CanId::Extended(0x12AB_CDEF), 3).unwrap()
        );
    }

    #[test]
    fn transcript_line_lower_case_and_timestamp() {
        // The §1.3 transcript reply to an upload of 0x1000.
        let f = frame("t58584300100092010200");
        assert_eq!(f.data(), &[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]);
        // lower-case hex and a trailing timestamp.
        let g = frame("t58584300100092010200ea5f");
        assert_eq!(g.id(), CanId::Standard(0x585));
        assert_eq!(g.data(), &[0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]);
    }

    #[test]
    fn skipped_and_rejected_lines() {
        for l in ["", "z", "Z", "O", "S6", "V1013", "N1234", "F00", "sa000000"] {
            assert_eq!(parse_line(l.as_bytes()), Ok(None), "{l}");
        }
        assert_eq!(parse_line(b"sb256256"), Ok(Some(Event::BusOff)));
        assert!(matches!(parse_line(b"e1a"), Ok(Some(Event::Controller(_)))));
        assert_eq!(parse_line(b"t12391122"), Err(LineError::BadDlc));
        assert_eq!(parse_line(b"t1231"), Err(LineError::TooShort));
        assert_eq!(parse_line(b"t80010"), Err(LineError::BadId));
        assert_eq!(parse_line(b"T2000000000"), Err(LineError::BadId));
        assert_eq!(parse_line(b"t1232AAB"), Err(LineError::TooShort));
        assert_eq!(parse_line(b"t1231GG"), Err(LineError::BadHex));
        assert_eq!(parse_line(b"t1231AA123"), Err(LineError::Trailing));
    }

    #[test]
    fn encode_lines() {
        let mut out = Vec::new();
        encode_frame(
            &Frame::standard(0x605, &[0x40, 0x00, 0x10, 0, 0, 0, 0, 0]).unwrap(),
            &mut out,
        );
        encode_frame(&Frame::standard(0x000, &[0x01, 0x05]).unwrap(), &mut out);
        encode_frame(
            &Frame::remote(CanId::Extended(0x1ABCDEF), 2).unwrap(),
            &mut out,
        );
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "t60584000100000000000\rt00020105\rR01ABCDEF2\r"
        );
    }

    #[test]
    fn splitter_cr_bel_and_overlong() {
        let mut s = LineSplitter::default();
        s.extend(b"t1230\r\x07\nt4561AA\x07");
        assert_eq!(&s.next_line().unwrap().unwrap()[..], b"t1230");
        assert_eq!(&s.next_line().unwrap().unwrap()[..], b"");
        assert_eq!(&s.next_line().unwrap().unwrap()[..], b"t4561AA");
        assert!(s.next_line().is_none());
        s.extend(&[b'x'; 100]);
        assert_eq!(s.next_line(), Some(Err(LineError::TooLong)));
        assert!(s.next_line().is_none());
        s.extend(b"xxx\rt1230\r");
        assert_eq!(&s.next_line().unwrap().unwrap()[..], b"t1230");
    }

    #[tokio::test]
    async fn bus_over_duplex_without_acks() {
        let (host, mut dev) = tokio::io::duplex(256);
        let bus = SlcanBus::open(host, Bitrate::M1).await.unwrap();
        let (mut tx, mut rx) = bus.split();
        let mut buf = [0u8; 64];
        let n = dev.read(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"C\rS8\rO\r");
        tx.send(Frame::standard(0x000, &[1, 5]).unwrap())
            .await
            .unwrap();
        let n = dev.read(&mut buf).await.unwrap();
        assert_eq!(&buf[..n], b"t00020105\r");
        // The adapter sends an ack, noise and a frame split across writes.
        dev.write_all(b"\rz\rt70").await.unwrap();
        dev.write_all(b"5105\r").await.unwrap();
        assert_eq!(
            rx.recv().await.unwrap(),
            Frame::standard(0x705, &[0x05]).unwrap()
        );
        dev.write_all(b"t70510G\rt7051").await.unwrap();
        assert!(matches!(rx.recv().await, Err(BusError::Slcan { .. })));
        dev.write_all(b"7F\r").await.unwrap();
        assert_eq!(rx.recv().await.unwrap().data(), &[0x7F]);
        drop(dev);
        assert!(matches!(rx.recv().await, Err(BusError::Closed)));
    }

    fn arb_frame() -> impl Strategy<Value = Frame> {
        (
            any::<bool>(),
            any::<bool>(),
            any::<u32>(),
            proptest::collection::vec(any::<u8>(), 0..=8),
        )
            .prop_map(|(ext, rtr, id, data)| {
                let id = if ext {
                    CanId::Extended(id & CanId::MAX_EXTENDED)
                } else {
                    CanId::Standard((id & 0x7FF) as u16)
                };
                if rtr {
                    Frame::remote(id, data.len() as u8).unwrap()
                } else {
                    Frame::new(id, &data).unwrap()
                }
            })
    }

    proptest! {
        #[test]
        fn parse_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            let _ = parse_line(&bytes);
        }

        #[test]
        fn splitter_never_panics(chunks in proptest::collection::vec(
            proptest::collection::vec(any::<u8>(), 0..100), 0..8)) {
            let mut s = LineSplitter::default();
            for c in chunks {
                s.extend(&c);
                while let Some(l) = s.next_line() {
                    if let Ok(l) = l { let _ = parse_line(&l); }
                }
            }
        }

        #[test]
        fn frame_round_trip(f in arb_frame()) {
            let mut out = Vec::new();
            encode_frame(&f, &mut out);
            prop_assert_eq!(out.pop(), Some(b'\r'));
            prop_assert_eq!(parse_line(&out), Ok(Some(Event::Frame(f))));
        }
    }
}
