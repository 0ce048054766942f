//! The batches between the on-policy learner's updates under a policy lag:
//! those that came ahead of their update (carried to the next gather) and
//! those already trained on (a late copy of one is dropped).

use super::Learner;
use crate::msgs::{PolicyWeights, TransitionBatch};
use crate::nodes::learner::rules::Gather;
use crate::nodes::params::Phase;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Workers, env steps and versions of an update's batches.
pub(super) type BatchIds = (Vec<u32>, Vec<u64>, Vec<u64>);

impl Learner<'_> {
    /// The gather of `w`'s batches, offered first what came ahead of its
    /// turn during the last one (policy lag).
    pub(super) fn new_gather(
        &mut self,
        w: &PolicyWeights,
        phase: &Phase,
        timeout: Duration,
    ) -> Gather<TransitionBatch> {
        let resend = Duration::from_millis(self.ctx.params.node.learner.resend_ms);
        let lag = self.ctx.params.run.max_policy_lag;
        let now = Instant::now();
        let mut g = Gather::new(w.policy_version, &phase.name, lag, timeout, resend, now);
        for b in std::mem::take(&mut self.carry) {
            self.offer(&mut g, b);
        }
        g
    }

    /// Offers a batch to the gather, unless (under a lag) it is a late
    /// copy of one an earlier update trained on: dropped as stale.
    pub(super) fn offer(&mut self, g: &mut Gather<TransitionBatch>, b: TransitionBatch) {
        if self.trained.contains(&(b.worker_id, b.env_steps)) {
            self.stale += 1;
            return;
        }
        g.offer(b, Instant::now());
    }

    /// The identities of the batches an update trains on: (workers, their
    /// env steps, versions). Under a lag they are kept (a late copy of one
    /// may come within a later update's window); the last few per worker
    /// are enough: a copy is at most a lag late.
    pub(super) fn note_trained(&mut self, got: &BTreeMap<u32, TransitionBatch>) -> BatchIds {
        let ids = got
            .values()
            .map(|b| (b.worker_id, b.env_steps, b.policy_version));
        let (workers, steps, versions): BatchIds = ids.collect();
        let run = &self.ctx.params.run;
        if run.max_policy_lag > 0 {
            let keep = 4 * (run.max_policy_lag as usize + 1) * run.num_workers;
            self.trained
                .extend(workers.iter().copied().zip(steps.iter().copied()));
            while self.trained.len() > keep {
                self.trained.pop_front();
            }
        }
        (workers, steps, versions)
    }
}
