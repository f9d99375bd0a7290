//! MCAP files (ROS 2's default bag storage), read with the `mcap` crate.
//!
//! Messages are read in file order by a linear scan with chunk CRCs checked, so a truncated or
//! damaged file fails where the damage is rather than at a summary that may be missing. The
//! summary is not read at all: the progress bar follows the bytes read.

use crate::error::{Error, Result};
use crate::import::Collector;
use crate::msgs::Encoding;
use mcap::McapError;
use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::HashMap;
use std::path::Path;

fn encoding(e: &str) -> std::result::Result<Encoding, String> {
    match e {
        "cdr" => Ok(Encoding::Cdr),
        "ros1" => Ok(Encoding::Ros1),
        other => Err(format!(
            "message encoding `{other}` is not supported (cdr or ros1)"
        )),
    }
}

/// The largest chunk the reader will decompress (bytes): chunks are written a few megabytes
/// at a time, and a damaged size field must not become an allocation of exabytes.
const MAX_CHUNK: u64 = 1 << 31;

/// A field of an MCAP record, as far as its length goes.
#[derive(Clone, Copy)]
enum Field {
    /// Fixed-size integers, this many bytes together.
    Fixed(usize),
    /// A u32 length, then that many bytes (a string, bytes, or a map of fixed entries).
    Len32,
    /// A u64 length, then that many bytes.
    Len64,
    /// A u32 byte length, then a map of strings to strings (each a u32 length and bytes).
    StringMap,
}

/// The layout of each record kind that holds length-prefixed fields (MCAP specification,
/// version 0); other kinds hold none.
fn layout(opcode: u8) -> &'static [Field] {
    use Field::*;
    match opcode {
        0x01 => &[Len32, Len32],                      // header: profile, library
        0x03 => &[Fixed(2), Len32, Len32, Len32],     // schema: id, name, encoding, data
        0x04 => &[Fixed(4), Len32, Len32, StringMap], // channel: ids, topic, encoding, metadata
        0x07 => &[Fixed(2), Len32],                   // message index: channel, records
        0x08 => &[Fixed(32), Len32, Fixed(8), Len32, Fixed(16)], // chunk index
        0x09 => &[Fixed(16), Len32, Len32, Len64, Fixed(4)], // attachment
        0x0A => &[Fixed(40), Len32, Len32],           // attachment index
        0x0B => &[Fixed(42), Len32],                  // statistics
        0x0C => &[Len32, StringMap],                  // metadata: name, map
        0x0D => &[Fixed(16), Len32],                  // metadata index
        _ => &[],
    }
}

/// Checks that every length inside a record's content fits in it. The crate reserves a
/// string's or a byte field's stated length before reading it, so a damaged length (up to
/// 4 GiB for a u32, more for a u64) would be an allocation of that size (found by fuzzing).
fn check_fields(opcode: u8, body: &[u8]) -> std::result::Result<(), String> {
    let short = || format!("a record (opcode {opcode:#04x}) states a field longer than itself");
    let len32 = |at: usize| -> Option<usize> {
        body.get(at..at + 4)
            .map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize)
    };
    let mut at = 0usize;
    for field in layout(opcode) {
        let (head, len) = match *field {
            Field::Fixed(n) => (0, n),
            Field::Len32 | Field::StringMap => (4, len32(at).ok_or_else(short)?),
            Field::Len64 => {
                let b = body.get(at..at + 8).ok_or_else(short)?;
                let n = u64::from_le_bytes(b.try_into().expect("8 bytes"));
                (8, usize::try_from(n).map_err(|_| short())?)
            }
        };
        let start = at + head;
        let end = start
            .checked_add(len)
            .filter(|&e| e <= body.len())
            .ok_or_else(short)?;
        if let Field::StringMap = field {
            let mut k = start;
            while k < end {
                let n = len32(k).filter(|_| k + 4 <= end).ok_or_else(short)?;
                k = (k + 4)
                    .checked_add(n)
                    .filter(|&e| e <= end)
                    .ok_or_else(short)?;
            }
        }
        at = end;
    }
    Ok(())
}

