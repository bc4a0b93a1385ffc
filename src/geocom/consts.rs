//! Named RPC numbers and return codes (docs/protocols/geocom.md §3, §5).

/// RPC numbers of the subset the driver uses (docs/protocols/geocom.md §3).
pub mod rpc {
    /// `COM_NullProc`: a no-op, for connection checks.
    pub const COM_NULL_PROC: u16 = 0;
    /// `COM_SetDoublePrecision`.
    pub const COM_SET_DOUBLE_PRECISION: u16 = 107;
    /// `COM_GetDoublePrecision`.
    pub const COM_GET_DOUBLE_PRECISION: u16 = 108;
    /// `COM_GetSWVersion`: GeoCOM server release, version, subversion.
    pub const COM_GET_SW_VERSION: u16 = 110;
    /// `TMC_GetAngle1` (C name `TMC_GetAngle`): angles, inclination, face.
    pub const TMC_GET_ANGLE1: u16 = 2003;
    /// `TMC_SetInclineSwitch`: dual-axis compensator on/off.
    pub const TMC_SET_INCLINE_SWITCH: u16 = 2006;
    /// `TMC_GetInclineSwitch`.
    pub const TMC_GET_INCLINE_SWITCH: u16 = 2007;
    /// `TMC_DoMeasure`.
    pub const TMC_DO_MEASURE: u16 = 2008;
    /// `TMC_GetAngSwitch`: which on-board angle corrections are active.
    pub const TMC_GET_ANG_SWITCH: u16 = 2014;
    /// `TMC_SetAngSwitch`.
    pub const TMC_SET_ANG_SWITCH: u16 = 2016;
    /// `TMC_GetFace`.
    pub const TMC_GET_FACE: u16 = 2026;
    /// `TMC_GetAngle5`: Hz and V only.
    pub const TMC_GET_ANGLE5: u16 = 2107;
    /// `TMC_IfDataIncCorrError`: last measurement not incline-corrected.
    pub const TMC_IF_DATA_INC_CORR_ERROR: u16 = 2115;
    /// `CSV_GetInstrumentNo`: serial number.
    pub const CSV_GET_INSTRUMENT_NO: u16 = 5003;
    /// `CSV_GetInstrumentName`.
    pub const CSV_GET_INSTRUMENT_NAME: u16 = 5004;
    /// `CSV_GetSWVersion`: system firmware release, version, subversion.
    pub const CSV_GET_SW_VERSION: u16 = 5034;
    /// `CSV_GetDeviceConfig`: device class and type bitmask.
    pub const CSV_GET_DEVICE_CONFIG: u16 = 5035;
    /// `AUT_SetTol`.
    pub const AUT_SET_TOL: u16 = 9007;
    /// `AUT_ReadTol`.
    pub const AUT_READ_TOL: u16 = 9008;
    /// `AUT_SetTimeout`.
    pub const AUT_SET_TIMEOUT: u16 = 9011;
    /// `AUT_ReadTimeout`.
    pub const AUT_READ_TIMEOUT: u16 = 9012;
    /// `AUT_MakePositioning`.
    pub const AUT_MAKE_POSITIONING: u16 = 9027;
    /// `AUT_ChangeFace`.
    pub const AUT_CHANGE_FACE: u16 = 9028;

    /// The name of an RPC of this subset.
    pub fn name(rpc: u16) -> Option<&'static str> {
        Some(match rpc {
            COM_NULL_PROC => "COM_NullProc",
            COM_SET_DOUBLE_PRECISION => "COM_SetDoublePrecision",
            COM_GET_DOUBLE_PRECISION => "COM_GetDoublePrecision",
            COM_GET_SW_VERSION => "COM_GetSWVersion",
            TMC_GET_ANGLE1 => "TMC_GetAngle1",
            TMC_SET_INCLINE_SWITCH => "TMC_SetInclineSwitch",
            TMC_GET_INCLINE_SWITCH => "TMC_GetInclineSwitch",
            TMC_DO_MEASURE => "TMC_DoMeasure",
            TMC_GET_ANG_SWITCH => "TMC_GetAngSwitch",
            TMC_SET_ANG_SWITCH => "TMC_SetAngSwitch",
            TMC_GET_FACE => "TMC_GetFace",
            TMC_GET_ANGLE5 => "TMC_GetAngle5",
            TMC_IF_DATA_INC_CORR_ERROR => "TMC_IfDataIncCorrError",
            CSV_GET_INSTRUMENT_NO => "CSV_GetInstrumentNo",
            CSV_GET_INSTRUMENT_NAME => "CSV_GetInstrumentName",
            CSV_GET_SW_VERSION => "CSV_GetSWVersion",
            CSV_GET_DEVICE_CONFIG => "CSV_GetDeviceConfig",
            AUT_SET_TOL => "AUT_SetTol",
            AUT_READ_TOL => "AUT_ReadTol",
            AUT_SET_TIMEOUT => "AUT_SetTimeout",
            AUT_READ_TIMEOUT => "AUT_ReadTimeout",
            AUT_MAKE_POSITIONING => "AUT_MakePositioning",
            AUT_CHANGE_FACE => "AUT_ChangeFace",
            _ => return None,
        })
    }
}

