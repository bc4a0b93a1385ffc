//! A tolerant, validating linear scan of a whole MCAP file held in memory.
//!
//! Unlike the crate's readers this scan knows the file offset of everything it finds, checks
//! every CRC (chunks before any of their records are handed out, the data section, the summary
//! section, attachments), and goes on past a damaged chunk or record whose length field is
//! intact, so that `doctor` can list every problem and `recover` can keep what follows. Where the
//! framing itself is lost (a damaged length, a damaged start magic, garbage) it resynchronises:
//! it looks for the next place where a record with a known opcode, a length that fits and a body
//! that parses is followed by another such record, trying first the chunk, metadata and
//! attachment offsets of the summary when the footer and summary are intact. A chunk that repeats
//! an earlier one byte for byte is reported and its records are not delivered twice.
//!
//! Layout (MCAP spec): `Magic Header Data… DataEnd [Summary…] [SummaryOffset…] Footer Magic`;
//! every record is `opcode: u8, length: u64 LE, body[length]`.

use std::collections::HashMap;
use std::fmt;

use mcap::records::{ChunkHeader, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use serde::Serialize;

/// How bad a diagnostic is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// The file is damaged, unfinished or inconsistent.
    Error,
    /// Legal but suspicious (e.g. log times going backwards, no result record).
    Warning,
}

/// What a diagnostic is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Kind {
    /// The start or end magic is missing.
    Magic,
    /// The file ends early (an unfinished recording, or cut).
    Truncated,
    /// A chunk, data section, summary or attachment CRC does not match.
    Crc,
    /// A record is malformed or out of place.
    Structure,
    /// An index or the statistics disagree with the records.
    Index,
    /// Log times go backwards on a channel.
    Order,
    /// Records this project expects are missing or out of place.
    Content,
    /// A chunk that repeats an earlier one byte for byte (its records are used once).
    Duplicate,
}

/// One finding of [`doctor`], or a reason why a scan stopped.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Diagnostic {
    /// Error or warning.
    pub severity: Severity,
    /// The category.
    pub kind: Kind,
    /// The file offset it concerns, if one.
    pub offset: Option<u64>,
    /// What is wrong, for people.
    pub message: String,
}

impl Diagnostic {
    pub(crate) fn new(
        severity: Severity,
        kind: Kind,
        offset: Option<u64>,
        message: String,
    ) -> Self {
        Self {
            severity,
            kind,
            offset,
            message,
        }
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let severity = match self.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        write!(f, "{severity}: {}", self.message)?;
        if let Some(offset) = self.offset
            && !self.message.contains("byte")
        {
            write!(f, " (at byte {offset})")?;
        }
        Ok(())
    }
}

/// Where a record was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Loc {
    /// The file offset of the record, or of its chunk for records inside a chunk.
    pub offset: u64,
    /// The record is inside the chunk at `offset`.
    pub in_chunk: bool,
    /// The record comes after DataEnd.
    pub in_summary: bool,
}

/// What the scan reports to its user.
pub(crate) trait Visitor {
    /// A record that passed its checks (inner chunk records only once the whole chunk has).
    fn record(&mut self, loc: Loc, record: Record<'_>);
    /// A problem found by the scan itself.
    fn problem(&mut self, diagnostic: Diagnostic);
    /// A chunk whose records were all delivered (`ok`) or none of them (damaged).
    fn chunk(&mut self, _offset: u64, _length: u64, _header: Option<&ChunkHeader>, _ok: bool) {}
}

/// How the scan ended.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct End {
    /// Footer and end magic found.
    pub finished: bool,
    /// The offset where the scan had to stop early (truncation or no record found after a
    /// damage), if any.
    pub stopped_at: Option<u64>,
    /// Bytes of the file that belong to records that passed their checks (duplicates included)
    /// and to the magics: the rest could not be used.
    pub used_bytes: u64,
    /// Byte ranges skipped to resynchronise after a damage (offset, length).
    pub skipped: Vec<(u64, u64)>,
}

const MAGIC: &[u8] = mcap::MAGIC;

/// The largest chunk (compressed or not) accepted; writers use 1 MiB by default, ours 256 KiB.
const CHUNK_LIMIT: usize = 1 << 30;

/// Why untrusted bytes did not parse.
#[derive(Debug)]
enum ParseFailure {
    Mcap(mcap::McapError),
    /// The mcap crate panicked on them (e.g. a capacity overflow on a damaged length).
    Panicked,
    /// A length-prefixed field declares more bytes than its record holds.
    LengthPastRecord,
    /// A record inside an uncompressed chunk runs past the chunk's records.
    RecordPastChunk,
    /// A chunk declares more uncompressed bytes than its compressed bytes can hold.
    UncompressedPastBound {
        /// The declared uncompressed size.
        declared: u64,
        /// The most the compressed bytes can decompress to.
        bound: u64,
    },
}

