//! Running an experiment: one pre-training per (seed, variant), then one
//! fine-tuning run per goal from those same weights, all in parallel.

use super::config::{Empowerment, ExperimentConfig, Goals, Pretrain};
use super::results::EvalRow;
use crate::empowerment::{self, Discount, EmpowermentConfig, EmpowermentError};
use crate::gridworld::rewards::{goal_reward, normalise, NormalisationError};
use crate::gridworld::NUM_ACTIONS;
use crate::gridworld::{Gridworld, WorldError};
use crate::nn::{Params, Rng, F};
use crate::rl::agent::Agent;
use crate::rl::bc::clone_policy;
use crate::rl::dqn::{train_dqn, TorsoStats};
use crate::rl::env::Task;
use crate::rl::env::VecEnv;
use crate::rl::eval::{EvalPolicy, Evaluation};
use crate::rl::nets::policy_net;
use crate::rl::seeds::{JobKind, Role, Seeds};
use crate::rl::train::{train_on_policy, EvalSpec};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    World(#[from] WorldError),
    #[error(transparent)]
    Map(#[from] crate::gridworld::MapError),
    #[error(transparent)]
    Empowerment(#[from] EmpowermentError),
    #[error(transparent)]
    Normalisation(#[from] NormalisationError),
    #[error("goal ({0}, {1}) is not a free cell of the map")]
    BadGoal(usize, usize),
    #[error("goals: asked for {asked} goals but the map has {cells} free cells")]
    TooManyGoals { asked: usize, cells: usize },
    #[error("{0}")]
    Config(String),
}

/// Which slice of the fine-tuning runs this process does (i of N).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub const ALL: Shard = Shard { index: 0, count: 1 };
}

/// One fine-tuning run: on one goal, or (`None`) on goals drawn per episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Job {
    pub seed: u64,
    pub variant: usize,
    pub goal: Option<usize>,
}

/// The world, goal list and this shard's jobs.
pub fn plan(
    cfg: &ExperimentConfig,
    shard: Shard,
) -> Result<(Gridworld, Vec<usize>, Vec<Job>), RunError> {
    let world = Gridworld::load(&cfg.map, cfg.slip)?;
    let n = world.num_states();
    let goals: Vec<usize> = match &cfg.goals {
        Goals::All(_) => (0..n).collect(),
        Goals::Count(k) => {
            if *k > n {
                return Err(RunError::TooManyGoals {
                    asked: *k,
                    cells: n,
                });
            }
            let mut rng = Rng::new(cfg.goal_seed);
            let mut all: Vec<usize> = (0..n).collect();
            for i in 0..*k {
                let j = i + rng.below(n - i);
                all.swap(i, j);
            }
            all.truncate(*k);
            all
        }
        Goals::Cells(cells) => cells
            .iter()
            .map(|&[r, c]| world.state_of(r, c).ok_or(RunError::BadGoal(r, c)))
            .collect::<Result<_, _>>()?,
    };
    if let Some(cnn) = cfg.configs().cnn(cfg.algorithm) {
        cnn.layers_for(&world).map_err(RunError::Config)?;
    }
    let per_run: Vec<Option<usize>> = if cfg.algorithm.random_goals() {
        vec![None]
    } else {
        goals.iter().map(|&g| Some(g)).collect()
    };
    let mut jobs = Vec::new();
    for &seed in &cfg.seeds {
        for v in 0..cfg.variants.len() {
            for &goal in &per_run {
                jobs.push(Job {
                    seed,
                    variant: v,
                    goal,
                });
            }
        }
    }
    let jobs = jobs
        .into_iter()
        .enumerate()
        .filter(|(i, _)| i % shard.count == shard.index)
        .map(|(_, j)| j)
        .collect();
    Ok((world, goals, jobs))
}

/// The learner of a run: the agent, trained in process, and the policy lag
/// its rollouts act with (`max_policy_lag`).
struct Learner(Agent, usize);

impl Learner {
    fn new(cfg: &ExperimentConfig, world: &Gridworld, seed: u64) -> Learner {
        Learner(
            Agent::new(cfg.algorithm, cfg.configs(), world, seed),
            cfg.max_policy_lag,
        )
    }

    fn train(
        &mut self,
        env: &mut VecEnv,
        eval_env: &VecEnv,
        steps: u64,
        spec: &EvalSpec,
        progress: &Progress,
        mut log: Option<&mut TrainLog>,
    ) -> Vec<Evaluation> {
        let lag = self.1;
        match &mut self.0 {
            Agent::OnPolicy(a) => train_on_policy(
                a.as_mut(),
                env,
                eval_env,
                steps,
                spec,
                lag,
                |m, ro, steps| {
                    progress
                        .env_steps
                        .fetch_add(m.transitions as u64, Ordering::Relaxed);
                    if let Some(log) = log.as_deref_mut() {
                        log.update(m, ro, steps);
                    }
                },
            ),
            Agent::OffPolicy(d) => train_dqn(d, env, eval_env, steps, spec, |n| {
                progress.env_steps.fetch_add(n, Ordering::Relaxed);
            }),
        }
    }

    fn export(&self) -> Params {
        self.0.export()
    }

    fn import(&mut self, p: &Params) -> Result<(), crate::nn::ParamError> {
        self.0.import(p)
    }
}

/// Progress counters shared with a UI.
#[derive(Debug, Default)]
pub struct Progress {
    pub env_steps: AtomicU64,
    pub runs_done: AtomicU64,
    /// The policy each on-policy fine-tuning run starts from.
    pub start_policies: std::sync::Mutex<Vec<StartPolicy>>,
    /// The Q-network each DQN (CNN) fine-tuning run starts from.
    pub start_q: std::sync::Mutex<Vec<StartQ>>,
    /// Each on-policy fine-tuning run's training metrics.
    pub train_rows: std::sync::Mutex<Vec<TrainRow>>,
}

/// A fine-tuning run's training metrics, averaged over the updates of one
/// evaluation interval; written to `train.csv` under CleanRL's names.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainRow {
    pub variant: String,
    pub seed: u64,
    pub goal: Option<(usize, usize)>,
    /// Environment steps of the run at the interval's end.
    pub global_step: u64,
    /// `losses/policy_loss`
    pub policy_loss: f64,
    /// `losses/value_loss` (0 without a value network)
    pub value_loss: f64,
    /// `losses/entropy`
    pub entropy: f64,
    /// `charts/episodic_return`: mean return of the episodes that ended in
    /// the interval (NaN if none did).
    pub episodic_return: f64,
    /// `charts/SPS`: environment steps per second of wall time over the
    /// interval (the only column that is not a function of the seed).
    pub sps: f64,
}