/// GeoCOM return codes (`GRC_*`, docs/protocols/geocom.md §5).
pub mod grc {
    /// Success.
    pub const OK: u16 = 0;
    /// Unknown error.
    pub const UNDEFINED: u16 = 1;
    /// Invalid parameter.
    pub const IVPARAM: u16 = 2;
    /// Invalid result.
    pub const IVRESULT: u16 = 3;
    /// Fatal error.
    pub const FATAL: u16 = 4;
    /// Not implemented.
    pub const NOT_IMPL: u16 = 5;
    /// Function timed out.
    pub const TIME_OUT: u16 = 6;
    /// Set-up incomplete.
    pub const SET_INCOMPL: u16 = 7;
    /// Aborted.
    pub const ABORT: u16 = 8;
    /// Subsystem shut down.
    pub const SHUT_DOWN: u16 = 12;
    /// System busy.
    pub const SYSBUSY: u16 = 13;
    /// Hardware failure.
    pub const HWFAILURE: u16 = 14;
    /// Instrument tilt out of range.
    pub const INSTRUMENT_TILT: u16 = 22;
    /// Not OK.
    pub const NOTOK: u16 = 26;
    /// Not available (licence key not available).
    pub const NA: u16 = 27;
    /// Stopped.
    pub const STOPPED: u16 = 29;
    /// Warning: measurement without full correction (data valid).
    pub const TMC_NO_FULL_CORRECTION: u16 = 1283;
    /// Info: accuracy cannot be guaranteed (data valid).
    pub const TMC_ACCURACY_GUARANTEE: u16 = 1284;
    /// Warning: only the angle measurement is valid (data valid).
    pub const TMC_ANGLE_OK: u16 = 1285;
    /// Only angles valid, without full correction.
    pub const TMC_ANGLE_NOT_FULL_CORR: u16 = 1288;
    /// Only angles valid, accuracy not guaranteed.
    pub const TMC_ANGLE_NO_ACC_GUARANTY: u16 = 1289;
    /// Error: no angle measurement.
    pub const TMC_ANGLE_ERROR: u16 = 1290;
    /// System busy, no measurement.
    pub const TMC_BUSY: u16 = 1293;
    /// Position not reached within the AUT timeout.
    pub const AUT_TIMEOUT: u16 = 8704;
    /// Detent error.
    pub const AUT_DETENT_ERROR: u16 = 8705;
    /// Angle error.
    pub const AUT_ANGLE_ERROR: u16 = 8706;
    /// The instrument has no motorization.
    pub const AUT_MOTOR_ERROR: u16 = 8707;
    /// Position not exactly reached.
    pub const AUT_INCACC: u16 = 8708;
    /// No target found.
    pub const AUT_NO_TARGET: u16 = 8710;
    /// Client cannot decode the reply.
    pub const COM_CANT_DECODE: u16 = 3074;
    /// Request timed out.
    pub const COM_TIMEDOUT: u16 = 3077;
    /// Packet format error.
    pub const COM_WRONG_FORMAT: u16 = 3078;
    /// Server cannot decode the request.
    pub const COM_CANT_DECODE_REQ: u16 = 3080;
    /// Unknown or unavailable RPC.
    pub const COM_PROC_UNAVAIL: u16 = 3081;
    /// Transaction id mismatch (client side).
    pub const COM_TR_ID_MISMATCH: u16 = 3093;
    /// Receive buffer overflow.
    pub const COM_OVERRUN: u16 = 3100;
    /// Checksum received at the server is wrong; the packet was not decoded.
    pub const COM_SRVR_RX_CHECKSUM_ERROR: u16 = 3101;
    /// Checksum received at the client is wrong.
    pub const COM_CLNT_RX_CHECKSUM_ERROR: u16 = 3102;
    /// Consecutive request before the reply.
    pub const COM_CONS_REQ: u16 = 3107;
    /// No checksum in the ASCII protocol available.
    pub const COM_NO_CHECKSUM: u16 = 3110;

