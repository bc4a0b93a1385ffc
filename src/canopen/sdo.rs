//! SDO (CiA 301 §7.2.4): the frame codec for both directions, the abort codes by name and a
//! sans-IO client transfer (expedited and segmented, upload and download).
//!
//! All SDO frames are 8 bytes. Byte 0 is the command specifier (bits 7..5), bytes 1–2 the
//! index (little endian), byte 3 the subindex, bytes 4–7 data (docs/protocols/canopen.md §1.3):
//!
//! ```text
//! initiate download req   001 x nn e s   index sub  data (e=1) | size (e=0,s=1)
//! initiate download resp  011 00000      index sub  0
//! download segment req    000 t nnn c    7 data bytes (n = bytes not used)
//! download segment resp   001 t 0000     0
//! initiate upload req     010 00000      index sub  0
//! initiate upload resp    010 x nn e s   index sub  data (e=1) | size (e=0,s=1)
//! upload segment req      011 t 0000     0
//! upload segment resp     000 t nnn c    7 data bytes
//! abort                   100 00000      index sub  abort code u32 LE
//! ```

use std::fmt;

/// An object dictionary address: index and subindex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub struct Address {
    /// Object index.
    pub index: u16,
    /// Subindex.
    pub sub: u8,
}

impl Address {
    /// `index:sub`.
    pub const fn new(index: u16, sub: u8) -> Self {
        Self { index, sub }
    }

    fn put(self, b: &mut [u8; 8]) {
        b[1..3].copy_from_slice(&self.index.to_le_bytes());
        b[3] = self.sub;
    }

    fn get(b: &[u8; 8]) -> Self {
        Self::new(u16::from_le_bytes([b[1], b[2]]), b[3])
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:04X}:{:02X}", self.index, self.sub)
    }
}

macro_rules! abort_codes {
    ($($(#[doc = $doc:literal])* $name:ident = $code:literal,)*) => {
        /// SDO abort codes (CiA 301 table 22; CANopenNode `CO_SDOserver.h`).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
        #[non_exhaustive]
        pub enum AbortCode {
            $($(#[doc = $doc])* #[doc = concat!("`", stringify!($code), "`")] $name,)*
            /// A code not in the table.
            Unknown(u32),
        }

        impl AbortCode {
            /// Every named code, in table order.
            pub const ALL: &'static [AbortCode] = &[$(AbortCode::$name,)*];

            /// The 32-bit code.
            pub fn code(self) -> u32 {
                match self {
                    $(Self::$name => $code,)*
                    Self::Unknown(c) => c,
                }
            }

            /// Decode a 32-bit code.
            pub fn from_code(code: u32) -> Self {
                match code {
                    $($code => Self::$name,)*
                    c => Self::Unknown(c),
                }
            }

            /// The description from the table.
            pub fn description(self) -> &'static str {
                match self {
                    $(Self::$name => concat!($($doc),*).trim(),)*
                    Self::Unknown(_) => "unknown abort code",
                }
            }
        }
    };
}

abort_codes! {
    /// Toggle bit not alternated
    ToggleBitNotAlternated = 0x0503_0000,
    /// SDO protocol timed out
    SdoProtocolTimedOut = 0x0504_0000,
    /// Command specifier not valid or unknown
    CommandSpecifierInvalid = 0x0504_0001,
    /// Invalid block size (block mode)
    InvalidBlockSize = 0x0504_0002,
    /// Invalid sequence number (block mode)
    InvalidSequenceNumber = 0x0504_0003,
    /// CRC error (block mode)
    CrcError = 0x0504_0004,
    /// Out of memory
    OutOfMemory = 0x0504_0005,
    /// Unsupported access to an object
    UnsupportedAccess = 0x0601_0000,
    /// Attempt to read a write-only object
    ReadWriteOnly = 0x0601_0001,
    /// Attempt to write a read-only object
    WriteReadOnly = 0x0601_0002,
    /// Object does not exist in the object dictionary
    ObjectDoesNotExist = 0x0602_0000,
    /// Object cannot be mapped to the PDO
    ObjectCannotBeMapped = 0x0604_0041,
    /// Number and length of objects to be mapped would exceed PDO length
    PdoLengthExceeded = 0x0604_0042,
    /// General parameter incompatibility
    ParameterIncompatibility = 0x0604_0043,
    /// General internal incompatibility in the device
    InternalIncompatibility = 0x0604_0047,
    /// Access failed due to a hardware error
    HardwareError = 0x0606_0000,
    /// Data type does not match, length of service parameter does not match
    TypeMismatch = 0x0607_0010,
    /// Data type does not match, length of service parameter too high
    LengthTooHigh = 0x0607_0012,
    /// Data type does not match, length of service parameter too low
    LengthTooLow = 0x0607_0013,
    /// Sub-index does not exist
    SubIndexDoesNotExist = 0x0609_0011,
    /// Invalid value for parameter (download only)
    InvalidValue = 0x0609_0030,
    /// Value of parameter written too high (download only)
    ValueTooHigh = 0x0609_0031,
    /// Value of parameter written too low (download only)
    ValueTooLow = 0x0609_0032,
    /// Maximum value is less than minimum value
    MaxLessThanMin = 0x0609_0036,
    /// Resource not available: SDO connection
    ResourceNotAvailable = 0x060A_0023,
    /// General error
    GeneralError = 0x0800_0000,
    /// Data cannot be transferred or stored to the application
    DataTransfer = 0x0800_0020,
    /// Data cannot be transferred or stored to the application because of local control
    DataTransferLocalControl = 0x0800_0021,
    /// Data cannot be transferred or stored to the application because of the present device state
    DataTransferDeviceState = 0x0800_0022,
    /// Object dictionary dynamic generation fails or no object dictionary is present
    NoObjectDictionary = 0x0800_0023,
    /// No data available
    NoDataAvailable = 0x0800_0024,
}

impl fmt::Display for AbortCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:08X} ({})", self.code(), self.description())
    }
}

