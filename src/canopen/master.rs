//! The async CANopen master: a thin driver around the sans-IO cores.
//!
//! [`Master::start`] splits a transport and spawns two tasks: a writer that owns the
//! [`CanTx`] half, and one dispatcher that owns the [`CanRx`] half and routes frames by
//! COB-ID (SDO responses to the node's pending transfer, heartbeats to the consumer, EMCY to
//! the event stream, TPDOs to per-node watch channels), plus a heartbeat watchdog. Every wait
//! is bounded by a tokio timer, so tests run on virtual time.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, PoisonError, RwLock};
use std::time::Duration;

use tokio::sync::{broadcast, mpsc, oneshot, watch};
use tokio::time::Instant;

use super::emcy::Emcy;
use super::nmt::{HeartbeatConsumer, HeartbeatEvent, NmtCommand, NmtState};
use super::sdo::{AbortCode, Address, Direction, Progress, Transfer};
use super::{Message, NodeId, cob};
use crate::record::messages::StopKind;
use futures::FutureExt as _;

use crate::can::{BusError, CanBus, CanRx, CanTx, Frame};

/// Master settings.
#[derive(Debug, Clone)]
pub struct MasterConfig {
    /// Wait for each SDO response (CANopenNode: "500 typically").
    pub sdo_timeout: Duration,
    /// Whole-transfer retries after a timeout (the transfer restarts from its initiate).
    pub sdo_retries: u32,
    /// Heartbeat consumer timeout; a node silent this long is reported lost.
    pub heartbeat_timeout: Duration,
    /// Capacity of the frame-record and event broadcast channels.
    pub record_capacity: usize,
}

impl Default for MasterConfig {
    fn default() -> Self {
        Self {
            sdo_timeout: Duration::from_millis(500),
            sdo_retries: 1,
            heartbeat_timeout: Duration::from_millis(350),
            record_capacity: 4096,
        }
    }
}

/// Direction of a recorded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameDirection {
    /// Received from the bus.
    Rx,
    /// Sent by the master.
    Tx,
}

/// One frame as the recorder logs it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FrameRecord {
    /// Received or sent.
    pub direction: FrameDirection,
    /// Raw identifier.
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Remote frame.
    pub remote: bool,
    /// Payload.
    pub data: Vec<u8>,
    /// Time since the master started.
    pub time: Duration,
}

impl FrameRecord {
    fn new(direction: FrameDirection, f: &Frame, time: Duration) -> Self {
        Self {
            direction,
            id: f.id().raw(),
            extended: f.id().is_extended(),
            remote: f.is_remote(),
            data: f.data().to_vec(),
            time,
        }
    }
}

/// Something the master noticed on the bus.
#[derive(Debug, Clone, serde::Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum MasterEvent {
    /// An emergency message.
    Emcy {
        /// From.
        node: NodeId,
        /// Decoded EMCY.
        emcy: Emcy,
        /// Time since start.
        time: Duration,
    },
    /// A boot-up message.
    BootUp {
        /// From.
        node: NodeId,
    },
    /// A node's NMT state changed.
    NmtState {
        /// Node.
        node: NodeId,
        /// New state.
        state: NmtState,
    },
    /// A node's heartbeat timed out.
    HeartbeatLost {
        /// Node.
        node: NodeId,
    },
    /// A node's heartbeat came back.
    HeartbeatRecovered {
        /// Node.
        node: NodeId,
    },
    /// A non-fatal transport error.
    Bus {
        /// Description.
        error: String,
    },
    /// The transport closed; no more frames will arrive.
    LinkClosed,
    /// This process was not scheduled for `late` (a stalled host: load, swapping, a debugger):
    /// the watchdog woke that much after its deadline. Frames received meanwhile were processed
    /// before any heartbeat was judged, so a stall alone never loses a drive.
    HostStall {
        /// Time since start when the stall was noticed.
        time: Duration,
        /// How late the watchdog woke.
        late: Duration,
    },
}

/// The watchdog wakes at least this often, to notice host stalls.
const STALL_TICK: Duration = Duration::from_millis(100);
/// A wake-up this late is reported as a host stall.
pub const HOST_STALL: Duration = Duration::from_millis(200);

