//! The run recorder: one self-describing MCAP file per run, and the tools that read it.
//!
//! Every channel carries JSON messages with a JSON Schema (`jsonschema`) generated from its
//! type, in the form the Foxglove viewers parse, so Foxglove can decode and plot them
//! ([`messages`]). Metadata records describe the unit under test, the
//! station and its instruments, the software and the configuration ([`metadata`]); the
//! configuration file is attached, and the run's result is the last record written.
//!
//! Writing happens on a thread of its own behind a bounded queue: [`Channel::log`] serializes
//! the message, hands it over and returns; it never waits for the disk. The writer closes the
//! current chunk (zstd-compressed) at least once a second and at every [`Recorder::flush`]
//! (call it at step boundaries), so a crash loses at most the last second or step. The file is
//! written as `NAME.mcap.part`; [`Recorder::finish`] writes the summary, fsyncs and renames it
//! to `NAME.mcap`. The first write error poisons the recorder: every later call and
//! [`Recorder::finish`] return it, and [`Recorder::health`] shows it.
//!
//! Times: the log time of a message is taken from a monotonic clock anchored once to the wall
//! clock ([`RunClock`]); the publish time (and the payload's `header.stamp`) is the device's own
//! time where the caller gives one ([`Stamp::with_device_time`]), the log time otherwise.
//!
//! ```no_run
//! use shaftcal::record::{Recorder, RecorderOptions};
//! use shaftcal::record::messages::{CanFrame, Direction, Outcome, StopKind};
//! use shaftcal::record::metadata::RunResult;
//!
//! # fn main() -> Result<(), shaftcal::record::RecordError> {
//! let rec = Recorder::create("SN123_20261212T070000Z.mcap", RecorderOptions::default())?;
//! let can = rec.channel::<CanFrame>()?;
//! can.log(&CanFrame::data("can0", Direction::Tx, 0x601, false, &[0x40, 0x41, 0x60, 0, 0]))?;
//! rec.flush(); // step boundary
//! let done = rec.finish(&RunResult {
//!     outcome: Outcome::Pass,
//!     kind: StopKind::Completed,
//!     reason: None,
//!     steps_passed: 1,
//!     steps_failed: 0,
//! })?;
//! println!("{} messages in {}", done.messages, done.path.display());
//! # Ok(())
//! # }
//! ```
//!
//! Default topics (a type can also go on other topics with [`Recorder::channel_on`]):
//!
//! | topic | payload | schema |
//! | --- | --- | --- |
//! | `/theodolite/exchange` | [`TheodoliteExchange`](messages::TheodoliteExchange) | `shaftcal.TheodoliteExchange` |
//! | `/theodolite/angle` | [`AngleMeasurement`](messages::AngleMeasurement) | `shaftcal.AngleMeasurement` |
//! | `/can/frames` | [`CanFrame`](messages::CanFrame) | `shaftcal.CanFrame` |
//! | `/axis/<axis>/command` | [`AxisCommand`](messages::AxisCommand) ([`topic`](messages::AxisCommand::topic)) | `shaftcal.AxisCommand` |
//! | `/axis/<axis>/status` | [`AxisStatus`](messages::AxisStatus) ([`topic`](messages::AxisStatus::topic)) | `shaftcal.AxisStatus` |
//! | `/procedure/event` | [`ProcedureEvent`](messages::ProcedureEvent) | `shaftcal.ProcedureEvent` |
//! | `/estimate` | [`Estimate`](messages::Estimate) | `shaftcal.Estimate` |
//! | `/procedure/result` | [`StepResult`](messages::StepResult) | `shaftcal.StepResult` |
//! | `/gimbal/tf` | [`FrameTransform`](messages::FrameTransform) | `foxglove.FrameTransform` |
//! | `/log` | [`LogLine`](messages::LogLine) (the `tracing` events, [`log`]) | `foxglove.Log` |
//!
//! Metadata records, in the order a run writes them: `software` (by [`Recorder::create`]),
//! `dut`, `station`, `foxglove`, `configuration` (+ the file as an attachment), and `result`
//! (by [`Recorder::finish`], last).
//!
//! The tools ([`info`], [`doctor`], [`recover`], [`read_messages`], [`read_typed`],
//! [`read_attachment`]) read any MCAP file, not only ours, and check every CRC; [`export`]
//! writes a recording's CAN frames as candump or Vector ASC logs and any channel as CSV.
//!
//! With [`RecorderOptions::live`] every channel is also served live to Foxglove ([`live`]): the
//! same bytes, handed to the SDK's per-client queues without waiting. At the end of a run the
//! reports go in as attachments ([`Recorder::attach_files`]).

