//! The client side of the GeoCOM line protocol as a `tokio_util` codec.
//!
//! Decoding follows the `Decoder` contract: `Ok(None)` until a line is complete; a bad but
//! skippable line is an *item* (`ReplyLine` with an `Err` frame), never a stream error, so
//! the client can log it and keep reading. The buffer is bounded: bytes without a terminator
//! beyond `max_line` are dropped, keeping a possible `%R1P` start, so line noise cannot grow
//! memory and a reply preceded by noise is still found (as JGeoCOM does, docs/protocols/geocom.md §7 item 6).

use bytes::{Buf, BufMut, BytesMut};
use tokio_util::codec::{Decoder, Encoder};

use super::frame::{FrameError, REPLY_PREFIX, Reply, parse_reply};

/// The default bound on one received line. The longest reply of the RPC subset (TMC_GetAngle1,
/// nine values at 15 digits) is about 200 bytes.
pub const DEFAULT_MAX_LINE: usize = 1024;

/// One received line.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplyLine {
    /// The line as received from its `%R1P` (or the whole line when there is none), lossy UTF-8,
    /// without terminator.
    pub raw: String,
    /// Bytes of noise dropped before `raw` on the same line or buffer.
    pub skipped: usize,
    /// The parsed reply, or why it is not one.
    pub frame: Result<Reply, FrameError>,
}

/// An encoded request line (without leading LF or terminator, see [`ClientCodec`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RequestLine(pub String);

/// Client codec: encodes [`RequestLine`]s, decodes [`ReplyLine`]s.
#[derive(Debug, Clone)]
pub struct ClientCodec {
    max_line: usize,
    leading_lf: bool,
    scanned: usize,
}

impl ClientCodec {
    /// A codec with a line bound of `max_line` bytes; with `leading_lf`, every request starts
    /// with an LF that clears the instrument's receive buffer (docs/protocols/geocom.md §2.2).
    pub fn new(max_line: usize, leading_lf: bool) -> Self {
        Self {
            max_line: max_line.max(16),
            leading_lf,
            scanned: 0,
        }
    }
}

impl Default for ClientCodec {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_LINE, true)
    }
}

fn rfind(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).rposition(|w| w == needle)
}

impl Decoder for ClientCodec {
    type Item = ReplyLine;
    type Error = std::io::Error;

    fn decode(&mut self, buf: &mut BytesMut) -> Result<Option<ReplyLine>, std::io::Error> {
        loop {
            let Some(off) = buf[self.scanned..].iter().position(|&b| b == b'\n') else {
                if buf.len() <= self.max_line {
                    // Keep scanning from here next time, one byte back so a CR is re-read.
                    self.scanned = buf.len();
                    return Ok(None);
                }
                // No terminator within the bound: keep only a trailing reply start.
                let prefix = REPLY_PREFIX.as_bytes();
                let keep_from = rfind(buf, &prefix[..4])
                    .filter(|&p| p > 0)
                    .unwrap_or(buf.len() - 3);
                buf.advance(keep_from);
                self.scanned = 0;
                return Ok(Some(ReplyLine {
                    raw: String::new(),
                    skipped: keep_from,
                    frame: Err(FrameError::Oversize { max: self.max_line }),
                }));
            };
            let end = self.scanned + off;
            self.scanned = 0;
            let line = buf.split_to(end + 1);
            let mut content = &line[..end];
            while let [rest @ .., b'\r'] = content {
                content = rest;
            }
            if content.is_empty() {
                continue;
            }
            let start = rfind(content, &REPLY_PREFIX.as_bytes()[..4]).unwrap_or(0);
            let text = String::from_utf8_lossy(&content[start..]).into_owned();
            let frame = if content.len() - start > self.max_line {
                Err(FrameError::Oversize { max: self.max_line })
            } else if start == 0 && !content.starts_with(b"%R1P") {
                Err(FrameError::NotAReply { len: content.len() })
            } else {
                parse_reply(&text)
            };
            return Ok(Some(ReplyLine {
                raw: text,
                skipped: start,
                frame,
            }));
        }
    }
}

impl Encoder<&RequestLine> for ClientCodec {
    type Error = std::io::Error;

