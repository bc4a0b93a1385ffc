//! `info`, `doctor`, `recover` and the readers used by `shaftcal analyze`.
//!
//! All of them read the whole file into memory and go through the validating scan of
//! [`scan`](super::scan): every CRC is checked, and a chunk's records are used only once the
//! whole chunk has passed. A bench run's recording is tens of megabytes; this is not meant for
//! files that do not fit in memory.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

use mcap::records::{
    AttachmentIndex, Channel as ChannelRecord, ChunkHeader, ChunkIndex, MessageHeader, Metadata,
    MetadataIndex, Record, Statistics, SummaryOffset,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

pub use super::scan::{Diagnostic, Kind, Severity};
use super::scan::{End, Loc, Visitor, scan};
use super::{RecordError, part_path};

fn read_file(path: &Path) -> Result<Vec<u8>, RecordError> {
    std::fs::read(path).map_err(|source| RecordError::Read {
        path: path.to_owned(),
        source,
    })
}

// ---------------------------------------------------------------------------------------------
// The catalog: everything info and doctor need, without the message payloads.

#[derive(Debug, Clone)]
struct ChunkSeen {
    offset: u64,
    length: u64,
    header: Option<ChunkHeader>,
    ok: bool,
    counts: BTreeMap<u16, u64>,
    times: Option<(u64, u64)>,
    /// Message index entries per channel that follow the chunk.
    indexed: BTreeMap<u16, u64>,
}

#[derive(Default)]
struct Catalog {
    header: Option<mcap::records::Header>,
    schemas: BTreeMap<u16, (String, String, Vec<u8>)>,
    channels: BTreeMap<u16, ChannelRecord>,
    counts: BTreeMap<u16, u64>,
    times: BTreeMap<u16, (u64, u64)>,
    last_time: HashMap<u16, u64>,
    backwards: BTreeMap<u16, (u64, u64)>,
    unknown_channel: BTreeMap<u16, (u64, u64)>,
    messages: u64,
    metadata: Vec<(u64, Metadata)>,
    attachments: Vec<(u64, AttachmentInfo)>,
    chunks: Vec<ChunkSeen>,
    pending: BTreeMap<u16, u64>,
    pending_times: Option<(u64, u64)>,
    /// The last top-level data record was a chunk or its message index.
    after_chunk: bool,
    stats: Option<Statistics>,
    chunk_indexes: Vec<ChunkIndex>,
    metadata_indexes: Vec<MetadataIndex>,
    attachment_indexes: Vec<AttachmentIndex>,
    summary_offsets: Vec<SummaryOffset>,
    summary_records: BTreeMap<u64, u8>,
    problems: Vec<Diagnostic>,
    end: End,
}

fn widen(span: &mut Option<(u64, u64)>, t: u64) {
    *span = Some(match *span {
        Some((a, b)) => (a.min(t), b.max(t)),
        None => (t, t),
    });
}

impl Visitor for Catalog {
    fn record(&mut self, loc: Loc, record: Record<'_>) {
        if !loc.in_chunk {
            let is_index = matches!(record, Record::MessageIndex(_));
            if !is_index {
                self.after_chunk = false;
            }
        }
        if loc.in_summary {
            self.summary_records.insert(loc.offset, record.opcode());
        }
        match record {
            Record::Header(h) => self.header = Some(h),
            Record::Schema { header, data } => {
                let entry = (header.name, header.encoding, data.into_owned());
                match self.schemas.get(&header.id) {
                    Some(existing) if *existing != entry => {
                        self.problems.push(Diagnostic::new(
                            Severity::Error,
                            Kind::Structure,
                            Some(loc.offset),
                            format!("schema {} is defined twice, differently", header.id),
                        ));
                    }
                    Some(_) => {}
                    None => {
                        self.schemas.insert(header.id, entry);
                    }
                }
            }
            Record::Channel(c) => match self.channels.get(&c.id) {
                Some(existing) if *existing != c => {
                    self.problems.push(Diagnostic::new(
                        Severity::Error,
                        Kind::Structure,
                        Some(loc.offset),
                        format!("channel {} is defined twice, differently", c.id),
                    ));
                }
                Some(_) => {}
                None => {
                    if c.schema_id != 0 && !self.schemas.contains_key(&c.schema_id) {
                        self.problems.push(Diagnostic::new(
                            Severity::Error,
                            Kind::Structure,
                            Some(loc.offset),
                            format!(
                                "channel {} ({}) refers to schema {}, not defined before it",
                                c.id, c.topic, c.schema_id
                            ),
                        ));
                    }
                    self.channels.insert(c.id, c);
                }
            },
            Record::Message { header, .. } => self.message(loc, &header),
            Record::Metadata(m) => self.metadata.push((loc.offset, m)),
            Record::Attachment { header, data, .. } => self.attachments.push((
                loc.offset,
                AttachmentInfo {
                    name: header.name,
                    media_type: header.media_type,
                    bytes: data.len() as u64,
                    log_time: header.log_time,
                },
            )),
            Record::MessageIndex(index) if !loc.in_summary => {
                if self.after_chunk
                    && let Some(chunk) = self.chunks.last_mut()
                {
                    *chunk.indexed.entry(index.channel_id).or_default() +=
                        index.records.len() as u64;
                } else {
                    self.problems.push(Diagnostic::new(
                        Severity::Error,
                        Kind::Index,
                        Some(loc.offset),
                        "a MessageIndex that does not follow a chunk".into(),
                    ));
                }
            }
            Record::Statistics(s) => self.stats = Some(s),
            Record::ChunkIndex(c) => self.chunk_indexes.push(c),
            Record::MetadataIndex(m) => self.metadata_indexes.push(m),
            Record::AttachmentIndex(a) => self.attachment_indexes.push(a),
            Record::SummaryOffset(s) => self.summary_offsets.push(s),
            _ => {}
        }
    }

    fn problem(&mut self, diagnostic: Diagnostic) {
        self.problems.push(diagnostic);
    }

    fn chunk(&mut self, offset: u64, length: u64, header: Option<&ChunkHeader>, ok: bool) {
        let counts = std::mem::take(&mut self.pending);
        let times = self.pending_times.take();
        self.chunks.push(ChunkSeen {
            offset,
            length,
            header: header.cloned(),
            ok,
            counts,
            times,
            indexed: BTreeMap::new(),
        });
        self.after_chunk = true;
    }
}

impl Catalog {
    fn message(&mut self, loc: Loc, header: &MessageHeader) {
        let id = header.channel_id;
        let t = header.log_time;
        if !self.channels.contains_key(&id) {
            let e = self.unknown_channel.entry(id).or_insert((loc.offset, 0));
            e.1 += 1;
            return;
        }
        self.messages += 1;
        *self.counts.entry(id).or_default() += 1;
        let mut span = self.times.get(&id).copied();
        widen(&mut span, t);
        if let Some(span) = span {
            self.times.insert(id, span);
        }
        if let Some(last) = self.last_time.insert(id, t)
            && t < last
        {
            let e = self.backwards.entry(id).or_insert((loc.offset, 0));
            e.1 += 1;
        }
        if loc.in_chunk {
            *self.pending.entry(id).or_default() += 1;
            widen(&mut self.pending_times, t);
        }
    }

    fn of(buf: &[u8]) -> Self {
        let mut catalog = Catalog::default();
        catalog.end = scan(buf, &mut catalog);
        catalog
    }

    fn span(&self) -> Option<(u64, u64)> {
        self.times.values().fold(None, |acc, &(a, b)| {
            Some(match acc {
                Some((x, y)) => (a.min(x), b.max(y)),
                None => (a, b),
            })
        })
    }
}

// ---------------------------------------------------------------------------------------------
// info

/// One channel of a file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Message encoding, e.g. `json`.
    pub message_encoding: String,
    /// Schema name (empty without a schema).
    pub schema_name: String,
    /// Schema encoding, e.g. `jsonschema`.
    pub schema_encoding: String,
    /// Messages read.
    pub messages: u64,
    /// First and last log time, ns.
    pub time_span: Option<(u64, u64)>,
}

