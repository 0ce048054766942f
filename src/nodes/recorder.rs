//! recorder node: every topic into one MCAP bag, the bytes exactly as they
//! travelled. Weights are large, so only those an evaluation used are kept
//! (plus every `weights_every`-th, if set); they wait in a small buffer
//! until the evaluation that names their version arrives.

use super::{NodeCtx, DONE};
use crate::bag::{peek_header, BagWriter};
use crate::msgs::{all_schemas, Cdr, CdrReader, Message, MsgHeader, PolicyWeights};
use crate::transport::RawSubscriber;
use anyhow::{Context, Result};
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
        subs.push((t.name.clone(), ctx.transport.subscriber(t)?));
    }
    let mut bag = BagWriter::create(&path, &all, &all_schemas())
        .with_context(|| format!("creating bag {}", path.display()))?;
    ctx.log(format!("recording {} topics to {}", all.len(), path.display()));
    let policy = topics.policy().name;
    let eval = topics.eval().name;
    // Weights waiting for an evaluation: version → (log time, bytes).
    let mut pending: BTreeMap<u64, (u64, Vec<u8>)> = BTreeMap::new();
    let mut written: BTreeSet<u64> = BTreeSet::new();
    let mut evaluated: BTreeSet<u64> = BTreeSet::new();
    let mut weights_seen = 0u64;
    let mut done_at: Option<Instant> = None;
    let mut quiet_since = Instant::now();
    while !ctx.stopped() {
        let mut any = false;
        for (name, sub) in subs.iter_mut() {
            while let Some(data) = sub.try_recv()? {
                any = true;
                let log_time = now_ns();
                let publish_time = peek_header(&data).map_or(log_time, |h| h.stamp.nanos());
                if *name == policy {
                    let Some((_, v)) = version_of(&data) else {
                        ctx.log("unreadable weights message recorded as is");
                        bag.write(name, log_time, publish_time, &data)?;
                        continue;
                    };
                    weights_seen += 1;
                    let is_done = PolicyWeights::decode(&data).is_ok_and(|w| w.phase == DONE);
                    if is_done {
                        done_at.get_or_insert_with(Instant::now);
                    }
                    let decimated = node.weights_every > 0 && weights_seen % node.weights_every == 0;
                    if is_done || decimated || evaluated.contains(&v) {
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
        if any {
            quiet_since = Instant::now();
        } else {
            // After the run ends, keep recording until the topics go quiet.
            if done_at.is_some() && quiet_since.elapsed() > Duration::from_millis(1500) {
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    bag.finish()?;
    ctx.log(format!("bag closed: {}", path.display()));
    Ok(())
}
