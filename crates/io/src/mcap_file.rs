//! MCAP files (ROS 2's default bag storage), read with the `mcap` crate.
//!
//! Messages are read in file order by a linear scan with chunk CRCs checked, so a truncated or
//! damaged file fails where the damage is rather than at a summary that may be missing. The
//! summary, when the file has one, only serves the progress bar.

use crate::error::{Error, Result};
use crate::import::Collector;
use crate::msgs::Encoding;
use mcap::McapError;
use mcap::read::Options;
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
    let span = mcap::Summary::read(map)
        .ok()
        .flatten()
        .and_then(|s| s.stats)
        .map(|s| (s.message_start_time, s.message_end_time));
    let stream = mcap::MessageStream::new_with_options(
        map,
        enumset::EnumSet::only(Options::ValidateChunkCrcs),
    )
    .map_err(|e| Error::invalid(path, format!("not a readable MCAP file: {e}")))?;
    let (mut count, mut last_log) = (0u64, None::<u64>);
    for m in stream {
        let m = m.map_err(|e| {
            let after = match last_log {
                Some(t) => format!(
                    "after {count} messages (last log time {}.{:09} s)",
                    t / 1_000_000_000,
                    t % 1_000_000_000
                ),
                None => "before the first message".to_string(),
            };
            let what = match e {
                McapError::UnexpectedEof | McapError::BadMagic => {
                    "the file is truncated (was the copy or the recording cut short?)".to_string()
                }
                McapError::BadChunkCrc { .. } => format!("a chunk is damaged ({e})"),
                e => format!("the file is damaged ({e})"),
            };
            Error::invalid(path, format!("{what}: reading stopped {after}"))
        })?;
        let ch = &m.channel;
        let datatype = ch.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("");
        col.message(
            &ch.topic,
            datatype,
            encoding(&ch.message_encoding),
            m.log_time as i64,
            &m.data,
        )?;
        count += 1;
        last_log = Some(m.log_time);
        if count.is_multiple_of(4096)
            && let Some((a, b)) = span
            && b > a
        {
            progress((m.log_time.saturating_sub(a)) as f64 / (b - a) as f64);
        }
    }
    progress(1.0);
    Ok(())
}