/// One metadata record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct MetadataInfo {
    /// The record's name.
    pub name: String,
    /// Its key/value pairs.
    pub values: BTreeMap<String, String>,
}

/// One attachment.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct AttachmentInfo {
    /// File name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Size.
    pub bytes: u64,
    /// Log time, ns.
    pub log_time: u64,
}

/// What `shaftcal mcap info` shows.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Info {
    /// The file.
    pub path: PathBuf,
    /// Its size.
    pub bytes: u64,
    /// The footer and end magic are present.
    pub finished: bool,
    /// The writing library (Header record).
    pub library: String,
    /// The profile (Header record).
    pub profile: String,
    /// Messages read (in undamaged chunks).
    pub messages: u64,
    /// First and last log time, ns.
    pub time_span: Option<(u64, u64)>,
    /// Channels, by id.
    pub channels: Vec<ChannelInfo>,
    /// Metadata records, in file order.
    pub metadata: Vec<MetadataInfo>,
    /// Attachments, in file order.
    pub attachments: Vec<AttachmentInfo>,
    /// Chunks.
    pub chunks: usize,
    /// Chunk compressions used.
    pub compression: BTreeSet<String>,
    /// Why the file could not be read completely (see [`doctor`] for all checks).
    pub problems: Vec<Diagnostic>,
}

