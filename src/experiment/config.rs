//! Experiment files: sweeps of seeds × variants × goals for one algorithm.

use crate::empowerment::PiStar;
use crate::gridworld::rewards::{GoalReward, RewardNormalisation};
use crate::rl::actor_critic::ActorCriticConfig;
use crate::rl::bc::BcConfig;
use crate::rl::dqn::DqnConfig;
use crate::rl::env::EnvConfig;
use crate::rl::eval::EvalPolicy;
use crate::rl::ppo::PpoConfig;
use crate::rl::reinforce::ReinforceConfig;
use serde::{Deserialize, Serialize};

/// Which learner (SPEC §1.4).
/// How a variant is pre-trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pretrain {
    /// Random initialisation (the baseline).
    None,
    /// RL on the normalised empowerment reward (capacity-maximising).
    Maximising,
    /// Behaviour cloning of π* (capacity-achieving).
    Achieving,
}

pub use crate::rl::agent::{Algorithm, Empowerment};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Label in tables and plots.
    pub name: String,
    pub pretrain: Pretrain,
    /// Reward (maximising) or π* horizon (achieving); default discounted.
    #[serde(default = "default_emp")]
    pub empowerment: Empowerment,
    /// PPO fine-tuning loads the pre-trained critic too (overrides
    /// `ppo.load_critic` for this variant).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_critic: Option<bool>,
    /// Fine-tuning takes the pre-trained network without its output layer,
    /// which starts fresh (default false: the whole network).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fresh_head: bool,
    /// DQN fine-tuning's ε at its start (overrides `dqn.eps_start` for this
    /// variant's fine-tuning; pre-training keeps `dqn.eps_start`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finetune_eps_start: Option<f64>,
    /// DQN (CNN): before fine-tuning, every unit of the 512-unit layer that
    /// is dead on the task's observations gets the incoming weights of the
    /// job's freshly initialised network (ReDo-style recycling).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub recycle_dead: bool,
    /// DQN (CNN): before fine-tuning, the 512-unit layer is scaled so that
    /// its features have the mean norm of the job's freshly initialised
    /// network's on the task's observations (which units fire is kept).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub rescale_features: bool,
    /// Fine-tuning starts from `keep · pre-trained + (1 − keep) · fresh`
    /// weights, value by value, `fresh` being the job's freshly
    /// initialised network (shrink-and-perturb; after `fresh_head`). In
    /// (0, 1); left out: the pre-trained weights as they are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shrink_perturb: Option<f64>,
}

fn default_emp() -> Empowerment {
    Empowerment::Discounted
}

/// Goals to fine-tune on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Goals {
    /// "all" free cells (the paper: 835 runs).
    All(String),
    /// This many cells, drawn without replacement with `goal_seed`.
    Count(usize),
    /// Explicit [row, col] cells.
    Cells(Vec<[usize; 2]>),
}

/// An experiment; every field documented, paper defaults (SPEC §1.4–1.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Results folder name.
    pub name: String,
    /// What the experiment shows (printed and written to the results).
    #[serde(default)]
    pub description: String,
    /// For reduced configs: how this differs from the paper's scale.
    #[serde(default)]
    pub reduction: Option<String>,
    /// Map name or file.
    pub map: String,
    /// Slip probability.
    #[serde(default)]
    pub slip: f64,
    pub algorithm: Algorithm,
    /// Seeds (paper: 5 for REINFORCE/AC).
    pub seeds: Vec<u64>,
    pub variants: Vec<Variant>,
    pub goals: Goals,
    /// Seed for drawing goals when `goals` is a count.
    #[serde(default)]
    pub goal_seed: u64,
    /// Environment steps of pre-training (paper: 16 × 1M).
    pub pretrain_steps: u64,
    /// Environment steps of each fine-tuning run (paper: 16 × 1M).
    pub finetune_steps: u64,
    /// Evaluate every this many fine-tuning steps (paper: 25,000).
    #[serde(default = "default_eval_every")]
    pub eval_every: u64,
    /// Episodes per evaluation (paper: 5 for REINFORCE/AC, 25 for PPO/DQN).
    #[serde(default = "default_eval_episodes")]
    pub eval_episodes: usize,
    /// Evaluation actions: `greedy` (argmax) or `sample` (the paper does
    /// not say which it used).
    #[serde(default)]
    pub eval_policy: EvalPolicy,
    /// Intrinsic reward from E: `max` (E / max E, the paper's reading) or
    /// `minmax` ((E − min E) / (max E − min E)).
    #[serde(default)]
    pub reward_normalisation: RewardNormalisation,
    /// Fine-tuning reward: `dense` (1 − d(s, g) / max d, the paper's) or
    /// `sparse` (1 at the goal).
    #[serde(default)]
    pub goal_reward: GoalReward,
    /// π* of the capacity-achieving variants: `ba` (Blahut–Arimoto's
    /// output from the uniform input, the paper's) or `split` (each
    /// endpoint's mass split evenly over its first actions).
    #[serde(default)]
    pub pi_star: PiStar,
    /// On-policy learners: each rollout acts on the weights this many
    /// updates old, corrected for by truncated importance weights
    /// (REINFORCE ± baseline), V-trace (actor-critic) or PPO's own ratio —
    /// in process, the worst case of a distributed run's
    /// `max_policy_lag`. 0 (the paper's): strictly on-policy.
    #[serde(default)]
    pub max_policy_lag: usize,
    /// Discounted-empowerment λ and H.
    #[serde(default = "default_lambda")]
    pub lambda: f64,
    #[serde(default = "default_h", rename = "H")]
    pub h: usize,
    #[serde(default)]
    pub env: EnvConfig,
    #[serde(default)]
    pub reinforce: ReinforceConfig,
    #[serde(default)]
    pub actor_critic: ActorCriticConfig,
    #[serde(default)]
    pub ppo: PpoConfig,
    #[serde(default)]
    pub dqn: DqnConfig,
    #[serde(default)]
    pub bc: BcConfig,
}