    /// Warnings that still carry valid data (docs/protocols/geocom.md §5.2: parse the values, report the
    /// warning).
    pub fn is_warning_with_data(code: u16) -> bool {
        matches!(
            code,
            TMC_NO_FULL_CORRECTION
                | TMC_ACCURACY_GUARANTEE
                | TMC_ANGLE_OK
                | TMC_ANGLE_NOT_FULL_CORR
                | TMC_ANGLE_NO_ACC_GUARANTY
        )
    }

    /// Communication return codes after which the request was certainly not executed, so that
    /// even a non-idempotent request may be sent again.
    pub fn com_not_executed(code: u16) -> bool {
        matches!(
            code,
            COM_WRONG_FORMAT
                | COM_CANT_DECODE_REQ
                | COM_OVERRUN
                | COM_SRVR_RX_CHECKSUM_ERROR
                | COM_CONS_REQ
        )
    }

    /// The name of a return code, where known.
    pub fn name(code: u16) -> Option<&'static str> {
        Some(match code {
            OK => "GRC_OK",
            UNDEFINED => "GRC_UNDEFINED",
            IVPARAM => "GRC_IVPARAM",
            IVRESULT => "GRC_IVRESULT",
            FATAL => "GRC_FATAL",
            NOT_IMPL => "GRC_NOT_IMPL",
            TIME_OUT => "GRC_TIME_OUT",
            SET_INCOMPL => "GRC_SET_INCOMPL",
            ABORT => "GRC_ABORT",
            SHUT_DOWN => "GRC_SHUT_DOWN",
            SYSBUSY => "GRC_SYSBUSY",
            HWFAILURE => "GRC_HWFAILURE",
            INSTRUMENT_TILT => "GRC_INSTRUMENT_TILT",
            NOTOK => "GRC_NOTOK",
            NA => "GRC_NA",
            STOPPED => "GRC_STOPPED",
            TMC_NO_FULL_CORRECTION => "GRC_TMC_NO_FULL_CORRECTION",
            TMC_ACCURACY_GUARANTEE => "GRC_TMC_ACCURACY_GUARANTEE",
            TMC_ANGLE_OK => "GRC_TMC_ANGLE_OK",
            TMC_ANGLE_NOT_FULL_CORR => "GRC_TMC_ANGLE_NOT_FULL_CORR",
            TMC_ANGLE_NO_ACC_GUARANTY => "GRC_TMC_ANGLE_NO_ACC_GUARANTY",
            TMC_ANGLE_ERROR => "GRC_TMC_ANGLE_ERROR",
            TMC_BUSY => "GRC_TMC_BUSY",
            AUT_TIMEOUT => "GRC_AUT_TIMEOUT",
            AUT_DETENT_ERROR => "GRC_AUT_DETENT_ERROR",
            AUT_ANGLE_ERROR => "GRC_AUT_ANGLE_ERROR",
            AUT_MOTOR_ERROR => "GRC_AUT_MOTOR_ERROR",
            AUT_INCACC => "GRC_AUT_INCACC",
            AUT_NO_TARGET => "GRC_AUT_NO_TARGET",
            COM_CANT_DECODE => "GRC_COM_CANT_DECODE",
            COM_TIMEDOUT => "GRC_COM_TIMEDOUT",
            COM_WRONG_FORMAT => "GRC_COM_WRONG_FORMAT",
            COM_CANT_DECODE_REQ => "GRC_COM_CANT_DECODE_REQ",
            COM_PROC_UNAVAIL => "GRC_COM_PROC_UNAVAIL",
            COM_TR_ID_MISMATCH => "GRC_COM_TR_ID_MISMATCH",
            COM_OVERRUN => "GRC_COM_OVERRUN",
            COM_SRVR_RX_CHECKSUM_ERROR => "GRC_COM_SRVR_RX_CHECKSUM_ERROR",
            COM_CLNT_RX_CHECKSUM_ERROR => "GRC_COM_CLNT_RX_CHECKSUM_ERROR",
            COM_CONS_REQ => "GRC_COM_CONS_REQ",
            COM_NO_CHECKSUM => "GRC_COM_NO_CHECKSUM",
            _ => return None,
        })
    }
}
