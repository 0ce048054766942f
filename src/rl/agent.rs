//! The agent vocabulary shared by `empower experiment` and the nodes
//! (Stable-Baselines3's split): which algorithm, its configuration, the
//! on-policy / off-policy agents behind one enum and their factory, what a
//! phase trains on, and when a phase is evaluated.

use super::actor_critic::{ActorCritic, ActorCriticConfig};
use super::dqn::{Dqn, DqnConfig};
use super::eval::EvalPolicy;
use super::pixels::CnnConfig;
use super::ppo::{Ppo, PpoConfig};
use super::reinforce::{Reinforce, ReinforceConfig};
use super::train::OnPolicy;
use crate::gridworld::Gridworld;
use crate::nn::{Activation, ParamError, Params};
use serde::{Deserialize, Serialize};

/// The learning algorithm (SPEC §1.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Algorithm {
    Reinforce,
    ReinforceBaseline,
    ActorCritic,
    /// PPO with the Nature CNN on RGB, goals drawn per episode (the paper's).
    Ppo,
    /// DQN with the Nature CNN on RGB, goals drawn per episode (the paper's).
    Dqn,
    /// PPO with an MLP on one-hot states, one fine-tuning run per goal.
    PpoMlp,
    /// DQN with an MLP on one-hot states, one fine-tuning run per goal.
    DqnMlp,
}

impl Algorithm {
    /// RGB observations with the goal drawn in the image: one fine-tuning
    /// run per seed and variant, a goal drawn uniformly from `goals` per
    /// episode (SPEC §1.3).
    pub fn random_goals(self) -> bool {
        matches!(self, Algorithm::Ppo | Algorithm::Dqn)
    }

    /// Off-policy (a replay buffer; workers stream without waiting).
    pub fn is_dqn(self) -> bool {
        matches!(self, Algorithm::Dqn | Algorithm::DqnMlp)
    }

    /// Settings that would do nothing for this algorithm, as (key, why):
    /// DQN evaluates greedily on its Q-values (nothing to sample), is
    /// off-policy already (no policy lag to correct) and sends its
    /// Q-network in float32 (no correction for rounded weights).
    pub fn refuses(
        self,
        eval: EvalPolicy,
        max_policy_lag: u64,
        weights_precision: crate::nn::Precision,
    ) -> Option<(&'static str, String)> {
        if !self.is_dqn() {
            return None;
        }
        if eval == EvalPolicy::Sample {
            return Some((
                "eval_policy",
                format!("{self:?} acts greedily on its Q-values, so there is nothing to sample (expected greedy)"),
            ));
        }
        if max_policy_lag > 0 {
            return Some((
                "max_policy_lag",
                format!(
                    "applies to on-policy learners; {self:?} is off-policy already (expected 0)"
                ),
            ));
        }
        (weights_precision != crate::nn::Precision::F32).then(|| {
            (
                "weights_precision",
                format!(
                    "applies to on-policy learners; {self:?} sends its Q-network in float32 (expected f32)"
                ),
            )
        })
    }
}

/// Which empowerment rewards pre-training: an n-step horizon or the
/// discounted sum. In YAML: `discounted` or a horizon number (`5`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "EmpowermentSpec", into = "EmpowermentSpec")]
pub enum Empowerment {
    Discounted,
    Horizon(usize),
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
enum EmpowermentSpec {
    Horizon(usize),
    Named(String),
}

impl TryFrom<EmpowermentSpec> for Empowerment {
    type Error = String;
    fn try_from(s: EmpowermentSpec) -> Result<Self, String> {
        match s {
            EmpowermentSpec::Horizon(h) => Ok(Empowerment::Horizon(h)),
            EmpowermentSpec::Named(n) if n == "discounted" => Ok(Empowerment::Discounted),
            EmpowermentSpec::Named(n) => Err(format!(
                "empowerment: expected `discounted` or a horizon number, got {n:?}"
            )),
        }
    }
}

impl From<Empowerment> for EmpowermentSpec {
    fn from(e: Empowerment) -> Self {
        match e {
            Empowerment::Discounted => EmpowermentSpec::Named("discounted".into()),
            Empowerment::Horizon(h) => EmpowermentSpec::Horizon(h),
        }
    }
}

/// What a phase trains (and is evaluated) on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseReward {
    /// The normalised empowerment map (pre-training).
    Intrinsic,
    /// The goal's reward (fine-tuning, scratch).
    Goal,
}

