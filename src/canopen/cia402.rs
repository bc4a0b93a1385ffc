//! CiA 402 drive profile: object indices, statusword decoding, controlword commands
//! (docs/protocols/canopen.md §2).

/// Object dictionary indices used by this crate (§2.1).
pub mod obj {
    /// Device type.
    pub const DEVICE_TYPE: u16 = 0x1000;
    /// Error register.
    pub const ERROR_REGISTER: u16 = 0x1001;
    /// Manufacturer device name (VISIBLE_STRING).
    pub const DEVICE_NAME: u16 = 0x1008;
    /// Producer heartbeat time, ms.
    pub const HEARTBEAT_TIME: u16 = 0x1017;
    /// Identity object (sub 1 vendor, 2 product, 3 revision, 4 serial).
    pub const IDENTITY: u16 = 0x1018;
    /// Error code.
    pub const ERROR_CODE: u16 = 0x603F;
    /// Controlword.
    pub const CONTROLWORD: u16 = 0x6040;
    /// Statusword.
    pub const STATUSWORD: u16 = 0x6041;
    /// Quick stop option code.
    pub const QUICK_STOP_OPTION: u16 = 0x605A;
    /// Modes of operation.
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    /// Modes of operation display.
    pub const MODES_DISPLAY: u16 = 0x6061;
    /// Position actual value.
    pub const POSITION_ACTUAL: u16 = 0x6064;
    /// Following error window.
    pub const FOLLOWING_ERROR_WINDOW: u16 = 0x6065;
    /// Following error time out, ms.
    pub const FOLLOWING_ERROR_TIMEOUT: u16 = 0x6066;
    /// Position window.
    pub const POSITION_WINDOW: u16 = 0x6067;
    /// Position window time, ms.
    pub const POSITION_WINDOW_TIME: u16 = 0x6068;
    /// Velocity actual value.
    pub const VELOCITY_ACTUAL: u16 = 0x606C;
    /// Target position.
    pub const TARGET_POSITION: u16 = 0x607A;
    /// Software position limit (sub 1 min, 2 max).
    pub const SOFTWARE_POSITION_LIMIT: u16 = 0x607D;
    /// Profile velocity.
    pub const PROFILE_VELOCITY: u16 = 0x6081;
    /// Profile acceleration.
    pub const PROFILE_ACCELERATION: u16 = 0x6083;
    /// Profile deceleration.
    pub const PROFILE_DECELERATION: u16 = 0x6084;
    /// Quick stop deceleration.
    pub const QUICK_STOP_DECELERATION: u16 = 0x6085;
    /// Supported drive modes.
    pub const SUPPORTED_DRIVE_MODES: u16 = 0x6502;
}

/// Controlword values and bits (§2.2, §2.4).
pub mod cw {
    /// Shutdown (transitions 2, 6, 8).
    pub const SHUTDOWN: u16 = 0x0006;
    /// Switch on (3) / disable operation (5).
    pub const SWITCH_ON: u16 = 0x0007;
    /// Enable operation (4, 16).
    pub const ENABLE_OPERATION: u16 = 0x000F;
    /// Disable voltage (7, 9, 10, 12).
    pub const DISABLE_VOLTAGE: u16 = 0x0000;
    /// Quick stop (7, 10, 11).
    pub const QUICK_STOP: u16 = 0x0002;
    /// Fault reset, on the rising edge (15).
    pub const FAULT_RESET: u16 = 0x0080;
    /// PP: new set-point (rising edge).
    pub const NEW_SET_POINT: u16 = 0x0010;
    /// PP: change set immediately.
    pub const CHANGE_IMMEDIATELY: u16 = 0x0020;
    /// PP: relative target.
    pub const RELATIVE: u16 = 0x0040;
    /// Halt.
    pub const HALT: u16 = 0x0100;
}

/// Statusword bits (§2.3).
pub mod sw {
    /// Ready to switch on.
    pub const READY_TO_SWITCH_ON: u16 = 1 << 0;
    /// Switched on.
    pub const SWITCHED_ON: u16 = 1 << 1;
    /// Operation enabled.
    pub const OPERATION_ENABLED: u16 = 1 << 2;
    /// Fault.
    pub const FAULT: u16 = 1 << 3;
    /// Voltage enabled.
    pub const VOLTAGE_ENABLED: u16 = 1 << 4;
    /// Quick stop (0 = quick stop active).
    pub const QUICK_STOP: u16 = 1 << 5;
    /// Switch on disabled.
    pub const SWITCH_ON_DISABLED: u16 = 1 << 6;
    /// Warning.
    pub const WARNING: u16 = 1 << 7;
    /// Remote.
    pub const REMOTE: u16 = 1 << 9;
    /// Target reached.
    pub const TARGET_REACHED: u16 = 1 << 10;
    /// Internal limit active.
    pub const INTERNAL_LIMIT: u16 = 1 << 11;
    /// PP: set-point acknowledge.
    pub const SET_POINT_ACK: u16 = 1 << 12;
    /// PP: following error.
    pub const FOLLOWING_ERROR: u16 = 1 << 13;
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The CiA 402 power state machine states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    /// Not ready to switch on.
    NotReadyToSwitchOn,
    /// Switch on disabled.
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on.
    SwitchedOn,
    /// Operation enabled.
    OperationEnabled,
    /// Quick stop active.
    QuickStopActive,
    /// Fault reaction active.
    FaultReactionActive,
    /// Fault.
    Fault,
}

