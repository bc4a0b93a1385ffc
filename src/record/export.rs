//! Exports of a recording into the formats the tools of CAN and test engineers read
//! (`shaftcal mcap export`):
//!
//! * [`candump`]: the `/can/frames` channel as a `candump -l` log, `(sec.usec) IFACE ID#DATA`,
//!   readable by can-utils (`canplayer`, `log2asc`), python-can (`can.CanutilsLogReader`) and
//!   the socketcan crate (`socketcan::dump::Reader`).
//! * [`asc`]: the same frames as a Vector ASCII log (`.asc`, CANalyzer/CANoe, python-can's
//!   `can.ASCReader`), times relative to the first frame, channel 1 for every interface.
//! * [`csv`]: any JSON channel flattened to CSV, one row per message: `log_time` (s),
//!   `sequence`, then every field by its dotted path (`header.stamp.sec`, `parameters.0.value`),
//!   columns in order of first appearance, an empty cell where a message lacks the field.
//!
//! The file must be finished and undamaged (as for [`read_messages`](super::read_messages));
//! run `shaftcal mcap recover` on a damaged one first.

use std::io::Write;
use std::path::Path;

use serde_json::Value;

use super::messages::{CanFrame, Direction, Payload};
use super::{RecordError, read_messages, read_typed};

/// Errors of the exports.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The recording could not be read.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The output could not be written.
    #[error("cannot write the export: {0}")]
    Write(#[from] std::io::Error),
    /// The CSV writer failed.
    #[error("cannot write the CSV export: {0}")]
    Csv(#[from] ::csv::Error),
    /// A recorded CAN frame cannot be represented (bad hex, more than 8 bytes).
    #[error("CAN frame {sequence} on /can/frames cannot be exported: {reason}")]
    Frame {
        /// Its sequence number.
        sequence: u32,
        /// What is wrong.
        reason: String,
    },
}

/// A CAN frame as exported.
struct Frame {
    log_time: u64,
    interface: String,
    rx: bool,
    id: u32,
    extended: bool,
    rtr: bool,
    dlc: u8,
    data: Vec<u8>,
}

fn frames(path: &Path) -> Result<Vec<Frame>, ExportError> {
    read_typed::<CanFrame>(path, CanFrame::TOPIC)?
        .into_iter()
        .map(|m| {
            let bad = |reason: String| ExportError::Frame {
                sequence: m.sequence,
                reason,
            };
            let f = m.payload;
            let data = unhex(&f.data_hex)
                .ok_or_else(|| bad(format!("data `{}` is not hex", f.data_hex)))?;
            let max_id = if f.extended { 0x1fff_ffff } else { 0x7ff };
            if data.len() > 8 || f.dlc > 8 || f.id > max_id {
                return Err(bad(format!(
                    "id 0x{:x} with {} bytes is not a classic CAN frame",
                    f.id,
                    data.len()
                )));
            }
            Ok(Frame {
                log_time: m.log_time,
                interface: f.interface,
                rx: f.direction == Direction::Rx,
                id: f.id,
                extended: f.extended,
                rtr: f.rtr,
                dlc: f.dlc,
                data,
            })
        })
        .collect()
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| s.get(i..i + 2).and_then(|b| u8::from_str_radix(b, 16).ok()))
        .collect()
}

/// Writes the recording's CAN frames as a `candump -l` log; returns the frames written.
pub fn candump(path: impl AsRef<Path>, out: &mut impl Write) -> Result<usize, ExportError> {
    let frames = frames(path.as_ref())?;
    for f in &frames {
        let id = if f.extended {
            format!("{:08X}", f.id)
        } else {
            format!("{:03X}", f.id)
        };
        // can-utils writes a remote frame's DLC after the R when it is not zero.
        let body = if f.rtr && f.dlc > 0 {
            format!("R{:X}", f.dlc)
        } else if f.rtr {
            "R".to_owned()
        } else {
            f.data.iter().map(|b| format!("{b:02X}")).collect()
        };
        writeln!(
            out,
            "({}.{:06}) {} {id}#{body}",
            f.log_time / 1_000_000_000,
            (f.log_time % 1_000_000_000) / 1_000,
            interface_name(&f.interface),
        )?;
    }
    Ok(frames.len())
}

/// candump's interface column is one word.
fn interface_name(name: &str) -> String {
    let name: String = name
        .chars()
        .map(|c| if c.is_whitespace() { '_' } else { c })
        .collect();
    if name.is_empty() { "can".into() } else { name }
}

/// Writes the recording's CAN frames as a Vector ASCII log; returns the frames written.
pub fn asc(path: impl AsRef<Path>, out: &mut impl Write) -> Result<usize, ExportError> {
    let frames = frames(path.as_ref())?;
    let start = frames.first().map_or(0, |f| f.log_time);
    let date = asc_date(start);
    writeln!(out, "date {date}")?;
    writeln!(out, "base hex  timestamps absolute")?;
    writeln!(out, "internal events logged")?;
    writeln!(out, "// version 9.0.0")?;
    writeln!(out, "Begin Triggerblock {date}")?;
    writeln!(out, "   0.000000 Start of measurement")?;
    for f in &frames {
        let t = f.log_time.saturating_sub(start);
        let id = if f.extended {
            format!("{:X}x", f.id)
        } else {
            format!("{:X}", f.id)
        };
        let dir = if f.rx { "Rx" } else { "Tx" };
        let body = if f.rtr {
            format!("r {:x}", f.dlc)
        } else {
            let bytes: Vec<String> = f.data.iter().map(|b| format!("{b:02X}")).collect();
            format!("d {:x} {}", f.data.len(), bytes.join(" "))
        };
        writeln!(
            out,
            "{:>4}.{:06} 1  {id:<15} {dir:<4} {}",
            t / 1_000_000_000,
            (t % 1_000_000_000) / 1_000,
            body.trim_end()
        )?;
    }
    writeln!(out, "End TriggerBlock")?;
    Ok(frames.len())
}

