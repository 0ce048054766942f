//! Streaming MCAP reading: messages one at a time, in file order, from a
//! file read in pieces (bounded memory: the largest chunk, not the file).
//!
//! Nothing in a file is trusted before it is checked: a chunk is buffered
//! and its CRC validated before any of its messages is yielded, and no
//! record (compressed or decompressed) may be longer than
//! [`record_limit`] — a damaged length field is an error, not a giant
//! allocation. A file that ends early or is damaged yields everything before
//! the damage, then reports where reading stopped.

use super::{BagError, BagMessage};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::HashMap;
use std::fs::File;
use std::io::Read;
use std::path::Path;

/// The longest record accepted, for a file of `file_len` bytes: our writer
/// makes 4 MB chunks; zstd rarely compresses them more than 64×.
pub fn record_limit(file_len: u64) -> usize {
    (file_len.saturating_mul(64)).clamp(64 << 20, 1 << 30) as usize
}

/// A schema of the bag: its name (the ROS type) and its text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SchemaInfo {
    pub name: String,
    pub encoding: String,
    pub text: String,
}

/// A channel of the bag: topic, ROS type and metadata (rosbag2 keeps the
/// offered QoS there).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelMeta {
    pub topic: String,
    pub ros_type: String,
    pub metadata: std::collections::BTreeMap<String, String>,
}

/// Reads a bag's messages in order.
pub struct BagReader {
    file: File,
    path: String,
    reader: LinearReader,
    schemas: HashMap<u16, SchemaInfo>,
    channels: HashMap<u16, ChannelMeta>,
    /// Why reading stopped early, once it did.
    pub stopped: Option<String>,
    /// Bytes fed to the parser so far.
    pub offset: u64,
    /// Messages on channels that were never declared.
    pub orphans: u64,
    /// The metadata records read so far, by name (a later one of the same
    /// name replaces an earlier).
    pub metadata: std::collections::BTreeMap<String, std::collections::BTreeMap<String, String>>,
    finished: bool,
}

impl BagReader {
    /// Opens `path`; an error if it is not an MCAP file.
    pub fn open(path: &Path) -> Result<BagReader, BagError> {
        let p = path.display().to_string();
        let io = |e: std::io::Error| BagError::Io {
            path: p.clone(),
            message: e.to_string(),
        };
        let mut file = File::open(path).map_err(io)?;
        let len = file.metadata().map_err(io)?.len();
        let mut magic = [0u8; 8];
        let n = file.read(&mut magic).map_err(io)?;
        if n < 8 || magic != *mcap::MAGIC {
            return Err(BagError::Format {
                path: p,
                message: "does not start with the MCAP magic bytes".into(),
            });
        }
        let reader = LinearReader::new_with_options(
            LinearReaderOptions::default()
                .with_skip_start_magic(true)
                .with_prevalidate_chunk_crcs(true)
                .with_record_length_limit(record_limit(len)),
        );
        Ok(BagReader {
            file,
            path: p,
            reader,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            stopped: None,
            offset: 8,
            orphans: 0,
            metadata: Default::default(),
            finished: false,
        })
    }

    /// The bag's path (for messages).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The schemas read so far.
    pub fn schemas(&self) -> impl Iterator<Item = &SchemaInfo> {
        self.schemas.values()
    }

    /// The channels read so far.
    pub fn channels(&self) -> impl Iterator<Item = &ChannelMeta> {
        self.channels.values()
    }

    fn stop(&mut self, why: String) -> Option<BagMessage> {
        self.stopped = Some(format!(
            "{}: reading stopped near byte {}: {why}",
            self.path, self.offset
        ));
        self.finished = true;
        None
    }

