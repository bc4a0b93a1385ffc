//! SDO server, the device half of CiA 301 §7.2.4 (expedited and segmented, both
//! directions), written from the frame table in docs/protocols/canopen.md §1.3.
//!
//! ```text
//! ccs (byte 0 bits 7..5) from the client: 0 download segment, 1 initiate download,
//! 2 initiate upload, 3 upload segment, 4 abort, 5/6 block (answered with 0x05040001)
//! ```

use super::abort::Abort;

/// What the server reads and writes.
pub trait SdoTarget {
    /// Read an object's bytes.
    fn sdo_read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, Abort>;
    /// Write an object.
    fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), Abort>;
}

#[derive(Debug, Clone, Default)]
enum State {
    #[default]
    Idle,
    Upload {
        index: u16,
        sub: u8,
        data: Vec<u8>,
        offset: usize,
        toggle: bool,
    },
    Download {
        index: u16,
        sub: u8,
        size: Option<usize>,
        buf: Vec<u8>,
        toggle: bool,
    },
}

/// Largest segmented download accepted.
const MAX_DOWNLOAD: usize = 1024;

/// One SDO server channel (one transfer at a time, like every CANopen server).
#[derive(Debug, Clone, Default)]
pub struct SdoServer {
    state: State,
}

fn abort(index: u16, sub: u8, a: Abort) -> [u8; 8] {
    let mut b = [0x80, 0, 0, sub, 0, 0, 0, 0];
    b[1..3].copy_from_slice(&index.to_le_bytes());
    b[4..8].copy_from_slice(&a.code().to_le_bytes());
    b
}

fn with_mux(cmd: u8, index: u16, sub: u8) -> [u8; 8] {
    let mut b = [cmd, 0, 0, sub, 0, 0, 0, 0];
    b[1..3].copy_from_slice(&index.to_le_bytes());
    b
}

impl SdoServer {
    /// True while a segmented transfer is in progress.
    pub fn busy(&self) -> bool {
        !matches!(self.state, State::Idle)
    }

    /// Forget any transfer (NMT reset).
    pub fn reset(&mut self) {
        self.state = State::Idle;
    }

    /// Handle one request frame; returns the response, if any (none after a client abort).
    pub fn handle(&mut self, req: &[u8], target: &mut impl SdoTarget) -> Option<[u8; 8]> {
        let Ok(b) = <&[u8; 8]>::try_from(req) else {
            // SDO frames are always 8 bytes; a short frame is not answered (CiA 301 leaves
            // DLC errors to the implementation; CANopenNode ignores them).
            return None;
        };
        let cmd = b[0];
        let index = u16::from_le_bytes([b[1], b[2]]);
        let sub = b[3];
        match cmd >> 5 {
            1 => {
                self.state = State::Idle;
                Some(self.initiate_download(cmd, index, sub, b, target))
            }
            2 => {
                self.state = State::Idle;
                Some(self.initiate_upload(index, sub, target))
            }
            0 => Some(self.download_segment(cmd, b, target)),
            3 => Some(self.upload_segment(cmd)),
            4 => {
                self.state = State::Idle;
                None
            }
            _ => {
                self.state = State::Idle;
                Some(abort(index, sub, Abort::CommandSpecifier))
            }
        }
    }

    fn initiate_download(
        &mut self,
        cmd: u8,
        index: u16,
        sub: u8,
        b: &[u8; 8],
        target: &mut impl SdoTarget,
    ) -> [u8; 8] {
        let expedited = cmd & 0b10 != 0;
        let sized = cmd & 0b01 != 0;
        if expedited {
            let n = if sized {
                4 - usize::from((cmd >> 2) & 3)
            } else {
                4
            };
            return match target.sdo_write(index, sub, &b[4..4 + n]) {
                Ok(()) => with_mux(0x60, index, sub),
                Err(a) => abort(index, sub, a),
            };
        }
        let size = sized.then(|| u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize);
        if size.is_some_and(|s| s > MAX_DOWNLOAD) {
            return abort(index, sub, Abort::OutOfMemory);
        }
        self.state = State::Download {
            index,
            sub,
            size,
            buf: Vec::new(),
            toggle: false,
        };
        with_mux(0x60, index, sub)
    }

