//! The DQN worker: streams batches with the newest Q-network it has.

use super::{phase_env, phase_seeds, weights_phase, Phase, Worker};
use crate::gridworld::Gridworld;
use crate::msgs::convert::batch_from_rollout;
use crate::msgs::{PolicyWeights, Time};
use crate::nodes::runtime::{NodeState, Runtime};
use crate::nodes::NodeCtx;
use crate::rl::agent::{self, PhaseReward};
use crate::rl::dqn::Dqn;
use crate::rl::env::VecEnv;
use crate::rl::rollout::collect;
use crate::rl::seeds::Role;
use crate::transport::Subscriber;
use anyhow::Result;

/// The newest weights waiting, if any (keep-last: older ones are skipped).
fn newest(policy: &mut Subscriber<PolicyWeights>) -> Result<Option<PolicyWeights>> {
    let mut w = None;
    while let Some(n) = policy.try_recv()? {
        w = Some(n);
    }
    Ok(w)
}

/// DQN workers act ε-greedily with the newest Q-network they have and keep
/// streaming batches (one episode length per batch) without waiting for new
/// weights; a full learner queue slows them down (reliable stream).
pub(super) fn run(ctx: &NodeCtx, rt: &mut Runtime, w: Worker) -> Result<()> {
    let run = &ctx.params.run;
    let Worker {
        wid,
        world,
        goal,
        mut policy,
        mut out,
    } = w;
    // Its weights are always the learner's; only ε-greedy draws are its own.
    let explore = run.seeds().of(Role::Explore, wid);
    let mut dqn = agent::off_policy(run.algorithm, &run.dqn, &world, explore);
    let mut rng = crate::nn::Rng::new(explore);
    let mut current: Option<(String, u64, VecEnv)> = None;
    let mut last: Option<(u64, Time)> = None;
    let mut steps = 0u64;
    // Refused weights, as in `run_on_policy`.
    let mut refused = 0u64;
    loop {
        if rt.stopped() {
            return Ok(());
        }
        if rt.paused() {
            // Paused by a lifecycle client: no batch until resumed.
            rt.wait(None)?;
            continue;
        }
        // Wait for the first weights; afterwards only look for newer ones.
        let newest = newest(&mut policy)?;
        if newest.is_none() && current.is_none() {
            rt.wait(None)?;
            continue;
        }
        if let Some(w) = newest {
            match weights_phase(ctx, rt, &policy, &mut refused, &w.phase) {
                Phase::Act(reward) => {
                    let q = DqnWorker {
                        ctx,
                        wid,
                        world: &world,
                        goal,
                    };
                    if let Err(e) = q.adopt(&mut dqn, &mut current, &mut last, &w, reward) {
                        ctx.log(format!("rejected weights v{}: {e}", w.policy_version));
                        refused += 1;
                        rt.dropped("policy", policy.rejected() + refused);
                    }
                }
                Phase::Done => break,
                Phase::Drop => continue,
            }
        }
        let Some((phase, version, env)) = current.as_mut() else {
            continue;
        };
        if rt.state() != NodeState::Running {
            rt.set_state(NodeState::Running, "");
        }
        // Statuses of peers are read between batches (no wait: DQN
        // workers stream).
        rt.poll_peers()?;
        let mut b = episode(&mut dqn, env, run.env.episode_length, &mut rng, wid);
        steps += b.len() as u64;
        b.policy_version = *version;
        b.env_steps = steps;
        b.phase = phase.clone();
        out.publish(&mut b)?;
    }
    rt.end_stream("transitions/raw", &mut out, &[]);
    Ok(())
}

/// One episode length of ε-greedy steps as a batch. The choices go in as
/// one-hot distributions: the shared rollout collector then records
/// exactly those actions.
fn episode(
    dqn: &mut Dqn,
    env: &mut VecEnv,
    length: usize,
    rng: &mut crate::nn::Rng,
    wid: u32,
) -> crate::msgs::TransitionBatch {
    let ro = collect(env, length, rng, |states, goals| {
        let actions = dqn.act(states, goals);
        dqn.set_steps(dqn.steps() + states.len());
        actions
            .into_iter()
            .map(|a| std::array::from_fn(|k| if k == a { 1.0 } else { 0.0 }))
            .collect()
    });
    batch_from_rollout(&ro, wid)
}

/// What a DQN worker's weights adoption needs to know.
struct DqnWorker<'a> {
    ctx: &'a NodeCtx,
    wid: u32,
    world: &'a Gridworld,
    goal: usize,
}

impl DqnWorker<'_> {
    /// Adopts weights not acted on yet: the Q-network and ε's step count,
    /// and in a new phase fresh environments; an error names what was
    /// wrong with them.
    fn adopt(
        &self,
        dqn: &mut Dqn,
        current: &mut Option<(String, u64, VecEnv)>,
        last: &mut Option<(u64, Time)>,
        w: &PolicyWeights,
        reward: PhaseReward,
    ) -> Result<(), String> {
        let key = (w.policy_version, w.header.stamp.clone());
        if last.as_ref() == Some(&key) {
            return Ok(());
        }
        *last = Some(key);
        let p = w.to_params().map_err(|e| e.to_string())?;
        dqn.import_q(&p).map_err(|e| e.to_string())?;
        dqn.set_steps(w.phase_env_steps as usize);
        match current.as_mut() {
            Some(c) if c.0 == w.phase => c.1 = w.policy_version,
            _ => {
                let run = &self.ctx.params.run;
                let (_, seed) = phase_seeds(run, reward, self.goal, self.wid, w.phase_env_steps);
                let env = phase_env(self.ctx, self.world, self.goal, &w.phase, reward, seed);
                *current = Some((w.phase.clone(), w.policy_version, env));
            }
        }
        Ok(())
    }
}