/// Accumulates a run's metrics per evaluation interval.
struct TrainLog {
    every: u64,
    next: u64,
    losses: [f64; 3],
    updates: u64,
    returns: (f64, u64),
    since: (std::time::Instant, u64),
    rows: Vec<TrainRow>,
}

impl TrainLog {
    fn new(every: u64) -> TrainLog {
        TrainLog {
            every: every.max(1),
            next: every.max(1),
            losses: [0.0; 3],
            updates: 0,
            returns: (0.0, 0),
            since: (std::time::Instant::now(), 0),
            rows: Vec::new(),
        }
    }

    fn update(&mut self, m: &crate::rl::Metrics, ro: &crate::rl::rollout::Rollout, steps: u64) {
        self.losses[0] += m.policy_loss as f64;
        self.losses[1] += m.value_loss as f64;
        self.losses[2] += m.entropy as f64;
        self.updates += 1;
        self.returns.0 += ro.episode_returns.iter().sum::<f64>();
        self.returns.1 += ro.episode_returns.len() as u64;
        if steps < self.next {
            return;
        }
        let n = self.updates.max(1) as f64;
        let secs = self.since.0.elapsed().as_secs_f64().max(1e-9);
        self.rows.push(TrainRow {
            variant: String::new(),
            seed: 0,
            goal: None,
            global_step: steps,
            policy_loss: self.losses[0] / n,
            value_loss: self.losses[1] / n,
            entropy: self.losses[2] / n,
            episodic_return: if self.returns.1 > 0 {
                self.returns.0 / self.returns.1 as f64
            } else {
                f64::NAN
            },
            sps: (steps - self.since.1) as f64 / secs,
        });
        self.losses = [0.0; 3];
        self.updates = 0;
        self.returns = (0.0, 0);
        self.since = (std::time::Instant::now(), steps);
        while self.next <= steps {
            self.next += self.every;
        }
    }
}