/// The master's view of one node's link.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NodeHealth {
    /// Last NMT state seen in a heartbeat.
    pub nmt: Option<NmtState>,
    /// The heartbeat consumer timed out and no heartbeat came since.
    pub heartbeat_lost: bool,
    /// The last EMCY (cleared by an EMCY with code 0).
    pub emcy: Option<Emcy>,
    /// Count of EMCYs received.
    pub emcy_count: u64,
    /// Boot-ups seen.
    pub boot_ups: u64,
    /// The transport closed.
    pub link_closed: bool,
}

/// A received PDO payload and when it came.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoSample {
    /// The frame.
    pub frame: Frame,
    /// Time since the master started.
    pub time: Duration,
}

/// SDO failures. "The server answered with an abort" is kept apart from "the link failed".
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SdoError {
    /// The server aborted the transfer.
    #[error("node {node}: SDO {direction:?} of {addr} aborted by the server: {code}")]
    Abort {
        /// Node.
        node: NodeId,
        /// Object.
        addr: Address,
        /// Upload or download.
        direction: Direction,
        /// Abort code.
        code: AbortCode,
    },
    /// The server broke the protocol and we aborted.
    #[error("node {node}: SDO {addr} aborted by the client: {code}")]
    Protocol {
        /// Node.
        node: NodeId,
        /// Object.
        addr: Address,
        /// Our abort code.
        code: AbortCode,
    },
    /// No response within the timeout, after all retries.
    #[error("node {node}: SDO {addr} timed out after {attempts} attempts")]
    Timeout {
        /// Node.
        node: NodeId,
        /// Object.
        addr: Address,
        /// Attempts made.
        attempts: u32,
    },
    /// The value had the wrong size for the requested type.
    #[error("node {node}: {addr} has {got} bytes, expected {expected}")]
    Size {
        /// Node.
        node: NodeId,
        /// Object.
        addr: Address,
        /// Expected bytes.
        expected: usize,
        /// Received bytes.
        got: usize,
    },
    /// The transport failed.
    #[error(transparent)]
    Bus(#[from] BusError),
    /// The master's tasks are gone.
    #[error("CANopen master stopped")]
    Stopped,
}

impl SdoError {
    /// The stable kind of a run stopped by this error.
    pub fn stop_kind(&self) -> StopKind {
        match self {
            Self::Abort { .. } | Self::Protocol { .. } | Self::Size { .. } => StopKind::SdoAbort,
            Self::Timeout { .. } => StopKind::SdoTimeout,
            Self::Bus(_) | Self::Stopped => StopKind::CanLinkClosed,
        }
    }

    /// The abort code, if the server aborted.
    pub fn abort_code(&self) -> Option<AbortCode> {
        match self {
            Self::Abort { code, .. } => Some(*code),
            _ => None,
        }
    }
}

struct NodeSlot {
    sdo_tx: mpsc::Sender<[u8; 8]>,
    sdo_rx: tokio::sync::Mutex<mpsc::Receiver<[u8; 8]>>,
    heartbeat: Mutex<HeartbeatConsumer>,
    health: watch::Sender<NodeHealth>,
    tpdo: [watch::Sender<Option<PdoSample>>; 4],
}

impl NodeSlot {
    fn new(hb_timeout: Duration) -> Self {
        let (sdo_tx, sdo_rx) = mpsc::channel(16);
        Self {
            sdo_tx,
            sdo_rx: tokio::sync::Mutex::new(sdo_rx),
            heartbeat: Mutex::new(HeartbeatConsumer::new(hb_timeout)),
            health: watch::Sender::new(NodeHealth::default()),
            tpdo: std::array::from_fn(|_| watch::Sender::new(None)),
        }
    }
}

type TxRequest = (Frame, Option<oneshot::Sender<Result<(), BusError>>>);

struct Inner {
    config: MasterConfig,
    start: Instant,
    tx: mpsc::Sender<TxRequest>,
    nodes: RwLock<HashMap<NodeId, Arc<NodeSlot>>>,
    records: broadcast::Sender<FrameRecord>,
    events: broadcast::Sender<MasterEvent>,
}

impl Inner {
    fn now(&self) -> Duration {
        self.start.elapsed()
    }

    fn slot(&self, node: NodeId) -> Arc<NodeSlot> {
        if let Some(s) = self
            .nodes
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&node)
        {
            return s.clone();
        }
        self.nodes
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .entry(node)
            .or_insert_with(|| Arc::new(NodeSlot::new(self.config.heartbeat_timeout)))
            .clone()
    }

    fn existing(&self, node: NodeId) -> Option<Arc<NodeSlot>> {
        self.nodes
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .get(&node)
            .cloned()
    }

    fn event(&self, e: MasterEvent) {
        tracing::debug!(?e, "canopen event");
        let _ = self.events.send(e);
    }

    fn dispatch(&self, frame: &Frame) {
        let now = self.now();
        let _ = self
            .records
            .send(FrameRecord::new(FrameDirection::Rx, frame, now));
        match Message::classify(frame) {
            Message::SdoResponse(node, data) => {
                if let (Some(slot), Ok(b)) = (self.existing(node), <[u8; 8]>::try_from(data)) {
                    // Full means nobody is waiting for this many responses: drop (stale).
                    let _ = slot.sdo_tx.try_send(b);
                }
            }
            Message::Heartbeat(node, data) => {
                let Some(state) = NmtState::decode_heartbeat(data) else {
                    return;
                };
                let slot = self.slot(node);
                let ev = slot
                    .heartbeat
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .on_heartbeat(now, state);
                slot.health.send_modify(|h| {
                    h.nmt = Some(state);
                    match ev {
                        Some(HeartbeatEvent::BootUp) => h.boot_ups += 1,
                        Some(HeartbeatEvent::Recovered(_)) => h.heartbeat_lost = false,
                        _ => {}
                    }
                });
                match ev {
                    Some(HeartbeatEvent::BootUp) => self.event(MasterEvent::BootUp { node }),
                    Some(HeartbeatEvent::StateChanged(state)) => {
                        self.event(MasterEvent::NmtState { node, state })
                    }
                    Some(HeartbeatEvent::Recovered(state)) => {
                        self.event(MasterEvent::HeartbeatRecovered { node });
                        self.event(MasterEvent::NmtState { node, state });
                    }
                    _ => {}
                }
            }
            Message::Emcy(node, data) => match Emcy::decode(data) {
                Ok(emcy) => {
                    tracing::warn!(%node, %emcy, "EMCY");
                    self.slot(node).health.send_modify(|h| {
                        h.emcy_count += 1;
                        h.emcy = (!emcy.is_reset()).then_some(emcy);
                    });
                    self.event(MasterEvent::Emcy {
                        node,
                        emcy,
                        time: now,
                    });
                }
                Err(e) => self.event(MasterEvent::Bus {
                    error: format!("node {node}: {e}"),
                }),
            },
            Message::Tpdo(n, node, _) => {
                if let Some(slot) = self.existing(node) {
                    slot.tpdo[usize::from(n - 1)].send_replace(Some(PdoSample {
                        frame: *frame,
                        time: now,
                    }));
                }
            }
            _ => {}
        }
    }

    /// Handle one receive result; false once the link is closed.
    fn received(&self, r: Result<Frame, BusError>) -> bool {
        match r {
            Ok(frame) => self.dispatch(&frame),
            Err(e) if e.is_fatal() => {
                tracing::error!(%e, "CAN link closed");
                for slot in self
                    .nodes
                    .read()
                    .unwrap_or_else(PoisonError::into_inner)
                    .values()
                {
                    slot.health.send_modify(|h| h.link_closed = true);
                }
                self.event(MasterEvent::LinkClosed);
                return false;
            }
            Err(e) => self.event(MasterEvent::Bus {
                error: e.to_string(),
            }),
        }
        true
    }

    /// If the watchdog's tick is overdue by [`HOST_STALL`] or more, report the host stall and
    /// count it against no node's heartbeat; then set the next tick.
    fn notice_stall(&self, tick: &mut Instant) {
        let now = Instant::now();
        if now < *tick {
            return;
        }
        let late = now - *tick;
        if late >= HOST_STALL {
            tracing::warn!(
                late_ms = late.as_secs_f64() * 1e3,
                "host stall: this process was not scheduled"
            );
            self.event(MasterEvent::HostStall {
                time: self.now(),
                late,
            });
            // Nothing was observed meanwhile (the drives of an in-process simulated bench did
            // not even run): no heartbeat verdict on the stalled time.
            self.excuse_stall(late);
        }
        *tick = now + STALL_TICK;
    }

    /// Count a host stall of `late` against no node's heartbeat.
    fn excuse_stall(&self, late: Duration) {
        for slot in self
            .nodes
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .values()
        {
            slot.heartbeat
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .excuse(late);
        }
    }

    /// The earliest heartbeat deadline of any node.
    fn next_deadline(&self) -> Option<Duration> {
        self.nodes
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .values()
            .filter_map(|s| {
                s.heartbeat
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner)
                    .deadline()
            })
            .min()
    }

    fn watchdog_poll(&self) -> Option<Duration> {
        let now = self.now();
        let nodes: Vec<_> = self
            .nodes
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .iter()
            .map(|(n, s)| (*n, s.clone()))
            .collect();
        let mut next: Option<Duration> = None;
        for (node, slot) in nodes {
            let mut hb = slot
                .heartbeat
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            if hb.poll(now) == Some(HeartbeatEvent::Timeout) {
                drop(hb);
                tracing::warn!(%node, "heartbeat lost");
                slot.health.send_modify(|h| h.heartbeat_lost = true);
                self.event(MasterEvent::HeartbeatLost { node });
                continue;
            }
            if let Some(d) = hb.deadline() {
                next = Some(next.map_or(d, |n| n.min(d)));
            }
        }
        next
    }
}

