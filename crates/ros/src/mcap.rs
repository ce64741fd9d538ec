//! The MCAP container (mcap.dev, format version 0): a magic, then records `opcode u8, length
//! u64, content`, little-endian throughout. [`McapReader`] walks a file's records one at a
//! time (uncompressed chunks opened in place), yielding schemas, channels and messages;
//! [`McapWriter`] writes an unchunked file with a summary (schemas, channels, statistics) so
//! viewers list the topics without a scan.

use crate::RosError;
use std::collections::BTreeMap;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};

/// The 8 bytes an MCAP file starts and ends with.
pub const MAGIC: [u8; 8] = [0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n'];

const OP_HEADER: u8 = 0x01;
const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_STATISTICS: u8 = 0x0B;
const OP_DATA_END: u8 = 0x0F;

/// Largest record read into memory (bytes): a tactile image is a few hundred kB, a chunk a
/// few MB; a length beyond this is a corrupt file, not a record.
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// How a channel's messages are serialised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MessageEncoding {
    /// ROS 2 CDR, schemas in `ros2msg`.
    Cdr,
    /// ROS 1 serialisation, schemas in `ros1msg`.
    Ros1,
}

/// A schema: how a channel's messages are defined.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Schema {
    /// Id within the file.
    pub id: u16,
    /// The message type, e.g. `geometry_msgs/msg/PoseStamped`.
    pub name: String,
    /// `ros2msg`, `ros1msg`, …
    pub encoding: String,
    /// The definition.
    pub data: Vec<u8>,
}

/// A channel: one topic's messages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    /// Id within the file.
    pub id: u16,
    /// Its schema's id (0: none).
    pub schema_id: u16,
    /// The topic.
    pub topic: String,
    /// `cdr`, `ros1`, `json`, …
    pub message_encoding: String,
}

/// One message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    /// Its channel's id.
    pub channel_id: u16,
    /// Receive time (ns since an arbitrary epoch, usually unix).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// The encoded message.
    pub data: Vec<u8>,
}

/// What [`McapReader::next_item`] yields.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Item {
    /// A schema record.
    Schema(Schema),
    /// A channel record.
    Channel(Channel),
    /// A message record.
    Message(Message),
}

/// Reads an MCAP file's records in order, one at a time.
pub struct McapReader {
    path: PathBuf,
    file: BufReader<std::fs::File>,
    offset: u64,
    len: u64,
    /// Records of the chunk being read, and where in it.
    chunk: Option<(Vec<u8>, usize, u64)>,
    done: bool,
}

fn take<'a>(buf: &'a [u8], at: &mut usize, n: usize) -> Option<&'a [u8]> {
    let s = buf.get(*at..at.checked_add(n)?)?;
    *at += n;
    Some(s)
}

fn u16_at(buf: &[u8], at: &mut usize) -> Option<u16> {
    take(buf, at, 2).map(|b| u16::from_le_bytes([b[0], b[1]]))
}

