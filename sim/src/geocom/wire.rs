//! The device half of the GeoCOM ASCII framing (docs/protocols/geocom.md §2, §6, §11), written from the spec:
//! a bounded request-line assembler, the request parser and the reply formatter.
//!
//! Request: `[<LF>]%R1Q,<RPC>[,<TrId>[,<CRC>]]:[<P0>][,<P1>,...]<CR><LF>`
//! Reply:   `%R1P,<RC_COM>[,<TrId>[,<CRC>]]:<RC>[,<P0>,...]<CR><LF>`

use bytes::{Buf, BytesMut};
use tokio_util::codec::Decoder;

/// Communication return codes the server itself produces (docs/protocols/geocom.md §5.1).
pub mod code {
    /// `GRC_OK`.
    pub const OK: u16 = 0;
    /// `GRC_IVPARAM`: invalid parameter (also used for a wrong parameter count or type).
    pub const IVPARAM: u16 = 2;
    /// `GRC_COM_CANT_DECODE_REQ`: the line is not a GeoCOM request.
    pub const COM_CANT_DECODE_REQ: u16 = 3080;
    /// `GRC_COM_PROC_UNAVAIL`: unknown or unavailable RPC.
    pub const COM_PROC_UNAVAIL: u16 = 3081;
    /// `GRC_COM_OVERRUN`: receive buffer overflow.
    pub const COM_OVERRUN: u16 = 3100;
    /// `GRC_COM_SRVR_RX_CHECKSUM_ERROR`: the request's CRC is wrong; the packet is not decoded.
    pub const COM_SRVR_RX_CHECKSUM_ERROR: u16 = 3101;
    /// `GRC_COM_NO_CHECKSUM`: no checksum support in the ASCII protocol.
    pub const COM_NO_CHECKSUM: u16 = 3110;
}

/// CRC-16/ARC (poly 0x8005 reflected, init 0, xorout 0; check value 0xBB3D), docs/protocols/geocom.md §2.5.
pub fn crc16(parts: &[&[u8]]) -> u16 {
    let mut crc: u16 = 0;
    for part in parts {
        for &b in *part {
            crc ^= u16::from(b);
            for _ in 0..8 {
                crc = if crc & 1 != 0 {
                    (crc >> 1) ^ 0xA001
                } else {
                    crc >> 1
                };
            }
        }
    }
    crc
}

/// One received line, as the server sees it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Line {
    /// A complete line without its terminator (never empty).
    Text(Vec<u8>),
    /// A line longer than the buffer; its bytes were dropped up to the next LF.
    Overrun,
}

/// The server's line assembler: splits on LF, strips CR, ignores empty lines (a leading LF
/// clears the buffer, docs/protocols/geocom.md §2.2), and bounds the buffer (an over-long line is reported once
/// as [`Line::Overrun`] and skipped up to its LF).
#[derive(Debug, Clone)]
pub struct LineAssembler {
    max_len: usize,
    scanned: usize,
    discarding: bool,
}

impl LineAssembler {
    /// An assembler for lines of at most `max_len` bytes.
    pub fn new(max_len: usize) -> Self {
        Self {
            max_len,
            scanned: 0,
            discarding: false,
        }
    }
}

impl Decoder for LineAssembler {
    type Item = Line;
    type Error = std::io::Error;

    fn decode(&mut self, buf: &mut BytesMut) -> Result<Option<Line>, std::io::Error> {
        loop {
            let found = buf[self.scanned..].iter().position(|&b| b == b'\n');
            match found {
                Some(off) => {
                    let end = self.scanned + off;
                    self.scanned = 0;
                    let mut line = buf.split_to(end + 1);
                    line.truncate(end);
                    if self.discarding {
                        self.discarding = false;
                        continue;
                    }
                    while line.last() == Some(&b'\r') {
                        line.truncate(line.len() - 1);
                    }
                    if line.is_empty() {
                        continue;
                    }
                    if line.len() > self.max_len {
                        return Ok(Some(Line::Overrun));
                    }
                    return Ok(Some(Line::Text(line.to_vec())));
                }
                None if buf.len() > self.max_len => {
                    buf.advance(buf.len());
                    self.scanned = 0;
                    if self.discarding {
                        return Ok(None);
                    }
                    self.discarding = true;
                    return Ok(Some(Line::Overrun));
                }
                None => {
                    self.scanned = buf.len();
                    return Ok(None);
                }
            }
        }
    }
}

/// A decoded request.
#[derive(Debug, Clone, PartialEq)]
pub struct Request {
    /// RPC number.
    pub rpc: u16,
    /// Transaction id as sent (may be negative or out of range, §2.4); `None` if absent.
    pub trid: Option<i64>,
    /// Whether the request carried a (valid) CRC field.
    pub crc: bool,
    /// The raw parameter tokens.
    pub params: Vec<String>,
}