pub mod export;
pub mod live;
pub mod log;
pub mod messages;
pub mod metadata;
mod scan;
mod tools;
mod writer;

use std::collections::BTreeMap;
use std::collections::hash_map::{Entry, HashMap};
use std::fmt;
use std::fs::OpenOptions;
use std::marker::PhantomData;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use foxglove::{PartialMetadata, RawChannel};
use serde::Serialize;

use messages::{LogLine, Payload, StampField, Time, schema_of};
use metadata::{Configuration, MetadataRecord, RunResult, to_map};
use writer::{Cmd, DurableFile, WriterThread};

pub use tools::{
    AttachmentInfo, ChannelInfo, Diagnostic, Info, Kind, MetadataInfo, RecordedMessage,
    RecoverReport, Report, Severity, doctor, info, read_attachment, read_messages, read_typed,
    recover, recover_bytes,
};

/// Errors of the recorder and the tools.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordError {
    /// The recording could not be created.
    #[error("cannot create {path}: {source}")]
    Create {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Writing, syncing or renaming the recording failed.
    #[error("writing the recording failed: {0}")]
    Write(#[source] std::io::Error),
    /// The MCAP writer failed.
    #[error(transparent)]
    Mcap(#[from] mcap::McapError),
    /// A message or metadata record could not be encoded as JSON (e.g. a NaN).
    #[error("cannot encode as JSON: {0}")]
    Encode(#[source] serde_json::Error),
    /// An earlier write failed; the recording stopped there. The reason is that first error.
    #[error("the recording failed earlier: {reason}")]
    WriterFailed {
        /// The first error.
        reason: String,
    },
    /// The queue to the writer was full and the message was dropped (the disk is too slow).
    #[error("recorder queue full ({capacity} messages): message dropped")]
    QueueFull {
        /// The queue's capacity.
        capacity: usize,
    },
    /// The recorder has been finished or dropped.
    #[error("the recorder is closed")]
    Closed,
    /// Messages were dropped on the way to the file (see [`Health::dropped`]).
    #[error(
        "the run log dropped {count} messages (the disk is too slow or full: free space, or log to a local disk)"
    )]
    Dropped {
        /// Messages dropped.
        count: u64,
    },
    /// A topic was registered twice with different schemas.
    #[error("topic {topic} already has schema {existing}, not {requested}")]
    TopicConflict {
        /// The topic.
        topic: String,
        /// Its schema.
        existing: &'static str,
        /// The schema asked for.
        requested: &'static str,
    },
    /// More channels or schemas than MCAP allows.
    #[error("too many channels or schemas for one MCAP file")]
    TooManyChannels,
    /// The file is damaged or unfinished where a clean one is required.
    #[error(
        "{path} is damaged: {first}{more} (see `shaftcal mcap doctor`, `shaftcal mcap recover`)"
    )]
    Damaged {
        /// The file.
        path: PathBuf,
        /// The first error found.
        first: String,
        /// How many more there are, as text.
        more: String,
    },
    /// No channel of that topic in the file.
    #[error("{path} has no topic {topic}")]
    NoSuchTopic {
        /// The file.
        path: PathBuf,
        /// The topic.
        topic: String,
    },
    /// The live view failed.
    #[error(transparent)]
    Live(#[from] live::LiveError),
    /// A recorded payload does not decode as the requested type.
    #[error("message {sequence} on {topic} does not decode: {source}")]
    Decode {
        /// The topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// The cause.
        source: serde_json::Error,
    },
}

/// What [`Channel::log`] does when the queue to the writer is full.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backpressure {
    /// Drop the message, count it and return [`RecordError::QueueFull`]: the caller never
    /// waits. For control loops.
    Reject,
    /// Wait for room. For offline tools that must keep every message.
    Block,
}

