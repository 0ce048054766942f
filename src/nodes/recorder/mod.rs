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

mod drain;
mod files;

use super::node::Node;
use super::runtime::{DrainGrace, NodeState, Runtime};
use super::{NodeCtx, NodeKind, DONE};
use crate::msgs::{DiagnosticArray, Message, WeightsHead};
use crate::transport::topics::{Topic, Topics};
use crate::transport::typed::peek_header;
use crate::transport::{Filter, RawSubscriber};
use anyhow::Result;
use files::{close, free_bag_path, now_ns, recover_earlier, spawn_writer, Sink, Written};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    super::node::run::<RecorderNode>(ctx)
}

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

/// What the recorder has seen of the run.
struct Recorder<'a> {
    ctx: &'a NodeCtx,
    topics: Topics,
    policy: String,
    eval: String,
    /// Evaluation points recorded so far (see [`Evaluation`]).
    evaluation: Evaluation,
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

/// The recorder node: the recorder, its subscribers and its bag.
struct RecorderNode<'a> {
    r: Recorder<'a>,
    subs: Vec<(String, Box<dyn RawSubscriber>)>,
    bag: Sink,
    writer: std::thread::JoinHandle<Written>,
    path: PathBuf,
}

impl<'a> Node<'a> for RecorderNode<'a> {
    const KIND: NodeKind = NodeKind::Recorder;

    /// Subscribes to every topic of the run and opens the bag (no stream
    /// of its own to match).
    fn open(ctx: &'a NodeCtx, _: &mut Runtime) -> Result<Self> {
        let (run, node) = (&ctx.params.run, &ctx.params.node.recorder);
        let topics = ctx.topics();
        let mut all = topics.all();
        all.push(Topics::diagnostics());
        let path = if node.bag.is_empty() {
            recover_earlier(ctx, Path::new(&run.run_dir));
            free_bag_path(Path::new(&run.run_dir))
        } else {
            PathBuf::from(&node.bag)
        };
        let subs = open_subscribers(ctx, &all)?;
        let (bag, writer) = spawn_writer(ctx, &path, &all)?;
        let r = Recorder {
            ctx,
            policy: topics.policy().name,
            eval: topics.eval().name,
            evaluation: Evaluation::default(),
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
        Ok(RecorderNode {
            r,
            subs,
            bag,
            writer,
            path,
        })
    }

    fn serve(self, rt: &mut Runtime) -> Result<()> {
        record(self, rt)
    }
}

fn record(n: RecorderNode, rt: &mut Runtime) -> Result<()> {
    let RecorderNode {
        mut r,
        mut subs,
        mut bag,
        writer,
        path,
    } = n;
    let ctx = r.ctx;
    ctx.log(format!(
        "recording {} topics to {}",
        subs.len(),
        path.display()
    ));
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

impl Recorder<'_> {
    /// Takes everything waiting on every subscriber; whether anything was.
    fn round(
        &mut self,
        rt: &Runtime,
        subs: &mut [(String, Box<dyn RawSubscriber>)],
        bag: &mut Sink,
    ) -> Result<bool> {
        let every = self.ctx.params.node.recorder.weights_every;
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
    /// run's, a repeat); an evaluation point whose weights and result are
    /// both recorded is announced (the learner waits for that before it
    /// moves past the point, and sends the weights again meanwhile, which
    /// the evaluator answers with its result again).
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
                    self.evaluation.weights(w.policy_version, rt);
                }
            }
        } else if name == self.eval {
            if let Ok(e) = crate::msgs::EvalResult::decode(data) {
                self.evaluation.result(e.policy_version, rt);
            }
        }
        Ours::Record(publish_time)
    }
}

/// The evaluation points in the bag: versions whose weights (marked for
/// evaluation) came, and whose results came. Both, in either order, make
/// a point recorded (`recorded_version`, the newest such): a result the
/// recorder missed (over DDS, a reader that matched its writer late
/// skips what was written before) holds the learner at that point until
/// the evaluator's answer comes again.
#[derive(Debug, Default)]
struct Evaluation {
    weights: BTreeSet<u64>,
    results: BTreeSet<u64>,
}

impl Evaluation {
    fn weights(&mut self, version: u64, rt: &Runtime) {
        self.weights.insert(version);
        self.announce(version, rt);
    }

    fn result(&mut self, version: u64, rt: &Runtime) {
        self.results.insert(version);
        self.announce(version, rt);
    }

    fn announce(&mut self, v: u64, rt: &Runtime) {
        if self.weights.contains(&v) && self.results.contains(&v) {
            rt.set(|s| s.recorded_version = Some(s.recorded_version.map_or(v, |r| r.max(v))));
            self.weights.retain(|&w| w > v);
            self.results.retain(|&r| r > v);
        }
    }
}

/// One of our messages, as the recorder takes it.
enum Ours {
    Record(u64),
    Skip,
    Unreadable,
}
