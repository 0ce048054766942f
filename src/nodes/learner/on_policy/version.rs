//! One weights version of the on-policy learner: the weights go out (at an
//! evaluation point, and the wait for its evaluation), the batches come
//! back (see [`rules::Gather`]), the update runs.

use super::{Learner, PhaseRun};
use crate::msgs::convert::{rollout_from_batches, ValidBatch};
use crate::msgs::{PolicyWeights, TrainStats, TransitionBatch};
use crate::nodes::handoff::export_weights;
use crate::nodes::learner::rules::{self, Gather, Next};
use crate::nodes::learner::CheckpointState;
use crate::nodes::learner::{await_eval, mean_return};
use crate::nodes::params::Phase;
use crate::nodes::runtime::Runtime;
use crate::nodes::NodeKind;
use crate::rl::train::OnPolicy;
use anyhow::{bail, Result};
use std::time::{Duration, Instant};

impl Learner<'_> {
    /// The agent's weights as the next version, and at an evaluation point
    /// the wait for its evaluation; `None` if stopped during that wait.
    pub(super) fn publish(
        &mut self,
        rt: &mut Runtime,
        ph: &mut PhaseRun,
        phase: &Phase,
    ) -> Result<Option<PolicyWeights>> {
        let t = Instant::now();
        let mut w = weights_msg(ph.agent.as_ref(), &self.ctx.params.run, phase, &self.st)?;
        self.times.export += t.elapsed();
        w.evaluate = ph.schedule.take(self.st.phase_steps, phase.steps);
        let at = w.evaluate.then_some(self.st.phase_steps);
        if w.evaluate {
            // Announced first, so that an evaluator can tell these
            // weights from older ones a DDS late joiner is replayed.
            let next = self.st.version + 1;
            rt.set(|s| s.awaiting_eval = Some(next));
        }
        let t = Instant::now();
        self.issue(&mut w, at)?;
        self.times.publish += t.elapsed();
        if !(w.evaluate && self.peers.evaluated) {
            return Ok(Some(w));
        }
        let done = await_eval(self.ctx, rt, &mut self.peers, &mut self.ports, &w)?;
        Ok(done.then_some(w))
    }

    /// Publishes `w` as a new version, first recording progress where the
    /// rules say so (see [`rules::progress_due`]).
    pub(super) fn issue(&mut self, w: &mut PolicyWeights, evaluated: Option<u64>) -> Result<u64> {
        self.st.version += 1;
        w.policy_version = self.st.version;
        if self.ck_on
            && rules::progress_due(
                &mut self.reserved,
                self.st.version,
                self.st.phase_index,
                evaluated,
            )
        {
            self.ck.save_progress(&self.reserved)?;
        }
        self.ports.weights.publish(w)?;
        Ok(self.st.version)
    }

    /// Workers the current version waits for: the graph's env nodes not
    /// gone silent, or `num_workers` with the graph unknown; but no more
    /// than those whose own copy of the weights went out (at least one).
    /// With it, when the next worker's copy would count as unreachable.
    pub(super) fn live_workers(&self, rt: &Runtime, now: Instant) -> (usize, Option<Instant>) {
        let n = self.ctx.params.run.num_workers;
        let live = if self.workers.is_empty() {
            n
        } else {
            self.workers
                .iter()
                .filter(|w| !rt.peer_lost(w))
                .count()
                .min(n)
        };
        let (cut, next) = self.ports.weights.unreachable(now);
        (live.min(n.saturating_sub(cut)).max(1), next)
    }

    /// Whether an env worker is paused by a lifecycle client.
    pub(super) fn worker_paused(&self, rt: &Runtime) -> bool {
        rt.peers.iter().any(|(n, p)| {
            p.status.paused && (self.workers.contains(n) || p.status.kind == NodeKind::Env)
        })
    }

    /// The batches of `w`'s version (see [`rules::Gather`]); `None` if
    /// stopped first. A reward node that restarted gets the same weights
    /// again as a new version.
    pub(super) fn gather(
        &mut self,
        rt: &mut Runtime,
        w: &mut PolicyWeights,
        phase: &Phase,
    ) -> Result<Option<Gather<TransitionBatch>>> {
        let node = &self.ctx.params.node.learner;
        let timeout = Duration::from_millis(node.worker_timeout_ms.max(1));
        let mut g = self.new_gather(w, phase, timeout);
        // A long wait is logged once every 10 s of it.
        self.log_wait = Instant::now();
        loop {
            while let Some(b) = self.ports.batches.try_recv()? {
                self.offer(&mut g, b);
            }
            if let Some(r) = self.rows.as_mut() {
                r.poll()?;
            }
            let now = Instant::now();
            let (want, recheck) = self.live_workers(rt, now);
            let until = match g.next(now, want, self.worker_paused(rt)) {
                Next::Proceed => break,
                Next::Partial => {
                    self.ctx.log(format!(
                        "update v{}: {} of {} workers answered within {} ms; training on those",
                        g.version(),
                        g.count(),
                        self.ctx.params.run.num_workers,
                        timeout.as_millis()
                    ));
                    break;
                }
                Next::Resend => {
                    self.ctx.log(format!(
                        "update v{v}: {} of {want} batches after {} ms; sending v{v} again",
                        g.count(),
                        g.waited_ms(now),
                        v = g.version(),
                    ));
                    self.ports.weights.resend(w)?;
                    continue;
                }
                Next::Wait(until) => recheck.map_or(until, |r| r.min(until)),
            };
            if rt.stopped() {
                return Ok(None);
            }
            let ev = rt.wait(Some(until))?;
            if let Some(n) = self.peers.reward_restarted(rt, &ev) {
                // A batch it held may have died with it. The evaluation
                // of these weights is done: the copy asks for none.
                self.ctx.log(format!(
                    "{n} restarted and is ready: re-issuing v{} as v{}",
                    g.version(),
                    self.st.version + 1
                ));
                w.evaluate = false;
                let v = self.issue(w, None)?;
                g.reissued(v, Instant::now());
            }
            self.peers.check_failed(rt)?;
            if !g.started() && self.log_wait.elapsed() > Duration::from_secs(10) {
                self.ctx.log(format!(
                    "update v{}: no batch for 10 s, still waiting",
                    g.version()
                ));
                self.log_wait = Instant::now();
            }
        }
        self.stale += g.stale;
        self.carry = g.take_ahead();
        rt.dropped("transitions/rewarded", self.ports.batches.rejected());
        Ok(Some(g))
    }

    /// Trains on the gathered batches (after adopting the workers' policy
    /// rows), then publishes the statistics and checkpoints on schedule.
    pub(super) fn update(
        &mut self,
        rt: &mut Runtime,
        ph: &mut PhaseRun,
        phase: &Phase,
        g: Gather<TransitionBatch>,
        t_wait: Instant,
    ) -> Result<()> {
        let version = g.version();
        let got = g.into_batches();
        let from: Vec<u32> = got.keys().copied().collect();
        // What the update trains on, for the record (`bag verify` follows it).
        let (batch_workers, batch_env_steps, batch_versions) = self.note_trained(&got);
        let n_states = self.world.num_states();
        let list: Result<Vec<ValidBatch>, _> = got
            .into_values()
            .map(|b| ValidBatch::check(b, n_states))
            .collect();
        let ro = match list
            .and_then(|l| rollout_from_batches(&l, version, self.ctx.params.run.weights_precision))
        {
            Ok(r) => r,
            Err(e) => {
                self.ctx
                    .log(format!("update v{version}: rejected batches: {e}"));
                return Ok(());
            }
        };
        let t_update = Instant::now();
        self.times.wait += t_update - t_wait;
        if let Some(r) = self.rows.as_mut() {
            let rows_wait = Duration::from_millis(self.ctx.params.node.learner.rows_wait_ms);
            r.await_rows(rt, version, &phase.name, &from, rows_wait)?;
            let agent = ph.agent.as_mut();
            r.adopt(self.ctx, rt, agent, version, &phase.name, from.into_iter())?;
        }
        let m = ph.agent.update(&ro);
        self.times.update += t_update.elapsed();
        let n = ro.len() as u64;
        self.st.phase_steps += n;
        self.st.total_steps += n;
        self.st.updates += 1;
        let sps = ph.rate.add(n);
        let returns = &ro.episode_returns;
        self.ports.stats.publish(&mut TrainStats {
            policy_version: version,
            env_steps: self.st.total_steps,
            phase_env_steps: self.st.phase_steps,
            phase: phase.name.clone(),
            transitions: m.transitions as u32,
            policy_loss: m.policy_loss,
            value_loss: m.value_loss,
            entropy: m.entropy,
            sps,
            episodic_return: mean_return(returns),
            batch_workers,
            batch_env_steps,
            batch_versions,
            ..Default::default()
        })?;
        if self.ck_on
            && rules::checkpoint_due(
                self.st.updates,
                self.ctx.params.node.learner.checkpoint_every,
            )
        {
            self.ck.save(&self.st, &ph.agent.export_all())?;
        }
        Ok(())
    }
}

/// The weights message of one update (kept: it may have to be re-issued).
/// Weights that diverged to NaN or infinity fail the run here, clearly,
/// rather than being rejected by every receiver.
fn weights_msg(
    agent: &dyn OnPolicy,
    run: &crate::nodes::params::RunParams,
    phase: &Phase,
    st: &CheckpointState,
) -> Result<PolicyWeights> {
    let mut w = match export_weights(agent, run.weights_precision) {
        Ok(w) => w,
        Err((i, x)) => bail!(
            "phase {}: the policy's weights diverged at {} env steps (value {i} is {x})",
            phase.name,
            st.total_steps,
        ),
    };
    w.env_steps = st.total_steps;
    w.phase_env_steps = st.phase_steps;
    w.algorithm = format!("{:?}", run.algorithm);
    w.phase = phase.name.clone();
    Ok(w)
}
