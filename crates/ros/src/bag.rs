//! ROS 1 bags (format 2.0): `#ROSBAG V2.0\n`, then records of `header_len u32, header,
//! data_len u32, data`, the header a list of `len u32, name=value` fields with the record's
//! `op`. [`BagReader`] walks them in file order, one at a time, opening uncompressed chunks
//! in place; connections carry the topic, the type and the full message definition, which
//! [`crate::msg::Definitions`] parses. [`BagWriter`] writes bags as `rosbag record` lays them
//! out, uncompressed (readers such as `rosbags` open them).

use crate::RosError;
use std::collections::BTreeMap;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The line a ROS 1 bag starts with.
pub const VERSION: &[u8] = b"#ROSBAG V2.0\n";

const OP_MESSAGE: u8 = 0x02;
const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;
const OP_CHUNK_INFO: u8 = 0x06;
const OP_CONNECTION: u8 = 0x07;

/// Largest record part read into memory (bytes).
const MAX_PART_BYTES: u32 = 1 << 30;

/// A connection: one topic's messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Connection {
    /// Its id.
    pub id: u32,
    /// The topic.
    pub topic: String,
    /// The message type, `pkg/Type`.
    pub ty: String,
    /// The full message definition.
    pub definition: String,
}

/// What [`BagReader::next_item`] yields.
#[derive(Clone, Debug, PartialEq)]
pub enum BagItem {
    /// A connection record.
    Connection(Connection),
    /// A message: its connection, receive time (s) and bytes.
    Message {
        /// The connection id.
        connection: u32,
        /// Receive time (s).
        time: f64,
        /// The serialized message.
        data: Vec<u8>,
    },
}

/// Reads a bag's records in order, one at a time.
pub struct BagReader {
    path: PathBuf,
    file: BufReader<std::fs::File>,
    offset: u64,
    len: u64,
    chunk: Option<(Vec<u8>, usize, u64)>,
}

type Fields = BTreeMap<String, Vec<u8>>;

fn fields(header: &[u8]) -> Option<Fields> {
    let mut out = BTreeMap::new();
    let mut p = 0;
    while p < header.len() {
        let n = u32::from_le_bytes(header.get(p..p + 4)?.try_into().ok()?) as usize;
        p += 4;
        let f = header.get(p..p.checked_add(n)?)?;
        p += n;
        let eq = f.iter().position(|b| *b == b'=')?;
        out.insert(
            String::from_utf8_lossy(&f[..eq]).into_owned(),
            f[eq + 1..].to_vec(),
        );
    }
    Some(out)
}

fn u32_field(f: &Fields, name: &str) -> Option<u32> {
    Some(u32::from_le_bytes(f.get(name)?.get(..4)?.try_into().ok()?))
}

fn text(f: &Fields, name: &str) -> Option<String> {
    f.get(name).map(|v| String::from_utf8_lossy(v).into_owned())
}

impl BagReader {
    /// Opens `path` and checks its version line.
    pub fn open(path: &Path) -> Result<BagReader, RosError> {
        let io = |source| RosError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let mut file = BufReader::new(file);
        let mut head = vec![0u8; VERSION.len()];
        if file.read_exact(&mut head).is_err() || head != VERSION {
            let problem = if head.starts_with(b"#ROSBAG V") {
                "a ROS bag of another format version (only 2.0 is read)"
            } else {
                "not a ROS 1 bag (no #ROSBAG V2.0 line)"
            };
            return Err(RosError::Malformed {
                path: path.to_path_buf(),
                offset: 0,
                problem: problem.into(),
            });
        }
        Ok(BagReader {
            path: path.to_path_buf(),
            file,
            offset: VERSION.len() as u64,
            len,
            chunk: None,
        })
    }

    fn malformed(&self, offset: u64, problem: impl Into<String>) -> RosError {
        RosError::Malformed {
            path: self.path.clone(),
            offset,
            problem: problem.into(),
        }
    }

