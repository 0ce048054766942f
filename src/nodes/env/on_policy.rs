//! The on-policy worker: one rollout, and one batch, per weights version.

use super::ahead::Ahead;
use super::{phase_env, phase_seeds, weights_phase, Phase, Worker};
use crate::msgs::convert::batch_from_rollout;
use crate::msgs::{PolicyRows, PolicyWeights, Time, TransitionBatch};
use crate::nodes::handoff::{policy_rows, receive, Received};
use crate::nodes::params::WirePhase;
use crate::nodes::runtime::{NodeState, Runtime};
use crate::nodes::status::Timings;
use crate::nodes::NodeCtx;
use crate::rl::agent;
use crate::rl::env::VecEnv;
use crate::rl::train::OnPolicy;
use crate::transport::Publisher;
use anyhow::Result;
use std::time::{Duration, Instant};

/// Where a worker's time goes, summed over its batches: receiving and
/// decoding weights, checking and importing them, the rollout, encoding
/// and publishing the batch.
#[derive(Debug, Default, Clone, Copy)]
struct BatchTimes {
    receive: Duration,
    check: Duration,
    rollout: Duration,
    publish: Duration,
}

/// A worker's phase: its name, its actor and its environments.
type PhaseState = (String, Box<dyn OnPolicy + Send>, VecEnv);

/// What the newest weights ask of an on-policy worker.
enum Step {
    /// Act on them: (version, stamp, phase steps).
    Act(u64, Time, u64),
    /// Nothing to act on (no weights, a repeat, refused weights).
    Skip,
    /// The run is over.
    Done,
    /// Asked to stop.
    Stopped,
}

/// An on-policy worker: one batch per weights version, or under a policy
/// lag as many as the lag allows.
struct OnPolicyWorker<'a> {
    ctx: &'a NodeCtx,
    w: Worker,
    /// The policy rows a rollout computed, for the learner (one host only).
    rows_out: Option<Publisher<PolicyRows>>,
    state: Option<PhaseState>,
    /// The weights acted on last.
    last: Option<(u64, Time)>,
    /// The batch sent for `last`: the answer to those weights sent again.
    sent: Option<TransitionBatch>,
    steps: u64,
    /// The run's only worker splits each rollout step's new rows over both
    /// cores, as the in-process loop does; several workers would contend
    /// for the cores, so each keeps its rollout on one (as does a lone
    /// worker under a policy lag: it acts while the learner updates).
    alone: bool,
    times: BatchTimes,
    batches: u32,
    /// The run's `max_policy_lag`: with k ≥ 1 the worker acts again on the
    /// weights it holds, up to k batches ahead of the learner (see
    /// [`Ahead`]), instead of waiting for each update.
    lag: u64,
    ahead: Ahead,
    /// Weights refused: of a phase the run does not have, or failing their
    /// check (dropped, counted in the status with those the subscriber
    /// refused).
    refused: u64,
}

pub(super) fn run(ctx: &NodeCtx, rt: &mut Runtime, w: Worker) -> Result<()> {
    let run = &ctx.params.run;
    // Over one host's memory the rows the policy computed while acting go
    // to the learner, which then need not compute them again (a copy
    // against the work of computing them); over DDS workers may be on
    // other hosts, so nothing is sent. Not waited for: a learner that
    // misses them computes them.
    // Only rows of the learner's own policy are of use to it.
    let share = ctx.params.node.env.share_rows && run.acts_on_learners_policy();
    let rows_out = match ctx.transport.one_host() && share {
        true => Some(Publisher::<PolicyRows>::new(
            ctx.transport.as_ref(),
            ctx.topics().policy_rows(),
            &run.run_id,
            &ctx.name,
        )?),
        false => None,
    };
    ctx.log(format!(
        "worker {}: waiting for weights on {}",
        w.wid, w.policy.topic.name
    ));
    let mut worker = OnPolicyWorker {
        ctx,
        w,
        rows_out,
        state: None,
        last: None,
        sent: None,
        steps: 0,
        alone: run.num_workers == 1 && run.max_policy_lag == 0,
        times: BatchTimes::default(),
        batches: 0,
        refused: 0,
        lag: run.max_policy_lag,
        ahead: Ahead::default(),
    };
    loop {
        match worker.receive(rt)? {
            Step::Act(version, stamp, at) => worker.act(rt, version, stamp, at)?,
            Step::Skip => {}
            Step::Done => break,
            Step::Stopped => return Ok(()),
        }
    }
    let timings = worker.timings();
    ctx.log(timings.describe());
    rt.set(|s| s.timings = Some(timings));
    rt.end_stream("transitions/raw", &mut worker.w.out, &[]);
    Ok(())
}

