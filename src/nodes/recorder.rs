//! recorder node: every topic of the run into one MCAP bag, the bytes
//! exactly as they travelled, plus the run's statuses from `/diagnostics`.
//! Weights are large, so only those the learner marked for evaluation, the
//! final `done` and every `weights_every`-th are kept (looked at in place,
//! copied only if kept). Messages of other runs are not recorded.
//!
//! The bag never replaces a file: if `run.mcap` exists (a resumed run, a
//! respawned recorder), the next free `run.<k>.mcap` is used. After `done`
//! the recorder waits until every node's final counts have arrived, then
//! closes the bag and reports `finished`.

use super::runtime::{Drain, DrainGrace, NodeState, Runtime, Shortfall, DRAIN_GRACE};
use super::{NodeCtx, NodeKind, DONE};
use crate::bag::{BagWriter, PARAMS_RECORD};
use crate::msgs::{all_schemas, DiagnosticArray, Message, WeightsHead};
use crate::transport::topics::{Topic, Topics};
use crate::transport::typed::peek_header;
use crate::transport::{Filter, RawSubscriber};
use anyhow::{Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// `dir/run.mcap`, or the first `dir/run.<k>.mcap` that does not exist.
pub fn free_bag_path(dir: &Path) -> PathBuf {
    free_path(&dir.join("run.mcap"))
}

/// `first`, or the first `<stem>.<k>.mcap` beside it that does not exist.
fn free_path(first: &Path) -> PathBuf {
    if !first.exists() {
        return first.to_path_buf();
    }
    let stem = first
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "run".into());
    let dir = first.parent().unwrap_or(Path::new("."));
    (1..)
        .map(|k| dir.join(format!("{stem}.{k}.mcap")))
        .find(|p| !p.exists())
        .expect("some index is free")
}

/// When the recorder starts the next file (rosbag2's `max_bag_size` and
/// `max_bag_duration`; 0 = never).
#[derive(Clone, Copy)]
struct Split {
    max_bytes: u64,
    max_ns: u64,
}

impl Split {
    fn due(&self, path: &Path, first: Option<u64>, last: u64) -> bool {
        // The file grows a chunk (≤ 4 MB before compression) at a time.
        (self.max_bytes > 0 && std::fs::metadata(path).is_ok_and(|m| m.len() >= self.max_bytes))
            || (self.max_ns > 0 && first.is_some_and(|f| last.saturating_sub(f) >= self.max_ns))
    }
}

/// A bag of this run folder left without its end by a killed recorder is
/// made whole before recording goes on in the next file: its readable
/// messages into a complete `<name>.mcap`, the original kept as
/// `<name>.mcap.truncated` (nothing is deleted).
fn recover_earlier(ctx: &NodeCtx, dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut bags: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
        .collect();
    bags.sort();
    for bag in bags {
        if crate::bag::is_complete(&bag).unwrap_or(true) {
            continue;
        }
        let kept = bag.with_extension("mcap.truncated");
        if kept.exists() || std::fs::rename(&bag, &kept).is_err() {
            ctx.log(format!(
                "{} is incomplete and could not be set aside",
                bag.display()
            ));
            continue;
        }
        match crate::bag::recover(&kept, &bag) {
            Ok(r) => ctx.log(format!(
                "recovered {}: {} messages on {} topics from the killed recorder's file (kept as {})",
                bag.display(),
                r.messages,
                r.topics,
                kept.display()
            )),
            Err(e) => ctx.log(format!("could not recover {}: {e}", kept.display())),
        }
    }
}

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, NodeKind::Recorder)?;
    let r = record(ctx, &mut rt);
    rt.conclude(ctx, r)
}

/// The run's parameters files (`<run_dir>/params/<node>.yaml`, written by
/// the launcher before any node starts), by node name; empty for a node
/// started without a launcher's folder.
fn params_record(run_dir: &Path) -> BTreeMap<String, String> {
    let mut m = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir(run_dir.join("params")) else {
        return m;
    };
    for e in dir.flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "yaml") {
            if let (Some(name), Ok(text)) = (p.file_stem(), std::fs::read_to_string(&p)) {
                m.insert(name.to_string_lossy().into_owned(), text);
            }
        }
    }
    m
}

/// The stream topics whose counts a drain checks (relative names).
const COUNTED: [&str; 4] = ["transitions/raw", "transitions/rewarded", "eval", "stats"];

