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
    let span = mcap::Summary::read(&map)
        .ok()
        .flatten()
        .and_then(|s| s.stats)
        .map(|s| (s.message_start_time, s.message_end_time));
    let stream = mcap::MessageStream::new_with_options(
        &map,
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
