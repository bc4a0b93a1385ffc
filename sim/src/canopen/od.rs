//! The simulated drive's object dictionary: typed entries with access rights, checked
//! against the SDO abort rules of CiA 301 (docs/protocols/canopen.md §1.3, §5.6).

use std::collections::BTreeMap;

use super::abort::Abort;

/// Access rights of an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// Read only (the device may change it).
    Ro,
    /// Read/write.
    Rw,
    /// Write only.
    Wo,
    /// Constant.
    Const,
}

/// Data type of an entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// UNSIGNED8.
    U8,
    /// UNSIGNED16.
    U16,
    /// UNSIGNED32.
    U32,
    /// INTEGER8.
    I8,
    /// INTEGER16.
    I16,
    /// INTEGER32.
    I32,
    /// VISIBLE_STRING of at most this many bytes.
    Str(usize),
}

impl Kind {
    /// Fixed size in bytes, `None` for strings.
    pub fn size(self) -> Option<usize> {
        match self {
            Self::U8 | Self::I8 => Some(1),
            Self::U16 | Self::I16 => Some(2),
            Self::U32 | Self::I32 => Some(4),
            Self::Str(_) => None,
        }
    }
}

/// One entry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// Access.
    pub access: Access,
    /// Type.
    pub kind: Kind,
    /// Value, little endian.
    pub value: Vec<u8>,
}

/// The object dictionary, keyed by (index, subindex).
#[derive(Debug, Clone, Default)]
pub struct ObjectDictionary {
    entries: BTreeMap<(u16, u8), Entry>,
}

impl ObjectDictionary {
    /// Insert or replace an entry. Numbers are given as `i64` and stored in the type's size.
    pub fn insert(&mut self, index: u16, sub: u8, access: Access, kind: Kind, value: i64) {
        let n = kind.size().unwrap_or(0);
        let value = value.to_le_bytes()[..n].to_vec();
        self.entries.insert(
            (index, sub),
            Entry {
                access,
                kind,
                value,
            },
        );
    }

    /// Insert a string entry.
    pub fn insert_str(&mut self, index: u16, sub: u8, access: Access, max: usize, s: &str) {
        self.entries.insert(
            (index, sub),
            Entry {
                access,
                kind: Kind::Str(max),
                value: s.as_bytes().to_vec(),
            },
        );
    }

    /// The entry, or the abort a read or write of it gives.
    pub fn entry(&self, index: u16, sub: u8) -> Result<&Entry, Abort> {
        if let Some(e) = self.entries.get(&(index, sub)) {
            return Ok(e);
        }
        if self
            .entries
            .range((index, 0)..=(index, 255))
            .next()
            .is_some()
        {
            Err(Abort::SubIndexDoesNotExist)
        } else {
            Err(Abort::ObjectDoesNotExist)
        }
    }

    /// Read access check and raw bytes.
    pub fn read(&self, index: u16, sub: u8) -> Result<Vec<u8>, Abort> {
        let e = self.entry(index, sub)?;
        if e.access == Access::Wo {
            return Err(Abort::ReadWriteOnly);
        }
        Ok(e.value.clone())
    }

    /// Check a write (existence, access, length) and return the value normalised to the type's
    /// size, without storing it.
    pub fn check_write(&self, index: u16, sub: u8, data: &[u8]) -> Result<Vec<u8>, Abort> {
        let e = self.entry(index, sub)?;
        if matches!(e.access, Access::Ro | Access::Const) {
            return Err(Abort::WriteReadOnly);
        }
        match e.kind {
            Kind::Str(max) => {
                if data.len() > max {
                    Err(Abort::LengthTooHigh)
                } else {
                    Ok(data.to_vec())
                }
            }
            k => {
                let n = k.size().unwrap_or(0);
                match data.len().cmp(&n) {
                    std::cmp::Ordering::Less => Err(Abort::LengthTooLow),
                    std::cmp::Ordering::Greater => Err(Abort::LengthTooHigh),
                    std::cmp::Ordering::Equal => Ok(data.to_vec()),
                }
            }
        }
    }

    /// Store a value without checks (the device's own updates).
    pub fn set_raw(&mut self, index: u16, sub: u8, data: Vec<u8>) {
        if let Some(e) = self.entries.get_mut(&(index, sub)) {
            e.value = data;
        }
    }

    /// Store a number without checks.
    pub fn set(&mut self, index: u16, sub: u8, v: i64) {
        if let Some(e) = self.entries.get_mut(&(index, sub)) {
            let n = e.kind.size().unwrap_or(0);
            e.value = v.to_le_bytes()[..n].to_vec();
        }
    }

    /// A number, sign-extended for signed types; 0 if absent.
    pub fn get(&self, index: u16, sub: u8) -> i64 {
        let Some(e) = self.entries.get(&(index, sub)) else {
            return 0;
        };
        let mut b = [0u8; 8];
        let n = e.value.len().min(8);
        b[..n].copy_from_slice(&e.value[..n]);
        let u = u64::from_le_bytes(b);
        match e.kind {
            Kind::I8 => i64::from(u as u8 as i8),
            Kind::I16 => i64::from(u as u16 as i16),
            Kind::I32 => i64::from(u as u32 as i32),
            _ => u as i64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn access_and_length_rules() {
        let mut od = ObjectDictionary::default();
        od.insert(0x6041, 0, Access::Ro, Kind::U16, 0x0250);
        od.insert(0x6040, 0, Access::Rw, Kind::U16, 0);
        od.insert(0x607D, 1, Access::Rw, Kind::I32, -5);
        od.insert_str(0x2001, 0, Access::Rw, 4, "ab");
        assert_eq!(od.read(0x6041, 0).unwrap(), vec![0x50, 0x02]);
        assert_eq!(od.read(0x2000, 0), Err(Abort::ObjectDoesNotExist));
        assert_eq!(od.read(0x607D, 3), Err(Abort::SubIndexDoesNotExist));
        assert_eq!(
            od.check_write(0x6041, 0, &[0, 0]),
            Err(Abort::WriteReadOnly)
        );
        assert_eq!(od.check_write(0x6040, 0, &[0]), Err(Abort::LengthTooLow));
        assert_eq!(
            od.check_write(0x6040, 0, &[0; 3]),
            Err(Abort::LengthTooHigh)
        );
        assert_eq!(
            od.check_write(0x2001, 0, b"abcde"),
            Err(Abort::LengthTooHigh)
        );
        assert_eq!(od.get(0x607D, 1), -5);
    }
}