/// Recorder settings.
#[derive(Debug, Clone)]
pub struct RecorderOptions {
    /// Messages the queue holds before [`Backpressure`] applies.
    pub queue_capacity: usize,
    /// Longest time data waits before its chunk is closed and flushed.
    pub flush_interval: Duration,
    /// Uncompressed size at which a chunk is closed.
    pub chunk_size: u64,
    /// zstd-compress chunks.
    pub compress: bool,
    /// `fsync` the data at every flush, not only at the end.
    pub sync_on_flush: bool,
    /// What a full queue does.
    pub backpressure: Backpressure,
    /// Serve every channel live too ([`live`]).
    pub live: Option<live::LiveView>,
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            // ≈ 10 MB of 150-byte messages; a minute of a 1 kHz CAN bus.
            queue_capacity: 65_536,
            flush_interval: Duration::from_secs(1),
            chunk_size: 256 * 1024,
            compress: true,
            sync_on_flush: true,
            backpressure: Backpressure::Reject,
            live: None,
        }
    }
}

/// The run's clock: monotonic, anchored once to the wall clock, in ns since the Unix epoch.
#[derive(Debug, Clone, Copy)]
pub struct RunClock {
    origin: Instant,
    origin_unix_ns: u64,
}

impl RunClock {
    /// Anchors a clock now.
    pub fn start() -> Self {
        let origin = Instant::now();
        let origin_unix_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
        Self {
            origin,
            origin_unix_ns,
        }
    }

    /// The time of `at`, ns since the Unix epoch.
    pub fn unix_ns(&self, at: Instant) -> u64 {
        match at.checked_duration_since(self.origin) {
            Some(after) => self.origin_unix_ns.saturating_add(duration_ns(after)),
            None => self
                .origin_unix_ns
                .saturating_sub(duration_ns(self.origin - at)),
        }
    }

    /// Now, ns since the Unix epoch.
    pub fn now_ns(&self) -> u64 {
        self.unix_ns(Instant::now())
    }
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// When a message happened: the log time (an [`Instant`], now by default) and optionally the
/// device's own time, which becomes the publish time and the payload's stamp.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stamp {
    at: Option<Instant>,
    device_ns: Option<u64>,
}

impl Stamp {
    /// Logged now, no device time.
    pub fn now() -> Self {
        Self::default()
    }

    /// Logged at `at` (e.g. when the frame was received).
    pub fn at(at: Instant) -> Self {
        Self {
            at: Some(at),
            device_ns: None,
        }
    }

    /// With the device's own time, ns (its epoch is the device's).
    pub fn with_device_time(self, device_ns: u64) -> Self {
        Self {
            device_ns: Some(device_ns),
            ..self
        }
    }
}

/// The recorder's state as seen by callers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Health {
    /// The first write error, if any: the recording stopped there.
    pub failure: Option<String>,
    /// Messages dropped because the queue was full.
    pub dropped: u64,
    /// Messages written so far.
    pub written: u64,
    /// Chunks closed and flushed so far.
    pub flushes: u64,
}

impl Health {
    /// No error and nothing dropped.
    pub fn is_ok(&self) -> bool {
        self.failure.is_none() && self.dropped == 0
    }
}

/// A finished recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Finished {
    /// The final `.mcap` path.
    pub path: PathBuf,
    /// Messages in the file.
    pub messages: u64,
    /// Messages dropped on a full queue (also in the `result` record).
    pub dropped: u64,
    /// Channels in the file.
    pub channels: usize,
    /// The file's size.
    pub bytes: u64,
}

/// State shared by the recorder, its channels and the writer thread.
pub(crate) struct Shared {
    clock: RunClock,
    backpressure: Backpressure,
    capacity: usize,
    failed: AtomicBool,
    failure: Mutex<Option<String>>,
    dropped: AtomicU64,
    written: AtomicU64,
    flushes: AtomicU64,
    registry: Mutex<Registry>,
    live: Option<live::LiveView>,
}

