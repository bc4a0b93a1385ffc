//! Typed GeoCOM requests: each RPC is a type with its parameters, a pure parser of its reply
//! and its timeout class. [`super::Client::call`] does the I/O for all of them.

use super::consts::rpc;
use super::frame::{DecodeError, Params, Value};

/// Which client timeout applies to a request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeoutClass {
    /// An ordinary query or setting.
    Normal,
    /// A motorized movement (positioning, face change), which may take up to the AUT timeout.
    Motion,
}

/// A GeoCOM RPC with a typed reply.
pub trait Request {
    /// RPC number.
    const RPC: u16;
    /// Whether sending it twice has the same effect as once (so a timed-out attempt may be
    /// repeated). `AUT_ChangeFace` toggles, so it is not.
    const IDEMPOTENT: bool = true;
    /// The decoded reply.
    type Output;
    /// The request parameters.
    fn params(&self) -> Vec<Value> {
        Vec::new()
    }
    /// Decode the reply parameters (after the return code).
    fn parse(params: Params<'_>) -> Result<Self::Output, DecodeError>;
    /// Timeout class.
    fn timeout_class(&self) -> TimeoutClass {
        TimeoutClass::Normal
    }
}

/// Telescope face (`TMC_FACE`: 0 = face I, 1 = face II).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
pub enum Face {
    /// Face I (V < 180°).
    I,
    /// Face II.
    II,
}

impl Face {
    /// The other face.
    pub fn other(self) -> Face {
        match self {
            Face::I => Face::II,
            Face::II => Face::I,
        }
    }

    fn from_wire(v: i64) -> Option<Face> {
        match v {
            0 => Some(Face::I),
            1 => Some(Face::II),
            _ => None,
        }
    }
}

/// `TMC_INCLINE_PRG`: how the inclination is obtained for an angle measurement.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum InclineMode {
    /// 0 `TMC_MEA_INC`: measure the inclination now.
    #[default]
    Measure,
    /// 1 `TMC_AUTO_INC`: automatic (sensor or plane).
    Auto,
    /// 2 `TMC_PLANE_INC`: from the inclination plane.
    Plane,
}

impl InclineMode {
    fn wire(self) -> Value {
        Value::Long(match self {
            InclineMode::Measure => 0,
            InclineMode::Auto => 1,
            InclineMode::Plane => 2,
        })
    }
}

/// A (release, version, subversion) triple.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Version {
    /// Release.
    pub release: i64,
    /// Version.
    pub version: i64,
    /// Subversion.
    pub subversion: i64,
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}.{}", self.release, self.version, self.subversion)
    }
}

fn version(p: Params<'_>) -> Result<Version, DecodeError> {
    let p = p.expect_len(3)?;
    Ok(Version {
        release: p.i64(0)?,
        version: p.i64(1)?,
        subversion: p.i64(2)?,
    })
}

fn unit(p: Params<'_>) -> Result<(), DecodeError> {
    p.expect_len(0).map(|_| ())
}

/// The `CSV_GetDeviceConfig` reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct DeviceConfig {
    /// `TPS_DEVICE_CLASS` (e.g. 300 = TS30/TM30 0.5″).
    pub class: i64,
    /// `TPS_DEVICE_TYPE` bitmask.
    pub type_bits: u32,
}

impl DeviceConfig {
    /// Bit 0x0004: motorized.
    pub fn motorized(&self) -> bool {
        self.type_bits & 0x0004 != 0
    }

    /// Bit 0x0008: automatic target recognition.
    pub fn atr(&self) -> bool {
        self.type_bits & 0x0008 != 0
    }

    /// Bit 0x0100: autocollimation lamp.
    pub fn autocollimation_lamp(&self) -> bool {
        self.type_bits & 0x0100 != 0
    }
}

/// Hz and V, radians.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Angles {
    /// Horizontal circle reading, [0, 2π).
    pub hz: f64,
    /// Zenith angle.
    pub v: f64,
}

