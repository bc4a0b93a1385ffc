//! Errors of the GeoCOM driver: a failed link ([`LinkError`]) is kept apart from an instrument
//! that answered with an error code ([`InstrumentError`]).

use std::time::Duration;

use super::consts::{grc, rpc};
use super::frame::{DecodeError, FrameError};
use super::request::Face;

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
    /// The instrument's return code, if this is an instrument error.
    pub fn instrument_code(&self) -> Option<u16> {
        match self {
            Error::Instrument(e) => Some(e.code),
            _ => None,
        }
    }
}