impl std::fmt::Display for ParseFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Mcap(e) => e.fmt(f),
            Self::Panicked => f.write_str("damaged beyond parsing"),
            Self::LengthPastRecord => {
                f.write_str("a length field declares more bytes than the record holds")
            }
            Self::RecordPastChunk => {
                f.write_str("a record inside it runs past the chunk's records: a length is damaged")
            }
            Self::UncompressedPastBound { declared, bound } => write!(
                f,
                "it declares {declared} bytes uncompressed, more than its compressed bytes can hold ({bound} at most): its header is damaged"
            ),
        }
    }
}

impl From<mcap::McapError> for ParseFailure {
    fn from(e: mcap::McapError) -> Self {
        Self::Mcap(e)
    }
}

/// Runs a parse of untrusted bytes, turning a panic inside the mcap crate into an error.
fn guarded<T>(f: impl FnOnce() -> Result<T, ParseFailure>) -> Result<T, ParseFailure> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or(Err(ParseFailure::Panicked))
}

fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, ParseFailure> {
    if !lengths_fit(opcode, body) {
        return Err(ParseFailure::LengthPastRecord);
    }
    guarded(|| Ok(mcap::parse_record(opcode, body)?))
}

/// One field of a record's layout (MCAP specification, "Records").
#[derive(Clone, Copy)]
enum Field {
    /// So many bytes of fixed-size fields.
    Fixed(usize),
    /// A string: u32 length, bytes.
    Str,
    /// A map of strings to strings: u32 byte length, then (string, string) pairs.
    StrMap,
    /// A map or array of fixed-size entries, or bytes: u32 byte length, bytes.
    Bytes32,
    /// Bytes with a u64 length.
    Bytes64,
}

/// The fields of a record of `opcode`, for the opcodes whose body is nothing but fields (not a
/// message: its data is the rest of the record).
fn layout(opcode: u8) -> Option<&'static [Field]> {
    use Field::*;
    Some(match opcode {
        op::HEADER => &[Str, Str],
        op::FOOTER => &[Fixed(20)],
        op::SCHEMA => &[Fixed(2), Str, Str, Bytes32],
        op::CHANNEL => &[Fixed(4), Str, Str, StrMap],
        op::CHUNK => &[Fixed(28), Str, Bytes64],
        op::MESSAGE_INDEX => &[Fixed(2), Bytes32],
        op::CHUNK_INDEX => &[Fixed(32), Bytes32, Fixed(8), Str, Fixed(16)],
        op::ATTACHMENT => &[Fixed(16), Str, Str, Bytes64, Fixed(4)],
        op::ATTACHMENT_INDEX => &[Fixed(40), Str, Str],
        op::STATISTICS => &[Fixed(42), Bytes32],
        op::METADATA => &[Str, StrMap],
        op::METADATA_INDEX => &[Fixed(16), Str],
        op::SUMMARY_OFFSET => &[Fixed(17)],
        op::DATA_END => &[Fixed(4)],
        _ => return None,
    })
}

/// What of `body` follows the fields of `layout`, if every field lies within it.
fn after_fields<'b>(layout: &[Field], body: &'b [u8]) -> Option<&'b [u8]> {
    layout.iter().try_fold(body, |rest, &f| take(rest, f))
}

/// Whether every length-prefixed field of the record `body` lies within it. The mcap crate
/// reserves a string's declared length before reading it, so a flipped length byte in a damaged
/// file would otherwise make it allocate gigabytes (a fuzzing find,
/// tests/data/fuzz-regressions/mcap_recover/). Records of other opcodes are not checked.
fn lengths_fit(opcode: u8, body: &[u8]) -> bool {
    layout(opcode).is_none_or(|l| after_fields(l, body).is_some())
}

/// Whether the fields of the record `body` fill it exactly, as every record this crate and the
/// mcap crate write does. A record found by resynchronising must: a byte of compressed data
/// that happens to read as, say, a summary offset (17 bytes of fields) with a length of 90 kB
/// would otherwise swallow the chunks that follow it (a damage campaign find).
fn fields_fill(opcode: u8, body: &[u8]) -> bool {
    layout(opcode).is_none_or(|l| after_fields(l, body).is_some_and(<[u8]>::is_empty))
}

