//! RL: returns/GAE by hand, and each algorithm learning a tiny map.

use empower::gridworld::rewards::{goal_reward, GoalReward};
use empower::gridworld::{Gridworld, Map};
use empower::rl::actor_critic::{ActorCritic, ActorCriticConfig};
use empower::rl::env::{EnvConfig, VecEnv};
use empower::rl::eval::evaluate;
use empower::rl::reinforce::{Reinforce, ReinforceConfig};
use empower::rl::returns::{discounted_returns, gae};
use empower::rl::train::{train_on_policy, EvalSpec, OnPolicy};

#[test]
fn discounted_returns_by_hand() {
    // One env, rewards 1, 2, 3 with a done after step 2 (index 1); bootstrap 10.
    let r = [1.0, 2.0, 3.0];
    let d = [false, true, false];
    let g = discounted_returns(&r, &d, &[10.0], 0.5, 1);
    assert_eq!(g, vec![1.0 + 0.5 * 2.0, 2.0, 3.0 + 0.5 * 10.0]);
    // Two envs interleaved (time-major).
    let r2 = [1.0, 0.0, 1.0, 1.0];
    let d2 = [false, false, false, true];
    let g2 = discounted_returns(&r2, &d2, &[0.0, 5.0], 0.9, 2);
    assert_eq!(g2, vec![1.0 + 0.9 * 1.0, 0.0 + 0.9 * 1.0, 1.0, 1.0]);
}

#[test]
fn gae_by_hand() {
    // One env, three steps; the episode ends after step 2 (index 2) with a
    // true terminal (successor value 0); successors of steps 0, 1 are the
    // next states.
    let r = [1.0f32, 0.0, 2.0];
    let v = [0.5f32, 1.0, 1.5];
    let next_v = [1.0f32, 1.5, 0.0];
    let d = [false, false, true];
    let (g, l) = (0.9f32, 0.8f32);
    let (adv, targets) = gae(&r, &d, &v, &next_v, g, l, 1);
    let d2 = 2.0 - 1.5;
    let d1 = 0.0 + g * 1.5 - 1.0;
    let d0 = 1.0 + g * 1.0 - 0.5;
    let a2 = d2;
    let a1 = d1 + g * l * a2;
    let a0 = d0 + g * l * a1;
    for (x, y) in adv.iter().zip([a0, a1, a2]) {
        assert!((x - y).abs() < 1e-6, "{adv:?}");
    }
    for k in 0..3 {
        assert!((targets[k] - (adv[k] + v[k])).abs() < 1e-6);
    }
    // λ = 1 equals discounted returns minus values (same terminal).
    let (adv1, _) = gae(&r, &d, &v, &next_v, g, 1.0, 1);
    let ret = discounted_returns(&r, &d, &[0.0], g, 1);
    for k in 0..3 {
        assert!((adv1[k] - (ret[k] - v[k])).abs() < 1e-5);
    }
    // Two interleaved envs: the recursion never mixes them.
    let (a2e, _) = gae(
        &[1.0, 0.0, 0.0, 0.0],
        &[false; 4],
        &[0.0; 4],
        &[0.0; 4],
        1.0,
        1.0,
        2,
    );
    assert_eq!(a2e, vec![1.0, 0.0, 0.0, 0.0]);
}

fn tiny() -> (VecEnv, VecEnv) {
    let map = Map::parse(&".....\n".repeat(5), "open5").unwrap();
    let world = Gridworld::new(map, 0.0).unwrap();
    let goal = world.state_of(4, 4).unwrap();
    let reward = goal_reward(&world, goal, GoalReward::Dense);
    let cfg = EnvConfig {
        num_envs: 16,
        episode_length: 12,
        use_map_start: true,
    };
    let env = VecEnv::new(world.clone(), reward.clone(), Some(goal), cfg.clone(), 1);
    let eval = VecEnv::new(world, reward, Some(goal), cfg, 2);
    (env, eval)
}

