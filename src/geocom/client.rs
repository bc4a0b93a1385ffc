//! The GeoCOM client: one request at a time over any `AsyncRead + AsyncWrite` byte stream, with
//! per-RPC timeouts, bounded retries, transaction ids that catch late replies, and a record of
//! every exchange.

use std::collections::VecDeque;
use std::f64::consts::{PI, TAU};
use std::future::Future;
use std::time::Duration;

use futures::{SinkExt, StreamExt};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::time::Instant;
use tokio_util::codec::Framed;

use super::codec::{ClientCodec, DEFAULT_MAX_LINE, RequestLine};
use super::consts::grc;
use super::error::{Error, InstrumentError, LinkError, OperatorError};
use super::frame::{
    DEFAULT_DOUBLE_PRECISION, DecodeError, FrameError, MAX_TRANSACTION_ID, Params, RequestFrame,
    Value,
};
use super::port::Port;
use super::request::{
    AngleComplete, Angles, ChangeFace, DeviceConfig, Face, GetAngle1, GetAngle5, GetDeviceConfig,
    GetDoublePrecision, GetFace, GetFirmwareVersion, GetGeoComVersion, GetInstrumentName,
    GetInstrumentNo, InclineMode, MakePositioning, NullProc, PosMode, Request, SetDoublePrecision,
    TimeoutClass, Version,
};

/// Client settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientOptions {
    /// Timeout of one attempt of an ordinary RPC.
    pub timeout: Duration,
    /// Timeout of one attempt of a motorized RPC (the AUT timeout is 7…60 s, docs/protocols/geocom.md §3).
    pub motion_timeout: Duration,
    /// Extra attempts after a timeout or a corrupt reply (idempotent RPCs only).
    pub retries: u32,
    /// Send a CRC with every request and require one in every reply.
    pub crc: bool,
    /// Start every request with an LF that clears the instrument's receive buffer.
    pub leading_lf: bool,
    /// Bound on a received line, bytes.
    pub max_line: usize,
    /// How many exchange records to keep before the oldest are dropped.
    pub log_capacity: usize,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            timeout: Duration::from_secs(5),
            motion_timeout: Duration::from_secs(70),
            retries: 2,
            crc: false,
            leading_lf: true,
            max_line: DEFAULT_MAX_LINE,
            log_capacity: 4096,
        }
    }
}

/// How one attempt ended, as recorded.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AttemptOutcome {
    /// RC = 0.
    Ok,
    /// A warning with valid data.
    Warning {
        /// The return code.
        code: u16,
    },
    /// A hard error code from the instrument.
    InstrumentError {
        /// The return code.
        code: u16,
    },
    /// `RC_COM` ≠ 0.
    ComError {
        /// The communication return code.
        code: u16,
    },
    /// No matching reply in time.
    Timeout,
    /// A corrupt reply line.
    Framing {
        /// Description.
        error: String,
    },
    /// A reply whose parameters do not fit.
    Decode {
        /// Description.
        error: String,
    },
    /// A reply without the required CRC.
    MissingCrc,
    /// The stream closed.
    Closed,
    /// An I/O error.
    Io {
        /// Description.
        error: String,
    },
}

/// The record of one attempt: what was sent and received, and when.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Exchange {
    /// RPC number.
    pub rpc: u16,
    /// Transaction id sent.
    pub trid: u16,
    /// Attempt number, 1-based.
    pub attempt: u32,
    /// The request line (without leading LF and terminator).
    pub request: String,
    /// The reply line taken as the answer (or the corrupt line that ended the attempt).
    pub reply: Option<String>,
    /// Other lines received while waiting: late replies with other transaction ids, noise.
    pub discarded: Vec<String>,
    /// Send time, since the client was created (tokio time).
    pub sent_at: Duration,
    /// Receive time of `reply`, since the client was created.
    pub received_at: Option<Duration>,
    /// How the attempt ended.
    pub outcome: AttemptOutcome,
}

/// A warning that came with valid data (docs/protocols/geocom.md §5.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Warning {
    /// RPC number.
    pub rpc: u16,
    /// The return code.
    pub code: u16,
}

