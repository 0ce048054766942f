//! Where an experiment departs from the paper's setup (SPEC §1.1–1.4): one
//! line per setting, printed at the start of every experiment and written
//! beside its results, so no reduced or changed setting goes unstated.

use super::config::{Algorithm, ExperimentConfig, Goals};
use crate::empowerment::PiStar;
use crate::gridworld::rewards::{GoalReward, RewardNormalisation};
use crate::nn::F;

/// The paper's per-learner settings (its hyperparameter table).
struct Paper {
    seeds: usize,
    envs: usize,
    pretrain: u64,
    finetune: u64,
    eval_episodes: usize,
}

fn paper(algorithm: Algorithm) -> Paper {
    use Algorithm::*;
    match algorithm {
        Reinforce | ReinforceBaseline | ActorCritic => Paper {
            seeds: 5,
            envs: 16,
            pretrain: 16_000_000,
            finetune: 16_000_000,
            eval_episodes: 5,
        },
        Ppo | PpoMlp => Paper {
            seeds: 6,
            envs: 4,
            pretrain: 1_000_000,
            finetune: 1_250_000,
            eval_episodes: 25,
        },
        Dqn | DqnMlp => Paper {
            seeds: 6,
            envs: 1,
            pretrain: 1_000_000,
            finetune: 1_250_000,
            eval_episodes: 25,
        },
    }
}

/// Every setting of `cfg` that is not the paper's, as "key: ours (paper:
/// theirs)"; and the readings the paper leaves open, as "key: ours (the
/// paper does not say)".
pub fn deviations(cfg: &ExperimentConfig) -> Vec<String> {
    let mut out = Vec::new();
    let mut differ = |key: &str, ours: String, theirs: String| {
        if ours != theirs {
            out.push(format!("{key}: {ours} (paper: {theirs})"));
        }
    };
    let p = paper(cfg.algorithm);
    differ("map", cfg.map.clone(), "paper".into());
    differ("seeds", cfg.seeds.len().to_string(), p.seeds.to_string());
    differ(
        "env.num_envs",
        cfg.env.num_envs.to_string(),
        p.envs.to_string(),
    );
    differ(
        "env.episode_length",
        cfg.env.episode_length.to_string(),
        "32".into(),
    );
    differ(
        "pretrain_steps",
        cfg.pretrain_steps.to_string(),
        p.pretrain.to_string(),
    );
    differ(
        "finetune_steps",
        cfg.finetune_steps.to_string(),
        p.finetune.to_string(),
    );
    differ("eval_every", cfg.eval_every.to_string(), "25000".into());
    differ(
        "eval_episodes",
        cfg.eval_episodes.to_string(),
        p.eval_episodes.to_string(),
    );
    let goals = match &cfg.goals {
        Goals::All(_) => "all".to_string(),
        Goals::Count(n) => format!("{n} drawn"),
        Goals::Cells(c) => format!("{} listed", c.len()),
    };
    differ("goals", goals, "all".into());
    differ(
        "reward_normalisation",
        cfg.reward_normalisation.name().into(),
        RewardNormalisation::Max.name().into(),
    );
    differ(
        "goal_reward",
        cfg.goal_reward.name().into(),
        GoalReward::Dense.name().into(),
    );
    differ(
        "pi_star",
        cfg.pi_star.name().into(),
        PiStar::Ba.name().into(),
    );
    differ("max_policy_lag", cfg.max_policy_lag.to_string(), "0".into());
    differ("lambda", cfg.lambda.to_string(), "0.95".into());
    differ("H", cfg.h.to_string(), "32".into());
    learner(cfg, &mut differ);
    // Not a deviation, but a reading the paper leaves open: always stated.
    out.push(format!(
        "eval_policy: {} (the paper does not say)",
        cfg.eval_policy.name()
    ));
    out
}