impl Info {
    /// The metadata record `name` (the last one if there are several).
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .rev()
            .find(|m| m.name == name)
            .map(|m| &m.values)
    }

    /// The channel on `topic`.
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.topic == topic)
    }
}

fn seconds(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

impl fmt::Display for Info {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "file:        {}", self.path.display())?;
        writeln!(
            f,
            "size:        {} bytes, {}",
            self.bytes,
            if self.finished {
                "finished"
            } else {
                "UNFINISHED"
            }
        )?;
        writeln!(f, "library:     {}", self.library)?;
        writeln!(f, "messages:    {}", self.messages)?;
        if let Some((a, b)) = self.time_span {
            writeln!(
                f,
                "time span:   {:.9} .. {:.9} s ({:.3} s)",
                seconds(a),
                seconds(b),
                seconds(b - a)
            )?;
        }
        let compression: Vec<&str> = self
            .compression
            .iter()
            .map(|c| if c.is_empty() { "none" } else { c.as_str() })
            .collect();
        writeln!(
            f,
            "chunks:      {} ({})",
            self.chunks,
            compression.join(", ")
        )?;
        writeln!(f, "channels:")?;
        for c in &self.channels {
            writeln!(
                f,
                "  ({}) {:<28} {:>9} msgs  [{} : {} {}]",
                c.id, c.topic, c.messages, c.message_encoding, c.schema_encoding, c.schema_name
            )?;
        }
        writeln!(f, "metadata:")?;
        for m in &self.metadata {
            writeln!(f, "  {}:", m.name)?;
            for (k, v) in &m.values {
                writeln!(f, "    {k} = {v}")?;
            }
        }
        writeln!(f, "attachments:")?;
        for a in &self.attachments {
            writeln!(f, "  {} ({}, {} bytes)", a.name, a.media_type, a.bytes)?;
        }
        for p in &self.problems {
            writeln!(f, "{p}")?;
        }
        Ok(())
    }
}

/// Channels, counts, time span, metadata and attachments of an MCAP file. Works on unfinished
/// and damaged files too, listing what could be read; `problems` says what could not.
pub fn info(path: impl AsRef<Path>) -> Result<Info, RecordError> {
    let path = path.as_ref();
    let buf = read_file(path)?;
    let cat = Catalog::of(&buf);
    if cat.end.stopped_at == Some(0) {
        return Err(RecordError::Read {
            path: path.to_owned(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "not an MCAP file: no MCAP magic and no MCAP record in it",
            ),
        });
    }
    let channels = cat
        .channels
        .values()
        .map(|c| {
            let (schema_name, schema_encoding) = cat
                .schemas
                .get(&c.schema_id)
                .map(|(n, e, _)| (n.clone(), e.clone()))
                .unwrap_or_default();
            ChannelInfo {
                id: c.id,
                topic: c.topic.clone(),
                message_encoding: c.message_encoding.clone(),
                schema_name,
                schema_encoding,
                messages: cat.counts.get(&c.id).copied().unwrap_or(0),
                time_span: cat.times.get(&c.id).copied(),
            }
        })
        .collect();
    let (library, profile) = cat
        .header
        .as_ref()
        .map(|h| (h.library.clone(), h.profile.clone()))
        .unwrap_or_default();
    Ok(Info {
        path: path.to_owned(),
        bytes: buf.len() as u64,
        finished: cat.end.finished,
        library,
        profile,
        messages: cat.messages,
        time_span: cat.span(),
        channels,
        metadata: cat
            .metadata
            .iter()
            .map(|(_, m)| MetadataInfo {
                name: m.name.clone(),
                values: m.metadata.clone(),
            })
            .collect(),
        attachments: cat.attachments.iter().map(|(_, a)| a.clone()).collect(),
        chunks: cat.chunks.len(),
        compression: cat
            .chunks
            .iter()
            .filter_map(|c| c.header.as_ref().map(|h| h.compression.clone()))
            .collect(),
        problems: cat.problems.clone(),
    })
}

// ---------------------------------------------------------------------------------------------
// doctor

