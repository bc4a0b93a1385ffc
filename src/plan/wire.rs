//! Wire time of the GeoCOM exchanges of a two-face measurement: request and reply lines as the
//! client and the instrument frame them, 10 bits per byte (8N1) at the configured baud rate.

use serde::Serialize;
use shaftcal_sim::geocom::wire::{Out, ReplyHeader, format_reply};

use crate::config::TheodoliteConfig;
use crate::geocom::frame::{DEFAULT_DOUBLE_PRECISION, RequestFrame};
use crate::geocom::request::{ChangeFace, GetAngle1, GetFace, Request};
use crate::geocom::{InclineMode, PosMode};

/// A transaction id of typical length (ids count up from 1 and wrap at 32767).
const TYPICAL_TRID: u16 = 1000;

/// One exchange's bytes on the wire.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ExchangeBytes {
    /// The RPC's name.
    pub rpc: &'static str,
    /// Request bytes, with the leading LF and the CR LF.
    pub request: usize,
    /// Reply bytes, with the CR LF.
    pub reply: usize,
}

fn request_bytes<R: Request>(r: &R, t: &TheodoliteConfig) -> usize {
    let line = RequestFrame {
        rpc: R::RPC,
        // The client always sends transaction ids.
        trid: Some(TYPICAL_TRID),
        crc: t.crc,
        params: r.params(),
    }
    .encode(DEFAULT_DOUBLE_PRECISION);
    line.len() + 3
}

fn reply_bytes(t: &TheodoliteConfig, params: &[Out]) -> usize {
    let h = ReplyHeader {
        rc_com: 0,
        trid: i64::from(TYPICAL_TRID),
        crc: t.crc,
        crc_xor: 0,
    };
    format_reply(h, 0, params, DEFAULT_DOUBLE_PRECISION).len()
}

/// The exchanges of one two-face measurement (`Client::measure_two_face`): angles in the first
/// face, the face query, the face change, the face query that verifies it, angles in the second
/// face.
pub fn two_face_exchanges(t: &TheodoliteConfig) -> Vec<ExchangeBytes> {
    // A complete angle reply: Hz, V, their accuracy and time, both inclines, their accuracy and
    // time, the face; values of typical length.
    let angle = [
        Out::F(2.496_385_102_847_36),
        Out::F(1.573_462_183_745_2),
        Out::F(2.424_068_9e-6),
        Out::I(123_456_789),
        Out::F(-1.234_567_8e-5),
        Out::F(2.345_678_9e-5),
        Out::F(9.696_273_6e-7),
        Out::I(123_456_789),
        Out::I(0),
    ];
    let get_angle = ExchangeBytes {
        rpc: "TMC_GetAngle1",
        request: request_bytes(&GetAngle1(InclineMode::Measure), t),
        reply: reply_bytes(t, &angle),
    };
    let get_face = ExchangeBytes {
        rpc: "TMC_GetFace",
        request: request_bytes(&GetFace, t),
        reply: reply_bytes(t, &[Out::I(0)]),
    };
    vec![
        get_angle.clone(),
        get_face.clone(),
        ExchangeBytes {
            rpc: "AUT_ChangeFace",
            request: request_bytes(&ChangeFace(PosMode::Normal), t),
            reply: reply_bytes(t, &[]),
        },
        get_face,
        get_angle,
    ]
}

/// Seconds to send `bytes` at `baud` (8N1: 10 bits per byte).
pub fn seconds(bytes: usize, baud: u32) -> f64 {
    bytes as f64 * 10.0 / f64::from(baud.max(1))
}

/// Wire time of one two-face measurement, s.
pub fn two_face_wire_s(t: &TheodoliteConfig) -> f64 {
    two_face_exchanges(t)
        .iter()
        .map(|e| seconds(e.request + e.reply, t.baud))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn theodolite(crc: bool, baud: u32) -> TheodoliteConfig {
        toml::from_str(&format!("baud = {baud}\ncrc = {crc}\n")).unwrap()
    }

    #[test]
    fn request_line_is_framed_like_the_client_frames_it() {
        let t = theodolite(false, 9600);
        let e = two_face_exchanges(&t);
        // "\n%R1Q,2003,1000:1\r\n" (TMC_GetAngle1 with the incline measured).
        assert_eq!(e[0].request, "\n%R1Q,2003,1000:1\r\n".len());
        assert!(e[0].reply > 100, "{e:?}");
        let with_crc = two_face_exchanges(&theodolite(true, 9600));
        assert!(with_crc[0].request > e[0].request && with_crc[0].reply > e[0].reply);
    }

    #[test]
    fn wire_time_scales_with_the_baud_rate() {
        let slow = two_face_wire_s(&theodolite(false, 9600));
        let fast = two_face_wire_s(&theodolite(false, 115_200));
        assert!((slow / fast - 12.0).abs() < 1e-9);
        let bytes: usize = two_face_exchanges(&theodolite(false, 9600))
            .iter()
            .map(|e| e.request + e.reply)
            .sum();
        assert!((slow - bytes as f64 / 960.0).abs() < 1e-12);
    }
}
