//! rosbag2-compatible MCAP (SPEC §2.8): profile `ros2`, `ros2msg` schemas
//! with the full `.msg` text and dependencies, `cdr` messages (the exact
//! wire bytes), channel metadata with the offered QoS, zstd chunks, and the
//! `rosbag2` metadata record. Chunks are flushed at least every couple of
//! seconds, so a killed recorder leaves a file readable up to its last
//! complete chunk; the reader reports where such a file ends.

pub mod eval;
pub mod folder;
pub mod mend;
pub mod params;
pub mod reader;
pub mod stats;
pub mod verify;

pub use reader::BagReader;

/// The metadata record holding the run's parameters files (node name →
/// the YAML the launcher gave that node), written first in every bag file
/// of a run: what `bag verify` replays the learner with.
pub const PARAMS_RECORD: &str = "empower.params";

use crate::transport::topics::Topic;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{path}: {message}")]
    Io { path: String, message: String },
    #[error("{path}: not an MCAP file or damaged before any message: {message}")]
    Format { path: String, message: String },
    #[error("bag has no channel for topic {0}")]
    UnknownTopic(String),
}

/// The QoS a topic's publishers offer, in rosbag2's YAML (bag version 9).
pub fn offered_qos_yaml(topic: &Topic) -> String {
    let (history, depth, durability) = if topic.qos.latched {
        ("keep_last", 1, "transient_local")
    } else {
        ("keep_last", topic.qos.depth, "volatile")
    };
    let inf = "    sec: 9223372036\n    nsec: 854775807\n";
    format!(
        "- history: {history}\n  depth: {depth}\n  reliability: reliable\n  durability: {durability}\n  deadline:\n{inf}  lifespan:\n{inf}  liveliness: automatic\n  liveliness_lease_duration:\n{inf}  avoid_ros_namespace_conventions: false\n"
    )
}

/// A channel's offered QoS in one token, from its rosbag2 metadata:
/// `reliability/durability/history:depth`, e.g.
/// `reliable/transient_local/keep_last:1` (`?` where it is not recorded).
pub fn qos_summary(metadata: &BTreeMap<String, String>) -> String {
    let Some(yaml) = metadata.get("offered_qos_profiles") else {
        return "?".into();
    };
    let field = |k: &str| {
        yaml.lines()
            .find_map(|l| {
                let l = l.trim().trim_start_matches("- ");
                l.strip_prefix(k)?
                    .strip_prefix(':')
                    .map(|v| v.trim().to_string())
            })
            .unwrap_or_else(|| "?".into())
    };
    format!(
        "{}/{}/{}:{}",
        field("reliability"),
        field("durability"),
        field("history"),
        field("depth")
    )
}

struct ChannelInfo {
    id: u16,
    topic: Topic,
    count: u64,
}

/// Writes a bag incrementally.
pub struct BagWriter {
    w: mcap::Writer<BufWriter<File>>,
    channels: BTreeMap<String, ChannelInfo>,
    path: String,
    first: Option<u64>,
    last: u64,
    since_flush: std::time::Instant,
    stats: stats::BagStats,
}

fn io_err(path: &str, e: impl std::fmt::Display) -> BagError {
    BagError::Io {
        path: path.to_string(),
        message: e.to_string(),
    }
}

impl BagWriter {
    /// A bag for these topics; `schemas` maps ROS types to schema text.
    /// Replaces a file of that name (tools that write a new bag on request);
    /// a recorder uses [`Self::create_new`].
    pub fn create(
        path: &Path,
        topics: &[Topic],
        schemas: &[(String, String)],
    ) -> Result<BagWriter, BagError> {
        Self::open(path, topics, schemas, false)
    }

    /// As [`Self::create`], but refuses to replace an existing file: a
    /// recording is never destroyed by another.
    pub fn create_new(
        path: &Path,
        topics: &[Topic],
        schemas: &[(String, String)],
    ) -> Result<BagWriter, BagError> {
        Self::open(path, topics, schemas, true)
    }

