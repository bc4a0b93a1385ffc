//! Errors of the GeoCOM driver: a failed link ([`LinkError`]) is kept apart from an instrument
//! that answered with an error code ([`InstrumentError`]).

use std::time::Duration;

use super::consts::{grc, rpc};
use super::frame::{DecodeError, FrameError};
use super::request::Face;
use crate::record::messages::StopKind;

fn rpc_name(r: u16) -> &'static str {
    rpc::name(r).unwrap_or("RPC")
}

fn grc_name(c: u16) -> &'static str {
    grc::name(c).unwrap_or("unknown code")
}

/// The exchange itself failed: nothing trustworthy came back.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LinkError {
    /// No matching reply within the timeout, after every attempt.
    #[error("{} ({rpc}): no reply within {timeout:?} ({attempts} attempts)", rpc_name(*rpc))]
    Timeout {
        /// RPC number.
        rpc: u16,
        /// Timeout per attempt.
        timeout: Duration,
        /// Attempts made.
        attempts: u32,
    },
    /// Only replies with other transaction ids arrived (late replies, or a desynchronised
    /// instrument), after every attempt.
    #[error("{} ({rpc}): reply for transaction {received} while waiting for {expected}", rpc_name(*rpc))]
    TransactionMismatch {
        /// RPC number.
        rpc: u16,
        /// The transaction id sent last.
        expected: u16,
        /// The last one received.
        received: i32,
    },
    /// The reply line was corrupt (bad CRC, bad syntax), after every attempt.
    #[error("{} ({rpc}): {error}", rpc_name(*rpc))]
    Framing {
        /// RPC number.
        rpc: u16,
        /// What was wrong.
        error: FrameError,
    },
    /// A CRC was requested but the reply had none.
    #[error("{} ({rpc}): reply without CRC", rpc_name(*rpc))]
    MissingCrc {
        /// RPC number.
        rpc: u16,
    },
    /// The reply's parameters do not fit the RPC (e.g. an incomplete reply), after every attempt.
    #[error("{} ({rpc}): cannot decode reply: {error}", rpc_name(*rpc))]
    Decode {
        /// RPC number.
        rpc: u16,
        /// What was wrong.
        error: DecodeError,
    },
    /// The instrument reported a communication error (`RC_COM` ≠ 0).
    #[error("{} ({rpc}): communication error {code} ({})", rpc_name(*rpc), grc_name(*code))]
    Com {
        /// RPC number.
        rpc: u16,
        /// The `RC_COM` code.
        code: u16,
    },
    /// The stream ended.
    #[error("connection closed by the instrument")]
    Closed,
    /// Reading or writing the port failed.
    #[error("I/O: {0}")]
    Io(#[from] std::io::Error),
    /// The configured port is not a usable address.
    #[error(transparent)]
    Address(#[from] AddressError),
    /// The host name of a `tcp://` address did not resolve.
    #[error(
        "{address}: cannot resolve `{host}`: {source} (check the host name, or give its IP address)"
    )]
    Resolve {
        /// The address as configured.
        address: String,
        /// The host name.
        host: String,
        /// Why.
        source: std::io::Error,
    },
    /// Nothing listens on the TCP port of a `tcp://` address.
    #[error(
        "{address}: connection refused (check that the serial-device server is on and serves the theodolite's serial port on TCP port {port})"
    )]
    Refused {
        /// The address as configured.
        address: String,
        /// The TCP port.
        port: u16,
    },
    /// The host of a `tcp://` address cannot be reached.
    #[error(
        "{address}: host unreachable: {source} (check the network cable, the host's IP address and the route to its network)"
    )]
    Unreachable {
        /// The address as configured.
        address: String,
        /// Why.
        source: std::io::Error,
    },
    /// A TCP connection was not established in time.
    #[error(
        "{address}: no answer to the connection within {timeout_ms} ms (check the host's address and that no firewall drops the connection)"
    )]
    ConnectTimeout {
        /// The address as configured.
        address: String,
        /// The connect timeout, ms.
        timeout_ms: u128,
    },
    /// Any other failure to connect over TCP.
    #[error("{address}: cannot connect: {source}")]
    Connect {
        /// The address as configured.
        address: String,
        /// Why.
        source: std::io::Error,
    },
}

/// A port string that is neither a serial device nor a valid `tcp://HOST:PORT`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum AddressError {
    /// `tcp://` without `:PORT`.
    #[error("`{address}` has no TCP port: write tcp://HOST:PORT (e.g. tcp://192.168.1.50:4001)")]
    MissingPort {
        /// The address as configured.
        address: String,
    },
    /// The port is not a number in 1 … 65535.
    #[error("`{address}`: `{port}` is not a TCP port number (1 … 65535): write tcp://HOST:PORT")]
    BadPort {
        /// The address as configured.
        address: String,
        /// The text after the last `:`.
        port: String,
    },
    /// The host is empty or malformed.
    #[error(
        "`{address}` has no valid host: write tcp://HOST:PORT (a name, an IPv4 address, or an IPv6 address in brackets)"
    )]
    BadHost {
        /// The address as configured.
        address: String,
    },
    /// An IPv6 host without brackets (its colons cannot be told from the port's).
    #[error("`{address}`: write an IPv6 host in brackets, e.g. tcp://[fe80::1]:4001")]
    UnbracketedIpv6 {
        /// The address as configured.
        address: String,
    },
    /// A `SCHEME://` other than `tcp://`.
    #[error(
        "`{address}`: `{scheme}://` is not supported: give a serial port (e.g. /dev/ttyUSB0) or tcp://HOST:PORT (a serial-device server in raw TCP mode)"
    )]
    UnsupportedScheme {
        /// The address as configured.
        address: String,
        /// The scheme given.
        scheme: String,
    },
}

/// The instrument executed (or refused) the RPC and answered with a hard error code.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{} ({rpc}) returned {code} ({})", rpc_name(*rpc), grc_name(*code))]
pub struct InstrumentError {
    /// RPC number.
    pub rpc: u16,
    /// The return code.
    pub code: u16,
}

/// Why the operator could not do what was asked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("operator: {0}")]
pub struct OperatorError(pub String);

/// Any driver error.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
    /// The instrument answered with an error code.
    #[error(transparent)]
    Instrument(#[from] InstrumentError),
    /// A face change needed the operator, who could not do it.
    #[error(transparent)]
    Operator(#[from] OperatorError),
    /// After a face change the instrument is still not in the requested face.
    #[error("face change failed: instrument is in face {actual:?}, wanted {wanted:?}")]
    FaceNotChanged {
        /// The face asked for.
        wanted: Face,
        /// The face reported.
        actual: Face,
    },
}

impl Error {
    /// The stable kind of a run stopped by this error.
    pub fn stop_kind(&self) -> StopKind {
        match self {
            Error::Link(LinkError::Timeout { .. } | LinkError::ConnectTimeout { .. }) => {
                StopKind::TheodoliteTimeout
            }
            Error::Link(
                LinkError::Address(_)
                | LinkError::Resolve { .. }
                | LinkError::Refused { .. }
                | LinkError::Unreachable { .. }
                | LinkError::Connect { .. },
            ) => StopKind::ConnectFailed,
            Error::Link(_) => StopKind::TheodoliteLink,
            Error::Instrument(_) | Error::Operator(_) | Error::FaceNotChanged { .. } => {
                StopKind::TheodoliteError
            }
        }
    }

    /// The instrument's return code, if this is an instrument error.
    pub fn instrument_code(&self) -> Option<u16> {
        match self {
            Error::Instrument(e) => Some(e.code),
            _ => None,
        }
    }
}
