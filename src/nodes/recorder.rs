//! recorder node: every topic into one MCAP bag, the bytes exactly as they
//! travelled. Weights are large, so only those an evaluation used are kept
//! (plus every `weights_every`-th, if set): the recorder follows the
//! evaluator's schedule to copy only those, and they wait in a small
//! buffer until the evaluation that names their version arrives.

use super::{EvalSchedule, NodeCtx, DONE};
use crate::bag::{peek_header, BagWriter};
use crate::msgs::{all_schemas, Cdr, CdrReader, MsgHeader, WeightsHead};
use crate::transport::RawSubscriber;
use anyhow::{Context, Result};
use std::cell::Cell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// (header, policy_version, phase) of a weights or eval message without
/// decoding its arrays: both start header, version, env_steps, phase_env_steps.
fn version_of(data: &[u8]) -> Option<(MsgHeader, u64)> {
    let mut r = CdrReader::new(data, "message").ok()?;
    let h = MsgHeader::read(&mut r).ok()?;
    let v = u64::read(&mut r).ok()?;
    Some((h, v))
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let run = &ctx.params.run;
    let node = &ctx.params.node;
    let topics = ctx.topics();
    let all = topics.all();
    let path = if node.bag.is_empty() {
        PathBuf::from(&run.run_dir).join("run.mcap")
    } else {
        PathBuf::from(&node.bag)
    };
    let mut subs: Vec<(String, Box<dyn RawSubscriber>)> = Vec::new();
    for t in &all {
        let mut t = t.clone();
        if t.qos.latched {
            // Queue a few latched messages: weights must not be overwritten
            // before the recorder has seen them.
            t.qos.depth = 16;
        } else {
            // Deep stream queues ride out the moments the idle-class
            // recorder does not get a core, without blocking publishers.
            t.qos.depth = t.qos.depth.max(64);
        }
        subs.push((t.name.clone(), ctx.transport.subscriber(&t)?));
    }
    let bag = BagWriter::create(&path, &all, &all_schemas())
        .with_context(|| format!("creating bag {}", path.display()))?;
    // Compression and disk writes happen on their own thread so that
    // receiving never falls behind (latched weights would be overwritten).
    let (tx, rx) = std::sync::mpsc::channel::<Vec<Record>>();
    let writer = std::thread::spawn(move || -> Result<()> {
        // Compression is background work: the training loop's nodes get
        // the cores first. Only this thread: the receiving loop must keep
        // up, or latched weights are overwritten before it sees them.
        // (Linux applies nice per thread.)
        #[cfg(target_os = "linux")]
        // SAFETY: setpriority only changes the calling thread's nice value.
        unsafe {
            libc::setpriority(libc::PRIO_PROCESS, 0, 10);
        }
        let mut bag = bag;
        for (topic, log_time, publish_time, data) in rx.into_iter().flatten() {
            bag.write(&topic, log_time, publish_time, &data)?;
        }
        bag.finish()?;
        Ok(())
    });
    let mut bag = Sink {
        tx,
        batch: Vec::new(),
    };
    ctx.log(format!(
        "recording {} topics to {}",
        all.len(),
        path.display()
    ));
    let policy = topics.policy().name;
    let eval = topics.eval().name;
    // Weights waiting for an evaluation: version → (log time, bytes).
    let mut pending: BTreeMap<u64, (u64, Vec<u8>)> = BTreeMap::new();
    let mut written: BTreeSet<u64> = BTreeSet::new();
    let mut evaluated: BTreeSet<u64> = BTreeSet::new();
    let mut done_at: Option<Instant> = None;
    let mut quiet_since = Instant::now();
    // Weights are looked at in place and copied only if kept: `done`, every
    // `weights_every`-th, and those the evaluator will evaluate (the same
    // schedule it follows). Copying every 1 MB message cost the pipeline
    // several percent.
    let mut schedule = EvalSchedule::new(run.eval_every);
    let decimated = Cell::new(false);
    let weights_seen = Cell::new(0u64);
    let mut keep = |b: &[u8]| -> bool {
        weights_seen.set(weights_seen.get() + 1);
        let every = node.weights_every;
        decimated.set(every > 0 && weights_seen.get().is_multiple_of(every));
        let Some(h) = WeightsHead::peek(b) else {
            return true;
        };
        let total = run
            .phases
            .iter()
            .find(|p| p.name == h.phase)
            .map(|p| p.steps);
        let scheduled = match total {
            Some(t) => schedule.take(&h.phase, h.phase_env_steps, t),
            None => true,
        };
        h.phase == DONE || decimated.get() || scheduled
    };
    while !ctx.stopped() {
        let mut any = false;
        for (name, sub) in subs.iter_mut() {
            loop {
                let next = if *name == policy {
                    sub.try_recv_if(&mut keep)?
                } else {
                    sub.try_recv()?.map(Some)
                };
                let data = match next {
                    None => break,
                    Some(None) => {
                        // Weights looked at and not kept.
                        any = true;
                        continue;
                    }
                    Some(Some(d)) => d,
                };
                any = true;
                let log_time = now_ns();
                let publish_time = peek_header(&data).map_or(log_time, |h| h.stamp.nanos());
                if *name == policy {
                    let Some((_, v)) = version_of(&data) else {
                        ctx.log("unreadable weights message recorded as is");
                        bag.write(name, log_time, publish_time, &data)?;
                        continue;
                    };
                    let is_done = WeightsHead::peek(&data).is_some_and(|h| h.phase == DONE);
                    if is_done {
                        done_at.get_or_insert_with(Instant::now);
                    }
                    if is_done || decimated.get() || evaluated.contains(&v) {
                        if written.insert(v) {
                            bag.write(name, log_time, publish_time, &data)?;
                        }
                    } else {
                        pending.insert(v, (log_time, data));
                        // Weights older than the newest 64 will not be evaluated.
                        while pending.len() > 64 {
                            pending.pop_first();
                        }
                    }
                    continue;
                }
                if *name == eval {
                    if let Some((_, v)) = version_of(&data) {
                        evaluated.insert(v);
                        if let Some((t, w)) = pending.remove(&v) {
                            if written.insert(v) {
                                let pt = peek_header(&w).map_or(t, |h| h.stamp.nanos());
                                bag.write(&policy, t, pt, &w)?;
                            }
                        }
                    }
                }
                bag.write(name, log_time, publish_time, &data)?;
            }
        }
        bag.flush()?;
        if any {
            quiet_since = Instant::now();
        } else {
            // After the run ends, keep recording until the topics go quiet.
            if done_at.is_some() && quiet_since.elapsed() > Duration::from_millis(1500) {
                break;
            }
            // Polling, not blocking on a busy topic: a recorder woken by
            // every transition batch competes with the reward node for the
            // core the moment that batch is on the critical path (measured:
            // ~10 % of the pipeline's rate).
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    let missed = evaluated.iter().filter(|v| !written.contains(v)).count();
    ctx.log(format!(
        "saw {} weights messages, recorded {}{}",
        weights_seen.get(),
        written.len(),
        if missed > 0 {
            format!("; the weights of {missed} evaluated versions never arrived (overwritten before this node read them)")
        } else {
            String::new()
        }
    ));
    bag.flush()?;
    drop(bag);
    writer
        .join()
        .map_err(|_| anyhow::anyhow!("bag writer panicked"))??;
    ctx.log(format!("bag closed: {}", path.display()));
    Ok(())
}

/// The receive loop's end of the writer thread.
type Record = (String, u64, u64, Vec<u8>);

/// Messages for the writer thread, handed over once per polling round so
/// that the writer wakes once per round, not once per message.
struct Sink {
    tx: std::sync::mpsc::Sender<Vec<Record>>,
    batch: Vec<Record>,
}

impl Sink {
    fn write(&mut self, topic: &str, log_time: u64, publish_time: u64, data: &[u8]) -> Result<()> {
        self.batch
            .push((topic.to_string(), log_time, publish_time, data.to_vec()));
        Ok(())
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