/// `buf` after one `field`, if the field fits in it.
fn take(buf: &[u8], field: Field) -> Option<&[u8]> {
    let prefixed = |width: usize| -> Option<(&[u8], &[u8])> {
        let (len, rest) = buf.split_at_checked(width)?;
        let mut n = [0u8; 8];
        n[..width].copy_from_slice(len);
        rest.split_at_checked(usize::try_from(u64::from_le_bytes(n)).ok()?)
    };
    match field {
        Field::Fixed(n) => buf.get(n..),
        Field::Str | Field::Bytes32 => prefixed(4).map(|(_, rest)| rest),
        Field::Bytes64 => prefixed(8).map(|(_, rest)| rest),
        Field::StrMap => {
            let (mut map, rest) = prefixed(4)?;
            while !map.is_empty() {
                map = take(take(map, Field::Str)?, Field::Str)?;
            }
            Some(rest)
        }
    }
}
const RECORD_PREFIX: usize = 1 + 8;

fn diag(kind: Kind, offset: u64, message: String) -> Diagnostic {
    Diagnostic {
        severity: Severity::Error,
        kind,
        offset: Some(offset),
        message,
    }
}

fn opcode_name(opcode: u8) -> String {
    match opcode {
        op::HEADER => "Header".into(),
        op::FOOTER => "Footer".into(),
        op::SCHEMA => "Schema".into(),
        op::CHANNEL => "Channel".into(),
        op::MESSAGE => "Message".into(),
        op::CHUNK => "Chunk".into(),
        op::MESSAGE_INDEX => "MessageIndex".into(),
        op::CHUNK_INDEX => "ChunkIndex".into(),
        op::ATTACHMENT => "Attachment".into(),
        op::ATTACHMENT_INDEX => "AttachmentIndex".into(),
        op::STATISTICS => "Statistics".into(),
        op::METADATA => "Metadata".into(),
        op::METADATA_INDEX => "MetadataIndex".into(),
        op::SUMMARY_OFFSET => "SummaryOffset".into(),
        op::DATA_END => "DataEnd".into(),
        other => format!("opcode {other:#04x}"),
    }
}

fn kind_of(error: &ParseFailure) -> Kind {
    use mcap::McapError as E;
    match error {
        ParseFailure::Mcap(
            E::BadChunkCrc { .. }
            | E::BadDataCrc { .. }
            | E::BadSummaryCrc { .. }
            | E::BadAttachmentCrc { .. },
        ) => Kind::Crc,
        _ => Kind::Structure,
    }
}

/// Known top-level opcodes (MCAP spec 0x01 … 0x0F).
fn known(opcode: u8) -> bool {
    (op::HEADER..=op::DATA_END).contains(&opcode)
}

/// Opcodes a record may have: the spec's and the user range 0x80 … 0xFF.
fn legal(opcode: u8) -> bool {
    known(opcode) || opcode >= 0x80
}

/// The record at `pos` has a known opcode and a length that fits in `buf`: its end.
fn framed(buf: &[u8], pos: usize) -> Option<usize> {
    let prefix = buf.get(pos..pos.checked_add(RECORD_PREFIX)?)?;
    if !known(prefix[0]) {
        return None;
    }
    let rlen = u64::from_le_bytes(prefix[1..].try_into().ok()?);
    let available = (buf.len() - pos - RECORD_PREFIX) as u64;
    (rlen <= available).then(|| pos + RECORD_PREFIX + rlen as usize)
}

/// A record plausibly starts at `pos`: framed, its body parses (a chunk's header), and it is
/// followed by another framed record, the end magic, or the end of the file.
fn plausible(buf: &[u8], pos: usize) -> bool {
    let Some(end) = framed(buf, pos) else {
        return false;
    };
    let follows = end == buf.len()
        || framed(buf, end).is_some()
        || buf.get(end..).is_some_and(|t| t.starts_with(MAGIC));
    let body = &buf[pos + RECORD_PREFIX..end];
    follows && fields_fill(buf[pos], body) && parse(buf[pos], body).is_ok()
}

/// Offsets the summary of `buf` lists (chunks, metadata, attachments), if its footer and summary
/// can be read; sorted, for resynchronising after a damage.
fn summary_hints(buf: &[u8]) -> Vec<u64> {
    const FOOTER: usize = RECORD_PREFIX + 20;
    let mut hints = Vec::new();
    let Some(footer_pos) = buf.len().checked_sub(MAGIC.len() + FOOTER) else {
        return hints;
    };
    if !buf.ends_with(MAGIC) || buf[footer_pos] != op::FOOTER {
        return hints;
    }
    let Ok(Record::Footer(footer)) = parse(op::FOOTER, &buf[footer_pos + RECORD_PREFIX..][..20])
    else {
        return hints;
    };
    let Ok(mut pos) = usize::try_from(footer.summary_start) else {
        return hints;
    };
    if pos == 0 || pos >= footer_pos {
        return hints;
    }
    while let Some(end) = framed(buf, pos).filter(|&e| e <= footer_pos) {
        match parse(buf[pos], &buf[pos + RECORD_PREFIX..end]) {
            Ok(Record::ChunkIndex(c)) => hints.push(c.chunk_start_offset),
            Ok(Record::MetadataIndex(m)) => hints.push(m.offset),
            Ok(Record::AttachmentIndex(a)) => hints.push(a.offset),
            Ok(_) => {}
            Err(_) => break,
        }
        pos = end;
    }
    hints.sort_unstable();
    hints.dedup();
    hints
}

