//! ROS 1 bags (format 2.0), read with the `rosbag` crate.
//!
//! A bag is a header record (where the index starts, how many connections and chunks), the
//! chunks with the messages, and an index section at the end that a recorder writes when it
//! closes the file. Before handing the file to `rosbag`, the header is checked against the
//! file's length: a bag cut short (a copy that stopped, a disk that filled up) or never closed
//! (the recorder was killed) gets an error that says so instead of a crash or silently missing
//! data. The index section is then read in full and its chunk and connection counts must match
//! the header.

use crate::error::{Error, Result};
use crate::import::Collector;
use crate::msgs::Encoding;
use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

/// What the bag header record says.
struct BagHeader {
    index_pos: u64,
    conn_count: u32,
    chunk_count: u32,
    /// Offset of the first record after the header.
    data_start: u64,
}

fn le_u32(b: &[u8]) -> u32 {
    u32::from_le_bytes(b[..4].try_into().unwrap())
}

/// Parses the header record: after the version line, a `u32` header length, fields each made
/// of a `u32` length and `name=value`, then a `u32` data length and that much padding.
fn read_header(path: &Path) -> Result<BagHeader> {
    let bad = |m: &str| Error::invalid(path, format!("damaged bag header: {m}"));
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut buf = Vec::new();
    // The header record is padded to 4 KiB by recorders; a little more than that is enough.
    f.by_ref()
        .take(64 * 1024)
        .read_to_end(&mut buf)
        .map_err(|e| Error::io(path, e))?;
    let magic = b"#ROSBAG V2.0\n".len();
    if buf.len() < magic + 4 {
        return Err(bad("the file ends inside it"));
    }
    let hlen = le_u32(&buf[magic..]) as usize;
    let hstart = magic + 4;
    if buf.len() < hstart + hlen + 4 {
        return Err(bad("the file ends inside it"));
    }
    let mut fields = HashMap::new();
    let mut p = hstart;
    while p < hstart + hlen {
        let n = le_u32(&buf[p..]) as usize;
        p += 4;
        if p + n > hstart + hlen {
            return Err(bad("a field runs past the header"));
        }
        let field = &buf[p..p + n];
        p += n;
        let eq = field
            .iter()
            .position(|&b| b == b'=')
            .ok_or_else(|| bad("a field without `=`"))?;
        fields.insert(
            String::from_utf8_lossy(&field[..eq]).into_owned(),
            &field[eq + 1..],
        );
    }
    let get = |name: &str, len: usize| {
        fields
            .get(name)
            .filter(|v| v.len() == len)
            .copied()
            .ok_or_else(|| bad(&format!("no valid `{name}` field")))
    };
    if get("op", 1)? != [0x03] {
        return Err(bad("the first record is not a bag header"));
    }
    let index_pos = u64::from_le_bytes(get("index_pos", 8)?.try_into().unwrap());
    let conn_count = le_u32(get("conn_count", 4)?);
    let chunk_count = le_u32(get("chunk_count", 4)?);
    let dlen = le_u32(&buf[hstart + hlen..]) as u64;
    Ok(BagHeader {
        index_pos,
        conn_count,
        chunk_count,
        data_start: (hstart + hlen + 4) as u64 + dlen,
    })
}

fn crate_err(e: rosbag::Error) -> String {
    let s = e.to_string();
    s.strip_prefix("rosbag::Error: ").unwrap_or(&s).to_string()
}

/// Reads every message of the bag into `col`.
pub(crate) fn read_bag(
    path: &Path,
    col: &mut Collector<'_>,
    progress: &mut dyn FnMut(f64),
) -> Result<()> {
    let h = read_header(path)?;
    let len = std::fs::metadata(path)
        .map_err(|e| Error::io(path, e))?
        .len();
    if h.index_pos == 0 {
        return Err(Error::invalid(
            path,
            "the bag has no index: it was not closed properly (was the recorder killed?); \
             `rosbag reindex` rebuilds the index",
        ));
    }
    if h.index_pos > len {
        return Err(Error::invalid(
            path,
            format!(
                "the file is truncated: its header puts the index at byte {} but the file ends \
                 at byte {len} (was the copy or the recording cut short?)",
                h.index_pos
            ),
        ));
    }
    if h.index_pos < h.data_start {
        return Err(Error::invalid(
            path,
            format!(
                "damaged bag header: the index position {} lies inside the header",
                h.index_pos
            ),
        ));
    }
    let bag = RosBag::new(path).map_err(|e| Error::io(path, e))?;

    // The index section: every connection, and one entry per chunk.
    let mut conns: HashMap<u32, (String, String)> = HashMap::new();
    let mut chunk_infos = 0u32;
    for rec in bag.index_records() {
        let rec = rec.map_err(|e| {
            Error::invalid(
                path,
                format!(
                    "the index section is damaged or cut off ({}); `rosbag reindex` may repair it",
                    crate_err(e)
                ),
            )
        })?;
        match rec {
            IndexRecord::Connection(c) => {
                col.topic(c.topic, c.tp);
                conns.insert(c.id, (c.topic.to_string(), c.tp.to_string()));
            }
            IndexRecord::ChunkInfo(_) => chunk_infos += 1,
            IndexRecord::IndexData(_) => {}
        }
    }
    if chunk_infos != h.chunk_count || conns.len() != h.conn_count as usize {
        return Err(Error::invalid(
            path,
            format!(
                "the index section is incomplete: the header announces {} chunks and {} \
                 connections, the index lists {chunk_infos} and {}",
                h.chunk_count,
                h.conn_count,
                conns.len()
            ),
        ));
    }

    let mut chunk = 0u32;
    for rec in bag.chunk_records() {
        let damaged = |e: rosbag::Error, chunk: u32| {
            Error::invalid(
                path,
                format!(
                    "chunk {} of {} is damaged: {}",
                    chunk + 1,
                    h.chunk_count,
                    crate_err(e)
                ),
            )
        };
        let rec = rec.map_err(|e| damaged(e, chunk))?;
        let ChunkRecord::Chunk(ch) = rec else {
            continue;
        };
        for m in ch.messages() {
            match m.map_err(|e| damaged(e, chunk))? {
                MessageRecord::Connection(c) => {
                    col.topic(c.topic, c.tp);
                    conns
                        .entry(c.id)
                        .or_insert_with(|| (c.topic.to_string(), c.tp.to_string()));
                }
                MessageRecord::MessageData(d) => {
                    let (topic, tp) = conns.get(&d.conn_id).ok_or_else(|| {
                        Error::invalid(
                            path,
                            format!(
                                "chunk {}: a message of connection {}, which the bag never \
                                 declares",
                                chunk + 1,
                                d.conn_id
                            ),
                        )
                    })?;
                    col.message(topic, tp, Ok(Encoding::Ros1), d.time as i64, d.data)?;
                }
            }
        }
        chunk += 1;
        if chunk.is_multiple_of(16) {
            progress(chunk as f64 / h.chunk_count.max(1) as f64);
        }
    }
    if chunk != h.chunk_count {
        return Err(Error::invalid(
            path,
            format!(
                "the chunk section holds {chunk} chunks, the header announces {}",
                h.chunk_count
            ),
        ));
    }
    progress(1.0);
    Ok(())
}