/// The full `TMC_GetAngle1` reply: angles, their accuracy, the compensator readings and the face.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AngleComplete {
    /// Horizontal circle reading, rad.
    pub hz: f64,
    /// Zenith angle, rad.
    pub v: f64,
    /// The instrument's angle accuracy, rad.
    pub angle_accuracy: f64,
    /// Time of the angle measurement, ms (instrument clock).
    pub angle_time_ms: i64,
    /// Cross inclination, rad.
    pub cross_incline: f64,
    /// Length inclination, rad.
    pub length_incline: f64,
    /// Inclination accuracy, rad.
    pub incline_accuracy: f64,
    /// Time of the inclination measurement, ms.
    pub incline_time_ms: i64,
    /// Face.
    pub face: Face,
}

/// The on-board angle corrections (`TMC_GetAngSwitch`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct AngleCorrections {
    /// Inclination correction.
    pub incline: bool,
    /// Standing-axis correction.
    pub stand_axis: bool,
    /// Collimation correction.
    pub collimation: bool,
    /// Tilting-axis correction.
    pub tilt_axis: bool,
}

macro_rules! simple_request {
    ($(#[$m:meta])* $name:ident, $rpc:expr, $out:ty, $parse:expr) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
        pub struct $name;

        impl Request for $name {
            const RPC: u16 = $rpc;
            type Output = $out;
            fn parse(p: Params<'_>) -> Result<$out, DecodeError> {
                $parse(p)
            }
        }
    };
}

simple_request!(
    /// `COM_NullProc`.
    NullProc, rpc::COM_NULL_PROC, (), unit
);
simple_request!(
    /// `COM_GetDoublePrecision`: digits after the decimal point.
    GetDoublePrecision, rpc::COM_GET_DOUBLE_PRECISION, u8,
    |p: Params<'_>| p.expect_len(1)?.int::<u8>(0)
);
simple_request!(
    /// `COM_GetSWVersion`: GeoCOM server version.
    GetGeoComVersion, rpc::COM_GET_SW_VERSION, Version, version
);
simple_request!(
    /// `CSV_GetSWVersion`: system firmware version.
    GetFirmwareVersion, rpc::CSV_GET_SW_VERSION, Version, version
);
simple_request!(
    /// `CSV_GetInstrumentNo`: serial number.
    GetInstrumentNo, rpc::CSV_GET_INSTRUMENT_NO, i64,
    |p: Params<'_>| p.expect_len(1)?.i64(0)
);
simple_request!(
    /// `CSV_GetInstrumentName`.
    GetInstrumentName, rpc::CSV_GET_INSTRUMENT_NAME, String,
    |p: Params<'_>| p.expect_len(1)?.str(0).map(str::to_owned)
);
simple_request!(
    /// `CSV_GetDeviceConfig`.
    GetDeviceConfig, rpc::CSV_GET_DEVICE_CONFIG, DeviceConfig,
    |p: Params<'_>| {
        let p = p.expect_len(2)?;
        Ok(DeviceConfig { class: p.i64(0)?, type_bits: p.int::<u32>(1)? })
    }
);
simple_request!(
    /// `TMC_GetFace`.
    GetFace, rpc::TMC_GET_FACE, Face,
    |p: Params<'_>| {
        let p = p.expect_len(1)?;
        let v = p.i64(0)?;
        Face::from_wire(v).ok_or(DecodeError::Type { index: 0, expected: "face 0/1", got: v.to_string() })
    }
);
simple_request!(
    /// `TMC_GetInclineSwitch`: compensator on?
    GetInclineSwitch, rpc::TMC_GET_INCLINE_SWITCH, bool,
    |p: Params<'_>| p.expect_len(1)?.bool(0)
);
simple_request!(
    /// `TMC_IfDataIncCorrError`: was the last measurement *not* incline-corrected?
    IfDataIncCorrError, rpc::TMC_IF_DATA_INC_CORR_ERROR, bool,
    |p: Params<'_>| p.expect_len(1)?.bool(0)
);
simple_request!(
    /// `TMC_GetAngSwitch`.
    GetAngSwitch, rpc::TMC_GET_ANG_SWITCH, AngleCorrections,
    |p: Params<'_>| {
        let p = p.expect_len(4)?;
        Ok(AngleCorrections { incline: p.bool(0)?, stand_axis: p.bool(1)?, collimation: p.bool(2)?, tilt_axis: p.bool(3)? })
    }
);
simple_request!(
    /// `AUT_ReadTimeout`: positioning timeouts (Hz, V), s.
    ReadTimeout, rpc::AUT_READ_TIMEOUT, (f64, f64),
    |p: Params<'_>| { let p = p.expect_len(2)?; Ok((p.f64(0)?, p.f64(1)?)) }
);
simple_request!(
    /// `AUT_ReadTol`: positioning tolerances (Hz, V), rad.
    ReadTol, rpc::AUT_READ_TOL, (f64, f64),
    |p: Params<'_>| { let p = p.expect_len(2)?; Ok((p.f64(0)?, p.f64(1)?)) }
);