/// The next plausible record start at or after `from`: the first summary hint that checks out,
/// or an earlier plausible position found byte by byte whose record ends by that hint (a record
/// that would run over a record the summary lists is not one).
fn resync(buf: &[u8], from: usize, hints: &[u64]) -> Option<usize> {
    let hinted = hints
        .iter()
        .filter_map(|&h| usize::try_from(h).ok())
        .filter(|&h| h >= from)
        .find(|&h| plausible(buf, h));
    let limit = hinted.unwrap_or(buf.len());
    (from..limit)
        .find(|&p| plausible(buf, p) && framed(buf, p).is_some_and(|end| end <= limit))
        .or(hinted)
}

/// The end of the chunk record at `pos` as its header gives it (its fields and compressed size),
/// when that differs from `end` (its length field) and a record or the end follows there.
fn chunk_extent(buf: &[u8], pos: usize, end: usize) -> Option<usize> {
    let body = &buf[pos + RECORD_PREFIX..];
    // start time, end time, uncompressed size, uncompressed CRC, compression (u32 + string),
    // compressed size, records.
    let clen = u32::from_le_bytes(body.get(28..32)?.try_into().ok()?) as usize;
    let at = 32usize.checked_add(clen)?;
    let size = u64::from_le_bytes(body.get(at..at + 8)?.try_into().ok()?);
    let exact = (pos + RECORD_PREFIX)
        .checked_add(at + 8)?
        .checked_add(usize::try_from(size).ok()?)?;
    if exact == end || exact > buf.len() {
        return None;
    }
    let follows = exact == buf.len() || framed(buf, exact).is_some();
    follows.then_some(exact)
}

