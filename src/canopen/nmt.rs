//! NMT commands, NMT states and the heartbeat consumer (CiA 301, docs/protocols/canopen.md §1.2).
//!
//! NMT command frame: COB-ID 0x000, DLC 2, `[command, node]`, node 0 = all nodes.
//! Heartbeat frame: COB-ID 0x700 + node, DLC 1, `[state]`; boot-up is the same with `0x00`.

use std::time::Duration;

use super::{NodeId, cob};
use crate::can::Frame;

/// NMT command specifiers (CANopenNode `CO_NMT_command_t`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
pub enum NmtCommand {
    /// 0x01: start remote node → Operational.
    Start,
    /// 0x02: stop remote node → Stopped.
    Stop,
    /// 0x80: enter pre-operational.
    EnterPreOperational,
    /// 0x81: reset node (application).
    ResetNode,
    /// 0x82: reset communication.
    ResetCommunication,
}

impl NmtCommand {
    /// The command byte.
    pub fn code(self) -> u8 {
        match self {
            Self::Start => 0x01,
            Self::Stop => 0x02,
            Self::EnterPreOperational => 0x80,
            Self::ResetNode => 0x81,
            Self::ResetCommunication => 0x82,
        }
    }

    /// Decode a command byte.
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            0x01 => Self::Start,
            0x02 => Self::Stop,
            0x80 => Self::EnterPreOperational,
            0x81 => Self::ResetNode,
            0x82 => Self::ResetCommunication,
            _ => return None,
        })
    }

    /// The NMT frame addressed to `node` (`None` = all nodes).
    pub fn frame(self, node: Option<NodeId>) -> Frame {
        let target = node.map_or(0, NodeId::get);
        Frame::standard(cob::NMT, &[self.code(), target]).expect("NMT frame is valid")
    }

    /// Decode an NMT frame's payload into (command, target; `None` = all).
    pub fn decode(data: &[u8]) -> Option<(Self, Option<NodeId>)> {
        match data {
            [cmd, node] => Some((Self::from_code(*cmd)?, NodeId::new(*node))),
            _ => None,
        }
    }
}

/// NMT states as carried in heartbeats (CANopenNode `CO_NMT_internalState_t`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum NmtState {
    /// 0x00: boot-up / initialising.
    BootUp,
    /// 0x04: stopped.
    Stopped,
    /// 0x05: operational.
    Operational,
    /// 0x7F: pre-operational.
    PreOperational,
}

impl NmtState {
    /// The heartbeat byte.
    pub fn code(self) -> u8 {
        match self {
            Self::BootUp => 0x00,
            Self::Stopped => 0x04,
            Self::Operational => 0x05,
            Self::PreOperational => 0x7F,
        }
    }

    /// Decode a heartbeat byte (bit 7 is the node-guarding toggle and is ignored).
    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code & 0x7F {
            0x00 => Self::BootUp,
            0x04 => Self::Stopped,
            0x05 => Self::Operational,
            0x7F => Self::PreOperational,
            _ => return None,
        })
    }

    /// Decode a heartbeat payload.
    pub fn decode_heartbeat(data: &[u8]) -> Option<Self> {
        match data {
            [b] => Self::from_code(*b),
            _ => None,
        }
    }

    /// The heartbeat frame of `node` in this state.
    pub fn heartbeat(self, node: NodeId) -> Frame {
        Frame::standard(cob::of(cob::HEARTBEAT, node), &[self.code()]).expect("valid")
    }
}

/// What the heartbeat consumer saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeartbeatEvent {
    /// A boot-up message (the node reset).
    BootUp,
    /// The node changed NMT state.
    StateChanged(NmtState),
    /// No heartbeat within the timeout since the last one.
    Timeout,
    /// Heartbeats resumed after a timeout.
    Recovered(NmtState),
}

/// Heartbeat consumer for one node (0x1016 semantics): monitoring starts with the first
/// heartbeat (not the boot-up), as in CANopenNode `CO_HBconsumer.h`. Sans-IO: every call takes
/// `now` as a duration since an arbitrary epoch.
#[derive(Debug, Clone)]
pub struct HeartbeatConsumer {
    timeout: Duration,
    last: Option<Duration>,
    state: Option<NmtState>,
    timed_out: bool,
}

impl HeartbeatConsumer {
    /// A consumer that faults after `timeout` without a heartbeat.
    pub fn new(timeout: Duration) -> Self {
        Self {
            timeout,
            last: None,
            state: None,
            timed_out: false,
        }
    }

    /// The last reported state.
    pub fn state(&self) -> Option<NmtState> {
        self.state
    }

    /// True while the node is timed out.
    pub fn is_timed_out(&self) -> bool {
        self.timed_out
    }

    /// Feed a received heartbeat.
    pub fn on_heartbeat(&mut self, now: Duration, state: NmtState) -> Option<HeartbeatEvent> {
        if state == NmtState::BootUp {
            self.state = Some(state);
            self.last = None;
            self.timed_out = false;
            return Some(HeartbeatEvent::BootUp);
        }
        self.last = Some(now);
        let prev = self.state.replace(state);
        if std::mem::take(&mut self.timed_out) {
            return Some(HeartbeatEvent::Recovered(state));
        }
        (prev != Some(state)).then_some(HeartbeatEvent::StateChanged(state))
    }