/// What `shaftcal mcap doctor` found.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Report {
    /// The file.
    pub path: PathBuf,
    /// Its size.
    pub bytes: u64,
    /// The footer and end magic are present.
    pub finished: bool,
    /// Messages read (in undamaged chunks).
    pub messages: u64,
    /// Chunks found.
    pub chunks: usize,
    /// Chunks that failed their CRC or could not be decoded.
    pub damaged_chunks: usize,
    /// Every finding, errors first.
    pub diagnostics: Vec<Diagnostic>,
}

impl Report {
    /// No errors (warnings allowed).
    pub fn is_healthy(&self) -> bool {
        self.errors().next().is_none()
    }

    /// The errors.
    pub fn errors(&self) -> impl Iterator<Item = &Diagnostic> {
        self.diagnostics
            .iter()
            .filter(|d| d.severity == Severity::Error)
    }

    /// The warnings.
    pub fn warnings(&self) -> impl Iterator<Item = &Diagnostic> {
        self.diagnostics
            .iter()
            .filter(|d| d.severity == Severity::Warning)
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for d in &self.diagnostics {
            writeln!(f, "{d}")?;
        }
        let errors = self.errors().count();
        let warnings = self.warnings().count();
        writeln!(
            f,
            "{}: {} messages in {} chunks ({} damaged), {}; {errors} errors, {warnings} warnings",
            self.path.display(),
            self.messages,
            self.chunks,
            self.damaged_chunks,
            if self.finished {
                "finished"
            } else {
                "unfinished"
            },
        )
    }
}