    fn download_segment(&mut self, cmd: u8, b: &[u8; 8], target: &mut impl SdoTarget) -> [u8; 8] {
        let State::Download {
            index,
            sub,
            size,
            buf,
            toggle,
        } = &mut self.state
        else {
            return abort(0, 0, Abort::CommandSpecifier);
        };
        let (index, sub) = (*index, *sub);
        let t = cmd & 0x10 != 0;
        if t != *toggle {
            self.state = State::Idle;
            return abort(index, sub, Abort::ToggleBitNotAlternated);
        }
        let n = 7 - usize::from((cmd >> 1) & 7);
        buf.extend_from_slice(&b[1..1 + n]);
        if buf.len() > MAX_DOWNLOAD {
            self.state = State::Idle;
            return abort(index, sub, Abort::OutOfMemory);
        }
        let resp = [0x20 | (cmd & 0x10), 0, 0, 0, 0, 0, 0, 0];
        if cmd & 1 == 0 {
            *toggle = !*toggle;
            return resp;
        }
        let data = std::mem::take(buf);
        let size = *size;
        self.state = State::Idle;
        if let Some(s) = size
            && s != data.len()
        {
            let a = if data.len() > s {
                Abort::LengthTooHigh
            } else {
                Abort::LengthTooLow
            };
            return abort(index, sub, a);
        }
        match target.sdo_write(index, sub, &data) {
            Ok(()) => resp,
            Err(a) => abort(index, sub, a),
        }
    }

    fn initiate_upload(&mut self, index: u16, sub: u8, target: &mut impl SdoTarget) -> [u8; 8] {
        let data = match target.sdo_read(index, sub) {
            Ok(d) => d,
            Err(a) => return abort(index, sub, a),
        };
        match data.len() {
            0 => abort(index, sub, Abort::NoData),
            n @ 1..=4 => {
                let mut r = with_mux(0x43 | ((4 - n as u8) << 2), index, sub);
                r[4..4 + n].copy_from_slice(&data);
                r
            }
            n => {
                let mut r = with_mux(0x41, index, sub);
                r[4..8].copy_from_slice(&(n as u32).to_le_bytes());
                self.state = State::Upload {
                    index,
                    sub,
                    data,
                    offset: 0,
                    toggle: false,
                };
                r
            }
        }
    }

