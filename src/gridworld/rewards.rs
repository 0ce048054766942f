//! Reward maps R(s_{t+1}), each normalised to [0, 1] (SPEC §1.1).

use super::Gridworld;

/// Downstream goal reward shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalReward {
    /// 1 − d(s, g) / max_s' d(s', g) (the paper's default).
    Dense,
    /// 1 at the goal, 0 elsewhere.
    Sparse,
}

impl std::str::FromStr for GoalReward {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dense" => Ok(GoalReward::Dense),
            "sparse" => Ok(GoalReward::Sparse),
            _ => Err(format!(
                "unknown goal reward {s:?}: expected dense or sparse"
            )),
        }
    }
}

/// Goal reward over states. Cells that cannot reach the goal get 0.
pub fn goal_reward(world: &Gridworld, goal: usize, kind: GoalReward) -> Vec<f64> {
    match kind {
        GoalReward::Sparse => (0..world.num_states())
            .map(|s| if s == goal { 1.0 } else { 0.0 })
            .collect(),
        GoalReward::Dense => {
            let d = world.distances(goal);
            let max = d
                .iter()
                .filter(|&&x| x != u32::MAX)
                .max()
                .copied()
                .unwrap_or(0);
            d.iter()
                .map(|&x| {
                    if x == u32::MAX {
                        0.0
                    } else if max == 0 {
                        1.0
                    } else {
                        1.0 - x as f64 / max as f64
                    }
                })
                .collect()
        }
    }
}

/// (E(s) − min E) / (max E − min E); all ones if E is constant.
pub fn normalised(values: &[f64]) -> Vec<f64> {
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if max.is_nan() || min.is_nan() || max <= min {
        return vec![1.0; values.len()];
    }
    values.iter().map(|v| (v - min) / (max - min)).collect()
}
