//! The off-policy learner (DQN): env workers act ε-greedily with the
//! newest Q-network they have and stream transitions into this node's
//! replay buffer; every batch is stored and trained on (train every 4
//! steps, target updates on schedule), then fresh weights go out. Batches
//! of any policy version are used — that is what off-policy means — but
//! only those of the current phase. ε follows the learner's step count
//! (weights carry it). Readiness, evaluation points and the end of the run
//! work as for the on-policy learners. The replay buffer is not
//! checkpointed.

use super::{await_end, await_eval, mean_return, publish_done, Peers, StepRate};
use crate::gridworld::Gridworld;
use crate::msgs::convert::ValidBatch;
use crate::msgs::{PolicyWeights, TrainStats, TransitionBatch};
use crate::nn::Params;
use crate::nodes::node::{Node, Stream};
use crate::nodes::params::Phase;
use crate::nodes::retry::Retry;
use crate::nodes::runtime::Runtime;
use crate::nodes::{EvalSchedule, LearnerPorts, NodeCtx, NodeKind};
use crate::rl::agent;
use crate::rl::dqn::Dqn;
use crate::rl::seeds::{JobKind, Role};
use anyhow::{Context, Result};
use std::collections::HashMap;

/// The DQN learner node: its ports, the phases' final Q-networks, the
/// newest version and the run's env steps.
pub(super) struct Learner<'a> {
    ctx: &'a NodeCtx,
    world: Gridworld,
    goal: usize,
    ports: LearnerPorts,
    peers: Peers,
    finals: HashMap<String, Params>,
    version: u64,
    total: u64,
}

/// One phase in progress.
struct PhaseRun<'p> {
    phase: &'p Phase,
    dqn: Dqn,
    steps: u64,
    schedule: EvalSchedule,
    rate: StepRate,
}

impl<'a> Node<'a> for Learner<'a> {
    const KIND: NodeKind = NodeKind::Learner;

    fn open(ctx: &'a NodeCtx, _: &mut Runtime) -> Result<Self> {
        let world = ctx.world()?;
        if ctx.params.node.learner.checkpoint_every > 0 {
            ctx.log(
                "DQN: checkpoints are not written (the replay buffer would have to be saved too)",
            );
        }
        Ok(Learner {
            ctx,
            goal: ctx.goal(&world)?,
            world,
            ports: LearnerPorts::open(ctx)?,
            peers: Peers::new(ctx),
            finals: HashMap::new(),
            version: 0,
            total: 0,
        })
    }

    fn streams(&mut self) -> Vec<Stream> {
        super::streams(self.ctx, &mut self.ports)
    }

    /// Step 0 once every node is ready; then the phases, then the end.
    fn serve(mut self, rt: &mut Runtime) -> Result<()> {
        super::step_zero(self.ctx, rt, &mut self.peers)?;
        for phase in &self.ctx.params.run.phases {
            if rt.stopped() || !self.run_phase(rt, phase)? {
                return Ok(());
            }
        }
        if rt.stopped() {
            return Ok(());
        }
        self.finish(rt)
    }
}