/// How spread the policy a fine-tuning run starts from is, over the
/// map's states: what separates pre-trainings that fine-tune fast from
/// those that do not (a near-deterministic start has small gradients).
#[derive(Debug, Clone, PartialEq)]
pub struct StartPolicy {
    pub variant: String,
    pub seed: u64,
    pub goal: Option<(usize, usize)>,
    /// Mean over states of the policy's entropy, in nats (ln 5 = 1.609 is
    /// uniform).
    pub entropy: f64,
    /// Mean over states of the most likely action's probability.
    pub max_prob: f64,
    /// Mean over states of the probability of not moving (`stay`, or a
    /// move into a wall).
    pub still_prob: f64,
}

/// The Q-network a DQN fine-tuning run starts from, over every (state,
/// goal) observation of its tasks.
#[derive(Debug, Clone, PartialEq)]
pub struct StartQ {
    pub variant: String,
    pub seed: u64,
    pub goal: Option<(usize, usize)>,
    pub stats: TorsoStats,
}

fn start_policy(world: &Gridworld, table: &[[F; NUM_ACTIONS]]) -> (f64, f64, f64) {
    let n = table.len().max(1) as f64;
    let (mut h, mut m, mut still) = (0.0, 0.0, 0.0);
    for (s, p) in table.iter().enumerate() {
        still += crate::gridworld::ACTIONS
            .iter()
            .filter(|&&a| world.step_det(s, a) == s)
            .map(|&a| p[a as usize] as f64)
            .sum::<f64>();
        h -= p
            .iter()
            .filter(|&&x| x > 0.0)
            .map(|&x| x as f64 * (x as f64).ln())
            .sum::<f64>();
        m += p.iter().copied().fold(0.0, F::max) as f64;
    }
    (h / n, m / n, still / n)
}

