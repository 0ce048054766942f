//! Where the learner's weights go: the `policy` topic (evaluator, recorder,
//! ROS 2 tools), and in ros2 runs of several env workers also each
//! worker's own topic (`policy/worker_<id>`), which the learner never waits
//! for. DDS holds a reliable writer back until every matched reader has
//! acknowledged, and a reader behind a cut link stays matched until its
//! participant's lease ends (50 s for RustDDS): on a shared topic one cut
//! worker would stop the run. With a topic each, it stops only its own
//! copy, which waits (the newest only) until the link is back.

use crate::msgs::PolicyWeights;
use crate::nodes::NodeCtx;
use crate::transport::{Publisher, TransportError};
use std::time::{Duration, Instant};

/// A worker whose own copy of the weights has not gone out for this long
/// cannot be acting on them: the learner no longer waits for its batch.
/// (A healthy worker's copy goes out within a few milliseconds, once it
/// acknowledged the previous one.)
pub const UNREACHABLE_AFTER: Duration = Duration::from_millis(500);

pub struct WeightsOut {
    shared: Publisher<PolicyWeights>,
    own: Vec<Publisher<PolicyWeights>>,
}

impl WeightsOut {
    pub fn open(ctx: &NodeCtx) -> anyhow::Result<WeightsOut> {
        let (t, topics, run) = (ctx.transport.as_ref(), ctx.topics(), &ctx.params.run);
        let shared = Publisher::new(t, topics.policy(), &run.run_id, &ctx.name)?;
        let own = if ctx.own_weights_topics() {
            (0..run.num_workers as u32)
                .map(|id| Publisher::new(t, topics.policy_of(id), &run.run_id, &ctx.name))
                .collect::<Result<_, _>>()?
        } else {
            Vec::new()
        };
        Ok(WeightsOut { shared, own })
    }

    /// Publishes `w` as a new message (stamp and number set), then the same
    /// bytes on each worker's own topic.
    pub fn publish(&mut self, w: &mut PolicyWeights) -> Result<(), TransportError> {
        self.shared.publish(w)?;
        self.copies(w)
    }

    /// Publishes `w` again exactly as it went out, everywhere.
    pub fn resend(&mut self, w: &PolicyWeights) -> Result<(), TransportError> {
        self.shared.resend(w)?;
        self.copies(w)
    }

    fn copies(&mut self, w: &PolicyWeights) -> Result<(), TransportError> {
        for p in &mut self.own {
            p.resend(w)?;
        }
        Ok(())
    }

    /// Messages published on `policy` so far.
    pub fn published(&self) -> u64 {
        self.shared.published()
    }

    /// Workers whose own copy has waited [`UNREACHABLE_AFTER`] or more, and
    /// when the next one still waiting would reach it.
    pub fn unreachable(&self, now: Instant) -> (usize, Option<Instant>) {
        let (mut n, mut next) = (0, None::<Instant>);
        for waited in self.own.iter().filter_map(|p| p.blocked_for()) {
            if waited >= UNREACHABLE_AFTER {
                n += 1;
            } else {
                let at = now + (UNREACHABLE_AFTER - waited);
                next = Some(next.map_or(at, |t| t.min(at)));
            }
        }
        (n, next)
    }
}