/// Checks the structure and every CRC of an MCAP file, the indexes and statistics against the
/// records, log-time order per channel, and that a `result` record ends the run.
pub fn doctor(path: impl AsRef<Path>) -> Result<Report, RecordError> {
    let path = path.as_ref();
    let buf = read_file(path)?;
    let cat = Catalog::of(&buf);
    let mut out = cat.problems.clone();
    let err = |kind, offset, message| Diagnostic::new(Severity::Error, kind, offset, message);
    let warn = |kind, offset, message| Diagnostic::new(Severity::Warning, kind, offset, message);

    if cat.header.is_none() && cat.end.stopped_at != Some(0) {
        out.push(err(Kind::Structure, None, "no Header record".into()));
    }
    for (id, (offset, n)) in &cat.unknown_channel {
        out.push(err(
            Kind::Structure,
            Some(*offset),
            format!("{n} messages on channel {id}, which is not defined before them"),
        ));
    }
    for (id, (offset, n)) in &cat.backwards {
        let topic = cat.channels.get(id).map_or("?", |c| c.topic.as_str());
        out.push(warn(
            Kind::Order,
            Some(*offset),
            format!("log time goes backwards {n} times on {topic}"),
        ));
    }
    for chunk in cat.chunks.iter().filter(|c| c.ok) {
        let Some(header) = &chunk.header else {
            continue;
        };
        if let Some((a, b)) = chunk.times
            && (header.message_start_time != a || header.message_end_time != b)
        {
            out.push(err(
                Kind::Index,
                Some(chunk.offset),
                format!(
                    "the chunk at byte {} claims log times {}..{}, its messages span {a}..{b}",
                    chunk.offset, header.message_start_time, header.message_end_time
                ),
            ));
        }
        // Writers that emit message indexes emit one per channel in the chunk.
        if !chunk.indexed.is_empty() && chunk.indexed != chunk.counts {
            out.push(err(
                Kind::Index,
                Some(chunk.offset),
                format!(
                    "the message index of the chunk at byte {} lists {:?} messages per channel, the chunk holds {:?}",
                    chunk.offset, chunk.indexed, chunk.counts
                ),
            ));
        }
    }
    if let Some(stats) = &cat.stats {
        let damaged = cat.chunks.iter().any(|c| !c.ok);
        // Counts from damaged chunks are unknown; comparing them would only repeat the damage.
        if !damaged {
            let mut compare = |what: &str, recorded: u64, found: u64| {
                if recorded != found {
                    out.push(err(
                        Kind::Index,
                        None,
                        format!("statistics record {recorded} {what}, the file holds {found}"),
                    ));
                }
            };
            compare("messages", stats.message_count, cat.messages);
            compare(
                "chunks",
                u64::from(stats.chunk_count),
                cat.chunks.len() as u64,
            );
            compare(
                "metadata records",
                u64::from(stats.metadata_count),
                cat.metadata.len() as u64,
            );
            compare(
                "attachments",
                u64::from(stats.attachment_count),
                cat.attachments.len() as u64,
            );
            compare(
                "channels",
                u64::from(stats.channel_count),
                cat.channels.len() as u64,
            );
            compare(
                "schemas",
                u64::from(stats.schema_count),
                cat.schemas.len() as u64,
            );
            let counts: BTreeMap<u16, u64> = cat
                .counts
                .iter()
                .filter(|(_, n)| **n > 0)
                .map(|(k, v)| (*k, *v))
                .collect();
            let recorded: BTreeMap<u16, u64> = stats
                .channel_message_counts
                .iter()
                .filter(|(_, n)| **n > 0)
                .map(|(k, v)| (*k, *v))
                .collect();
            if recorded != counts {
                out.push(err(
                    Kind::Index,
                    None,
                    format!(
                        "statistics record per-channel counts {recorded:?}, the file holds {counts:?}"
                    ),
                ));
            }
            if let Some((a, b)) = cat.span()
                && (stats.message_start_time != a || stats.message_end_time != b)
            {
                out.push(err(
                    Kind::Index,
                    None,
                    format!(
                        "statistics record log times {}..{}, the messages span {a}..{b}",
                        stats.message_start_time, stats.message_end_time
                    ),
                ));
            }
        }
    } else if cat.end.finished && cat.end.stopped_at.is_none() && !cat.summary_records.is_empty() {
        out.push(warn(
            Kind::Index,
            None,
            "the summary has no Statistics record".into(),
        ));
    }
    if cat.end.finished {
        let chunks: HashMap<u64, u64> = cat.chunks.iter().map(|c| (c.offset, c.length)).collect();
        for index in &cat.chunk_indexes {
            if chunks.get(&index.chunk_start_offset) != Some(&index.chunk_length) {
                out.push(err(
                    Kind::Index,
                    Some(index.chunk_start_offset),
                    format!(
                        "a chunk index points at byte {} ({} bytes), where no such chunk is",
                        index.chunk_start_offset, index.chunk_length
                    ),
                ));
            }
        }
        if !cat.chunk_indexes.is_empty() && cat.chunk_indexes.len() != cat.chunks.len() {
            out.push(err(
                Kind::Index,
                None,
                format!(
                    "{} chunk indexes for {} chunks",
                    cat.chunk_indexes.len(),
                    cat.chunks.len()
                ),
            ));
        }
        let metadata: HashMap<u64, &str> = cat
            .metadata
            .iter()
            .map(|(o, m)| (*o, m.name.as_str()))
            .collect();
        for index in &cat.metadata_indexes {
            if metadata.get(&index.offset) != Some(&index.name.as_str()) {
                out.push(err(
                    Kind::Index,
                    Some(index.offset),
                    format!(
                        "the metadata index of {} points at byte {}, where it is not",
                        index.name, index.offset
                    ),
                ));
            }
        }
        let attachments: HashMap<u64, &str> = cat
            .attachments
            .iter()
            .map(|(o, a)| (*o, a.name.as_str()))
            .collect();
        for index in &cat.attachment_indexes {
            if attachments.get(&index.offset) != Some(&index.name.as_str()) {
                out.push(err(
                    Kind::Index,
                    Some(index.offset),
                    format!(
                        "the attachment index of {} points at byte {}, where it is not",
                        index.name, index.offset
                    ),
                ));
            }
        }
        for so in &cat.summary_offsets {
            if cat.summary_records.get(&so.group_start) != Some(&so.group_opcode) {
                out.push(err(
                    Kind::Index,
                    Some(so.group_start),
                    format!(
                        "a summary offset points at byte {} for opcode {:#04x}, which is not there",
                        so.group_start, so.group_opcode
                    ),
                ));
            }
        }
    }
    let names: Vec<&str> = cat.metadata.iter().map(|(_, m)| m.name.as_str()).collect();
    match names.iter().rposition(|n| *n == "result") {
        None => out.push(warn(
            Kind::Content,
            None,
            "no `result` metadata record: the run did not end normally".into(),
        )),
        Some(i) if i + 1 != names.len() => out.push(warn(
            Kind::Content,
            None,
            "the `result` metadata record is not the last one".into(),
        )),
        Some(_) => {}
    }
    out.sort_by_key(|d| d.severity);
    Ok(Report {
        path: path.to_owned(),
        bytes: buf.len() as u64,
        finished: cat.end.finished,
        messages: cat.messages,
        chunks: cat.chunks.len(),
        damaged_chunks: cat.chunks.iter().filter(|c| !c.ok).count(),
        diagnostics: out,
    })
}

// ---------------------------------------------------------------------------------------------
// recover