/// Scans `buf` (a whole file) and reports to `visitor`.
pub(crate) fn scan(buf: &[u8], visitor: &mut impl Visitor) -> End {
    let mut end_state = End::default();
    let hints = summary_hints(buf);
    let mut data_crc = crc32fast::Hasher::new();
    // After a resynchronisation the data CRC cannot match; the damage is already reported.
    let mut data_crc_valid = true;
    let mut pos = MAGIC.len();
    if buf.starts_with(MAGIC) {
        data_crc.update(&buf[..MAGIC.len()]);
        end_state.used_bytes += MAGIC.len() as u64;
    } else {
        data_crc_valid = false;
        let found = if plausible(buf, MAGIC.len()) {
            Some(MAGIC.len())
        } else {
            resync(buf, 0, &hints)
        };
        visitor.problem(diag(
            Kind::Magic,
            0,
            match found {
                Some(_) => "the file does not start with the MCAP magic (damaged): reading the records after it".into(),
                None => "the file does not start with the MCAP magic and holds no MCAP record: it is not an MCAP file".into(),
            },
        ));
        match found {
            Some(p) => {
                if p > MAGIC.len() {
                    end_state.skipped.push((0, p as u64));
                }
                pos = p;
            }
            None => {
                end_state.stopped_at = Some(0);
                return end_state;
            }
        }
    }
    // Set at DataEnd: the start of the summary section and its running CRC.
    let mut summary: Option<(usize, crc32fast::Hasher)> = None;
    let mut first = true;
    // Chunks seen, by (length, CRC of the whole record): the offset of the first copy.
    let mut chunks_seen: HashMap<(usize, u32), usize> = HashMap::new();
    // Message indexes that follow a dropped duplicate chunk are dropped with it.
    let mut after_duplicate = false;
    // Set after a Chunk, while its MessageIndex records follow: no writer puts a Message there,
    // and one there is a damaged record (a MessageIndex opcode 0x07 with bit 1 flipped reads as a
    // Message, 0x05, whose fields are the index's entries), never a recorded message.
    let mut among_indexes_of: Option<usize> = None;
    loop {
        if pos == buf.len() {
            visitor.problem(diag(
                Kind::Truncated,
                pos as u64,
                format!(
                    "the file ends at byte {pos} without a footer: an unfinished recording{}",
                    if summary.is_none() {
                        " (no DataEnd either)"
                    } else {
                        ""
                    }
                ),
            ));
            end_state.stopped_at = Some(pos as u64);
            return end_state;
        }
        if buf.len() - pos < RECORD_PREFIX {
            visitor.problem(diag(
                Kind::Truncated,
                pos as u64,
                format!(
                    "the file ends in the middle of a record header at byte {pos} ({} bytes lost)",
                    buf.len() - pos
                ),
            ));
            end_state.stopped_at = Some(pos as u64);
            return end_state;
        }
        let opcode = buf[pos];
        let mut rlen = u64::from_le_bytes(buf[pos + 1..pos + RECORD_PREFIX].try_into().unwrap());
        let body_start = pos + RECORD_PREFIX;
        let available = (buf.len() - body_start) as u64;
        if opcode == op::CHUNK
            && rlen > available
            && rlen != u64::MAX
            && let Some(exact) = chunk_extent(buf, pos, usize::MAX)
        {
            visitor.problem(diag(
                Kind::Structure,
                pos as u64,
                format!(
                    "the chunk at byte {pos} declares {rlen} bytes, more than the file holds; its header's {} bytes are used",
                    exact - body_start
                ),
            ));
            data_crc_valid = false;
            rlen = (exact - body_start) as u64;
        }
        if rlen > available || !legal(opcode) {
            let unfinished = opcode == op::CHUNK && rlen == u64::MAX;
            let message = if unfinished {
                format!(
                    "unfinished chunk at byte {pos}: the writer stopped before closing it; its {} bytes to the end of the file are lost",
                    buf.len() - pos
                )
            } else if !legal(opcode) {
                format!("invalid opcode {opcode:#04x} at byte {pos}: the framing is damaged")
            } else {
                format!(
                    "{} record at byte {pos} declares {rlen} bytes but only {available} remain: the file is truncated or the length is damaged",
                    opcode_name(opcode)
                )
            };
            let kind = if legal(opcode) {
                Kind::Truncated
            } else {
                Kind::Structure
            };
            if opcode == op::CHUNK {
                // A chunk whose extent is unknown: its message indexes, if found, count its loss.
                visitor.chunk(pos as u64, 0, None, false);
            }
            match (!unfinished)
                .then(|| resync(buf, pos + 1, &hints))
                .flatten()
            {
                Some(next) => {
                    visitor.problem(diag(
                        if kind == Kind::Truncated {
                            Kind::Structure
                        } else {
                            kind
                        },
                        pos as u64,
                        format!(
                            "{message}; resynchronised at byte {next} ({} bytes skipped)",
                            next - pos
                        ),
                    ));
                    end_state.skipped.push((pos as u64, (next - pos) as u64));
                    data_crc_valid = false;
                    after_duplicate = false;
                    pos = next;
                    continue;
                }
                None => {
                    visitor.problem(diag(kind, pos as u64, message));
                    end_state.stopped_at = Some(pos as u64);
                    return end_state;
                }
            }
        }
        let mut end = body_start + rlen as usize;
        if opcode == op::CHUNK
            && let Some(exact) = chunk_extent(buf, pos, end)
            && exact != end
        {
            visitor.problem(diag(
                Kind::Structure,
                pos as u64,
                format!(
                    "the chunk at byte {pos} declares {rlen} bytes, its header {} bytes: the length is damaged, the header's is used",
                    exact - body_start
                ),
            ));
            data_crc_valid = false;
            end = exact;
        }
        let body = &buf[body_start..end];
        let loc = Loc {
            offset: pos as u64,
            in_chunk: false,
            in_summary: summary.is_some(),
        };
        if first {
            first = false;
            if opcode != op::HEADER {
                visitor.problem(diag(
                    Kind::Structure,
                    pos as u64,
                    format!("the first record is {}, not a Header", opcode_name(opcode)),
                ));
            }
        }
        if opcode != op::MESSAGE_INDEX {
            after_duplicate = false;
        }
        let indexes_of = among_indexes_of.take();
        if opcode == op::MESSAGE_INDEX {
            among_indexes_of = indexes_of;
        }
        let mut verified = true;
        match opcode {
            op::DATA_END => {
                let calculated = data_crc.clone().finalize();
                if summary.is_some() {
                    visitor.problem(diag(
                        Kind::Structure,
                        pos as u64,
                        "a second DataEnd record".into(),
                    ));
                }
                match parse(opcode, body) {
                    Ok(Record::DataEnd(d)) => {
                        if data_crc_valid
                            && d.data_section_crc != 0
                            && d.data_section_crc != calculated
                        {
                            visitor.problem(diag(
                                Kind::Crc,
                                pos as u64,
                                format!(
                                    "data section CRC mismatch: recorded {:08x}, computed {calculated:08x}",
                                    d.data_section_crc
                                ),
                            ));
                        }
                        visitor.record(loc, Record::DataEnd(d));
                    }
                    Ok(_) | Err(_) => {
                        verified = false;
                        visitor.problem(diag(
                            Kind::Structure,
                            pos as u64,
                            "a DataEnd record that cannot be parsed".into(),
                        ))
                    }
                }
                summary = Some((end, crc32fast::Hasher::new()));
            }
            op::FOOTER => {
                let (summary_start, hasher) = match summary.take() {
                    Some(s) => (s.0, Some(s.1)),
                    None => {
                        visitor.problem(diag(
                            Kind::Structure,
                            pos as u64,
                            "a Footer without a DataEnd record before it".into(),
                        ));
                        (pos, None)
                    }
                };
                match parse(opcode, body) {
                    Ok(Record::Footer(footer)) => {
                        // The summary CRC covers the summary section and the footer up to, not
                        // including, its own CRC field (opcode, length and two u64 offsets).
                        if let Some(mut hasher) = hasher {
                            hasher.update(&buf[pos..(body_start + 16).min(end)]);
                            let calculated = hasher.finalize();
                            if footer.summary_crc != 0 && footer.summary_crc != calculated {
                                visitor.problem(diag(
                                    Kind::Crc,
                                    pos as u64,
                                    format!(
                                        "summary section CRC mismatch: recorded {:08x}, computed {calculated:08x}",
                                        footer.summary_crc
                                    ),
                                ));
                            }
                        }
                        let has_summary = summary_start < pos;
                        let expected = if has_summary { summary_start as u64 } else { 0 };
                        if footer.summary_start != expected {
                            visitor.problem(diag(
                                Kind::Structure,
                                pos as u64,
                                format!(
                                    "the footer puts the summary at byte {}, it starts at {expected}",
                                    footer.summary_start
                                ),
                            ));
                        }
                        visitor.record(
                            Loc {
                                in_summary: true,
                                ..loc
                            },
                            Record::Footer(footer),
                        );
                        end_state.used_bytes += (end - pos) as u64;
                    }
                    Ok(_) | Err(_) => visitor.problem(diag(
                        Kind::Structure,
                        pos as u64,
                        "a Footer record that cannot be parsed".into(),
                    )),
                }
                let tail = &buf[end..];
                if tail.len() < MAGIC.len() || &tail[..MAGIC.len()] != MAGIC {
                    visitor.problem(diag(
                        Kind::Magic,
                        end as u64,
                        "the footer is not followed by the MCAP magic".into(),
                    ));
                    return end_state;
                }
                end_state.used_bytes += MAGIC.len() as u64;
                if tail.len() > MAGIC.len() {
                    visitor.problem(diag(
                        Kind::Structure,
                        (end + MAGIC.len()) as u64,
                        format!("{} bytes after the end magic", tail.len() - MAGIC.len()),
                    ));
                }
                end_state.finished = true;
                return end_state;
            }
            op::CHUNK => {
                if summary.is_some() {
                    visitor.problem(diag(
                        Kind::Structure,
                        pos as u64,
                        "a Chunk in the summary section".into(),
                    ));
                }
                let record = &buf[pos..end];
                let key = (record.len(), crc32fast::hash(record));
                match chunks_seen.get(&key) {
                    Some(&original) if buf[original..original + key.0] == *record => {
                        visitor.problem(diag(
                            Kind::Duplicate,
                            pos as u64,
                            format!(
                                "the chunk at byte {pos} repeats the chunk at byte {original}: its records are not used twice"
                            ),
                        ));
                        after_duplicate = true;
                    }
                    _ => {
                        chunks_seen.insert(key, pos);
                        verified = scan_chunk(pos as u64, record, visitor);
                    }
                }
                among_indexes_of = Some(pos);
            }
            op::MESSAGE if indexes_of.is_some() => {
                verified = false;
                visitor.problem(diag(
                    Kind::Structure,
                    pos as u64,
                    format!(
                        "a Message record at byte {pos} among the message indexes of the chunk at byte {}: a damaged record, not used",
                        indexes_of.unwrap_or_default()
                    ),
                ));
            }
            op::MESSAGE_INDEX if after_duplicate => {}
            _ => match parse(opcode, body) {
                Ok(record) => visitor.record(loc, record),
                Err(e) => {
                    verified = false;
                    visitor.problem(diag(
                        kind_of(&e),
                        pos as u64,
                        format!("{} record at byte {pos}: {e}", opcode_name(opcode)),
                    ))
                }
            },
        }
        if verified {
            end_state.used_bytes += (end - pos) as u64;
        }
        // DataEnd itself is outside both CRCs.
        if opcode != op::DATA_END {
            match summary.as_mut() {
                Some((_, hasher)) => hasher.update(&buf[pos..end]),
                None => data_crc.update(&buf[pos..end]),
            }
        }
        // A record's length may be damaged: go on after it only if a record follows there, else
        // look for the next one from just after its start.
        if end != buf.len()
            && !buf[end..].starts_with(MAGIC)
            && framed(buf, end).is_none()
            && let Some(next) = resync(buf, pos + 1, &hints)
            && next < end
        {
            visitor.problem(diag(
                Kind::Structure,
                pos as u64,
                format!(
                    "the {} record at byte {pos} is not followed by a record (a damaged length?): resynchronised at byte {next}",
                    opcode_name(opcode)
                ),
            ));
            data_crc_valid = false;
            pos = next;
            continue;
        }
        pos = end;
    }
}

