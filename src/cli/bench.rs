//! `empower bench`: prints performance figures (never asserted in tests).

use super::bench_loops::pretraining;
use anyhow::{bail, Result};
use clap::Args;
use empower::empowerment::{self, Discount, EmpowermentConfig, EmpowermentTable, PiStar};
use empower::gridworld::rewards::GoalReward;
use empower::gridworld::{Gridworld, Map};
use empower::rl::actor_critic::{ActorCritic, ActorCriticConfig};
use empower::rl::dqn::{Dqn, DqnConfig};
use empower::rl::env::{EnvConfig, StepOut, VecEnv};
use empower::rl::ppo::{Ppo, PpoConfig};
use empower::rl::reinforce::{Reinforce, ReinforceConfig};
use empower::rl::train::OnPolicy;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// What to measure: empowerment (default), learn, rgb (the CNN part of
    /// learn), transport, pipeline, cdr (the weights message by our codec
    /// and by serde CDR).
    pub what: Vec<String>,
    /// Map to measure on.
    #[arg(long, default_value = "large")]
    pub map: String,
    /// Repetitions for short runs (the median is printed).
    #[arg(long, default_value_t = 7)]
    pub runs: usize,
    /// Skip the long stochastic E_λ run.
    #[arg(long)]
    pub skip_discounted: bool,
    /// Environment steps of each `bench pipeline` run.
    #[arg(long, default_value_t = 500_000)]
    pub steps: u64,
    /// `bench learn`: measure only these learners (comma-separated:
    /// reinforce, reinforce+baseline, actor-critic, ppo, dqn, rgb).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