/// Expedited payload: 1..=4 valid bytes, or 4 bytes with the size not indicated (e=1, s=0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expedited {
    data: [u8; 4],
    /// `None`: size not indicated (all 4 bytes taken).
    len: Option<u8>,
}

impl Expedited {
    /// An expedited payload with the size indicated; `None` unless 1..=4 bytes.
    pub fn new(data: &[u8]) -> Option<Self> {
        if data.is_empty() || data.len() > 4 {
            return None;
        }
        let mut d = [0; 4];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            data: d,
            len: Some(data.len() as u8),
        })
    }

    /// Four bytes with the size not indicated (0x42 / 0x22).
    pub fn without_size(data: [u8; 4]) -> Self {
        Self { data, len: None }
    }

    /// The valid bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len.unwrap_or(4))]
    }

    fn cmd_bits(&self) -> u8 {
        match self.len {
            Some(n) => (4 - n) << 2 | 0b11,
            None => 0b10,
        }
    }

    fn from_cmd(cmd: u8, b: &[u8; 8]) -> Self {
        let mut data = [b[4], b[5], b[6], b[7]];
        if cmd & 1 == 1 {
            let n = 4 - ((cmd >> 2) & 3);
            data[usize::from(n)..].fill(0);
            Self { data, len: Some(n) }
        } else {
            Self { data, len: None }
        }
    }
}

/// Initiate payload: expedited data, or a segmented transfer with an optional size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Initiate {
    /// Data carried in the initiate frame.
    Expedited(Expedited),
    /// Segmented transfer; `Some(size)` when indicated.
    Segmented(Option<u32>),
}

impl Initiate {
    fn encode(&self, base: u8, b: &mut [u8; 8]) {
        match self {
            Self::Expedited(e) => {
                b[0] = base | e.cmd_bits();
                b[4..8].copy_from_slice(&e.data);
            }
            Self::Segmented(Some(size)) => {
                b[0] = base | 0b01;
                b[4..8].copy_from_slice(&size.to_le_bytes());
            }
            Self::Segmented(None) => b[0] = base,
        }
    }

    fn decode(cmd: u8, b: &[u8; 8]) -> Self {
        match (cmd & 0b10 != 0, cmd & 1 != 0) {
            (true, _) => Self::Expedited(Expedited::from_cmd(cmd, b)),
            (false, true) => Self::Segmented(Some(u32::from_le_bytes([b[4], b[5], b[6], b[7]]))),
            (false, false) => Self::Segmented(None),
        }
    }
}