/// The run's subscribers, by topic name: deep queues, so that a busy
/// moment neither loses weights nor blocks publishers.
fn open_subscribers(ctx: &NodeCtx, all: &[Topic]) -> Result<Vec<(String, Box<dyn RawSubscriber>)>> {
    let mut subs = Vec::new();
    for t in all {
        let mut t = t.clone();
        if t.qos.latched {
            // Queue a few latched messages: weights must not be overwritten
            // before the recorder has seen them.
            t.qos.depth = 16;
        } else if !t.qos.lossy {
            // Deep stream queues ride out a busy moment without blocking
            // publishers.
            t.qos.depth = t.qos.depth.max(64);
        }
        subs.push((t.name.clone(), ctx.transport.subscriber(&t)?));
    }
    Ok(subs)
}

/// The bag's files as the writer thread leaves them: the files written, in
/// order, and what it learnt of them for the folder's metadata.yaml.
type Written = Result<(Vec<PathBuf>, crate::bag::folder::MetadataCache)>;

/// Starts the thread that compresses and writes (so that receiving never
/// falls behind: latched weights would be overwritten), rotating files on
/// `split`. Every file starts with the run's parameters.
fn spawn_writer(
    ctx: &NodeCtx,
    path: &Path,
    all: &[Topic],
) -> Result<(Sink, std::thread::JoinHandle<Written>)> {
    let node = &ctx.params.node;
    let params = params_record(Path::new(&ctx.params.run.run_dir));
    let open_bag = move |path: &Path, topics: &[Topic]| -> Result<BagWriter> {
        let mut bag = BagWriter::create_new(path, topics, &all_schemas())
            .with_context(|| format!("creating bag {}", path.display()))?;
        bag.add_metadata(PARAMS_RECORD, params.clone())?;
        Ok(bag)
    };
    let bag = open_bag(path, all)?;
    let split = Split {
        max_bytes: node.max_bag_size,
        max_ns: node.max_bag_duration.saturating_mul(1_000_000_000),
    };
    let (first_path, topics_all) = (path.to_path_buf(), all.to_vec());
    let (tx, rx) = std::sync::mpsc::channel::<Vec<Record>>();
    let writer = std::thread::spawn(move || -> Written {
        // Compression is background work: the training loop's nodes get
        // the cores first. Only this thread (Linux applies nice per thread).
        #[cfg(target_os = "linux")]
        // SAFETY: setpriority only changes the calling thread's nice value.
        unsafe {
            libc::setpriority(libc::PRIO_PROCESS, 0, 10);
        }
        let (mut bag, mut path) = (bag, first_path);
        let mut files = vec![path.clone()];
        let (mut first, mut last) = (None, 0u64);
        let mut listed = crate::bag::folder::MetadataCache::default();
        for batch in rx {
            // Rotated when the next messages come, so no file is empty.
            if !batch.is_empty() && split.due(&path, first, last) {
                // The next file of the bag; the folder's metadata.yaml
                // lists the finished ones at once.
                let next = free_path(&path);
                let new = open_bag(&next, &topics_all)?;
                std::mem::replace(&mut bag, new).finish()?;
                if let Some(dir) = path.parent() {
                    let _ = crate::bag::folder::write_metadata_with(dir, &mut listed);
                }
                (path, first) = (next, None);
                files.push(path.clone());
            }
            for (topic, log_time, publish_time, data) in batch {
                bag.write(&topic, log_time, publish_time, &data)?;
                first.get_or_insert(log_time);
                last = last.max(log_time);
            }
        }
        bag.finish()?;
        Ok((files, listed))
    });
    let sink = Sink {
        tx,
        batch: Vec::new(),
    };
    Ok((sink, writer))
}

/// What the recorder has seen of the run.
struct Recorder<'a> {
    ctx: &'a NodeCtx,
    topics: Topics,
    policy: String,
    /// Our messages (standard ones, the OccupancyGrid views, carry no run
    /// header).
    ours: BTreeSet<String>,
    run_filter: Filter,
    /// The last sequence number (+ 1) received per (relative topic,
    /// publisher): drained once it is the last the publisher announced
    /// (also after a restart of either side); with the newest stamp, so
    /// that a message sent again (stamp and number unchanged) is recorded
    /// once.
    received: BTreeMap<(String, String), (u64, u64)>,
    repeats: u64,
    other_runs: u64,
    weights_seen: u64,
    weights_kept: u64,
    /// `done` was recorded.
    done: bool,
}

