//! Experiment files: the shipped ones parse; bad ones name the key.

use empower::experiment::{plan, ExperimentConfig, Shard};

#[test]
fn shipped_experiments_parse_and_plan() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("launch_configs/experiments");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "yaml") {
            let text = std::fs::read_to_string(&p).unwrap();
            let cfg = ExperimentConfig::parse(&text, p.to_str().unwrap())
                .unwrap_or_else(|e| panic!("{e}"));
            let (_, goals, jobs) = plan(&cfg, Shard::ALL).unwrap();
            // PPO/DQN on RGB: one run per seed and variant, goals drawn
            // per episode; otherwise one run per goal.
            let per_run = if cfg.algorithm.random_goals() {
                assert!(jobs.iter().all(|j| j.goal.is_none()));
                1
            } else {
                goals.len()
            };
            assert_eq!(jobs.len(), cfg.seeds.len() * cfg.variants.len() * per_run);
            if p.to_str().unwrap().contains("reduced") {
                assert!(
                    cfg.reduction.is_some(),
                    "{}: reduced configs state their reduction",
                    p.display()
                );
            }
            n += 1;
        }
    }
    assert!(n >= 16);
}

const BASE: &str = "name: t\nmap: small\nalgorithm: reinforce\nseeds: [0]\nvariants: [{name: s, pretrain: none}]\ngoals: 2\npretrain_steps: 10\nfinetune_steps: 10\n";

