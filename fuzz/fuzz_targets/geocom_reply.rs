//! GeoCOM replies into the driver: the line codec, the frame parser and the typed reply parsers.
#![no_main]

use bytes::BytesMut;
use libfuzzer_sys::fuzz_target;
use shaftcal::geocom::codec::ClientCodec;
use shaftcal::geocom::frame::{Params, parse_reply};
use shaftcal::geocom::request::{GetAngle1, GetAngle5, GetFace, GetInstrumentName, Request};
use tokio_util::codec::Decoder;

fuzz_target!(|data: &[u8]| {
    let mut codec = ClientCodec::default();
    let mut buf = BytesMut::from(data);
    while let Ok(Some(line)) = codec.decode(&mut buf) {
        if let Ok(reply) = line.frame {
            let p = Params(&reply.params);
            let _ = GetAngle1::parse(p);
            let _ = GetAngle5::parse(p);
            let _ = GetFace::parse(p);
            let _ = GetInstrumentName::parse(p);
        }
    }
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parse_reply(text);
    }
});