/// A registered topic: its channel id, schema name, sequence counter and live channel.
type TopicEntry = (u16, &'static str, Arc<AtomicU32>, Option<Arc<RawChannel>>);

#[derive(Default)]
struct Registry {
    schemas: HashMap<&'static str, u16>,
    topics: HashMap<String, TopicEntry>,
    next_schema: u16,
    next_channel: u16,
}

impl Shared {
    /// Records the first failure; later ones are consequences.
    fn fail(&self, error: &RecordError) {
        let mut failure = self.failure.lock().unwrap_or_else(PoisonError::into_inner);
        if failure.is_none() {
            // With the causes: `McapError::Io` alone says only "I/O error from writing".
            let mut reason = error.to_string();
            let mut source = std::error::Error::source(error);
            while let Some(cause) = source {
                reason.push_str(": ");
                reason.push_str(&cause.to_string());
                source = cause.source();
            }
            *failure = Some(reason);
        }
        self.failed.store(true, Ordering::Release);
    }

    fn check(&self) -> Result<(), RecordError> {
        if !self.failed.load(Ordering::Acquire) {
            return Ok(());
        }
        let failure = self.failure.lock().unwrap_or_else(PoisonError::into_inner);
        Err(RecordError::WriterFailed {
            reason: failure.clone().unwrap_or_default(),
        })
    }

    /// Sends a message under the backpressure policy.
    fn send_message(&self, tx: &SyncSender<Cmd>, cmd: Cmd) -> Result<(), RecordError> {
        self.check()?;
        match self.backpressure {
            Backpressure::Reject => match tx.try_send(cmd) {
                Ok(()) => Ok(()),
                Err(TrySendError::Full(_)) => {
                    self.dropped.fetch_add(1, Ordering::Relaxed);
                    Err(RecordError::QueueFull {
                        capacity: self.capacity,
                    })
                }
                Err(TrySendError::Disconnected(_)) => Err(RecordError::Closed),
            },
            Backpressure::Block => tx.send(cmd).map_err(|_| RecordError::Closed),
        }
    }
}

/// Sends a control command (registration, metadata, attachment): these are never dropped.
fn send_control(shared: &Shared, tx: &SyncSender<Cmd>, cmd: Cmd) -> Result<(), RecordError> {
    shared.check()?;
    tx.send(cmd).map_err(|_| RecordError::Closed)
}

/// Records one run into one MCAP file. See the [module docs](self).
pub struct Recorder {
    tx: SyncSender<Cmd>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    path: PathBuf,
}

impl fmt::Debug for Recorder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Recorder")
            .field("path", &self.path)
            .field("health", &self.health())
            .finish()
    }
}

/// `path` with `.part` appended: `run.mcap` → `run.mcap.part`.
pub fn part_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".part");
    PathBuf::from(name)
}

