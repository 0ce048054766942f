//! learner node: runs the phases in order. Each update publishes weights
//! (version v), gathers the batches of version v (stale ones are dropped:
//! on-policy), waits at most `worker_timeout_ms` for workers after the
//! first batch arrives, updates, and publishes statistics. At evaluation
//! points it waits for the evaluator's result of that version, so every
//! evaluation happens exactly once. Checkpoints every K updates; a
//! restarted learner resumes from the last one.

use super::convert::rollout_from_batches;
use super::params::Phase;
use super::{NodeCtx, DONE};
use crate::experiment::run::on_policy_agent;
use crate::msgs::{EvalResult, Message, PolicyWeights, TrainStats, TransitionBatch};
use crate::nn::Params;
use crate::rl::train::OnPolicy;
use crate::transport::{Publisher, Subscriber};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What a checkpoint records besides weights.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct CheckpointState {
    phase_index: usize,
    phase_steps: u64,
    total_steps: u64,
    version: u64,
    updates: u64,
    /// Phases finished (their final weights are `final_<name>.cdr`).
    finished: Vec<String>,
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
    Ok(())
}

fn read_weights(path: &Path) -> Result<Params> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let w =
        PolicyWeights::decode(&bytes).with_context(|| format!("decoding {}", path.display()))?;
    w.to_params()
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("checking {}", path.display()))
}

/// A loaded checkpoint: state, current weights, finished phases' weights.
type Loaded = (CheckpointState, Params, HashMap<String, Params>);

struct Checkpoints {
    dir: PathBuf,
}

impl Checkpoints {
    fn save(&self, st: &CheckpointState, current: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join("current.cdr"),
            &PolicyWeights::from_params(current).encode(),
        )?;
        write_atomic(
            &self.dir.join("state.json"),
            serde_json::to_string_pretty(st)?.as_bytes(),
        )
    }

    fn save_final(&self, phase: &str, p: &Params) -> Result<()> {
        std::fs::create_dir_all(&self.dir)?;
        write_atomic(
            &self.dir.join(format!("final_{phase}.cdr")),
            &PolicyWeights::from_params(p).encode(),
        )
    }

    fn load(&self) -> Result<Option<Loaded>> {
        let state = self.dir.join("state.json");
        if !state.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&state)?;
        let st: CheckpointState =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", state.display()))?;
        let current = read_weights(&self.dir.join("current.cdr"))?;
        let mut finals = HashMap::new();
        for name in &st.finished {
            finals.insert(
                name.clone(),
                read_weights(&self.dir.join(format!("final_{name}.cdr")))?,
            );
        }
        Ok(Some((st, current, finals)))
    }
}