    fn encode(&mut self, item: &RequestLine, dst: &mut BytesMut) -> Result<(), std::io::Error> {
        dst.reserve(item.0.len() + 3);
        if self.leading_lf {
            dst.put_u8(b'\n');
        }
        dst.put_slice(item.0.as_bytes());
        dst.put_slice(b"\r\n");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geocom::frame::Value;
    use proptest::prelude::*;

    fn codec() -> ClientCodec {
        ClientCodec::new(64, true)
    }

    fn reply(line: &ReplyLine) -> &Reply {
        line.frame.as_ref().expect("a valid reply")
    }

    #[test]
    fn empty_and_one_byte_buffers_need_more() {
        let mut c = codec();
        let mut buf = BytesMut::new();
        assert_eq!(c.decode(&mut buf).unwrap(), None);
        buf.extend_from_slice(b"%");
        assert_eq!(c.decode(&mut buf).unwrap(), None);
        assert_eq!(&buf[..], b"%");
    }

    #[test]
    fn split_frame_is_reassembled() {
        let mut c = codec();
        let mut buf = BytesMut::from(&b"%R1P,0,12:0,3.9143"[..]);
        assert_eq!(c.decode(&mut buf).unwrap(), None);
        buf.extend_from_slice(b"1231534105,1.5673\r");
        assert_eq!(c.decode(&mut buf).unwrap(), None);
        buf.extend_from_slice(b"\n");
        let line = c.decode(&mut buf).unwrap().unwrap();
        let r = reply(&line);
        assert_eq!(r.trid, Some(12));
        assert_eq!(
            r.params,
            vec![Value::Double(3.91431231534105), Value::Double(1.5673)]
        );
        assert!(buf.is_empty());
    }

    #[test]
    fn two_frames_in_one_read() {
        let mut c = codec();
        let mut buf = BytesMut::from(&b"%R1P,0,1:0\r\n%R1P,0,2:0,\"TM30\"\r\n"[..]);
        assert_eq!(reply(&c.decode(&mut buf).unwrap().unwrap()).trid, Some(1));
        let second = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(reply(&second).params, vec![Value::Str("TM30".into())]);
        assert_eq!(c.decode(&mut buf).unwrap(), None);
    }

    #[test]
    fn garbage_prefix_is_skipped() {
        let mut c = codec();
        let mut buf = BytesMut::from(&b"\x00\xff~#R1P%R1P,0,3:0\r\n"[..]);
        let line = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(line.skipped, 7);
        assert_eq!(line.raw, "%R1P,0,3:0");
        assert_eq!(reply(&line).trid, Some(3));
    }

    #[test]
    fn garbage_line_and_empty_lines() {
        let mut c = codec();
        let mut buf = BytesMut::from(&b"\r\n\n?\r\nnoise\r\n%R1P,0,4:0\r\n"[..]);
        let l1 = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(l1.frame, Err(FrameError::NotAReply { len: 1 }));
        let l2 = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(l2.frame, Err(FrameError::NotAReply { len: 5 }));
        assert_eq!(reply(&c.decode(&mut buf).unwrap().unwrap()).trid, Some(4));
    }

    #[test]
    fn oversize_line_is_dropped_and_decoding_recovers() {
        let mut c = codec();
        let mut buf = BytesMut::from(&[b'x'; 100][..]);
        let l = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(l.frame, Err(FrameError::Oversize { max: 64 }));
        assert!(buf.len() <= 3);
        buf.extend_from_slice(b"xxxx\r\n%R1P,0,5:0\r\n");
        let junk = c.decode(&mut buf).unwrap().unwrap();
        assert!(junk.frame.is_err());
        assert_eq!(reply(&c.decode(&mut buf).unwrap().unwrap()).trid, Some(5));
    }

    #[test]
    fn oversize_noise_keeps_a_trailing_reply_start() {
        let mut c = codec();
        let mut buf = BytesMut::from(&[b'x'; 70][..]);
        buf.extend_from_slice(b"%R1P,0,6:");
        let l = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(l.frame, Err(FrameError::Oversize { max: 64 }));
        assert_eq!(l.skipped, 70);
        buf.extend_from_slice(b"0\r\n");
        assert_eq!(reply(&c.decode(&mut buf).unwrap().unwrap()).trid, Some(6));
    }

    #[test]
    fn oversize_reply_in_one_read_is_reported() {
        let mut c = ClientCodec::new(16, false);
        let mut buf = BytesMut::from(&b"%R1P,0,7:0,\"a long string here\"\r\n"[..]);
        let l = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(l.frame, Err(FrameError::Oversize { max: 16 }));
    }

    #[test]
    fn bad_crc_is_an_item_not_a_stream_error() {
        let mut c = codec();
        let mut buf = BytesMut::from(&b"%R1P,0,11,22897:0\r\n%R1P,0,11,22896:0\r\n"[..]);
        let bad = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(
            bad.frame,
            Err(FrameError::Crc {
                received: 22897,
                computed: 22896
            })
        );
        let good = c.decode(&mut buf).unwrap().unwrap();
        assert_eq!(reply(&good).crc, Some(22896));
    }

    #[test]
    fn encodes_with_leading_lf_and_crlf() {
        let mut buf = BytesMut::new();
        codec()
            .encode(&RequestLine("%R1Q,0,1:".into()), &mut buf)
            .unwrap();
        assert_eq!(&buf[..], b"\n%R1Q,0,1:\r\n");
        let mut buf = BytesMut::new();
        ClientCodec::new(64, false)
            .encode(&RequestLine("%R1Q,0,1:".into()), &mut buf)
            .unwrap();
        assert_eq!(&buf[..], b"%R1Q,0,1:\r\n");
    }

    proptest! {
        #[test]
        fn decoder_never_panics_and_stays_bounded(
            chunks in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..90), 0..12)
        ) {
            let mut c = codec();
            let mut buf = BytesMut::new();
            for chunk in chunks {
                buf.extend_from_slice(&chunk);
                while c.decode(&mut buf).unwrap().is_some() {}
                prop_assert!(buf.len() <= 64);
            }
        }

        #[test]
        fn a_valid_reply_survives_any_noise_prefix(
            noise in prop::collection::vec(any::<u8>().prop_filter("no LF", |b| *b != b'\n'), 0..300)
        ) {
            let mut c = codec();
            let mut buf = BytesMut::from(&noise[..]);
            buf.extend_from_slice(b"%R1P,0,9:0,1\r\n");
            let mut found = None;
            while let Some(line) = c.decode(&mut buf).unwrap() {
                if let Ok(r) = line.frame {
                    found = Some(r);
                }
            }
            prop_assert_eq!(found.map(|r| r.trid), Some(Some(9)));
        }
    }
}