fn record(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let (run, node) = (&ctx.params.run, &ctx.params.node);
    let topics = ctx.topics();
    let mut all = topics.all();
    all.push(Topics::diagnostics());
    let path = if node.bag.is_empty() {
        recover_earlier(ctx, Path::new(&run.run_dir));
        free_bag_path(Path::new(&run.run_dir))
    } else {
        PathBuf::from(&node.bag)
    };
    let mut subs = open_subscribers(ctx, &all)?;
    let (mut bag, writer) = spawn_writer(ctx, &path, &all)?;
    rt.set_state(NodeState::Ready, "");
    ctx.log(format!(
        "recording {} topics to {}",
        all.len(),
        path.display()
    ));
    let mut r = Recorder {
        ctx,
        policy: topics.policy().name,
        ours: all
            .iter()
            .filter(|t| t.ros_type.starts_with(crate::msgs::PACKAGE))
            .map(|t| t.name.clone())
            .collect(),
        topics,
        run_filter: Filter::run(&run.run_id),
        received: BTreeMap::new(),
        repeats: 0,
        other_runs: 0,
        weights_seen: 0,
        weights_kept: 0,
        done: false,
    };
    let mut grace = DrainGrace::default();
    loop {
        let any = r.round(rt, &mut subs, &mut bag)?;
        bag.flush()?;
        rt.dropped("other runs", r.other_runs);
        if r.done && r.drained(rt, &mut grace, &mut subs) {
            break;
        }
        if !any {
            if rt.stopped() {
                break;
            }
            rt.wait(None)?;
        } else {
            rt.poll_peers()?;
        }
    }
    ctx.log(format!(
        "saw {} weights messages, recorded {}; {} messages of other runs not recorded; {} messages sent again recorded once",
        r.weights_seen, r.weights_kept, r.other_runs, r.repeats
    ));
    bag.flush()?;
    drop(bag);
    close(ctx, writer, &path)
}

/// Waits for the writer, then lists the run folder as a rosbag2 bag folder
/// (every complete file so far; the files finished at splits are not read
/// again).
fn close(ctx: &NodeCtx, writer: std::thread::JoinHandle<Written>, path: &Path) -> Result<()> {
    let (files, mut listed) = writer
        .join()
        .map_err(|_| anyhow::anyhow!("bag writer panicked"))??;
    for f in &files {
        ctx.log(format!("bag closed: {}", f.display()));
    }
    if let Some(dir) = path.parent() {
        match crate::bag::folder::write_metadata_with(dir, &mut listed) {
            Ok(n) => ctx.log(format!(
                "{}: {n} bag files listed",
                dir.join("metadata.yaml").display()
            )),
            Err(e) => ctx.log(format!("metadata.yaml not written: {e}")),
        }
    }
    Ok(())
}

