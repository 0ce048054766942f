//! The agent vocabulary shared by `empower experiment` and the nodes
//! (Stable-Baselines3's split): which algorithm, its configuration, the
//! on-policy / off-policy agents behind one enum and their factory, what a
//! phase trains on, and when a phase is evaluated.

use super::actor_critic::{ActorCritic, ActorCriticConfig};
use super::dqn::{Dqn, DqnConfig};
use super::ppo::{Ppo, PpoConfig};
use super::reinforce::{Reinforce, ReinforceConfig};
use super::train::OnPolicy;
use crate::gridworld::Gridworld;
use crate::nn::{ParamError, Params};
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

/// When evaluations happen (SPEC §1.3): within a phase, the first
/// weights at or past every multiple of `every` phase steps (step 0
/// included) and the phase's last weights. One per phase; the learner node
/// follows it and marks those weights `evaluate`, and the in-process
/// training loops (`train_on_policy`, `train_dqn`) evaluate by it.
#[derive(Debug, Clone)]
pub struct EvalSchedule {
    next: u64,
    every: u64,
}

impl EvalSchedule {
    pub fn new(every: u64) -> EvalSchedule {
        EvalSchedule {
            next: 0,
            every: every.max(1),
        }
    }

    /// Whether weights at `steps` of the phase's `total` are due.
    pub fn due(&self, steps: u64, total: u64) -> bool {
        steps >= self.next || steps >= total
    }

    /// Continues a phase whose points up to `steps` were evaluated
    /// already (a restarted learner).
    pub fn resume(&mut self, steps: u64) {
        self.done(steps);
    }

    /// Marks the evaluation at `steps` done.
    pub fn done(&mut self, steps: u64) {
        while self.next <= steps {
            self.next += self.every;
        }
    }

    /// [`Self::due`], and if so [`Self::done`].
    pub fn take(&mut self, steps: u64, total: u64) -> bool {
        let due = self.due(steps, total);
        if due {
            self.done(steps);
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::EvalSchedule;

    /// Updates of 96 steps over a 1000-step phase, evaluating every 250:
    /// the first weights at or past 0, 250, 500, 750 and the last (1056 is
    /// past the end); with `every` 300 the last weights (1056) are due
    /// although no multiple of 300 falls between 960 and them.
    #[test]
    fn eval_schedule_picks_the_first_weights_past_each_point() {
        let mut s = EvalSchedule::new(250);
        let due: Vec<u64> = (0..12)
            .map(|k| k * 96)
            .filter(|&t| s.take(t, 1000))
            .collect();
        assert_eq!(due, vec![0, 288, 576, 768, 1056]);
        let mut s = EvalSchedule::new(300);
        let due: Vec<u64> = (0..12)
            .map(|k| k * 96)
            .filter(|&t| s.take(t, 1000))
            .collect();
        assert_eq!(due, vec![0, 384, 672, 960, 1056]);
        // A restart that had evaluated through 288 continues at 576.
        let mut r = EvalSchedule::new(250);
        r.resume(288);
        let due: Vec<u64> = (2..12)
            .map(|k| k * 96)
            .filter(|&t| r.take(t, 1000))
            .collect();
        assert_eq!(due, vec![576, 768, 1056]);
    }
}