    fn open(
        path: &Path,
        topics: &[Topic],
        schemas: &[(String, String)],
        new: bool,
    ) -> Result<BagWriter, BagError> {
        let p = path.display().to_string();
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| io_err(&p, e))?;
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .create_new(new)
            .truncate(!new)
            .open(path)
            .map_err(|e| io_err(&p, e))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            // Level 1: a live recorder must stay cheap (~2x faster than 3).
            .compression_level(1)
            .compression_threads(0)
            .chunk_size(Some(4 << 20))
            .profile("ros2")
            .library("empower")
            .create(BufWriter::new(file))
            .map_err(|e| io_err(&p, e))?;
        let mut schema_ids = BTreeMap::new();
        for (ty, text) in schemas {
            let id = w
                .add_schema(ty, "ros2msg", text.as_bytes())
                .map_err(|e| io_err(&p, e))?;
            schema_ids.insert(ty.clone(), id);
        }
        let mut channels = BTreeMap::new();
        for t in topics {
            let schema = schema_ids.get(&t.ros_type).copied().unwrap_or(0);
            let meta = BTreeMap::from([
                ("offered_qos_profiles".to_string(), offered_qos_yaml(t)),
                ("topic_type_hash".to_string(), String::new()),
            ]);
            let id = w
                .add_channel(schema, &t.name, "cdr", &meta)
                .map_err(|e| io_err(&p, e))?;
            channels.insert(
                t.name.clone(),
                ChannelInfo {
                    id,
                    topic: t.clone(),
                    count: 0,
                },
            );
        }
        Ok(BagWriter {
            w,
            channels,
            path: p,
            first: None,
            last: 0,
            since_flush: std::time::Instant::now(),
            stats: stats::BagStats::new(),
        })
    }

    /// Appends one message (`publish_time` from its header stamp).
    pub fn write(
        &mut self,
        topic: &str,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), BagError> {
        let ch = self
            .channels
            .get_mut(topic)
            .ok_or_else(|| BagError::UnknownTopic(topic.to_string()))?;
        ch.count += 1;
        let header = mcap::records::MessageHeader {
            channel_id: ch.id,
            sequence: ch.count as u32,
            log_time,
            publish_time,
        };
        self.w
            .write_to_known_channel(&header, data)
            .map_err(|e| io_err(&self.path, e))?;
        self.stats.add(topic, &ch.topic.ros_type, log_time, data);
        self.first.get_or_insert(log_time);
        self.last = self.last.max(log_time);
        // Bound what a crash can lose.
        if self.since_flush.elapsed() > std::time::Duration::from_secs(2) {
            self.flush()?;
        }
        Ok(())
    }

    /// Writes a metadata record (e.g. [`PARAMS_RECORD`]) where the bag is
    /// now; a reader sees it in order, also in a file cut short later.
    pub fn add_metadata(
        &mut self,
        name: &str,
        metadata: BTreeMap<String, String>,
    ) -> Result<(), BagError> {
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata,
            })
            .map_err(|e| io_err(&self.path, e))
    }

    /// Closes the current chunk: everything written so far survives a kill.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.since_flush = std::time::Instant::now();
        self.w.flush().map_err(|e| io_err(&self.path, e))
    }

    /// Writes the `rosbag2` metadata record and the summary.
    pub fn finish(mut self) -> Result<(), BagError> {
        let first = self.first.unwrap_or(0);
        let total: u64 = self.channels.values().map(|c| c.count).sum();
        let mut yaml = format!(
            "version: 9\nstorage_identifier: mcap\nduration:\n  nanoseconds: {}\nstarting_time:\n  nanoseconds_since_epoch: {first}\nmessage_count: {total}\ntopics_with_message_count:\n",
            self.last.saturating_sub(first)
        );
        for c in self.channels.values() {
            let qos: String = offered_qos_yaml(&c.topic)
                .lines()
                .map(|l| format!("        {l}\n"))
                .collect();
            yaml.push_str(&format!(
                "  - topic_metadata:\n      name: {}\n      type: {}\n      serialization_format: cdr\n      offered_qos_profiles:\n{qos}      type_description_hash: \"\"\n    message_count: {}\n",
                c.topic.name, c.topic.ros_type, c.count
            ));
        }
        yaml.push_str("compression_format: \"\"\ncompression_mode: \"\"\nrelative_file_paths: []\nfiles: []\ncustom_data: {}\nros_distro: \"\"\n");
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: "rosbag2".into(),
                metadata: BTreeMap::from([("serialized_metadata".to_string(), yaml)]),
            })
            .map_err(|e| io_err(&self.path, e))?;
        // What `bag info` reads without scanning the bag.
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: stats::RECORD.into(),
                metadata: stats::record(&self.stats),
            })
            .map_err(|e| io_err(&self.path, e))?;
        self.w.finish().map_err(|e| io_err(&self.path, e))?;
        Ok(())
    }
}

/// One recorded message.
#[derive(Debug, Clone)]
pub struct BagMessage {
    pub topic: String,
    pub ros_type: String,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// Every readable message; `Some(reason)` if the file ends early (a
/// killed recorder) or is damaged: the messages before that point are all
/// returned. Reads as a stream ([`BagReader`]); the whole result is in
/// memory, so tools that only count use the reader directly.
pub fn read_bag(path: &Path) -> Result<(Vec<BagMessage>, Option<String>), BagError> {
    let mut r = BagReader::open(path)?;
    let out: Vec<BagMessage> = r.by_ref().collect();
    Ok((out, r.stopped.take()))
}

pub use crate::transport::typed::peek_header;

/// Per-topic figures of a bag.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TopicInfo {
    pub topic: String,
    pub ros_type: String,
    pub count: u64,
    pub bytes: u64,
    /// Missing sequence numbers, summed over publishers.
    pub gaps: u64,
    pub publishers: Vec<String>,
}

