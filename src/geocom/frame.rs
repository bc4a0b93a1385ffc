//! GeoCOM ASCII frames (docs/protocols/geocom.md §2), pure functions on strings and bytes.
//!
//! ```text
//! request: [<LF>]%R1Q,<RPC>[,<TrId>[,<CRC>]]:[<P0>][,<P1>,...]<CR><LF>
//! reply:   %R1P,<RC_COM>[,<TrId>[,<CRC>]]:<RC>[,<P0>,<P1>,...]<CR><LF>
//! ```
//!
//! The CRC is CRC-16/ARC in decimal, computed over the line without the `,<CRC>` field, the
//! leading LF and the terminator (§2.5). Values (§2.6): doubles in decimal, integers in decimal
//! or `0x…` hex, strings in double quotes with `\`-escapes, bytes as two quoted hex digits,
//! booleans as 0/1.

use std::fmt::Write as _;

/// The request prefix, "GeoCOM request type 1".
pub const REQUEST_PREFIX: &str = "%R1Q,";
/// The reply prefix.
pub const REPLY_PREFIX: &str = "%R1P,";
/// The largest transaction id instruments echo correctly (§2.4: higher ones overflow).
pub const MAX_TRANSACTION_ID: u16 = 32767;
/// The instrument's default double precision, digits after the decimal point (§2.6).
pub const DEFAULT_DOUBLE_PRECISION: u8 = 15;

/// CRC-16/ARC state (poly 0x8005 reflected = 0xA001, init 0, no final xor; check 0xBB3D).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Crc16(u16);

impl Crc16 {
    /// A fresh state.
    pub fn new() -> Self {
        Self(0)
    }

    /// Feed bytes.
    #[must_use]
    pub fn update(mut self, data: &[u8]) -> Self {
        for &b in data {
            self.0 ^= u16::from(b);
            for _ in 0..8 {
                self.0 = if self.0 & 1 != 0 {
                    (self.0 >> 1) ^ 0xA001
                } else {
                    self.0 >> 1
                };
            }
        }
        self
    }

    /// The checksum.
    pub fn finish(self) -> u16 {
        self.0
    }
}

/// CRC-16/ARC of `data`.
pub fn crc16(data: &[u8]) -> u16 {
    Crc16::new().update(data).finish()
}

/// One value of a request or reply, by its ASCII form.
///
/// Parsing classifies by syntax: `"…"` is a string, `'hh'` a byte, a number with `.`, `e` or
/// `inf`/`nan` a double, other numbers (decimal or `0x…`) are longs. Booleans travel as longs;
/// use [`Value::as_bool`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub enum Value {
    /// A double (sent with the session's precision).
    Double(f64),
    /// A long, short or enum.
    Long(i64),
    /// A string (Latin-1 bytes decoded one byte per char).
    Str(String),
    /// A byte.
    Byte(u8),
    /// A boolean (sent as 0/1).
    Bool(bool),
}

/// Why a reply's parameters do not fit the expected layout.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DecodeError {
    /// Wrong number of parameters (e.g. the incomplete replies of Ulyxes issue #18).
    #[error("expected {expected} parameters, got {got}")]
    Count {
        /// Expected count.
        expected: usize,
        /// Received count.
        got: usize,
    },
    /// A parameter has the wrong type or range.
    #[error("parameter {index}: expected {expected}, got {got}")]
    Type {
        /// Zero-based index after the return code.
        index: usize,
        /// What was expected.
        expected: &'static str,
        /// What arrived.
        got: String,
    },
}

