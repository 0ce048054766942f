//! Reward maps R(s_{t+1}), each normalised to [0, 1] (SPEC §1.1).

use super::Gridworld;
use serde::{Deserialize, Serialize};

/// Downstream goal reward shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalReward {
    /// 1 − d(s, g) / max_s' d(s', g) (the paper's default).
    #[default]
    Dense,
    /// 1 at the goal, 0 elsewhere.
    Sparse,
}

impl GoalReward {
    pub fn name(self) -> &'static str {
        match self {
            GoalReward::Dense => "dense",
            GoalReward::Sparse => "sparse",
        }
    }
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

/// How an empowerment map becomes a reward in [0, 1] with the
/// max-empowerment state at 1 (SPEC §1.1: the paper's "normalized to the
/// range [0,1]" reads either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardNormalisation {
    /// E(s) / max E: a flat landscape stays a flat, trivial signal (the
    /// paper's argument against long horizons). The default.
    #[default]
    Max,
    /// (E(s) − min E) / (max E − min E): stretches any spread to [0, 1].
    Minmax,
}

impl RewardNormalisation {
    pub fn name(self) -> &'static str {
        match self {
            RewardNormalisation::Max => "max",
            RewardNormalisation::Minmax => "minmax",
        }
    }
}

/// An empowerment map that the chosen normalisation cannot scale.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NormalisationError {
    #[error("reward_normalisation: max: max E = {0} bits (expected > 0: a map where no cell can reach another has no empowerment to normalise)")]
    NoEmpowerment(f64),
    #[error("reward_normalisation: minmax: E is the same {0} bits in every cell, so (E − min E) / (max E − min E) is undefined (use max)")]
    Flat(f64),
    #[error("reward_normalisation: E is not a finite number in some cell")]
    NotFinite,
}

/// The intrinsic reward of an empowerment map `values` (bits, ≥ 0).
pub fn normalise(values: &[f64], how: RewardNormalisation) -> Result<Vec<f64>, NormalisationError> {
    if values.iter().any(|v| !v.is_finite()) {
        return Err(NormalisationError::NotFinite);
    }
    let min = values.iter().copied().fold(f64::INFINITY, f64::min);
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    match how {
        RewardNormalisation::Max if max > 0.0 => Ok(values.iter().map(|v| v / max).collect()),
        RewardNormalisation::Max => Err(NormalisationError::NoEmpowerment(max)),
        RewardNormalisation::Minmax if max > min => {
            Ok(values.iter().map(|v| (v - min) / (max - min)).collect())
        }
        RewardNormalisation::Minmax => Err(NormalisationError::Flat(max)),
    }
}