/// The learner's own table entries (SPEC §1.4).
fn learner(cfg: &ExperimentConfig, differ: &mut impl FnMut(&str, String, String)) {
    // f32 settings against f32 literals, so 1e-4 reads as 1e-4 on both sides.
    let s = |x: F| format!("{x:e}");
    let s64 = |x: f64| format!("{x:e}");
    let hidden = |h: &[usize]| format!("{h:?}");
    match cfg.algorithm {
        Algorithm::Reinforce | Algorithm::ReinforceBaseline => {
            let r = &cfg.reinforce;
            differ("reinforce.hidden", hidden(&r.hidden), "[256, 256]".into());
            differ("reinforce.lr", s(r.lr), s(1e-4));
            differ("reinforce.baseline_lr", s(r.baseline_lr), s(3e-4));
            differ("reinforce.entropy_coef", s(r.entropy_coef), s(0.1));
            differ("reinforce.gamma", s(r.gamma), s(0.99));
        }
        Algorithm::ActorCritic => {
            let a = &cfg.actor_critic;
            differ(
                "actor_critic.hidden",
                hidden(&a.hidden),
                "[256, 256]".into(),
            );
            differ("actor_critic.actor_lr", s(a.actor_lr), s(1e-4));
            differ("actor_critic.critic_lr", s(a.critic_lr), s(1e-4));
            differ("actor_critic.entropy_coef", s(a.entropy_coef), s(0.1));
            differ("actor_critic.gamma", s(a.gamma), s(0.99));
        }
        Algorithm::Ppo | Algorithm::PpoMlp => {
            let p = &cfg.ppo;
            if cfg.algorithm == Algorithm::PpoMlp {
                differ(
                    "algorithm",
                    "ppo_mlp".into(),
                    "ppo (Nature CNN on RGB)".into(),
                );
            }
            differ("ppo.lr", s(p.lr), s(1e-4));
            differ(
                "ppo.steps_per_update",
                p.steps_per_update.to_string(),
                "1024".into(),
            );
            differ("ppo.minibatch", p.minibatch.to_string(), "64".into());
            differ("ppo.epochs", p.epochs.to_string(), "10".into());
            differ("ppo.clip", s(p.clip), s(0.2));
            differ("ppo.entropy_coef", s(p.entropy_coef), s(0.01));
            differ("ppo.vf_coef", s(p.vf_coef), s(0.5));
            differ("ppo.max_grad_norm", s(p.max_grad_norm), s(0.5));
            differ("ppo.gae_lambda", s(p.gae_lambda), s(0.95));
            differ("ppo.gamma", s(p.gamma), s(0.99));
        }
        Algorithm::Dqn | Algorithm::DqnMlp => {
            let d = &cfg.dqn;
            if cfg.algorithm == Algorithm::DqnMlp {
                differ(
                    "algorithm",
                    "dqn_mlp".into(),
                    "dqn (Nature CNN on RGB)".into(),
                );
            }
            differ("dqn.lr", s(d.lr), s(1e-4));
            differ(
                "dqn.buffer_size",
                d.buffer_size.to_string(),
                "1000000".into(),
            );
            differ("dqn.batch", d.batch.to_string(), "32".into());
            differ("dqn.train_every", d.train_every.to_string(), "4".into());
            differ(
                "dqn.gradient_steps",
                d.gradient_steps.to_string(),
                "10".into(),
            );
            differ("dqn.seed_steps", d.seed_steps.to_string(), "100".into());
            differ("dqn.eps_start", s64(d.eps_start), s64(1.0));
            differ("dqn.eps_end", s64(d.eps_end), s64(0.01));
            differ(
                "dqn.eps_decay_steps",
                d.eps_decay_steps.to_string(),
                "100000".into(),
            );
            differ("dqn.tau", s(d.tau), s(0.95));
            differ(
                "dqn.target_interval",
                d.target_interval.to_string(),
                "1000".into(),
            );
            differ("dqn.gamma", s(d.gamma), s(0.99));
        }
    }
}