impl Value {
    /// Parse one parameter token.
    pub fn parse(token: &str) -> Result<Value, &'static str> {
        let t = token.trim();
        if let Some(inner) = t.strip_prefix('"') {
            let inner = inner.strip_suffix('"').ok_or("unterminated string")?;
            return unescape(inner).map(Value::Str);
        }
        if let Some(inner) = t.strip_prefix('\'') {
            let inner = inner.strip_suffix('\'').ok_or("unterminated byte")?;
            if inner.len() != 2 {
                return Err("byte is not two hex digits");
            }
            return u8::from_str_radix(inner, 16)
                .map(Value::Byte)
                .map_err(|_| "byte is not two hex digits");
        }
        let (neg, digits) = match t.strip_prefix('-') {
            Some(rest) => (true, rest),
            None => (false, t.strip_prefix('+').unwrap_or(t)),
        };
        if let Some(hex) = digits
            .strip_prefix("0x")
            .or_else(|| digits.strip_prefix("0X"))
        {
            let v = i64::from_str_radix(hex, 16).map_err(|_| "bad hex integer")?;
            return Ok(Value::Long(if neg { -v } else { v }));
        }
        let integer_like = !t.is_empty()
            && t.bytes()
                .all(|b| b.is_ascii_digit() || b == b'-' || b == b'+');
        if let (true, Ok(v)) = (integer_like, t.parse::<i64>()) {
            return Ok(Value::Long(v));
        }
        t.parse::<f64>()
            .map(Value::Double)
            .map_err(|_| "not a GeoCOM value")
    }

    /// Append the ASCII form of the value, doubles with `precision` decimals.
    pub fn encode(&self, out: &mut String, precision: u8) {
        match self {
            Value::Double(x) => out.push_str(&format_double(*x, precision)),
            Value::Long(v) => {
                let _ = write!(out, "{v}");
            }
            Value::Str(s) => quote_into(out, s),
            Value::Byte(b) => {
                let _ = write!(out, "'{b:02X}'");
            }
            Value::Bool(b) => out.push(if *b { '1' } else { '0' }),
        }
    }

    fn describe(&self) -> String {
        match self {
            Value::Double(x) => format!("double {x}"),
            Value::Long(v) => format!("long {v}"),
            Value::Str(s) => format!("string {s:?}"),
            Value::Byte(b) => format!("byte {b:#04x}"),
            Value::Bool(b) => format!("bool {b}"),
        }
    }

    /// The value as a double (longs convert).
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Double(x) => Some(x),
            Value::Long(v) => Some(v as f64),
            _ => None,
        }
    }

    /// The value as a long.
    pub fn as_i64(&self) -> Option<i64> {
        match *self {
            Value::Long(v) => Some(v),
            Value::Byte(b) => Some(i64::from(b)),
            Value::Bool(b) => Some(i64::from(b)),
            _ => None,
        }
    }

    /// The value as a boolean (0 or 1).
    pub fn as_bool(&self) -> Option<bool> {
        match *self {
            Value::Bool(b) => Some(b),
            Value::Long(0) => Some(false),
            Value::Long(1) => Some(true),
            _ => None,
        }
    }

    /// The value as a string.
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s),
            _ => None,
        }
    }

    /// The value as a byte.
    pub fn as_byte(&self) -> Option<u8> {
        match *self {
            Value::Byte(b) => Some(b),
            _ => None,
        }
    }
}

/// Typed access to a reply's parameter list, with [`DecodeError`]s that name the position.
#[derive(Debug, Clone, Copy)]
pub struct Params<'a>(pub &'a [Value]);

impl<'a> Params<'a> {
    /// Require exactly `n` parameters.
    pub fn expect_len(self, n: usize) -> Result<Self, DecodeError> {
        if self.0.len() == n {
            Ok(self)
        } else {
            Err(DecodeError::Count {
                expected: n,
                got: self.0.len(),
            })
        }
    }

    fn get<T>(
        self,
        i: usize,
        expected: &'static str,
        f: impl Fn(&'a Value) -> Option<T>,
    ) -> Result<T, DecodeError> {
        let v = self.0.get(i).ok_or(DecodeError::Count {
            expected: i + 1,
            got: self.0.len(),
        })?;
        f(v).ok_or_else(|| DecodeError::Type {
            index: i,
            expected,
            got: v.describe(),
        })
    }

    /// Parameter `i` as a double.
    pub fn f64(self, i: usize) -> Result<f64, DecodeError> {
        self.get(i, "double", Value::as_f64)
    }

    /// Parameter `i` as a long.
    pub fn i64(self, i: usize) -> Result<i64, DecodeError> {
        self.get(i, "long", Value::as_i64)
    }

    /// Parameter `i` as an integer in the range of `T`.
    pub fn int<T: TryFrom<i64>>(self, i: usize) -> Result<T, DecodeError> {
        self.get(i, "integer in range", |v| {
            v.as_i64().and_then(|x| T::try_from(x).ok())
        })
    }

    /// Parameter `i` as a boolean.
    pub fn bool(self, i: usize) -> Result<bool, DecodeError> {
        self.get(i, "boolean 0/1", Value::as_bool)
    }

    /// Parameter `i` as a string.
    pub fn str(self, i: usize) -> Result<&'a str, DecodeError> {
        self.get(i, "string", Value::as_str)
    }

    /// Parameter `i` as a byte.
    pub fn byte(self, i: usize) -> Result<u8, DecodeError> {
        self.get(i, "byte", Value::as_byte)
    }
}