impl Recorder {
    /// Starts recording to `path` (normally `NAME.mcap`), writing `path.part` until
    /// [`finish`](Self::finish). Refuses to overwrite either file. Writes the `software`
    /// metadata record.
    pub fn create(path: impl AsRef<Path>, options: RecorderOptions) -> Result<Self, RecordError> {
        let path = path.as_ref().to_owned();
        let part = part_path(&path);
        let create_error = |source| RecordError::Create {
            path: path.clone(),
            source,
        };
        if path.exists() {
            return Err(create_error(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                "the recording already exists",
            )));
        }
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&part)
            .map_err(create_error)?;
        Self::with_file(path, file, options)
    }

    /// Starts recording into `file`, already open as `part_path(&path)`.
    pub(crate) fn with_file(
        path: PathBuf,
        file: std::fs::File,
        options: RecorderOptions,
    ) -> Result<Self, RecordError> {
        let part = part_path(&path);
        let writer = mcap::WriteOptions::new()
            .compression(options.compress.then_some(mcap::Compression::Zstd))
            // Low data rates: zstd worker threads would only compete with the control loop.
            .compression_threads(0)
            .chunk_size(Some(options.chunk_size))
            .profile("")
            .create(DurableFile::new(file, options.sync_on_flush))?;
        let shared = Arc::new(Shared {
            clock: RunClock::start(),
            backpressure: options.backpressure,
            capacity: options.queue_capacity,
            failed: AtomicBool::new(false),
            failure: Mutex::new(None),
            dropped: AtomicU64::new(0),
            written: AtomicU64::new(0),
            flushes: AtomicU64::new(0),
            registry: Mutex::new(Registry {
                next_schema: 1,
                next_channel: 1,
                ..Registry::default()
            }),
            live: options.live.clone(),
        });
        let (tx, rx) = sync_channel(options.queue_capacity.max(1));
        let thread = WriterThread {
            rx,
            writer,
            shared: shared.clone(),
            options,
            part_path: part,
            final_path: path.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || thread.run())
            .map_err(|e| RecordError::Create {
                path: path.clone(),
                source: e,
            })?;
        let rec = Self {
            tx,
            shared,
            thread: Some(thread),
            path,
        };
        rec.metadata(&metadata::Software::this_crate())?;
        Ok(rec)
    }

    /// The final path of the recording.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The run's clock (log times).
    pub fn clock(&self) -> RunClock {
        self.shared.clock
    }

    /// A channel for `T` on its default topic ([`Payload::TOPIC`]).
    pub fn channel<T: Payload>(&self) -> Result<Channel<T>, RecordError> {
        self.channel_on(T::TOPIC)
    }

    /// A channel for `T` on `topic`. Asking again for the same topic and type gives a handle
    /// to the same channel (sharing its sequence numbers).
    pub fn channel_on<T: Payload>(&self, topic: &str) -> Result<Channel<T>, RecordError> {
        let mut reg = self
            .shared
            .registry
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        if let Some((id, schema, seq, live)) = reg.topics.get(topic) {
            if *schema != T::SCHEMA_NAME {
                return Err(RecordError::TopicConflict {
                    topic: topic.to_owned(),
                    existing: schema,
                    requested: T::SCHEMA_NAME,
                });
            }
            return Ok(self.handle(*id, topic, seq.clone(), live.clone()));
        }
        let data = serde_json::to_vec(&schema_of::<T>()).map_err(RecordError::Encode)?;
        let live = match &self.shared.live {
            Some(view) => Some(view.channel(topic, T::SCHEMA_NAME, data.clone())?),
            None => None,
        };
        // Sending under the lock keeps schema → channel → message order in the queue.
        let schema_id = match reg.schemas.get(T::SCHEMA_NAME) {
            Some(id) => *id,
            None => {
                let id = reg.next_schema;
                reg.next_schema = id.checked_add(1).ok_or(RecordError::TooManyChannels)?;
                send_control(
                    &self.shared,
                    &self.tx,
                    Cmd::Schema {
                        id,
                        name: T::SCHEMA_NAME,
                        data,
                    },
                )?;
                reg.schemas.insert(T::SCHEMA_NAME, id);
                id
            }
        };
        let id = reg.next_channel;
        reg.next_channel = id.checked_add(1).ok_or(RecordError::TooManyChannels)?;
        send_control(
            &self.shared,
            &self.tx,
            Cmd::Channel {
                id,
                schema_id,
                topic: topic.to_owned(),
            },
        )?;
        let seq = Arc::new(AtomicU32::new(0));
        match reg.topics.entry(topic.to_owned()) {
            Entry::Vacant(v) => {
                v.insert((id, T::SCHEMA_NAME, seq.clone(), live.clone()));
            }
            Entry::Occupied(_) => unreachable!("checked above under the same lock"),
        }
        Ok(self.handle(id, topic, seq, live))
    }

    fn handle<T: Payload>(
        &self,
        id: u16,
        topic: &str,
        seq: Arc<AtomicU32>,
        live: Option<Arc<RawChannel>>,
    ) -> Channel<T> {
        Channel {
            id,
            topic: topic.into(),
            seq,
            tx: self.tx.clone(),
            shared: self.shared.clone(),
            live,
            _payload: PhantomData,
        }
    }

    /// Sends the process's `tracing` events at INFO and above to this recording's `/log`
    /// (`foxglove.Log`) until the guard is dropped. Needs the subscriber of [`log::init`].
    pub fn capture_log(&self) -> Result<log::LogCapture, RecordError> {
        Ok(log::capture(self.channel::<LogLine>()?))
    }

    /// Attaches the files the run wrote (its reports), each under its file name, with a media
    /// type from its extension. Call after writing them and before [`finish`](Self::finish).
    pub fn attach_files<P: AsRef<Path>>(
        &self,
        files: impl IntoIterator<Item = P>,
    ) -> Result<(), RecordError> {
        for path in files {
            let path = path.as_ref();
            let data = std::fs::read(path).map_err(|source| RecordError::Read {
                path: path.to_owned(),
                source,
            })?;
            let name = path.file_name().map_or_else(
                || path.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            self.attach(&name, media_type_of(&name), data)?;
        }
        Ok(())
    }

    /// Logs `msg` now on `T`'s default topic. For low-rate events; hot paths keep a
    /// [`Channel`].
    pub fn log<T: Payload>(&self, msg: &T) -> Result<(), RecordError> {
        self.channel::<T>()?.log(msg)
    }

    /// Writes a typed metadata record.
    pub fn metadata<M: MetadataRecord>(&self, record: &M) -> Result<(), RecordError> {
        let map = to_map(record).map_err(RecordError::Encode)?;
        self.metadata_map(M::NAME, map)
    }

    /// Writes a metadata record from a map.
    pub fn metadata_map(
        &self,
        name: &str,
        map: BTreeMap<String, String>,
    ) -> Result<(), RecordError> {
        send_control(
            &self.shared,
            &self.tx,
            Cmd::Metadata {
                name: name.to_owned(),
                map,
            },
        )
    }

    /// Writes the `configuration` record and attaches the configuration file (`file`, named
    /// `config.file_name` or `configuration`).
    pub fn configuration(
        &self,
        config: &Configuration,
        file: Option<Vec<u8>>,
    ) -> Result<(), RecordError> {
        self.metadata(config)?;
        if let Some(data) = file {
            let name = config
                .file_name
                .clone()
                .unwrap_or_else(|| "configuration".into());
            let media_type = media_type_of(&name);
            self.attach(&name, media_type, data)?;
        }
        Ok(())
    }

    /// Attaches a file (e.g. the report).
    pub fn attach(&self, name: &str, media_type: &str, data: Vec<u8>) -> Result<(), RecordError> {
        send_control(
            &self.shared,
            &self.tx,
            Cmd::Attachment {
                name: name.to_owned(),
                media_type: media_type.to_owned(),
                time: self.shared.clock.now_ns(),
                data,
            },
        )
    }

    /// Asks the writer to close the current chunk and flush it to disk (step boundary). Never
    /// waits: if the queue is full the writer is behind anyway and flushes within
    /// [`RecorderOptions::flush_interval`] of catching up.
    pub fn flush(&self) {
        // Full: a flush is due anyway. Disconnected: `health()` and `finish()` report why.
        let _ = self.tx.try_send(Cmd::Flush { ack: None });
    }

    /// Flushes and waits until everything logged before is on disk. For tools and tests, not
    /// for a control loop.
    pub fn flush_and_wait(&self) -> Result<(), RecordError> {
        let (ack, done) = sync_channel(1);
        send_control(&self.shared, &self.tx, Cmd::Flush { ack: Some(ack) })?;
        done.recv().map_err(|_| self.gone())?
    }

    /// The first error (the recording stopped there), drops and progress.
    pub fn health(&self) -> Health {
        Health {
            failure: self
                .shared
                .failure
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .clone(),
            dropped: self.shared.dropped.load(Ordering::Relaxed),
            written: self.shared.written.load(Ordering::Relaxed),
            flushes: self.shared.flushes.load(Ordering::Relaxed),
        }
    }

    /// Writes `result` as the last record, the summary and the footer, fsyncs, and renames
    /// the file to its final name. Any error since the start is returned here; the file then
    /// stays `.mcap.part` (use [`recover`]).
    pub fn finish(self, result: &RunResult) -> Result<Finished, RecordError> {
        self.end(Some(result.clone()))
    }

    /// Closes a log that is not a run's (the simulation's log of `sim serve`): the summary and
    /// the footer, fsync, the final name, and no result record.
    pub fn close(self) -> Result<Finished, RecordError> {
        self.end(None)
    }

    fn end(mut self, result: Option<RunResult>) -> Result<Finished, RecordError> {
        self.close_live();
        let (ack, done) = sync_channel(1);
        let outcome = match self.tx.send(Cmd::Finish { result, ack }) {
            Ok(()) => done.recv().map_err(|_| self.gone()),
            Err(_) => Err(self.gone()),
        };
        if let Some(thread) = self.thread.take() {
            // A panic in the writer shows as the missing ack above.
            let _ = thread.join();
        }
        outcome?
    }

    /// Unadvertises the live channels: the recording is over.
    fn close_live(&self) {
        let reg = self
            .shared
            .registry
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
        for (_, _, _, live) in reg.topics.values() {
            if let Some(live) = live {
                live.close();
            }
        }
    }

    fn gone(&self) -> RecordError {
        match self.shared.check() {
            Err(e) => e,
            Ok(()) => RecordError::WriterFailed {
                reason: "the writer thread ended unexpectedly".into(),
            },
        }
    }
}