impl Warning {
    /// The code's name.
    pub fn name(&self) -> &'static str {
        grc::name(self.code).unwrap_or("unknown warning")
    }
}

/// A decoded reply and its warning, if any.
#[derive(Debug, Clone, PartialEq)]
pub struct Response<T> {
    /// The value.
    pub value: T,
    /// Set when the instrument returned a warning with valid data.
    pub warning: Option<Warning>,
}

/// What the connected instrument is, for the run record.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct InstrumentInfo {
    /// `CSV_GetInstrumentName`.
    pub name: String,
    /// `CSV_GetInstrumentNo`.
    pub serial: i64,
    /// `CSV_GetDeviceConfig`, if the instrument has it.
    pub device: Option<DeviceConfig>,
    /// Whether it is motorized (device-type bit 0x0004), if known.
    pub motorized: Option<bool>,
    /// `CSV_GetSWVersion` (system firmware), if available.
    pub firmware: Option<Version>,
    /// `COM_GetSWVersion` (GeoCOM server), if available.
    pub geocom: Option<Version>,
    /// The session's double precision.
    pub double_precision: u8,
}

/// Someone who can turn a non-motorized instrument to the other face (a prompt on the console,
/// or the simulated operator).
pub trait Operator {
    /// Turn the telescope to `face` and set it on the target again; resolve when done.
    fn turn_to_face(
        &mut self,
        face: Face,
    ) -> impl Future<Output = Result<(), OperatorError>> + Send;
}

/// No operator: face changes on non-motorized instruments fail with [`Error::Operator`].
#[derive(Debug, Clone, Copy, Default)]
pub struct NoOperator;

impl Operator for NoOperator {
    fn turn_to_face(
        &mut self,
        face: Face,
    ) -> impl Future<Output = Result<(), OperatorError>> + Send {
        std::future::ready(Err(OperatorError(format!(
            "the instrument is not motorized and no operator is available to turn it to face {face:?}"
        ))))
    }
}

fn wrap_pi(a: f64) -> f64 {
    let r = a.rem_euclid(TAU);
    if r > PI { r - TAU } else { r }
}

/// A face I / face II pair at one pointing, and its reduction (docs/method/bench-layout.md §2.1).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TwoFace {
    /// The face I reading.
    pub face_one: AngleComplete,
    /// The face II reading.
    pub face_two: AngleComplete,
    /// Warnings of the two readings.
    pub warnings: Vec<Warning>,
}

impl TwoFace {
    /// Mean Hz: `Hz_I + ½ wrap(Hz_II − Hz_I − 180°)`, in [0, 2π).
    pub fn hz(&self) -> f64 {
        let (h1, h2) = (self.face_one.hz, self.face_two.hz);
        (h1 + 0.5 * wrap_pi(h2 - h1 - PI)).rem_euclid(TAU)
    }

    /// Mean zenith angle: `½ (V_I − V_II + 360°)`.
    pub fn zenith(&self) -> f64 {
        0.5 * (self.face_one.v - self.face_two.v + TAU)
    }

    /// `½ wrap(Hz_I − Hz_II + 180°) = c / sin Z + a cot Z` (consistency check).
    pub fn collimation_term(&self) -> f64 {
        0.5 * wrap_pi(self.face_one.hz - self.face_two.hz + PI)
    }

    /// Vertical index `½ (V_I + V_II − 360°)` (consistency check).
    pub fn index(&self) -> f64 {
        0.5 * (self.face_one.v + self.face_two.v - TAU)
    }
}

enum Attempt<O> {
    Done(Result<Response<O>, Error>),
    Retry(LinkError),
    Fatal(LinkError),
}

/// A GeoCOM client over the byte stream `T`.
#[derive(Debug)]
pub struct Client<T> {
    framed: Framed<T, ClientCodec>,
    opts: ClientOptions,
    next_trid: u16,
    precision: u8,
    epoch: Instant,
    log: VecDeque<Exchange>,
    dropped: u64,
    motorized: Option<bool>,
}

