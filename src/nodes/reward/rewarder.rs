//! The rewriting of a raw batch: its phase's reward at each state reached,
//! and the finished episodes' returns.

use crate::msgs::TransitionBatch;
use std::collections::HashMap;

/// Rewrites each batch with its phase's reward at the state each
/// transition reached, and recomputes the finished episodes' returns from
/// returns run per (worker, env), reset with the phase.
#[derive(Default)]
pub(super) struct Rewarder {
    running: HashMap<u32, (String, Vec<f64>)>,
}

impl Rewarder {
    pub fn reward(&mut self, b: &mut TransitionBatch, map: &[f64], kind: u8) {
        let n_envs = b.num_envs as usize;
        let entry = self
            .running
            .entry(b.worker_id)
            .or_insert_with(|| (b.phase.clone(), vec![0.0; n_envs]));
        if entry.0 != b.phase || entry.1.len() != n_envs {
            *entry = (b.phase.clone(), vec![0.0; n_envs]);
        }
        b.episode_returns.clear();
        for (k, &s) in b.next_states.iter().enumerate() {
            let r = map[s as usize];
            b.rewards[k] = r as f32;
            let i = k % n_envs;
            entry.1[i] += r;
            if b.dones[k] {
                b.episode_returns.push(entry.1[i]);
                entry.1[i] = 0.0;
            }
        }
        b.reward_kind = kind;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two envs, three steps (time-major): env 0 ends an episode at step 1,
    /// env 1 at step 2; rewards are the map's at the state reached.
    fn batch(phase: &str) -> TransitionBatch {
        TransitionBatch {
            worker_id: 3,
            phase: phase.into(),
            num_envs: 2,
            steps: 3,
            next_states: vec![0, 1, 2, 0, 1, 2],
            dones: vec![false, false, true, false, false, true],
            rewards: vec![9.0; 6],
            episode_returns: vec![99.0],
            ..Default::default()
        }
    }

    #[test]
    fn rewards_and_returns_are_the_maps_at_the_states_reached() {
        let map = [0.25, 0.5, 1.0];
        let mut r = Rewarder::default();
        let mut b = batch("pretrain");
        r.reward(&mut b, &map, TransitionBatch::REWARD_INTRINSIC);
        assert_eq!(b.rewards, [0.25, 0.5, 1.0, 0.25, 0.5, 1.0]);
        // env 0: 0.25 + 1.0 (ends at step 1); env 1: 0.5 + 0.25 + 1.0.
        assert_eq!(b.episode_returns, [1.25, 1.75]);
        assert_eq!(b.reward_kind, TransitionBatch::REWARD_INTRINSIC);
        // env 0's new episode runs on into the next batch (0.5 so far)…
        let mut next = batch("pretrain");
        next.dones = vec![true, false, false, false, false, false];
        r.reward(&mut next, &map, TransitionBatch::REWARD_INTRINSIC);
        assert_eq!(next.episode_returns, [0.5 + 0.25]);
        // …but not into a new phase.
        let mut other = batch("finetune");
        other.dones = vec![true, false, false, false, false, false];
        r.reward(&mut other, &map, TransitionBatch::REWARD_EXTRINSIC);
        assert_eq!(other.episode_returns, [0.25]);
    }
}