impl Drop for Recorder {
    /// Dropped without [`finish`](Recorder::finish) (an early return or a panic): the file is
    /// closed with its summary but keeps the `.part` name and has no `result` record.
    fn drop(&mut self) {
        if let Some(thread) = self.thread.take() {
            self.close_live();
            let _ = self.tx.send(Cmd::Abandon);
            let _ = thread.join();
        }
    }
}

fn media_type_of(name: &str) -> &'static str {
    match Path::new(name).extension().and_then(|e| e.to_str()) {
        Some("toml") => "application/toml",
        Some("json") => "application/json",
        Some("yaml" | "yml") => "application/yaml",
        Some("xml") => "application/xml",
        Some("html" | "htm") => "text/html",
        Some("csv") => "text/csv",
        Some("svg") => "image/svg+xml",
        Some("png") => "image/png",
        _ => "text/plain",
    }
}

/// A handle to one channel. Cheap to clone and to send to other threads.
pub struct Channel<T> {
    id: u16,
    topic: Arc<str>,
    seq: Arc<AtomicU32>,
    tx: SyncSender<Cmd>,
    shared: Arc<Shared>,
    live: Option<Arc<RawChannel>>,
    _payload: PhantomData<fn(&T)>,
}

impl<T> Clone for Channel<T> {
    fn clone(&self) -> Self {
        Self {
            id: self.id,
            topic: self.topic.clone(),
            seq: self.seq.clone(),
            tx: self.tx.clone(),
            shared: self.shared.clone(),
            live: self.live.clone(),
            _payload: PhantomData,
        }
    }
}