    /// When [`poll`](Self::poll) should next be called.
    pub fn deadline(&self) -> Option<Duration> {
        match (self.last, self.timed_out) {
            (Some(last), false) => Some(last + self.timeout),
            _ => None,
        }
    }

    /// This host was not scheduled for `stall` (a host stall the caller detected): it could not
    /// observe the node meanwhile, so the time since the last heartbeat is counted without the
    /// stall. A node that really went silent is still found, `stall` later. A node already timed
    /// out stays so.
    pub fn excuse(&mut self, stall: Duration) {
        if let (Some(last), false) = (self.last, self.timed_out) {
            self.last = Some(last + stall);
        }
    }

    /// Check for a timeout.
    pub fn poll(&mut self, now: Duration) -> Option<HeartbeatEvent> {
        let deadline = self.deadline()?;
        if now >= deadline {
            self.timed_out = true;
            Some(HeartbeatEvent::Timeout)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const N5: NodeId = match NodeId::new(5) {
        Some(n) => n,
        None => unreachable!(),
    };

    #[test]
    fn a_host_stall_is_not_counted_against_the_node() {
        let ms = Duration::from_millis;
        let mut hb = HeartbeatConsumer::new(ms(300));
        hb.on_heartbeat(ms(0), NmtState::Operational);
        // The host stalled from 100 ms to 1.2 s and noticed it 1 s late.
        hb.excuse(ms(1000));
        assert_eq!(hb.poll(ms(1200)), None, "no verdict on the stalled time");
        assert_eq!(
            hb.poll(ms(1300)),
            Some(HeartbeatEvent::Timeout),
            "silent since"
        );
        hb.excuse(ms(1000));
        assert!(hb.is_timed_out(), "a timed-out node stays timed out");
        assert_eq!(hb.deadline(), None);
    }

    #[test]
    fn nmt_frames_byte_exact() {
        assert_eq!(
            format!("{:?}", NmtCommand::Start.frame(Some(N5))),
            "000#0105"
        );
        assert_eq!(format!("{:?}", NmtCommand::Stop.frame(None)), "000#0200");
        assert_eq!(
            format!("{:?}", NmtCommand::EnterPreOperational.frame(Some(N5))),
            "000#8005"
        );
        assert_eq!(
            format!("{:?}", NmtCommand::ResetNode.frame(Some(N5))),
            "000#8105"
        );
        assert_eq!(
            format!("{:?}", NmtCommand::ResetCommunication.frame(Some(N5))),
            "000#8205"
        );
        assert_eq!(
            NmtCommand::decode(&[0x81, 0]),
            Some((NmtCommand::ResetNode, None))
        );
        assert_eq!(NmtCommand::decode(&[0x03, 5]), None);
    }

    #[test]
    fn heartbeat_frames_byte_exact() {
        assert_eq!(
            format!("{:?}", NmtState::PreOperational.heartbeat(N5)),
            "705#7F"
        );
        assert_eq!(
            format!("{:?}", NmtState::Operational.heartbeat(N5)),
            "705#05"
        );
        assert_eq!(format!("{:?}", NmtState::BootUp.heartbeat(N5)), "705#00");
        assert_eq!(NmtState::decode_heartbeat(&[0x04]), Some(NmtState::Stopped));
        assert_eq!(
            NmtState::decode_heartbeat(&[0x85]),
            Some(NmtState::Operational)
        );
        assert_eq!(NmtState::decode_heartbeat(&[0x05, 0]), None);
    }

    #[test]
    fn consumer_times_out_and_recovers() {
        let ms = Duration::from_millis;
        let mut c = HeartbeatConsumer::new(ms(300));
        assert_eq!(
            c.poll(ms(10_000)),
            None,
            "not armed before the first heartbeat"
        );
        assert_eq!(
            c.on_heartbeat(ms(0), NmtState::BootUp),
            Some(HeartbeatEvent::BootUp)
        );
        assert_eq!(c.poll(ms(10_000)), None, "boot-up does not arm");
        assert_eq!(
            c.on_heartbeat(ms(100), NmtState::PreOperational),
            Some(HeartbeatEvent::StateChanged(NmtState::PreOperational))
        );
        assert_eq!(c.on_heartbeat(ms(200), NmtState::PreOperational), None);
        assert_eq!(c.deadline(), Some(ms(500)));
        assert_eq!(c.poll(ms(499)), None);
        assert_eq!(c.poll(ms(500)), Some(HeartbeatEvent::Timeout));
        assert!(c.is_timed_out());
        assert_eq!(c.poll(ms(900)), None, "reported once");
        assert_eq!(
            c.on_heartbeat(ms(1000), NmtState::Operational),
            Some(HeartbeatEvent::Recovered(NmtState::Operational))
        );
        assert!(!c.is_timed_out());
    }

    proptest! {
        #[test]
        fn decoders_never_panic(data in proptest::collection::vec(any::<u8>(), 0..=8)) {
            let _ = NmtCommand::decode(&data);
            let _ = NmtState::decode_heartbeat(&data);
        }

        #[test]
        fn state_round_trip(s in prop_oneof![
            Just(NmtState::BootUp), Just(NmtState::Stopped),
            Just(NmtState::Operational), Just(NmtState::PreOperational)]) {
            prop_assert_eq!(NmtState::from_code(s.code()), Some(s));
        }
    }
}