impl OnPolicyWorker<'_> {
    /// Reads the newest weights where they lie: within the worker's phase
    /// each message is checked and imported from the transport's buffer
    /// (`receive`); waits if there are none.
    fn receive(&mut self, rt: &mut Runtime) -> Result<Step> {
        if rt.paused() {
            // Paused by a lifecycle client: the weights wait where they
            // are (the newest is kept), and so does the learner.
            if rt.stopped() {
                return Ok(Step::Stopped);
            }
            rt.wait(None)?;
            return Ok(Step::Skip);
        }
        let t0 = Instant::now();
        let mut checking = Duration::ZERO;
        let mut newest = None;
        let (state, last) = (&mut self.state, self.last.as_ref());
        while let Some(r) = self
            .w
            .policy
            .try_recv_view(|v| receive(v, state, last, &mut checking))?
        {
            newest = Some(r);
        }
        let Some(got) = newest else {
            // What the subscriber refused shows at once, too.
            self.count_refused(rt, 0);
            if rt.stopped() {
                return Ok(Step::Stopped);
            }
            if let Some(step) = self.act_ahead() {
                return Ok(step);
            }
            rt.wait(None)?;
            return Ok(Step::Skip);
        };
        self.times.receive += t0.elapsed().saturating_sub(checking);
        self.times.check += checking;
        match got {
            Received::Repeat => {
                // The learner lacks this batch (lost here or at the reward
                // node): the same bytes again, not a new rollout.
                if let Some(b) = self.sent.as_ref() {
                    self.w.out.resend(b)?;
                }
                Ok(Step::Skip)
            }
            Received::Imported { head, outcome } => {
                if let Err(e) = outcome {
                    self.ctx.log(e);
                    self.count_refused(rt, 1);
                    self.ahead.spoiled = true;
                    return Ok(Step::Skip);
                }
                self.count_refused(rt, 0);
                let (v, stamp, at) = (head.policy_version, head.header.stamp, head.phase_env_steps);
                self.ahead.at = at;
                self.ahead.spoiled = false;
                // New weights of a phase still training are always answered
                // (the learner waits for them), also when acting ahead had
                // counted the phase as done.
                Ok(Step::Act(v, stamp, at))
            }
            Received::Copied(w) => self.enter_phase(rt, w),
        }
    }

    /// Under a policy lag, with no newer weights: another batch on the
    /// weights held, if the next batch may be that far behind and the
    /// phase will still train on it.
    fn act_ahead(&self) -> Option<Step> {
        let (phase, _, _) = self.state.as_ref()?;
        let (version, stamp) = self.last.clone()?;
        let a = &self.ahead;
        if self.sent.is_none() || !a.allows(version, self.lag) {
            return None;
        }
        let Some(WirePhase::Train(p)) = self.ctx.params.run.wire_phase(phase) else {
            return None;
        };
        let at = a.due_at(version);
        (at < p.steps).then_some(Step::Act(version, stamp, at))
    }

    /// Counts `n` more refused weights in the status.
    fn count_refused(&mut self, rt: &Runtime, n: u64) {
        self.refused += n;
        rt.dropped("policy", self.w.policy.rejected() + self.refused);
    }

    /// Weights of another phase (or the end): a new phase's actor and
    /// environments, made only from weights that passed the check.
    fn enter_phase(&mut self, rt: &Runtime, mut w: PolicyWeights) -> Result<Step> {
        let (ctx, run) = (self.ctx, &self.ctx.params.run);
        let reward = match weights_phase(ctx, rt, &self.w.policy, &mut self.refused, &w.phase) {
            Phase::Act(reward) => reward,
            Phase::Done => return Ok(Step::Done),
            Phase::Drop => return Ok(Step::Skip),
        };
        let t1 = Instant::now();
        let params = match w.take_params() {
            Ok(p) => p,
            Err(e) => {
                ctx.log(format!("rejected weights: {e}"));
                self.count_refused(rt, 1);
                return Ok(Step::Skip);
            }
        };
        // Seeded by the phase, not by this worker's history: a batch of
        // the old phase that the learner drops as stale (it arrives or not,
        // by timing) must not change the new phase.
        let (world, goal, wid) = (&self.w.world, self.w.goal, self.w.wid);
        let (actor_seed, env_seed) = phase_seeds(run, reward, goal, wid, w.phase_env_steps);
        let Some(mut agent) = agent::on_policy(run.algorithm, run.configs(), world, actor_seed)
        else {
            anyhow::bail!("algorithm {:?} has no on-policy actor", run.algorithm);
        };
        if let Err(e) = agent.import_policy(&params) {
            ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
            self.count_refused(rt, 1);
            return Ok(Step::Skip);
        }
        let env = phase_env(ctx, world, goal, &w.phase, reward, env_seed);
        self.state = Some((w.phase.clone(), agent, env));
        self.ahead = Ahead {
            base: w.policy_version,
            at: w.phase_env_steps,
            ..Ahead::default()
        };
        self.times.check += t1.elapsed();
        Ok(Step::Act(
            w.policy_version,
            w.header.stamp,
            w.phase_env_steps,
        ))
    }

    /// One rollout with the weights of `version`, published as its batch
    /// (none for a phase's last weights: evaluated, never trained on, so
    /// every batch a worker sends is one an update waits for).
    fn act(&mut self, rt: &Runtime, version: u64, stamp: Time, at: u64) -> Result<()> {
        let run = &self.ctx.params.run;
        let (phase, agent, env) = self.state.as_mut().expect("a phase to act in");
        self.last = Some((version, stamp));
        if matches!(run.wire_phase(phase), Some(WirePhase::Train(p)) if at >= p.steps) {
            self.sent = None;
            return Ok(());
        }
        if rt.state() != NodeState::Running {
            rt.set_state(NodeState::Running, "");
        }
        let t2 = Instant::now();
        let ro = match self.alone {
            true => agent.act(env),
            false => crate::nn::serially(|| agent.act(env)),
        };
        let t3 = Instant::now();
        self.steps += ro.len() as u64;
        // Published before the batch, so that they are there when the
        // batch reaches the learner (through the reward node).
        if let Some(pub_) = self.rows_out.as_mut() {
            if let Some(mut r) = policy_rows(agent.as_ref(), &ro.obs) {
                r.worker_id = self.w.wid;
                r.policy_version = version;
                r.phase = phase.clone();
                // Only a saving: a failure (rows above the message size
                // limit, say) stops them, not the worker.
                if let Err(e) = pub_.publish(&mut r) {
                    self.ctx
                        .log(format!("policy rows not sent from now on: {e}"));
                    self.rows_out = None;
                }
            }
        }
        let mut b = batch_from_rollout(&ro, self.w.wid);
        // What the learner corrects by when it trains on another policy's
        // actions (older weights, or these rounded to half precision).
        if !run.acts_on_learners_policy() {
            b.behaviour_log_probs = ro.behaviour_logp.clone();
        }
        self.ahead.sent += 1;
        self.ahead.per_update = (ro.len() * run.num_workers) as u64;
        b.policy_version = version;
        b.env_steps = self.steps;
        b.phase = phase.clone();
        self.w.out.publish(&mut b)?;
        self.times.rollout += t3 - t2;
        self.times.publish += t3.elapsed();
        self.batches += 1;
        self.sent = Some(b);
        Ok(())
    }

    /// Where the time went, per batch (published in the final status).
    fn timings(&self) -> Timings {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / self.batches.max(1) as f64;
        let t = &self.times;
        let parts = [
            ("receive+decode weights", t.receive),
            ("check+import", t.check),
            ("rollout", t.rollout),
            ("encode+publish", t.publish),
        ];
        Timings {
            unit: "batch".into(),
            units: self.batches as u64,
            ms: parts.iter().map(|(k, d)| (k.to_string(), ms(*d))).collect(),
            counts: [("env_steps".to_string(), self.steps)].into(),
        }
    }
}
