//! What `bag info` reports about a bag, kept in the bag itself: the writer
//! counts every message as it goes (per topic: type, count, bytes, first and
//! last time, run ids; per publisher: the sequence numbers seen, as ranges)
//! and stores the result as a metadata record `empower_stats` at the end.
//! `bag info` then reads the footer, the summary section and that one record
//! — a few kilobytes, whatever the bag's size — and streams the whole bag
//! only when a file has no such record (cut short, or written elsewhere).

use super::reader::{Fields, OP_FOOTER, OP_METADATA, OP_METADATA_INDEX};
use super::BagMessage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The metadata record's name, and its one key.
pub const RECORD: &str = "empower_stats";
const KEY: &str = "stats";

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BagStats {
    pub messages: u64,
    /// Earliest and latest log time (ns); `first` is `u64::MAX` when empty.
    pub first: u64,
    pub last: u64,
    pub topics: BTreeMap<String, TopicStats>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicStats {
    pub ros_type: String,
    pub count: u64,
    pub bytes: u64,
    pub first: u64,
    pub last: u64,
    /// Per publisher, the sequence numbers seen: sorted, disjoint,
    /// inclusive ranges (statuses list their nodes with no numbers).
    pub publishers: BTreeMap<String, Vec<(u64, u64)>>,
    /// Messages per run id.
    pub runs: BTreeMap<String, u64>,
}

impl TopicStats {
    /// Sequence numbers missing between each publisher's first and last.
    pub fn missing(&self) -> u64 {
        self.publishers
            .values()
            .map(|r| match (r.first(), r.last()) {
                (Some(a), Some(b)) => {
                    let covered: u64 = r.iter().map(|(x, y)| y - x + 1).sum();
                    (b.1 - a.0 + 1).saturating_sub(covered)
                }
                _ => 0,
            })
            .sum()
    }
}

/// Adds `seq` to sorted disjoint inclusive ranges.
fn insert(r: &mut Vec<(u64, u64)>, seq: u64) {
    // Almost always at the end (numbers grow).
    if let Some(last) = r.last_mut() {
        if seq == last.1 + 1 {
            last.1 = seq;
            return;
        }
        if seq > last.1 {
            r.push((seq, seq));
            return;
        }
    } else {
        r.push((seq, seq));
        return;
    }
    let i = r.partition_point(|&(_, b)| b < seq);
    if i < r.len() && r[i].0 <= seq {
        return; // already there
    }
    r.insert(i, (seq, seq));
    // Merge with neighbours that now touch.
    if i + 1 < r.len() && r[i].1 + 1 == r[i + 1].0 {
        r[i].1 = r[i + 1].1;
        r.remove(i + 1);
    }
    if i > 0 && r[i - 1].1 + 1 == r[i].0 {
        r[i - 1].1 = r[i].1;
        r.remove(i);
    }
}

/// Sorts ranges and merges those that overlap or touch.
fn normalize(r: &mut Vec<(u64, u64)>) {
    r.sort_unstable();
    let mut out: Vec<(u64, u64)> = Vec::with_capacity(r.len());
    for &(a, b) in r.iter() {
        match out.last_mut() {
            Some(l) if a <= l.1.saturating_add(1) => l.1 = l.1.max(b),
            _ => out.push((a, b)),
        }
    }
    *r = out;
}

impl BagStats {
    pub fn new() -> BagStats {
        BagStats {
            first: u64::MAX,
            ..Default::default()
        }
    }

    /// Counts one message.
    pub fn add(&mut self, topic: &str, ros_type: &str, log_time: u64, data: &[u8]) {
        self.messages += 1;
        self.first = self.first.min(log_time);
        self.last = self.last.max(log_time);
        let s = self.topics.entry(topic.to_string()).or_default();
        if s.count == 0 {
            s.ros_type = ros_type.to_string();
            s.first = log_time;
        }
        s.count += 1;
        s.bytes += data.len() as u64;
        s.first = s.first.min(log_time);
        s.last = s.last.max(log_time);
        if ros_type.starts_with(crate::msgs::PACKAGE) {
            if let Some(h) = super::peek_header(data) {
                insert(s.publishers.entry(h.publisher).or_default(), h.seq);
                *s.runs.entry(h.run_id).or_default() += 1;
            }
        } else if ros_type == "diagnostic_msgs/msg/DiagnosticArray" {
            use crate::msgs::Message;
            if let Ok(a) = crate::msgs::DiagnosticArray::decode(data) {
                for st in a.status {
                    if let Some(node) = st.get("node") {
                        s.publishers.entry(node.to_string()).or_default();
                    }
                    if let Some(r) = st.get("run_id") {
                        *s.runs.entry(r.to_string()).or_default() += 1;
                    }
                }
            }
        }
    }

    pub fn add_message(&mut self, m: &BagMessage) {
        self.add(&m.topic, &m.ros_type, m.log_time, &m.data);
    }

    /// Folds another file's statistics in (a folder's files).
    pub fn merge(&mut self, o: &BagStats) {
        self.messages += o.messages;
        self.first = self.first.min(o.first);
        self.last = self.last.max(o.last);
        for (name, t) in &o.topics {
            let s = self.topics.entry(name.clone()).or_default();
            if s.count == 0 {
                s.ros_type.clone_from(&t.ros_type);
                s.first = t.first;
            }
            s.count += t.count;
            s.bytes += t.bytes;
            s.first = s.first.min(t.first);
            s.last = s.last.max(t.last);
            for (p, ranges) in &t.publishers {
                let mine = s.publishers.entry(p.clone()).or_default();
                mine.extend_from_slice(ranges);
                normalize(mine);
            }
            for (r, k) in &t.runs {
                *s.runs.entry(r.clone()).or_default() += k;
            }
        }
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// Bounds for what a summary may claim (the rest of a damaged file is not
/// believed): the summary section itself, and the one record read.
const MAX_SUMMARY: u64 = 64 << 20;

/// The statistics a complete bag keeps (see the module docs); `None` if the
/// file has none, or anything about its footer or summary does not hold
/// (the caller then streams the file).
pub fn read(path: &Path) -> Option<BagStats> {
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    // … footer (opcode 0x02, length 20, summary start, summary offset
    // start, summary crc) then the magic.
    const FOOTER: u64 = 1 + 8 + 20;
    let magic_len = mcap::MAGIC.len() as u64;
    if len < 2 * magic_len + FOOTER {
        return None;
    }
    let mut tail = vec![0u8; (FOOTER + magic_len) as usize];
    f.seek(SeekFrom::Start(len - FOOTER - magic_len)).ok()?;
    f.read_exact(&mut tail).ok()?;
    if tail[FOOTER as usize..] != *mcap::MAGIC {
        return None;
    }
    let mut footer = Fields(&tail[..FOOTER as usize]);
    if footer.take(1)? != [OP_FOOTER] || footer.u64()? != 20 {
        return None;
    }
    let summary_start = footer.u64()?;
    let summary_end = len - FOOTER - magic_len;
    if summary_start == 0
        || summary_start < magic_len
        || summary_start >= summary_end
        || summary_end - summary_start > MAX_SUMMARY
    {
        return None;
    }
    let mut summary = vec![0u8; (summary_end - summary_start) as usize];
    f.seek(SeekFrom::Start(summary_start)).ok()?;
    f.read_exact(&mut summary).ok()?;
    // Summary records: opcode, length, body; look for the metadata index
    // (offset, length, name) of our record.
    let mut records = Fields(&summary);
    let mut at: Option<(u64, u64)> = None;
    while records.0.len() >= 9 {
        let op = records.take(1)?[0];
        let n = usize::try_from(records.u64()?).ok()?;
        let mut body = Fields(records.take(n)?);
        if op == OP_METADATA_INDEX {
            let (off, rlen) = (body.u64()?, body.u64()?);
            if body.string()? == RECORD {
                at = Some((off, rlen));
            }
        }
    }
    let (off, rlen) = at?;
    if rlen > MAX_SUMMARY || off.checked_add(rlen)? > summary_start {
        return None;
    }
    let mut rec = vec![0u8; usize::try_from(rlen).ok()?];
    f.seek(SeekFrom::Start(off)).ok()?;
    f.read_exact(&mut rec).ok()?;
    // Metadata record: opcode, length, name, then a string map.
    let mut r = Fields(&rec);
    if r.take(1)? != [OP_METADATA] {
        return None;
    }
    r.u64()?;
    if r.string()? != RECORD {
        return None;
    }
    serde_json::from_str(r.map()?.get(KEY)?).ok()
}

/// The metadata record's content.
pub fn record(stats: &BagStats) -> BTreeMap<String, String> {
    BTreeMap::from([(KEY.to_string(), stats.to_json())])
}