/// Runs this shard; returns every evaluation row.
pub fn run_experiment(
    cfg: &ExperimentConfig,
    shard: Shard,
    progress: &Progress,
) -> Result<Vec<EvalRow>, RunError> {
    let (world, goals, jobs) = plan(cfg, shard)?;
    let goal_tasks = std::sync::Arc::new(Task::goals(&world, &goals, cfg.goal_reward));
    let n = world.num_states();
    // Empowerment maps each variant needs (values for rewards, π* for BC).
    let mut needed: Vec<Empowerment> = cfg
        .variants
        .iter()
        .filter(|v| v.pretrain != Pretrain::None)
        .map(|v| v.empowerment)
        .collect();
    needed.sort_by_key(|e| match e {
        Empowerment::Discounted => 0,
        Empowerment::Horizon(h) => *h,
    });
    needed.dedup();
    let mut maps: HashMap<Empowerment, (Vec<f64>, Vec<[f64; NUM_ACTIONS]>)> = HashMap::new();
    for e in needed {
        let ecfg = match e {
            Empowerment::Discounted => EmpowermentConfig {
                slip: cfg.slip,
                horizons: vec![],
                discounted: Some(Discount {
                    lambda: cfg.lambda,
                    h: cfg.h,
                }),
                pi_star: cfg.pi_star,
                ..Default::default()
            },
            Empowerment::Horizon(h) => EmpowermentConfig {
                slip: cfg.slip,
                horizons: vec![h],
                discounted: None,
                pi_star: cfg.pi_star,
                ..Default::default()
            },
        };
        let m = empowerment::compute(&world, &ecfg, None)?;
        let values = match e {
            Empowerment::Discounted => m.discounted_values().expect("discounted"),
            Empowerment::Horizon(h) => m.horizon_values(h).expect("horizon"),
        };
        let policy = m.states.iter().map(|s| s.policy).collect();
        maps.insert(e, (normalise(&values, cfg.reward_normalisation)?, policy));
    }
    // Pre-train once per (seed, variant) that this shard needs.
    let keys = pretrain_keys(cfg, jobs.as_slice());
    let pretrained: HashMap<(u64, usize), Option<Params>> = keys
        .par_iter()
        .map(|&(seed, vi)| {
            let v = &cfg.variants[vi];
            let seeds = Seeds::new(seed);
            let pretrain = JobKind::Pretrain.index();
            let mut agent = Learner::new(cfg, &world, seeds.of(Role::Agent, pretrain));
            let weights = match v.pretrain {
                Pretrain::None => None,
                Pretrain::Maximising => {
                    let reward = maps[&v.empowerment].0.clone();
                    let mut env = VecEnv::new(
                        world.clone(),
                        reward.clone(),
                        None,
                        cfg.env.clone(),
                        seeds.of(Role::Env, pretrain),
                    );
                    let eval_seed = seeds.of(Role::EvalEnv, pretrain);
                    let eval_env =
                        VecEnv::new(world.clone(), reward, None, cfg.env.clone(), eval_seed);
                    let spec = EvalSpec {
                        every: cfg.pretrain_steps.max(1),
                        episodes: cfg.eval_episodes,
                        deterministic: cfg.eval_policy == EvalPolicy::Greedy,
                        seed: seeds.of(Role::Eval, pretrain),
                    };
                    agent.train(
                        &mut env,
                        &eval_env,
                        cfg.pretrain_steps,
                        &spec,
                        progress,
                        None,
                    );
                    Some(agent.export())
                }
                Pretrain::Achieving => {
                    let target = &maps[&v.empowerment].1;
                    let (hidden, activation) = cfg.configs().mlp(cfg.algorithm);
                    let mut net = policy_net(
                        n,
                        hidden,
                        activation,
                        &mut Rng::new(seeds.of(Role::Clone, 0)),
                    );
                    clone_policy(&mut net, target, &cfg.bc, seeds.of(Role::Clone, 1));
                    Some(net.export())
                }
            };
            ((seed, vi), weights)
        })
        .collect();
    // Fine-tune per goal from those weights.
    let rows: Vec<Vec<EvalRow>> = jobs
        .par_iter()
        .map(|job| {
            let index = job.goal.map_or(JobKind::AllGoals, JobKind::Goal).index();
            let seeds = Seeds::new(job.seed);
            let variant = &cfg.variants[job.variant];
            let variant_cfg;
            let cfg = if variant.load_critic.is_some() || variant.finetune_eps_start.is_some() {
                let mut c = cfg.clone();
                c.ppo.load_critic = variant.load_critic.unwrap_or(c.ppo.load_critic);
                c.dqn.eps_start = variant.finetune_eps_start.unwrap_or(c.dqn.eps_start);
                variant_cfg = c;
                &variant_cfg
            } else {
                cfg
            };
            let mut agent = Learner::new(cfg, &world, seeds.of(Role::Agent, index));
            // The job's own fresh Q-network, for the torso surgeries.
            let mut fresh_q = match &agent.0 {
                Agent::OffPolicy(d) if variant.recycle_dead || variant.rescale_features => {
                    Some(d.q.boxed_clone())
                }
                _ => None,
            };
            if let Some(w) = &pretrained[&(job.seed, same_pretraining(cfg, job.variant))] {
                let fresh = agent.export();
                let w = if variant.fresh_head {
                    w.with_output_layer_of(&fresh).expect("same architecture")
                } else {
                    w.clone()
                };
                let w = match variant.shrink_perturb {
                    Some(keep) => w
                        .shrunk_towards(&fresh, keep as f32)
                        .expect("same architecture"),
                    None => w,
                };
                agent.import(&w).expect("same architecture");
            }
            if let Agent::OnPolicy(a) = &mut agent.0 {
                if let Some(table) = a.prob_table() {
                    let (entropy, max_prob, still_prob) = start_policy(&world, &table);
                    if let Ok(mut v) = progress.start_policies.lock() {
                        v.push(StartPolicy {
                            variant: cfg.variants[job.variant].name.clone(),
                            seed: job.seed,
                            goal: job.goal.map(|g| world.cells[g]),
                            entropy,
                            max_prob,
                            still_prob,
                        });
                    }
                }
            }
            let tasks = match job.goal {
                Some(g) => std::sync::Arc::new(vec![Task {
                    goal: Some(g),
                    reward: goal_reward(&world, g, cfg.goal_reward),
                }]),
                None => goal_tasks.clone(),
            };
            if let Agent::OffPolicy(d) = &mut agent.0 {
                let (states, goals): (Vec<usize>, Vec<Option<usize>>) = tasks
                    .iter()
                    .flat_map(|t| (0..n).map(move |s| (s, t.goal)))
                    .unzip();
                if let Some(fresh) = fresh_q.as_deref_mut() {
                    if variant.recycle_dead {
                        d.recycle_dead_units(fresh, &states, &goals);
                    }
                    if variant.rescale_features {
                        d.rescale_features(fresh, &states, &goals);
                    }
                }
                if let Some(stats) = d.torso_stats(&states, &goals) {
                    if let Ok(mut v) = progress.start_q.lock() {
                        v.push(StartQ {
                            variant: cfg.variants[job.variant].name.clone(),
                            seed: job.seed,
                            goal: job.goal.map(|g| world.cells[g]),
                            stats,
                        });
                    }
                }
            }
            let env_seed = seeds.of(Role::Env, index);
            let mut env =
                VecEnv::with_tasks(world.clone(), tasks.clone(), cfg.env.clone(), env_seed);
            let eval_seed = seeds.of(Role::EvalEnv, index);
            let eval_env = VecEnv::with_tasks(world.clone(), tasks, cfg.env.clone(), eval_seed);
            let spec = EvalSpec {
                every: cfg.eval_every,
                episodes: cfg.eval_episodes,
                deterministic: cfg.eval_policy == EvalPolicy::Greedy,
                seed: seeds.of(Role::Eval, index),
            };
            let mut log = TrainLog::new(cfg.eval_every);
            let curve = agent.train(
                &mut env,
                &eval_env,
                cfg.finetune_steps,
                &spec,
                progress,
                Some(&mut log),
            );
            progress.runs_done.fetch_add(1, Ordering::Relaxed);
            let goal = job.goal.map(|g| world.cells[g]);
            if let Ok(mut v) = progress.train_rows.lock() {
                v.extend(log.rows.into_iter().map(|r| TrainRow {
                    variant: cfg.variants[job.variant].name.clone(),
                    seed: job.seed,
                    goal,
                    ..r
                }));
            }
            curve
                .into_iter()
                .map(|eval| EvalRow {
                    variant: cfg.variants[job.variant].name.clone(),
                    seed: job.seed,
                    goal,
                    eval,
                })
                .collect()
        })
        .collect();
    Ok(rows.into_iter().flatten().collect())
}

/// Total environment steps this shard will run (for progress bars).
pub fn total_steps(cfg: &ExperimentConfig, jobs: &[Job]) -> u64 {
    let keys = pretrain_keys(cfg, jobs);
    let pre = keys
        .iter()
        .filter(|(_, v)| cfg.variants[*v].pretrain == Pretrain::Maximising)
        .count() as u64
        * cfg.pretrain_steps;
    pre + jobs.len() as u64 * cfg.finetune_steps
}

/// The first variant pre-trained the same way as `vi` (variants that differ
/// only in how fine-tuning loads the weights share one pre-training).
fn same_pretraining(cfg: &ExperimentConfig, vi: usize) -> usize {
    let v = &cfg.variants[vi];
    cfg.variants
        .iter()
        .position(|u| u.pretrain == v.pretrain && u.empowerment == v.empowerment)
        .unwrap_or(vi)
}

/// (seed, variant) of every pre-training the jobs need.
fn pretrain_keys(cfg: &ExperimentConfig, jobs: &[Job]) -> Vec<(u64, usize)> {
    let mut keys: Vec<(u64, usize)> = jobs
        .iter()
        .map(|j| (j.seed, same_pretraining(cfg, j.variant)))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys
}