/// A running CANopen master. Cheap to clone; all clones share the tasks.
#[derive(Clone)]
pub struct Master {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for Master {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Master")
            .field("config", &self.inner.config)
            .finish_non_exhaustive()
    }
}

/// The master's tasks; dropping this does not stop them, [`MasterTasks::shutdown`] does.
#[derive(Debug)]
pub struct MasterTasks {
    writer: tokio::task::JoinHandle<()>,
    dispatcher: tokio::task::JoinHandle<()>,
    close: oneshot::Sender<()>,
}

/// How long the writer may take to close the bus at shutdown (an SLCAN write is bounded by its
/// own transmit timeout, 1 s by default).
const CLOSE_BOUND: Duration = Duration::from_secs(2);

impl MasterTasks {
    /// Close the bus (after the frames already queued: an SLCAN adapter gets `C`), then stop the
    /// writer and the dispatcher. Bounded: a writer that cannot finish in 2 s is stopped as is.
    pub async fn shutdown(self) {
        let MasterTasks {
            mut writer,
            dispatcher,
            close,
        } = self;
        let _ = close.send(());
        if tokio::time::timeout(CLOSE_BOUND, &mut writer)
            .await
            .is_err()
        {
            writer.abort();
        }
        dispatcher.abort();
    }
}

