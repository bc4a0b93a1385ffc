//! A tolerant, validating linear scan of a whole MCAP file held in memory.
//!
//! Unlike the crate's readers this scan knows the file offset of everything it finds, checks
//! every CRC (chunks before any of their records are handed out, the data section, the summary
//! section, attachments), and goes on past a damaged chunk or record whose length field is
//! intact, so that `doctor` can list every problem and `recover` can keep what follows. It stops
//! only where the framing itself is lost (a length running past the end of the file).
//!
//! Layout (MCAP spec): `Magic Header Data… DataEnd [Summary…] [SummaryOffset…] Footer Magic`;
//! every record is `opcode: u8, length: u64 LE, body[length]`.

use mcap::records::{ChunkHeader, Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::tools::{Diagnostic, Kind, Severity};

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
    /// The offset where the scan had to stop early (truncation or lost framing), if any.
    pub stopped_at: Option<u64>,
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
}

impl std::fmt::Display for ParseFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Mcap(e) => e.fmt(f),
            Self::Panicked => f.write_str("damaged beyond parsing"),
        }
    }
}

/// Runs a parse of untrusted bytes, turning a panic inside the mcap crate into an error.
fn guarded<T>(f: impl FnOnce() -> Result<T, mcap::McapError>) -> Result<T, ParseFailure> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)) {
        Ok(result) => result.map_err(ParseFailure::Mcap),
        Err(_) => Err(ParseFailure::Panicked),
    }
}

fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, ParseFailure> {
    guarded(|| mcap::parse_record(opcode, body))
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

/// Scans `buf` (a whole file) and reports to `visitor`.
pub(crate) fn scan(buf: &[u8], visitor: &mut impl Visitor) -> End {
    if buf.len() < MAGIC.len() || &buf[..MAGIC.len()] != MAGIC {
        visitor.problem(diag(
            Kind::Magic,
            0,
            "the file does not start with the MCAP magic".into(),
        ));
        return End {
            finished: false,
            stopped_at: Some(0),
        };
    }
    let mut data_crc = crc32fast::Hasher::new();
    data_crc.update(&buf[..MAGIC.len()]);
    // Set at DataEnd: the start of the summary section and its running CRC.
    let mut summary: Option<(usize, crc32fast::Hasher)> = None;
    let mut pos = MAGIC.len();
    let mut first = true;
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
            return End {
                finished: false,
                stopped_at: Some(pos as u64),
            };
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
            return End {
                finished: false,
                stopped_at: Some(pos as u64),
            };
        }
        let opcode = buf[pos];
        let rlen = u64::from_le_bytes(buf[pos + 1..pos + RECORD_PREFIX].try_into().unwrap());
        let body_start = pos + RECORD_PREFIX;
        let available = (buf.len() - body_start) as u64;
        if rlen > available {
            let message = if opcode == op::CHUNK && rlen == u64::MAX {
                format!(
                    "unfinished chunk at byte {pos}: the writer stopped before closing it; its {} bytes to the end of the file are lost",
                    buf.len() - pos
                )
            } else {
                format!(
                    "{} record at byte {pos} declares {rlen} bytes but only {available} remain: the file is truncated or the length is damaged",
                    opcode_name(opcode)
                )
            };
            visitor.problem(diag(Kind::Truncated, pos as u64, message));
            return End {
                finished: false,
                stopped_at: Some(pos as u64),
            };
        }
        let end = body_start + rlen as usize;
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
                        if d.data_section_crc != 0 && d.data_section_crc != calculated {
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
                    Ok(_) | Err(_) => visitor.problem(diag(
                        Kind::Structure,
                        pos as u64,
                        "a DataEnd record that cannot be parsed".into(),
                    )),
                }
                summary = Some((end, crc32fast::Hasher::new()));
            }
            op::FOOTER => {
                let Some((summary_start, mut hasher)) = summary.take() else {
                    visitor.problem(diag(
                        Kind::Structure,
                        pos as u64,
                        "a Footer without a DataEnd record before it".into(),
                    ));
                    return End {
                        finished: false,
                        stopped_at: Some(pos as u64),
                    };
                };
                match parse(opcode, body) {
                    Ok(Record::Footer(footer)) => {
                        // The summary CRC covers the summary section and the footer up to, not
                        // including, its own CRC field (opcode, length and two u64 offsets).
                        hasher.update(&buf[pos..body_start + 16]);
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
                    return End {
                        finished: false,
                        stopped_at: None,
                    };
                }
                if tail.len() > MAGIC.len() {
                    visitor.problem(diag(
                        Kind::Structure,
                        (end + MAGIC.len()) as u64,
                        format!("{} bytes after the end magic", tail.len() - MAGIC.len()),
                    ));
                }
                return End {
                    finished: true,
                    stopped_at: None,
                };
            }
            op::CHUNK => {
                if summary.is_some() {
                    visitor.problem(diag(
                        Kind::Structure,
                        pos as u64,
                        "a Chunk in the summary section".into(),
                    ));
                }
                scan_chunk(pos as u64, &buf[pos..end], visitor);
            }
            _ => match parse(opcode, body) {
                Ok(record) => visitor.record(loc, record),
                Err(e) => visitor.problem(diag(
                    kind_of(&e),
                    pos as u64,
                    format!("{} record at byte {pos}: {e}", opcode_name(opcode)),
                )),
            },
        }
        // DataEnd itself is outside both CRCs.
        if opcode != op::DATA_END {
            match summary.as_mut() {
                Some((_, hasher)) => hasher.update(&buf[pos..end]),
                None => data_crc.update(&buf[pos..end]),
            }
        }
        pos = end;
    }
}

/// Decodes a chunk completely and checks its CRC before handing out any of its records.
/// Decodes a chunk completely and checks its CRC before handing out any of its records.
///
/// The chunk record (`record`, opcode and length included) goes through the crate's sans-io
/// reader on its own, with the CRC checked on the whole decompressed content before any record
/// is parsed, and with a length limit: a damaged chunk must not make the parser allocate
/// whatever size a flipped byte declares.
fn scan_chunk(offset: u64, record: &[u8], visitor: &mut impl Visitor) {
    let length = record.len() as u64;
    let header = match parse(op::CHUNK, &record[RECORD_PREFIX..]) {
        Ok(Record::Chunk { header, .. }) => Some(header),
        Ok(_) | Err(_) => None,
    };
    let records = guarded(|| {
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
                    records.push(mcap::parse_record(opcode, data)?.into_owned());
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
        }
        (Ok(_), None) => {
            visitor.problem(diag(
                Kind::Structure,
                offset,
                format!("the chunk at byte {offset} has a damaged header"),
            ));
            visitor.chunk(offset, length, None, false);
        }
        (Err(e), header) => {
            visitor.problem(diag(
                kind_of(&e),
                offset,
                format!("the chunk at byte {offset} ({length} bytes) is damaged: {e}"),
            ));
            visitor.chunk(offset, length, header.as_ref(), false);
        }
    }
}