impl Recorder<'_> {
    /// Takes everything waiting on every subscriber; whether anything was.
    fn round(
        &mut self,
        rt: &Runtime,
        subs: &mut [(String, Box<dyn RawSubscriber>)],
        bag: &mut Sink,
    ) -> Result<bool> {
        let every = self.ctx.params.node.weights_every;
        let mut any = false;
        for (name, sub) in subs.iter_mut() {
            let is_policy = *name == self.policy;
            loop {
                let mut kept: Option<Vec<u8>> = None;
                let seen = &mut self.weights_seen;
                let got = sub.try_recv_with(&mut |b: &[u8]| {
                    // Weights are looked at in place, copied only if kept.
                    let keep = !is_policy || {
                        *seen += 1;
                        WeightsHead::peek(b).is_none_or(|h| {
                            h.evaluate
                                || h.phase == DONE
                                || (every > 0 && seen.is_multiple_of(every))
                        })
                    };
                    if keep {
                        kept = Some(b.to_vec());
                    }
                })?;
                if !got {
                    break;
                }
                any = true;
                if let Some(data) = kept {
                    self.take(rt, name, data, bag);
                }
            }
        }
        Ok(any)
    }

    /// One message: recorded with its publication time, unless it belongs
    /// to another run or is a repeat of one recorded.
    fn take(&mut self, rt: &Runtime, name: &str, data: Vec<u8>, bag: &mut Sink) {
        let log_time = now_ns();
        let publish_time = if name == crate::transport::topics::DIAGNOSTICS {
            // Only this run's statuses.
            let Ok(a) = DiagnosticArray::decode(&data) else {
                return;
            };
            if !a.status.iter().any(|s| rt.key.owns(s)) {
                return;
            }
            a.header.stamp.nanos()
        } else if !self.ours.contains(name) {
            // A standard message on this run's namespace.
            log_time
        } else {
            match self.ours_time(rt, name, &data) {
                Ours::Record(t) => t,
                Ours::Skip => return,
                Ours::Unreadable => {
                    self.ctx
                        .log(format!("unreadable message on {name} recorded as is"));
                    log_time
                }
            }
        };
        bag.write(name, log_time, publish_time, data);
        if rt.state() == NodeState::Ready && !name.starts_with("/diagnostics") {
            rt.set_state(NodeState::Running, "");
        }
    }

    /// One of our messages: its publication time, or skipped (another
    /// run's, a repeat); weights marked for evaluation are announced as
    /// recorded (the learner waits for that before it moves past an
    /// evaluation point).
    fn ours_time(&mut self, rt: &Runtime, name: &str, data: &[u8]) -> Ours {
        let Some(h) = peek_header(data) else {
            return Ours::Unreadable;
        };
        if self.run_filter.reject(&h).is_some() {
            self.other_runs += 1;
            return Ours::Skip;
        }
        let publish_time = h.stamp.nanos();
        let k = (self.topics.relative(name).to_string(), h.publisher.clone());
        if self
            .received
            .get(&k)
            .is_some_and(|&(n, t)| h.seq < n && publish_time <= t)
        {
            self.repeats += 1;
            return Ours::Skip;
        }
        self.received.insert(k, (h.seq + 1, publish_time));
        if name == self.policy {
            self.weights_kept += 1;
            if let Some(w) = WeightsHead::peek(data) {
                if w.phase == DONE {
                    self.done = true;
                } else if w.evaluate {
                    let v = w.policy_version;
                    rt.set(|s| s.recorded_version = Some(v));
                }
            }
        }
        Ours::Record(publish_time)
    }

    /// After `done`: whether every announced message was recorded. If some
    /// never arrived, after the grace the bag is closed with the loss named
    /// (a run never hangs on its recorder).
    fn drained(
        &self,
        rt: &Runtime,
        grace: &mut DrainGrace,
        subs: &mut [(String, Box<dyn RawSubscriber>)],
    ) -> bool {
        match grace.check(missing(self.ctx, rt, &self.received)) {
            Drain::Done => true,
            Drain::GaveUp(m) => {
                let matched: Vec<String> = subs
                    .iter_mut()
                    .filter(|(n, _)| COUNTED.iter().any(|t| n.ends_with(t)))
                    .map(|(n, s)| format!("{n}: {}", s.matched()))
                    .collect();
                self.ctx.log(format!(
                    "closing the bag without the last messages of {} (announced, not received within {:?}; publishers matched: {})",
                    m.join(", "),
                    DRAIN_GRACE,
                    matched.join(", ")
                ));
                rt.dropped("never received", m.len() as u64);
                true
            }
            Drain::Waiting => false,
        }
    }
}

/// One of our messages, as the recorder takes it.
enum Ours {
    Record(u64),
    Skip,
    Unreadable,
}

/// What a drain still waits for: whether every node has announced its
/// final counts (or is gone), and the counted streams whose last announced
/// message has not been recorded, as `topic from publisher (have of want)`.
fn missing(
    ctx: &NodeCtx,
    rt: &Runtime,
    received: &BTreeMap<(String, String), (u64, u64)>,
) -> Shortfall {
    let mut names = ctx.nodes_of(&NodeKind::ALL);
    if names.is_empty() {
        names = rt.peers.keys().cloned().collect();
    }
    let mut out = Shortfall {
        all_final: true,
        missing: Vec::new(),
    };
    for n in names.iter().filter(|n| **n != ctx.name) {
        if rt.peer_lost(n) {
            continue;
        }
        let Some(p) = rt.peers.get(n) else {
            continue;
        };
        if !p.status.final_counts {
            out.all_final = false;
            continue;
        }
        for t in COUNTED {
            let want = p.status.published.get(t).copied().unwrap_or(0);
            let have = received.get(&(t.to_string(), n.clone())).map_or(0, |r| r.0);
            if have < want {
                out.missing.push(format!("{t} from {n} ({have} of {want})"));
            }
        }
    }
    out
}

/// The receive loop's end of the writer thread.
type Record = (String, u64, u64, Vec<u8>);

/// Messages for the writer thread, handed over once per round so that the
/// writer wakes once per round, not once per message.
struct Sink {
    tx: std::sync::mpsc::Sender<Vec<Record>>,
    batch: Vec<Record>,
}

impl Sink {
    fn write(&mut self, topic: &str, log_time: u64, publish_time: u64, data: Vec<u8>) {
        self.batch
            .push((topic.to_string(), log_time, publish_time, data));
    }

    fn flush(&mut self) -> Result<()> {
        if self.batch.is_empty() {
            return Ok(());
        }
        self.tx
            .send(std::mem::take(&mut self.batch))
            .map_err(|_| anyhow::anyhow!("bag writer stopped"))
    }
}