/// What `shaftcal mcap recover` did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RecoverReport {
    /// The damaged file.
    pub input: PathBuf,
    /// The valid file written.
    pub output: PathBuf,
    /// Messages copied.
    pub messages_recovered: u64,
    /// Metadata records copied.
    pub metadata_recovered: u64,
    /// Attachments copied.
    pub attachments_recovered: u64,
    /// Channels in the output.
    pub channels: usize,
    /// Messages known to be lost: counted from the message indexes of damaged chunks, the
    /// statistics of a finished file, and messages whose channel definition was lost.
    pub messages_lost_known: u64,
    /// Some of the lost data (an unfinished chunk, a cut tail, a damaged chunk without an
    /// index) held an unknown number of messages.
    pub lost_count_unknown: bool,
    /// Bytes of the input that could not be used.
    pub bytes_lost: u64,
    /// Log time of the last message recovered, ns.
    pub last_recovered_log_time: Option<u64>,
    /// The input had its footer.
    pub input_finished: bool,
    /// What was wrong with the input.
    pub damage: Vec<Diagnostic>,
}

impl RecoverReport {
    /// Nothing was lost: the input was complete and undamaged.
    pub fn is_lossless(&self) -> bool {
        self.bytes_lost == 0 && self.messages_lost_known == 0 && !self.lost_count_unknown
    }
}

impl fmt::Display for RecoverReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for d in &self.damage {
            writeln!(f, "{d}")?;
        }
        writeln!(
            f,
            "wrote {}: {} messages, {} metadata records, {} attachments, {} channels",
            self.output.display(),
            self.messages_recovered,
            self.metadata_recovered,
            self.attachments_recovered,
            self.channels
        )?;
        if self.is_lossless() {
            if self.input_finished {
                writeln!(f, "nothing lost")
            } else {
                writeln!(
                    f,
                    "nothing lost of what reached the disk (the recording was unfinished: anything logged after its last flush never got there)"
                )
            }
        } else {
            let messages = match (self.messages_lost_known, self.lost_count_unknown) {
                (n, false) => format!("{n} messages"),
                (0, true) => "an unknown number of messages".into(),
                (n, true) => format!("at least {n} messages"),
            };
            writeln!(f, "lost: {} bytes, {messages}", self.bytes_lost)
        }
    }
}

struct Sink<'c, W: std::io::Write + std::io::Seek> {
    writer: mcap::Writer<W>,
    catalog: &'c Catalog,
    schemas: BTreeSet<u16>,
    channels: BTreeSet<u16>,
    messages: u64,
    metadata: u64,
    attachments: u64,
    orphans: u64,
    last_time: Option<u64>,
    error: Option<mcap::McapError>,
}

impl<W: std::io::Write + std::io::Seek> Sink<'_, W> {
    fn ensure_schema(&mut self, id: u16) -> Result<bool, mcap::McapError> {
        if id == 0 || self.schemas.contains(&id) {
            return Ok(true);
        }
        let Some((name, encoding, data)) = self.catalog.schemas.get(&id) else {
            return Ok(false);
        };
        self.writer.add_schema_with_id(id, name, encoding, data)?;
        self.schemas.insert(id);
        Ok(true)
    }

    fn ensure_channel(&mut self, id: u16) -> Result<bool, mcap::McapError> {
        if self.channels.contains(&id) {
            return Ok(true);
        }
        // Definitions come from the data section or, if that copy was in a damaged chunk,
        // from the summary of a finished file.
        let Some(c) = self.catalog.channels.get(&id) else {
            return Ok(false);
        };
        if !self.ensure_schema(c.schema_id)? {
            return Ok(false);
        }
        self.writer.add_channel_with_id(
            id,
            c.schema_id,
            &c.topic,
            &c.message_encoding,
            &c.metadata,
        )?;
        self.channels.insert(id);
        Ok(true)
    }

    fn copy(&mut self, record: Record<'_>) -> Result<(), mcap::McapError> {
        match record {
            Record::Schema { header, .. } => {
                self.ensure_schema(header.id)?;
            }
            Record::Channel(c) => {
                self.ensure_channel(c.id)?;
            }
            Record::Message { header, data } => {
                if self.ensure_channel(header.channel_id)? {
                    self.writer.write_to_known_channel(&header, &data)?;
                    self.messages += 1;
                    self.last_time = Some(
                        self.last_time
                            .map_or(header.log_time, |t| t.max(header.log_time)),
                    );
                } else {
                    self.orphans += 1;
                }
            }
            Record::Metadata(m) => {
                self.writer.write_metadata(&m)?;
                self.metadata += 1;
            }
            Record::Attachment { header, data, .. } => {
                self.writer.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
                self.attachments += 1;
            }
            _ => {}
        }
        Ok(())
    }
}

