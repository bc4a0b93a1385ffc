//! Fault injection for the simulated GeoCOM instrument (docs/protocols/geocom.md §7, §11): what the field has
//! seen go wrong on a serial link, scheduled per scenario.

use std::time::Duration;

/// One injected misbehaviour, applied to the reply of one request.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Fault {
    /// The request is executed but no reply is sent.
    NoReply,
    /// `len` bytes of seeded line noise (no LF) are sent right before the reply; with
    /// `terminated` they end with CR LF and form a line of their own.
    Garbage {
        /// Number of noise bytes.
        len: usize,
        /// Whether the noise is its own line.
        #[serde(default)]
        terminated: bool,
    },
    /// The reply is written in two pieces, split after `at` bytes, `gap` apart.
    Split {
        /// Split position in bytes.
        at: usize,
        /// Delay between the pieces.
        #[serde(with = "secs")]
        gap: Duration,
    },
    /// The reply is held back and sent in the same write as the next one.
    Concatenate,
    /// The reply is sent `delay` late.
    Late {
        /// Extra delay.
        #[serde(with = "secs")]
        delay: Duration,
    },
    /// The reply echoes a wrong transaction id (the request's plus one).
    WrongTrId,
    /// The reply carries a CRC field that does not match its content.
    CorruptCrc,
    /// The reply is `RC` = `code` with no parameters (the RPC is not executed).
    ReturnCode {
        /// The GeoCOM return code.
        code: u16,
    },
    /// The reply is `RC_COM` = `code` (a communication error at the instrument).
    ComCode {
        /// The communication return code.
        code: u16,
    },
    /// The reply is `%R1P,0,<trid>:0` with its parameters missing (Ulyxes issue #18).
    Incomplete,
    /// The link drops instead of replying.
    Disconnect,
}

/// When a fault fires.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "on", rename_all = "snake_case")]
pub enum Trigger {
    /// On the n-th request line received (1-based, counting every non-empty line).
    Request {
        /// Line number.
        n: u64,
    },
    /// On the n-th request (1-based) for one RPC.
    Rpc {
        /// RPC number.
        rpc: u16,
        /// Occurrence.
        n: u64,
    },
    /// On every request for one RPC.
    EveryRpc {
        /// RPC number.
        rpc: u16,
    },
    /// On every request line from the n-th on (1-based): an instrument that stays silent,
    /// slow or noisy until the fault is cleared.
    From {
        /// First line number.
        n: u64,
    },
}

/// A fault and when it fires. One-shot triggers fire once.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScheduledFault {
    /// When.
    #[serde(flatten)]
    pub trigger: Trigger,
    /// What.
    pub fault: Fault,
}

impl ScheduledFault {
    /// A fault on the n-th line (1-based).
    pub fn on_request(n: u64, fault: Fault) -> Self {
        Self {
            trigger: Trigger::Request { n },
            fault,
        }
    }

    /// A fault on the n-th request (1-based) for `rpc`.
    pub fn on_rpc(rpc: u16, n: u64, fault: Fault) -> Self {
        Self {
            trigger: Trigger::Rpc { rpc, n },
            fault,
        }
    }

    /// Whether this fault fires for line number `line_no` carrying the `rpc_no`-th request of
    /// `rpc` (`None` when the line is not a valid request).
    pub fn fires(&self, line_no: u64, rpc: Option<(u16, u64)>) -> bool {
        match self.trigger {
            Trigger::Request { n } => n == line_no,
            Trigger::Rpc { rpc: r, n } => rpc == Some((r, n)),
            Trigger::EveryRpc { rpc: r } => rpc.is_some_and(|(x, _)| x == r),
            Trigger::From { n } => line_no >= n,
        }
    }

    /// Whether the fault stays scheduled after it fired.
    pub fn recurring(&self) -> bool {
        matches!(
            self.trigger,
            Trigger::EveryRpc { .. } | Trigger::From { .. }
        )
    }
}

/// A fault that fired: on which request line, for which RPC, at what simulated time.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct FiredFault {
    /// The request line it fired on (1-based).
    pub line: u64,
    /// The RPC of that request, if the line was a valid request.
    pub rpc: Option<u16>,
    /// Simulated time, seconds since the instrument started.
    pub at_s: f64,
    /// What it did.
    pub fault: Fault,
}

mod secs {
    use std::time::Duration;

    pub fn serialize<S: serde::Serializer>(d: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_f64(d.as_secs_f64())
    }

    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        let x = <f64 as serde::Deserialize>::deserialize(d)?;
        Duration::try_from_secs_f64(x).map_err(serde::de::Error::custom)
    }
}