    fn part(&mut self, at: u64) -> Result<Vec<u8>, RosError> {
        let mut n = [0u8; 4];
        self.file
            .read_exact(&mut n)
            .map_err(|_| self.malformed(at, "the file ends inside a record (truncated)"))?;
        let n = u32::from_le_bytes(n);
        self.offset += 4;
        if n > MAX_PART_BYTES || self.offset + n as u64 > self.len {
            return Err(self.malformed(
                at,
                format!(
                    "a record claims {n} bytes past the end of the file (truncated or corrupt)"
                ),
            ));
        }
        let mut buf = vec![0u8; n as usize];
        self.file
            .read_exact(&mut buf)
            .map_err(|_| self.malformed(at, "the file ends inside a record (truncated)"))?;
        self.offset += n as u64;
        Ok(buf)
    }

    /// The next record `(fields, data, offset)` from the file or the open chunk.
    fn next_record(&mut self) -> Result<Option<(Fields, Vec<u8>, u64)>, RosError> {
        if let Some((buf, pos, base)) = self.chunk.take() {
            if pos < buf.len() {
                let mut p = pos;
                let take = |p: &mut usize| -> Option<Vec<u8>> {
                    let n = u32::from_le_bytes(buf.get(*p..*p + 4)?.try_into().ok()?) as usize;
                    *p += 4;
                    let s = buf.get(*p..p.checked_add(n)?)?.to_vec();
                    *p += n;
                    Some(s)
                };
                let (Some(h), Some(d)) = (take(&mut p), take(&mut p)) else {
                    return Err(self.malformed(base, "a chunk ends inside a record"));
                };
                let f = fields(&h)
                    .ok_or_else(|| self.malformed(base, "a bad record header in a chunk"))?;
                self.chunk = Some((buf, p, base));
                return Ok(Some((f, d, base)));
            }
        }
        if self.offset >= self.len {
            return Ok(None);
        }
        let at = self.offset;
        let header = self.part(at)?;
        let data = self.part(at)?;
        let f = fields(&header)
            .ok_or_else(|| self.malformed(at, "a record header that is not name=value fields"))?;
        Ok(Some((f, data, at)))
    }

    /// The next connection or message, in file order (inside chunks too); `None` at the end.
    pub fn next_item(&mut self) -> Result<Option<BagItem>, RosError> {
        while let Some((f, data, at)) = self.next_record()? {
            let op = f.get("op").and_then(|v| v.first().copied());
            match op {
                Some(OP_CHUNK) => {
                    let compression = text(&f, "compression").unwrap_or_default();
                    let data = match crate::compression::Codec::of_bag(&compression)
                        .map_err(|e| self.malformed(at, e))?
                    {
                        None => data,
                        Some(codec) => {
                            let size = u32_field(&f, "size").ok_or_else(|| {
                                self.malformed(at, "a compressed chunk without its size")
                            })?;
                            crate::compression::decompress(codec, &data, size.into())
                                .map_err(|e| self.malformed(at, e))?
                        }
                    };
                    self.chunk = Some((data, 0, at));
                }
                Some(OP_CONNECTION) => {
                    let conn = fields(&data).ok_or_else(|| {
                        self.malformed(at, "a connection header that is not name=value fields")
                    })?;
                    let (Some(id), Some(topic), Some(ty)) = (
                        u32_field(&f, "conn"),
                        text(&f, "topic"),
                        text(&conn, "type"),
                    ) else {
                        return Err(self.malformed(at, "a connection without conn, topic or type"));
                    };
                    return Ok(Some(BagItem::Connection(Connection {
                        id,
                        topic,
                        ty,
                        definition: text(&conn, "message_definition").unwrap_or_default(),
                    })));
                }
                Some(OP_MESSAGE) => {
                    let (Some(connection), Some(t)) = (u32_field(&f, "conn"), f.get("time")) else {
                        return Err(self.malformed(at, "a message without conn or time"));
                    };
                    let Some(t) = t.get(..8) else {
                        return Err(self.malformed(at, "a message time of fewer than 8 bytes"));
                    };
                    let sec = u32::from_le_bytes([t[0], t[1], t[2], t[3]]) as f64;
                    let nsec = u32::from_le_bytes([t[4], t[5], t[6], t[7]]) as f64;
                    return Ok(Some(BagItem::Message {
                        connection,
                        time: sec + nsec * 1e-9,
                        data,
                    }));
                }
                _ => {}
            }
        }
        Ok(None)
    }
}