impl Master {
    /// Split `bus` and start the master's tasks on the current tokio runtime.
    pub fn start<B: CanBus>(bus: B, config: MasterConfig) -> (Self, MasterTasks) {
        let (mut can_tx, mut can_rx) = bus.split();
        let (tx, mut tx_queue) = mpsc::channel::<TxRequest>(64);
        let inner = Arc::new(Inner {
            records: broadcast::Sender::new(config.record_capacity.max(1)),
            events: broadcast::Sender::new(config.record_capacity.max(1)),
            config,
            start: Instant::now(),
            tx,
            nodes: RwLock::new(HashMap::new()),
        });
        let w = inner.clone();
        let (close, mut closing) = oneshot::channel::<()>();
        let writer = tokio::spawn(async move {
            // A dropped `MasterTasks` leaves the tasks running: the close is only when asked.
            let mut may_close = true;
            loop {
                let (frame, done) = tokio::select! {
                    biased;
                    r = tx_queue.recv() => match r {
                        Some(req) => req,
                        None => break,
                    },
                    asked = &mut closing, if may_close => {
                        if asked.is_ok() {
                            let _ = can_tx.close().await;
                            break;
                        }
                        may_close = false;
                        continue;
                    }
                };
                let r = can_tx.send(frame).await;
                if r.is_ok() {
                    let _ = w
                        .records
                        .send(FrameRecord::new(FrameDirection::Tx, &frame, w.now()));
                }
                if let Some(done) = done {
                    let _ = done.send(r);
                }
            }
        });
        // One task receives, dispatches and watches the heartbeats, so that the watchdog never
        // judges a node while frames it already received wait unprocessed (after a stall of
        // this process, say): receiving comes first, and before any verdict every frame that
        // is ready is dispatched.
        let d = inner.clone();
        let dispatcher = tokio::spawn(async move {
            let mut tick = Instant::now() + STALL_TICK;
            loop {
                d.notice_stall(&mut tick);
                let wake = d.next_deadline().map_or(tick, |n| (d.start + n).min(tick));
                tokio::select! {
                    biased;
                    r = can_rx.recv() => {
                        if !d.received(r) {
                            break;
                        }
                    }
                    _ = tokio::time::sleep_until(wake) => {
                        let mut open = true;
                        while let Some(r) = tokio::task::unconstrained(can_rx.recv()).now_or_never() {
                            open = d.received(r);
                            if !open {
                                break;
                            }
                        }
                        // A stall ends here too (the wake-up itself was late): notice it before
                        // any heartbeat is judged.
                        d.notice_stall(&mut tick);
                        d.watchdog_poll();
                        if !open {
                            break;
                        }
                    }
                }
            }
        });
        (
            Self { inner },
            MasterTasks {
                writer,
                dispatcher,
                close,
            },
        )
    }

