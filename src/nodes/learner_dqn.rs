//! learner node for DQN (off-policy): env workers act ε-greedily with the
//! newest Q-network they have and stream transitions into this node's
//! replay buffer; every batch is stored and trained on (train every 4
//! steps, target updates on schedule), then fresh weights go out. Batches
//! of any policy version are used — that is what off-policy means — but
//! only those of the current phase. ε follows the learner's step count
//! (weights carry it). Evaluation points wait for the evaluator as for the
//! on-policy learners. The replay buffer is not checkpointed.

use super::learner::{publish_done, wait_for_eval};
use super::{make_dqn, NodeCtx};
use crate::msgs::{PolicyWeights, TrainStats};
use crate::nn::Params;
use anyhow::{Context, Result};
use std::collections::HashMap;
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let run = &ctx.params.run;
    let node = &ctx.params.node;
    let world = ctx.world()?;
    let n_states = world.num_states();
    let super::LearnerPorts {
        weights: mut weights_pub,
        stats: mut stats_pub,
        mut batches,
        mut evals,
    } = super::LearnerPorts::open(ctx)?;
    if node.checkpoint_every > 0 {
        ctx.log("DQN: checkpoints are not written (the replay buffer would have to be saved too)");
    }
    let mut finals: HashMap<String, Params> = HashMap::new();
    let (mut version, mut total) = (0u64, 0u64);
    let every = run.eval_every.max(1);
    for (pi, phase) in run.phases.iter().enumerate() {
        if ctx.stopped() {
            break;
        }
        let mut dqn = make_dqn(run, &world, run.seed.wrapping_add(pi as u64 * 1_000_003));
        if phase.init != "random" {
            let p = finals.get(&phase.init).with_context(|| {
                format!("phase {}: no final weights of {}", phase.name, phase.init)
            })?;
            dqn.import_q(p).map_err(anyhow::Error::msg)?;
        }
        ctx.log(format!(
            "phase {} ({} steps, init {}, DQN)",
            phase.name, phase.steps, phase.init
        ));
        let mut steps = 0u64;
        let mut next_eval = 0u64;
        let mut window = (Instant::now(), 0u64);
        let mut rate = 0.0;
        loop {
            version += 1;
            let mut w = PolicyWeights::from_params(&dqn.export_q());
            w.policy_version = version;
            w.env_steps = total;
            w.phase_env_steps = steps;
            w.algorithm = format!("{:?}", run.algorithm);
            w.phase = phase.name.clone();
            weights_pub.publish(&mut w)?;
            if steps >= next_eval || steps >= phase.steps {
                wait_for_eval(ctx, &mut evals, version, node.eval_timeout_ms)?;
                while next_eval <= steps {
                    next_eval += every;
                }
            }
            if steps >= phase.steps || ctx.stopped() {
                break;
            }
            // The next batch of this phase, from any worker and version.
            let b = loop {
                if ctx.stopped() {
                    break None;
                }
                match batches.recv_timeout(Duration::from_millis(100))? {
                    Some(b) if b.phase == phase.name => break Some(b),
                    _ => continue,
                }
            };
            let Some(b) = b else { break };
            if let Err(e) = b.validate() {
                ctx.log(format!("rejected a batch from worker {}: {e}", b.worker_id));
                continue;
            }
            if b.states
                .iter()
                .chain(&b.next_states)
                .any(|&s| s as usize >= n_states)
            {
                ctx.log(format!(
                    "rejected a batch from worker {}: states off the map",
                    b.worker_id
                ));
                continue;
            }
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
                dqn.observe(&tr);
            }
            steps += b.len() as u64;
            total += b.len() as u64;
            window.1 += b.len() as u64;
            if window.0.elapsed() > Duration::from_secs(1) {
                rate = window.1 as f64 / window.0.elapsed().as_secs_f64();
                window = (Instant::now(), 0);
            }
            stats_pub.publish(&mut TrainStats {
                policy_version: version,
                env_steps: total,
                phase_env_steps: steps,
                phase: phase.name.clone(),
                transitions: b.len() as u32,
                policy_loss: f32::NAN,
                value_loss: f32::NAN,
                entropy: f32::NAN,
                env_steps_per_sec: rate,
                mean_episode_return: if b.episode_returns.is_empty() {
                    f64::NAN
                } else {
                    b.episode_returns.iter().sum::<f64>() / b.episode_returns.len() as f64
                },
                ..Default::default()
            })?;
        }
        finals.insert(phase.name.clone(), dqn.export_q());
    }
    if !ctx.stopped() {
        ctx.log(format!("done: {total} env steps"));
        publish_done(&mut weights_pub, version + 1, total)?;
    }
    Ok(())
}
