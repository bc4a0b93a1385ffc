//! The simulated instrument as a sans-IO state machine: one request line and the current
//! simulated time in, the bytes to write (and when) out. It never reads a clock or sleeps; the
//! server loop in [`super::serve`] does the I/O and the waiting.

use std::collections::HashMap;
use std::f64::consts::{PI, TAU};
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::config::TheodoliteConfig;
use super::fault::Fault;
use super::wire::{self, Line, Out, ReplyHeader, RequestError, code};
use crate::bench::ShaftState;
use crate::theodolite::{Face, Sighting, compensator_reading, observe};

/// RPC numbers the simulated instrument implements (docs/protocols/geocom.md §3).
pub mod rpc {
    /// `COM_NullProc`.
    pub const COM_NULL_PROC: u16 = 0;
    /// `COM_SetDoublePrecision`.
    pub const COM_SET_DOUBLE_PRECISION: u16 = 107;
    /// `COM_GetDoublePrecision`.
    pub const COM_GET_DOUBLE_PRECISION: u16 = 108;
    /// `COM_GetSWVersion` (GeoCOM server version).
    pub const COM_GET_SW_VERSION: u16 = 110;
    /// `TMC_GetAngle1` (complete angle measurement).
    pub const TMC_GET_ANGLE1: u16 = 2003;
    /// `TMC_SetInclineSwitch`.
    pub const TMC_SET_INCLINE_SWITCH: u16 = 2006;
    /// `TMC_GetInclineSwitch`.
    pub const TMC_GET_INCLINE_SWITCH: u16 = 2007;
    /// `TMC_DoMeasure`.
    pub const TMC_DO_MEASURE: u16 = 2008;
    /// `TMC_GetAngSwitch`.
    pub const TMC_GET_ANG_SWITCH: u16 = 2014;
    /// `TMC_SetAngSwitch`.
    pub const TMC_SET_ANG_SWITCH: u16 = 2016;
    /// `TMC_GetFace`.
    pub const TMC_GET_FACE: u16 = 2026;
    /// `TMC_GetAngle5` (Hz, V only).
    pub const TMC_GET_ANGLE5: u16 = 2107;
    /// `TMC_IfDataIncCorrError`.
    pub const TMC_IF_DATA_INC_CORR_ERROR: u16 = 2115;
    /// `CSV_GetInstrumentNo`.
    pub const CSV_GET_INSTRUMENT_NO: u16 = 5003;
    /// `CSV_GetInstrumentName`.
    pub const CSV_GET_INSTRUMENT_NAME: u16 = 5004;
    /// `CSV_GetSWVersion` (system firmware).
    pub const CSV_GET_SW_VERSION: u16 = 5034;
    /// `CSV_GetDeviceConfig`.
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
}

/// RPC return codes the instrument produces (docs/protocols/geocom.md §5).
pub mod rc {
    /// `GRC_NA`: licence not available.
    pub const NA: u16 = 27;
    /// `GRC_TMC_NO_FULL_CORRECTION`: warning, measurement without full correction (the
    /// simulator answers it while the compensator is off, with data; **[inference]**).
    pub const TMC_NO_FULL_CORRECTION: u16 = 1283;
    /// `AUT_TIMEOUT`: position not reached within the AUT timeout.
    pub const AUT_TIMEOUT: u16 = 8704;
    /// `AUT_MOTOR_ERROR`: the instrument has no motorization.
    pub const AUT_MOTOR_ERROR: u16 = 8707;
}

/// A write (or link drop) the server loop must perform.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Emit {
    /// Write `bytes` at simulated time `at` (the instrument has finished by then).
    Write {
        /// Simulated time since the server started.
        at: Duration,
        /// The bytes, terminators included.
        bytes: Vec<u8>,
    },
    /// Drop the link at `at`.
    Disconnect {
        /// Simulated time since the server started.
        at: Duration,
    },
}

/// One angle reading as the instrument would report it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Horizontal circle reading, rad in [0, 2π).
    pub hz: f64,
    /// Zenith angle, rad in [0, 2π).
    pub v: f64,
    /// Compensator cross inclination, rad.
    pub cross: f64,
    /// Compensator length inclination, rad.
    pub length: f64,
    /// Face of the telescope.
    pub face: Face,
}