/// `Wed Dec 16 03:04:05.123 pm 2026` (UTC), the date form of ASC headers.
fn asc_date(unix_ns: u64) -> String {
    const DAYS: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MONTHS: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    let secs = unix_ns / 1_000_000_000;
    let ms = (unix_ns % 1_000_000_000) / 1_000_000;
    let days = secs / 86_400;
    let (year, month, day) = civil_from_days(days as i64);
    let rem = secs % 86_400;
    let (h, m, s) = (rem / 3600, rem / 60 % 60, rem % 60);
    let (h12, ampm) = match h {
        0 => (12, "am"),
        1..=11 => (h, "am"),
        12 => (12, "pm"),
        _ => (h - 12, "pm"),
    };
    format!(
        "{} {} {day:02} {h12:02}:{m:02}:{s:02}.{ms:03} {ampm} {year}",
        DAYS[(days % 7) as usize],
        MONTHS[(month - 1) as usize]
    )
}

/// Year, month (1-12), day of the proleptic Gregorian calendar of a day count since 1970-01-01
/// (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// Writes every message of `topic` as a CSV row (see the module docs); returns the rows.
pub fn csv(
    path: impl AsRef<Path>,
    topic: &str,
    out: &mut impl Write,
) -> Result<usize, ExportError> {
    let messages = read_messages(path, topic)?;
    let mut columns: Vec<String> = Vec::new();
    let mut index = std::collections::HashMap::new();
    let rows: Vec<Vec<(usize, String)>> = messages
        .iter()
        .map(|m| {
            let mut cells = Vec::new();
            flatten(&m.payload, &mut String::new(), &mut |key, value| {
                let col = *index.entry(key.to_owned()).or_insert_with(|| {
                    columns.push(key.to_owned());
                    columns.len() - 1
                });
                cells.push((col, value));
            });
            cells
        })
        .collect();
    let mut w = ::csv::Writer::from_writer(out);
    let mut header = vec!["log_time".to_owned(), "sequence".to_owned()];
    header.extend(columns.iter().cloned());
    w.write_record(&header)?;
    for (m, cells) in messages.iter().zip(&rows) {
        let mut record = vec![String::new(); columns.len() + 2];
        record[0] = format!(
            "{}.{:09}",
            m.log_time / 1_000_000_000,
            m.log_time % 1_000_000_000
        );
        record[1] = m.sequence.to_string();
        for (col, value) in cells {
            record[col + 2].clone_from(value);
        }
        w.write_record(&record)?;
    }
    w.flush()?;
    Ok(messages.len())
}

/// Calls `emit(path, cell)` for every leaf of `value`: strings as they are, numbers and
/// booleans in JSON form, `null` as an empty cell, an empty array or object as `[]`/`{}`.
fn flatten(value: &Value, path: &mut String, emit: &mut impl FnMut(&str, String)) {
    let mut child = |key: &str, v: &Value, path: &mut String| {
        let len = path.len();
        if !path.is_empty() {
            path.push('.');
        }
        path.push_str(key);
        flatten(v, path, emit);
        path.truncate(len);
    };
    match value {
        Value::Object(fields) if !fields.is_empty() => {
            for (k, v) in fields {
                child(k, v, path);
            }
        }
        Value::Array(items) if !items.is_empty() => {
            for (i, v) in items.iter().enumerate() {
                child(&i.to_string(), v, path);
            }
        }
        Value::String(s) => emit(path, s.clone()),
        Value::Null => emit(path, String::new()),
        other => emit(path, other.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_of_asc_headers() {
        // 2026-12-16T15:04:05.123Z was a Wednesday.
        assert_eq!(
            asc_date(1_797_433_445_123_000_000),
            "Wed Dec 16 03:04:05.123 pm 2026"
        );
        assert_eq!(asc_date(0), "Thu Jan 01 12:00:00.000 am 1970");
        assert_eq!(civil_from_days(11_016), (2000, 2, 29));
    }

    #[test]
    fn hex_decoding() {
        assert_eq!(unhex("00ab7F"), Some(vec![0, 0xab, 0x7f]));
        assert_eq!(unhex(""), Some(vec![]));
        assert_eq!(unhex("abc"), None);
        assert_eq!(unhex("zz"), None);
    }

    #[test]
    fn flattening() {
        let v = serde_json::json!({"a": {"b": 1, "c": [true, null]}, "s": "x,y", "e": []});
        let mut cells = Vec::new();
        flatten(&v, &mut String::new(), &mut |k, c| {
            cells.push((k.to_owned(), c))
        });
        cells.sort();
        assert_eq!(
            cells,
            [
                ("a.b".into(), "1".into()),
                ("a.c.0".into(), "true".into()),
                ("a.c.1".into(), String::new()),
                ("e".into(), "[]".into()),
                ("s".into(), "x,y".into()),
            ]
        );
    }
}