fn u32_at(buf: &[u8], at: &mut usize) -> Option<u32> {
    take(buf, at, 4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

fn u64_at(buf: &[u8], at: &mut usize) -> Option<u64> {
    take(buf, at, 8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
}

fn string_at(buf: &[u8], at: &mut usize) -> Option<String> {
    let n = u32_at(buf, at)? as usize;
    take(buf, at, n).map(|b| String::from_utf8_lossy(b).into_owned())
}

fn bytes_u32_at(buf: &[u8], at: &mut usize) -> Option<Vec<u8>> {
    let n = u32_at(buf, at)? as usize;
    take(buf, at, n).map(<[u8]>::to_vec)
}

impl McapReader {
    /// Opens `path` and checks its magic.
    pub fn open(path: &Path) -> Result<McapReader, RosError> {
        let io = |source| RosError::Io {
            path: path.to_path_buf(),
            source,
        };
        let file = std::fs::File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let mut file = BufReader::new(file);
        let mut magic = [0u8; 8];
        if len < 8 || file.read_exact(&mut magic).is_err() || magic != MAGIC {
            return Err(RosError::Malformed {
                path: path.to_path_buf(),
                offset: 0,
                problem: "not an MCAP file (no MCAP magic)".into(),
            });
        }
        Ok(McapReader {
            path: path.to_path_buf(),
            file,
            offset: 8,
            len,
            chunk: None,
            done: false,
        })
    }

    fn malformed(&self, offset: u64, problem: impl Into<String>) -> RosError {
        RosError::Malformed {
            path: self.path.clone(),
            offset,
            problem: problem.into(),
        }
    }

    /// The next record from the file itself: `(opcode, content, offset)`; `None` at the
    /// footer or the end.
    fn next_record(&mut self) -> Result<Option<(u8, Vec<u8>, u64)>, RosError> {
        if self.done {
            return Ok(None);
        }
        let at = self.offset;
        if at + 9 > self.len {
            return Err(self.malformed(at, "the file ends inside a record (truncated: no footer)"));
        }
        let mut head = [0u8; 9];
        self.file
            .read_exact(&mut head)
            .map_err(|e| self.malformed(at, format!("reading a record header: {e}")))?;
        let op = head[0];
        let n = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        if n > MAX_RECORD_BYTES || at + 9 + n > self.len {
            return Err(self.malformed(
                at,
                format!(
                    "record 0x{op:02x} claims {n} bytes but the file has {} after it (truncated or corrupt)",
                    self.len.saturating_sub(at + 9)
                ),
            ));
        }
        let mut content = vec![0u8; n as usize];
        self.file
            .read_exact(&mut content)
            .map_err(|e| self.malformed(at, format!("reading a record: {e}")))?;
        self.offset = at + 9 + n;
        if op == OP_FOOTER {
            self.done = true;
            return Ok(None);
        }
        Ok(Some((op, content, at)))
    }

    /// The next schema, channel or message, in file order (inside chunks too); `None` at the
    /// end of the data.
    pub fn next_item(&mut self) -> Result<Option<Item>, RosError> {
        loop {
            let (op, content, at) = match self.chunk.take() {
                Some((records, pos, base)) if pos < records.len() => {
                    let mut p = pos;
                    let (Some(op), Some(n)) = (
                        records.get(p).copied(),
                        records
                            .get(p + 1..p + 9)
                            .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])) as usize),
                    ) else {
                        return Err(self.malformed(base, "a chunk ends inside a record header"));
                    };
                    p += 9;
                    let Some(body) = records.get(p..p.saturating_add(n)) else {
                        return Err(self.malformed(base, "a chunk ends inside a record"));
                    };
                    let body = body.to_vec();
                    self.chunk = Some((records, p + n, base));
                    (op, body, base)
                }
                Some(_) => continue,
                None => match self.next_record()? {
                    Some(r) => r,
                    None => return Ok(None),
                },
            };
            if let Some(item) = self.parse(op, &content, at)? {
                return Ok(Some(item));
            }
        }
    }

    fn parse(&mut self, op: u8, c: &[u8], at: u64) -> Result<Option<Item>, RosError> {
        let bad = |what: &str| self.malformed(at, format!("a {what} record is cut short"));
        let mut p = 0;
        match op {
            OP_SCHEMA => {
                let id = u16_at(c, &mut p).ok_or_else(|| bad("schema"))?;
                let name = string_at(c, &mut p).ok_or_else(|| bad("schema"))?;
                let encoding = string_at(c, &mut p).ok_or_else(|| bad("schema"))?;
                let data = bytes_u32_at(c, &mut p).ok_or_else(|| bad("schema"))?;
                Ok(Some(Item::Schema(Schema {
                    id,
                    name,
                    encoding,
                    data,
                })))
            }
            OP_CHANNEL => {
                let id = u16_at(c, &mut p).ok_or_else(|| bad("channel"))?;
                let schema_id = u16_at(c, &mut p).ok_or_else(|| bad("channel"))?;
                let topic = string_at(c, &mut p).ok_or_else(|| bad("channel"))?;
                let message_encoding = string_at(c, &mut p).ok_or_else(|| bad("channel"))?;
                Ok(Some(Item::Channel(Channel {
                    id,
                    schema_id,
                    topic,
                    message_encoding,
                })))
            }
            OP_MESSAGE => {
                let channel_id = u16_at(c, &mut p).ok_or_else(|| bad("message"))?;
                let _sequence = u32_at(c, &mut p).ok_or_else(|| bad("message"))?;
                let log_time = u64_at(c, &mut p).ok_or_else(|| bad("message"))?;
                let publish_time = u64_at(c, &mut p).ok_or_else(|| bad("message"))?;
                Ok(Some(Item::Message(Message {
                    channel_id,
                    log_time,
                    publish_time,
                    data: c[p..].to_vec(),
                })))
            }
            OP_CHUNK => {
                let _start = u64_at(c, &mut p).ok_or_else(|| bad("chunk"))?;
                let _end = u64_at(c, &mut p).ok_or_else(|| bad("chunk"))?;
                let size = u64_at(c, &mut p).ok_or_else(|| bad("chunk"))?;
                let _crc = u32_at(c, &mut p).ok_or_else(|| bad("chunk"))?;
                let compression = string_at(c, &mut p).ok_or_else(|| bad("chunk"))?;
                let n = u64_at(c, &mut p).ok_or_else(|| bad("chunk"))? as usize;
                let records = take(c, &mut p, n).ok_or_else(|| bad("chunk"))?;
                let records = match crate::compression::Codec::of_mcap(&compression)
                    .map_err(|e| self.malformed(at, e))?
                {
                    None => records.to_vec(),
                    Some(codec) => crate::compression::decompress(codec, records, size)
                        .map_err(|e| self.malformed(at, e))?,
                };
                self.chunk = Some((records, 0, at));
                Ok(None)
            }
            OP_DATA_END => {
                // The summary after it repeats what the data section had.
                self.done = true;
                self.chunk = None;
                Ok(None)
            }
            _ => Ok(None),
        }
    }
}