    fn upload_segment(&mut self, cmd: u8) -> [u8; 8] {
        let State::Upload {
            index,
            sub,
            data,
            offset,
            toggle,
        } = &mut self.state
        else {
            return abort(0, 0, Abort::CommandSpecifier);
        };
        let t = cmd & 0x10 != 0;
        if t != *toggle {
            let r = abort(*index, *sub, Abort::ToggleBitNotAlternated);
            self.state = State::Idle;
            return r;
        }
        let end = (*offset + 7).min(data.len());
        let chunk = &data[*offset..end];
        let last = end == data.len();
        let mut r = [0u8; 8];
        r[0] = (cmd & 0x10) | ((7 - chunk.len() as u8) << 1) | u8::from(last);
        r[1..1 + chunk.len()].copy_from_slice(chunk);
        *offset = end;
        *toggle = !*toggle;
        if last {
            self.state = State::Idle;
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::super::od::{Access, Kind, ObjectDictionary};
    use super::*;
    use proptest::prelude::*;

    impl SdoTarget for ObjectDictionary {
        fn sdo_read(&mut self, index: u16, sub: u8) -> Result<Vec<u8>, Abort> {
            self.read(index, sub)
        }
        fn sdo_write(&mut self, index: u16, sub: u8, data: &[u8]) -> Result<(), Abort> {
            let v = self.check_write(index, sub, data)?;
            self.set_raw(index, sub, v);
            Ok(())
        }
    }

    fn od() -> ObjectDictionary {
        let mut od = ObjectDictionary::default();
        od.insert(0x1000, 0, Access::Const, Kind::U32, 0x0002_0192);
        od.insert(0x6040, 0, Access::Rw, Kind::U16, 0);
        od.insert(0x6041, 0, Access::Ro, Kind::U16, 0x0231);
        od.insert(0x6060, 0, Access::Rw, Kind::I8, 0);
        od.insert_str(0x1008, 0, Access::Const, 32, "SimGimbal-Axis-1");
        od.insert_str(0x2001, 0, Access::Rw, 32, "");
        od
    }

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.chars().filter(|c| !c.is_whitespace()).collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    /// The verified python-canopen transcript of docs/protocols/canopen.md §1.3, server side.
    #[test]
    fn transcript() {
        let mut s = SdoServer::default();
        let mut od = od();
        let mut ex = |req: &str, resp: &str| {
            assert_eq!(
                s.handle(&hex(req), &mut od).map(|r| r.to_vec()),
                Some(hex(resp)),
                "{req}"
            );
        };
        ex("40 00 10 00 00000000", "43 00 10 00 92010200");
        ex("2B 40 60 00 06000000", "60 40 60 00 00000000");
        ex("40 41 60 00 00000000", "4B 41 60 00 31020000");
        ex("40 08 10 00 00000000", "41 08 10 00 10000000");
        ex("60 00000000000000", "00 53696D47696D62");
        ex("70 00000000000000", "10 616C2D41786973");
        ex("60 00000000000000", "0B 2D310000000000");
        ex("40 00 20 00 00000000", "80 00 20 00 00000206");
        ex("2B 41 60 00 00000000", "80 41 60 00 02000106");
        ex("2F 60 60 00 01000000", "60 60 60 00 00000000");
    }

    #[test]
    fn segmented_download_and_errors() {
        let mut s = SdoServer::default();
        let mut od = od();
        let mut ex = |req: &[u8], resp: Option<&str>| {
            assert_eq!(s.handle(req, &mut od).map(|r| r.to_vec()), resp.map(hex));
        };
        ex(&hex("21 01 20 00 09000000"), Some("60 01 20 00 00000000"));
        ex(b"\x00Pitch a", Some("20 00000000000000"));
        ex(b"\x1Bxi\0\0\0\0\0", Some("30 00000000000000"));
        assert_eq!(od.read(0x2001, 0).unwrap(), b"Pitch axi");
        let mut s = SdoServer::default();
        let mut ex = |req: &[u8], resp: Option<&str>| {
            assert_eq!(s.handle(req, &mut od).map(|r| r.to_vec()), resp.map(hex));
        };
        // toggle error
        ex(&hex("21 01 20 00 09000000"), Some("60 01 20 00 00000000"));
        ex(b"\x10Pitch a", Some("80 01 20 00 00000305"));
        // segment without a transfer
        ex(&hex("60 00000000000000"), Some("80 00 00 00 01000405"));
        // block transfer is not supported
        ex(&hex("C0 00 10 00 00000000"), Some("80 00 10 00 01000405"));
        // client abort: no answer
        ex(&hex("80 00 10 00 00000405"), None);
        // wrong length for a U16
        ex(&hex("2F 40 60 00 06000000"), Some("80 40 60 00 13000706"));
        // size mismatch at the end of a segmented download
        ex(&hex("21 01 20 00 03000000"), Some("60 01 20 00 00000000"));
        ex(b"\x0DAB\0\0\0\0\0", Some("80 01 20 00 13000706"));
    }

    proptest! {
        #[test]
        fn never_panics(frames in proptest::collection::vec(
            proptest::collection::vec(any::<u8>(), 0..=8), 0..20)) {
            let mut s = SdoServer::default();
            let mut od = od();
            for f in frames {
                let _ = s.handle(&f, &mut od);
            }
        }
    }
}
