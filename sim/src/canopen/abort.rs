//! The SDO abort codes the simulated server sends (CiA 301 table 22), written from the
//! spec table in docs/protocols/canopen.md §1.3.

/// An SDO abort code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Abort {
    /// 0x05030000 toggle bit not alternated.
    ToggleBitNotAlternated,
    /// 0x05040000 SDO protocol timed out.
    TimedOut,
    /// 0x05040001 command specifier not valid or unknown.
    CommandSpecifier,
    /// 0x05040005 out of memory.
    OutOfMemory,
    /// 0x06010000 unsupported access to an object.
    UnsupportedAccess,
    /// 0x06010001 attempt to read a write-only object.
    ReadWriteOnly,
    /// 0x06010002 attempt to write a read-only object.
    WriteReadOnly,
    /// 0x06020000 object does not exist.
    ObjectDoesNotExist,
    /// 0x06040041 object cannot be mapped to the PDO.
    CannotMap,
    /// 0x06040042 mapping would exceed the PDO length.
    PdoLength,
    /// 0x06040043 general parameter incompatibility.
    ParameterIncompatibility,
    /// 0x06060000 hardware error.
    Hardware,
    /// 0x06070010 data type / length mismatch.
    TypeMismatch,
    /// 0x06070012 length too high.
    LengthTooHigh,
    /// 0x06070013 length too low.
    LengthTooLow,
    /// 0x06090011 sub-index does not exist.
    SubIndexDoesNotExist,
    /// 0x06090030 invalid value.
    InvalidValue,
    /// 0x06090031 value too high.
    ValueTooHigh,
    /// 0x06090032 value too low.
    ValueTooLow,
    /// 0x06090036 maximum less than minimum.
    MaxLessThanMin,
    /// 0x08000000 general error.
    General,
    /// 0x08000020 cannot transfer or store.
    CannotStore,
    /// 0x08000021 ... because of local control.
    LocalControl,
    /// 0x08000022 ... because of the present device state.
    DeviceState,
    /// 0x08000024 no data available.
    NoData,
    /// Any other code (fault injection).
    Other(u32),
}

impl Abort {
    /// The 32-bit code.
    pub fn code(self) -> u32 {
        match self {
            Self::ToggleBitNotAlternated => 0x0503_0000,
            Self::TimedOut => 0x0504_0000,
            Self::CommandSpecifier => 0x0504_0001,
            Self::OutOfMemory => 0x0504_0005,
            Self::UnsupportedAccess => 0x0601_0000,
            Self::ReadWriteOnly => 0x0601_0001,
            Self::WriteReadOnly => 0x0601_0002,
            Self::ObjectDoesNotExist => 0x0602_0000,
            Self::CannotMap => 0x0604_0041,
            Self::PdoLength => 0x0604_0042,
            Self::ParameterIncompatibility => 0x0604_0043,
            Self::Hardware => 0x0606_0000,
            Self::TypeMismatch => 0x0607_0010,
            Self::LengthTooHigh => 0x0607_0012,
            Self::LengthTooLow => 0x0607_0013,
            Self::SubIndexDoesNotExist => 0x0609_0011,
            Self::InvalidValue => 0x0609_0030,
            Self::ValueTooHigh => 0x0609_0031,
            Self::ValueTooLow => 0x0609_0032,
            Self::MaxLessThanMin => 0x0609_0036,
            Self::General => 0x0800_0000,
            Self::CannotStore => 0x0800_0020,
            Self::LocalControl => 0x0800_0021,
            Self::DeviceState => 0x0800_0022,
            Self::NoData => 0x0800_0024,
            Self::Other(c) => c,
        }
    }
}