/// One segment: 0..=7 bytes, toggle bit, last flag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// Toggle bit (starts at `false`).
    pub toggle: bool,
    data: [u8; 7],
    len: u8,
    /// No more segments follow (c bit).
    pub last: bool,
}

impl Segment {
    /// A segment; `None` if `data` is longer than 7 bytes.
    pub fn new(toggle: bool, data: &[u8], last: bool) -> Option<Self> {
        if data.len() > 7 {
            return None;
        }
        let mut d = [0; 7];
        d[..data.len()].copy_from_slice(data);
        Some(Self {
            toggle,
            data: d,
            len: data.len() as u8,
            last,
        })
    }

    /// The valid bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    fn encode(&self, base: u8) -> [u8; 8] {
        let mut b = [0; 8];
        b[0] = base | u8::from(self.toggle) << 4 | (7 - self.len) << 1 | u8::from(self.last);
        b[1..8].copy_from_slice(&self.data);
        b
    }

    fn decode(b: &[u8; 8]) -> Self {
        let len = 7 - ((b[0] >> 1) & 7);
        let mut data = [0; 7];
        data[..usize::from(len)].copy_from_slice(&b[1..1 + usize::from(len)]);
        Self {
            toggle: b[0] & 0x10 != 0,
            data,
            len,
            last: b[0] & 1 != 0,
        }
    }
}

/// Client → server (COB-ID 0x600 + node).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Initiate download (ccs 1).
    InitiateDownload(Address, Initiate),
    /// Download segment (ccs 0).
    DownloadSegment(Segment),
    /// Initiate upload (ccs 2).
    InitiateUpload(Address),
    /// Upload segment (ccs 3).
    UploadSegment {
        /// Toggle bit.
        toggle: bool,
    },
    /// Abort transfer (cs 4).
    Abort(Address, AbortCode),
}

/// Server → client (COB-ID 0x580 + node).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    /// Initiate download confirmed (scs 3).
    InitiateDownload(Address),
    /// Download segment confirmed (scs 1).
    DownloadSegment {
        /// Toggle bit of the confirmed segment.
        toggle: bool,
    },
    /// Initiate upload response (scs 2).
    InitiateUpload(Address, Initiate),
    /// Upload segment (scs 0).
    UploadSegment(Segment),
    /// Abort transfer (cs 4).
    Abort(Address, AbortCode),
}

/// Why bytes are not an SDO frame this codec accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// SDO frames are always 8 bytes.
    #[error("SDO frame must be 8 bytes, got {0}")]
    Length(usize),
    /// Block transfer (5/6) or reserved (7) command specifier.
    #[error("unsupported SDO command specifier {0}")]
    Command(u8),
}

fn frame8(data: &[u8]) -> Result<&[u8; 8], DecodeError> {
    data.try_into().map_err(|_| DecodeError::Length(data.len()))
}

fn abort_frame(addr: Address, code: AbortCode) -> [u8; 8] {
    let mut b = [0; 8];
    b[0] = 0x80;
    addr.put(&mut b);
    b[4..8].copy_from_slice(&code.code().to_le_bytes());
    b
}

fn abort_code(b: &[u8; 8]) -> AbortCode {
    AbortCode::from_code(u32::from_le_bytes([b[4], b[5], b[6], b[7]]))
}

impl Request {
    /// Encode to the 8 frame bytes.
    pub fn encode(&self) -> [u8; 8] {
        let mut b = [0; 8];
        match self {
            Self::InitiateDownload(a, init) => {
                a.put(&mut b);
                init.encode(0x20, &mut b);
            }
            Self::DownloadSegment(s) => b = s.encode(0x00),
            Self::InitiateUpload(a) => {
                b[0] = 0x40;
                a.put(&mut b);
            }
            Self::UploadSegment { toggle } => b[0] = 0x60 | u8::from(*toggle) << 4,
            Self::Abort(a, code) => b = abort_frame(*a, *code),
        }
        b
    }