impl Learner<'_> {
    /// Trains one phase; `false` if stopped.
    fn run_phase(&mut self, rt: &mut Runtime, phase: &Phase) -> Result<bool> {
        let run = &self.ctx.params.run;
        let job = JobKind::of_phase(phase.reward, self.goal);
        let seed = run.seeds().of(Role::Agent, job.index());
        let mut dqn = agent::off_policy(run.algorithm, &run.dqn, &self.world, seed);
        if phase.init != "random" {
            let p = self.finals.get(&phase.init).with_context(|| {
                format!("phase {}: no final weights of {}", phase.name, phase.init)
            })?;
            dqn.import_q(p).map_err(anyhow::Error::msg)?;
        }
        self.ctx.log(format!(
            "phase {} ({} steps, init {}, DQN)",
            phase.name, phase.steps, phase.init
        ));
        let mut ph = PhaseRun {
            phase,
            dqn,
            steps: 0,
            schedule: EvalSchedule::new(run.eval_every),
            rate: StepRate::new(),
        };
        loop {
            let Some(w) = self.publish(rt, &mut ph)? else {
                return Ok(false);
            };
            if ph.steps >= phase.steps || rt.stopped() {
                break;
            }
            let Some(b) = self.next_batch(rt, &w, phase)? else {
                break;
            };
            self.observe(&mut ph, b)?;
        }
        self.finals.insert(phase.name.clone(), ph.dqn.export_q());
        Ok(true)
    }

    /// The Q-network as the next version, and at an evaluation point the
    /// wait for its evaluation; `None` if stopped during that wait.
    fn publish(&mut self, rt: &mut Runtime, ph: &mut PhaseRun) -> Result<Option<PolicyWeights>> {
        self.version += 1;
        let version = self.version;
        let mut w = PolicyWeights::from_owned_params(ph.dqn.export_q_wire());
        w.policy_version = version;
        w.env_steps = self.total;
        w.phase_env_steps = ph.steps;
        w.algorithm = format!("{:?}", self.ctx.params.run.algorithm);
        w.phase = ph.phase.name.clone();
        w.evaluate = ph.schedule.take(ph.steps, ph.phase.steps);
        if w.evaluate {
            rt.set(|s| s.awaiting_eval = Some(version));
        }
        self.ports.weights.publish(&mut w)?;
        if !(w.evaluate && self.peers.evaluated) {
            return Ok(Some(w));
        }
        let done = await_eval(self.ctx, rt, &mut self.peers, &mut self.ports, &w)?;
        Ok(done.then_some(w))
    }

    /// The next batch of this phase, from any worker and version; `None`
    /// if stopped. A worker that lost the phase's first weights acts in the
    /// old phase: they are sent again until its batches come.
    fn next_batch(
        &mut self,
        rt: &mut Runtime,
        w: &PolicyWeights,
        phase: &Phase,
    ) -> Result<Option<TransitionBatch>> {
        let mut retry = Retry::new(self.peers.resend);
        loop {
            while let Some(b) = self.ports.batches.try_recv()? {
                if b.phase == phase.name {
                    return Ok(Some(b));
                }
            }
            if rt.stopped() {
                return Ok(None);
            }
            if retry.due() {
                self.ctx.log(format!(
                    "v{}: no batch of phase {} after {} ms; sending v{} again",
                    w.policy_version,
                    phase.name,
                    retry.waited_ms(),
                    w.policy_version
                ));
                self.ports.weights.resend(w)?;
            }
            rt.wait(Some(retry.deadline()))?;
            self.peers.check_failed(rt)?;
        }
    }

    /// Stores a batch in the replay buffer (training on schedule) and
    /// publishes the statistics.
    fn observe(&mut self, ph: &mut PhaseRun, b: TransitionBatch) -> Result<()> {
        let worker = b.worker_id;
        let b = match ValidBatch::check(b, self.world.num_states()) {
            Ok(b) => b,
            Err(e) => {
                self.ctx
                    .log(format!("rejected a batch from worker {worker}: {e}"));
                return Ok(());
            }
        };
        let e = b.num_envs as usize;
        for k in 0..b.steps as usize {
            let tr: Vec<_> = (k * e..(k + 1) * e)
                .map(|j| {
                    (
                        b.states[j] as usize,
                        (b.goals[j] >= 0).then_some(b.goals[j] as usize),
                        b.actions[j] as usize,
                        b.rewards[j],
                        b.next_states[j] as usize,
                    )
                })
                .collect();
            ph.dqn.observe(&tr);
        }
        let n = b.len() as u64;
        ph.steps += n;
        self.total += n;
        let sps = ph.rate.add(n);
        let returns = &b.episode_returns;
        self.ports.stats.publish(&mut TrainStats {
            policy_version: self.version,
            env_steps: self.total,
            phase_env_steps: ph.steps,
            phase: ph.phase.name.clone(),
            transitions: b.len() as u32,
            policy_loss: f32::NAN,
            value_loss: f32::NAN,
            entropy: f32::NAN,
            sps,
            episodic_return: mean_return(returns),
            ..Default::default()
        })?;
        Ok(())
    }

    /// The run's end: `done`, the final counts, the wait for every node.
    fn finish(mut self, rt: &mut Runtime) -> Result<()> {
        let ctx = self.ctx;
        ctx.log(format!("done: {} env steps", self.total));
        let p = &mut self.ports;
        let done = publish_done(&mut p.weights, self.version + 1, self.total)?;
        rt.end_stream("stats", &mut p.stats, &[("policy", p.weights.published())]);
        rt.dropped("transitions/rewarded", p.batches.rejected());
        let (batches, evals) = (&mut p.batches, &mut p.evals);
        await_end(ctx, rt, &mut self.peers, &mut p.weights, &done, &mut || {
            while batches.try_recv()?.is_some() {}
            while evals.try_recv()?.is_some() {}
            Ok(())
        })
    }
}
