//! The off-policy learner (DQN): env workers act ε-greedily with the
//! newest Q-network they have and stream transitions into this node's
//! replay buffer; every batch is stored and trained on (train every 4
//! steps, target updates on schedule), then fresh weights go out. Batches
//! of any policy version are used — that is what off-policy means — but
//! only those of the current phase. ε follows the learner's step count
//! (weights carry it). Readiness, evaluation points and the end of the run
//! work as for the on-policy learners. The replay buffer is not
//! checkpointed.

use super::{await_end, await_eval, publish_done, Peers};
use crate::msgs::convert::ValidBatch;
use crate::msgs::{PolicyWeights, TrainStats};
use crate::nn::Params;
use crate::nodes::retry::Retry;
use crate::nodes::runtime::{NodeState, Runtime, FINAL_FLUSH};
use crate::nodes::{EvalSchedule, NodeCtx, NodeKind};
use crate::rl::agent;
use crate::rl::seeds::{JobKind, Role};
use anyhow::{Context, Result};
use std::collections::HashMap;
use std::time::{Duration, Instant};

pub fn run(ctx: &NodeCtx) -> Result<()> {
    let mut rt = Runtime::start(ctx, NodeKind::Learner)?;
    let r = train(ctx, &mut rt);
    rt.conclude(ctx, r)
}

fn train(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let node = &ctx.params.node;
    let world = ctx.world()?;
    let goal = ctx.goal(&world)?;
    let n_states = world.num_states();
    let crate::nodes::LearnerPorts {
        weights: mut weights_pub,
        stats: mut stats_pub,
        mut batches,
        mut evals,
    } = crate::nodes::LearnerPorts::open(ctx)?;
    if node.checkpoint_every > 0 {
        ctx.log("DQN: checkpoints are not written (the replay buffer would have to be saved too)");
    }
    rt.await_matched(&mut [(
        "stats",
        &mut || stats_pub.matched(),
        ctx.consumers(&[NodeKind::Recorder]),
    )])?;
    rt.set_state(NodeState::Ready, "");
    let mut peers = Peers::new(ctx);
    peers.await_ready(ctx, rt)?;
    rt.set_state(NodeState::Running, "");
    let mut finals: HashMap<String, Params> = HashMap::new();
    let (mut version, mut total) = (0u64, 0u64);
    let mut retry = Retry::new(Duration::from_millis(node.resend_ms));
    for phase in &run.phases {
        if rt.stopped() {
            break;
        }
        let mut dqn = agent::off_policy(
            run.algorithm,
            &run.dqn,
            &world,
            run.seeds()
                .of(Role::Agent, JobKind::of_phase(phase.reward, goal).index()),
        );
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
        let mut schedule = EvalSchedule::new(run.eval_every);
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
            w.evaluate = schedule.take(steps, phase.steps);
            if w.evaluate {
                rt.set(|s| s.awaiting_eval = Some(version));
            }
            weights_pub.publish(&mut w)?;
            if w.evaluate
                && peers.evaluated
                && !await_eval(rt, &mut peers, &mut evals, version, &mut retry, &mut |r| {
                    ctx.log(format!(
                        "evaluation of v{version}: no result after {} ms; sending v{version} again",
                        r.waited_ms()
                    ));
                    weights_pub.resend(&w)?;
                    Ok(())
                })?
            {
                return Ok(());
            }
            if steps >= phase.steps || rt.stopped() {
                break;
            }
            // The next batch of this phase, from any worker and version. A
            // worker that lost the phase's first weights acts in the old
            // phase: they are sent again until its batches come.
            retry.restart();
            let b = loop {
                if let Some(b) = batches.try_recv()? {
                    if b.phase == phase.name {
                        break Some(b);
                    }
                    continue;
                }
                if rt.stopped() {
                    break None;
                }
                if retry.due() {
                    ctx.log(format!(
                        "v{version}: no batch of phase {} after {} ms; sending v{version} again",
                        phase.name,
                        retry.waited_ms()
                    ));
                    weights_pub.resend(&w)?;
                }
                rt.wait(Some(retry.deadline()))?;
                peers.check_failed(rt)?;
            };
            let Some(b) = b else { break };
            let worker = b.worker_id;
            let b = match ValidBatch::check(b, n_states) {
                Ok(b) => b,
                Err(e) => {
                    ctx.log(format!("rejected a batch from worker {worker}: {e}"));
                    continue;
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
                sps: rate,
                episodic_return: if b.episode_returns.is_empty() {
                    f64::NAN
                } else {
                    b.episode_returns.iter().sum::<f64>() / b.episode_returns.len() as f64
                },
                ..Default::default()
            })?;
        }
        finals.insert(phase.name.clone(), dqn.export_q());
    }
    if rt.stopped() {
        return Ok(());
    }
    ctx.log(format!("done: {total} env steps"));
    let done = publish_done(&mut weights_pub, version + 1, total)?;
    rt.flushed("stats", stats_pub.flush(FINAL_FLUSH));
    rt.published(
        &[
            ("policy", weights_pub.published()),
            ("stats", stats_pub.published()),
        ],
        true,
    );
    rt.dropped("transitions/rewarded", batches.rejected());
    await_end(
        ctx,
        rt,
        &mut peers,
        &mut weights_pub,
        &done,
        &mut retry,
        &mut || {
            while batches.try_recv()?.is_some() {}
            while evals.try_recv()?.is_some() {}
            Ok(())
        },
    )
}