impl Client<Port> {
    /// Open `port` and [`connect`](Client::connect): a `tcp://HOST:PORT` connects over TCP
    /// (`baud` ignored, the connect bounded by `opts.timeout`), anything else opens that serial
    /// port at `baud`, 8N1, no flow control ([`Port::open`]).
    pub async fn open(port: &str, baud: u32, opts: ClientOptions) -> Result<Self, Error> {
        let stream = Port::open(port, baud, opts.timeout).await?;
        Self::connect(stream, opts).await
    }
}

impl<T: AsyncRead + AsyncWrite + Unpin> Client<T> {
    /// A client on `io` that has not talked to the instrument yet.
    pub fn new(io: T, opts: ClientOptions) -> Self {
        let codec = ClientCodec::new(opts.max_line, opts.leading_lf);
        Self {
            framed: Framed::new(io, codec),
            opts,
            next_trid: 1,
            precision: DEFAULT_DOUBLE_PRECISION,
            epoch: Instant::now(),
            log: VecDeque::new(),
            dropped: 0,
            motorized: None,
        }
    }

    /// A client on `io`, after checking the link (`COM_NullProc`) and reading the session's
    /// double precision (raised to 15 if it is below the 9 digits that 0.1″ needs).
    pub async fn connect(io: T, opts: ClientOptions) -> Result<Self, Error> {
        let mut c = Self::new(io, opts);
        c.call(&NullProc).await?;
        let digits = c.call(&GetDoublePrecision).await?.value;
        if digits < 9 {
            c.call(&SetDoublePrecision(DEFAULT_DOUBLE_PRECISION))
                .await?;
            c.precision = DEFAULT_DOUBLE_PRECISION;
        } else {
            c.precision = digits;
        }
        Ok(c)
    }

    /// The settings.
    pub fn options(&self) -> &ClientOptions {
        &self.opts
    }

    /// The double precision used for outgoing values.
    pub fn precision(&self) -> u8 {
        self.precision
    }

    /// The exchange records kept so far (oldest first).
    pub fn exchanges(&self) -> impl Iterator<Item = &Exchange> {
        self.log.iter()
    }

    /// Take the exchange records, with the number dropped because the log was full.
    pub fn take_exchanges(&mut self) -> (Vec<Exchange>, u64) {
        let dropped = std::mem::take(&mut self.dropped);
        (self.log.drain(..).collect(), dropped)
    }

    /// The underlying stream.
    pub fn into_inner(self) -> T {
        self.framed.into_inner()
    }

    fn record(&mut self, ex: Exchange) {
        if self.opts.log_capacity == 0 {
            self.dropped += 1;
            return;
        }
        while self.log.len() >= self.opts.log_capacity {
            self.log.pop_front();
            self.dropped += 1;
        }
        self.log.push_back(ex);
    }

    fn take_trid(&mut self) -> u16 {
        let t = self.next_trid;
        self.next_trid = if t >= MAX_TRANSACTION_ID { 1 } else { t + 1 };
        t
    }

    /// Send a typed request and decode its reply.
    pub async fn call<R: Request>(&mut self, req: &R) -> Result<Response<R::Output>, Error> {
        let timeout = match req.timeout_class() {
            TimeoutClass::Normal => self.opts.timeout,
            TimeoutClass::Motion => self.opts.motion_timeout,
        };
        self.transact(R::RPC, req.params(), timeout, R::IDEMPOTENT, R::parse)
            .await
    }

    /// Send any RPC with raw parameters; the reply's parameters come back undecoded.
    pub async fn call_raw(
        &mut self,
        rpc: u16,
        params: Vec<Value>,
        timeout: Duration,
        idempotent: bool,
    ) -> Result<Response<Vec<Value>>, Error> {
        self.transact(rpc, params, timeout, idempotent, |p| Ok(p.0.to_vec()))
            .await
    }