/// Format a double with `digits` decimals, trailing zeros stripped but one kept after the point
/// (the instrument's rule, §2.6).
pub fn format_double(x: f64, digits: u8) -> String {
    if !x.is_finite() {
        return "0.0".into();
    }
    let mut s = format!("{:.*}", usize::from(digits), x);
    if s.contains('.') {
        let trimmed = s.trim_end_matches('0').len();
        s.truncate(trimmed);
        if s.ends_with('.') {
            s.push('0');
        }
    } else {
        s.push_str(".0");
    }
    if s == "-0.0" { "0.0".into() } else { s }
}

fn quote_into(out: &mut String, s: &str) {
    out.push('"');
    for ch in s.chars() {
        match ch {
            '\\' | '"' | '%' | '~' => {
                out.push('\\');
                out.push(ch);
            }
            ' '..='~' => out.push(ch),
            // Latin-1 characters go as one byte, others as their UTF-8 bytes.
            _ => match u8::try_from(u32::from(ch)) {
                Ok(b) => {
                    let _ = write!(out, "\\x{b:02X}");
                }
                Err(_) => {
                    let mut buf = [0u8; 4];
                    for b in ch.encode_utf8(&mut buf).bytes() {
                        let _ = write!(out, "\\x{b:02X}");
                    }
                }
            },
        }
    }
    out.push('"');
}

fn unescape(s: &str) -> Result<String, &'static str> {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars();
    while let Some(c) = chars.next() {
        if c != '\\' {
            out.push(c);
            continue;
        }
        match chars.next().ok_or("dangling backslash")? {
            'x' | 'X' => {
                let hex: String = chars.by_ref().take(2).collect();
                let b = u8::from_str_radix(&hex, 16).map_err(|_| "bad \\x escape")?;
                out.push(char::from(b));
            }
            other => out.push(other),
        }
    }
    Ok(out)
}

/// Split a parameter list on the commas outside double-quoted strings (commas inside strings are
/// not escaped on the wire).
pub fn split_params(s: &str) -> Vec<&str> {
    let mut out = Vec::new();
    if s.is_empty() {
        return out;
    }
    let (mut quoted, mut escaped, mut start) = (false, false, 0);
    for (i, b) in s.bytes().enumerate() {
        if escaped {
            escaped = false;
        } else if quoted && b == b'\\' {
            escaped = true;
        } else if b == b'"' {
            quoted = !quoted;
        } else if b == b',' && !quoted {
            out.push(&s[start..i]);
            start = i + 1;
        }
    }
    out.push(&s[start..]);
    out
}

/// A request ready to be framed.
#[derive(Debug, Clone, PartialEq)]
pub struct RequestFrame {
    /// RPC number.
    pub rpc: u16,
    /// Transaction id (0…32767); `None` sends none (a CRC then goes with TrId 0).
    pub trid: Option<u16>,
    /// Whether to add a CRC field.
    pub crc: bool,
    /// Parameters.
    pub params: Vec<Value>,
}

impl RequestFrame {
    /// The request line without leading LF and terminator, doubles with `precision` decimals.
    pub fn encode(&self, precision: u8) -> String {
        let mut body = String::from(":");
        for (i, p) in self.params.iter().enumerate() {
            if i > 0 {
                body.push(',');
            }
            p.encode(&mut body, precision);
        }
        let trid = self.trid.or(self.crc.then_some(0));
        let mut line = format!("{REQUEST_PREFIX}{}", self.rpc);
        if let Some(t) = trid {
            let _ = write!(line, ",{t}");
        }
        if self.crc {
            let crc = Crc16::new()
                .update(line.as_bytes())
                .update(body.as_bytes())
                .finish();
            let _ = write!(line, ",{crc}");
        }
        line.push_str(&body);
        line
    }
}

/// A parsed reply.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Reply {
    /// Communication return code (0 = the exchange itself succeeded).
    pub rc_com: u16,
    /// The echoed transaction id (0 if the request had none; may be negative after overflow).
    pub trid: Option<i32>,
    /// The CRC field, if present (already verified).
    pub crc: Option<u16>,
    /// The RPC's return code.
    pub rc: u16,
    /// The parameters after the return code.
    pub params: Vec<Value>,
}

/// Why a received line is not a valid reply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum FrameError {
    /// The line holds no `%R1P,` reply (line noise, an echo, a stray `?`).
    #[error("not a GeoCOM reply ({len} bytes)")]
    NotAReply {
        /// Length of the line.
        len: usize,
    },
    /// No terminator within the buffer bound; the bytes were dropped.
    #[error("line longer than {max} bytes dropped")]
    Oversize {
        /// The bound.
        max: usize,
    },
    /// `%R1P,` but the header or a value does not parse.
    #[error("malformed reply: {0}")]
    Malformed(&'static str),
    /// The CRC field does not match the line.
    #[error("CRC mismatch: received {received}, computed {computed}")]
    Crc {
        /// CRC in the line.
        received: u16,
        /// CRC of the line.
        computed: u16,
    },
}

