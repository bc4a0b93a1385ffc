//! Leica GeoCOM over RS-232, or over TCP to a serial-device server: the driver for the bench
//! theodolites (`docs/protocols/geocom.md`).
//!
//! Layers, from the wire up:
//! * [`frame`]: pure request encoding, reply parsing, typed values, CRC-16/ARC;
//! * [`codec`]: the bounded, resynchronising line codec (`tokio_util::codec`);
//! * [`request`]: one type per RPC, with its reply parser and timeout class;
//! * [`client`]: the async client over any `AsyncRead + AsyncWrite` stream, with per-RPC
//!   timeouts, retries, transaction-id checks and the per-exchange record;
//! * [`port`]: the stream to the instrument, a serial port or `tcp://HOST:PORT`;
//! * [`consts`]: named RPC numbers and return codes; [`error`]: the error types.
//!
//! ```no_run
//! # async fn demo() -> Result<(), shaftcal::geocom::Error> {
//! use shaftcal::geocom::{Client, ClientOptions, InclineMode, NoOperator};
//!
//! let mut theo = Client::open("/dev/ttyUSB0", 19200, ClientOptions::default()).await?;
//! let info = theo.identify().await?;
//! println!("{} #{}", info.name, info.serial);
//! let pair = theo.measure_two_face(InclineMode::Measure, &mut NoOperator).await?;
//! println!("Hz {} Z {}", pair.hz(), pair.zenith());
//! # Ok(()) }
//! ```

pub mod client;
pub mod codec;
pub mod consts;
pub mod error;
pub mod frame;
pub mod port;
pub mod request;

pub use client::{
    AttemptOutcome, Client, ClientOptions, Exchange, InstrumentInfo, NoOperator, Operator,
    Response, TwoFace, Warning, probe,
};
pub use consts::{grc, rpc};
pub use error::{AddressError, Error, InstrumentError, LinkError, OperatorError};
pub use frame::{DecodeError, FrameError, Reply, Value};
pub use port::{Address, Port};
pub use request::{
    AngleComplete, AngleCorrections, Angles, DeviceConfig, Face, InclineMode, PosMode, Request,
    TimeoutClass, Version,
};