/// Why a line is not a usable request.
#[derive(Debug, Clone, PartialEq)]
pub enum RequestError {
    /// Not `%R1Q,…:`: answered with `GRC_COM_CANT_DECODE_REQ`.
    NotARequest,
    /// CRC mismatch: answered with `GRC_COM_SRVR_RX_CHECKSUM_ERROR`.
    Checksum {
        /// The transaction id of the header, if it could be read.
        trid: Option<i64>,
    },
}

/// Parse a request line (without terminator). A lone `c` is handled by the caller.
pub fn parse_request(line: &[u8]) -> Result<Request, RequestError> {
    let text = std::str::from_utf8(line).map_err(|_| RequestError::NotARequest)?;
    let rest = text
        .strip_prefix("%R1Q,")
        .ok_or(RequestError::NotARequest)?;
    let colon = rest.find(':').ok_or(RequestError::NotARequest)?;
    let (header, params) = (&rest[..colon], &rest[colon + 1..]);
    let fields: Vec<&str> = header.split(',').collect();
    if fields.len() > 3 {
        return Err(RequestError::NotARequest);
    }
    let rpc: u16 = fields[0].parse().map_err(|_| RequestError::NotARequest)?;
    let trid = match fields.get(1) {
        Some(t) => Some(t.parse::<i64>().map_err(|_| RequestError::NotARequest)?),
        None => None,
    };
    let crc = match fields.get(2) {
        Some(c) => {
            let got: u16 = c.parse().map_err(|_| RequestError::Checksum { trid })?;
            // Coverage: the line without the `,<crc>` field (docs/protocols/geocom.md §2.5).
            let crc_start = 5 + fields[0].len() + 1 + fields[1].len();
            let computed = crc16(&[&line[..crc_start], &line[5 + colon..]]);
            if got != computed {
                return Err(RequestError::Checksum { trid });
            }
            true
        }
        None => false,
    };
    Ok(Request {
        rpc,
        trid,
        crc,
        params: split_params(params),
    })
}

/// Split a parameter list on commas outside double-quoted strings.
pub fn split_params(s: &str) -> Vec<String> {
    if s.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::new();
    let mut cur = String::new();
    let (mut quoted, mut escaped) = (false, false);
    for ch in s.chars() {
        if escaped {
            escaped = false;
        } else if quoted && ch == '\\' {
            escaped = true;
        } else if ch == '"' {
            quoted = !quoted;
        } else if ch == ',' && !quoted {
            out.push(std::mem::take(&mut cur));
            continue;
        }
        cur.push(ch);
    }
    out.push(cur);
    out
}

/// A reply parameter.
#[derive(Debug, Clone, PartialEq)]
pub enum Out {
    /// A double, sent with the session's precision.
    F(f64),
    /// An integer (long, short, enum, bool).
    I(i64),
    /// A string, double-quoted with escapes.
    S(String),
    /// A byte, as two quoted hex digits.
    B(u8),
}

/// Format a double with `digits` decimals, trailing zeros stripped but one kept after the point
/// (docs/protocols/geocom.md §2.6: "1.99975 with 3 digits is 2.0").
pub fn format_double(x: f64, digits: u8) -> String {
    let mut s = format!("{:.*}", usize::from(digits), x);
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.push('0');
        }
    } else {
        s.push_str(".0");
    }
    if s == "-0.0" {
        s = "0.0".into();
    }
    s
}

/// Quote a string: `\ " % ~` escaped with a backslash, bytes outside 0x20…0x7E as `\xHH`.
pub fn quote(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for ch in s.chars() {
        match ch {
            '\\' | '"' | '%' | '~' => {
                out.push('\\');
                out.push(ch);
            }
            ' '..='~' => out.push(ch),
            _ => {
                let mut buf = [0u8; 4];
                for b in ch.encode_utf8(&mut buf).bytes() {
                    out.push_str(&format!("\\x{b:02X}"));
                }
            }
        }
    }
    out.push('"');
    out
}

/// The header of a reply being formatted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReplyHeader {
    /// `RC_COM`.
    pub rc_com: u16,
    /// The transaction id to echo, already wrapped to the instrument's 16-bit range.
    pub trid: i64,
    /// Whether to include a CRC field.
    pub crc: bool,
    /// XOR mask applied to the CRC value (0 normally; non-zero corrupts it for fault injection).
    pub crc_xor: u16,
}