/// The simulated instrument's state.
#[derive(Debug)]
pub struct Device {
    cfg: TheodoliteConfig,
    shafts: ShaftState,
    target: Option<Sighting>,
    /// The other targets in view from where the instrument stands: positioning the telescope
    /// onto one of them (within the capture radius) sets it on that target.
    scene: Vec<Sighting>,
    rng: ChaCha8Rng,
    pointing: (f64, f64),
    precision: u8,
    incline_on: bool,
    ang_switch: [bool; 4],
    tolerance: (f64, f64),
    aut_timeout: (f64, f64),
    last_incline_corrected: bool,
    lines: u64,
    rpc_counts: HashMap<u16, u64>,
    held: Vec<u8>,
    busy_until: Duration,
    fired: Vec<super::fault::FiredFault>,
}

fn param_f64(p: &[String], i: usize) -> Option<f64> {
    p.get(i)?
        .trim()
        .parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
}

fn param_i64(p: &[String], i: usize) -> Option<i64> {
    let s = p.get(i)?.trim();
    match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(hex) => i64::from_str_radix(hex, 16).ok(),
        None => s.parse().ok(),
    }
}

fn param_bool(p: &[String], i: usize) -> Option<bool> {
    match param_i64(p, i)? {
        0 => Some(false),
        1 => Some(true),
        _ => None,
    }
}

fn secs(x: f64) -> Duration {
    Duration::try_from_secs_f64(x.max(0.0)).unwrap_or(Duration::MAX)
}

/// The outcome of executing one RPC: return code, reply parameters, completion time.
type Executed = (u16, Vec<Out>, Duration);