fn field_bytes(name: &str, value: &[u8]) -> Vec<u8> {
    let mut v = ((name.len() + 1 + value.len()) as u32)
        .to_le_bytes()
        .to_vec();
    v.extend(name.as_bytes());
    v.push(b'=');
    v.extend(value);
    v
}

fn record(header: &[(&str, Vec<u8>)], data: &[u8]) -> Vec<u8> {
    let h: Vec<u8> = header.iter().flat_map(|(n, v)| field_bytes(n, v)).collect();
    let mut out = (h.len() as u32).to_le_bytes().to_vec();
    out.extend(h);
    out.extend((data.len() as u32).to_le_bytes());
    out.extend(data);
    out
}

/// A written chunk's position, time range and per-connection message counts.
type ChunkInfo = (u64, (f64, f64), BTreeMap<u32, u32>);

/// Uncompressed chunk size the writer aims at (bytes; `rosbag record`'s default is 768 KiB):
/// a reader holds one chunk at a time.
pub const CHUNK_BYTES: usize = 768 * 1024;

/// Writes a ROS 1 bag as `rosbag record` lays it out, streamed: uncompressed chunks of about
/// [`CHUNK_BYTES`] (a connection's record in the chunk where it is first used), each followed
/// by its index data; then the index (every connection, one chunk-info record per chunk),
/// and the bag header rewritten to point at it. [`write_bag`] puts one at a path atomically.
pub struct BagWriter<W: Write + Seek> {
    out: W,
    written: u64,
    connections: Vec<Connection>,
    chunk: Vec<u8>,
    /// Per connection of the open chunk: each message's time and offset in it.
    index: BTreeMap<u32, Vec<(f64, u32)>>,
    times: Option<(f64, f64)>,
    /// Per chunk written: its position, time range and per-connection counts.
    chunks: Vec<ChunkInfo>,
    pending: Vec<u32>,
    /// How chunks are compressed (`None`: not).
    compression: Option<crate::compression::Codec>,
}

const OP_INDEX_DATA: u8 = 0x04;
/// The bag header record's size, padded (as `rosbag` writes it).
const BAG_HEADER_BYTES: usize = 4096;

fn time_bytes(t: f64) -> Vec<u8> {
    let (sec, nsec) = crate::cdr::split_time(t);
    let mut v = (sec.max(0) as u32).to_le_bytes().to_vec();
    v.extend(nsec.to_le_bytes());
    v
}