fn default_eval_every() -> u64 {
    25_000
}
fn default_eval_episodes() -> usize {
    5
}
fn default_lambda() -> f64 {
    0.95
}
fn default_h() -> usize {
    32
}

/// Errors in an experiment file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: {key}: {message}")]
    Invalid {
        file: String,
        key: String,
        message: String,
    },
}

impl ExperimentConfig {
    /// Every algorithm's settings, as the agents take them.
    pub fn configs(&self) -> crate::rl::agent::Configs<'_> {
        crate::rl::agent::Configs {
            reinforce: &self.reinforce,
            actor_critic: &self.actor_critic,
            ppo: &self.ppo,
            dqn: &self.dqn,
        }
    }

    pub fn parse(text: &str, file: &str) -> Result<ExperimentConfig, ConfigError> {
        let cfg: ExperimentConfig =
            serde_yaml_ng::from_str(text).map_err(|e| ConfigError::Parse {
                file: file.to_string(),
                message: e.to_string(),
            })?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// The experiment with only the named variants, in the file's order
    /// (`--variants`). Every run's seeds depend on its seed and goal alone,
    /// so a subset's runs equal the full experiment's and the folders of
    /// several subsets merge into it.
    pub fn only_variants(mut self, names: &[String], file: &str) -> Result<Self, ConfigError> {
        if let Some(n) = names
            .iter()
            .find(|n| !self.variants.iter().any(|v| &v.name == *n))
        {
            let known: Vec<&str> = self.variants.iter().map(|v| v.name.as_str()).collect();
            return Err(ConfigError::Invalid {
                file: file.to_string(),
                key: "variants".into(),
                message: format!("--variants names {n:?}, which is none of {known:?}"),
            });
        }
        self.variants.retain(|v| names.contains(&v.name));
        Ok(self)
    }

    /// The experiment with only the given seeds, in the file's order
    /// (`--seeds`); like [`Self::only_variants`], its runs equal the full
    /// experiment's.
    pub fn only_seeds(mut self, seeds: &[u64], file: &str) -> Result<Self, ConfigError> {
        if let Some(s) = seeds.iter().find(|s| !self.seeds.contains(s)) {
            return Err(ConfigError::Invalid {
                file: file.to_string(),
                key: "seeds".into(),
                message: format!("--seeds names {s}, which is none of {:?}", self.seeds),
            });
        }
        self.seeds.retain(|s| seeds.contains(s));
        Ok(self)
    }

    pub fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| {
            Err(ConfigError::Invalid {
                file: file.to_string(),
                key: key.to_string(),
                message,
            })
        };
        if self.seeds.is_empty() {
            return bad("seeds", "needs at least one seed".into());
        }
        if self.variants.is_empty() {
            return bad("variants", "needs at least one variant".into());
        }
        if !(0.0..=1.0).contains(&self.slip) {
            return bad(
                "slip",
                format!("expected a probability in [0, 1], got {}", self.slip),
            );
        }
        if self.pi_star == PiStar::Split && self.slip > 0.0 {
            return bad(
                "pi_star",
                format!("split needs a deterministic map (slip 0, got {}); on a stochastic map π* is Blahut–Arimoto's output (ba)", self.slip),
            );
        }
        if let Some((key, why)) = self
            .algorithm
            // Experiments train in one process: weights never travel.
            .refuses(
                self.eval_policy,
                self.max_policy_lag as u64,
                crate::nn::Precision::F32,
            )
        {
            return bad(key, why);
        }
        if self.eval_every == 0 {
            return bad("eval_every", "must be > 0".into());
        }
        if self.eval_episodes == 0 {
            return bad("eval_episodes", "must be > 0".into());
        }
        if self.env.num_envs == 0 || self.env.episode_length == 0 {
            return bad("env", "num_envs and episode_length must be > 0".into());
        }
        if !(self.lambda > 0.0 && self.lambda <= 1.0) {
            return bad("lambda", format!("expected (0, 1], got {}", self.lambda));
        }
        for (i, v) in self.variants.iter().enumerate() {
            if v.pretrain == Pretrain::Achieving {
                if matches!(self.algorithm, Algorithm::Dqn | Algorithm::DqnMlp) {
                    return bad(&format!("variants[{i}].pretrain"), "capacity-achieving (behaviour cloning) needs a policy network; DQN has a Q-network".into());
                }
                if self.algorithm == Algorithm::Ppo {
                    return bad(&format!("variants[{i}].pretrain"), "capacity-achieving (behaviour cloning) is implemented for the one-hot MLPs; use ppo_mlp".into());
                }
            }
            if v.fresh_head && self.algorithm == Algorithm::PpoMlp {
                return bad(
                    &format!("variants[{i}].fresh_head"),
                    "ppo_mlp's weights hold the actor and then the critic, so the last layer is the critic's; fresh_head is for one network (reinforce, reinforce_baseline, actor_critic, ppo, dqn, dqn_mlp)".into(),
                );
            }
            for (on, key) in [
                (v.recycle_dead, "recycle_dead"),
                (v.rescale_features, "rescale_features"),
            ] {
                if on && self.algorithm != Algorithm::Dqn {
                    return bad(
                        &format!("variants[{i}].{key}"),
                        "works on the hidden features of DQN's CNN (algorithm: dqn)".into(),
                    );
                }
            }
            if let Some(k) = v.shrink_perturb {
                if !(k > 0.0 && k < 1.0) {
                    return bad(
                        &format!("variants[{i}].shrink_perturb"),
                        format!("{k}: expected the share of pre-trained weights kept, in (0, 1)"),
                    );
                }
                if v.pretrain == Pretrain::None {
                    return bad(
                        &format!("variants[{i}].shrink_perturb"),
                        "needs pre-trained weights (pretrain: none)".into(),
                    );
                }
            }
            if let Some(e) = v.finetune_eps_start {
                if !matches!(self.algorithm, Algorithm::Dqn | Algorithm::DqnMlp) {
                    return bad(
                        &format!("variants[{i}].finetune_eps_start"),
                        "only DQN explores ε-greedily".into(),
                    );
                }
                if !(0.0..=1.0).contains(&e) {
                    return bad(
                        &format!("variants[{i}].finetune_eps_start"),
                        format!("expected a probability in [0, 1], got {e}"),
                    );
                }
            }
            if let Empowerment::Horizon(0) = v.empowerment {
                return bad(
                    &format!("variants[{i}].empowerment"),
                    "horizon must be ≥ 1".into(),
                );
            }
        }
        let positive = [
            (
                "reinforce.steps_per_update",
                self.reinforce.steps_per_update,
            ),
            (
                "actor_critic.steps_per_update",
                self.actor_critic.steps_per_update,
            ),
            ("ppo.steps_per_update", self.ppo.steps_per_update),
            ("ppo.minibatch", self.ppo.minibatch),
            ("ppo.epochs", self.ppo.epochs),
            ("dqn.batch", self.dqn.batch),
            ("dqn.train_every", self.dqn.train_every),
            ("dqn.buffer_size", self.dqn.buffer_size),
            ("bc.batch", self.bc.batch),
        ];
        if let Some((key, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return bad(key, "must be ≥ 1".into());
        }
        if let Some(h) = [
            &self.reinforce.hidden,
            &self.actor_critic.hidden,
            &self.ppo.hidden,
            &self.dqn.hidden,
        ]
        .iter()
        .find(|h| h.contains(&0))
        {
            return bad("hidden", format!("layer sizes must be ≥ 1, got {h:?}"));
        }
        if let Goals::All(s) = &self.goals {
            if s != "all" {
                return bad(
                    "goals",
                    format!("expected \"all\", a count, or a list of [row, col]; got {s:?}"),
                );
            }
        }
        let lr_ok = [
            self.reinforce.lr,
            self.reinforce.baseline_lr,
            self.actor_critic.actor_lr,
            self.actor_critic.critic_lr,
            self.bc.lr,
        ]
        .iter()
        .all(|&x| x > 0.0 && x.is_finite());
        if !lr_ok {
            return bad("lr", "learning rates must be positive".into());
        }
        Ok(())
    }
}