    /// Decode 8 frame bytes.
    pub fn decode(data: &[u8]) -> Result<Self, DecodeError> {
        let b = frame8(data)?;
        Ok(match b[0] >> 5 {
            0 => Self::DownloadSegment(Segment::decode(b)),
            1 => Self::InitiateDownload(Address::get(b), Initiate::decode(b[0], b)),
            2 => Self::InitiateUpload(Address::get(b)),
            3 => Self::UploadSegment {
                toggle: b[0] & 0x10 != 0,
            },
            4 => Self::Abort(Address::get(b), abort_code(b)),
            cs => return Err(DecodeError::Command(cs)),
        })
    }
}

impl Response {
    /// Encode to the 8 frame bytes.
    pub fn encode(&self) -> [u8; 8] {
        let mut b = [0; 8];
        match self {
            Self::InitiateDownload(a) => {
                b[0] = 0x60;
                a.put(&mut b);
            }
            Self::DownloadSegment { toggle } => b[0] = 0x20 | u8::from(*toggle) << 4,
            Self::InitiateUpload(a, init) => {
                a.put(&mut b);
                init.encode(0x40, &mut b);
            }
            Self::UploadSegment(s) => b = s.encode(0x00),
            Self::Abort(a, code) => b = abort_frame(*a, *code),
        }
        b
    }

    /// Decode 8 frame bytes.
    pub fn decode(data: &[u8]) -> Result<Self, DecodeError> {
        let b = frame8(data)?;
        Ok(match b[0] >> 5 {
            0 => Self::UploadSegment(Segment::decode(b)),
            1 => Self::DownloadSegment {
                toggle: b[0] & 0x10 != 0,
            },
            2 => Self::InitiateUpload(Address::get(b), Initiate::decode(b[0], b)),
            3 => Self::InitiateDownload(Address::get(b)),
            4 => Self::Abort(Address::get(b), abort_code(b)),
            cs => return Err(DecodeError::Command(cs)),
        })
    }
}

/// Direction of a transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Direction {
    /// Read from the server.
    Upload,
    /// Write to the server.
    Download,
}

/// What the client should do after a response.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Progress {
    /// Send this request and wait for the next response.
    Send([u8; 8]),
    /// The response did not belong to this transfer (stale, other object): keep waiting.
    Ignored,
    /// Upload finished with these bytes.
    Uploaded(Vec<u8>),
    /// Download finished.
    Downloaded,
    /// The server aborted.
    ServerAborted(AbortCode),
    /// The client aborts because the server broke the protocol: send `frame`, then fail.
    ClientAborted {
        /// Why.
        code: AbortCode,
        /// The abort request to send.
        frame: [u8; 8],
    },
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum Phase {
    UploadInitiate,
    UploadSegments {
        size: Option<u32>,
        buf: Vec<u8>,
    },
    DownloadInitiate {
        data: Vec<u8>,
        expedited: bool,
    },
    DownloadSegments {
        data: Vec<u8>,
        offset: usize,
        last_sent: bool,
    },
    Finished,
}

/// One client-side SDO transfer (sans-IO). Serialise transfers per server: only one may be
/// in flight for a node at a time (docs/protocols/canopen.md §1.3 pitfalls).
#[derive(Debug, Clone)]
pub struct Transfer {
    addr: Address,
    toggle: bool,
    phase: Phase,
}

impl Transfer {
    /// Start an upload; returns the transfer and the first request.
    pub fn upload(addr: Address) -> (Self, [u8; 8]) {
        let t = Self {
            addr,
            toggle: false,
            phase: Phase::UploadInitiate,
        };
        (t, Request::InitiateUpload(addr).encode())
    }

    /// Start a download of `data` (expedited for 1..=4 bytes, segmented otherwise).
    pub fn download(addr: Address, data: &[u8]) -> (Self, [u8; 8]) {
        let (init, expedited) = match Expedited::new(data) {
            Some(e) => (Initiate::Expedited(e), true),
            None => (Initiate::Segmented(Some(data.len() as u32)), false),
        };
        let t = Self {
            addr,
            toggle: false,
            phase: Phase::DownloadInitiate {
                data: data.to_vec(),
                expedited,
            },
        };
        (t, Request::InitiateDownload(addr, init).encode())
    }

