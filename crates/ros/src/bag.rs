//! ROS 1 bags (format 2.0): `#ROSBAG V2.0\n`, then records of `header_len u32, header,
//! data_len u32, data`, the header a list of `len u32, name=value` fields with the record's
//! `op`. [`BagReader`] walks them in file order, one at a time, opening uncompressed chunks
//! in place; connections carry the topic, the type and the full message definition, which
//! [`crate::msg::Definitions`] parses. [`BagWriter`] writes one uncompressed chunk, its index
//! data, and the connection and chunk-info records of the index (readers such as `rosbags`
//! open it).

use crate::RosError;
use std::collections::BTreeMap;
use std::io::{BufReader, BufWriter, Read, Write};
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
                    if compression != "none" {
                        return Err(self.malformed(
                            at,
                            format!(
                                "a chunk compressed with {compression:?}: only uncompressed bags are \
                                 read (`rosbag decompress` writes one)"
                            ),
                        ));
                    }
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

/// Writes a ROS 1 bag: connections and messages into one uncompressed chunk, then the
/// connection and chunk-info records of the index.
pub struct BagWriter {
    path: PathBuf,
    connections: Vec<Connection>,
    chunk: Vec<u8>,
    counts: BTreeMap<u32, u32>,
    times: Option<(f64, f64)>,
    /// Per connection: each message's time and offset in the chunk (the index data).
    index: BTreeMap<u32, Vec<(f64, u32)>>,
}

const OP_INDEX_DATA: u8 = 0x04;

fn time_bytes(t: f64) -> Vec<u8> {
    let (sec, nsec) = crate::cdr::split_time(t);
    let mut v = (sec.max(0) as u32).to_le_bytes().to_vec();
    v.extend(nsec.to_le_bytes());
    v
}

impl BagWriter {
    /// A writer for `path`.
    pub fn new(path: &Path) -> BagWriter {
        BagWriter {
            path: path.to_path_buf(),
            connections: Vec::new(),
            chunk: Vec::new(),
            counts: BTreeMap::new(),
            times: None,
            index: BTreeMap::new(),
        }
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

    /// Adds a connection on `topic` of type `ty` (`pkg/Type`) defined by `definition`.
    pub fn add_connection(&mut self, topic: &str, ty: &str, definition: &str) -> u32 {
        let c = Connection {
            id: self.connections.len() as u32,
            topic: topic.into(),
            ty: ty.into(),
            definition: definition.into(),
        };
        self.chunk.extend(Self::connection_record(&c));
        let id = c.id;
        self.connections.push(c);
        id
    }

    /// Adds a message received at `time` (s).
    pub fn write(&mut self, connection: u32, time: f64, data: &[u8]) {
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
        *self.counts.entry(connection).or_default() += 1;
        self.times = Some(match self.times {
            Some((a, b)) => (a.min(time), b.max(time)),
            None => (time, time),
        });
    }

    /// Writes the file (atomically: a temporary file renamed).
    pub fn finish(self) -> Result<(), RosError> {
        let header_len = 4096usize;
        let chunk_pos = (VERSION.len() + header_len) as u64;
        let chunk = record(
            &[
                ("op", vec![OP_CHUNK]),
                ("compression", b"none".to_vec()),
                ("size", (self.chunk.len() as u32).to_le_bytes().to_vec()),
            ],
            &self.chunk,
        );
        let index_data: Vec<u8> = self
            .index
            .iter()
            .flat_map(|(c, entries)| {
                let data: Vec<u8> = entries
                    .iter()
                    .flat_map(|(t, off)| {
                        let mut v = time_bytes(*t);
                        v.extend(off.to_le_bytes());
                        v
                    })
                    .collect();
                record(
                    &[
                        ("op", vec![OP_INDEX_DATA]),
                        ("ver", 1u32.to_le_bytes().to_vec()),
                        ("conn", c.to_le_bytes().to_vec()),
                        ("count", (entries.len() as u32).to_le_bytes().to_vec()),
                    ],
                    &data,
                )
            })
            .collect();
        let index_pos = chunk_pos + (chunk.len() + index_data.len()) as u64;
        let mut bag_header = record(
            &[
                ("op", vec![OP_BAG_HEADER]),
                ("index_pos", index_pos.to_le_bytes().to_vec()),
                (
                    "conn_count",
                    (self.connections.len() as u32).to_le_bytes().to_vec(),
                ),
                ("chunk_count", 1u32.to_le_bytes().to_vec()),
            ],
            &[],
        );
        // The bag header record is padded to 4096 bytes with spaces in its data.
        let pad = header_len - bag_header.len();
        bag_header.truncate(bag_header.len() - 4);
        bag_header.extend((pad as u32).to_le_bytes());
        bag_header.extend(std::iter::repeat_n(b' ', pad));
        let (start, end) = self.times.unwrap_or((0.0, 0.0));
        let mut info = Vec::new();
        for (c, n) in &self.counts {
            info.extend(c.to_le_bytes());
            info.extend(n.to_le_bytes());
        }
        let chunk_info = record(
            &[
                ("op", vec![OP_CHUNK_INFO]),
                ("ver", 1u32.to_le_bytes().to_vec()),
                ("chunk_pos", chunk_pos.to_le_bytes().to_vec()),
                ("start_time", time_bytes(start)),
                ("end_time", time_bytes(end)),
                ("count", (self.counts.len() as u32).to_le_bytes().to_vec()),
            ],
            &info,
        );
        let name = self
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = self.path.with_file_name(format!(".{name}.tmp"));
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| RosError::Io { path, source }
        };
        let mut out = BufWriter::new(std::fs::File::create(&tmp).map_err(io(&tmp))?);
        out.write_all(VERSION).map_err(io(&tmp))?;
        out.write_all(&bag_header).map_err(io(&tmp))?;
        out.write_all(&chunk).map_err(io(&tmp))?;
        out.write_all(&index_data).map_err(io(&tmp))?;
        for c in &self.connections {
            out.write_all(&Self::connection_record(c))
                .map_err(io(&tmp))?;
        }
        out.write_all(&chunk_info).map_err(io(&tmp))?;
        out.flush().map_err(io(&tmp))?;
        drop(out);
        std::fs::rename(&tmp, &self.path).map_err(io(&self.path))
    }
}