/// Writes an MCAP file into `W`: schemas and channels as they are added, messages in order,
/// then the summary (schemas, channels, statistics) and the footer. Unchunked and
/// uncompressed, so any reader opens it. [`write_mcap`] puts one at a path atomically.
pub struct McapWriter<W: Write> {
    out: W,
    written: u64,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    counts: BTreeMap<u16, u64>,
    times: Option<(u64, u64)>,
    sequence: u32,
}

fn put_string(buf: &mut Vec<u8>, s: &str) {
    buf.extend((s.len() as u32).to_le_bytes());
    buf.extend(s.as_bytes());
}

impl<W: Write> McapWriter<W> {
    /// A writer into `out` (the magic and the header written) for the `profile` (`ros2`).
    pub fn new(out: W, profile: &str) -> std::io::Result<McapWriter<W>> {
        let mut w = McapWriter {
            out,
            written: 0,
            schemas: Vec::new(),
            channels: Vec::new(),
            counts: BTreeMap::new(),
            times: None,
            sequence: 0,
        };
        w.raw(&MAGIC)?;
        let mut h = Vec::new();
        put_string(&mut h, profile);
        put_string(&mut h, concat!("touchtrack ", env!("CARGO_PKG_VERSION")));
        w.record(OP_HEADER, &h)?;
        Ok(w)
    }

    fn raw(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.out.write_all(bytes)?;
        self.written += bytes.len() as u64;
        Ok(())
    }

    fn record(&mut self, op: u8, content: &[u8]) -> std::io::Result<()> {
        let mut head = [0u8; 9];
        head[0] = op;
        head[1..].copy_from_slice(&(content.len() as u64).to_le_bytes());
        self.raw(&head)?;
        self.raw(content)
    }

    fn schema_record(s: &Schema) -> Vec<u8> {
        let mut c = Vec::new();
        c.extend(s.id.to_le_bytes());
        put_string(&mut c, &s.name);
        put_string(&mut c, &s.encoding);
        c.extend((s.data.len() as u32).to_le_bytes());
        c.extend(&s.data);
        c
    }

    fn channel_record(ch: &Channel) -> Vec<u8> {
        let mut c = Vec::new();
        c.extend(ch.id.to_le_bytes());
        c.extend(ch.schema_id.to_le_bytes());
        put_string(&mut c, &ch.topic);
        put_string(&mut c, &ch.message_encoding);
        c.extend(0u32.to_le_bytes()); // no metadata
        c
    }