/// `COM_SetDoublePrecision`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetDoublePrecision(pub u8);

impl Request for SetDoublePrecision {
    const RPC: u16 = rpc::COM_SET_DOUBLE_PRECISION;
    type Output = ();
    fn params(&self) -> Vec<Value> {
        vec![Value::Long(i64::from(self.0))]
    }
    fn parse(p: Params<'_>) -> Result<(), DecodeError> {
        unit(p)
    }
}

/// `TMC_SetInclineSwitch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetInclineSwitch(pub bool);

impl Request for SetInclineSwitch {
    const RPC: u16 = rpc::TMC_SET_INCLINE_SWITCH;
    type Output = ();
    fn params(&self) -> Vec<Value> {
        vec![Value::Bool(self.0)]
    }
    fn parse(p: Params<'_>) -> Result<(), DecodeError> {
        unit(p)
    }
}

/// `TMC_SetAngSwitch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SetAngSwitch(pub AngleCorrections);

impl Request for SetAngSwitch {
    const RPC: u16 = rpc::TMC_SET_ANG_SWITCH;
    type Output = ();
    fn params(&self) -> Vec<Value> {
        let c = self.0;
        [c.incline, c.stand_axis, c.collimation, c.tilt_axis]
            .map(Value::Bool)
            .into()
    }
    fn parse(p: Params<'_>) -> Result<(), DecodeError> {
        unit(p)
    }
}

/// `AUT_SetTimeout`: positioning timeouts (Hz, V), s (7…60).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetTimeout(pub f64, pub f64);

impl Request for SetTimeout {
    const RPC: u16 = rpc::AUT_SET_TIMEOUT;
    type Output = ();
    fn params(&self) -> Vec<Value> {
        vec![Value::Double(self.0), Value::Double(self.1)]
    }
    fn parse(p: Params<'_>) -> Result<(), DecodeError> {
        unit(p)
    }
}

/// `TMC_GetAngle1`: the complete angle measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GetAngle1(pub InclineMode);

impl Request for GetAngle1 {
    const RPC: u16 = rpc::TMC_GET_ANGLE1;
    type Output = AngleComplete;
    fn params(&self) -> Vec<Value> {
        vec![self.0.wire()]
    }
    fn parse(p: Params<'_>) -> Result<AngleComplete, DecodeError> {
        let p = p.expect_len(9)?;
        let face = p.i64(8)?;
        Ok(AngleComplete {
            hz: p.f64(0)?,
            v: p.f64(1)?,
            angle_accuracy: p.f64(2)?,
            angle_time_ms: p.i64(3)?,
            cross_incline: p.f64(4)?,
            length_incline: p.f64(5)?,
            incline_accuracy: p.f64(6)?,
            incline_time_ms: p.i64(7)?,
            face: Face::from_wire(face).ok_or(DecodeError::Type {
                index: 8,
                expected: "face 0/1",
                got: face.to_string(),
            })?,
        })
    }
}

/// `TMC_GetAngle5`: Hz and V only.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GetAngle5(pub InclineMode);

impl Request for GetAngle5 {
    const RPC: u16 = rpc::TMC_GET_ANGLE5;
    type Output = Angles;
    fn params(&self) -> Vec<Value> {
        vec![self.0.wire()]
    }
    fn parse(p: Params<'_>) -> Result<Angles, DecodeError> {
        let p = p.expect_len(2)?;
        Ok(Angles {
            hz: p.f64(0)?,
            v: p.f64(1)?,
        })
    }
}