/// The most `compressed` bytes of a chunk's records can decompress to, by its compression; `None`
/// for a compression the reader does not know (it refuses the chunk itself).
///
/// A zstd block holds at most 128 KiB of content and takes at least four bytes (an RLE block: a
/// three-byte header and the repeated byte); frame headers and skippable frames add none. An LZ4
/// frame's blocks grow by at most 255 bytes per input byte (a match length's extension bytes), or
/// are stored as they are.
fn max_uncompressed(compression: &str, compressed: u64) -> Option<u64> {
    match compression {
        "" => Some(compressed),
        "zstd" => Some((compressed / 4 + 1).saturating_mul(128 << 10)),
        "lz4" => Some(compressed.saturating_mul(256).saturating_add(64 << 10)),
        _ => None,
    }
}

/// Whether `records` (an uncompressed chunk's) is a sequence of whole records, opcode and
/// length each, ending exactly at its end.
fn records_tile(records: &[u8]) -> bool {
    let mut pos = 0usize;
    while pos < records.len() {
        let Some(len) = records
            .get(pos + 1..pos + RECORD_PREFIX)
            .and_then(|b| b.try_into().ok())
            .map(u64::from_le_bytes)
            .and_then(|n| usize::try_from(n).ok())
        else {
            return false;
        };
        match pos
            .checked_add(RECORD_PREFIX)
            .and_then(|p| p.checked_add(len))
        {
            Some(end) if end <= records.len() => pos = end,
            _ => return false,
        }
    }
    true
}