impl<T> fmt::Debug for Channel<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Channel")
            .field("id", &self.id)
            .field("topic", &self.topic)
            .finish()
    }
}

#[derive(Serialize)]
struct Header {
    stamp: Time,
}

#[derive(Serialize)]
struct WithHeader<'a, T> {
    header: Header,
    #[serde(flatten)]
    body: &'a T,
}

#[derive(Serialize)]
struct WithTimestamp<'a, T> {
    timestamp: Time,
    #[serde(flatten)]
    body: &'a T,
}

impl<T: Payload> Channel<T> {
    /// The topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Logs `msg` now.
    pub fn log(&self, msg: &T) -> Result<(), RecordError> {
        self.log_stamped(msg, Stamp::now())
    }

    /// Logs `msg` with the given times.
    pub fn log_stamped(&self, msg: &T, stamp: Stamp) -> Result<(), RecordError> {
        let log_time = self
            .shared
            .clock
            .unix_ns(stamp.at.unwrap_or_else(Instant::now));
        let publish_time = stamp.device_ns.unwrap_or(log_time);
        let time = Time::from_nanos(publish_time);
        let data = match T::STAMP {
            StampField::Header => serde_json::to_vec(&WithHeader {
                header: Header { stamp: time },
                body: msg,
            }),
            StampField::Timestamp => serde_json::to_vec(&WithTimestamp {
                timestamp: time,
                body: msg,
            }),
        }
        .map_err(RecordError::Encode)?;
        if let Some(live) = &self.live {
            // Queued per client by the SDK; nothing is done without a subscriber.
            live.log_with_meta(&data, PartialMetadata::with_log_time(log_time));
        }
        let sequence = self.seq.fetch_add(1, Ordering::Relaxed);
        self.shared.send_message(
            &self.tx,
            Cmd::Message {
                channel_id: self.id,
                sequence,
                log_time,
                publish_time,
                data,
            },
        )
    }
}

#[cfg(test)]
mod tests;