/// `AUT_POSMODE`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PosMode {
    /// 0 `AUT_NORMAL`.
    #[default]
    Normal,
    /// 1 `AUT_PRECISE`.
    Precise,
    /// 2 `AUT_FAST` (TM30/TS30).
    Fast,
}

impl PosMode {
    fn wire(self) -> Value {
        Value::Long(match self {
            PosMode::Normal => 0,
            PosMode::Precise => 1,
            PosMode::Fast => 2,
        })
    }
}

/// `AUT_MakePositioning`: turn the telescope to (Hz, V), radians, without ATR.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MakePositioning {
    /// Target Hz.
    pub hz: f64,
    /// Target V.
    pub v: f64,
    /// Positioning mode.
    pub mode: PosMode,
}

impl Request for MakePositioning {
    const RPC: u16 = rpc::AUT_MAKE_POSITIONING;
    type Output = ();
    fn params(&self) -> Vec<Value> {
        // Hz, V, POSMode, ATRMode (0 = AUT_POSITION), bDummy = 0.
        vec![
            Value::Double(self.hz),
            Value::Double(self.v),
            self.mode.wire(),
            Value::Long(0),
            Value::Long(0),
        ]
    }
    fn parse(p: Params<'_>) -> Result<(), DecodeError> {
        unit(p)
    }
    fn timeout_class(&self) -> TimeoutClass {
        TimeoutClass::Motion
    }
}

/// `AUT_ChangeFace`: transit the telescope to the other face. Not idempotent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ChangeFace(pub PosMode);

impl Request for ChangeFace {
    const RPC: u16 = rpc::AUT_CHANGE_FACE;
    const IDEMPOTENT: bool = false;
    type Output = ();
    fn params(&self) -> Vec<Value> {
        vec![self.0.wire(), Value::Long(0), Value::Long(0)]
    }
    fn parse(p: Params<'_>) -> Result<(), DecodeError> {
        unit(p)
    }
    fn timeout_class(&self) -> TimeoutClass {
        TimeoutClass::Motion
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geocom::frame::parse_reply;

    fn parse<R: Request>(line: &str) -> Result<R::Output, DecodeError> {
        let r = parse_reply(line).unwrap();
        R::parse(Params(&r.params))
    }

    #[test]
    fn get_angle1_parses_the_nine_values() {
        let a = parse::<GetAngle1>(
            "%R1P,0,13:0,3.91431231534105,1.56734254657823,0.0000048,95182,0.000012,-0.000003,0.000015,95180,1",
        )
        .unwrap();
        assert_eq!(a.face, Face::II);
        assert_eq!(a.angle_time_ms, 95182);
        assert_eq!(a.cross_incline, 0.000012);
        assert!(matches!(
            parse::<GetAngle1>("%R1P,0,13:0"),
            Err(DecodeError::Count {
                expected: 9,
                got: 0
            })
        ));
        assert!(matches!(
            parse::<GetAngle1>("%R1P,0,13:0,1.0,1.0,0.0,1,0.0,0.0,0.0,1,2"),
            Err(DecodeError::Type { index: 8, .. })
        ));
    }

    #[test]
    fn identity_replies() {
        assert_eq!(
            parse::<GetInstrumentName>("%R1P,0,14:0,\"TM30\"").unwrap(),
            "TM30"
        );
        let v = parse::<GetGeoComVersion>("%R1P,0,1:0,1,50,0").unwrap();
        assert_eq!(v.to_string(), "1.50.0");
        let d = parse::<GetDeviceConfig>("%R1P,0,1:0,300,0x104").unwrap();
        assert!(d.motorized() && d.autocollimation_lamp() && !d.atr());
    }

    #[test]
    fn positioning_request_layout() {
        let p = MakePositioning {
            hz: std::f64::consts::PI,
            v: std::f64::consts::FRAC_PI_2,
            mode: PosMode::Normal,
        };
        let frame = crate::geocom::frame::RequestFrame {
            rpc: MakePositioning::RPC,
            trid: Some(15),
            crc: false,
            params: p.params(),
        };
        assert_eq!(frame.encode(8), "%R1Q,9027,15:3.14159265,1.57079633,0,0,0");
        assert_eq!(p.timeout_class(), TimeoutClass::Motion);
        const { assert!(!ChangeFace::IDEMPOTENT) };
    }
}