fn bag_header(index_pos: u64, connections: usize, chunks: usize) -> Vec<u8> {
    let mut h = record(
        &[
            ("op", vec![OP_BAG_HEADER]),
            ("index_pos", index_pos.to_le_bytes().to_vec()),
            ("conn_count", (connections as u32).to_le_bytes().to_vec()),
            ("chunk_count", (chunks as u32).to_le_bytes().to_vec()),
        ],
        &[],
    );
    let pad = BAG_HEADER_BYTES - h.len();
    h.truncate(h.len() - 4);
    h.extend((pad as u32).to_le_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h
}

impl<W: Write + Seek> BagWriter<W> {
    /// A writer into `out` (the version line and a placeholder bag header written).
    pub fn new(out: W) -> std::io::Result<BagWriter<W>> {
        let mut w = BagWriter {
            out,
            written: 0,
            connections: Vec::new(),
            chunk: Vec::new(),
            index: BTreeMap::new(),
            times: None,
            chunks: Vec::new(),
            pending: Vec::new(),
            compression: None,
        };
        w.raw(VERSION)?;
        w.raw(&bag_header(0, 0, 0))?;
        Ok(w)
    }

    fn raw(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.out.write_all(bytes)?;
        self.written += bytes.len() as u64;
        Ok(())
    }

    fn connection_record(c: &Connection) -> Vec<u8> {
        let data: Vec<u8> = [
            ("topic", c.topic.as_bytes().to_vec()),
            ("type", c.ty.as_bytes().to_vec()),
            ("md5sum", b"*".to_vec()),
            ("message_definition", c.definition.as_bytes().to_vec()),
        ]
        .iter()
        .flat_map(|(n, v)| field_bytes(n, v))
        .collect();
        record(
            &[
                ("op", vec![OP_CONNECTION]),
                ("conn", c.id.to_le_bytes().to_vec()),
                ("topic", c.topic.as_bytes().to_vec()),
            ],
            &data,
        )
    }

    /// Compresses the chunks from here on with `codec` (bz2 or lz4, as `rosbag record --bz2`
    /// and `--lz4` do; zstd is not a bag compression).
    pub fn with_compression(mut self, codec: crate::compression::Codec) -> Self {
        self.compression = (codec != crate::compression::Codec::Zstd).then_some(codec);
        self
    }

    /// Adds a connection on `topic` of type `ty` (`pkg/Type`) defined by `definition`.
    pub fn add_connection(&mut self, topic: &str, ty: &str, definition: &str) -> u32 {
        let id = self.connections.len() as u32;
        self.connections.push(Connection {
            id,
            topic: topic.into(),
            ty: ty.into(),
            definition: definition.into(),
        });
        self.pending.push(id);
        id
    }

    /// Adds a message received at `time` (s).
    pub fn write(&mut self, connection: u32, time: f64, data: &[u8]) -> std::io::Result<()> {
        if let Some(k) = self.pending.iter().position(|c| *c == connection) {
            self.pending.remove(k);
            if let Some(c) = self.connections.get(connection as usize) {
                self.chunk.extend(Self::connection_record(c));
            }
        }
        let offset = self.chunk.len() as u32;
        self.index
            .entry(connection)
            .or_default()
            .push((time, offset));
        self.chunk.extend(record(
            &[
                ("op", vec![OP_MESSAGE]),
                ("conn", connection.to_le_bytes().to_vec()),
                ("time", time_bytes(time)),
            ],
            data,
        ));
        self.times = Some(match self.times {
            Some((a, b)) => (a.min(time), b.max(time)),
            None => (time, time),
        });
        if self.chunk.len() >= CHUNK_BYTES {
            self.flush_chunk()?;
        }
        Ok(())
    }

    fn flush_chunk(&mut self) -> std::io::Result<()> {
        if self.chunk.is_empty() {
            return Ok(());
        }
        let pos = self.written;
        let body = match self.compression {
            Some(codec) => crate::compression::compress(codec, &self.chunk)?,
            None => self.chunk.clone(),
        };
        let name = self.compression.map_or("none", |c| c.bag_name());
        let chunk = record(
            &[
                ("op", vec![OP_CHUNK]),
                ("compression", name.as_bytes().to_vec()),
                ("size", (self.chunk.len() as u32).to_le_bytes().to_vec()),
            ],
            &body,
        );
        self.raw(&chunk)?;
        let index = std::mem::take(&mut self.index);
        for (c, entries) in &index {
            let data: Vec<u8> = entries
                .iter()
                .flat_map(|(t, off)| {
                    let mut v = time_bytes(*t);
                    v.extend(off.to_le_bytes());
                    v
                })
                .collect();
            let r = record(
                &[
                    ("op", vec![OP_INDEX_DATA]),
                    ("ver", 1u32.to_le_bytes().to_vec()),
                    ("conn", c.to_le_bytes().to_vec()),
                    ("count", (entries.len() as u32).to_le_bytes().to_vec()),
                ],
                &data,
            );
            self.raw(&r)?;
        }
        let counts = index.iter().map(|(c, e)| (*c, e.len() as u32)).collect();
        self.chunks
            .push((pos, self.times.take().unwrap_or((0.0, 0.0)), counts));
        self.chunk.clear();
        Ok(())
    }

    /// Writes the last chunk and the index, and points the bag header at it; returns the
    /// writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.flush_chunk()?;
        let index_pos = self.written;
        for c in self.connections.clone() {
            self.raw(&Self::connection_record(&c))?;
        }
        for (pos, (start, end), counts) in self.chunks.clone() {
            let mut info = Vec::new();
            for (c, n) in &counts {
                info.extend(c.to_le_bytes());
                info.extend(n.to_le_bytes());
            }
            let r = record(
                &[
                    ("op", vec![OP_CHUNK_INFO]),
                    ("ver", 1u32.to_le_bytes().to_vec()),
                    ("chunk_pos", pos.to_le_bytes().to_vec()),
                    ("start_time", time_bytes(start)),
                    ("end_time", time_bytes(end)),
                    ("count", (counts.len() as u32).to_le_bytes().to_vec()),
                ],
                &info,
            );
            self.raw(&r)?;
        }
        let header = bag_header(index_pos, self.connections.len(), self.chunks.len());
        self.out.seek(SeekFrom::Start(VERSION.len() as u64))?;
        self.out.write_all(&header)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Writes a bag at `path` with `fill` adding its connections and messages: atomically (a
/// temporary sibling renamed into place only when all of it is written), refusing an existing
/// file.
pub fn write_bag(
    path: &Path,
    fill: impl FnOnce(&mut BagWriter<BufWriter<&mut std::fs::File>>) -> std::io::Result<()>,
) -> Result<(), RosError> {
    touchtrack_io::write_file_seekable(path, touchtrack_io::Overwrite::Refuse, |file| {
        let mut w = BagWriter::new(BufWriter::new(file))?;
        fill(&mut w)?;
        w.finish()?.flush()
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compression::Codec;

    fn bag(codec: Option<Codec>) -> Vec<u8> {
        let mut w = BagWriter::new(std::io::Cursor::new(Vec::new())).unwrap();
        if let Some(c) = codec {
            w = w.with_compression(c);
        }
        let a = w.add_connection("/a", "std_msgs/Bool", "bool data\n");
        for k in 0..2000 {
            w.write(a, 1.0 + k as f64 * 0.01, &[(k % 2) as u8]).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn items(bytes: &[u8], name: &str) -> Result<Vec<BagItem>, RosError> {
        let p = std::env::temp_dir().join(format!("tt-bag-{name}-{}.bag", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        let mut r = BagReader::open(&p)?;
        let mut out = Vec::new();
        let result = loop {
            match r.next_item() {
                Ok(Some(i)) => out.push(i),
                Ok(None) => break Ok(out),
                Err(e) => break Err(e),
            }
        };
        std::fs::remove_file(&p).ok();
        result
    }

    #[test]
    fn bz2_and_lz4_bags_read_as_the_uncompressed_bag_and_corruption_is_named() {
        let plain = bag(None);
        let expected = items(&plain, "none").unwrap();
        // The connection twice: in the chunk, and in the index section after it.
        assert_eq!(expected.len(), 2002);
        for codec in [Codec::Bz2, Codec::Lz4] {
            let packed = bag(Some(codec));
            assert!(packed.len() < plain.len(), "{codec:?}");
            assert_eq!(items(&packed, codec.bag_name()).unwrap(), expected);
            // The chunk's payload starts after its header; break the middle of the file.
            let mut bad = packed.clone();
            let at = BAG_HEADER_BYTES + 200;
            bad[at..at + 32].fill(0x5A);
            let err = items(&bad, "bad").unwrap_err().to_string();
            assert!(
                err.contains("at byte") && err.contains(codec.bag_name()),
                "{err}"
            );
        }
    }
}