/// Walks the file's top-level records (opcode, length, content) before the `mcap` crate sees
/// it, refusing any record that runs past the end of the file and any chunk whose stated
/// uncompressed size is implausible (beyond [`MAX_CHUNK`], beyond 1,024 × its compressed
/// records, or not their size when uncompressed). The crate trusts these fields: a damaged
/// one makes it allocate without bound (an abort, which nothing can catch).
fn check_records(map: &[u8]) -> std::result::Result<(), String> {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    if map.len() < MAGIC.len() || &map[..MAGIC.len()] != MAGIC {
        // The crate reports a bad or missing magic itself.
        return Ok(());
    }
    let u64_at = |o: usize| -> Option<u64> {
        map.get(o..o + 8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
    };
    let mut at = MAGIC.len();
    while at + 9 <= map.len() {
        let op = map[at];
        let len = u64_at(at + 1).expect("checked above");
        let start = at + 9;
        let end = (start as u64)
            .checked_add(len)
            .filter(|&e| e <= map.len() as u64)
            .ok_or_else(|| {
                format!("a record at byte {at} claims {len} bytes, past the end of the file")
            })? as usize;
        check_fields(op, &map[start..end]).map_err(|m| format!("at byte {at}: {m}"))?;
        if op == 0x06 {
            // Chunk: start, end (u64 each), uncompressed size (u64), CRC (u32), compression
            // (u32 length + bytes), records (u64 length + bytes).
            let body = &map[start..end];
            let field = |o: usize, n: usize| body.get(o..o + n);
            let size = field(16, 8).map(|b| u64::from_le_bytes(b.try_into().expect("8")));
            let clen = field(28, 4).map(|b| u32::from_le_bytes(b.try_into().expect("4")) as usize);
            let (Some(size), Some(clen)) = (size, clen) else {
                return Err(format!("the chunk at byte {at} is cut short"));
            };
            let compression =
                field(32, clen).ok_or_else(|| format!("the chunk at byte {at} is cut short"))?;
            let rlen = field(32 + clen, 8)
                .map(|b| u64::from_le_bytes(b.try_into().expect("8")))
                .ok_or_else(|| format!("the chunk at byte {at} is cut short"))?;
            let plausible = if compression.is_empty() {
                size == rlen
            } else {
                size <= rlen.saturating_mul(1024).saturating_add(4096)
            };
            if size > MAX_CHUNK || !plausible {
                return Err(format!(
                    "the chunk at byte {at} states an uncompressed size of {size} bytes for {rlen} stored"
                ));
            }
        }
        at = end;
        if op == 0x02 {
            // The footer; only the closing magic follows.
            break;
        }
    }
    Ok(())
}

/// Reads every message of the file into `col`.
pub(crate) fn read_mcap(
    path: &Path,
    col: &mut Collector<'_>,
    progress: &mut dyn FnMut(f64),
) -> Result<()> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    // SAFETY: the map is only read, and only while this function runs; like any reader of a
    // file, it assumes nobody truncates the file meanwhile.
    let map = unsafe { memmap2::Mmap::map(&file) }.map_err(|e| Error::io(path, e))?;
    check_records(&map).map_err(|m| Error::invalid(path, format!("the file is damaged: {m}")))?;
    // The crate can still panic on damage inside a chunk (slicing past a record's end); that
    // is contained here and reported as damage, never passed on as a crash.
    let read = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        read_checked(path, &map, col, progress)
    }));
    match read {
        Ok(r) => r,
        Err(_) => Err(Error::invalid(
            path,
            "the file is damaged: its records are inconsistent (the MCAP reader gave up)"
                .to_string(),
        )),
    }
}

fn read_checked(
    path: &Path,
    map: &[u8],
    col: &mut Collector<'_>,
    progress: &mut dyn FnMut(f64),
) -> Result<()> {
    // The crate's `MessageStream` unpacks chunks with no limit on the length a record inside
    // one may claim, and reserves that much before reading it (found by fuzzing: an abort on
    // a 1.7e18-byte allocation). Its sans-io reader takes a limit: no record can be longer
    // than the largest chunk this reader accepts (see `check_records`).
    let limit = (map.len() as u64)
        .saturating_mul(1024)
        .saturating_add(4096)
        .min(MAX_CHUNK);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(limit as usize),
    );
    let mut rest = map;
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, mcap::records::Channel> = HashMap::new();
    let (mut count, mut last_log) = (0u64, None::<u64>);
    let stopped = |what: String, count: u64, last_log: Option<u64>| {
        let after = match last_log {
            Some(t) => format!(
                "after {count} messages (last log time {}.{:09} s)",
                t / 1_000_000_000,
                t % 1_000_000_000
            ),
            None => "before the first message".to_string(),
        };
        Error::invalid(path, format!("{what}: reading stopped {after}"))
    };
    let fail = |e: McapError, count: u64, last_log: Option<u64>| {
        let what = match e {
            McapError::UnexpectedEof | McapError::BadMagic => {
                "the file is truncated (was the copy or the recording cut short?)".to_string()
            }
            McapError::BadChunkCrc { .. } => format!("a chunk is damaged ({e})"),
            e => format!("the file is damaged ({e})"),
        };
        stopped(what, count, last_log)
    };
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| fail(e, count, last_log))? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { opcode, data } => {
                // Records inside chunks were not seen by `check_records` (top-level ones
                // were, and are checked again here at no real cost). The summary is not read
                // at all: its records, reached through the footer's offset, made the crate
                // allocate 4 GiB (found by fuzzing).
                check_fields(opcode, data)
                    .map_err(|m| stopped(format!("the file is damaged ({m})"), count, last_log))?;
                match mcap::parse_record(opcode, data).map_err(|e| fail(e, count, last_log))? {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(ch) => {
                        channels.insert(ch.id, ch);
                    }
                    Record::Message { header, data } => {
                        let ch = channels.get(&header.channel_id).ok_or_else(|| {
                            let e = McapError::UnknownChannel(header.sequence, header.channel_id);
                            fail(e, count, last_log)
                        })?;
                        let datatype = schemas.get(&ch.schema_id).map_or("", String::as_str);
                        col.message(
                            &ch.topic,
                            datatype,
                            encoding(&ch.message_encoding),
                            header.log_time as i64,
                            &data,
                        )?;
                        count += 1;
                        last_log = Some(header.log_time);
                        // Progress is the fraction of the file read.
                        if count.is_multiple_of(4096) {
                            progress((map.len() - rest.len()) as f64 / map.len() as f64);
                        }
                    }
                    _ => {}
                }
            }
        }
    }
    progress(1.0);
    Ok(())
}