/// Parse a reply line (without its terminator) that starts with `%R1P,`; verify its CRC if it has
/// one.
pub fn parse_reply(line: &str) -> Result<Reply, FrameError> {
    let rest = line
        .strip_prefix(REPLY_PREFIX)
        .ok_or(FrameError::NotAReply { len: line.len() })?;
    let colon = rest.find(':').ok_or(FrameError::Malformed("no colon"))?;
    let (header, payload) = (&rest[..colon], &rest[colon + 1..]);
    let fields: Vec<&str> = header.split(',').collect();
    if fields.len() > 3 {
        return Err(FrameError::Malformed("too many header fields"));
    }
    let rc_com: u16 = fields[0]
        .parse()
        .map_err(|_| FrameError::Malformed("bad RC_COM"))?;
    let trid = match fields.get(1) {
        Some(t) => Some(
            t.parse::<i32>()
                .map_err(|_| FrameError::Malformed("bad transaction id"))?,
        ),
        None => None,
    };
    let crc = match fields.get(2) {
        Some(c) => {
            let received: u16 = c.parse().map_err(|_| FrameError::Malformed("bad CRC"))?;
            let crc_start = REPLY_PREFIX.len() + fields[0].len() + 1 + fields[1].len();
            let computed = Crc16::new()
                .update(&line.as_bytes()[..crc_start])
                .update(&line.as_bytes()[REPLY_PREFIX.len() + colon..])
                .finish();
            if received != computed {
                return Err(FrameError::Crc { received, computed });
            }
            Some(received)
        }
        None => None,
    };
    let mut tokens = split_params(payload).into_iter();
    let rc: u16 = tokens
        .next()
        .and_then(|t| t.trim().parse().ok())
        .ok_or(FrameError::Malformed("bad return code"))?;
    let params = tokens
        .map(Value::parse)
        .collect::<Result<Vec<_>, _>>()
        .map_err(FrameError::Malformed)?;
    Ok(Reply {
        rc_com,
        trid,
        crc,
        rc,
        params,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn crc_check_value_and_published_example() {
        assert_eq!(crc16(b"123456789"), 0xBB3D);
        assert_eq!(crc16(b"%R1P,0,11:0"), 22896);
        let r = parse_reply("%R1P,0,11,22896:0").unwrap();
        assert_eq!(
            (r.rc_com, r.trid, r.crc, r.rc),
            (0, Some(11), Some(22896), 0)
        );
    }

    #[test]
    fn crc_table_of_geocom_md() {
        let cases: [(&str, u16); 7] = [
            ("%R1Q,0,11:", 28925),
            ("%R1Q,0,1:", 47813),
            ("%R1P,0,1:0", 34666),
            ("%R1Q,2107,5:1", 2998),
            ("%R1P,0,5:0,0.785398163397448,1.5707963267949", 52322),
            ("%R1Q,2003,6:1", 2983),
            ("%R1P,0,11:0", 22896),
        ];
        for (s, crc) in cases {
            assert_eq!(crc16(s.as_bytes()), crc, "{s}");
        }
    }

    #[test]
    fn encodes_requests_like_the_manual() {
        let req = |rpc, trid, crc, params| RequestFrame {
            rpc,
            trid,
            crc,
            params,
        };
        assert_eq!(req(5004, None, false, vec![]).encode(15), "%R1Q,5004:");
        assert_eq!(
            req(0, Some(11), true, vec![]).encode(15),
            "%R1Q,0,11,28925:"
        );
        assert_eq!(
            req(2107, Some(5), true, vec![Value::Long(1)]).encode(15),
            "%R1Q,2107,5,2998:1"
        );
        assert_eq!(
            req(
                9027,
                Some(15),
                false,
                vec![
                    Value::Double(std::f64::consts::PI),
                    Value::Double(1.5),
                    Value::Long(0),
                    Value::Bool(true),
                    Value::Str("a,\"b\"%".into()),
                    Value::Byte(0x2f),
                ]
            )
            .encode(8),
            "%R1Q,9027,15:3.14159265,1.5,0,1,\"a,\\\"b\\\"\\%\",'2F'"
        );
    }

    #[test]
    fn parses_every_value_type() {
        let r = parse_reply(
            "%R1P,0,0:0,1996,'07','2f',\"TM30 \\\"x\\\", y\\x41\",0.5,-1.25e-3,0x1F,-0x10,1",
        )
        .unwrap();
        assert_eq!(
            r.params,
            vec![
                Value::Long(1996),
                Value::Byte(7),
                Value::Byte(0x2f),
                Value::Str("TM30 \"x\", yA".into()),
                Value::Double(0.5),
                Value::Double(-1.25e-3),
                Value::Long(31),
                Value::Long(-16),
                Value::Long(1),
            ]
        );
        let p = Params(&r.params);
        assert_eq!(p.i64(0), Ok(1996));
        assert_eq!(p.byte(2), Ok(0x2f));
        assert_eq!(p.str(3), Ok("TM30 \"x\", yA"));
        assert_eq!(p.f64(0), Ok(1996.0));
        assert_eq!(p.bool(8), Ok(true));
        assert!(matches!(p.bool(0), Err(DecodeError::Type { index: 0, .. })));
        assert!(matches!(
            p.f64(9),
            Err(DecodeError::Count {
                expected: 10,
                got: 9
            })
        ));
    }

    #[test]
    fn manual_datetime_example() {
        let r = parse_reply("%R1P,0,0:0,1996,'07','19','10','13','2f'").unwrap();
        let p = Params(&r.params).expect_len(6).unwrap();
        assert_eq!(
            (p.i64(0), p.byte(1), p.byte(5)),
            (Ok(1996), Ok(7), Ok(0x2f))
        );
    }

    #[test]
    fn header_variants() {
        let r = parse_reply("%R1P,0:0").unwrap();
        assert_eq!((r.trid, r.crc), (None, None));
        let r = parse_reply("%R1P,0,-32768:8707").unwrap();
        assert_eq!((r.trid, r.rc), (Some(-32768), 8707));
        let r = parse_reply("%R1P,3101,7:0").unwrap();
        assert_eq!(r.rc_com, 3101);
        assert_eq!(
            parse_reply("%R1P,0,11,22897:0"),
            Err(FrameError::Crc {
                received: 22897,
                computed: 22896
            })
        );
        assert!(matches!(
            parse_reply("%R1P,0,0"),
            Err(FrameError::Malformed(_))
        ));
        assert!(matches!(
            parse_reply("%R1P,0,0:"),
            Err(FrameError::Malformed(_))
        ));
        assert!(matches!(
            parse_reply("%R1P,0,0:0,\"open"),
            Err(FrameError::Malformed(_))
        ));
        assert!(matches!(
            parse_reply("?"),
            Err(FrameError::NotAReply { .. })
        ));
    }

    #[test]
    fn double_formatting_follows_the_instrument() {
        assert_eq!(format_double(1.99975, 3), "2.0");
        assert_eq!(
            format_double(std::f64::consts::FRAC_PI_4, 15),
            "0.785398163397448"
        );
        assert_eq!(format_double(-0.0, 15), "0.0");
        assert_eq!(format_double(3.0, 0), "3.0");
    }

    proptest! {
        #[test]
        fn reply_parser_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
            let s = String::from_utf8_lossy(&bytes);
            let _ = parse_reply(&s);
            let with_prefix = format!("%R1P,{s}");
            let _ = parse_reply(&with_prefix);
        }

        #[test]
        fn reply_parser_never_panics_on_near_replies(
            s in "%R1P,[0-9,:\\-]{0,12}[0-9a-fA-Fx\"'\\\\,.e+\\- ]{0,60}"
        ) {
            let _ = parse_reply(&s);
        }

        #[test]
        fn values_round_trip(
            x in -1e6f64..1e6, n in any::<i64>(), b in any::<u8>(),
            s in "[ -~]{0,20}", flag in any::<bool>(),
        ) {
            let vals = [Value::Double(x), Value::Long(n), Value::Byte(b), Value::Str(s.clone())];
            let mut line = String::from("%R1P,0,1:0");
            for v in &vals {
                line.push(',');
                v.encode(&mut line, 15);
            }
            line.push(',');
            Value::Bool(flag).encode(&mut line, 15);
            let r = parse_reply(&line).unwrap();
            let p = Params(&r.params);
            prop_assert!((p.f64(0).unwrap() - x).abs() <= 1e-9 * x.abs().max(1.0));
            prop_assert_eq!(p.i64(1).unwrap(), n);
            prop_assert_eq!(p.byte(2).unwrap(), b);
            prop_assert_eq!(p.str(3).unwrap(), s.as_str());
            prop_assert_eq!(p.bool(4).unwrap(), flag);
        }
    }
}