    /// The object this transfer is about.
    pub fn address(&self) -> Address {
        self.addr
    }

    /// Upload or download.
    pub fn direction(&self) -> Direction {
        match self.phase {
            Phase::UploadInitiate | Phase::UploadSegments { .. } => Direction::Upload,
            _ => Direction::Download,
        }
    }

    /// The abort request to send when the response timed out (0x05040000).
    pub fn timeout_abort(&self) -> [u8; 8] {
        abort_frame(self.addr, AbortCode::SdoProtocolTimedOut)
    }

    fn client_abort(&mut self, code: AbortCode) -> Progress {
        self.phase = Phase::Finished;
        Progress::ClientAborted {
            code,
            frame: abort_frame(self.addr, code),
        }
    }

    fn next_download_segment(&mut self) -> Progress {
        let Phase::DownloadSegments {
            data,
            offset,
            last_sent,
        } = &mut self.phase
        else {
            return Progress::Ignored;
        };
        let end = (*offset + 7).min(data.len());
        let last = end == data.len();
        let seg = Segment::new(self.toggle, &data[*offset..end], last).expect("<= 7 bytes");
        *offset = end;
        *last_sent = last;
        Progress::Send(Request::DownloadSegment(seg).encode())
    }

    /// Feed a response frame (COB-ID 0x580 + node) to the transfer.
    pub fn on_response(&mut self, data: &[u8]) -> Progress {
        let Ok(resp) = Response::decode(data) else {
            if matches!(self.phase, Phase::Finished) {
                return Progress::Ignored;
            }
            return self.client_abort(AbortCode::CommandSpecifierInvalid);
        };
        if let Response::Abort(a, code) = resp {
            let ours = a == self.addr
                || (a.index == 0 && !matches!(self.phase, Phase::UploadInitiate))
                || matches!(
                    self.phase,
                    Phase::UploadSegments { .. } | Phase::DownloadSegments { .. }
                );
            if ours && !matches!(self.phase, Phase::Finished) {
                self.phase = Phase::Finished;
                return Progress::ServerAborted(code);
            }
            return Progress::Ignored;
        }
        match (&mut self.phase, resp) {
            (Phase::Finished, _) => Progress::Ignored,
            (Phase::UploadInitiate, Response::InitiateUpload(a, init)) => {
                if a != self.addr {
                    return Progress::Ignored;
                }
                match init {
                    Initiate::Expedited(e) => {
                        self.phase = Phase::Finished;
                        Progress::Uploaded(e.bytes().to_vec())
                    }
                    Initiate::Segmented(size) => {
                        self.phase = Phase::UploadSegments {
                            size,
                            buf: Vec::with_capacity(size.unwrap_or(16).min(4096) as usize),
                        };
                        Progress::Send(Request::UploadSegment { toggle: false }.encode())
                    }
                }
            }
            (Phase::UploadSegments { size, buf }, Response::UploadSegment(seg)) => {
                if seg.toggle != self.toggle {
                    return self.client_abort(AbortCode::ToggleBitNotAlternated);
                }
                buf.extend_from_slice(seg.bytes());
                if let Some(size) = *size
                    && buf.len() > size as usize
                {
                    return self.client_abort(AbortCode::LengthTooHigh);
                }
                if seg.last {
                    if let Some(size) = *size
                        && buf.len() != size as usize
                    {
                        return self.client_abort(AbortCode::LengthTooLow);
                    }
                    let out = std::mem::take(buf);
                    self.phase = Phase::Finished;
                    return Progress::Uploaded(out);
                }
                self.toggle = !self.toggle;
                Progress::Send(
                    Request::UploadSegment {
                        toggle: self.toggle,
                    }
                    .encode(),
                )
            }
            (Phase::DownloadInitiate { data, expedited }, Response::InitiateDownload(a)) => {
                if a != self.addr {
                    return Progress::Ignored;
                }
                if *expedited {
                    self.phase = Phase::Finished;
                    return Progress::Downloaded;
                }
                self.phase = Phase::DownloadSegments {
                    data: std::mem::take(data),
                    offset: 0,
                    last_sent: false,
                };
                self.next_download_segment()
            }
            (Phase::DownloadSegments { last_sent, .. }, Response::DownloadSegment { toggle }) => {
                if toggle != self.toggle {
                    return self.client_abort(AbortCode::ToggleBitNotAlternated);
                }
                if *last_sent {
                    self.phase = Phase::Finished;
                    return Progress::Downloaded;
                }
                self.toggle = !self.toggle;
                self.next_download_segment()
            }
            // A late initiate response for another object, or for this one after a retry.
            (
                Phase::UploadSegments { .. } | Phase::DownloadSegments { .. },
                Response::InitiateUpload(..) | Response::InitiateDownload(..),
            ) => Progress::Ignored,
            (
                Phase::UploadInitiate | Phase::DownloadInitiate { .. },
                Response::InitiateUpload(..) | Response::InitiateDownload(..),
            ) => Progress::Ignored,
            _ => self.client_abort(AbortCode::CommandSpecifierInvalid),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.chars().filter(|c| !c.is_whitespace()).collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    #[test]
    fn expedited_command_bytes() {
        let a = Address::new(0x6040, 0);
        let cmd = |d: &[u8]| Transfer::download(a, d).1[0];
        // Curtis table: write 1/2/3/4 bytes = 0x2F/0x2B/0x27/0x23.
        assert_eq!(cmd(&[1]), 0x2F);
        assert_eq!(cmd(&[1, 2]), 0x2B);
        assert_eq!(cmd(&[1, 2, 3]), 0x27);
        assert_eq!(cmd(&[1, 2, 3, 4]), 0x23);
        for (n, c) in [(1u8, 0x4Fu8), (2, 0x4B), (3, 0x47), (4, 0x43)] {
            let r = Response::InitiateUpload(
                a,
                Initiate::Expedited(Expedited::new(&[9; 4][..usize::from(n)]).unwrap()),
            );
            assert_eq!(r.encode()[0], c);
        }
    }

    /// The verified transcript of docs/protocols/canopen.md §1.3, byte for byte.
    #[test]
    fn transcript_upload_device_type() {
        let (mut t, req) = Transfer::upload(Address::new(0x1000, 0));
        assert_eq!(req.to_vec(), hex("40 00 10 00 00000000"));
        assert_eq!(
            t.on_response(&hex("43 00 10 00 92010200")),
            Progress::Uploaded(vec![0x92, 0x01, 0x02, 0x00])
        );
    }

    #[test]
    fn transcript_download_controlword_and_mode() {
        let (mut t, req) = Transfer::download(Address::new(0x6040, 0), &[0x06, 0x00]);
        assert_eq!(req.to_vec(), hex("2B 40 60 00 06000000"));
        assert_eq!(
            t.on_response(&hex("60 40 60 00 00000000")),
            Progress::Downloaded
        );
        let (mut t, req) = Transfer::download(Address::new(0x6060, 0), &[0x01]);
        assert_eq!(req.to_vec(), hex("2F 60 60 00 01000000"));
        assert_eq!(
            t.on_response(&hex("60 60 60 00 00000000")),
            Progress::Downloaded
        );
    }

    #[test]
    fn transcript_segmented_upload_device_name() {
        let (mut t, req) = Transfer::upload(Address::new(0x1008, 0));
        assert_eq!(req.to_vec(), hex("40 08 10 00 00000000"));
        let p = t.on_response(&hex("41 08 10 00 10000000"));
        assert_eq!(
            p,
            Progress::Send(hex("60 00000000000000").try_into().unwrap())
        );
        let p = t.on_response(&hex("00 53696D47696D62"));
        assert_eq!(
            p,
            Progress::Send(hex("70 00000000000000").try_into().unwrap())
        );
        let p = t.on_response(&hex("10 616C2D41786973"));
        assert_eq!(
            p,
            Progress::Send(hex("60 00000000000000").try_into().unwrap())
        );
        assert_eq!(
            t.on_response(&hex("0B 2D310000000000")),
            Progress::Uploaded(b"SimGimbal-Axis-1".to_vec())
        );
    }

    #[test]
    fn transcript_aborts() {
        let (mut t, _) = Transfer::upload(Address::new(0x2000, 0));
        assert_eq!(
            t.on_response(&hex("80 00 20 00 00000206")),
            Progress::ServerAborted(AbortCode::ObjectDoesNotExist)
        );
        let (mut t, req) = Transfer::download(Address::new(0x6041, 0), &[0, 0]);
        assert_eq!(req.to_vec(), hex("2B 41 60 00 00000000"));
        assert_eq!(
            t.on_response(&hex("80 41 60 00 02000106")),
            Progress::ServerAborted(AbortCode::WriteReadOnly)
        );
    }

    #[test]
    fn segmented_download_byte_exact() {
        let data = b"Pitch axis, bench 2"; // 19 bytes: 7 + 7 + 5
        let (mut t, req) = Transfer::download(Address::new(0x2001, 0), data);
        assert_eq!(req.to_vec(), hex("21 01 20 00 13000000"));
        let p = t.on_response(&hex("60 01 20 00 00000000"));
        assert_eq!(p, Progress::Send(*b"\x00Pitch a"));
        let p = t.on_response(&hex("20 00000000000000"));
        assert_eq!(p, Progress::Send(*b"\x10xis, be"));
        let p = t.on_response(&hex("30 00000000000000"));
        // t=0, n=2, c=1 → 0x05
        assert_eq!(p, Progress::Send(*b"\x05nch 2\0\0"));
        assert_eq!(
            t.on_response(&hex("20 00000000000000")),
            Progress::Downloaded
        );
    }

    #[test]
    fn toggle_errors_abort() {
        let (mut t, _) = Transfer::upload(Address::new(0x1008, 0));
        t.on_response(&hex("41 08 10 00 10000000"));
        let p = t.on_response(&hex("10 53696D47696D62"));
        assert_eq!(
            p,
            Progress::ClientAborted {
                code: AbortCode::ToggleBitNotAlternated,
                frame: hex("80 08 10 00 00000305").try_into().unwrap()
            }
        );
        let (mut t, _) = Transfer::download(Address::new(0x2001, 0), &[0; 9]);
        t.on_response(&hex("60 01 20 00 00000000"));
        assert!(matches!(
            t.on_response(&hex("30 00000000000000")),
            Progress::ClientAborted {
                code: AbortCode::ToggleBitNotAlternated,
                ..
            }
        ));
    }

    #[test]
    fn stale_and_odd_responses() {
        let (mut t, _) = Transfer::upload(Address::new(0x6041, 0));
        assert_eq!(
            t.on_response(&hex("4B 64 60 00 31020000")),
            Progress::Ignored
        );
        assert_eq!(
            t.on_response(&hex("80 64 60 00 00000206")),
            Progress::Ignored
        );
        // e=1, s=0: four bytes, size not indicated.
        assert_eq!(
            t.on_response(&hex("42 41 60 00 37020000")),
            Progress::Uploaded(vec![0x37, 0x02, 0, 0])
        );
        assert_eq!(
            t.on_response(&hex("42 41 60 00 37020000")),
            Progress::Ignored
        );
        let (mut t, _) = Transfer::upload(Address::new(0x6041, 0));
        assert!(matches!(
            t.on_response(&hex("A0 41 60 00 00000000")),
            Progress::ClientAborted {
                code: AbortCode::CommandSpecifierInvalid,
                ..
            }
        ));
        let (t, _) = Transfer::upload(Address::new(0x6041, 0));
        assert_eq!(t.timeout_abort().to_vec(), hex("80 41 60 00 00000405"));
    }

    #[test]
    fn size_mismatch_aborts() {
        let (mut t, _) = Transfer::upload(Address::new(0x1008, 0));
        t.on_response(&hex("41 08 10 00 03000000"));
        assert!(matches!(
            t.on_response(&hex("01 41424344454647")),
            Progress::ClientAborted {
                code: AbortCode::LengthTooHigh,
                ..
            }
        ));
        let (mut t, _) = Transfer::upload(Address::new(0x1008, 0));
        t.on_response(&hex("41 08 10 00 09000000"));
        assert!(matches!(
            t.on_response(&hex("0B 41420000000000")),
            Progress::ClientAborted {
                code: AbortCode::LengthTooLow,
                ..
            }
        ));
    }

    #[test]
    fn abort_codes_by_name() {
        assert_eq!(AbortCode::ALL.len(), 31);
        for &c in AbortCode::ALL {
            assert_eq!(AbortCode::from_code(c.code()), c);
            assert!(!c.description().is_empty());
        }
        assert_eq!(
            AbortCode::from_code(0x0800_0022),
            AbortCode::DataTransferDeviceState
        );
        assert_eq!(AbortCode::from_code(0x1234), AbortCode::Unknown(0x1234));
        assert_eq!(
            AbortCode::ToggleBitNotAlternated.to_string(),
            "05030000 (Toggle bit not alternated)"
        );
    }

    fn arb_addr() -> impl Strategy<Value = Address> {
        (any::<u16>(), any::<u8>()).prop_map(|(i, s)| Address::new(i, s))
    }

    fn arb_init() -> impl Strategy<Value = Initiate> {
        prop_oneof![
            proptest::collection::vec(any::<u8>(), 1..=4)
                .prop_map(|d| Initiate::Expedited(Expedited::new(&d).unwrap())),
            any::<[u8; 4]>().prop_map(|d| Initiate::Expedited(Expedited::without_size(d))),
            proptest::option::of(any::<u32>()).prop_map(Initiate::Segmented),
        ]
    }

    fn arb_seg() -> impl Strategy<Value = Segment> {
        (
            any::<bool>(),
            proptest::collection::vec(any::<u8>(), 0..=7),
            any::<bool>(),
        )
            .prop_map(|(t, d, l)| Segment::new(t, &d, l).unwrap())
    }

    fn arb_code() -> impl Strategy<Value = AbortCode> {
        any::<u32>().prop_map(AbortCode::from_code)
    }

    proptest! {
        #[test]
        fn decoders_never_panic(data in proptest::collection::vec(any::<u8>(), 0..=9)) {
            let _ = Request::decode(&data);
            let _ = Response::decode(&data);
            let (mut t, _) = Transfer::upload(Address::new(0x1008, 0));
            let _ = t.on_response(&data);
            let (mut t, _) = Transfer::download(Address::new(0x1008, 0), &[0; 20]);
            let _ = t.on_response(&data);
        }

        #[test]
        fn request_round_trip(r in prop_oneof![
            (arb_addr(), arb_init()).prop_map(|(a, i)| Request::InitiateDownload(a, i)),
            arb_seg().prop_map(Request::DownloadSegment),
            arb_addr().prop_map(Request::InitiateUpload),
            any::<bool>().prop_map(|toggle| Request::UploadSegment { toggle }),
            (arb_addr(), arb_code()).prop_map(|(a, c)| Request::Abort(a, c)),
        ]) {
            prop_assert_eq!(Request::decode(&r.encode()), Ok(r));
        }

        #[test]
        fn response_round_trip(r in prop_oneof![
            arb_addr().prop_map(Response::InitiateDownload),
            any::<bool>().prop_map(|toggle| Response::DownloadSegment { toggle }),
            (arb_addr(), arb_init()).prop_map(|(a, i)| Response::InitiateUpload(a, i)),
            arb_seg().prop_map(Response::UploadSegment),
            (arb_addr(), arb_code()).prop_map(|(a, c)| Response::Abort(a, c)),
        ]) {
            prop_assert_eq!(Response::decode(&r.encode()), Ok(r));
        }

        /// A segmented upload of any payload through a scripted server yields the payload.
        #[test]
        fn segmented_upload_any_length(payload in proptest::collection::vec(any::<u8>(), 5..100)) {
            let addr = Address::new(0x1008, 0);
            let (mut t, _) = Transfer::upload(addr);
            let mut p = t.on_response(&Response::InitiateUpload(
                addr, Initiate::Segmented(Some(payload.len() as u32))).encode());
            let mut toggle = false;
            for (i, chunk) in payload.chunks(7).enumerate() {
                prop_assert!(matches!(p, Progress::Send(_)));
                let last = (i + 1) * 7 >= payload.len();
                let seg = Segment::new(toggle, chunk, last).unwrap();
                p = t.on_response(&Response::UploadSegment(seg).encode());
                toggle = !toggle;
            }
            prop_assert_eq!(p, Progress::Uploaded(payload));
        }
    }
}
