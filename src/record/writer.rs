//! The writer thread: the only owner of the `mcap::Writer`.
//!
//! It takes commands from the bounded queue in order, closes the current chunk (flush) whenever
//! data has waited for [`RecorderOptions::flush_interval`] and whenever asked (step
//! boundaries), and on `Finish` writes the result record, the summary, fsyncs and renames the
//! file. The first error poisons it: the reason goes into [`Shared`] where every later call
//! sees it, and the file is left as `.mcap.part`.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};

use super::metadata::{MetadataRecord, RunResult, WrittenResult, to_map};
use super::{Finished, RecordError, RecorderOptions, Shared};

/// What producers send to the writer thread.
pub(crate) enum Cmd {
    Schema {
        id: u16,
        name: &'static str,
        data: Vec<u8>,
    },
    Channel {
        id: u16,
        schema_id: u16,
        topic: String,
    },
    Message {
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: Vec<u8>,
    },
    Metadata {
        name: String,
        map: BTreeMap<String, String>,
    },
    Attachment {
        name: String,
        media_type: String,
        time: u64,
        data: Vec<u8>,
    },
    Flush {
        ack: Option<SyncSender<Result<(), RecordError>>>,
    },
    Finish {
        /// `None`: a log that is not a run's (the simulation's), closed without a result record.
        result: Option<RunResult>,
        ack: SyncSender<Result<Finished, RecordError>>,
    },
    /// The recorder was dropped without `finish()`: close the file but keep the `.part` name.
    Abandon,
    /// Test only: stop taking commands until the sender side of the receiver says go (or drops).
    #[cfg(test)]
    Hold(Receiver<()>),
}

/// A file whose `flush()` also reaches the disk (`sync_data`), so that a closed chunk survives
/// a power cut and not only a killed process. `mcap::Writer` calls `flush()` only from its own
/// `flush()` and `finish()`, never per chunk.
pub(crate) struct DurableFile {
    inner: BufWriter<File>,
    sync: bool,
}

impl DurableFile {
    pub(crate) fn new(file: File, sync: bool) -> Self {
        Self {
            inner: BufWriter::with_capacity(256 * 1024, file),
            sync,
        }
    }

    fn into_file(self) -> io::Result<File> {
        self.inner
            .into_inner()
            .map_err(io::IntoInnerError::into_error)
    }
}

impl Write for DurableFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.inner.write(buf)
    }

    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.inner.write_all(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()?;
        if self.sync {
            self.inner.get_ref().sync_data()?;
        }
        Ok(())
    }
}

impl Seek for DurableFile {
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        self.inner.seek(pos)
    }
}

/// How long the writer sleeps when the queue is empty.
const POLL: Duration = Duration::from_millis(2);

pub(crate) struct WriterThread {
    pub(crate) rx: Receiver<Cmd>,
    pub(crate) writer: mcap::Writer<DurableFile>,
    pub(crate) shared: Arc<Shared>,
    pub(crate) options: RecorderOptions,
    pub(crate) part_path: PathBuf,
    pub(crate) final_path: PathBuf,
}

/// The writer's state: writing, or poisoned by the first error.
enum State {
    // Boxed: the writer is large, `Failed` is nothing.
    Writing(Box<mcap::Writer<DurableFile>>),
    Failed,
}

