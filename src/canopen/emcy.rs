//! Emergency messages (CiA 301 §7.2.7, docs/protocols/canopen.md §1.5).
//!
//! COB-ID 0x080 + node, 8 bytes: `[code lo, code hi, error register (0x1001), 5 bytes
//! manufacturer specific]`. Code 0x0000 means "error reset / no error".

/// A decoded EMCY.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Emcy {
    /// Emergency error code.
    pub code: u16,
    /// Error register (object 0x1001).
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

/// Why an EMCY payload was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("EMCY payload must be 8 bytes, got {0}")]
pub struct EmcyLengthError(pub usize);

impl Emcy {
    /// Decode an EMCY payload.
    pub fn decode(data: &[u8]) -> Result<Self, EmcyLengthError> {
        let d: &[u8; 8] = data.try_into().map_err(|_| EmcyLengthError(data.len()))?;
        Ok(Self {
            code: u16::from_le_bytes([d[0], d[1]]),
            register: d[2],
            manufacturer: [d[3], d[4], d[5], d[6], d[7]],
        })
    }

    /// Encode to 8 bytes.
    pub fn encode(&self) -> [u8; 8] {
        let c = self.code.to_le_bytes();
        let m = self.manufacturer;
        [c[0], c[1], self.register, m[0], m[1], m[2], m[3], m[4]]
    }

    /// True for the "error reset / no error" message.
    pub fn is_reset(&self) -> bool {
        self.code == 0
    }

    /// The error-code class (see [`class_of`]).
    pub fn class(&self) -> &'static str {
        class_of(self.code)
    }
}

/// The class of an emergency error code, as EMCY messages and the CiA 402 error code (0x603F)
/// carry it (CiA 301 table 21; CiA 402 codes in the 0x8xxx monitoring class).
pub fn class_of(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x8611 => "following error",
        0x8612 => "reference limit",
        0x1000..=0x1FFF => "generic error",
        0x2000..=0x2FFF => "current",
        0x3000..=0x3FFF => "voltage",
        0x4000..=0x4FFF => "temperature",
        0x5000..=0x5FFF => "device hardware",
        0x6000..=0x6FFF => "device software",
        0x7000..=0x7FFF => "additional modules",
        0x8100..=0x81FF => "communication",
        0x8000..=0x8FFF => "monitoring",
        0x9000..=0x9FFF => "external error",
        0xF000..=0xFEFF => "additional functions",
        0xFF00..=0xFFFF => "device specific",
        _ => "reserved",
    }
}

impl std::fmt::Display for Emcy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "EMCY {:04X} ({}), error register {:02X}",
            self.code,
            self.class(),
            self.register
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn byte_exact() {
        let e = Emcy::decode(&[0x11, 0x86, 0x81, 1, 2, 3, 4, 5]).unwrap();
        assert_eq!(e.code, 0x8611);
        assert_eq!(e.register, 0x81);
        assert_eq!(e.class(), "following error");
        assert_eq!(e.encode(), [0x11, 0x86, 0x81, 1, 2, 3, 4, 5]);
        assert!(Emcy::decode(&[0; 8]).unwrap().is_reset());
        assert_eq!(Emcy::decode(&[0; 7]), Err(EmcyLengthError(7)));
    }

    proptest! {
        #[test]
        fn decode_never_panics_and_round_trips(data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            if let Ok(e) = Emcy::decode(&data) {
                prop_assert_eq!(&e.encode()[..], &data[..]);
                let _ = e.to_string();
            }
        }
    }
}
