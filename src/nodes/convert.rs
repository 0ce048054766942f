//! Between the core's `Rollout` and the wire's `TransitionBatch`.

use crate::msgs::TransitionBatch;
use crate::rl::rollout::Rollout;

fn goal_i32(g: Option<usize>) -> i32 {
    g.map_or(-1, |g| g as i32)
}

fn goal_opt(g: i32) -> Option<usize> {
    (g >= 0).then_some(g as usize)
}

/// A worker's rollout as a raw batch (rewards as collected).
pub fn batch_from_rollout(ro: &Rollout, worker_id: u32) -> TransitionBatch {
    let n = ro.n_envs.max(1);
    TransitionBatch {
        worker_id,
        num_envs: ro.n_envs as u32,
        steps: (ro.len() / n) as u32,
        reward_kind: TransitionBatch::REWARD_RAW,
        states: ro.obs.iter().map(|&s| s as u32).collect(),
        goals: ro.goals.iter().map(|&g| goal_i32(g)).collect(),
        actions: ro.actions.iter().map(|&a| a as u8).collect(),
        rewards: ro.rewards.clone(),
        dones: ro.dones.clone(),
        next_states: ro.next_obs.iter().map(|&s| s as u32).collect(),
        last_states: ro.last_obs.iter().map(|&s| s as u32).collect(),
        last_goals: ro.last_goals.iter().map(|&g| goal_i32(g)).collect(),
        episode_returns: ro.episode_returns.clone(),
        ..Default::default()
    }
}

/// Joins batches of equal length into one time-major rollout over all
/// their envs (worker after worker within each time step). States must be
/// below `n_states`.
pub fn rollout_from_batches(
    batches: &[TransitionBatch],
    n_states: usize,
) -> Result<Rollout, String> {
    let Some(first) = batches.first() else {
        return Err("no batches".into());
    };
    let steps = first.steps as usize;
    for b in batches {
        b.validate()?;
        if b.steps as usize != steps {
            return Err(format!(
                "worker {} sent {} steps per env, worker {} sent {steps}",
                b.worker_id, b.steps, first.worker_id
            ));
        }
        let bad = b
            .states
            .iter()
            .chain(&b.next_states)
            .chain(&b.last_states)
            .find(|&&s| s as usize >= n_states);
        if let Some(s) = bad {
            return Err(format!(
                "worker {}: state {s} is not below the map's {n_states} states",
                b.worker_id
            ));
        }
    }
    let n_envs: usize = batches.iter().map(|b| b.num_envs as usize).sum();
    let mut ro = Rollout {
        n_envs,
        ..Default::default()
    };
    for t in 0..steps {
        for b in batches {
            let e = b.num_envs as usize;
            let r = t * e..(t + 1) * e;
            ro.obs
                .extend(b.states[r.clone()].iter().map(|&s| s as usize));
            ro.goals
                .extend(b.goals[r.clone()].iter().map(|&g| goal_opt(g)));
            ro.actions
                .extend(b.actions[r.clone()].iter().map(|&a| a as usize));
            ro.rewards.extend_from_slice(&b.rewards[r.clone()]);
            ro.dones.extend_from_slice(&b.dones[r.clone()]);
            ro.next_obs
                .extend(b.next_states[r].iter().map(|&s| s as usize));
        }
    }
    for b in batches {
        ro.last_obs
            .extend(b.last_states.iter().map(|&s| s as usize));
        ro.last_goals
            .extend(b.last_goals.iter().map(|&g| goal_opt(g)));
        ro.episode_returns.extend_from_slice(&b.episode_returns);
    }
    Ok(ro)
}