    async fn transact<O>(
        &mut self,
        rpc: u16,
        params: Vec<Value>,
        timeout: Duration,
        idempotent: bool,
        parse: impl Fn(Params<'_>) -> Result<O, DecodeError>,
    ) -> Result<Response<O>, Error> {
        let attempts = 1 + self.opts.retries;
        let mut last = LinkError::Timeout {
            rpc,
            timeout,
            attempts: 0,
        };
        for attempt in 1..=attempts {
            let trid = self.take_trid();
            let line = RequestFrame {
                rpc,
                trid: Some(trid),
                crc: self.opts.crc,
                params: params.clone(),
            }
            .encode(self.precision);
            let sent = Instant::now();
            let mut ex = Exchange {
                rpc,
                trid,
                attempt,
                request: line.clone(),
                reply: None,
                discarded: Vec::new(),
                sent_at: sent - self.epoch,
                received_at: None,
                outcome: AttemptOutcome::Timeout,
            };
            let mut mismatch = None;
            let result = match self.framed.send(&RequestLine(line)).await {
                Err(e) => Attempt::Fatal(LinkError::Io(e)),
                Ok(()) => {
                    self.await_reply(rpc, trid, sent + timeout, &mut ex, &mut mismatch, &parse)
                        .await
                }
            };
            ex.outcome = outcome_of(&result);
            self.record(ex);
            match result {
                Attempt::Done(r) => return r,
                Attempt::Fatal(e) => return Err(e.into()),
                Attempt::Retry(e) => {
                    let e = match (e, mismatch) {
                        (LinkError::Timeout { .. }, Some(received)) => {
                            LinkError::TransactionMismatch {
                                rpc,
                                expected: trid,
                                received,
                            }
                        }
                        (LinkError::Timeout { .. }, None) => LinkError::Timeout {
                            rpc,
                            timeout,
                            attempts: attempt,
                        },
                        (e, _) => e,
                    };
                    let not_executed =
                        matches!(e, LinkError::Com { code, .. } if grc::com_not_executed(code));
                    if !(idempotent || not_executed) {
                        return Err(e.into());
                    }
                    tracing::debug!(rpc, trid, attempt, error = %e, "GeoCOM attempt failed");
                    last = e;
                }
            }
        }
        Err(last.into())
    }

    async fn await_reply<O>(
        &mut self,
        rpc: u16,
        trid: u16,
        deadline: Instant,
        ex: &mut Exchange,
        mismatch: &mut Option<i32>,
        parse: &impl Fn(Params<'_>) -> Result<O, DecodeError>,
    ) -> Attempt<O> {
        loop {
            let line = match tokio::time::timeout_at(deadline, self.framed.next()).await {
                Err(_) => {
                    return Attempt::Retry(LinkError::Timeout {
                        rpc,
                        timeout: Duration::ZERO,
                        attempts: 0,
                    });
                }
                Ok(None) => return Attempt::Fatal(LinkError::Closed),
                Ok(Some(Err(e))) => return Attempt::Fatal(LinkError::Io(e)),
                Ok(Some(Ok(line))) => line,
            };
            let reply = match line.frame {
                Ok(r) => r,
                Err(FrameError::NotAReply { .. } | FrameError::Oversize { .. }) => {
                    tracing::debug!(raw = %line.raw, "GeoCOM: discarded noise");
                    ex.discarded.push(line.raw);
                    continue;
                }
                Err(error) => {
                    ex.reply = Some(line.raw);
                    ex.received_at = Some(Instant::now() - self.epoch);
                    return Attempt::Retry(LinkError::Framing { rpc, error });
                }
            };
            // A communication error with TrId 0 answers a request whose header the instrument
            // could not read (docs/protocols/geocom.md §6): it is ours.
            let unreadable_request = reply.rc_com != grc::OK && reply.trid.unwrap_or(0) == 0;
            if reply.trid != Some(i32::from(trid)) && !unreadable_request {
                tracing::debug!(raw = %line.raw, expected = trid, "GeoCOM: discarded reply of another transaction");
                *mismatch = Some(reply.trid.unwrap_or(0));
                ex.discarded.push(line.raw);
                continue;
            }
            ex.reply = Some(line.raw);
            ex.received_at = Some(Instant::now() - self.epoch);
            if reply.rc_com != grc::OK {
                let e = LinkError::Com {
                    rpc,
                    code: reply.rc_com,
                };
                return if grc::com_not_executed(reply.rc_com) || reply.rc_com == grc::COM_TIMEDOUT {
                    Attempt::Retry(e)
                } else {
                    Attempt::Fatal(e)
                };
            }
            if self.opts.crc && reply.crc.is_none() {
                return Attempt::Retry(LinkError::MissingCrc { rpc });
            }
            let warning = if reply.rc == grc::OK {
                None
            } else if grc::is_warning_with_data(reply.rc) {
                Some(Warning {
                    rpc,
                    code: reply.rc,
                })
            } else {
                return Attempt::Done(Err(InstrumentError {
                    rpc,
                    code: reply.rc,
                }
                .into()));
            };
            return match parse(Params(&reply.params)) {
                Ok(value) => Attempt::Done(Ok(Response { value, warning })),
                Err(error) => Attempt::Retry(LinkError::Decode { rpc, error }),
            };
        }
    }

    /// Identify the instrument: name, serial number, device class and type, firmware and GeoCOM
    /// versions. RPCs the instrument does not have (`GRC_COM_PROC_UNAVAIL`) are left `None`.
    pub async fn identify(&mut self) -> Result<InstrumentInfo, Error> {
        let name = self.call(&GetInstrumentName).await?.value;
        let serial = self.call(&GetInstrumentNo).await?.value;
        let device = optional(self.call(&GetDeviceConfig).await)?;
        let firmware = optional(self.call(&GetFirmwareVersion).await)?;
        let geocom = optional(self.call(&GetGeoComVersion).await)?;
        self.motorized = device.map(|d| d.motorized());
        Ok(InstrumentInfo {
            name,
            serial,
            device,
            motorized: self.motorized,
            firmware,
            geocom,
            double_precision: self.precision,
        })
    }

    /// `TMC_GetAngle1`: angles, compensator readings and face.
    pub async fn angle_complete(
        &mut self,
        mode: InclineMode,
    ) -> Result<Response<AngleComplete>, Error> {
        self.call(&GetAngle1(mode)).await
    }

    /// `TMC_GetAngle5`: Hz and V.
    pub async fn angles(&mut self, mode: InclineMode) -> Result<Response<Angles>, Error> {
        self.call(&GetAngle5(mode)).await
    }

    /// `TMC_GetFace`.
    pub async fn face(&mut self) -> Result<Face, Error> {
        Ok(self.call(&GetFace).await?.value)
    }

    /// Treat the instrument as manual whatever its device type says: face changes are asked of
    /// the operator (a bench configured with a manual instrument).
    pub fn assume_manual(&mut self) {
        self.motorized = Some(false);
    }

    /// `AUT_MakePositioning` to (Hz, V), radians (motorized instruments).
    pub async fn position(&mut self, hz: f64, v: f64) -> Result<(), Error> {
        self.call(&MakePositioning {
            hz,
            v,
            mode: PosMode::Normal,
        })
        .await
        .map(|_| ())
    }

    /// Bring the instrument to `wanted` face: by `AUT_ChangeFace` when it is (or may be)
    /// motorized, otherwise by asking `operator`. The result is verified with `TMC_GetFace`.
    pub async fn set_face<O: Operator>(
        &mut self,
        wanted: Face,
        operator: &mut O,
    ) -> Result<(), Error> {
        if self.face().await? == wanted {
            return Ok(());
        }
        let mut uncertain = None;
        if self.motorized == Some(false) {
            operator.turn_to_face(wanted).await?;
        } else {
            match self.call(&ChangeFace(PosMode::Normal)).await {
                Ok(_) => {}
                Err(Error::Instrument(e))
                    if matches!(
                        e.code,
                        grc::AUT_MOTOR_ERROR | grc::NA | grc::COM_PROC_UNAVAIL | grc::NOT_IMPL
                    ) =>
                {
                    self.motorized = Some(false);
                    operator.turn_to_face(wanted).await?;
                }
                // The transit may or may not have happened; the face query decides.
                Err(Error::Link(
                    e @ (LinkError::Timeout { .. }
                    | LinkError::TransactionMismatch { .. }
                    | LinkError::Framing { .. }
                    | LinkError::Decode { .. }
                    | LinkError::MissingCrc { .. }),
                )) => uncertain = Some(e),
                Err(e) => return Err(e),
            }
        }
        let actual = self.face().await?;
        match (actual == wanted, uncertain) {
            (true, _) => Ok(()),
            (false, Some(e)) => Err(e.into()),
            (false, None) => Err(Error::FaceNotChanged { wanted, actual }),
        }
    }

    /// A two-face measurement at the current pointing: `TMC_GetAngle1` in the current face, a
    /// face change ([`Client::set_face`]), `TMC_GetAngle1` in the other face. The instrument is
    /// left in the second face, so consecutive pairs alternate I–II, II–I.
    pub async fn measure_two_face<O: Operator>(
        &mut self,
        mode: InclineMode,
        operator: &mut O,
    ) -> Result<TwoFace, Error> {
        let first = self.angle_complete(mode).await?;
        self.set_face(first.value.face.other(), operator).await?;
        let second = self.angle_complete(mode).await?;
        if second.value.face == first.value.face {
            return Err(Error::FaceNotChanged {
                wanted: first.value.face.other(),
                actual: second.value.face,
            });
        }
        let warnings = [first.warning, second.warning]
            .into_iter()
            .flatten()
            .collect();
        let (face_one, face_two) = match first.value.face {
            Face::I => (first.value, second.value),
            Face::II => (second.value, first.value),
        };
        Ok(TwoFace {
            face_one,
            face_two,
            warnings,
        })
    }
}

/// Open `port`, connect and identify the instrument: what `shaftcal probe` prints.
pub async fn probe(port: &str, baud: u32, opts: ClientOptions) -> Result<InstrumentInfo, Error> {
    Client::open(port, baud, opts).await?.identify().await
}

fn optional<T>(r: Result<Response<T>, Error>) -> Result<Option<T>, Error> {
    match r {
        Ok(r) => Ok(Some(r.value)),
        Err(Error::Instrument(e)) if matches!(e.code, grc::COM_PROC_UNAVAIL | grc::NOT_IMPL) => {
            Ok(None)
        }
        Err(e) => Err(e),
    }
}

fn outcome_of<O>(a: &Attempt<O>) -> AttemptOutcome {
    match a {
        Attempt::Done(Ok(Response {
            warning: Some(w), ..
        })) => AttemptOutcome::Warning { code: w.code },
        Attempt::Done(Ok(_)) => AttemptOutcome::Ok,
        Attempt::Done(Err(Error::Instrument(e))) => {
            AttemptOutcome::InstrumentError { code: e.code }
        }
        Attempt::Done(Err(e)) => AttemptOutcome::Framing {
            error: e.to_string(),
        },
        Attempt::Retry(e) | Attempt::Fatal(e) => match e {
            LinkError::Timeout { .. } | LinkError::TransactionMismatch { .. } => {
                AttemptOutcome::Timeout
            }
            LinkError::Framing { error, .. } => AttemptOutcome::Framing {
                error: error.to_string(),
            },
            LinkError::Decode { error, .. } => AttemptOutcome::Decode {
                error: error.to_string(),
            },
            LinkError::MissingCrc { .. } => AttemptOutcome::MissingCrc,
            LinkError::Com { code, .. } => AttemptOutcome::ComError { code: *code },
            LinkError::Closed => AttemptOutcome::Closed,
            LinkError::Io(e) => AttemptOutcome::Io {
                error: e.to_string(),
            },
            // Opening errors; no exchange ends in them.
            e @ (LinkError::Address(_)
            | LinkError::Resolve { .. }
            | LinkError::Refused { .. }
            | LinkError::Unreachable { .. }
            | LinkError::ConnectTimeout { .. }
            | LinkError::Connect { .. }) => AttemptOutcome::Io {
                error: e.to_string(),
            },
        },
    }
}