impl<W: std::io::Write + std::io::Seek> Visitor for Sink<'_, W> {
    fn record(&mut self, loc: Loc, record: Record<'_>) {
        if loc.in_summary || self.error.is_some() {
            return;
        }
        if let Err(e) = self.copy(record) {
            self.error = Some(e);
        }
    }

    // The catalog pass has already collected the problems.
    fn problem(&mut self, _: Diagnostic) {}
}

/// Writes to `output` a valid, finished MCAP file with every intact message, metadata record
/// and attachment of `input` (truncated, unfinished or damaged), in their original order and
/// with their original channel ids, and says what was lost. `output` is written as
/// `output.part` and renamed when complete.
pub fn recover(
    input: impl AsRef<Path>,
    output: impl AsRef<Path>,
) -> Result<RecoverReport, RecordError> {
    let input = input.as_ref();
    let output = output.as_ref();
    let buf = read_file(input)?;
    if output.exists() && std::fs::canonicalize(output).ok() == std::fs::canonicalize(input).ok() {
        return Err(RecordError::Create {
            path: output.to_owned(),
            source: std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "recover would overwrite its input",
            ),
        });
    }
    let part = part_path(output);
    let create_error = |source| RecordError::Create {
        path: part.clone(),
        source,
    };
    let file = std::fs::File::create(&part).map_err(create_error)?;
    let (file, mut report) = recover_into(&buf, std::io::BufWriter::new(file))?;
    let file = file
        .into_inner()
        .map_err(|e| RecordError::Write(e.into_error()))?;
    file.sync_all().map_err(RecordError::Write)?;
    drop(file);
    std::fs::rename(&part, output).map_err(RecordError::Write)?;
    report.input = input.to_owned();
    report.output = output.to_owned();
    Ok(report)
}

/// [`recover`] in memory: the recovered file's bytes and the report (without paths).
pub fn recover_bytes(buf: &[u8]) -> Result<(Vec<u8>, RecoverReport), RecordError> {
    let (cursor, report) = recover_into(buf, std::io::Cursor::new(Vec::new()))?;
    Ok((cursor.into_inner(), report))
}

fn recover_into<W: std::io::Write + std::io::Seek>(
    buf: &[u8],
    out: W,
) -> Result<(W, RecoverReport), RecordError> {
    let catalog = Catalog::of(buf);
    let writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(256 * 1024))
        .profile(
            catalog
                .header
                .as_ref()
                .map_or(String::new(), |h| h.profile.clone()),
        )
        .create(out)?;
    let mut sink = Sink {
        writer,
        catalog: &catalog,
        schemas: BTreeSet::new(),
        channels: BTreeSet::new(),
        messages: 0,
        metadata: 0,
        attachments: 0,
        orphans: 0,
        last_time: None,
        error: None,
    };
    scan(buf, &mut sink);
    if let Some(e) = sink.error.take() {
        return Err(e.into());
    }
    let summary = sink.writer.finish()?;
    let channels = summary.channels.len();
    let out = sink.writer.into_inner();
    let damaged: Vec<&ChunkSeen> = catalog.chunks.iter().filter(|c| !c.ok).collect();
    // Every byte not in a record that passed its checks (nor a magic) is lost.
    let bytes_lost = buf.len() as u64 - catalog.end.used_bytes.min(buf.len() as u64);
    let mut lost_count_unknown =
        damaged.iter().any(|c| c.indexed.is_empty()) || !catalog.end.skipped.is_empty();
    let messages_lost_known: u64 =
        damaged.iter().flat_map(|c| c.indexed.values()).sum::<u64>() + sink.orphans;
    let mut messages_lost_known = messages_lost_known;
    if let Some(stopped) = catalog.end.stopped_at {
        lost_count_unknown |= buf.len() as u64 > stopped;
    }
    if catalog.problems.iter().any(|d| d.kind == Kind::Structure) {
        // A record that could not be parsed may have been a message.
        lost_count_unknown = true;
    }
    if let Some(stats) = &catalog.stats
        && catalog.end.finished
    {
        // A finished file knows its total: the exact loss.
        messages_lost_known = stats.message_count.saturating_sub(sink.messages);
        lost_count_unknown = false;
    }
    let report = RecoverReport {
        input: PathBuf::new(),
        output: PathBuf::new(),
        messages_recovered: sink.messages,
        metadata_recovered: sink.metadata,
        attachments_recovered: sink.attachments,
        channels,
        messages_lost_known,
        lost_count_unknown,
        bytes_lost,
        last_recovered_log_time: sink.last_time,
        input_finished: catalog.end.finished,
        damage: catalog.problems.clone(),
    };
    Ok((out, report))
}