#[test]
fn unknown_and_bad_keys_are_named() {
    let e = ExperimentConfig::parse(&format!("{BASE}colour: red\n"), "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("colour") && e.contains("x.yaml"), "{e}");
    let e = ExperimentConfig::parse(
        &format!("{BASE}reinforce: {{lr: 0.1, momentum: 3}}\n"),
        "x.yaml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("momentum"), "{e}");
    let e = ExperimentConfig::parse(&format!("{BASE}slip: 2\n"), "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("slip"), "{e}");
    let e = ExperimentConfig::parse(&format!("{BASE}eval_every: 0\n"), "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("eval_every"), "{e}");
    let e = ExperimentConfig::parse(
        &BASE.replace(
            "pretrain: none",
            "pretrain: maximising, empowerment: sideways",
        ),
        "x.yaml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("empowerment"), "{e}");
    let e = ExperimentConfig::parse(&format!("{BASE}ppo: {{minibatch: 0}}\n"), "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("ppo.minibatch"), "{e}");
    let e = ExperimentConfig::parse(
        &format!("{BASE}reinforce: {{steps_per_update: 0}}\n"),
        "x.yaml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("reinforce.steps_per_update"), "{e}");
    let variant = |algorithm: &str, extra: &str| {
        BASE.replace("algorithm: reinforce", &format!("algorithm: {algorithm}"))
            .replace("pretrain: none", &format!("pretrain: maximising, {extra}"))
    };
    for (algorithm, extra, key) in [
        ("ppo_mlp", "fresh_head: true", "variants[0].fresh_head"),
        (
            "reinforce",
            "finetune_eps_start: 0.1",
            "variants[0].finetune_eps_start",
        ),
        (
            "dqn_mlp",
            "finetune_eps_start: 1.5",
            "variants[0].finetune_eps_start",
        ),
        ("dqn_mlp", "recycle_dead: true", "variants[0].recycle_dead"),
        (
            "reinforce",
            "rescale_features: true",
            "variants[0].rescale_features",
        ),
        (
            "reinforce",
            "shrink_perturb: 1.0",
            "variants[0].shrink_perturb",
        ),
        ("dqn", "shrink_perturb: .nan", "variants[0].shrink_perturb"),
    ] {
        let e = ExperimentConfig::parse(&variant(algorithm, extra), "x.yaml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(key), "{algorithm} {extra}: {e}");
    }
    for (algorithm, extra) in [
        ("reinforce", "fresh_head: true"),
        ("dqn_mlp", "finetune_eps_start: 0.1"),
        ("dqn", "recycle_dead: true, rescale_features: true"),
        ("dqn", "fresh_head: true, shrink_perturb: 0.5"),
    ] {
        ExperimentConfig::parse(&variant(algorithm, extra), "x.yaml").unwrap();
    }
    let e = ExperimentConfig::parse(
        &BASE.replace("pretrain: none", "pretrain: none, shrink_perturb: 0.5"),
        "x.yaml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("variants[0].shrink_perturb"), "{e}");
    let cfg = ExperimentConfig::parse(&BASE.replace("goals: 2", "goals: 99"), "x.yaml").unwrap();
    assert!(plan(&cfg, Shard::ALL)
        .unwrap_err()
        .to_string()
        .contains("99"));
}

#[test]
fn shards_partition_the_runs() {
    let cfg =
        ExperimentConfig::parse(&BASE.replace("seeds: [0]", "seeds: [0, 1, 2]"), "x.yaml").unwrap();
    let (_, _, all) = plan(&cfg, Shard::ALL).unwrap();
    let mut joined = Vec::new();
    for i in 0..4 {
        joined.extend(plan(&cfg, Shard { index: i, count: 4 }).unwrap().2);
    }
    assert_eq!(joined.len(), all.len());
    for j in &all {
        assert!(joined.contains(j));
    }
}

#[test]
fn tiny_experiment_runs_and_round_trips() {
    use empower::experiment::results::{read_csv, write_results};
    use empower::experiment::run::{run_experiment, Progress};
    let text = BASE
        .replace("variants: [{name: s, pretrain: none}]", "variants: [{name: s, pretrain: none}, {name: m, pretrain: maximising, empowerment: 2}, {name: a, pretrain: achieving, empowerment: 2}]")
        .replace("pretrain_steps: 10", "pretrain_steps: 2048")
        .replace("finetune_steps: 10", "finetune_steps: 2048\neval_every: 1024\nreinforce: {hidden: [16, 16]}\nbc: {steps: 20}");
    let cfg = ExperimentConfig::parse(&text, "tiny.yaml").unwrap();
    let progress = Progress::default();
    let rows = run_experiment(&cfg, Shard::ALL, &progress).unwrap();
    // 3 variants × 2 goals, evaluations at 0, 1024, 2048.
    assert_eq!(rows.len(), 3 * 2 * 3);
    // Training metrics per evaluation interval (2 per run), entropies of a
    // 5-action policy, and where each run started from.
    let train = progress.train_rows.lock().unwrap().clone();
    assert_eq!(train.len(), 3 * 2 * 2);
    assert!(train
        .iter()
        .all(|t| t.entropy > 0.0 && t.entropy <= 5f64.ln() + 1e-6 && t.policy_loss.is_finite()));
    assert_eq!(progress.start_policies.lock().unwrap().len(), 3 * 2);
    assert!(rows
        .iter()
        .all(|r| r.eval.fraction_of_optimal.is_finite() && r.eval.optimal_return > 0.0));
    let dir = std::env::temp_dir().join(format!("empower-exp-{}", std::process::id()));
    let order = vec!["s".to_string(), "m".to_string(), "a".to_string()];
    let summary = write_results(&dir, "tiny", &rows, &order).unwrap();
    assert_eq!(summary.len(), 3);
    assert_eq!(summary[0].runs, 2);
    let back = read_csv(&dir.join("evals.csv")).unwrap();
    assert_eq!(back.len(), rows.len());
    assert_eq!(back[0].variant, rows[0].variant);
    assert!(dir.join("curves.png").exists());
    // Same seed, same results.
    let again = run_experiment(&cfg, Shard::ALL, &Progress::default()).unwrap();
    assert_eq!(again, rows);
    // A subset of the variants (`--variants a,m`) runs exactly the full
    // experiment's runs of those variants, so subsets merge into it.
    let names = vec!["a".to_string(), "m".to_string()];
    let subset = cfg.clone().only_variants(&names, "tiny.yaml").unwrap();
    let part = run_experiment(&subset, Shard::ALL, &Progress::default()).unwrap();
    let expected: Vec<_> = rows.iter().filter(|r| r.variant != "s").cloned().collect();
    assert_eq!(part.len(), 2 * 2 * 3);
    for r in &part {
        assert!(
            expected.contains(r),
            "{r:?} is not a run of the full experiment"
        );
    }
    // So does a subset of the seeds (`--seeds`).
    let seed = rows[0].seed;
    let one = cfg.clone().only_seeds(&[seed], "tiny.yaml").unwrap();
    let part = run_experiment(&one, Shard::ALL, &Progress::default()).unwrap();
    let expected: Vec<_> = rows.iter().filter(|r| r.seed == seed).cloned().collect();
    assert_eq!(part, expected);
    let e = cfg
        .clone()
        .only_seeds(&[99], "tiny.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("tiny.yaml") && e.contains("99"), "{e}");
    let e = cfg
        .only_variants(&["m".to_string(), "z".to_string()], "tiny.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("tiny.yaml") && e.contains("\"z\""), "{e}");
}

#[test]
fn every_algorithm_runs_a_tiny_sweep() {
    use empower::experiment::run::{run_experiment, Progress};
    for algo in ["reinforce_baseline", "actor_critic", "ppo_mlp", "dqn_mlp"] {
        let text = BASE
            .replace("algorithm: reinforce", &format!("algorithm: {algo}"))
            .replace("variants: [{name: s, pretrain: none}]", "variants: [{name: s, pretrain: none}, {name: m, pretrain: maximising, empowerment: discounted}]")
            .replace("pretrain_steps: 10", "pretrain_steps: 1024\nH: 4")
            .replace("finetune_steps: 10", "finetune_steps: 1024\neval_every: 512\nreinforce: {hidden: [8]}\nactor_critic: {hidden: [8]}\nppo: {hidden: [8], epochs: 1, steps_per_update: 16}\ndqn: {hidden: [8]}");
        let cfg =
            ExperimentConfig::parse(&text, "tiny.yaml").unwrap_or_else(|e| panic!("{algo}: {e}"));
        let rows = run_experiment(&cfg, Shard::ALL, &Progress::default()).unwrap();
        assert_eq!(rows.len(), 2 * 2 * 3, "{algo}");
    }
    // PPO and DQN on RGB: one run per variant, goals drawn per episode,
    // written without a goal cell.
    for algo in ["ppo", "dqn"] {
        let cnn =
            "cnn: {pixels_per_cell: 2, hidden: 16, layers: [[4, 3, 1], [4, 3, 1], [4, 3, 1]]}";
        let text = BASE
            .replace("algorithm: reinforce", &format!("algorithm: {algo}"))
            .replace("variants: [{name: s, pretrain: none}]", "variants: [{name: s, pretrain: none}, {name: m, pretrain: maximising, empowerment: discounted}]")
            .replace("pretrain_steps: 10", "pretrain_steps: 256\nH: 4\nenv: {num_envs: 4}")
            .replace("finetune_steps: 10", &format!("finetune_steps: 256\neval_every: 128\nppo: {{epochs: 1, steps_per_update: 16, {cnn}}}\ndqn: {{{cnn}}}"));
        let cfg =
            ExperimentConfig::parse(&text, "tiny.yaml").unwrap_or_else(|e| panic!("{algo}: {e}"));
        let rows = run_experiment(&cfg, Shard::ALL, &Progress::default()).unwrap();
        assert_eq!(rows.len(), 2 * 3, "{algo}");
        assert!(rows.iter().all(|r| r.goal.is_none()));
        assert!(rows.iter().all(|r| r.eval.success_rate.is_finite()));
    }
    let bad = BASE
        .replace("algorithm: reinforce", "algorithm: dqn_mlp")
        .replace("pretrain: none", "pretrain: achieving");
    let e = ExperimentConfig::parse(&bad, "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("variants[0].pretrain"), "{e}");
}

/// The paper's readings are the defaults, every other reading is a key, and
/// each experiment states every setting that is not the paper's.
#[test]
fn paper_readings_are_keys_and_deviations_are_stated() {
    use empower::experiment::deviations;
    use empower::gridworld::rewards::{GoalReward, RewardNormalisation};
    use empower::rl::eval::EvalPolicy;
    let plain = ExperimentConfig::parse(BASE, "x.yaml").unwrap();
    assert_eq!(plain.reward_normalisation, RewardNormalisation::Max);
    assert_eq!(plain.eval_policy, EvalPolicy::Greedy);
    let d = deviations(&plain);
    for line in [
        "map: small (paper: paper)",
        "seeds: 1 (paper: 5)",
        "finetune_steps: 10 (paper: 16000000)",
        "goals: 2 drawn (paper: all)",
        "eval_policy: greedy (the paper does not say)",
    ] {
        assert!(d.iter().any(|x| x == line), "{line:?} not in {d:?}");
    }
    assert!(
        !d.iter().any(|x| x.starts_with("reward_normalisation")
                || x.starts_with("pi_star")
                // The learner's table entries are the paper's by default.
                || x.starts_with("reinforce.")),
        "{d:?}"
    );
    let other = ExperimentConfig::parse(
        &format!("{BASE}reward_normalisation: minmax\neval_policy: sample\ngoal_reward: sparse\npi_star: split\n"),
        "x.yaml",
    )
    .unwrap();
    assert_eq!(other.goal_reward, GoalReward::Sparse);
    let d = deviations(&other);
    for line in [
        "reward_normalisation: minmax (paper: max)",
        "goal_reward: sparse (paper: dense)",
        "pi_star: split (paper: ba)",
        "eval_policy: sample (the paper does not say)",
    ] {
        assert!(d.iter().any(|x| x == line), "{line:?} not in {d:?}");
    }
    let e = ExperimentConfig::parse(&format!("{BASE}reward_normalisation: stretch\n"), "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("x.yaml") && e.contains("stretch") && e.contains("minmax"),
        "{e}"
    );
    let e = ExperimentConfig::parse(&format!("{BASE}pi_star: split\nslip: 0.2\n"), "x.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("pi_star"), "{e}");
    // DQN evaluates greedily on its Q-values and is off-policy already:
    // a sampled evaluation or a policy lag would be a setting that does
    // nothing, so they are refused, naming the key.
    let dqn_with = |extra: &str| {
        let text = BASE.replace("algorithm: reinforce", "algorithm: dqn_mlp");
        ExperimentConfig::parse(&format!("{text}{extra}"), "x.yaml")
            .unwrap_err()
            .to_string()
    };
    let e = dqn_with("eval_policy: sample\n");
    assert!(
        e.contains("x.yaml: eval_policy") && e.contains("greedy"),
        "{e}"
    );
    let e = dqn_with("max_policy_lag: 1\n");
    assert!(e.contains("x.yaml: max_policy_lag"), "{e}");
    let lag = ExperimentConfig::parse(&format!("{BASE}max_policy_lag: 1\n"), "x.yaml").unwrap();
    assert!(
        deviations(&lag)
            .iter()
            .any(|x| x == "max_policy_lag: 1 (paper: 0)"),
        "{:?}",
        deviations(&lag)
    );
    // DQN and PPO: the paper's 10 gradient steps and 1024 steps per env are
    // the defaults; anything else is stated.
    let dqn = BASE.replace("algorithm: reinforce", "algorithm: dqn_mlp");
    let d = deviations(&ExperimentConfig::parse(&dqn, "x.yaml").unwrap());
    assert!(
        !d.iter().any(|x| x.starts_with("dqn.gradient_steps")),
        "{d:?}"
    );
    let d = deviations(
        &ExperimentConfig::parse(&format!("{dqn}dqn: {{gradient_steps: 1}}\n"), "x.yaml").unwrap(),
    );
    assert!(
        d.iter().any(|x| x == "dqn.gradient_steps: 1 (paper: 10)"),
        "{d:?}"
    );
    let ppo = BASE.replace("algorithm: reinforce", "algorithm: ppo_mlp");
    let d = deviations(&ExperimentConfig::parse(&ppo, "x.yaml").unwrap());
    assert!(
        !d.iter().any(|x| x.starts_with("ppo.steps_per_update")),
        "{d:?}"
    );
}

/// The floor (a policy that never moves) against a closed form: on the
/// dense reward 1 − d/M, standing at s earns T·(1 − d(s)/M); the optimal
/// return walks straight to the goal, earning 1 − (d − k)/M at its k-th
/// step, then 1 for the T − d steps left.
#[test]
fn floor_is_standing_still_over_walking_straight_to_the_goal() {
    use empower::experiment::floor::floor_fraction;
    use empower::gridworld::rewards::{goal_reward, GoalReward};
    use empower::gridworld::{Gridworld, Map};
    let w = Gridworld::new(Map::load("four_rooms").unwrap(), 0.0).unwrap();
    let t = 32usize;
    for goal in [0, 50, 103] {
        let d = w.distances(goal);
        let m = *d.iter().max().unwrap() as f64;
        let (mut stay, mut best) = (0.0, 0.0);
        for &ds in &d {
            let ds = ds as usize;
            stay += t as f64 * (1.0 - ds as f64 / m);
            let walk = ds.min(t);
            best += (1..=walk).map(|k| 1.0 - (ds - k) as f64 / m).sum::<f64>() + (t - walk) as f64;
        }
        let starts: Vec<usize> = (0..w.num_states()).collect();
        let reward = goal_reward(&w, goal, GoalReward::Dense);
        let f = floor_fraction(&w, &reward, t, &starts);
        assert!(
            (f - stay / best).abs() < 1e-12,
            "goal {goal}: {f} vs {}",
            stay / best
        );
        assert!(f > 0.3 && f < 0.9, "{f}");
        // Sparse: standing still earns nothing unless it starts on the goal.
        let sparse = goal_reward(&w, goal, GoalReward::Sparse);
        let f = floor_fraction(&w, &sparse, t, &starts);
        assert!(f > 0.0 && f < 0.1, "{f}");
    }
}