/// Decodes a chunk completely and checks its CRC before handing out any of its records.
///
/// The chunk record (`record`, opcode and length included) goes through the crate's sans-io
/// reader on its own, with the CRC checked on the whole decompressed content before any record
/// is parsed, and with a length limit: a damaged chunk must not make the parser allocate
/// whatever size a flipped byte declares.
fn scan_chunk(offset: u64, record: &[u8], visitor: &mut impl Visitor) -> bool {
    let length = record.len() as u64;
    let parsed = parse(op::CHUNK, &record[RECORD_PREFIX..]);
    let header_fits = !matches!(parsed, Err(ParseFailure::LengthPastRecord));
    let (header, tiled) = match parsed {
        Ok(Record::Chunk { header, data }) => {
            // Stored records must end where the records' bytes end: the reader subtracts each
            // record's length from what remains and overflows on one that runs past it.
            let tiled = !header.compression.is_empty() || records_tile(&data);
            (Some(header), tiled)
        }
        Ok(_) | Err(_) => (None, true),
    };
    let records = guarded(|| {
        // The reader parses the chunk's header too, the same way.
        if !header_fits {
            return Err(ParseFailure::LengthPastRecord);
        }
        // The reader allocates the declared uncompressed size before it decompresses: a damaged
        // size must not cost hundreds of megabytes (a fuzzing find, tests/data/fuzz-regressions/).
        if let Some(h) = &header
            && let Some(bound) = max_uncompressed(&h.compression, h.compressed_size)
            && h.uncompressed_size > bound
        {
            return Err(ParseFailure::UncompressedPastBound {
                declared: h.uncompressed_size,
                bound,
            });
        }
        if !tiled {
            return Err(ParseFailure::RecordPastChunk);
        }
        let options = LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(CHUNK_LIMIT);
        let mut reader = LinearReader::new_with_options(options);
        let mut rest = record;
        let mut records = Vec::new();
        while let Some(event) = reader.next_event() {
            match event? {
                LinearReadEvent::ReadRequest(n) => {
                    let n = n.min(rest.len());
                    reader.insert(n).copy_from_slice(&rest[..n]);
                    reader.notify_read(n);
                    rest = &rest[n..];
                }
                LinearReadEvent::Record { opcode, data } => {
                    records.push(parse(opcode, data)?.into_owned());
                }
            }
        }
        Ok(records)
    });
    match (records, header) {
        (Ok(records), Some(header)) => {
            let loc = Loc {
                offset,
                in_chunk: true,
                in_summary: false,
            };
            for record in records {
                visitor.record(loc, record);
            }
            visitor.chunk(offset, length, Some(&header), true);
            true
        }
        (Ok(_), None) => {
            visitor.problem(diag(
                Kind::Structure,
                offset,
                format!("the chunk at byte {offset} has a damaged header"),
            ));
            visitor.chunk(offset, length, None, false);
            false
        }
        (Err(e), header) => {
            visitor.problem(diag(
                kind_of(&e),
                offset,
                format!("the chunk at byte {offset} ({length} bytes) is damaged: {e}"),
            ));
            visitor.chunk(offset, length, header.as_ref(), false);
            false
        }
    }
}