impl State {
    /// The state's name as records and reports show it, e.g. `operation_enabled`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::NotReadyToSwitchOn => "not_ready_to_switch_on",
            Self::SwitchOnDisabled => "switch_on_disabled",
            Self::ReadyToSwitchOn => "ready_to_switch_on",
            Self::SwitchedOn => "switched_on",
            Self::OperationEnabled => "operation_enabled",
            Self::QuickStopActive => "quick_stop_active",
            Self::FaultReactionActive => "fault_reaction_active",
            Self::Fault => "fault",
        }
    }

    /// Decode with the (mask, value) table of §2.3. `None` for patterns outside it.
    pub fn decode(statusword: u16) -> Option<Self> {
        let s = statusword;
        Some(match (s & 0x4F, s & 0x6F) {
            (0x00, _) => Self::NotReadyToSwitchOn,
            (0x40, _) => Self::SwitchOnDisabled,
            (0x0F, _) => Self::FaultReactionActive,
            (0x08, _) => Self::Fault,
            (_, 0x21) => Self::ReadyToSwitchOn,
            (_, 0x23) => Self::SwitchedOn,
            (_, 0x27) => Self::OperationEnabled,
            (_, 0x07) => Self::QuickStopActive,
            _ => return None,
        })
    }

    /// The controlword that moves one step towards Operation Enabled, or `None` when the
    /// drive is there, or must be waited for (automatic transitions 0, 1, 14). From Fault the
    /// caller must first write a controlword with bit 7 cleared so that this is a rising edge.
    pub fn step_to_enabled(self) -> Option<u16> {
        match self {
            Self::SwitchOnDisabled => Some(cw::SHUTDOWN),
            Self::ReadyToSwitchOn => Some(cw::SWITCH_ON),
            Self::SwitchedOn => Some(cw::ENABLE_OPERATION),
            Self::QuickStopActive => Some(cw::DISABLE_VOLTAGE),
            Self::Fault => Some(cw::FAULT_RESET),
            Self::OperationEnabled | Self::NotReadyToSwitchOn | Self::FaultReactionActive => None,
        }
    }
}

/// Modes of operation (0x6060 values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Mode {
    /// 1: profile position.
    ProfilePosition,
    /// 3: profile velocity.
    ProfileVelocity,
    /// 6: homing.
    Homing,
    /// 8: cyclic synchronous position.
    CyclicSyncPosition,
}

impl Mode {
    /// The 0x6060 value.
    pub fn code(self) -> i8 {
        match self {
            Self::ProfilePosition => 1,
            Self::ProfileVelocity => 3,
            Self::Homing => 6,
            Self::CyclicSyncPosition => 8,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn state_table() {
        assert_eq!(State::decode(0x0000), Some(State::NotReadyToSwitchOn));
        assert_eq!(State::decode(0x0250), Some(State::SwitchOnDisabled));
        assert_eq!(State::decode(0x0231), Some(State::ReadyToSwitchOn));
        assert_eq!(State::decode(0x0233), Some(State::SwitchedOn));
        assert_eq!(State::decode(0x0237), Some(State::OperationEnabled));
        assert_eq!(State::decode(0x1637), Some(State::OperationEnabled));
        assert_eq!(State::decode(0x0217), Some(State::QuickStopActive));
        assert_eq!(State::decode(0x021F), Some(State::FaultReactionActive));
        assert_eq!(State::decode(0x0218), Some(State::Fault));
        assert_eq!(State::decode(0x0208), Some(State::Fault));
        assert_eq!(State::decode(0x0001), None);
    }

    #[test]
    fn enable_path() {
        let mut s = State::SwitchOnDisabled;
        let mut cws = vec![];
        while let Some(c) = s.step_to_enabled() {
            cws.push(c);
            s = match c {
                cw::SHUTDOWN => State::ReadyToSwitchOn,
                cw::SWITCH_ON => State::SwitchedOn,
                cw::ENABLE_OPERATION => State::OperationEnabled,
                _ => unreachable!(),
            };
        }
        assert_eq!(cws, [0x0006, 0x0007, 0x000F]);
        assert_eq!(State::Fault.step_to_enabled(), Some(0x0080));
    }

    proptest! {
        #[test]
        fn decode_total_on_bits_outside_the_masks(s in any::<u16>()) {
            // Bits outside 0x6F never change the decoded state.
            prop_assert_eq!(State::decode(s), State::decode(s & 0x6F));
        }
    }
}