    /// Adds a channel on `topic` of message type `schema_name` defined by `definition`
    /// (`ros2msg` text), CDR-encoded; returns its id. One schema per type.
    pub fn add_channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        definition: &str,
    ) -> std::io::Result<u16> {
        self.add_channel_encoded(topic, schema_name, definition, MessageEncoding::Cdr)
    }

    /// [`McapWriter::add_channel`] with the messages in `encoding`: `ros1` channels carry a
    /// `ros1msg` schema (the definition as a ROS 1 bag's connection header holds it) and
    /// ROS 1-serialised messages, as `mcap convert` writes a ROS 1 bag.
    pub fn add_channel_encoded(
        &mut self,
        topic: &str,
        schema_name: &str,
        definition: &str,
        encoding: MessageEncoding,
    ) -> std::io::Result<u16> {
        let (schema_encoding, message_encoding) = match encoding {
            MessageEncoding::Cdr => ("ros2msg", "cdr"),
            MessageEncoding::Ros1 => ("ros1msg", "ros1"),
        };
        let found = self
            .schemas
            .iter()
            .find(|s| s.name == schema_name && s.encoding == schema_encoding);
        let schema_id = match found {
            Some(s) => s.id,
            None => {
                let s = Schema {
                    id: self.schemas.len() as u16 + 1,
                    name: schema_name.into(),
                    encoding: schema_encoding.into(),
                    data: definition.as_bytes().to_vec(),
                };
                self.record(OP_SCHEMA, &Self::schema_record(&s))?;
                let id = s.id;
                self.schemas.push(s);
                id
            }
        };
        let ch = Channel {
            id: self.channels.len() as u16 + 1,
            schema_id,
            topic: topic.into(),
            message_encoding: message_encoding.into(),
        };
        self.record(OP_CHANNEL, &Self::channel_record(&ch))?;
        let id = ch.id;
        self.channels.push(ch);
        Ok(id)
    }

    /// Writes one message on `channel` at `time_ns` (log and publish time).
    pub fn write(&mut self, channel: u16, time_ns: u64, data: &[u8]) -> std::io::Result<()> {
        let mut c = Vec::with_capacity(22 + data.len());
        c.extend(channel.to_le_bytes());
        c.extend(self.sequence.to_le_bytes());
        c.extend(time_ns.to_le_bytes());
        c.extend(time_ns.to_le_bytes());
        c.extend(data);
        self.sequence = self.sequence.wrapping_add(1);
        *self.counts.entry(channel).or_default() += 1;
        self.times = Some(match self.times {
            Some((a, b)) => (a.min(time_ns), b.max(time_ns)),
            None => (time_ns, time_ns),
        });
        self.record(OP_MESSAGE, &c)
    }

    /// Writes the summary, the footer and the closing magic; returns the writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        self.record(OP_DATA_END, &0u32.to_le_bytes())?;
        let summary_start = self.written;
        for s in std::mem::take(&mut self.schemas) {
            self.record(OP_SCHEMA, &Self::schema_record(&s))?;
            self.schemas.push(s);
        }
        for ch in std::mem::take(&mut self.channels) {
            self.record(OP_CHANNEL, &Self::channel_record(&ch))?;
            self.channels.push(ch);
        }
        let mut st = Vec::new();
        st.extend(self.counts.values().sum::<u64>().to_le_bytes());
        st.extend((self.schemas.len() as u16).to_le_bytes());
        st.extend((self.channels.len() as u32).to_le_bytes());
        st.extend([0u8; 12]); // attachments, metadata, chunks
        let (a, b) = self.times.unwrap_or((0, 0));
        st.extend(a.to_le_bytes());
        st.extend(b.to_le_bytes());
        st.extend(((self.counts.len() * 10) as u32).to_le_bytes());
        for (ch, n) in &self.counts {
            st.extend(ch.to_le_bytes());
            st.extend(n.to_le_bytes());
        }
        self.record(OP_STATISTICS, &st)?;
        let mut footer = Vec::new();
        footer.extend(summary_start.to_le_bytes());
        footer.extend(0u64.to_le_bytes()); // no summary offsets
        footer.extend(0u32.to_le_bytes()); // no CRC
        self.record(OP_FOOTER, &footer)?;
        self.raw(&MAGIC)?;
        self.out.flush()?;
        Ok(self.out)
    }
}