    /// The next message, or `None` at the end (see [`Self::stopped`]).
    pub fn next_message(&mut self) -> Option<BagMessage> {
        if self.finished {
            return None;
        }
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.finished = true;
                    return None;
                }
                Some(Err(e)) => return self.stop(e.to_string()),
                Some(Ok(e)) => e,
            };
            match event {
                LinearReadEvent::ReadRequest(need) => {
                    let buf = self.reader.insert(need.clamp(1, 1 << 20));
                    match self.file.read(buf) {
                        Ok(0) => {
                            self.reader.notify_read(0);
                            // A file that ends without its footer (a killed
                            // recorder): everything so far was yielded.
                            return self.stop("the file ends early (no footer)".into());
                        }
                        Ok(n) => {
                            self.offset += n as u64;
                            self.reader.notify_read(n);
                        }
                        Err(e) => {
                            self.reader.notify_read(0);
                            return self.stop(e.to_string());
                        }
                    }
                }
                LinearReadEvent::Record { data, opcode } => match opcode {
                    // The three records a reader of messages needs, parsed
                    // here: the mcap crate's parser reserves whatever a
                    // string's length field says before checking it.
                    OP_SCHEMA => match parse_schema(data) {
                        Some((id, schema)) => {
                            self.schemas.insert(id, schema);
                        }
                        None => return self.stop("a damaged schema record".into()),
                    },
                    OP_CHANNEL => match parse_channel(data) {
                        Some((id, schema, topic, metadata)) => {
                            let ros_type = self
                                .schemas
                                .get(&schema)
                                .map(|s| s.name.clone())
                                .unwrap_or_default();
                            self.channels.insert(
                                id,
                                ChannelMeta {
                                    topic,
                                    ros_type,
                                    metadata,
                                },
                            );
                        }
                        None => return self.stop("a damaged channel record".into()),
                    },
                    OP_MESSAGE => {
                        let Some((channel, log_time, publish_time, body)) = parse_message(data)
                        else {
                            return self.stop("a damaged message record".into());
                        };
                        let Some(c) = self.channels.get(&channel) else {
                            self.orphans += 1;
                            continue;
                        };
                        return Some(BagMessage {
                            topic: c.topic.clone(),
                            ros_type: c.ros_type.clone(),
                            log_time,
                            publish_time,
                            data: body.to_vec(),
                        });
                    }
                    OP_METADATA => {
                        let mut f = Fields(data);
                        match f.string().zip(f.map()) {
                            Some((name, map)) => {
                                self.metadata.insert(name, map);
                            }
                            None => return self.stop("a damaged metadata record".into()),
                        }
                    }
                    OP_FOOTER => {
                        self.finished = true;
                        return None;
                    }
                    _ => {}
                },
            }
        }
    }
}

pub(super) const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
pub(super) const OP_METADATA: u8 = 0x0C;
pub(super) const OP_METADATA_INDEX: u8 = 0x0D;

/// Little-endian fields of one record body, every length checked against
/// what is left.
pub(super) struct Fields<'a>(pub(super) &'a [u8]);

impl<'a> Fields<'a> {
    pub(super) fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if n > self.0.len() {
            return None;
        }
        let (a, b) = self.0.split_at(n);
        self.0 = b;
        Some(a)
    }
    pub(super) fn u16(&mut self) -> Option<u16> {
        Some(u16::from_le_bytes(self.take(2)?.try_into().ok()?))
    }
    pub(super) fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    pub(super) fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    pub(super) fn string(&mut self) -> Option<String> {
        let n = self.u32()? as usize;
        String::from_utf8(self.take(n)?.to_vec()).ok()
    }
    /// A string map: its byte length, then key / value strings.
    pub(super) fn map(&mut self) -> Option<std::collections::BTreeMap<String, String>> {
        let n = self.u32()? as usize;
        let mut m = Fields(self.take(n)?);
        let mut map = std::collections::BTreeMap::new();
        while !m.0.is_empty() {
            let k = m.string()?;
            let v = m.string()?;
            map.insert(k, v);
        }
        Some(map)
    }
}

/// Schema: id, name, encoding, data.
fn parse_schema(b: &[u8]) -> Option<(u16, SchemaInfo)> {
    let mut f = Fields(b);
    let id = f.u16()?;
    let name = f.string()?;
    let encoding = f.string()?;
    let n = f.u32()? as usize;
    let text = String::from_utf8_lossy(f.take(n)?).into_owned();
    Some((
        id,
        SchemaInfo {
            name,
            encoding,
            text,
        },
    ))
}

type ChannelFields = (u16, u16, String, std::collections::BTreeMap<String, String>);

/// Channel: id, schema id, topic, message encoding, metadata (a byte
/// length, then key/value strings).
fn parse_channel(b: &[u8]) -> Option<ChannelFields> {
    let mut f = Fields(b);
    let id = f.u16()?;
    let schema = f.u16()?;
    let topic = f.string()?;
    let _encoding = f.string()?;
    let metadata = f.map()?;
    Some((id, schema, topic, metadata))
}

/// Message: channel, sequence, log time, publish time, then the data.
fn parse_message(b: &[u8]) -> Option<(u16, u64, u64, &[u8])> {
    let mut f = Fields(b);
    let channel = f.u16()?;
    let _sequence = f.u32()?;
    let log_time = f.u64()?;
    let publish_time = f.u64()?;
    Some((channel, log_time, publish_time, f.0))
}

impl Iterator for BagReader {
    type Item = BagMessage;
    fn next(&mut self) -> Option<BagMessage> {
        self.next_message()
    }
}