fn learns(agent: &mut dyn OnPolicy, steps: u64) -> f64 {
    learns_behind(agent, steps, 0)
}

/// [`learns`] with every rollout acting on weights `lag` updates old.
fn learns_behind(agent: &mut dyn OnPolicy, steps: u64, lag: usize) -> f64 {
    let (mut env, eval) = tiny();
    let spec = EvalSpec {
        every: steps,
        episodes: 200,
        deterministic: true,
        seed: 9,
    };
    let curve = train_on_policy(agent, &mut env, &eval, steps, &spec, lag, |_, _, _| {});
    let last = curve.last().unwrap();
    assert!(
        curve[0].fraction_of_optimal < 0.8,
        "untrained should be poor: {:?}",
        curve[0]
    );
    last.fraction_of_optimal
}

#[test]
fn reinforce_learns_open_5x5() {
    let mut a = Reinforce::new(reinforce_cfg(false), 25, 3);
    let f = learns(&mut a, 150_000);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

#[test]
fn reinforce_with_baseline_learns_open_5x5() {
    let mut a = Reinforce::new(reinforce_cfg(true), 25, 4);
    let f = learns(&mut a, 150_000);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

#[test]
fn actor_critic_learns_open_5x5() {
    let mut a = ActorCritic::new(actor_critic_cfg(), 25, 5);
    let f = learns(&mut a, 150_000);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

#[test]
fn weights_transfer_between_agents() {
    let (env, _) = tiny();
    let mut a = Reinforce::new(
        ReinforceConfig {
            hidden: vec![32, 32],
            ..Default::default()
        },
        25,
        1,
    );
    let mut b = ActorCritic::new(
        ActorCriticConfig {
            hidden: vec![32, 32],
            ..Default::default()
        },
        25,
        2,
    );
    b.import_policy(&a.export_policy()).unwrap();
    let ta = a.prob_table().unwrap();
    let tb = OnPolicy::prob_table(&mut b).unwrap();
    assert_eq!(ta, tb);
    let e1 = evaluate(&env, &ta, 10, true, 1, 0);
    let e2 = evaluate(&env, &tb, 10, true, 1, 0);
    assert_eq!(e1, e2);
    let mut c = ActorCritic::new(
        ActorCriticConfig {
            hidden: vec![16, 16],
            ..Default::default()
        },
        25,
        2,
    );
    assert!(c.import_policy(&a.export_policy()).is_err());
}

#[test]
fn behaviour_cloning_reproduces_pi_star() {
    use empower::empowerment::{compute, EmpowermentConfig};
    use empower::nn::OneHotNet;
    use empower::nn::{Activation, Rng};
    use empower::rl::bc::{clone_policy, mean_kl, BcConfig};
    let world = Gridworld::new(Map::load("small").unwrap(), 0.2).unwrap();
    let em = compute(
        &world,
        &EmpowermentConfig {
            slip: 0.2,
            horizons: vec![3],
            discounted: None,
            ..Default::default()
        },
        None,
    )
    .unwrap();
    let target: Vec<[f64; 5]> = em.states.iter().map(|s| s.policy).collect();
    let mut net = OneHotNet::new(
        world.num_states(),
        &[32, 32],
        5,
        empower::nn::Head::Softmax,
        Activation::Relu,
        0.01,
        &mut Rng::new(1),
    );
    let before = mean_kl(&mut net, &target);
    let kl = clone_policy(
        &mut net,
        &target,
        &BcConfig {
            steps: 1500,
            batch: 256,
            lr: 3e-3,
        },
        2,
    );
    assert!(kl < 0.02 && kl < before / 5.0, "KL {before} -> {kl}");
}

#[test]
fn ppo_learns_open_5x5() {
    let mut a = empower::rl::ppo::Ppo::new(ppo_cfg(), 25, 6);
    let f = learns(&mut a, 50_000);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

#[test]
fn dqn_learns_open_5x5() {
    use empower::rl::dqn::{train_dqn, Dqn, DqnConfig};
    let (mut env, eval) = tiny();
    let cfg = DqnConfig {
        lr: 1e-3,
        eps_decay_steps: 20_000,
        target_interval: 500,
        gamma: 0.9,
        gradient_steps: 1,
        ..Default::default()
    };
    let mut a = Dqn::new(cfg, 25, 8);
    let spec = EvalSpec {
        every: 60_000,
        episodes: 200,
        deterministic: true,
        seed: 9,
    };
    let curve = train_dqn(&mut a, &mut env, &eval, 60_000, &spec, |_| {});
    let f = curve.last().unwrap().fraction_of_optimal;
    assert!(f >= 0.9, "fraction of optimal {f}; curve {curve:?}");
    // Replay holds every transition (capacity permitting).
    assert_eq!(a.replay.len(), 60_000);
}

/// 7×7 open room, start in the centre, the goal drawn per episode from two
/// opposite corners: only an agent that reads the goal off the image can
/// beat ~0.7 of optimal.
fn two_goal_rgb() -> (VecEnv, VecEnv) {
    use empower::rl::env::Task;
    let mut text = ".......\n".repeat(7);
    text.replace_range(3 * 8 + 3..3 * 8 + 4, "S");
    let world = Gridworld::new(Map::parse(&text, "open7").unwrap(), 0.0).unwrap();
    let goals = [world.state_of(0, 0).unwrap(), world.state_of(6, 6).unwrap()];
    let tasks = std::sync::Arc::new(Task::goals(&world, &goals, GoalReward::Dense));
    let cfg = EnvConfig {
        num_envs: 8,
        episode_length: 10,
        use_map_start: true,
    };
    (
        VecEnv::with_tasks(world.clone(), tasks.clone(), cfg.clone(), 1),
        VecEnv::with_tasks(world, tasks, cfg, 2),
    )
}

fn small_cnn() -> empower::rl::pixels::CnnConfig {
    empower::rl::pixels::CnnConfig {
        layers: vec![[8, 3, 1], [16, 3, 1], [16, 3, 1]],
        hidden: 64,
        ..Default::default()
    }
}

#[test]
fn ppo_cnn_reads_the_goal_from_pixels() {
    use empower::rl::ppo::{Ppo, PpoConfig};
    let (mut env, eval) = two_goal_rgb();
    let cfg = PpoConfig {
        cnn: small_cnn(),
        lr: 1e-3,
        steps_per_update: 32,
        epochs: 4,
        gamma: 0.9,
        ..Default::default()
    };
    let mut a = Ppo::new_cnn(cfg, &env.world.clone(), 11);
    let spec = EvalSpec {
        every: 30_000,
        episodes: 200,
        deterministic: true,
        seed: 5,
    };
    let curve = train_on_policy(&mut a, &mut env, &eval, 30_000, &spec, 0, |_, _, _| {});
    let (first, last) = (curve[0], *curve.last().unwrap());
    assert!(first.fraction_of_optimal < 0.8, "untrained: {first:?}");
    assert!(last.fraction_of_optimal >= 0.9, "trained: {last:?}");
    assert!(last.success_rate >= 0.95, "trained: {last:?}");
}

#[test]
fn dqn_cnn_reads_the_goal_from_pixels() {
    use empower::rl::dqn::{train_dqn, Dqn, DqnConfig};
    let (mut env, eval) = two_goal_rgb();
    let cfg = DqnConfig {
        cnn: small_cnn(),
        lr: 1e-3,
        eps_decay_steps: 10_000,
        target_interval: 500,
        gamma: 0.9,
        ..Default::default()
    };
    let mut a = Dqn::new_cnn(cfg, &env.world.clone(), 12);
    let spec = EvalSpec {
        every: 30_000,
        episodes: 200,
        deterministic: true,
        seed: 5,
    };
    let curve = train_dqn(&mut a, &mut env, &eval, 30_000, &spec, |_| {});
    let last = *curve.last().unwrap();
    assert!(
        last.fraction_of_optimal >= 0.9,
        "trained: {last:?}; {curve:?}"
    );
    assert!(last.success_rate >= 0.95, "trained: {last:?}");
}

#[test]
fn ppo_cnn_policy_only_import_keeps_a_fresh_critic() {
    use empower::rl::ppo::{Ppo, PpoConfig};
    let (env, _) = two_goal_rgb();
    let cfg = |load_critic| PpoConfig {
        cnn: small_cnn(),
        load_critic,
        ..Default::default()
    };
    let mut src = Ppo::new_cnn(cfg(true), &env.world, 1);
    let mut fresh = Ppo::new_cnn(cfg(false), &env.world, 2);
    let w = src.export_all();
    fresh.import_policy(&w).unwrap();
    let (s, g) = (vec![0, 5, 17], vec![Some(0), None, Some(48)]);
    let (lp_src, v_src) = src.nets.infer(&s, &g);
    let (lp, v) = fresh.nets.infer(&s, &g);
    assert_eq!(lp_src, lp, "policy comes from the pre-trained weights");
    assert_ne!(v_src, v);
    // Loading the critic too reproduces the source's values.
    let mut both = Ppo::new_cnn(cfg(true), &env.world, 2);
    both.import_policy(&w).unwrap();
    assert_eq!(both.nets.infer(&s, &g).1, v_src);
    // Wrong shapes are rejected.
    let mut other = Ppo::new_cnn(
        PpoConfig {
            cnn: empower::rl::pixels::CnnConfig {
                hidden: 32,
                ..small_cnn()
            },
            ..Default::default()
        },
        &env.world,
        3,
    );
    assert!(other.import_policy(&w).is_err());
    // Putting everything back (what the in-process policy lag does after
    // acting on older weights) keeps the critic even without load_critic.
    let mut all = Ppo::new_cnn(cfg(false), &env.world, 2);
    all.import_all(&w).unwrap();
    assert_eq!(all.nets.infer(&s, &g), (lp_src, v_src));
}

#[test]
fn ppo_learns_open_5x5_one_version_behind() {
    let mut a = empower::rl::ppo::Ppo::new(ppo_cfg(), 25, 6);
    let f = learns_behind(&mut a, 50_000, 1);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

/// Every (role, index) stream of a root seed is its own: 6 roles × 900
/// indices (a fine-tuning job per cell of the paper map) give 5400
/// distinct seeds, the same ones again for the same root, and other ones
/// for another root.
#[test]
fn seeds_split_one_root_into_distinct_streams() {
    use empower::rl::seeds::{JobKind, Role, Seeds};
    use std::collections::HashSet;
    let roles = [
        Role::Agent,
        Role::Env,
        Role::EvalEnv,
        Role::Eval,
        Role::Clone,
        Role::Explore,
    ];
    let all = |root: u64| -> Vec<u64> {
        let s = Seeds::new(root);
        roles
            .iter()
            .flat_map(|&r| (0..900).map(move |i| s.of(r, i)))
            .collect()
    };
    let a = all(7);
    assert_eq!(a.iter().collect::<HashSet<_>>().len(), a.len());
    assert_eq!(all(7), a);
    let b: HashSet<u64> = all(8).into_iter().collect();
    assert!(a.iter().all(|x| !b.contains(x)));
    // Workers: worker 0 draws the job's stream itself (what the in-process
    // loop draws); the others distinct splits of it, new to the root.
    let s = Seeds::new(7);
    let job = JobKind::Goal(40).index();
    assert_eq!(job, 42);
    assert_eq!(s.of_worker(Role::Env, job, 0), s.of(Role::Env, job));
    let workers: HashSet<u64> = (0..16).map(|w| s.of_worker(Role::Env, job, w)).collect();
    assert_eq!(workers.len(), 16);
    assert!((1..16).all(|w| !a.contains(&s.of_worker(Role::Env, job, w))));
    // A phase on the intrinsic reward is the pre-training, one on the goal
    // fine-tuning on that goal.
    use empower::rl::agent::PhaseReward;
    assert_eq!(
        JobKind::of_phase(PhaseReward::Intrinsic, 40),
        JobKind::Pretrain
    );
    assert_eq!(JobKind::of_phase(PhaseReward::Goal, 40), JobKind::Goal(40));
    assert_eq!(JobKind::Pretrain.index(), 0);
    assert_eq!(JobKind::AllGoals.index(), 1);
}

#[test]
fn torso_stats_by_hand_and_on_a_cnn() {
    use empower::nn::Mat;
    use empower::rl::dqn::{Dqn, DqnConfig, TorsoStats};
    // Unit 0 never fires (dead); 3 of 6 activations are positive.
    let h = Mat::from_row_slice(2, 3, &[0.0, 3.0, 0.0, 0.0, 4.0, 1.0]);
    let q = Mat::from_row_slice(2, 2, &[1.0, -2.0, 0.5, 0.5]);
    let t = TorsoStats::of(&h, &q, &[0, 1]);
    // One observation per state: the goal explains nothing; one state
    // with two goals: it explains everything.
    assert_eq!(t.goal_share, 0.0);
    assert_eq!(TorsoStats::of(&h, &q, &[5, 5]).goal_share, 1.0);
    let h4 = Mat::from_row_slice(4, 1, &[0.0, 2.0, 10.0, 12.0]);
    // States {0, 1} at 0/2 and 10/12: within 1 per row, total 26 per row.
    let t4 = TorsoStats::of(&h4, &Mat::zeros(4, 1), &[0, 0, 1, 1]);
    assert!((t4.goal_share - 1.0 / 26.0).abs() < 1e-12);
    // srank: h4 is rank 1; diag(3, 1) needs both values for 99 % (3 of 4
    // is 75 %), diag(1000, 1) only the first (1000/1001 > 99 %).
    assert_eq!(t4.srank, 1);
    let d = |a: f32, b: f32| Mat::from_row_slice(2, 2, &[a, 0.0, 0.0, b]);
    assert_eq!(
        TorsoStats::of(&d(3.0, 1.0), &Mat::zeros(2, 1), &[0, 1]).srank,
        2
    );
    assert_eq!(
        TorsoStats::of(&d(1000.0, 1.0), &Mat::zeros(2, 1), &[0, 1]).srank,
        1
    );
    assert_eq!(t.dead, 1.0 / 3.0);
    assert_eq!(t.active, 0.5);
    assert!((t.feature_norm - (3.0 + 17f64.sqrt()) / 2.0).abs() < 1e-6);
    assert_eq!((t.q_abs, t.q_spread), (1.0, 1.5));
    // On a CNN Q-network: the reported features are what its output layer
    // reads (Q = h·W + b), chunked or not.
    let (env, _) = two_goal_rgb();
    let cfg = DqnConfig {
        cnn: empower::rl::pixels::CnnConfig {
            chunk: 7,
            ..small_cnn()
        },
        ..Default::default()
    };
    let mut a = Dqn::new_cnn(cfg, &env.world.clone(), 3);
    let n = env.world.num_states();
    let states: Vec<usize> = (0..n).chain(0..n).collect();
    let goals: Vec<Option<usize>> = (0..2 * n)
        .map(|i| Some(if i < n { 0 } else { n - 1 }))
        .collect();
    let (h, q) = a.q.hidden_and_q(&states, &goals).unwrap();
    assert_eq!((h.nrows(), h.ncols(), q.ncols()), (2 * n, 64, 5));
    let direct = a.q.q(&states, &goals);
    let tensors = a.q.tensors();
    let (w, b) = (tensors[tensors.len() - 2], tensors[tensors.len() - 1]);
    for i in 0..2 * n {
        for k in 0..5 {
            let by_hand: f32 = (0..64).map(|j| h[(i, j)] * w[(j, k)]).sum::<f32>() + b[(0, k)];
            assert!((by_hand - q[(i, k)]).abs() < 1e-4, "{i} {k}");
            assert!((direct[(i, k)] - q[(i, k)]).abs() < 1e-5);
        }
    }
    let t = a.torso_stats(&states, &goals).unwrap();
    let dead = (0..64)
        .filter(|&j| (0..2 * n).all(|i| h[(i, j)] == 0.0))
        .count();
    assert_eq!(t.dead, dead as f64 / 64.0);
    assert!(t.active > 0.0 && t.feature_norm > 0.0);
    // Surgeries against another fresh network (seed 4): rescaling matches
    // its feature norm and keeps which units fire; recycling gives the
    // dead units its incoming weights and leaves the others alone.
    let mut fresh = Dqn::new_cnn(a.cfg.clone(), &env.world.clone(), 4);
    let want = fresh.torso_stats(&states, &goals).unwrap().feature_norm;
    let before = a.q.last_hidden_layer().unwrap().clone();
    let c = a
        .rescale_features(fresh.q.as_mut(), &states, &goals)
        .unwrap();
    assert!((c - want / t.feature_norm).abs() < 1e-9);
    let scaled = a.torso_stats(&states, &goals).unwrap();
    assert!(
        (scaled.feature_norm / want - 1.0).abs() < 1e-4,
        "{scaled:?} vs {want}"
    );
    assert_eq!((scaled.dead, scaled.active), (t.dead, t.active));
    let (h, _) = a.q.hidden_and_q(&states, &goals).unwrap();
    let dead: Vec<usize> = (0..64)
        .filter(|&j| (0..2 * n).all(|i| h[(i, j)] == 0.0))
        .collect();
    assert!(!dead.is_empty() && dead.len() < 64, "{dead:?}");
    let recycled = a.recycle_dead_units(fresh.q.as_mut(), &states, &goals);
    assert_eq!(recycled, Some(dead.len()));
    let from = fresh.q.last_hidden_layer().unwrap().clone();
    let now = a.q.last_hidden_layer().unwrap().clone();
    for j in 0..64 {
        let want_col = if dead.contains(&j) {
            from.w.column(j).into_owned()
        } else {
            before.w.column(j) * c as f32
        };
        assert!((now.w.column(j) - want_col).amax() < 1e-5, "unit {j}");
    }
}

/// An env worker's `act` draws the same actions as the learner's own
/// `collect` (so a worker's batch is what the in-process loop would have
/// collected) without computing the critic or baseline it never receives.
#[test]
fn act_collects_what_collect_does_without_the_critic() {
    use empower::nn::OneHotNet;
    use empower::rl::ppo::{Ppo, PpoConfig};
    use std::time::Duration;
    /// `make(seed)` builds the agent; `critic` reads its critic's forward
    /// time where the agent shows its critic (PPO's nets are boxed).
    fn check<A: OnPolicy + Send>(
        name: &str,
        make: impl Fn(u64) -> A,
        critic: impl Fn(&A) -> Option<Duration>,
    ) {
        let mut learner = make(3);
        // A few updates first, so that the policy is not uniform.
        let (mut env, _) = tiny();
        for _ in 0..5 {
            let ro = learner.collect(&mut env);
            learner.update(&ro);
        }
        let weights = learner.export_policy();
        let (mut a, mut b) = (make(11), make(11));
        a.import_policy(&weights).unwrap();
        b.import_policy(&weights).unwrap();
        let (mut env_a, _) = tiny();
        let (mut env_b, _) = tiny();
        // On a pool thread, where `collect` computes the critic's rows
        // alongside the policy's (the in-process loops run there).
        let (ra, rb) = rayon::scope(|_| (a.collect(&mut env_a), b.act(&mut env_b)));
        assert_eq!(ra.obs, rb.obs, "{name}: states");
        assert_eq!(ra.actions, rb.actions, "{name}: actions");
        assert_eq!(ra.rewards, rb.rewards, "{name}: rewards");
        assert_eq!(ra.last_obs, rb.last_obs, "{name}: last states");
        assert!(
            ra.actions.iter().any(|&x| x != ra.actions[0]),
            "{name}: actions vary"
        );
        // A net's forward time stays zero until it computes a row.
        if let (Some(ta), Some(tb)) = (critic(&a), critic(&b)) {
            assert!(ta > Duration::ZERO, "{name}: collect computes the critic");
            assert_eq!(tb, Duration::ZERO, "{name}: act leaves the critic alone");
        }
    }
    let hidden = vec![32, 32];
    let fwd = |n: &OneHotNet| n.times().forward;
    check(
        "reinforce+baseline",
        |seed| {
            let cfg = ReinforceConfig {
                hidden: hidden.clone(),
                baseline: true,
                ..Default::default()
            };
            Reinforce::new(cfg, 25, seed)
        },
        |a| Some(fwd(a.baseline.as_ref().unwrap())),
    );
    check(
        "actor-critic",
        |seed| {
            let cfg = ActorCriticConfig {
                hidden: hidden.clone(),
                ..Default::default()
            };
            ActorCritic::new(cfg, 25, seed)
        },
        |a| Some(fwd(&a.critic)),
    );
    check(
        "ppo",
        |seed| {
            let cfg = PpoConfig {
                hidden: hidden.clone(),
                ..Default::default()
            };
            Ppo::new(cfg, 25, seed)
        },
        |_| None,
    );
}

fn reinforce_cfg(baseline: bool) -> ReinforceConfig {
    ReinforceConfig {
        hidden: vec![64, 64],
        lr: 3e-3,
        baseline,
        baseline_lr: 3e-3,
        entropy_coef: 0.01,
        steps_per_update: 12,
        ..Default::default()
    }
}

fn ppo_cfg() -> empower::rl::ppo::PpoConfig {
    empower::rl::ppo::PpoConfig {
        hidden: vec![64, 64],
        lr: 1e-3,
        steps_per_update: 24,
        gamma: 0.9,
        ..Default::default()
    }
}

fn actor_critic_cfg() -> ActorCriticConfig {
    ActorCriticConfig {
        hidden: vec![64, 64],
        actor_lr: 1e-3,
        critic_lr: 1e-2,
        gamma: 0.9,
        entropy_coef: 0.01,
        steps_per_update: 12,
        ..Default::default()
    }
}

// Bounded policy lag: the corrected learners still learn when every rollout
// acts on weights one (or two) updates old — the worst a distributed run
// with `max_policy_lag` 1 (2) allows.
#[test]
fn reinforce_learns_open_5x5_one_version_behind() {
    let mut a = Reinforce::new(reinforce_cfg(false), 25, 3);
    let f = learns_behind(&mut a, 150_000, 1);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

#[test]
fn reinforce_with_baseline_learns_open_5x5_two_versions_behind() {
    let mut a = Reinforce::new(reinforce_cfg(true), 25, 4);
    let f = learns_behind(&mut a, 150_000, 2);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

#[test]
fn actor_critic_learns_open_5x5_one_version_behind() {
    let mut a = ActorCritic::new(actor_critic_cfg(), 25, 5);
    let f = learns_behind(&mut a, 150_000, 1);
    assert!(f >= 0.9, "fraction of optimal {f}");
}

/// ρ_t = min(1, π/μ), against probabilities written out by hand.
#[test]
fn truncated_ratios_by_hand() {
    use empower::nn::Mat;
    use empower::rl::lag::{truncated_ratios, RHO_BAR};
    let probs = [[0.5f32, 0.25, 0.25], [0.1, 0.6, 0.3]];
    let mut logp = Mat::zeros(2, 3);
    for (i, row) in probs.iter().enumerate() {
        for (j, p) in row.iter().enumerate() {
            logp[(i, j)] = p.ln();
        }
    }
    // Step 0: π = 0.25 against μ = 0.5, ρ = 0.5; step 1: π = 0.6 against
    // μ = 0.2, 3, truncated to 1.
    let rho = truncated_ratios(&logp, &[1, 1], &[0.5f32.ln(), 0.2f32.ln()], RHO_BAR);
    assert!((rho[0] - 0.5).abs() < 1e-6, "{rho:?}");
    assert_eq!(rho[1], 1.0, "{rho:?}");
    let untruncated = truncated_ratios(&logp, &[1, 1], &[0.5f32.ln(), 0.2f32.ln()], 10.0);
    assert!((untruncated[1] - 3.0).abs() < 1e-5, "{untruncated:?}");
}

/// The behaviour log-probabilities a rollout carries are those of the
/// acting policy's table, step by step.
#[test]
fn a_rollout_carries_its_actions_log_probabilities() {
    let mut a = Reinforce::new(reinforce_cfg(false), 25, 8);
    let (mut env, _) = tiny();
    for _ in 0..5 {
        let ro = a.collect(&mut env);
        a.update(&ro);
    }
    let table: Vec<[f32; empower::gridworld::NUM_ACTIONS]> = a.policy.prob_table();
    let ro = a.collect(&mut env);
    assert!(!ro.stale);
    assert_eq!(ro.behaviour_logp.len(), ro.len());
    for k in 0..ro.len() {
        let want = table[ro.obs[k]][ro.actions[k]].ln();
        assert!(
            (ro.behaviour_logp[k] - want).abs() < 1e-6,
            "step {k}: {} vs {want}",
            ro.behaviour_logp[k]
        );
    }
}

/// A rollout marked stale whose behaviour policy is in fact the current
/// one (ρ = 1 up to rounding) updates as the on-policy rollout does: the
/// correction reduces to the paper's update.
#[test]
fn a_stale_rollout_of_the_current_weights_updates_as_a_fresh_one() {
    fn check(name: &str, make: impl Fn() -> Box<dyn OnPolicy>) {
        let (mut fresh, mut late) = (make(), make());
        let (mut env, _) = tiny();
        for _ in 0..3 {
            let ro = fresh.collect(&mut env);
            let mut ro_late = ro.clone();
            ro_late.stale = true;
            fresh.update(&ro);
            late.update(&ro_late);
        }
        let (a, b) = (fresh.export_policy(), late.export_policy());
        let worst = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-5, "{name}: weights differ by {worst}");
        assert!(a.data != make().export_policy().data, "{name}: it learned");
    }
    check("reinforce", || {
        Box::new(Reinforce::new(reinforce_cfg(false), 25, 6))
    });
    check("reinforce+baseline", || {
        Box::new(Reinforce::new(reinforce_cfg(true), 25, 6))
    });
    check("actor-critic", || {
        Box::new(ActorCritic::new(actor_critic_cfg(), 25, 6))
    });
}

/// A rollout of much older weights is not taken at face value: where the
/// new policy likes the old one's actions less (ρ_t < 1), the corrected
/// update differs from the uncorrected one.
#[test]
fn a_rollout_of_older_weights_is_corrected() {
    let mut old = Reinforce::new(reinforce_cfg(false), 25, 7);
    let (mut env, _) = tiny();
    let behind = old.collect(&mut env);
    let mut learner = old.clone();
    for _ in 0..30 {
        let ro = learner.collect(&mut env);
        learner.update(&ro);
    }
    let (mut plain, mut corrected) = (learner.clone(), learner.clone());
    plain.update(&behind);
    let mut late = behind.clone();
    late.stale = true;
    corrected.update(&late);
    assert_ne!(
        plain.export_policy().data,
        corrected.export_policy().data,
        "the correction changes the update"
    );
}
