//! The on-policy learners (REINFORCE ± baseline, actor-critic, PPO): one
//! batch per live worker for each weights version, then an update.

use super::{
    await_end, await_eval, publish_done, resume_params, CheckpointState, Checkpoints, Peers,
    Progress,
};
use crate::msgs::convert::{rollout_from_batches, ValidBatch};
use crate::msgs::{PolicyWeights, TrainStats, TransitionBatch};
use crate::nn::{Params, F};
use crate::nodes::params::Phase;
use crate::nodes::retry::Retry;
use crate::nodes::runtime::{NodeState, Runtime, FINAL_FLUSH};
use crate::nodes::{EvalSchedule, NodeCtx, NodeKind};
use crate::rl::agent;
use crate::rl::seeds::{JobKind, Role};
use crate::rl::train::OnPolicy;
use crate::transport::Publisher;
use anyhow::{bail, Context, Result};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::time::{Duration, Instant};

/// The weights message of one update (kept: it may have to be re-issued).
/// Weights that diverged to NaN or infinity fail the run here, clearly,
/// rather than being rejected by every receiver.
fn weights_msg(
    agent: &dyn OnPolicy,
    run: &crate::nodes::params::RunParams,
    phase: &Phase,
    st: &CheckpointState,
) -> Result<PolicyWeights> {
    let mut w = match export_weights(agent) {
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

/// The policy's weights with their checksum, or the first value that is
/// not finite (its index and value).
pub fn export_weights(agent: &dyn OnPolicy) -> std::result::Result<PolicyWeights, (usize, F)> {
    let p = agent.export_policy();
    // The checksum and the finite check side by side where the join is
    // cheap (a learner process's thread is a pool worker; a learner thread
    // of the local transport is not). A pass without early exit vectorises
    // (~2× faster than `position` on 1 MB); the index is looked up only
    // for the error.
    let finite = || p.data.iter().fold(true, |ok, x| ok & x.is_finite());
    let (checksum, finite) = if crate::nn::in_pool() {
        rayon::join(|| p.checksum(), finite)
    } else {
        (p.checksum(), finite())
    };
    if !finite {
        let i = p.data.iter().position(|x| !x.is_finite()).unwrap_or(0);
        return Err((i, p.data[i]));
    }
    Ok(PolicyWeights::with_checksum(p, checksum))
}

/// Versions reserved by one write of the progress file.
const VERSION_LEASE: u64 = 1024;

/// Publishes `w` as a new version, first recording progress where needed:
/// at an evaluation point (`evaluated`: its phase steps), in a new phase,
/// or when the reserved versions run out.
fn issue(
    pub_: &mut Publisher<PolicyWeights>,
    w: &mut PolicyWeights,
    st: &mut CheckpointState,
    ck: Option<(&Checkpoints, &mut Progress)>,
    evaluated: Option<u64>,
) -> Result<u64> {
    st.version += 1;
    w.policy_version = st.version;
    if let Some((ck, p)) = ck {
        let mut write = st.version >= p.version;
        if p.phase_index != st.phase_index {
            p.phase_index = st.phase_index;
            p.evaluated = None;
            write = true;
        }
        if evaluated.is_some() {
            p.evaluated = evaluated;
            write = true;
        }
        if write {
            p.version = st.version + VERSION_LEASE;
            ck.save_progress(p)?;
        }
    }
    pub_.publish(w)?;
    Ok(st.version)
}

/// The agent of phase `index` as the learner starts it: seeded by its job,
/// with the weights of a checkpoint inside the phase (`resume`), else the
/// final weights of the phase it continues (`init`), else random ones.
/// `bag verify` starts its replay with this very function.
pub fn phase_agent(
    run: &crate::nodes::params::RunParams,
    world: &crate::gridworld::Gridworld,
    index: usize,
    resume: Option<&Params>,
    finals: &HashMap<String, Params>,
) -> Result<Box<dyn OnPolicy + Send>> {
    let phase = &run.phases[index];
    let job = JobKind::of_phase(phase.reward, crate::nodes::goal_state(run, world)?);
    let mut agent = agent::on_policy(
        run.algorithm,
        run.configs(),
        world,
        run.seeds().of(Role::Agent, job.index()),
    )
    .context("on-policy algorithm")?;
    let start = match resume {
        Some(p) => Some(p),
        None if phase.init != "random" => Some(finals.get(&phase.init).with_context(|| {
            format!("phase {}: no final weights of {}", phase.name, phase.init)
        })?),
        None => None,
    };
    if let Some(p) = start {
        agent.import_policy(p).map_err(anyhow::Error::msg)?;
    }
    Ok(agent)
}

pub(super) fn train(ctx: &NodeCtx, rt: &mut Runtime) -> Result<()> {
    let run = &ctx.params.run;
    let node = &ctx.params.node;
    let world = ctx.world()?;
    let n_states = world.num_states();
    let crate::nodes::LearnerPorts {
        weights: mut weights_pub,
        stats: mut stats_pub,
        mut batches,
        mut evals,
    } = crate::nodes::LearnerPorts::open(ctx)?;
    let mut rows = super::rows::SharedRows::open(ctx)?;
    let ck = Checkpoints::of_run(Path::new(&run.run_dir));
    let ck_on = node.checkpoint_every > 0;
    let mut st = CheckpointState {
        params: resume_params(run),
        ..Default::default()
    };
    let mut finals: HashMap<String, Params> = HashMap::new();
    let mut resume: Option<Params> = None;
    let mut evaluated: Option<u64> = None;
    let mut reserved = Progress::default();
    if ck_on {
        if let Some((s, current, f)) = ck.load()? {
            if s.params != st.params {
                bail!(
                    "checkpoint {} was made with other parameters; refusing to resume from it",
                    ck.dir.display()
                );
            }
            ctx.log(format!(
                "resuming from checkpoint: phase {} at {} steps, version {}",
                s.phase_index, s.phase_steps, s.version
            ));
            // At a phase boundary the next phase starts from its init.
            resume = (s.phase_steps > 0).then_some(current);
            st = s;
            finals = f;
        }
        // Versions published after the checkpoint are never reused, nor
        // evaluation points passed after it repeated; also when the learner
        // died before its first checkpoint (it starts over, but what it
        // published and had evaluated is in the bag already).
        if let Some(p) = ck.progress() {
            st.version = st.version.max(p.version);
            if p.phase_index == st.phase_index {
                evaluated = p.evaluated;
            }
            // The next publication reserves versions anew.
            reserved = Progress {
                version: st.version,
                ..p
            };
        }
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
    let worker_timeout = Duration::from_millis(node.worker_timeout_ms.max(1));
    let mut retry = Retry::new(Duration::from_millis(node.resend_ms));
    let rows_wait = Duration::from_millis(node.rows_wait_ms);
    let workers = ctx.nodes_of(&[NodeKind::Env]);
    let mut stale = 0u64;
    let mut log_wait = Instant::now();
    // Where the learner's time goes per update: export + publish (with
    // evaluation waits), waiting for the batches, the update itself, the
    // export alone, the publication alone (logged at the end).
    let mut split = [Duration::ZERO; 5];
    // The networks' share of the updates (summed over the phases' agents).
    let mut nets = crate::nn::NetTimes::default();
    while st.phase_index < run.phases.len() && !rt.stopped() {
        let phase: &Phase = &run.phases[st.phase_index];
        let resumed = resume.take();
        if resumed.is_none() {
            st.phase_steps = 0;
        }
        let mut agent = phase_agent(run, &world, st.phase_index, resumed.as_ref(), &finals)?;
        ctx.log(format!(
            "phase {} ({} steps, init {})",
            phase.name, phase.steps, phase.init
        ));
        let mut schedule = EvalSchedule::new(run.eval_every);
        if let Some(e) = evaluated.take() {
            // The points up to `e` were evaluated before the restart.
            schedule.resume(e);
        }
        let mut window = (Instant::now(), 0u64);
        let mut rate = 0.0;
        loop {
            let t_pub = Instant::now();
            let mut w = weights_msg(agent.as_ref(), run, phase, &st)?;
            split[3] += t_pub.elapsed();
            w.evaluate = schedule.take(st.phase_steps, phase.steps);
            let at = w.evaluate.then_some(st.phase_steps);
            if w.evaluate {
                // Announced first, so that an evaluator can tell these
                // weights from older ones a DDS late joiner is replayed.
                rt.set(|s| s.awaiting_eval = Some(st.version + 1));
            }
            let t_issue = Instant::now();
            let mut version = issue(
                &mut weights_pub,
                &mut w,
                &mut st,
                ck_on.then_some((&ck, &mut reserved)),
                at,
            )?;
            split[4] += t_issue.elapsed();
            // At an evaluation point: the evaluator's result of this version.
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
            if st.phase_steps >= phase.steps || rt.stopped() {
                break;
            }
            split[0] += t_pub.elapsed();
            let t_wait = Instant::now();
            // This version's batches: one per live worker.
            let mut got: BTreeMap<u32, TransitionBatch> = BTreeMap::new();
            let mut first_at: Option<Instant> = None;
            retry.restart();
            loop {
                while let Some(b) = batches.try_recv()? {
                    if b.policy_version == version && b.phase == phase.name {
                        first_at.get_or_insert_with(Instant::now);
                        got.insert(b.worker_id, b);
                    } else {
                        stale += 1;
                    }
                }
                if let Some(r) = rows.as_mut() {
                    r.poll()?;
                }
                let live = if workers.is_empty() {
                    run.num_workers
                } else {
                    workers.iter().filter(|n| !rt.peer_lost(n)).count().max(1)
                };
                if got.len() >= live.min(run.num_workers) {
                    break;
                }
                if first_at.is_some_and(|f| f.elapsed() >= worker_timeout) {
                    ctx.log(format!(
                        "update v{version}: {} of {} workers answered within {} ms; training on those",
                        got.len(),
                        run.num_workers,
                        worker_timeout.as_millis()
                    ));
                    break;
                }
                if rt.stopped() {
                    return Ok(());
                }
                if retry.due() {
                    // The weights, a batch or a rewarded batch was lost:
                    // every node answers the same weights again with what
                    // it sent for them (or acts on them, if it never had
                    // them).
                    ctx.log(format!(
                        "update v{version}: {} of {} batches after {} ms; sending v{version} again",
                        got.len(),
                        live.min(run.num_workers),
                        retry.waited_ms()
                    ));
                    weights_pub.resend(&w)?;
                }
                let until = first_at.map_or(retry.deadline(), |f| {
                    (f + worker_timeout).min(retry.deadline())
                });
                let ev = rt.wait(Some(until))?;
                if let Some(n) = peers.reward_restarted(rt, &ev) {
                    // A batch it held may have died with it. The evaluation
                    // of these weights is done: the copy asks for none.
                    ctx.log(format!(
                        "{n} restarted and is ready: re-issuing v{version} as v{}",
                        st.version + 1
                    ));
                    w.evaluate = false;
                    version = issue(
                        &mut weights_pub,
                        &mut w,
                        &mut st,
                        ck_on.then_some((&ck, &mut reserved)),
                        None,
                    )?;
                    got.clear();
                    first_at = None;
                    retry.restart();
                }
                peers.check_failed(rt)?;
                if first_at.is_none() && log_wait.elapsed() > Duration::from_secs(10) {
                    ctx.log(format!(
                        "update v{version}: no batch for 10 s, still waiting"
                    ));
                    log_wait = Instant::now();
                }
            }
            rt.dropped("transitions/rewarded", batches.rejected());
            let from: Vec<u32> = got.keys().copied().collect();
            let list: Result<Vec<ValidBatch>, _> = got
                .into_values()
                .map(|b| ValidBatch::check(b, n_states))
                .collect();
            let ro = match list.and_then(|l| rollout_from_batches(&l)) {
                Ok(r) => r,
                Err(e) => {
                    ctx.log(format!("update v{version}: rejected batches: {e}"));
                    continue;
                }
            };
            let t_update = Instant::now();
            split[1] += t_update - t_wait;
            if let Some(r) = rows.as_mut() {
                r.await_rows(rt, version, &phase.name, &from, rows_wait)?;
                r.adopt(
                    ctx,
                    rt,
                    agent.as_mut(),
                    version,
                    &phase.name,
                    from.into_iter(),
                )?;
            }
            let m = agent.update(&ro);
            split[2] += t_update.elapsed();
            st.phase_steps += ro.len() as u64;
            st.total_steps += ro.len() as u64;
            st.updates += 1;
            window.1 += ro.len() as u64;
            if window.0.elapsed() > Duration::from_secs(1) {
                rate = window.1 as f64 / window.0.elapsed().as_secs_f64();
                window = (Instant::now(), 0);
            }
            let mean_ret = if ro.episode_returns.is_empty() {
                f64::NAN
            } else {
                ro.episode_returns.iter().sum::<f64>() / ro.episode_returns.len() as f64
            };
            stats_pub.publish(&mut TrainStats {
                policy_version: version,
                env_steps: st.total_steps,
                phase_env_steps: st.phase_steps,
                phase: phase.name.clone(),
                transitions: m.transitions as u32,
                policy_loss: m.policy_loss,
                value_loss: m.value_loss,
                entropy: m.entropy,
                sps: rate,
                episodic_return: mean_ret,
                ..Default::default()
            })?;
            if ck_on && st.updates.is_multiple_of(node.checkpoint_every) {
                ck.save(&st, &agent.export_all())?;
            }
        }
        nets = nets + agent.times();
        if rt.stopped() {
            break;
        }
        let fin = agent.export_all();
        if ck_on {
            ck.save_final(&phase.name, &fin)?;
        }
        finals.insert(phase.name.clone(), fin);
        st.finished.push(phase.name.clone());
        st.phase_index += 1;
        st.phase_steps = 0;
        if ck_on && st.phase_index < run.phases.len() {
            ck.save(&st, &finals[&phase.name])?;
        }
    }
    if stale > 0 {
        ctx.log(format!(
            "dropped {stale} stale batches (other policy versions)"
        ));
    }
    if rt.stopped() {
        return Ok(());
    }
    ctx.log(format!(
        "done: {} updates, {} env steps",
        st.updates, st.total_steps
    ));
    if st.updates > 0 {
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / st.updates as f64;
        ctx.log(format!(
            "per update: export+publish weights {:.3} ms (export {:.3}, publish {:.3}), wait for batches {:.3} ms, update {:.3} ms (nets: forward {:.3}, backward {:.3}, optimiser {:.3})",
            ms(split[0]),
            ms(split[3]),
            ms(split[4]),
            ms(split[1]),
            ms(split[2]),
            ms(nets.forward),
            ms(nets.backward),
            ms(nets.optimiser)
        ));
    }
    if let Some(r) = rows.as_ref().filter(|r| r.taken + r.computed > 0) {
        ctx.log(format!(
            "policy rows: {} taken from the workers, {} batches' rows computed here",
            r.taken, r.computed
        ));
    }
    st.version += 1;
    let done = publish_done(&mut weights_pub, st.version, st.total_steps)?;
    rt.flushed("stats", stats_pub.flush(FINAL_FLUSH));
    rt.published(
        &[
            ("policy", weights_pub.published()),
            ("stats", stats_pub.published()),
        ],
        true,
    );
    if ck_on {
        st.run_finished = true;
        if let Some(last) = run.phases.last() {
            if let Some(p) = finals.get(&last.name) {
                ck.save(&st, p)?;
            }
        }
    }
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
