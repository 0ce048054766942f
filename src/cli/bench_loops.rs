//! The in-process REINFORCE loops that `bench pipeline` holds the node
//! pipelines against: the training loop alone, and with the weights and
//! rows handoff of a learner and its worker (no transport).

use anyhow::{bail, Result};
use empower::empowerment::{self, Discount, EmpowermentConfig};
use empower::gridworld::rewards::{normalise, RewardNormalisation};
use empower::gridworld::Gridworld;
use empower::rl::env::{EnvConfig, VecEnv};
use empower::rl::reinforce::{Reinforce, ReinforceConfig};
use empower::rl::train::OnPolicy;
use std::time::{Duration, Instant};

/// Map `map` and its pre-training reward (deterministic E_λ / max E_λ).
pub fn pretraining(map: &str) -> Result<(Gridworld, Vec<f64>)> {
    let world = Gridworld::load(map, 0.0)?;
    let em = empowerment::compute(
        &world,
        &EmpowermentConfig {
            horizons: vec![],
            discounted: Some(Discount::default()),
            policy: false,
            ..Default::default()
        },
        None,
    )?;
    let reward = normalise(
        &em.discounted_values().expect("discounted computed"),
        RewardNormalisation::Max,
    )?;
    Ok((world, reward))
}

/// The in-process training loop of `bench learn` for REINFORCE (map `map`,
/// 16 envs, MLP 2×256, pre-training on E_λ) over about `steps` env steps,
/// inside the thread pool as `bench learn` runs it: env steps per second,
/// and where an update's time went.
pub fn reinforce_loop_rate(map: &str, steps: u64) -> Result<(f64, String)> {
    let (world, reward) = pretraining(map)?;
    rayon::scope(|_| {
        let mut agent = Reinforce::new(ReinforceConfig::default(), world.num_states(), 1);
        let mut env = VecEnv::new(world.clone(), reward, None, EnvConfig::default(), 1);
        for _ in 0..5 {
            let ro = agent.collect(&mut env);
            agent.update(&ro);
        }
        let t = Instant::now();
        let (mut done, mut updates) = (0u64, 0u32);
        // collect, update.
        let mut split = [Duration::ZERO; 2];
        while done < steps {
            let mut lap = Lap::new(&mut split);
            let ro = agent.collect(&mut env);
            lap.next();
            agent.update(&ro);
            lap.next();
            done += ro.len() as u64;
            updates += 1;
        }
        let secs = t.elapsed().as_secs_f64();
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / updates as f64;
        let line = format!(
            "per update: collect {:.3} ms, update {:.3}",
            ms(split[0]),
            ms(split[1])
        );
        Ok((done as f64 / secs, line))
    })
}

/// The pipeline's work on one weights version without the transport, in
/// one process: what [`reinforce_loop_rate`] does, plus what the learner
/// and an env worker do beside it — the learner exports its policy
/// (checksum beside the finite check) and encodes the message into a
/// buffer (the one copy shared memory needs), an actor checks and imports
/// it there beside each other and acts (as the run's only env worker
/// does: its rows split over both cores), the learner takes the actor's
/// rows and updates. No process, no wake-up, no reward node: a bound on
/// what the node pipelines can reach. Returns env steps per second and
/// where an update's time went.
pub fn reinforce_handoff_rate(map: &str, steps: u64) -> Result<(f64, String)> {
    use empower::msgs::{Message, WeightsView};
    use empower::nn::Precision;
    use empower::nodes::handoff::{export_weights, policy_rows, receive, take_rows, Received};
    use std::mem::MaybeUninit;
    let (world, reward) = pretraining(map)?;
    rayon::scope(|_| {
        let n = world.num_states();
        let mut learner = Reinforce::new(ReinforceConfig::default(), n, 1);
        let env = VecEnv::new(world.clone(), reward, None, EnvConfig::default(), 1);
        let actor: Box<dyn OnPolicy + Send> =
            Box::new(Reinforce::new(ReinforceConfig::default(), n, 2));
        let mut state = Some(("pretrain".to_string(), actor, env));
        let mut buf: Vec<MaybeUninit<u8>> = Vec::new();
        // export, encode, check + import, rollout, rows taken, update.
        let mut one =
            |learner: &mut Reinforce, version: u64, split: &mut [Duration; 6]| -> Result<usize> {
                let mut lap = Lap::new(split);
                let mut w = export_weights(learner, Precision::F32)
                    .map_err(|(i, x)| anyhow::anyhow!("weights diverged: value {i} is {x}"))?;
                w.policy_version = version;
                w.phase = "pretrain".into();
                lap.next();
                buf.resize(w.encoded_len(), MaybeUninit::new(0));
                w.encode_into(&mut buf);
                // SAFETY: encode_into wrote every byte of `buf`.
                let bytes: &[u8] =
                    unsafe { std::slice::from_raw_parts(buf.as_ptr().cast::<u8>(), buf.len()) };
                let view = WeightsView::parse(bytes)?;
                lap.next();
                let mut checking = Duration::ZERO;
                match receive(view, &mut state, None, &mut checking) {
                    Received::Imported {
                        outcome: Ok(()), ..
                    } => {}
                    _ => bail!("the actor refused the weights"),
                }
                lap.next();
                let (_, actor, env) = state.as_mut().expect("set above");
                let ro = actor.act(env);
                lap.next();
                if let Some(r) = policy_rows(actor.as_ref(), &ro.obs) {
                    let len = learner.policy_row_len().expect("REINFORCE keeps rows");
                    take_rows(learner, len, &r, version)?;
                }
                lap.next();
                learner.update(&ro);
                lap.next();
                Ok(ro.len())
            };
        let mut split = [Duration::ZERO; 6];
        for v in 0..5 {
            one(&mut learner, v, &mut split)?;
        }
        split = [Duration::ZERO; 6];
        let t = Instant::now();
        let (mut done, mut v) = (0u64, 5u64);
        while done < steps {
            done += one(&mut learner, v, &mut split)? as u64;
            v += 1;
        }
        let secs = t.elapsed().as_secs_f64();
        let ms = |d: Duration| d.as_secs_f64() * 1e3 / (v - 5) as f64;
        let line = format!(
            "per update: export {:.3} ms, encode {:.3}, check + import {:.3}, rollout {:.3}, rows taken {:.3}, update {:.3}",
            ms(split[0]), ms(split[1]), ms(split[2]), ms(split[3]), ms(split[4]), ms(split[5])
        );
        Ok((done as f64 / secs, line))
    })
}

/// Adds the time since the previous lap to the next slot of a split.
struct Lap<'a, const N: usize> {
    split: &'a mut [Duration; N],
    at: Instant,
    slot: usize,
}

impl<'a, const N: usize> Lap<'a, N> {
    fn new(split: &'a mut [Duration; N]) -> Self {
        Lap {
            split,
            at: Instant::now(),
            slot: 0,
        }
    }

    fn next(&mut self) {
        let now = Instant::now();
        self.split[self.slot] += now - self.at;
        (self.at, self.slot) = (now, self.slot + 1);
    }
}
