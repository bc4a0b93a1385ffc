//! PDO mapping and consumption (CiA 301 §7.2.2, docs/protocols/canopen.md §1.4).
//!
//! TPDO communication parameters live at 0x1800 + n − 1 (sub1 COB-ID, bit 31 = PDO not valid,
//! bit 30 = RTR not allowed; sub2 transmission type; sub3 inhibit time in 100 µs; sub5 event
//! timer in ms), the mapping at 0x1A00 + n − 1 (sub0 count, entries `index << 16 | sub << 8 |
//! bits`).

use super::sdo::Address;
use super::{NodeId, cob};

/// Bit 31 of a PDO COB-ID: PDO not valid.
pub const PDO_NOT_VALID: u32 = 1 << 31;
/// Bit 30 of a PDO COB-ID: RTR not allowed.
pub const RTR_NOT_ALLOWED: u32 = 1 << 30;

/// One mapping entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub struct MappingEntry {
    /// The mapped object.
    pub addr: Address,
    /// Its length in bits.
    pub bits: u8,
}

impl MappingEntry {
    /// `index:sub`, `bits` long.
    pub const fn new(index: u16, sub: u8, bits: u8) -> Self {
        Self {
            addr: Address::new(index, sub),
            bits,
        }
    }

    /// The 32-bit mapping value.
    pub fn encode(self) -> u32 {
        u32::from(self.addr.index) << 16 | u32::from(self.addr.sub) << 8 | u32::from(self.bits)
    }

    /// Decode a 32-bit mapping value.
    pub fn decode(v: u32) -> Self {
        Self::new((v >> 16) as u16, (v >> 8) as u8, v as u8)
    }
}

/// Why a PDO configuration or payload is rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum PdoError {
    /// PDO number outside 1..=4.
    #[error("PDO number {0} outside 1..=4")]
    Number(u8),
    /// Mapped objects exceed 64 bits.
    #[error("mapping is {0} bits, more than 64")]
    TooLong(u32),
    /// Only whole-byte entries are supported.
    #[error("mapping entry of {0} bits is not a whole number of bytes")]
    Unaligned(u8),
    /// More than 8 entries.
    #[error("{0} mapping entries, at most 8")]
    TooManyEntries(usize),
    /// Payload shorter than the mapping.
    #[error("PDO payload has {got} bytes, mapping needs {expected}")]
    Length {
        /// Bytes the mapping needs.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
}

/// A TPDO configuration the master writes to a node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TpdoConfig {
    /// TPDO number 1..=4.
    pub number: u8,
    /// Transmission type (254/255 event-driven, 1..=240 every n-th SYNC).
    pub transmission_type: u8,
    /// Inhibit time, multiples of 100 µs.
    pub inhibit_100us: u16,
    /// Event timer, ms (0 = off).
    pub event_timer_ms: u16,
    /// Mapped objects in payload order.
    pub mapping: Vec<MappingEntry>,
}

impl TpdoConfig {
    /// Check the configuration.
    pub fn validate(&self) -> Result<(), PdoError> {
        if !(1..=4).contains(&self.number) {
            return Err(PdoError::Number(self.number));
        }
        if self.mapping.len() > 8 {
            return Err(PdoError::TooManyEntries(self.mapping.len()));
        }
        if let Some(e) = self.mapping.iter().find(|e| e.bits % 8 != 0 || e.bits == 0) {
            return Err(PdoError::Unaligned(e.bits));
        }
        let bits: u32 = self.mapping.iter().map(|e| u32::from(e.bits)).sum();
        if bits > 64 {
            return Err(PdoError::TooLong(bits));
        }
        Ok(())
    }

    /// The default COB-ID of this TPDO for `node`.
    pub fn cob_id(&self, node: NodeId) -> u16 {
        cob::of(cob::TPDO[usize::from(self.number.clamp(1, 4) - 1)], node)
    }

    /// The SDO writes that configure this TPDO, in the order CANopenNode `CO_PDO.h` gives:
    /// disable (bit 31), mapping count 0, entries, count, parameters, enable.
    pub fn sdo_writes(&self, node: NodeId) -> Result<Vec<(Address, Vec<u8>)>, PdoError> {
        self.validate()?;
        let comm = 0x1800 + u16::from(self.number - 1);
        let map = 0x1A00 + u16::from(self.number - 1);
        let cob_id = u32::from(self.cob_id(node));
        let mut w = vec![
            (
                Address::new(comm, 1),
                (cob_id | PDO_NOT_VALID).to_le_bytes().to_vec(),
            ),
            (Address::new(map, 0), vec![0]),
        ];
        for (i, e) in self.mapping.iter().enumerate() {
            w.push((
                Address::new(map, i as u8 + 1),
                e.encode().to_le_bytes().to_vec(),
            ));
        }
        w.push((Address::new(map, 0), vec![self.mapping.len() as u8]));
        w.push((Address::new(comm, 2), vec![self.transmission_type]));
        w.push((
            Address::new(comm, 3),
            self.inhibit_100us.to_le_bytes().to_vec(),
        ));
        w.push((
            Address::new(comm, 5),
            self.event_timer_ms.to_le_bytes().to_vec(),
        ));
        w.push((Address::new(comm, 1), cob_id.to_le_bytes().to_vec()));
        Ok(w)
    }