#[cfg(test)]
mod length_tests {
    use super::*;

    #[test]
    fn stored_records_must_tile_the_chunk() {
        let record = |opcode: u8, body: &[u8]| {
            let mut v = vec![opcode];
            v.extend((body.len() as u64).to_le_bytes());
            v.extend(body);
            v
        };
        let mut two = record(op::SCHEMA, b"abc");
        two.extend(record(op::MESSAGE, &[0; 20]));
        assert!(records_tile(&two));
        assert!(records_tile(&[]));
        // Cut short, a length past the end, a prefix without its length.
        assert!(!records_tile(&two[..two.len() - 1]));
        let mut long = two.clone();
        long[1..9].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(!records_tile(&long));
        assert!(!records_tile(&two[..5]));
    }

    /// The most compressible content there is (zeros), in chunks of each compression the
    /// writer has: every chunk's uncompressed size stays within what its compressed bytes can
    /// hold by [`max_uncompressed`].
    #[test]
    fn the_uncompressed_bound_holds_for_the_most_compressible_content() {
        for compression in [mcap::Compression::Zstd, mcap::Compression::Lz4] {
            let mut out = std::io::Cursor::new(Vec::new());
            let mut w = mcap::WriteOptions::new()
                .compression(Some(compression))
                .chunk_size(Some(16 << 20))
                .create(&mut out)
                .unwrap();
            let channel = w.add_channel(0, "/zeros", "", &Default::default()).unwrap();
            for k in 0..4u32 {
                let header = mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: k,
                    log_time: u64::from(k),
                    publish_time: u64::from(k),
                };
                w.write_to_known_channel(&header, &vec![0u8; 3 << 20])
                    .unwrap();
            }
            w.finish().unwrap();
            drop(w);
            let bytes = out.into_inner();
            let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
            assert!(!summary.chunk_indexes.is_empty());
            for c in &summary.chunk_indexes {
                let bound = max_uncompressed(&c.compression, c.compressed_size).unwrap();
                assert!(
                    c.uncompressed_size <= bound,
                    "{}: {} bytes from {} compressed, bound {bound}",
                    c.compression,
                    c.uncompressed_size,
                    c.compressed_size
                );
            }
        }
    }

    fn string(s: &str) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s.as_bytes());
        v
    }

    #[test]
    fn a_length_beyond_the_record_is_refused_before_the_parser_sees_it() {
        let mut header = string("profile");
        header.extend(string("library"));
        assert!(lengths_fit(op::HEADER, &header));
        assert!(parse(op::HEADER, &header).is_ok());
        // The second string declares 4 GB.
        header[11..15].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(!lengths_fit(op::HEADER, &header));
        assert!(matches!(
            parse(op::HEADER, &header),
            Err(ParseFailure::LengthPastRecord)
        ));
    }

    #[test]
    fn strings_inside_a_map_are_checked_against_the_map() {
        let mut entries = string("key");
        entries.extend(string("value"));
        let mut metadata = string("name");
        metadata.extend((entries.len() as u32).to_le_bytes());
        metadata.extend(&entries);
        assert!(lengths_fit(op::METADATA, &metadata));
        assert!(parse(op::METADATA, &metadata).is_ok());
        // The key's length runs one byte past the map, not past the record (one byte follows).
        let key_len = 4 + 4 + 4;
        metadata.push(0);
        let past_map = entries.len() as u32 - 4 + 1;
        assert_eq!(key_len + 4 + past_map as usize, metadata.len());
        metadata[key_len..key_len + 4].copy_from_slice(&past_map.to_le_bytes());
        assert!(!lengths_fit(op::METADATA, &metadata));
    }
}