// ---------------------------------------------------------------------------------------------
// Reading messages back

/// A recorded message with its times.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecordedMessage<T = serde_json::Value> {
    /// The channel's sequence number.
    pub sequence: u32,
    /// Log time, ns since the Unix epoch.
    pub log_time: u64,
    /// Publish time, ns (the device's time where it had one).
    pub publish_time: u64,
    /// The payload.
    pub payload: T,
}

struct Collector<'t> {
    topic: &'t str,
    ids: BTreeSet<u16>,
    found_topic: bool,
    raw: Vec<(MessageHeader, Vec<u8>)>,
    problems: Vec<Diagnostic>,
}

impl Visitor for Collector<'_> {
    fn record(&mut self, _: Loc, record: Record<'_>) {
        match record {
            Record::Channel(c) if c.topic == self.topic => {
                self.found_topic = true;
                self.ids.insert(c.id);
            }
            Record::Message { header, data } if self.ids.contains(&header.channel_id) => {
                self.raw.push((header, data.into_owned()));
            }
            _ => {}
        }
    }

    fn problem(&mut self, diagnostic: Diagnostic) {
        self.problems.push(diagnostic);
    }
}

/// Every message on `topic`, in file order, as JSON values. The file must be finished and
/// undamaged (every CRC is checked); otherwise this fails with [`RecordError::Damaged`] and
/// the file should go through [`recover`] first.
pub fn read_messages(
    path: impl AsRef<Path>,
    topic: &str,
) -> Result<Vec<RecordedMessage>, RecordError> {
    read_typed(path, topic)
}

/// Every message on `topic`, decoded as `T` (e.g. a payload type of
/// [`messages`](super::messages); the recorder's stamp field is ignored). Same conditions as
/// [`read_messages`].
pub fn read_typed<T: DeserializeOwned>(
    path: impl AsRef<Path>,
    topic: &str,
) -> Result<Vec<RecordedMessage<T>>, RecordError> {
    let path = path.as_ref();
    let buf = read_file(path)?;
    let mut collector = Collector {
        topic,
        ids: BTreeSet::new(),
        found_topic: false,
        raw: Vec::new(),
        problems: Vec::new(),
    };
    scan(&buf, &mut collector);
    if let Some(first) = collector.problems.first() {
        let more = match collector.problems.len() - 1 {
            0 => String::new(),
            n => format!(" and {n} more problems"),
        };
        return Err(RecordError::Damaged {
            path: path.to_owned(),
            first: first.message.clone(),
            more,
        });
    }
    if !collector.found_topic {
        return Err(RecordError::NoSuchTopic {
            path: path.to_owned(),
            topic: topic.to_owned(),
        });
    }
    collector
        .raw
        .into_iter()
        .map(|(header, data)| {
            let payload = serde_json::from_slice(&data).map_err(|source| RecordError::Decode {
                topic: topic.to_owned(),
                sequence: header.sequence,
                source,
            })?;
            Ok(RecordedMessage {
                sequence: header.sequence,
                log_time: header.log_time,
                publish_time: header.publish_time,
                payload,
            })
        })
        .collect()
}

struct AttachmentFinder<'n> {
    name: &'n str,
    found: Option<Vec<u8>>,
}

impl Visitor for AttachmentFinder<'_> {
    fn record(&mut self, _: Loc, record: Record<'_>) {
        if let Record::Attachment { header, data, .. } = record
            && header.name == self.name
        {
            self.found = Some(data.into_owned());
        }
    }

    // An intact attachment is found past damage elsewhere; `doctor` reports the damage.
    fn problem(&mut self, _: Diagnostic) {}
}

/// The contents of the attachment `name` (the last one of that name), e.g. the configuration
/// file. Its CRC is checked; `None` if there is no such attachment. Works on damaged files too
/// (see [`doctor`] for their state).
pub fn read_attachment(path: impl AsRef<Path>, name: &str) -> Result<Option<Vec<u8>>, RecordError> {
    let buf = read_file(path.as_ref())?;
    let mut finder = AttachmentFinder { name, found: None };
    scan(&buf, &mut finder);
    Ok(finder.found)
}