impl WriterThread {
    pub(crate) fn run(self) {
        let WriterThread {
            rx,
            writer,
            shared,
            options,
            part_path,
            final_path,
        } = self;
        let mut state = State::Writing(Box::new(writer));
        let mut dirty = false;
        let mut last_flush = Instant::now();
        loop {
            // The queue is polled, not waited on: a blocked receiver would have every `log`
            // call wake it (a futex syscall, and on a loaded machine often a switch to this
            // thread in the middle of the caller's `log`). Polling every POLL costs a few
            // hundred wake-ups a second and keeps `log` to a serialization and a queue push.
            let cmd = match rx.try_recv() {
                Ok(cmd) => cmd,
                Err(TryRecvError::Empty) => {
                    if dirty && last_flush.elapsed() >= options.flush_interval {
                        flush(&mut state, &shared);
                        dirty = false;
                        last_flush = Instant::now();
                    }
                    std::thread::sleep(POLL);
                    continue;
                }
                // Every sender is gone without a `Finish`: the same as `Abandon`.
                Err(TryRecvError::Disconnected) => Cmd::Abandon,
            };
            match cmd {
                Cmd::Message {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time,
                    data,
                } => {
                    let header = MessageHeader {
                        channel_id,
                        sequence,
                        log_time,
                        publish_time,
                    };
                    if with_writer(&mut state, &shared, |w| {
                        w.write_to_known_channel(&header, &data)
                            .map_err(RecordError::from)
                    }) {
                        shared.written.fetch_add(1, Ordering::Relaxed);
                    }
                    dirty = true;
                }
                Cmd::Schema { id, name, data } => {
                    with_writer(&mut state, &shared, |w| {
                        w.add_schema_with_id(id, name, "jsonschema", &data)
                            .map(drop)
                            .map_err(RecordError::from)
                    });
                    dirty = true;
                }
                Cmd::Channel {
                    id,
                    schema_id,
                    topic,
                } => {
                    with_writer(&mut state, &shared, |w| {
                        w.add_channel_with_id(id, schema_id, &topic, "json", &BTreeMap::new())
                            .map(drop)
                            .map_err(RecordError::from)
                    });
                    dirty = true;
                }
                Cmd::Metadata { name, map } => {
                    with_writer(&mut state, &shared, |w| {
                        w.write_metadata(&Metadata {
                            name,
                            metadata: map,
                        })
                        .map_err(RecordError::from)
                    });
                    dirty = true;
                }
                Cmd::Attachment {
                    name,
                    media_type,
                    time,
                    data,
                } => {
                    with_writer(&mut state, &shared, |w| {
                        w.attach(&mcap::Attachment {
                            log_time: time,
                            create_time: time,
                            name,
                            media_type,
                            data: Cow::Owned(data),
                        })
                        .map_err(RecordError::from)
                    });
                    dirty = true;
                }
                Cmd::Flush { ack } => {
                    flush(&mut state, &shared);
                    dirty = false;
                    last_flush = Instant::now();
                    if let Some(ack) = ack {
                        // The caller may have given up waiting; nothing to do then.
                        let _ = ack.send(shared.check());
                    }
                }
                Cmd::Finish { result, ack } => {
                    let outcome = finish(state, &shared, result.as_ref(), &part_path, &final_path);
                    if let Err(e) = &outcome {
                        shared.fail(e);
                    }
                    let _ = ack.send(outcome);
                    return;
                }
                #[cfg(test)]
                Cmd::Hold(go) => {
                    let _ = go.recv();
                }
                Cmd::Abandon => {
                    if let State::Writing(mut w) = state {
                        let closed = w
                            .finish()
                            .map(drop)
                            .map_err(RecordError::from)
                            .and_then(|()| sync_into_file(*w).map(drop));
                        if let Err(e) = closed {
                            shared.fail(&e);
                        }
                    }
                    return;
                }
            }
            if dirty && last_flush.elapsed() >= options.flush_interval {
                flush(&mut state, &shared);
                dirty = false;
                last_flush = Instant::now();
            }
        }
    }
}

/// Runs `f` on a healthy writer; on error poisons the state. Returns whether `f` succeeded.
fn with_writer(
    state: &mut State,
    shared: &Shared,
    f: impl FnOnce(&mut mcap::Writer<DurableFile>) -> Result<(), RecordError>,
) -> bool {
    let State::Writing(w) = state else {
        return false;
    };
    match f(w) {
        Ok(()) => true,
        Err(e) => {
            shared.fail(&e);
            *state = State::Failed;
            false
        }
    }
}

fn flush(state: &mut State, shared: &Shared) {
    if with_writer(state, shared, |w| w.flush().map_err(RecordError::from)) {
        shared.flushes.fetch_add(1, Ordering::Relaxed);
    }
}

fn sync_into_file(w: mcap::Writer<DurableFile>) -> Result<File, RecordError> {
    let file = w.into_inner().into_file().map_err(RecordError::Write)?;
    file.sync_all().map_err(RecordError::Write)?;
    Ok(file)
}

fn finish(
    state: State,
    shared: &Shared,
    result: Option<&RunResult>,
    part_path: &Path,
    final_path: &Path,
) -> Result<Finished, RecordError> {
    let State::Writing(mut w) = state else {
        return Err(shared.check().expect_err("a failed writer has a reason"));
    };
    let messages = shared.written.load(Ordering::Relaxed);
    let dropped = shared.dropped.load(Ordering::Relaxed);
    if let Some(result) = result {
        let record = WrittenResult {
            result,
            messages_written: messages,
            messages_dropped: dropped,
            end_unix_ns: shared.clock.now_ns(),
        };
        let map = to_map(&record).map_err(RecordError::Encode)?;
        w.write_metadata(&Metadata {
            name: WrittenResult::NAME.into(),
            metadata: map,
        })?;
    }
    let summary = w.finish()?;
    let file = sync_into_file(*w)?;
    let bytes = file.metadata().map_err(RecordError::Write)?.len();
    drop(file);
    std::fs::rename(part_path, final_path).map_err(RecordError::Write)?;
    // Make the rename itself durable.
    if let Some(dir) = final_path.parent().filter(|d| !d.as_os_str().is_empty()) {
        File::open(dir)
            .and_then(|d| d.sync_all())
            .map_err(RecordError::Write)?;
    }
    Ok(Finished {
        path: final_path.to_owned(),
        messages: summary.stats.as_ref().map_or(messages, |s| s.message_count),
        dropped,
        channels: summary.channels.len(),
        bytes,
    })
}