    /// Split a received payload into the raw (zero-extended, little-endian) mapped values.
    pub fn decode(&self, data: &[u8]) -> Result<Vec<(Address, u64)>, PdoError> {
        decode_mapped(&self.mapping, data)
    }
}

/// Split a payload by a mapping into raw little-endian values.
pub fn decode_mapped(
    mapping: &[MappingEntry],
    data: &[u8],
) -> Result<Vec<(Address, u64)>, PdoError> {
    let expected: usize = mapping.iter().map(|e| usize::from(e.bits / 8)).sum();
    if let Some(e) = mapping.iter().find(|e| e.bits % 8 != 0 || e.bits > 64) {
        return Err(PdoError::Unaligned(e.bits));
    }
    if expected > 8 {
        return Err(PdoError::TooLong(expected as u32 * 8));
    }
    if data.len() < expected {
        return Err(PdoError::Length {
            expected,
            got: data.len(),
        });
    }
    let mut off = 0;
    Ok(mapping
        .iter()
        .map(|e| {
            let n = usize::from(e.bits / 8);
            let mut b = [0u8; 8];
            b[..n].copy_from_slice(&data[off..off + n]);
            off += n;
            (e.addr, u64::from_le_bytes(b))
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sw_pos() -> TpdoConfig {
        TpdoConfig {
            number: 1,
            transmission_type: 255,
            inhibit_100us: 0,
            event_timer_ms: 10,
            mapping: vec![
                MappingEntry::new(0x6041, 0, 16),
                MappingEntry::new(0x6064, 0, 32),
            ],
        }
    }

    #[test]
    fn mapping_values_from_the_reference() {
        assert_eq!(MappingEntry::new(0x6041, 0, 16).encode(), 0x6041_0010);
        assert_eq!(MappingEntry::new(0x6064, 0, 32).encode(), 0x6064_0020);
        assert_eq!(MappingEntry::new(0x6040, 0, 16).encode(), 0x6040_0010);
        assert_eq!(MappingEntry::new(0x607A, 0, 32).encode(), 0x607A_0020);
        assert_eq!(
            MappingEntry::decode(0x6064_0020),
            MappingEntry::new(0x6064, 0, 32)
        );
    }

    #[test]
    fn configuration_sequence() {
        let n5 = NodeId::new(5).unwrap();
        let w = sw_pos().sdo_writes(n5).unwrap();
        let got: Vec<String> = w
            .iter()
            .map(|(a, d)| {
                format!(
                    "{a}={}",
                    d.iter().map(|b| format!("{b:02X}")).collect::<String>()
                )
            })
            .collect();
        assert_eq!(
            got,
            [
                "1800:01=85010080",
                "1A00:00=00",
                "1A00:01=10004160",
                "1A00:02=20006460",
                "1A00:00=02",
                "1800:02=FF",
                "1800:03=0000",
                "1800:05=0A00",
                "1800:01=85010000",
            ]
        );
    }

    #[test]
    fn decode_payload() {
        let v = sw_pos()
            .decode(&[0x37, 0x02, 0x39, 0x8E, 0x03, 0x00])
            .unwrap();
        assert_eq!(v[0], (Address::new(0x6041, 0), 0x0237));
        assert_eq!(v[1], (Address::new(0x6064, 0), 233_017));
        assert_eq!(
            sw_pos().decode(&[0x37, 0x02]),
            Err(PdoError::Length {
                expected: 6,
                got: 2
            })
        );
    }

    #[test]
    fn invalid_configs() {
        let mut c = sw_pos();
        c.mapping.push(MappingEntry::new(0x606C, 0, 32));
        assert_eq!(c.validate(), Err(PdoError::TooLong(80)));
        c.mapping = vec![MappingEntry::new(0x6041, 0, 12)];
        assert_eq!(c.validate(), Err(PdoError::Unaligned(12)));
        c.mapping.clear();
        c.number = 5;
        assert_eq!(c.validate(), Err(PdoError::Number(5)));
    }

    proptest! {
        #[test]
        fn decode_never_panics(
            bits in proptest::collection::vec(any::<u8>(), 0..10),
            data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let m: Vec<_> = bits.iter().map(|&b| MappingEntry::new(0x6041, 0, b)).collect();
            let _ = decode_mapped(&m, &data);
        }

        #[test]
        fn entry_round_trip(v in any::<u32>()) {
            prop_assert_eq!(MappingEntry::decode(v).encode(), v);
        }
    }
}