pub fn run(a: BenchArgs) -> Result<()> {
    let what = if a.what.is_empty() {
        vec!["empowerment".to_string()]
    } else {
        a.what.clone()
    };
    for w in &what {
        match w.as_str() {
            "empowerment" => bench_empowerment(&a)?,
            "learn" => rayon::scope(|_| bench_learn(&a))?,
            // Only the CNN part of `learn`, on --map.
            "rgb" => bench_rgb(&Gridworld::load(&a.map, 0.0)?)?,
            "transport" => super::bench_middleware::bench_transport()?,
            "pipeline" => super::bench_middleware::bench_pipeline(a.steps)?,
            "cdr" => super::bench_cdr::bench_cdr(&Gridworld::load(&a.map, 0.0)?, a.runs)?,
            other => bail!(
                "unknown bench {other:?}: expected empowerment, learn, rgb, transport, pipeline or cdr"
            ),
        }
    }
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn timed(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    runs: usize,
) -> Result<(f64, EmpowermentTable)> {
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..runs.max(1) {
        let t = Instant::now();
        let m = empowerment::compute(world, cfg, None)?;
        times.push(t.elapsed().as_secs_f64());
        last = Some(m);
    }
    Ok((median(times), last.unwrap()))
}

fn max_gap(m: &EmpowermentTable, k: usize) -> f64 {
    m.states
        .iter()
        .map(|s| s.horizons[&k].width())
        .fold(0.0, f64::max)
}

fn bench_empowerment(a: &BenchArgs) -> Result<()> {
    let map = Map::load(&a.map)?;
    println!(
        "== bench empowerment: map '{}' ({} free cells), {} threads",
        map.name,
        map.walls.iter().filter(|w| !**w).count(),
        rayon::current_num_threads()
    );
    // (a) deterministic E_λ.
    let det = Gridworld::new(map.clone(), 0.0)?;
    let cfg = EmpowermentConfig {
        horizons: vec![],
        discounted: Some(Discount::default()),
        ..Default::default()
    };
    let runs = a.runs.max(3) * 3;
    let (t_pi, _) = timed(&det, &cfg, runs)?;
    let (t_split, _) = timed(
        &det,
        &EmpowermentConfig {
            pi_star: PiStar::Split,
            ..cfg.clone()
        },
        runs,
    )?;
    let (t, _) = timed(
        &det,
        &EmpowermentConfig {
            policy: false,
            ..cfg.clone()
        },
        runs,
    )?;
    println!(
        "(a) deterministic E_λ (λ 0.95, H 32, horizons 1..33): median {:.2} ms; with π* (horizon 33) from BA {:.2} ms, by the split {:.2} ms; over {runs} runs",
        t * 1e3,
        t_pi * 1e3,
        t_split * 1e3
    );

    // (b) stochastic 5-step.
    let sto = Gridworld::new(map.clone(), 0.2)?;
    for tol in [1e-4, 1e-6] {
        let cfg = EmpowermentConfig {
            slip: 0.2,
            horizons: vec![5],
            discounted: None,
            tol_bits: tol,
            ..Default::default()
        };
        let (t, m) = timed(&sto, &cfg, a.runs)?;
        let st = &m.stats[0];
        println!(
            "(b) stochastic p=0.2, 5-step, gap ≤ {tol:e} bits: median {:.3} s over {} runs; {} classes; max certified gap {:.2e} bits; BA iterations mean {:.1}, max {}",
            t,
            a.runs,
            m.classes,
            max_gap(&m, 5),
            st.ba_iterations_total as f64 / m.classes as f64,
            st.ba_iterations_max
        );
    }
    let cfg = EmpowermentConfig {
        slip: 0.2,
        horizons: (1..=5).collect(),
        discounted: None,
        ..Default::default()
    };
    let m = empowerment::compute(&sto, &cfg, None)?;
    println!("    distinct rows per neighbourhood class vs 5^n sequences (p=0.2, {} classes at radius 5):", m.classes);
    println!(
        "    {:>3} {:>10} {:>10} {:>10} {:>12}",
        "n", "5^n", "mean rows", "max rows", "BA it mean"
    );
    for st in &m.stats {
        println!(
            "    {:>3} {:>10} {:>10.1} {:>10} {:>12.1}",
            st.horizon,
            st.sequences,
            st.rows_total as f64 / m.classes as f64,
            st.rows_max,
            st.ba_iterations_total as f64 / m.classes as f64
        );
    }
    if a.skip_discounted {
        return Ok(());
    }
    // (c) stochastic E_λ.
    let cfg = EmpowermentConfig {
        slip: 0.2,
        horizons: vec![],
        discounted: Some(Discount::default()),
        ..Default::default()
    };
    let t = Instant::now();
    let m = empowerment::compute(&sto, &cfg, None)?;
    let secs = t.elapsed().as_secs_f64();
    let widths: Vec<f64> = m
        .states
        .iter()
        .map(|s| s.discounted.unwrap().width())
        .collect();
    let vals: Vec<f64> = m
        .states
        .iter()
        .map(|s| s.discounted.unwrap().value)
        .collect();
    println!(
        "(c) stochastic p=0.2 E_λ (λ 0.95, H 32): {:.1} s, {} classes; E_λ lower-bound mean {:.3} bits; interval width mean {:.3} bits, max {:.3} (relative mean {:.2} %)",
        secs,
        m.classes,
        vals.iter().sum::<f64>() / vals.len() as f64,
        widths.iter().sum::<f64>() / widths.len() as f64,
        widths.iter().copied().fold(0.0, f64::max),
        100.0 * widths.iter().zip(&vals).map(|(w, v)| w / v.max(1e-12)).sum::<f64>() / widths.len() as f64
    );
    println!(
        "    {:>3} {:>12} {:>10} {:>10} {:>10} {:>12} {:>10}",
        "n", "5^n", "exact cls", "interval", "mean rows", "mean width", "BA it max"
    );
    for st in &m.stats {
        let w: f64 = m
            .states
            .iter()
            .map(|s| s.horizons[&st.horizon].width())
            .sum::<f64>()
            / m.states.len() as f64;
        let mean_rows = if st.classes_exact > 0 {
            format!("{:.0}", st.rows_total as f64 / st.classes_exact as f64)
        } else {
            "-".into()
        };
        println!(
            "    {:>3} {:>12.3e} {:>10} {:>10} {:>10} {:>12.4} {:>10}",
            st.horizon,
            st.sequences,
            st.classes_exact,
            st.classes_interval,
            mean_rows,
            w,
            st.ba_iterations_max
        );
    }
    Ok(())
}

fn bench_learn(a: &BenchArgs) -> Result<()> {
    // Pre-training phase: reward = normalised deterministic E_λ.
    let (world, reward) = pretraining(&a.map)?;
    let n = world.num_states();
    println!(
        "== bench learn: map '{}' ({n} cells, one-hot), 16 envs, MLP 2x256, 32 steps/env per update (512 transitions), pre-training on E_λ; {} threads (the nets' time sums the threads of nets that run side by side)",
        world.map.name,
        rayon::current_num_threads()
    );
    let known = [
        "reinforce",
        "reinforce+baseline",
        "actor-critic",
        "ppo",
        "dqn",
        "rgb",
    ];
    if let Some(bad) = a.only.iter().find(|o| !known.contains(&o.as_str())) {
        bail!(
            "--only: unknown learner {bad:?}: expected one of {}",
            known.join(", ")
        );
    }
    let wanted = |name: &str| a.only.is_empty() || a.only.iter().any(|o| o == name);
    let updates = (a.runs.max(1) * 30).max(100);
    let run = |name: &str, agent: &mut dyn OnPolicy, num_envs: usize, updates: usize| {
        let env_cfg = EnvConfig {
            num_envs,
            ..Default::default()
        };
        let mut env = VecEnv::new(world.clone(), reward.clone(), None, env_cfg, 1);
        for _ in 0..5 {
            let ro = agent.collect(&mut env);
            agent.update(&ro);
        }
        let before = agent.times();
        let (mut collecting, mut updating) = (Duration::ZERO, Duration::ZERO);
        let t = Instant::now();
        let mut steps = 0usize;
        for _ in 0..updates {
            let c = Instant::now();
            let ro = agent.collect(&mut env);
            let u = Instant::now();
            agent.update(&ro);
            updating += u.elapsed();
            collecting += u - c;
            steps += ro.len();
        }
        let secs = t.elapsed().as_secs_f64();
        let after = agent.times();
        let ms = |x: Duration| x.as_secs_f64() * 1e3 / updates as f64;
        println!(
            "{name:<22} {:>9.0} env-steps/s  ({updates} updates, {steps} steps, {:.2} ms/update: collect {:.2}, update {:.2}; in the nets: forward {:.2}, backward {:.2}, optimiser {:.2})",
            steps as f64 / secs,
            secs * 1e3 / updates as f64,
            ms(collecting),
            ms(updating),
            ms(after.forward - before.forward),
            ms(after.backward - before.backward),
            ms(after.optimiser - before.optimiser),
        );
    };
    if wanted("reinforce") {
        let mut r = Reinforce::new(ReinforceConfig::default(), n, 1);
        run("reinforce", &mut r, 16, updates);
    }
    if wanted("reinforce+baseline") {
        let cfg = ReinforceConfig {
            baseline: true,
            ..Default::default()
        };
        run(
            "reinforce+baseline",
            &mut Reinforce::new(cfg, n, 1),
            16,
            updates,
        );
    }
    if wanted("actor-critic") {
        let mut ac = ActorCritic::new(ActorCriticConfig::default(), n, 1);
        run("actor-critic", &mut ac, 16, updates);
    }
    if wanted("ppo") {
        println!("PPO, paper settings with the one-hot MLP (64x64, SB3 default) instead of the CNN: 4 envs, 1024 transitions/update, 10 epochs x minibatch 64:");
        let mut ppo = Ppo::new(PpoConfig::default(), n, 1);
        run("ppo (one-hot MLP)", &mut ppo, 4, (updates / 10).max(10));
    }
    for gs in [1usize, 10] {
        if !wanted("dqn") {
            break;
        }
        let mut dqn = Dqn::new(
            DqnConfig {
                gradient_steps: gs,
                ..Default::default()
            },
            n,
            1,
        );
        let mut env = VecEnv::new(
            world.clone(),
            reward.clone(),
            None,
            EnvConfig {
                num_envs: 1,
                ..Default::default()
            },
            1,
        );
        let mut out = StepOut::default();
        let steps = 20_000 / gs.max(1) + 2_000;
        for _ in 0..1000 {
            dqn.step(&mut env, &mut out);
        }
        let t = Instant::now();
        for _ in 0..steps {
            dqn.step(&mut env, &mut out);
        }
        println!(
            "{:<22} {:>9.0} env-steps/s  (1 env, MLP 64x64 one-hot, train every 4 steps, batch 32, {gs} gradient step(s) per update)",
            format!("dqn ({gs} grad step)"),
            steps as f64 / t.elapsed().as_secs_f64()
        );
    }
    if !wanted("rgb") {
        return Ok(());
    }
    bench_rgb(&world)?;
    if world.map.name != "four_rooms" {
        // The map of the reduced experiments.
        bench_rgb(&Gridworld::load("four_rooms", 0.0)?)?;
    }
    Ok(())
}

/// PPO and DQN with the Nature CNN on RGB, the paper's settings, goals
/// drawn per episode (the fine-tuning protocol; cost is the same).
fn bench_rgb(world: &Gridworld) -> Result<()> {
    use empower::rl::env::Task;
    use empower::rl::pixels::CnnConfig;
    let cnn = CnnConfig::default();
    let layers = cnn.layers_for(world).map_err(anyhow::Error::msg)?;
    let goals: Vec<usize> = (0..world.num_states()).collect();
    let tasks = std::sync::Arc::new(Task::goals(world, &goals, GoalReward::Dense));
    println!(
        "RGB ({}x{} px, 1 px/cell), Nature CNN convs {:?} (out, kernel, stride) + FC {}, goals drawn per episode:",
        world.map.rows, world.map.cols, layers, cnn.hidden
    );
    let env_of = |num_envs| {
        VecEnv::with_tasks(
            world.clone(),
            tasks.clone(),
            EnvConfig {
                num_envs,
                ..Default::default()
            },
            1,
        )
    };
    let mut ppo = Ppo::new_cnn(PpoConfig::default(), world, 1);
    let mut env = env_of(4);
    let ro = ppo.collect(&mut env);
    ppo.update(&ro);
    let t = Instant::now();
    let updates = 2;
    for _ in 0..updates {
        let ro = ppo.collect(&mut env);
        ppo.update(&ro);
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{:<22} {:>9.0} env-steps/s  ({} '{}', 4 envs, 1024 transitions/update, 10 epochs x 64; {:.2} s/update)",
        "ppo (RGB CNN)",
        (updates * 1024) as f64 / secs,
        world.num_states(),
        world.map.name,
        secs / updates as f64
    );
    for gs in [1usize, 10] {
        let mut dqn = Dqn::new_cnn(
            DqnConfig {
                gradient_steps: gs,
                ..Default::default()
            },
            world,
            1,
        );
        let mut env = env_of(1);
        let mut out = StepOut::default();
        for _ in 0..200 {
            dqn.step(&mut env, &mut out);
        }
        let steps = 1200 / gs;
        let t = Instant::now();
        for _ in 0..steps {
            dqn.step(&mut env, &mut out);
        }
        println!(
            "{:<22} {:>9.0} env-steps/s  (1 env, train every 4 steps, batch 32, {gs} gradient step(s) per update)",
            format!("dqn RGB ({gs} grad step)"),
            steps as f64 / t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