/// Every algorithm's settings (each with the paper's defaults).
#[derive(Debug, Clone, Copy)]
pub struct Configs<'a> {
    pub reinforce: &'a ReinforceConfig,
    pub actor_critic: &'a ActorCriticConfig,
    pub ppo: &'a PpoConfig,
    pub dqn: &'a DqnConfig,
}

impl<'a> Configs<'a> {
    /// The CNN of an algorithm that sees RGB images (`None`: an MLP on
    /// one-hot states).
    pub fn cnn(&self, algorithm: Algorithm) -> Option<&'a CnnConfig> {
        match algorithm {
            Algorithm::Ppo => Some(&self.ppo.cnn),
            Algorithm::Dqn => Some(&self.dqn.cnn),
            _ => None,
        }
    }

    /// The MLP an algorithm's policy (DQN-MLP: its Q-network) is built as:
    /// hidden layers and activation; REINFORCE's for the CNN algorithms.
    /// A behaviour-cloned start (capacity-achieving) is built the same.
    pub fn mlp(&self, algorithm: Algorithm) -> (&'a [usize], Activation) {
        match algorithm {
            Algorithm::ActorCritic => (&self.actor_critic.hidden, self.actor_critic.activation),
            Algorithm::PpoMlp => (&self.ppo.hidden, self.ppo.activation),
            Algorithm::DqnMlp => (&self.dqn.hidden, self.dqn.activation),
            _ => (&self.reinforce.hidden, self.reinforce.activation),
        }
    }
}

/// An agent: on-policy (REINFORCE ± baseline, actor-critic, PPO) or
/// off-policy (DQN).
pub enum Agent {
    OnPolicy(Box<dyn OnPolicy + Send>),
    OffPolicy(Box<Dqn>),
}

impl Agent {
    /// A fresh agent of `algorithm` for `world`.
    pub fn new(algorithm: Algorithm, cfg: Configs, world: &Gridworld, seed: u64) -> Agent {
        match algorithm {
            Algorithm::DqnMlp => Agent::OffPolicy(Box::new(Dqn::new(
                cfg.dqn.clone(),
                world.num_states(),
                seed,
            ))),
            Algorithm::Dqn => {
                Agent::OffPolicy(Box::new(Dqn::new_cnn(cfg.dqn.clone(), world, seed)))
            }
            a => Agent::OnPolicy(on_policy(a, cfg, world, seed).expect("an on-policy algorithm")),
        }
    }

    /// Everything a fine-tuning run may start from.
    pub fn export(&self) -> Params {
        match self {
            Agent::OnPolicy(a) => a.export_all(),
            Agent::OffPolicy(d) => d.export_q(),
        }
    }

    /// Loads weights (the policy, or the Q-network).
    pub fn import(&mut self, p: &Params) -> Result<(), ParamError> {
        match self {
            Agent::OnPolicy(a) => a.import_policy(p),
            Agent::OffPolicy(d) => d.import_q(p),
        }
    }
}

/// The on-policy agent of an algorithm (`None` for DQN).
pub fn on_policy(
    algorithm: Algorithm,
    cfg: Configs,
    world: &Gridworld,
    seed: u64,
) -> Option<Box<dyn OnPolicy + Send>> {
    let n = world.num_states();
    Some(match algorithm {
        Algorithm::Reinforce => Box::new(Reinforce::new(
            ReinforceConfig {
                baseline: false,
                ..cfg.reinforce.clone()
            },
            n,
            seed,
        )),
        Algorithm::ReinforceBaseline => Box::new(Reinforce::new(
            ReinforceConfig {
                baseline: true,
                ..cfg.reinforce.clone()
            },
            n,
            seed,
        )),
        Algorithm::ActorCritic => Box::new(ActorCritic::new(cfg.actor_critic.clone(), n, seed)),
        Algorithm::PpoMlp => Box::new(Ppo::new(cfg.ppo.clone(), n, seed)),
        Algorithm::Ppo => Box::new(Ppo::new_cnn(cfg.ppo.clone(), world, seed)),
        Algorithm::Dqn | Algorithm::DqnMlp => return None,
    })
}

/// The off-policy agent (DQN) of an algorithm: the CNN on RGB or the MLP on
/// one-hot states.
pub fn off_policy(algorithm: Algorithm, cfg: &DqnConfig, world: &Gridworld, seed: u64) -> Dqn {
    match algorithm {
        Algorithm::Dqn => Dqn::new_cnn(cfg.clone(), world, seed),
        _ => Dqn::new(cfg.clone(), world.num_states(), seed),
    }
}