pub fn run(ctx: &NodeCtx) -> Result<()> {
    if ctx.params.run.algorithm.is_dqn() {
        return super::learner_dqn::run(ctx);
    }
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
    let ck = Checkpoints {
        dir: Path::new(&run.run_dir).join("checkpoints"),
    };
    let mut st = CheckpointState::default();
    let mut finals: HashMap<String, Params> = HashMap::new();
    let mut resume: Option<Params> = None;
    if node.checkpoint_every > 0 {
        if let Some((s, current, f)) = ck.load()? {
            ctx.log(format!(
                "resuming from checkpoint: phase {} at {} steps, version {}",
                s.phase_index, s.phase_steps, s.version
            ));
            // At a phase boundary the next phase starts from its init.
            resume = (s.phase_steps > 0).then_some(current);
            st = s;
            finals = f;
        }
    }
    let worker_timeout = Duration::from_millis(node.worker_timeout_ms.max(1));
    let mut stale = 0u64;
    while st.phase_index < run.phases.len() && !ctx.stopped() {
        let phase: &Phase = &run.phases[st.phase_index];
        let mut agent: Box<dyn OnPolicy + Send> = on_policy_agent(
            run.algorithm,
            &run.reinforce,
            &run.actor_critic,
            &run.ppo,
            &world,
            run.seed.wrapping_add(st.phase_index as u64 * 1_000_003),
        )
        .context("on-policy algorithm")?;
        if let Some(p) = resume.take() {
            agent.import_policy(&p).map_err(anyhow::Error::msg)?;
        } else if phase.init != "random" {
            let p = finals.get(&phase.init).with_context(|| {
                format!("phase {}: no final weights of {}", phase.name, phase.init)
            })?;
            agent.import_policy(p).map_err(anyhow::Error::msg)?;
            st.phase_steps = 0;
        }
        ctx.log(format!(
            "phase {} ({} steps, init {})",
            phase.name, phase.steps, phase.init
        ));
        let mut next_eval = (st.phase_steps / run.eval_every.max(1)) * run.eval_every;
        if st.phase_steps > 0 {
            next_eval += run.eval_every;
        }
        let mut window = (Instant::now(), 0u64);
        let mut rate = 0.0;
        loop {
            st.version += 1;
            let version = st.version;
            let mut w = PolicyWeights::from_owned_params(agent.export_policy());
            w.policy_version = version;
            w.env_steps = st.total_steps;
            w.phase_env_steps = st.phase_steps;
            w.algorithm = format!("{:?}", run.algorithm);
            w.phase = phase.name.clone();
            weights_pub.publish(&mut w)?;
            let at_eval = st.phase_steps >= next_eval || st.phase_steps >= phase.steps;
            if at_eval {
                wait_for_eval(ctx, &mut evals, version, node.eval_timeout_ms)?;
                while next_eval <= st.phase_steps {
                    next_eval += run.eval_every.max(1);
                }
            }
            if st.phase_steps >= phase.steps || ctx.stopped() {
                break;
            }
            // Gather this version's batches.
            let mut got: BTreeMap<u32, TransitionBatch> = BTreeMap::new();
            let mut first_at: Option<Instant> = None;
            let mut last_log = Instant::now();
            let mut last_nudge = Instant::now();
            while got.len() < run.num_workers && !ctx.stopped() {
                let wait = match first_at {
                    Some(f) => worker_timeout.saturating_sub(f.elapsed()),
                    None => Duration::from_millis(100),
                };
                if first_at.is_some() && wait.is_zero() {
                    ctx.log(format!(
                        "update v{version}: {} of {} workers answered within {} ms; training on those",
                        got.len(),
                        run.num_workers,
                        worker_timeout.as_millis()
                    ));
                    break;
                }
                match batches.recv_timeout(wait)? {
                    Some(b) if b.policy_version == version && b.phase == phase.name => {
                        first_at.get_or_insert_with(Instant::now);
                        got.insert(b.worker_id, b);
                    }
                    Some(_) => stale += 1,
                    None => {
                        // Nothing yet: re-publish (a new stamp, so workers act
                        // again) in case a worker missed the weights or its
                        // batch was lost, e.g. sent before the reward node
                        // subscribed.
                        let nudge = worker_timeout.max(Duration::from_millis(500));
                        if first_at.is_none() && last_nudge.elapsed() > nudge {
                            weights_pub.publish(&mut w)?;
                            last_nudge = Instant::now();
                        }
                        if first_at.is_none() && last_log.elapsed() > Duration::from_secs(10) {
                            ctx.log(format!(
                                "update v{version}: no batch for 10 s, still waiting"
                            ));
                            last_log = Instant::now();
                        }
                    }
                }
            }
            if got.is_empty() {
                break;
            }
            let list: Vec<TransitionBatch> = got.into_values().collect();
            let ro = match rollout_from_batches(&list, n_states) {
                Ok(r) => r,
                Err(e) => {
                    ctx.log(format!("update v{version}: rejected batches: {e}"));
                    continue;
                }
            };
            let m = agent.update(&ro);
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
                env_steps_per_sec: rate,
                mean_episode_return: mean_ret,
                ..Default::default()
            })?;
            if node.checkpoint_every > 0 && st.updates % node.checkpoint_every == 0 {
                ck.save(&st, &agent.export_all())?;
            }
        }
        if ctx.stopped() {
            break;
        }
        let fin = agent.export_all();
        if node.checkpoint_every > 0 {
            ck.save_final(&phase.name, &fin)?;
        }
        finals.insert(phase.name.clone(), fin);
        st.finished.push(phase.name.clone());
        st.phase_index += 1;
        st.phase_steps = 0;
        if node.checkpoint_every > 0 && st.phase_index < run.phases.len() {
            ck.save(&st, &finals[&phase.name])?;
        }
    }
    if stale > 0 {
        ctx.log(format!(
            "dropped {stale} stale batches (other policy versions)"
        ));
    }
    if !ctx.stopped() {
        st.version += 1;
        ctx.log(format!(
            "done: {} updates, {} env steps",
            st.updates, st.total_steps
        ));
        publish_done(&mut weights_pub, st.version, st.total_steps)?;
    }
    Ok(())
}

/// Ends the run: an empty weights message of phase `done` (every node stops
/// on it), then a pause so latched subscribers pick it up before we exit.
pub(super) fn publish_done(
    weights: &mut Publisher<PolicyWeights>,
    version: u64,
    env_steps: u64,
) -> Result<()> {
    let mut done = PolicyWeights::from_params(&Params {
        shapes: crate::nn::Shapes(vec![]),
        data: vec![],
    });
    done.policy_version = version;
    done.env_steps = env_steps;
    done.phase = DONE.into();
    weights.publish(&mut done)?;
    std::thread::sleep(Duration::from_millis(500));
    Ok(())
}

/// Waits for the evaluator's result of `version` (0 ms = do not wait).
pub(super) fn wait_for_eval(
    ctx: &NodeCtx,
    evals: &mut Subscriber<EvalResult>,
    version: u64,
    timeout_ms: u64,
) -> Result<()> {
    if timeout_ms == 0 {
        return Ok(());
    }
    let deadline = Instant::now() + Duration::from_millis(timeout_ms);
    while !ctx.stopped() {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            ctx.log(format!(
                "no evaluation of v{version} within {timeout_ms} ms; going on"
            ));
            return Ok(());
        }
        if let Some(e) = evals.recv_timeout(left.min(Duration::from_millis(100)))? {
            if e.policy_version == version {
                return Ok(());
            }
        }
    }
    Ok(())
}