    /// Time since the master started (the time base of records and samples).
    pub fn now(&self) -> Duration {
        self.inner.now()
    }

    /// The configuration.
    pub fn config(&self) -> &MasterConfig {
        &self.inner.config
    }

    /// Every frame sent and received, from now on.
    pub fn frame_records(&self) -> broadcast::Receiver<FrameRecord> {
        self.inner.records.subscribe()
    }

    /// Events (EMCY, heartbeat, link), from now on.
    pub fn events(&self) -> broadcast::Receiver<MasterEvent> {
        self.inner.events.subscribe()
    }

    /// Start tracking a node (done implicitly by any SDO call).
    pub fn register(&self, node: NodeId) {
        self.inner.slot(node);
    }

    /// The node's link health.
    pub fn health(&self, node: NodeId) -> watch::Receiver<NodeHealth> {
        self.inner.slot(node).health.subscribe()
    }

    /// The latest payload of TPDO `n` (1..=4) of `node`; `None` for `n` outside 1..=4.
    pub fn tpdo(&self, node: NodeId, n: u8) -> Option<watch::Receiver<Option<PdoSample>>> {
        let i = usize::from(n.checked_sub(1)?);
        Some(self.inner.slot(node).tpdo.get(i)?.subscribe())
    }

    /// Send one frame and wait until the transport took it.
    pub async fn send(&self, frame: Frame) -> Result<(), SdoError> {
        let (done, wait) = oneshot::channel();
        self.inner
            .tx
            .send((frame, Some(done)))
            .await
            .map_err(|_| SdoError::Stopped)?;
        Ok(wait.await.map_err(|_| SdoError::Stopped)??)
    }

    /// Send an NMT command to one node or (`None`) all nodes.
    pub async fn nmt(&self, cmd: NmtCommand, node: Option<NodeId>) -> Result<(), SdoError> {
        self.send(cmd.frame(node)).await
    }

    async fn transfer(
        &self,
        node: NodeId,
        addr: Address,
        start: impl Fn() -> (Transfer, [u8; 8]),
    ) -> Result<Option<Vec<u8>>, SdoError> {
        let slot = self.inner.slot(node);
        // One transfer per node at a time.
        let mut rx = slot.sdo_rx.lock().await;
        let req_id = cob::of(cob::SDO_RX, node);
        let frame = |b: [u8; 8]| Frame::standard(req_id, &b).expect("valid SDO frame");
        let attempts = self.inner.config.sdo_retries + 1;
        for attempt in 1..=attempts {
            while rx.try_recv().is_ok() {}
            let (mut t, first) = start();
            self.send(frame(first)).await?;
            loop {
                let resp =
                    match tokio::time::timeout(self.inner.config.sdo_timeout, rx.recv()).await {
                        Err(_) => {
                            tracing::warn!(%node, %addr, attempt, "SDO timeout");
                            self.send(frame(t.timeout_abort())).await?;
                            break;
                        }
                        Ok(None) => return Err(SdoError::Stopped),
                        Ok(Some(b)) => b,
                    };
                match t.on_response(&resp) {
                    Progress::Send(b) => self.send(frame(b)).await?,
                    Progress::Ignored => {}
                    Progress::Uploaded(v) => return Ok(Some(v)),
                    Progress::Downloaded => return Ok(None),
                    Progress::ServerAborted(code) => {
                        return Err(SdoError::Abort {
                            node,
                            addr,
                            direction: t.direction(),
                            code,
                        });
                    }
                    Progress::ClientAborted { code, frame: b } => {
                        self.send(frame(b)).await?;
                        return Err(SdoError::Protocol { node, addr, code });
                    }
                }
            }
        }
        Err(SdoError::Timeout {
            node,
            addr,
            attempts,
        })
    }