impl Device {
    /// A device in face I, pointing at Hz = 0, V = 90°, with no target in view.
    pub fn new(cfg: TheodoliteConfig, shafts: ShaftState) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let target = cfg.sighting.as_ref().map(|s| s.build(&cfg.truth));
        let mut dev = Self {
            cfg,
            shafts,
            target: None,
            scene: Vec::new(),
            rng,
            pointing: (0.0, PI / 2.0),
            precision: 15,
            incline_on: true,
            ang_switch: [true; 4],
            tolerance: (1.57e-5, 1.57e-5),
            aut_timeout: (7.0, 7.0),
            last_incline_corrected: true,
            lines: 0,
            rpc_counts: HashMap::new(),
            held: Vec::new(),
            busy_until: Duration::ZERO,
            fired: Vec::new(),
        };
        dev.set_target(target);
        dev
    }

    /// The configuration.
    pub fn config(&self) -> &TheodoliteConfig {
        &self.cfg
    }

    /// Request lines received so far (the count [`super::Trigger::Request`] and
    /// [`super::Trigger::From`] refer to).
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// The faults that fired since the last call, oldest first.
    pub fn take_fired(&mut self) -> Vec<super::fault::FiredFault> {
        std::mem::take(&mut self.fired)
    }

    /// Mutable configuration (errors, faults, identity…); takes effect with the next request.
    pub fn config_mut(&mut self) -> &mut TheodoliteConfig {
        &mut self.cfg
    }

    /// Put a new target in view and set the telescope on it in the current face, as the operator
    /// does at set-up (`None`: nothing in view).
    pub fn set_target(&mut self, target: Option<Sighting>) {
        self.target = target;
        let face = self.face();
        if let Some((hz, v)) = self.ideal(face) {
            self.pointing = (hz, v);
        }
    }

    /// The other targets in view from the instrument's station (all but the one it is set on),
    /// as the operator's set-up leaves it: the run can turn the telescope from one to another.
    pub fn set_scene(&mut self, scene: Vec<Sighting>) {
        self.scene = scene;
    }

    /// Everything in view changes while the telescope stays where it points (the bench truth
    /// changed under it); the telescope is then on whichever target is nearest its pointing.
    pub fn set_view_keep_pointing(&mut self, view: Vec<Sighting>) {
        let mut view = view.into_iter();
        self.target = view.next();
        self.scene = view.collect();
        self.lock_on_nearest(f64::INFINITY);
    }

    /// Take as the target the one in view whose image (in the current face) is nearest the
    /// pointing, if it lies within `radius`; the others stay in the scene.
    fn lock_on_nearest(&mut self, radius: f64) {
        let face = self.face();
        let q = self.shafts.snapshot();
        let off = |s: &Sighting| {
            s.direction(&q)
                .and_then(|d| observe(&d, face, &self.cfg.errors, self.w()))
                .map_or(f64::INFINITY, |on| separation(on, self.pointing))
        };
        let here = self.target.as_ref().map_or(f64::INFINITY, off);
        let best = self
            .scene
            .iter()
            .enumerate()
            .map(|(k, s)| (k, off(s)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((k, d)) = best
            && d < here
            && d <= radius
        {
            let next = self.scene.swap_remove(k);
            if let Some(old) = self.target.replace(next) {
                self.scene.push(old);
            }
        }
    }

    /// The target in view changes while the telescope stays where it points (the bench truth
    /// changed under it: a mirror tilted); a reading takes the new target if it is within the
    /// capture radius.
    pub fn set_target_keep_pointing(&mut self, target: Option<Sighting>) {
        self.target = target;
    }

    /// The operator turns the telescope to the other face (non-motorized instruments) and sets it
    /// on the target again.
    pub fn operator_change_face(&mut self) {
        let face = self.face().other();
        self.pointing = self.ideal(face).unwrap_or_else(|| transit(self.pointing));
    }

    /// The current telescope face.
    pub fn face(&self) -> Face {
        Face::of_zenith(self.pointing.1)
    }

    /// Where the telescope points (circle readings Hz, V), rad.
    pub fn pointing(&self) -> (f64, f64) {
        self.pointing
    }

    fn w(&self) -> [f64; 2] {
        if self.incline_on {
            self.cfg.errors.residual_tilt
        } else {
            self.cfg.errors.setup_tilt
        }
    }

    /// The noise-free reading of the current target in `face`, if one is in view.
    fn ideal(&self, face: Face) -> Option<(f64, f64)> {
        let q = self.shafts.snapshot();
        let d = self.target.as_ref()?.direction(&q)?;
        observe(&d, face, &self.cfg.errors, self.w())
    }

    /// Take one reading at simulated time `t`: the target's angles if it is within the capture
    /// radius of the pointing (the cross is set on the autocollimation image), otherwise the
    /// circle readings of the pointing itself; plus drift and seeded Gaussian noise.
    pub fn measure(&mut self, t: Duration) -> Reading {
        let face = self.face();
        let (mut hz, mut v) = match self.ideal(face) {
            Some(on) if separation(on, self.pointing) <= self.cfg.capture_radius => {
                self.pointing = on;
                on
            }
            _ => self.pointing,
        };
        let e = &self.cfg.errors;
        let ts = t.as_secs_f64();
        hz += e.drift_hz * ts;
        v += e.drift_v * ts;
        let sigma_hz = e.sigma / v.sin().abs().max(1e-3);
        hz += gauss(&mut self.rng, sigma_hz);
        v += gauss(&mut self.rng, e.sigma);
        let (cross, length) = compensator_reading(e.setup_tilt, e.circle_zero, hz);
        let sigma_inc = e.sigma_incline;
        let cross = cross + gauss(&mut self.rng, sigma_inc);
        let length = length + gauss(&mut self.rng, sigma_inc);
        self.last_incline_corrected = self.incline_on;
        Reading {
            hz: hz.rem_euclid(TAU),
            v: v.rem_euclid(TAU),
            cross,
            length,
            face,
        }
    }

    /// Handle one received line at simulated time `now`.
    pub fn handle_line(&mut self, line: &Line, now: Duration) -> Vec<Emit> {
        self.lines += 1;
        let start = now.max(self.busy_until);
        let text = match line {
            Line::Overrun => return self.emit_plain(code::COM_OVERRUN, 0, start),
            Line::Text(t) => t,
        };
        if text.as_slice() == b"c" {
            // Abort (docs/protocols/geocom.md §2.8): nothing runs between requests in this synchronous model.
            return self.emit_bytes(b"?\r\n".to_vec(), start);
        }
        let req = match wire::parse_request(text) {
            Ok(r) => r,
            Err(RequestError::NotARequest) => {
                return self.emit_plain(code::COM_CANT_DECODE_REQ, 0, start);
            }
            Err(RequestError::Checksum { trid }) => {
                let trid = wire::wrap_trid(trid.unwrap_or(0));
                return self.emit_plain(code::COM_SRVR_RX_CHECKSUM_ERROR, trid, start);
            }
        };
        let trid = req.trid.unwrap_or(0);
        if trid < 0 {
            // Negative transaction ids get no reply at all (GeoComPy issue #55).
            return Vec::new();
        }
        let trid = wire::wrap_trid(trid);
        let count = self.rpc_counts.entry(req.rpc).or_insert(0);
        *count += 1;
        let rpc_no = (req.rpc, *count);
        let line_no = self.lines;
        let fault = self
            .cfg
            .faults
            .iter()
            .position(|f| f.fires(line_no, Some(rpc_no)))
            .map(|i| {
                let f = &self.cfg.faults[i];
                let fault = f.fault.clone();
                if !f.recurring() {
                    self.cfg.faults.remove(i);
                }
                self.fired.push(super::fault::FiredFault {
                    line: line_no,
                    rpc: Some(req.rpc),
                    at_s: start.as_secs_f64(),
                    fault: fault.clone(),
                });
                fault
            });
        let mut header = ReplyHeader {
            rc_com: code::OK,
            trid,
            crc: req.crc,
            crc_xor: 0,
        };
        if req.crc && !self.cfg.crc_supported {
            header.crc = false;
            header.rc_com = code::COM_NO_CHECKSUM;
            return self.finish(header, 0, &[], start, None);
        }
        match fault {
            Some(Fault::ReturnCode { code }) => self.finish(header, code, &[], start, None),
            Some(Fault::ComCode { code }) => {
                header.rc_com = code;
                self.finish(header, 0, &[], start, None)
            }
            Some(Fault::Disconnect) => vec![Emit::Disconnect { at: start }],
            other => {
                let (rc, params, done) = self.execute(req.rpc, &req.params, start);
                self.busy_until = done;
                match other {
                    Some(Fault::WrongTrId) => header.trid = wire::wrap_trid(trid + 1),
                    Some(Fault::CorruptCrc) => {
                        header.crc = true;
                        header.crc_xor = 0x5A5A;
                    }
                    _ => {}
                }
                let params = if other == Some(Fault::Incomplete) {
                    &[][..]
                } else {
                    &params[..]
                };
                self.finish(header, rc, params, done, other)
            }
        }
    }

    fn emit_plain(&mut self, rc_com: u16, trid: i64, at: Duration) -> Vec<Emit> {
        let header = ReplyHeader {
            rc_com,
            trid,
            crc: false,
            crc_xor: 0,
        };
        self.finish(header, 0, &[], at, None)
    }

    fn emit_bytes(&mut self, bytes: Vec<u8>, at: Duration) -> Vec<Emit> {
        let mut out = std::mem::take(&mut self.held);
        out.extend_from_slice(&bytes);
        vec![Emit::Write { at, bytes: out }]
    }

    fn finish(
        &mut self,
        header: ReplyHeader,
        rc: u16,
        params: &[Out],
        at: Duration,
        fault: Option<Fault>,
    ) -> Vec<Emit> {
        let line = wire::format_reply(header, rc, params, self.precision);
        match fault {
            Some(Fault::NoReply) => Vec::new(),
            Some(Fault::Concatenate) => {
                self.held.extend_from_slice(&line);
                Vec::new()
            }
            Some(Fault::Late { delay }) => self.emit_bytes(line, at + delay),
            Some(Fault::Garbage { len, terminated }) => {
                let mut bytes: Vec<u8> = (0..len)
                    .map(|_| {
                        loop {
                            let b: u8 = self.rng.random();
                            if b != b'\n' && b != b'%' {
                                break b;
                            }
                        }
                    })
                    .collect();
                if terminated {
                    bytes.extend_from_slice(b"\r\n");
                }
                bytes.extend_from_slice(&line);
                self.emit_bytes(bytes, at)
            }
            Some(Fault::Split { at: cut, gap }) => {
                let mut first = std::mem::take(&mut self.held);
                let cut = cut.min(line.len());
                first.extend_from_slice(&line[..cut]);
                vec![
                    Emit::Write { at, bytes: first },
                    Emit::Write {
                        at: at + gap,
                        bytes: line[cut..].to_vec(),
                    },
                ]
            }
            _ => self.emit_bytes(line, at),
        }
    }

    fn aut_check(&self) -> Option<u16> {
        if !self.cfg.motorized {
            Some(rc::AUT_MOTOR_ERROR)
        } else if !self.cfg.aut_licence {
            Some(rc::NA)
        } else {
            None
        }
    }

    /// Move the telescope towards (hz, v); returns the return code and the completion time.
    fn position(&mut self, hz: f64, v: f64, start: Duration) -> (u16, Duration) {
        let (h0, v0) = self.pointing;
        let dh = wrap(hz - h0);
        let dv = wrap(v - v0);
        let slew = self.cfg.slew_rate.max(1e-6);
        let travel = dh.abs().max(dv.abs()) / slew;
        let limit = self.aut_timeout.0.max(self.aut_timeout.1);
        if travel > limit {
            let f = limit / travel;
            self.pointing = ((h0 + f * dh).rem_euclid(TAU), (v0 + f * dv).rem_euclid(TAU));
            return (rc::AUT_TIMEOUT, start + secs(limit));
        }
        self.pointing = (hz.rem_euclid(TAU), v.rem_euclid(TAU));
        self.lock_on_nearest(self.cfg.capture_radius);
        (0, start + secs(travel + self.cfg.settle_time))
    }

    fn execute(&mut self, rpc: u16, p: &[String], start: Duration) -> Executed {
        use rpc::*;
        let ok = |params: Vec<Out>| (0u16, params, start);
        let err = |rc: u16| (rc, Vec::new(), start);
        let ivparam = err(code::IVPARAM);
        let measure_done = start + secs(self.cfg.measure_time);
        match rpc {
            COM_NULL_PROC => ok(vec![]),
            COM_SET_DOUBLE_PRECISION => match param_i64(p, 0) {
                Some(n @ 0..=15) if p.len() == 1 => {
                    self.precision = n as u8;
                    ok(vec![])
                }
                _ => ivparam,
            },
            COM_GET_DOUBLE_PRECISION => ok(vec![Out::I(i64::from(self.precision))]),
            COM_GET_SW_VERSION => ok(self.cfg.identity.geocom.map(|x| Out::I(x.into())).into()),
            CSV_GET_SW_VERSION => ok(self.cfg.identity.firmware.map(|x| Out::I(x.into())).into()),
            CSV_GET_INSTRUMENT_NO => ok(vec![Out::I(self.cfg.identity.serial.into())]),
            CSV_GET_INSTRUMENT_NAME => ok(vec![Out::S(self.cfg.identity.name.clone())]),
            CSV_GET_DEVICE_CONFIG => ok(vec![
                Out::I(self.cfg.identity.device_class.into()),
                Out::I(self.device_type().into()),
            ]),
            TMC_GET_ANGLE1 | TMC_GET_ANGLE5 => match param_i64(p, 0) {
                Some(0..=2) if p.len() == 1 => {
                    let r = self.measure(measure_done);
                    let rc = if self.incline_on {
                        0
                    } else {
                        rc::TMC_NO_FULL_CORRECTION
                    };
                    let params = if rpc == TMC_GET_ANGLE5 {
                        vec![Out::F(r.hz), Out::F(r.v)]
                    } else {
                        let ms = i64::try_from(measure_done.as_millis()).unwrap_or(i64::MAX);
                        vec![
                            Out::F(r.hz),
                            Out::F(r.v),
                            Out::F(self.cfg.errors.sigma),
                            Out::I(ms),
                            Out::F(r.cross),
                            Out::F(r.length),
                            Out::F(self.cfg.errors.sigma_incline),
                            Out::I(ms),
                            Out::I(i64::from(r.face == Face::II)),
                        ]
                    };
                    (rc, params, measure_done)
                }
                _ => ivparam,
            },
            TMC_GET_FACE => ok(vec![Out::I(i64::from(self.face() == Face::II))]),
            TMC_SET_INCLINE_SWITCH => match param_bool(p, 0) {
                Some(on) if p.len() == 1 => {
                    self.incline_on = on;
                    ok(vec![])
                }
                _ => ivparam,
            },
            TMC_GET_INCLINE_SWITCH => ok(vec![Out::I(i64::from(self.incline_on))]),
            TMC_GET_ANG_SWITCH => ok(self.ang_switch.map(|b| Out::I(i64::from(b))).into()),
            TMC_SET_ANG_SWITCH => {
                let v: Option<Vec<bool>> = (0..4).map(|i| param_bool(p, i)).collect();
                match v {
                    Some(v) if p.len() == 4 => {
                        self.ang_switch.copy_from_slice(&v);
                        ok(vec![])
                    }
                    _ => ivparam,
                }
            }
            TMC_IF_DATA_INC_CORR_ERROR => ok(vec![Out::I(i64::from(!self.last_incline_corrected))]),
            TMC_DO_MEASURE => match (param_i64(p, 0), param_i64(p, 1)) {
                (Some(0..=11), Some(0..=2)) if p.len() == 2 => ok(vec![]),
                _ => ivparam,
            },
            AUT_MAKE_POSITIONING | AUT_CHANGE_FACE | AUT_SET_TOL | AUT_READ_TOL
            | AUT_SET_TIMEOUT | AUT_READ_TIMEOUT => {
                if let Some(rc) = self.aut_check() {
                    return err(rc);
                }
                self.execute_aut(rpc, p, start)
            }
            _ => err(code::COM_PROC_UNAVAIL),
        }
    }

    fn execute_aut(&mut self, rpc: u16, p: &[String], start: Duration) -> Executed {
        use rpc::*;
        let ivparam = (code::IVPARAM, Vec::new(), start);
        match rpc {
            AUT_MAKE_POSITIONING => match (param_f64(p, 0), param_f64(p, 1)) {
                (Some(hz), Some(v)) if (4..=5).contains(&p.len()) => {
                    let (rc, done) = self.position(hz, v, start);
                    (rc, Vec::new(), done)
                }
                _ => ivparam,
            },
            AUT_CHANGE_FACE if (2..=3).contains(&p.len()) => {
                let face = self.face().other();
                let (hz, v) = self.ideal(face).unwrap_or_else(|| transit(self.pointing));
                let (rc, done) = self.position(hz, v, start);
                (rc, Vec::new(), done)
            }
            AUT_SET_TOL => match (param_f64(p, 0), param_f64(p, 1)) {
                (Some(h), Some(v)) if p.len() == 2 && h > 0.0 && v > 0.0 => {
                    self.tolerance = (h, v);
                    (0, Vec::new(), start)
                }
                _ => ivparam,
            },
            AUT_READ_TOL => (
                0,
                vec![Out::F(self.tolerance.0), Out::F(self.tolerance.1)],
                start,
            ),
            AUT_SET_TIMEOUT => match (param_f64(p, 0), param_f64(p, 1)) {
                (Some(h), Some(v))
                    if p.len() == 2 && (7.0..=60.0).contains(&h) && (7.0..=60.0).contains(&v) =>
                {
                    self.aut_timeout = (h, v);
                    (0, Vec::new(), start)
                }
                _ => ivparam,
            },
            AUT_READ_TIMEOUT => (
                0,
                vec![Out::F(self.aut_timeout.0), Out::F(self.aut_timeout.1)],
                start,
            ),
            _ => ivparam,
        }
    }

    /// The device-type bitmask reported by `CSV_GetDeviceConfig` (0x0004 = motorized).
    pub fn device_type(&self) -> u32 {
        let motor = if self.cfg.motorized { 0x0004 } else { 0 };
        (self.cfg.identity.device_type & !0x0004) | motor
    }
}

/// The nominal pointing after a transit: Hz + 180°, V → 360° − V.
fn transit((hz, v): (f64, f64)) -> (f64, f64) {
    ((hz + PI).rem_euclid(TAU), (TAU - v).rem_euclid(TAU))
}

fn wrap(a: f64) -> f64 {
    let r = a.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// Angular separation of two pointings, rad (small-angle form, good enough for a capture test).
fn separation(a: (f64, f64), b: (f64, f64)) -> f64 {
    (wrap(a.0 - b.0) * a.1.sin())
        .abs()
        .max(wrap(a.1 - b.1).abs())
}

fn gauss(rng: &mut ChaCha8Rng, sigma: f64) -> f64 {
    if sigma > 0.0 && sigma.is_finite() {
        Normal::new(0.0, sigma).map_or(0.0, |n| n.sample(rng))
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geocom::fault::{ScheduledFault, Trigger};
    use crate::theodolite::InstrumentErrors;
    use nalgebra::Vector3;

    fn device(cfg: TheodoliteConfig) -> Device {
        let mut d = Device::new(cfg, ShaftState::default());
        d.set_target(Some(Sighting::fixed(Vector3::new(1.0, 0.0, 0.0))));
        d
    }

    fn quiet() -> TheodoliteConfig {
        TheodoliteConfig {
            errors: InstrumentErrors {
                sigma: 0.0,
                sigma_incline: 0.0,
                ..InstrumentErrors::default()
            },
            ..TheodoliteConfig::default()
        }
    }

    fn ask(d: &mut Device, line: &str, now: Duration) -> Vec<Emit> {
        d.handle_line(&Line::Text(line.as_bytes().to_vec()), now)
    }

    fn text(emits: &[Emit]) -> Vec<(Duration, String)> {
        emits
            .iter()
            .filter_map(|e| match e {
                Emit::Write { at, bytes } => Some((*at, String::from_utf8_lossy(bytes).into())),
                Emit::Disconnect { .. } => None,
            })
            .collect()
    }

    #[test]
    fn answers_the_manual_examples() {
        let mut d = device(quiet());
        let t = Duration::ZERO;
        assert_eq!(
            text(&ask(&mut d, "%R1Q,0:", t)),
            [(t, "%R1P,0,0:0\r\n".into())]
        );
        assert_eq!(
            text(&ask(&mut d, "%R1Q,0,11,28925:", t)),
            [(t, "%R1P,0,11,22896:0\r\n".into())]
        );
        assert_eq!(
            text(&ask(&mut d, "%R1Q,5004,14:", t)),
            [(t, "%R1P,0,14:0,\"TM30\"\r\n".into())]
        );
        assert_eq!(
            text(&ask(&mut d, "%R1Q,2107,12:1", t)),
            [(t, "%R1P,0,12:0,0.0,1.570796326794897\r\n".into())]
        );
    }

    #[test]
    fn malformed_lines_get_the_documented_codes() {
        let mut d = device(quiet());
        let t = Duration::ZERO;
        let one = |d: &mut Device, l: &str| text(&ask(d, l, t)).pop().map(|x| x.1);
        assert_eq!(one(&mut d, "hello").as_deref(), Some("%R1P,3080,0:0\r\n"));
        assert_eq!(
            one(&mut d, "%R1Q,0,11,1:").as_deref(),
            Some("%R1P,3101,11:0\r\n")
        );
        assert_eq!(
            one(&mut d, "%R1Q,2019,3:").as_deref(),
            Some("%R1P,0,3:3081\r\n")
        );
        assert_eq!(
            one(&mut d, "%R1Q,2003,4:7").as_deref(),
            Some("%R1P,0,4:2\r\n")
        );
        assert_eq!(one(&mut d, "%R1Q,0,-1:"), None);
        assert_eq!(
            one(&mut d, "%R1Q,0,32768:").as_deref(),
            Some("%R1P,0,-32768:0\r\n")
        );
        assert_eq!(one(&mut d, "c").as_deref(), Some("?\r\n"));
        assert_eq!(
            text(&d.handle_line(&Line::Overrun, t)).pop().unwrap().1,
            "%R1P,3100,0:0\r\n"
        );
    }

    #[test]
    fn positioning_and_face_change_take_motor_time() {
        let mut d = device(TheodoliteConfig {
            slew_rate: 30f64.to_radians(),
            settle_time: 0.5,
            ..quiet()
        });
        let e = ask(&mut d, "%R1Q,9028,1:0,0,0", Duration::ZERO);
        let (at, reply) = text(&e).pop().unwrap();
        assert_eq!(reply, "%R1P,0,1:0\r\n");
        assert!((at.as_secs_f64() - 6.5).abs() < 1e-6, "{at:?}");
        assert_eq!(d.face(), Face::II);
        // The next request waits for the transit to finish (the instrument is synchronous).
        let (at2, _) = text(&ask(&mut d, "%R1Q,2026,2:", Duration::from_secs(1)))
            .pop()
            .unwrap();
        assert_eq!(at2, at);
        // Beyond the 7 s AUT timeout the instrument gives up: AUT_TIMEOUT at 7 s.
        d.config_mut().slew_rate = 10f64.to_radians();
        let e = ask(&mut d, "%R1Q,9027,3:3.0,1.5,0,0,0", at);
        let (at3, reply) = text(&e).pop().unwrap();
        assert_eq!(reply, "%R1P,0,3:8704\r\n");
        assert_eq!(at3, at + Duration::from_secs(7));
    }

    #[test]
    fn non_motorized_and_unlicensed_refuse_aut() {
        let mut d = device(TheodoliteConfig {
            motorized: false,
            ..quiet()
        });
        let r = text(&ask(&mut d, "%R1Q,9027,1:0.1,1.5,0,0,0", Duration::ZERO));
        assert_eq!(r[0].1, "%R1P,0,1:8707\r\n");
        assert_eq!(d.device_type() & 0x0004, 0);
        let mut d = device(TheodoliteConfig {
            aut_licence: false,
            ..quiet()
        });
        let r = text(&ask(&mut d, "%R1Q,9027,1:0.1,1.5,0,0,0", Duration::ZERO));
        assert_eq!(r[0].1, "%R1P,0,1:27\r\n");
    }

    #[test]
    fn faults_shape_the_reply() {
        let t = Duration::ZERO;
        let mut d = device(quiet());
        d.config_mut().faults = vec![
            ScheduledFault::on_request(1, Fault::WrongTrId),
            ScheduledFault::on_request(2, Fault::CorruptCrc),
            ScheduledFault::on_request(3, Fault::Concatenate),
            ScheduledFault::on_request(5, Fault::Incomplete),
            ScheduledFault::on_request(
                6,
                Fault::Split {
                    at: 4,
                    gap: Duration::from_millis(10),
                },
            ),
            ScheduledFault::on_request(
                7,
                Fault::Late {
                    delay: Duration::from_secs(9),
                },
            ),
            ScheduledFault::on_request(8, Fault::Disconnect),
        ];
        assert_eq!(text(&ask(&mut d, "%R1Q,0,5:", t))[0].1, "%R1P,0,6:0\r\n");
        let bad = text(&ask(&mut d, "%R1Q,0,6:", t))[0].1.clone();
        assert!(bad.starts_with("%R1P,0,6,") && bad != "%R1P,0,6,34666:0\r\n");
        assert!(ask(&mut d, "%R1Q,0,7:", t).is_empty());
        assert_eq!(
            text(&ask(&mut d, "%R1Q,0,8:", t))[0].1,
            "%R1P,0,7:0\r\n%R1P,0,8:0\r\n"
        );
        assert_eq!(
            text(&ask(&mut d, "%R1Q,2107,9:0", t))[0].1,
            "%R1P,0,9:0\r\n"
        );
        let split = text(&ask(&mut d, "%R1Q,0,10:", t));
        assert_eq!(split[0], (t, "%R1P".into()));
        assert_eq!(split[1], (Duration::from_millis(10), ",0,10:0\r\n".into()));
        assert_eq!(
            text(&ask(&mut d, "%R1Q,0,11:", t))[0].0,
            Duration::from_secs(9)
        );
        assert_eq!(
            ask(&mut d, "%R1Q,0,12:", t),
            vec![Emit::Disconnect { at: t }]
        );
        // One-shot faults are spent; recurring ones stay.
        assert!(d.config().faults.is_empty());
        d.config_mut().faults.push(ScheduledFault {
            trigger: Trigger::EveryRpc { rpc: 0 },
            fault: Fault::NoReply,
        });
        assert!(ask(&mut d, "%R1Q,0,13:", t).is_empty());
        assert!(ask(&mut d, "%R1Q,0,14:", t).is_empty());
    }

    #[test]
    fn noise_is_seeded_and_within_sigma() {
        let read = |seed| {
            let mut d = device(TheodoliteConfig {
                seed,
                ..TheodoliteConfig::default()
            });
            (0..200)
                .map(|_| d.measure(Duration::ZERO).v - PI / 2.0)
                .collect::<Vec<_>>()
        };
        let a = read(7);
        assert_eq!(a, read(7));
        assert_ne!(a, read(8));
        let sigma = InstrumentErrors::default().sigma;
        let rms = (a.iter().map(|x| x * x).sum::<f64>() / a.len() as f64).sqrt();
        assert!((rms / sigma - 1.0).abs() < 0.2, "{}", rms / sigma);
    }

    #[test]
    fn target_outside_the_field_reads_the_pointing() {
        let mut d = device(quiet());
        d.set_target(Some(Sighting::fixed(Vector3::new(0.0, 1.0, 0.0))));
        let r = d.measure(Duration::ZERO);
        assert!((r.hz - PI / 2.0).abs() < 1e-12);
        // The target jumps far away (the shaft turned): the circles read where the telescope is.
        let far = Sighting::fixed(Vector3::new(1.0, 0.0, 0.0));
        d.target = Some(far);
        let r = d.measure(Duration::ZERO);
        assert!((r.hz - PI / 2.0).abs() < 1e-12);
    }

    #[test]
    fn positioning_onto_another_target_in_view_reads_that_target() {
        let mut d = device(quiet());
        let a = Vector3::new(0.0, 1.0, 0.0);
        let b = Vector3::new(1.0, 0.0, 0.01);
        d.set_target(Some(Sighting::fixed(a)));
        d.set_scene(vec![Sighting::fixed(b)]);
        let on_a = d.measure(Duration::ZERO);
        // Turned near B (0.1° off, inside the capture radius): the cross is set on B.
        let mut alone = device(quiet());
        alone.set_target(Some(Sighting::fixed(b)));
        let Reading {
            hz: hz_b, v: v_b, ..
        } = alone.measure(Duration::ZERO);
        d.position(hz_b + 0.1f64.to_radians(), v_b, Duration::ZERO);
        let on_b = d.measure(Duration::ZERO);
        assert!(
            separation((on_b.hz, on_b.v), (hz_b, v_b)) < 1e-9,
            "{on_b:?}"
        );
        // A face change now goes to B's face-II image, and back onto A reads A again.
        let (_, _, done) = d.execute_aut(
            rpc::AUT_CHANGE_FACE,
            &["1".into(), "0".into()],
            Duration::ZERO,
        );
        assert!(done > Duration::ZERO);
        assert_eq!(d.face(), Face::II);
        let (_, _, done) = d.execute_aut(
            rpc::AUT_CHANGE_FACE,
            &["1".into(), "0".into()],
            Duration::ZERO,
        );
        assert!(done > Duration::ZERO);
        d.position(on_a.hz, on_a.v, Duration::ZERO);
        let again = d.measure(Duration::ZERO);
        assert!(
            separation((again.hz, again.v), (on_a.hz, on_a.v)) < 1e-9,
            "{again:?}"
        );
        // Turned where nothing is in view, the circles read the pointing.
        d.position(on_a.hz + 0.3, on_a.v, Duration::ZERO);
        let none = d.measure(Duration::ZERO);
        assert!((none.hz - (on_a.hz + 0.3)).abs() < 1e-9, "{none:?}");
    }
}