/// Topics, counts, duration (s) and sequence gaps per publisher.
pub fn info(messages: &[BagMessage]) -> (Vec<TopicInfo>, f64) {
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut seqs: BTreeMap<(String, String), Vec<u64>> = BTreeMap::new();
    let (mut t0, mut t1) = (u64::MAX, 0u64);
    for m in messages {
        let e = topics.entry(m.topic.clone()).or_insert_with(|| TopicInfo {
            topic: m.topic.clone(),
            ros_type: m.ros_type.clone(),
            ..Default::default()
        });
        e.count += 1;
        e.bytes += m.data.len() as u64;
        t0 = t0.min(m.log_time);
        t1 = t1.max(m.log_time);
        // Only our messages carry a run header with sequence numbers; the
        // statuses name their node instead.
        if m.ros_type.starts_with(crate::msgs::PACKAGE) {
            if let Some(h) = peek_header(&m.data) {
                seqs.entry((m.topic.clone(), h.publisher))
                    .or_default()
                    .push(h.seq);
            }
        } else if m.ros_type == <crate::msgs::DiagnosticArray as crate::msgs::Message>::ros_type() {
            if let Ok(a) = <crate::msgs::DiagnosticArray as crate::msgs::Message>::decode(&m.data) {
                for st in a.status {
                    if let Some(n) = st.get("node") {
                        if !e.publishers.iter().any(|p| p == n) {
                            e.publishers.push(n.to_string());
                        }
                    }
                }
            }
        }
    }
    for ((topic, publisher), mut s) in seqs {
        s.sort_unstable();
        s.dedup();
        let span = s.last().map_or(0, |l| l - s[0] + 1);
        let e = topics.get_mut(&topic).expect("seen above");
        e.gaps += span - s.len() as u64;
        e.publishers.push(publisher);
    }
    let dur = if t1 >= t0 && t0 != u64::MAX {
        (t1 - t0) as f64 / 1e9
    } else {
        0.0
    };
    (topics.into_values().collect(), dur)
}

/// The QoS a channel's rosbag2 metadata offered: latched when transient
/// local, with the recorded history depth.
pub fn qos_of(metadata: &BTreeMap<String, String>) -> crate::transport::Qos {
    let yaml = metadata
        .get("offered_qos_profiles")
        .map(String::as_str)
        .unwrap_or_default();
    let latched = yaml.contains("transient_local");
    let depth = yaml
        .lines()
        .find_map(|l| l.trim().strip_prefix("depth:")?.trim().parse().ok())
        .unwrap_or(1);
    crate::transport::Qos {
        latched,
        lossy: latched,
        depth,
        never_waits: false,
    }
}

/// What [`recover`] made of a damaged bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    pub messages: u64,
    pub topics: usize,
    /// Where and why the input stopped being readable (`None`: it was whole).
    pub stopped: Option<String>,
    /// Bytes of the input, and of it that held readable records.
    pub input_bytes: u64,
    pub read_bytes: u64,
}

/// Writes every readable message of `input` (a bag cut short by a killed
/// recorder, or damaged) into a new, complete bag `output` with the same
/// schemas and channels (as `mcap recover` / `ros2 bag reindex` do).
/// Refuses to replace an existing `output`.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, BagError> {
    // Pass 1: the schemas and channels (a bag declares them before use).
    let mut r = BagReader::open(input)?;
    let mut n = 0u64;
    for _ in r.by_ref() {
        n += 1;
    }
    let stopped = r.stopped.take();
    let read_bytes = r.offset;
    let schemas: Vec<(String, String)> = r
        .schemas()
        .map(|s| (s.name.clone(), s.text.clone()))
        .collect();
    let topics: Vec<Topic> = r
        .channels()
        .map(|c| Topic {
            name: c.topic.clone(),
            ros_type: c.ros_type.clone(),
            qos: qos_of(&c.metadata),
        })
        .collect();
    let input_bytes = std::fs::metadata(input).map_or(0, |m| m.len());
    // Pass 2: the messages.
    let mut w = BagWriter::create_new(output, &topics, &schemas)?;
    // The run's parameters travel with the messages (not the summary
    // records: the writer makes its own).
    if let Some(p) = r.metadata.remove(PARAMS_RECORD) {
        w.add_metadata(PARAMS_RECORD, p)?;
    }
    for m in BagReader::open(input)? {
        w.write(&m.topic, m.log_time, m.publish_time, &m.data)?;
    }
    w.finish()?;
    Ok(Recovered {
        messages: n,
        topics: topics.len(),
        stopped,
        input_bytes,
        read_bytes,
    })
}

/// Whether a bag file ends as it should (its footer was read).
pub fn is_complete(path: &Path) -> Result<bool, BagError> {
    let mut r = BagReader::open(path)?;
    for _ in r.by_ref() {}
    Ok(r.stopped.is_none())
}