    /// Read an object (expedited or segmented upload).
    pub async fn upload(&self, node: NodeId, addr: Address) -> Result<Vec<u8>, SdoError> {
        Ok(self
            .transfer(node, addr, || Transfer::upload(addr))
            .await?
            .unwrap_or_default())
    }

    /// Write an object (expedited for up to 4 bytes, segmented otherwise).
    pub async fn download(&self, node: NodeId, addr: Address, data: &[u8]) -> Result<(), SdoError> {
        self.transfer(node, addr, || Transfer::download(addr, data))
            .await
            .map(drop)
    }

    async fn read_n<const N: usize>(
        &self,
        node: NodeId,
        addr: Address,
    ) -> Result<[u8; N], SdoError> {
        let v = self.upload(node, addr).await?;
        // Some devices send 4 bytes for 8/16-bit objects (docs/protocols/canopen.md §1.3): decode by type.
        if v.len() < N {
            return Err(SdoError::Size {
                node,
                addr,
                expected: N,
                got: v.len(),
            });
        }
        Ok(v[..N].try_into().expect("length checked"))
    }

    /// Read an UNSIGNED8.
    pub async fn read_u8(&self, node: NodeId, addr: Address) -> Result<u8, SdoError> {
        Ok(self.read_n::<1>(node, addr).await?[0])
    }
    /// Read an UNSIGNED16.
    pub async fn read_u16(&self, node: NodeId, addr: Address) -> Result<u16, SdoError> {
        Ok(u16::from_le_bytes(self.read_n(node, addr).await?))
    }
    /// Read an UNSIGNED32.
    pub async fn read_u32(&self, node: NodeId, addr: Address) -> Result<u32, SdoError> {
        Ok(u32::from_le_bytes(self.read_n(node, addr).await?))
    }
    /// Read an INTEGER8.
    pub async fn read_i8(&self, node: NodeId, addr: Address) -> Result<i8, SdoError> {
        Ok(i8::from_le_bytes(self.read_n(node, addr).await?))
    }
    /// Read an INTEGER32.
    pub async fn read_i32(&self, node: NodeId, addr: Address) -> Result<i32, SdoError> {
        Ok(i32::from_le_bytes(self.read_n(node, addr).await?))
    }
    /// Read a VISIBLE_STRING (trailing NULs removed).
    pub async fn read_string(&self, node: NodeId, addr: Address) -> Result<String, SdoError> {
        let v = self.upload(node, addr).await?;
        Ok(String::from_utf8_lossy(&v)
            .trim_end_matches('\0')
            .to_owned())
    }
    /// Write an UNSIGNED8.
    pub async fn write_u8(&self, node: NodeId, addr: Address, v: u8) -> Result<(), SdoError> {
        self.download(node, addr, &[v]).await
    }
    /// Write an UNSIGNED16.
    pub async fn write_u16(&self, node: NodeId, addr: Address, v: u16) -> Result<(), SdoError> {
        self.download(node, addr, &v.to_le_bytes()).await
    }
    /// Write an UNSIGNED32.
    pub async fn write_u32(&self, node: NodeId, addr: Address, v: u32) -> Result<(), SdoError> {
        self.download(node, addr, &v.to_le_bytes()).await
    }
    /// Write an INTEGER8.
    pub async fn write_i8(&self, node: NodeId, addr: Address, v: i8) -> Result<(), SdoError> {
        self.download(node, addr, &v.to_le_bytes()).await
    }
    /// Write an INTEGER32.
    pub async fn write_i32(&self, node: NodeId, addr: Address, v: i32) -> Result<(), SdoError> {
        self.download(node, addr, &v.to_le_bytes()).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::mem::MemBus;
    use crate::canopen::sdo::{Expedited, Initiate, Request, Response};

    fn n5() -> NodeId {
        NodeId::new(5).unwrap()
    }

    /// A scripted SDO server: answers each request with the next scripted reply (`None` =
    /// stay silent) and records what it got.
    async fn scripted(
        bus: &MemBus,
        script: Vec<Option<Response>>,
    ) -> tokio::task::JoinHandle<Vec<Request>> {
        let (mut tx, mut rx) = bus.port().split();
        tokio::spawn(async move {
            let mut seen = vec![];
            for reply in script {
                let f = rx.recv().await.unwrap();
                if f.id().raw() != 0x605 {
                    continue;
                }
                seen.push(Request::decode(f.data()).unwrap());
                if let Some(r) = reply {
                    tx.send(Frame::standard(0x585, &r.encode()).unwrap())
                        .await
                        .unwrap();
                }
            }
            seen
        })
    }

    #[tokio::test(start_paused = true)]
    async fn dropping_the_tasks_leaves_the_master_running() {
        let bus = MemBus::default();
        let (mut _tx, mut rx) = bus.port().split();
        let (m, tasks) = Master::start(bus.port(), MasterConfig::default());
        drop(tasks);
        for _ in 0..3 {
            m.nmt(NmtCommand::Start, None).await.unwrap();
            assert_eq!(rx.recv().await.unwrap().data(), &[0x01, 0x00]);
        }
    }

    #[tokio::test]
    async fn shutdown_closes_an_slcan_channel_after_the_frames_sent() {
        use crate::can::slcan::{Bitrate, SlcanBus};
        use tokio::io::AsyncReadExt as _;
        let (host, mut adapter) = tokio::io::duplex(1024);
        let (m, tasks) = Master::start(
            SlcanBus::open(host, Bitrate::M1).await.unwrap(),
            MasterConfig::default(),
        );
        m.nmt(NmtCommand::EnterPreOperational, None).await.unwrap();
        tasks.shutdown().await;
        drop(m);
        // Everything the adapter got, up to the end of the stream (the tasks dropped it).
        let mut got = Vec::new();
        tokio::time::timeout(Duration::from_secs(5), adapter.read_to_end(&mut got))
            .await
            .expect("the master's tasks let go of the stream")
            .unwrap();
        // Open, the NMT command to all nodes (0x80, node 0), and the channel closed last.
        assert_eq!(String::from_utf8_lossy(&got), "C\rS8\rO\rt00028000\rC\r");
    }

    #[tokio::test(start_paused = true)]
    async fn sdo_timeout_then_retry_succeeds() {
        let bus = MemBus::default();
        let a = Address::new(0x6041, 0);
        let ok =
            Response::InitiateUpload(a, Initiate::Expedited(Expedited::new(&[0x37, 2]).unwrap()));
        // First request lost, then the abort 0x05040000 we send, then the retry answered.
        let server = scripted(&bus, vec![None, None, Some(ok)]).await;
        let (m, _t) = Master::start(bus.port(), MasterConfig::default());
        let t0 = Instant::now();
        assert_eq!(m.read_u16(n5(), a).await.unwrap(), 0x0237);
        assert_eq!(t0.elapsed(), Duration::from_millis(500));
        let seen = server.await.unwrap();
        assert_eq!(seen[1], Request::Abort(a, AbortCode::SdoProtocolTimedOut));
        assert_eq!(seen[2], Request::InitiateUpload(a));
    }

    #[tokio::test(start_paused = true)]
    async fn sdo_gives_up_after_retries() {
        let bus = MemBus::default();
        let _server = scripted(&bus, vec![None; 8]).await;
        let (m, _t) = Master::start(bus.port(), MasterConfig::default());
        let err = m.read_u16(n5(), Address::new(0x6041, 0)).await.unwrap_err();
        assert!(
            matches!(err, SdoError::Timeout { attempts: 2, .. }),
            "{err}"
        );
    }

    #[tokio::test(start_paused = true)]
    async fn server_abort_is_reported_by_name() {
        let bus = MemBus::default();
        let a = Address::new(0x6060, 0);
        let _server = scripted(
            &bus,
            vec![Some(Response::Abort(a, AbortCode::DataTransferDeviceState))],
        )
        .await;
        let (m, _t) = Master::start(bus.port(), MasterConfig::default());
        let err = m.write_i8(n5(), a, 1).await.unwrap_err();
        assert_eq!(err.abort_code(), Some(AbortCode::DataTransferDeviceState));
        assert!(err.to_string().contains("present device state"), "{err}");
    }

    #[tokio::test(start_paused = true)]
    async fn heartbeat_loss_is_detected_on_virtual_time() {
        let bus = MemBus::default();
        let (mut tx, _rx) = bus.port().split();
        let (m, _t) = Master::start(bus.port(), MasterConfig::default());
        let mut health = m.health(n5());
        let mut events = m.events();
        for _ in 0..3 {
            tx.send(NmtState::Operational.heartbeat(n5()))
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        assert!(!health.borrow_and_update().heartbeat_lost);
        let t0 = Instant::now();
        health.wait_for(|h| h.heartbeat_lost).await.unwrap();
        // Last heartbeat at 200 ms (+ 350 ms timeout) → lost at 550 ms, 250 ms after t0.
        assert_eq!(t0.elapsed(), Duration::from_millis(250));
        let mut saw_lost = false;
        while let Ok(e) = events.try_recv() {
            saw_lost |= matches!(e, MasterEvent::HeartbeatLost { .. });
        }
        assert!(saw_lost);
        tx.send(NmtState::Operational.heartbeat(n5()))
            .await
            .unwrap();
        health.wait_for(|h| !h.heartbeat_lost).await.unwrap();
    }

    /// Issue 12: a stall of the whole process (1.2 s) while a drive kept sending: its heartbeat
    /// waits behind a backlog of other frames. The drive is not lost; the stall is reported.
    #[tokio::test(start_paused = true)]
    async fn a_stalled_host_is_not_a_silent_drive() {
        let bus = MemBus::default();
        let (mut tx, _rx) = bus.port().split();
        let (m, _t) = Master::start(bus.port(), MasterConfig::default());
        m.register(n5());
        let mut events = m.events();
        for _ in 0..3 {
            tx.send(NmtState::Operational.heartbeat(n5()))
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        // What the drive sent while this process was not scheduled: TPDOs every 1 ms and its
        // heartbeats every 100 ms, all waiting to be read when the process runs again.
        for k in 0..1200u32 {
            tx.send(Frame::standard(0x185, &k.to_le_bytes()).unwrap())
                .await
                .unwrap();
            if k % 100 == 99 {
                tx.send(NmtState::Operational.heartbeat(n5()))
                    .await
                    .unwrap();
            }
        }
        tokio::time::advance(Duration::from_millis(1200)).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
        let (mut lost, mut stall) = (false, None);
        while let Ok(e) = events.try_recv() {
            match e {
                MasterEvent::HeartbeatLost { .. } => lost = true,
                MasterEvent::HostStall { late, .. } => stall = Some(late),
                _ => {}
            }
        }
        assert!(
            !lost,
            "a drive whose heartbeats were queued was declared lost"
        );
        assert!(!m.health(n5()).borrow().heartbeat_lost);
        let late = stall.expect("the stall is reported");
        assert!(late >= Duration::from_millis(1000), "{late:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn emcy_and_records() {
        let bus = MemBus::default();
        let (mut tx, _rx) = bus.port().split();
        let (m, _t) = Master::start(bus.port(), MasterConfig::default());
        let mut records = m.frame_records();
        let mut health = m.health(n5());
        tx.send(Frame::standard(0x085, &[0x11, 0x86, 0x81, 0, 0, 0, 0, 0]).unwrap())
            .await
            .unwrap();
        health.wait_for(|h| h.emcy_count == 1).await.unwrap();
        assert_eq!(health.borrow().emcy.unwrap().code, 0x8611);
        m.nmt(NmtCommand::Start, Some(n5())).await.unwrap();
        let r1 = records.recv().await.unwrap();
        assert_eq!((r1.direction, r1.id), (FrameDirection::Rx, 0x085));
        let r2 = records.recv().await.unwrap();
        assert_eq!(
            (r2.direction, r2.id, r2.data),
            (FrameDirection::Tx, 0x000, vec![1, 5])
        );
    }
}