/// Writes an MCAP at `path` with `fill` adding its channels and messages: atomically (a
/// temporary sibling renamed into place only when all of it is written), refusing an existing
/// file.
pub fn write_mcap(
    path: &Path,
    fill: impl FnOnce(&mut McapWriter<&mut dyn Write>) -> std::io::Result<()>,
) -> Result<(), RosError> {
    touchtrack_io::write_file_with(path, touchtrack_io::Overwrite::Refuse, |out| {
        let mut w = McapWriter::new(out, "ros2")?;
        fill(&mut w)?;
        w.finish().map(|_| ())
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("tt-mcap-{name}-{}.mcap", std::process::id()));
        std::fs::remove_file(&p).ok();
        p
    }

    #[test]
    fn a_written_file_reads_back_in_order() {
        let p = temp("roundtrip");
        let mut b = 0;
        write_mcap(&p, |w| {
            let a = w.add_channel("/a", "std_msgs/msg/Bool", "bool data\n")?;
            b = w.add_channel("/b", "std_msgs/msg/Bool", "bool data\n")?;
            w.write(a, 5, &[0, 1, 0, 0, 1])?;
            w.write(b, 7, &[0, 1, 0, 0, 0])
        })
        .unwrap();
        // An existing file is refused, not replaced.
        assert!(write_mcap(&p, |_| Ok(())).is_err());
        let mut r = McapReader::open(&p).unwrap();
        let mut items = Vec::new();
        while let Some(i) = r.next_item().unwrap() {
            items.push(i);
        }
        // One schema for both channels, then the two messages; the summary is not repeated.
        assert_eq!(items.len(), 5, "{items:?}");
        assert!(matches!(&items[0], Item::Schema(s) if s.name == "std_msgs/msg/Bool"));
        assert!(matches!(&items[2], Item::Channel(c) if c.topic == "/b" && c.schema_id == 1));
        assert!(
            matches!(&items[4], Item::Message(m) if m.channel_id == b && m.log_time == 7 && m.data == [0, 1, 0, 0, 0])
        );
        std::fs::remove_file(&p).ok();
    }

    #[test]
    fn a_truncated_or_foreign_file_is_refused_with_its_offset() {
        let p = temp("cut");
        write_mcap(&p, |w| {
            let a = w.add_channel("/a", "std_msgs/msg/Bool", "bool data\n")?;
            w.write(a, 5, &[0, 1, 0, 0, 1])
        })
        .unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..40]).unwrap();
        let mut r = McapReader::open(&p).unwrap();
        let err = loop {
            match r.next_item() {
                Ok(Some(_)) => continue,
                Ok(None) => panic!("a truncated file read to the end"),
                Err(e) => break e.to_string(),
            }
        };
        assert!(
            err.contains("at byte") && err.contains("truncated"),
            "{err}"
        );
        std::fs::write(&p, b"{\"tip_pose\": []}").unwrap();
        let err = McapReader::open(&p).err().unwrap().to_string();
        assert!(err.contains("not an MCAP file"), "{err}");
        std::fs::remove_file(&p).ok();
    }

    /// `bytes` (an unchunked file) with its data records moved into one chunk compressed by
    /// `codec`: magic, header, the chunk, then the rest from the data end on.
    fn chunked(bytes: &[u8], codec: crate::compression::Codec, name: &str) -> Vec<u8> {
        let record_end = |at: usize| {
            let n = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
            at + 9 + n
        };
        let header_end = record_end(MAGIC.len());
        let mut end = header_end;
        while bytes[end] != OP_DATA_END {
            end = record_end(end);
        }
        let records = &bytes[header_end..end];
        let packed = crate::compression::compress(codec, records).unwrap();
        let mut content = Vec::new();
        content.extend(0u64.to_le_bytes());
        content.extend(u64::MAX.to_le_bytes());
        content.extend((records.len() as u64).to_le_bytes());
        content.extend(0u32.to_le_bytes());
        put_string(&mut content, name);
        content.extend((packed.len() as u64).to_le_bytes());
        content.extend(&packed);
        let mut out = bytes[..header_end].to_vec();
        out.push(OP_CHUNK);
        out.extend((content.len() as u64).to_le_bytes());
        out.extend(content);
        out.extend(&bytes[end..]);
        out
    }

    fn items(p: &Path) -> Result<Vec<Item>, RosError> {
        let mut r = McapReader::open(p)?;
        let mut items = Vec::new();
        while let Some(i) = r.next_item()? {
            items.push(i);
        }
        Ok(items)
    }

    #[test]
    fn zstd_and_lz4_chunks_read_as_the_uncompressed_file_and_corruption_is_named() {
        let p = temp("plain");
        write_mcap(&p, |w| {
            let a = w.add_channel("/a", "std_msgs/msg/Bool", "bool data\n")?;
            for t in 0..500 {
                w.write(a, t, &[0, 1, 0, 0, (t % 2) as u8])?;
            }
            Ok(())
        })
        .unwrap();
        let plain = std::fs::read(&p).unwrap();
        let expected = items(&p).unwrap();
        assert_eq!(expected.len(), 502);
        for (codec, name) in [
            (crate::compression::Codec::Zstd, "zstd"),
            (crate::compression::Codec::Lz4, "lz4"),
        ] {
            let q = temp(name);
            let packed = chunked(&plain, codec, name);
            std::fs::write(&q, &packed).unwrap();
            assert_eq!(items(&q).unwrap(), expected, "{name}");
            // Corrupt the compressed payload: a clear error at the chunk's offset.
            let mut bad = packed.clone();
            let at = bad.len() - 200;
            bad[at..at + 16].fill(0xAB);
            std::fs::write(&q, &bad).unwrap();
            let err = items(&q).unwrap_err().to_string();
            assert!(err.contains("at byte") && err.contains(name), "{err}");
            std::fs::remove_file(&q).ok();
        }
        let q = temp("brotli");
        std::fs::write(
            &q,
            chunked(&plain, crate::compression::Codec::Lz4, "brotli"),
        )
        .unwrap();
        let err = items(&q).unwrap_err().to_string();
        assert!(err.contains("\"brotli\""), "{err}");
        std::fs::remove_file(&q).ok();
        std::fs::remove_file(&p).ok();
    }
}
