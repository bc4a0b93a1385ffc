//! Configuration of one simulated GeoCOM theodolite.

use crate::theodolite::{BenchTruth, InstrumentErrors, SightingSpec};

use super::fault::ScheduledFault;

/// What the instrument says it is (CSV_GetInstrumentName/No, CSV_GetDeviceConfig,
/// CSV_GetSWVersion, COM_GetSWVersion).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct Identity {
    /// Instrument name, e.g. "TM30".
    pub name: String,
    /// Serial number (CSV_GetInstrumentNo).
    pub serial: u32,
    /// TPS_DEVICE_CLASS (300 = TS30/TM30 0.5″).
    pub device_class: u16,
    /// TPS_DEVICE_TYPE bitmask; the motorized bit 0x0004 follows `motorized`.
    pub device_type: u32,
    /// System firmware (release, version, subversion).
    pub firmware: [u16; 3],
    /// GeoCOM server version (release, version, subversion).
    pub geocom: [u16; 3],
}

impl Default for Identity {
    fn default() -> Self {
        Self {
            name: "TM30".into(),
            serial: 362_514,
            device_class: 300,
            // Autocollimation lamp (0x0100) + simulator (0x4000).
            device_type: 0x0100 | 0x4000,
            firmware: [4, 2, 0],
            geocom: [1, 50, 0],
        }
    }
}

/// Configuration of one simulated theodolite. Angles in radians, times in seconds.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TheodoliteConfig {
    /// Identity strings and numbers.
    pub identity: Identity,
    /// Whether the instrument has motors (AUT_* work; otherwise they answer AUT_MOTOR_ERROR).
    pub motorized: bool,
    /// Whether the robotic GeoCOM licence is present (otherwise AUT_* answer GRC_NA).
    pub aut_licence: bool,
    /// Whether requests with a CRC are accepted (otherwise RC_COM = GRC_COM_NO_CHECKSUM).
    pub crc_supported: bool,
    /// The instrument's own errors and noise.
    pub errors: InstrumentErrors,
    /// Seed of the noise generator.
    pub seed: u64,
    /// Motor slew rate, rad/s.
    pub slew_rate: f64,
    /// Settling time after a positioning, s.
    pub settle_time: f64,
    /// Time of one angle measurement, s (0: instantaneous).
    pub measure_time: f64,
    /// The autocollimation image is seen (and set on) within this radius of the pointing, rad.
    pub capture_radius: f64,
    /// Emulate the wire time of this baud rate (8N1: 10 bits per byte); `None`: no emulation.
    pub wire_baud: Option<u32>,
    /// Longest accepted request line, bytes.
    pub max_line: usize,
    /// The target in view at start, on `truth` (the bench may replace it at run time).
    pub sighting: Option<SightingSpec>,
    /// The bench truth `sighting` is built on.
    pub truth: BenchTruth,
    /// Injected faults.
    pub faults: Vec<ScheduledFault>,
}

impl Default for TheodoliteConfig {
    fn default() -> Self {
        Self {
            identity: Identity::default(),
            motorized: true,
            aut_licence: true,
            crc_supported: true,
            errors: InstrumentErrors::default(),
            seed: 1,
            slew_rate: 45f64.to_radians(),
            settle_time: 0.5,
            measure_time: 0.0,
            capture_radius: 0.5f64.to_radians(),
            wire_baud: None,
            max_line: 1024,
            sighting: None,
            truth: BenchTruth::default(),
            faults: Vec::new(),
        }
    }
}
