//! The recorder's end: after `done`, every message the nodes announced in
//! their final counts is recorded, or the grace runs out and the loss is
//! named.

use super::Recorder;
use crate::nodes::runtime::{Drain, DrainGrace, Runtime, Shortfall, DRAIN_GRACE};
use crate::nodes::{NodeCtx, NodeKind};
use crate::transport::RawSubscriber;
use std::collections::BTreeMap;

/// The stream topics whose counts a drain checks (relative names).
const COUNTED: [&str; 4] = ["transitions/raw", "transitions/rewarded", "eval", "stats"];

impl Recorder<'_> {
    /// After `done`: whether every announced message was recorded. If some
    /// never arrived, after the grace the bag is closed with the loss named
    /// (a run never hangs on its recorder).
    pub(super) fn drained(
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