/// Format a reply line including its CR LF terminator.
pub fn format_reply(h: ReplyHeader, rc: u16, params: &[Out], digits: u8) -> Vec<u8> {
    let mut body = format!(":{rc}");
    for p in params {
        body.push(',');
        match p {
            Out::F(x) => body.push_str(&format_double(*x, digits)),
            Out::I(i) => body.push_str(&i.to_string()),
            Out::S(s) => body.push_str(&quote(s)),
            Out::B(b) => body.push_str(&format!("'{b:02X}'")),
        }
    }
    let head = format!("%R1P,{},{}", h.rc_com, h.trid);
    let line = if h.crc {
        let crc = crc16(&[head.as_bytes(), body.as_bytes()]) ^ h.crc_xor;
        format!("{head},{crc}{body}\r\n")
    } else {
        format!("{head}{body}\r\n")
    };
    line.into_bytes()
}

/// The transaction id the instrument echoes: a 16-bit signed wrap of what was sent
/// (docs/protocols/geocom.md §2.4: after 32767 the instrument answers -32768, -32767, …).
pub fn wrap_trid(trid: i64) -> i64 {
    // Truncation to 16 bits is the documented instrument behaviour.
    i64::from(trid as i16)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_vectors_of_geocom_md() {
        assert_eq!(crc16(&[b"123456789"]), 0xBB3D);
        assert_eq!(crc16(&[b"%R1P,0,11:0"]), 22896);
        assert_eq!(crc16(&[b"%R1Q,0,11:"]), 28925);
        assert_eq!(crc16(&[b"%R1Q,2107,5:1"]), 2998);
        assert_eq!(crc16(&[b"%R1Q,2003,6:1"]), 2983);
    }

    #[test]
    fn parses_requests_with_and_without_trid_and_crc() {
        let r = parse_request(b"%R1Q,5004:").unwrap();
        assert_eq!(
            (r.rpc, r.trid, r.crc, r.params.len()),
            (5004, None, false, 0)
        );
        let r = parse_request(b"%R1Q,2003,6,2983:1").unwrap();
        assert_eq!((r.rpc, r.trid, r.crc), (2003, Some(6), true));
        assert_eq!(r.params, vec!["1".to_string()]);
        assert_eq!(
            parse_request(b"%R1Q,2003,6,2984:1"),
            Err(RequestError::Checksum { trid: Some(6) })
        );
        assert_eq!(parse_request(b"hello"), Err(RequestError::NotARequest));
        let r = parse_request(b"%R1Q,1,-3:\"a,b\",2").unwrap();
        assert_eq!(r.trid, Some(-3));
        assert_eq!(r.params, vec!["\"a,b\"".to_string(), "2".to_string()]);
    }

    #[test]
    fn formats_replies() {
        let h = ReplyHeader {
            rc_com: 0,
            trid: 11,
            crc: true,
            crc_xor: 0,
        };
        assert_eq!(format_reply(h, 0, &[], 15), b"%R1P,0,11,22896:0\r\n");
        let h = ReplyHeader { crc: false, ..h };
        let line = format_reply(
            h,
            0,
            &[
                Out::F(1.99975),
                Out::I(-4),
                Out::S("a\"b".into()),
                Out::B(0x2f),
            ],
            3,
        );
        assert_eq!(line, b"%R1P,0,11:0,2.0,-4,\"a\\\"b\",'2F'\r\n");
    }

    #[test]
    fn double_formatting() {
        assert_eq!(
            format_double(std::f64::consts::FRAC_PI_4, 15),
            "0.785398163397448"
        );
        assert_eq!(format_double(2.0, 15), "2.0");
        assert_eq!(format_double(-0.0, 3), "0.0");
        assert_eq!(format_double(1.5, 0), "2.0");
    }

    #[test]
    fn line_assembler_bounds_and_resyncs() {
        let mut a = LineAssembler::new(16);
        let mut buf = BytesMut::from(&b"\n%R1Q,0:\r\n%R1Q,"[..]);
        assert_eq!(
            a.decode(&mut buf).unwrap(),
            Some(Line::Text(b"%R1Q,0:".to_vec()))
        );
        assert_eq!(a.decode(&mut buf).unwrap(), None);
        buf.extend_from_slice(b"5004:\r\n");
        assert_eq!(
            a.decode(&mut buf).unwrap(),
            Some(Line::Text(b"%R1Q,5004:".to_vec()))
        );
        buf.extend_from_slice(&[b'x'; 40]);
        assert_eq!(a.decode(&mut buf).unwrap(), Some(Line::Overrun));
        buf.extend_from_slice(b"yyy\r\n%R1Q,0:\r\n");
        assert_eq!(
            a.decode(&mut buf).unwrap(),
            Some(Line::Text(b"%R1Q,0:".to_vec()))
        );
    }

    #[test]
    fn trid_wraps_like_the_instrument() {
        assert_eq!(wrap_trid(32767), 32767);
        assert_eq!(wrap_trid(32768), -32768);
        assert_eq!(wrap_trid(32769), -32767);
    }
}
