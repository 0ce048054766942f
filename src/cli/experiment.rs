//! `empower experiment <file.yaml> [--shard i/N] [--variants A,B] [--out DIR]` and
//! `empower experiment merge <dir>... --out DIR` and
//! `empower experiment compare DIR:VARIANT DIR:VARIANT`.

use anyhow::{bail, Context, Result};
use clap::Args;
use empower::experiment::floor::{mean_floor, rows_floor};
use empower::experiment::results::{goal_columns, read_csv, write_results};
use empower::experiment::run::{plan, run_experiment, total_steps, Progress, Shard};
use empower::experiment::{EvalRow, ExperimentConfig};
use empower::gridworld::Gridworld;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

#[derive(Args, Debug)]
pub struct ExperimentArgs {
    /// An experiment YAML file; or `merge` followed by shard result folders;
    /// or `compare DIR:VARIANT DIR:VARIANT`: the second variant's runs held
    /// against the first's with the same seed and goal (paired AUC).
    #[arg(required = true)]
    pub args: Vec<String>,
    /// Run only slice i of N (0-based), e.g. `--shard 2/8`.
    #[arg(long)]
    pub shard: Option<String>,
    /// Run only these variants (comma-separated names); their runs equal
    /// the full experiment's, so folders of subsets merge.
    #[arg(long, value_delimiter = ',')]
    pub variants: Option<Vec<String>>,
    /// Run only these seeds (comma-separated, of the file's); a seed's runs
    /// equal the full experiment's and its pre-trainings are done once, so
    /// splitting by seed repeats no pre-training (`--shard` repeats it in
    /// every shard).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Option<Vec<u64>>,
    /// Results folder (default: results/<name>[-shard-i-of-N]).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Print the floor of the planned runs (a policy that never moves, as
    /// a fraction of optimal) and the settings that are not the paper's,
    /// then stop without running anything.
    #[arg(long)]
    pub floor: bool,
    /// `compare` only: pair only the runs (seed, goal) that DIR:VARIANT
    /// also has (e.g. the goals of a reduced config, read off a full run).
    #[arg(long, value_name = "DIR:VARIANT")]
    pub runs_of: Option<String>,
}

/// How often progress goes to a log when stderr is not a terminal.
const LOG_EVERY: Duration = Duration::from_secs(60);

/// Seconds as `1h02m03s`.
fn hms(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    format!("{}h{:02}m{:02}s", s / 3600, s / 60 % 60, s % 60)
}

fn parse_shard(s: &str) -> Result<Shard> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard: expected i/N, got {s:?}"))?;
    let index: usize = i
        .trim()
        .parse()
        .with_context(|| format!("--shard: index {i:?} is not an integer"))?;
    let count: usize = n
        .trim()
        .parse()
        .with_context(|| format!("--shard: count {n:?} is not an integer"))?;
    if count == 0 || index >= count {
        bail!("--shard: need 0 ≤ i < N, got {index}/{count}");
    }
    Ok(Shard { index, count })
}

pub fn run(a: ExperimentArgs) -> Result<()> {
    if a.args[0] == "merge" {
        return merge(&a);
    }
    if a.args[0] == "compare" {
        return compare(&a);
    }
    if a.args.len() != 1 {
        bail!(
            "experiment: expected one YAML file (or `merge DIR...`), got {:?}",
            a.args
        );
    }
    let file = &a.args[0];
    let text = std::fs::read_to_string(file).with_context(|| format!("reading {file}"))?;
    let mut cfg = ExperimentConfig::parse(&text, file)?;
    if let Some(names) = &a.variants {
        cfg = cfg.only_variants(names, file)?;
    }
    if let Some(seeds) = &a.seeds {
        cfg = cfg.only_seeds(seeds, file)?;
    }
    let shard = a
        .shard
        .as_deref()
        .map(parse_shard)
        .transpose()?
        .unwrap_or(Shard::ALL);
    let out = a.out.clone().unwrap_or_else(|| {
        let mut name = cfg.name.clone();
        if let Some(seeds) = &a.seeds {
            let s: Vec<String> = seeds.iter().map(u64::to_string).collect();
            name.push_str(&format!("-seeds-{}", s.join("-")));
        }
        if shard.count > 1 {
            name.push_str(&format!("-shard-{}-of-{}", shard.index, shard.count));
        }
        PathBuf::from("results").join(name)
    });
    // Parallelism is over runs; keep each gemm single-threaded.
    if std::env::var_os("MATMUL_NUM_THREADS").is_none() {
        std::env::set_var("MATMUL_NUM_THREADS", "1");
    }
    let (world, goals, jobs) = plan(&cfg, shard)?;
    if a.floor {
        print_deviations(&cfg);
        let cells = jobs.iter().map(|j| j.goal.map(|g| world.cells[g]));
        let floor = mean_floor(&cfg, &world, &goals, cells).map_err(anyhow::Error::msg)?;
        println!(
            "{}: {} runs; floor (a policy that never moves): {floor:.3} of optimal",
            cfg.name,
            jobs.len()
        );
        return Ok(());
    }
    let goal_text = if cfg.algorithm.random_goals() {
        format!("1 run (goal drawn per episode from {} cells)", goals.len())
    } else {
        format!("{} goals", goals.len())
    };
    println!(
        "experiment {} ({:?}) on '{}' ({} cells, slip {}): {} seeds × {} variants × {goal_text} = {} fine-tuning runs in this shard ({}/{})",
        cfg.name,
        cfg.algorithm,
        world.map.name,
        world.num_states(),
        cfg.slip,
        cfg.seeds.len(),
        cfg.variants.len(),
        jobs.len(),
        shard.index,
        shard.count
    );
    if let Some(r) = &cfg.reduction {
        println!("REDUCED SCALE: {r}");
    }
    let deviations = print_deviations(&cfg);
    let total = total_steps(&cfg, &jobs);
    let progress = Progress::default();
    let t0 = Instant::now();
    let done = std::sync::atomic::AtomicBool::new(false);
    let result = std::thread::scope(|scope| {
        let h = (!a.quiet).then(|| {
            let (p, d) = (&progress, &done);
            let n_jobs = jobs.len();
            scope.spawn(move || {
                let status = || {
                    let steps = p.env_steps.load(Ordering::Relaxed);
                    let rate = steps as f64 / t0.elapsed().as_secs_f64().max(1e-9);
                    let msg = format!(
                        "runs {}/{n_jobs}, {:.0}k env-steps/s",
                        p.runs_done.load(Ordering::Relaxed),
                        rate / 1e3
                    );
                    (steps.min(total), rate, msg)
                };
                if !std::io::stderr().is_terminal() {
                    // A log (a Slurm task's, say): a plain line a minute.
                    let mut last = Instant::now();
                    while !d.load(Ordering::Relaxed) {
                        std::thread::sleep(Duration::from_millis(200));
                        if last.elapsed() >= LOG_EVERY {
                            last = Instant::now();
                            let (steps, rate, msg) = status();
                            let eta = (total - steps) as f64 / rate.max(1.0);
                            eprintln!(
                                "{:>5.1}% {msg}, ETA {}",
                                100.0 * steps as f64 / total.max(1) as f64,
                                hms(eta)
                            );
                        }
                    }
                    return;
                }
                let bar = ProgressBar::new(total);
                bar.set_style(
                    ProgressStyle::with_template(
                        "{elapsed_precise} [{bar:40}] {percent}% {msg} ETA {eta}",
                    )
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
                );
                while !d.load(Ordering::Relaxed) {
                    let (steps, _, msg) = status();
                    bar.set_position(steps);
                    bar.set_message(msg);
                    std::thread::sleep(Duration::from_millis(200));
                }
                bar.finish_and_clear();
            })
        });
        let r = run_experiment(&cfg, shard, &progress);
        done.store(true, Ordering::Relaxed);
        if let Some(h) = h {
            let _ = h.join();
        }
        r
    });
    let rows = result?;
    let secs = t0.elapsed().as_secs_f64();
    let order: Vec<String> = cfg.variants.iter().map(|v| v.name.clone()).collect();
    let title = format!(
        "{} ({:?}, {}, slip {})",
        cfg.name, cfg.algorithm, world.map.name, cfg.slip
    );
    let summary = write_results(&out, &title, &rows, &order)
        .with_context(|| format!("writing results to {}", out.display()))?;
    std::fs::write(out.join("experiment.yaml"), &text)
        .with_context(|| format!("writing {}", out.display()))?;
    std::fs::write(out.join("deviations.txt"), deviations.join("\n") + "\n")
        .with_context(|| format!("writing {}", out.display()))?;
    println!(
        "{} evaluations in {:.1} s ({:.0} env-steps/s); results in {}",
        rows.len(),
        secs,
        progress.env_steps.load(Ordering::Relaxed) as f64 / secs,
        out.display()
    );
    print_summary(&summary);
    report_floor(&cfg, &world, &goals, &rows, &out)?;
    let starts = progress
        .start_policies
        .lock()
        .map(|v| v.clone())
        .unwrap_or_default();
    if !starts.is_empty() {
        write_start_policies(&out, &order, &starts)?;
    }
    let start_q = progress
        .start_q
        .lock()
        .map(|v| v.clone())
        .unwrap_or_default();
    if !start_q.is_empty() {
        write_start_q(&out, &order, &start_q)?;
    }
    let train = progress
        .train_rows
        .lock()
        .map(|v| v.clone())
        .unwrap_or_default();
    if !train.is_empty() {
        write_train_rows(&out, &train)?;
    }
    Ok(())
}

/// The header of `train.csv`: CleanRL's metric names.
const TRAIN_HEADER: &str = "variant,seed,goal_row,goal_col,global_step,losses/policy_loss,losses/value_loss,losses/entropy,charts/episodic_return,charts/SPS";

/// Every run's training metrics per evaluation interval, as `train.csv`.
fn write_train_rows(
    out: &std::path::Path,
    rows: &[empower::experiment::run::TrainRow],
) -> Result<()> {
    let mut rows = rows.to_vec();
    // Runs finish in any order: sorted, the file is the same every time.
    rows.sort_by(|a, b| {
        (&a.variant, a.seed, a.goal, a.global_step).cmp(&(
            &b.variant,
            b.seed,
            b.goal,
            b.global_step,
        ))
    });
    let mut csv = format!("{TRAIN_HEADER}\n");
    for r in &rows {
        let (gr, gc) = goal_columns(r.goal);
        csv.push_str(&format!(
            "{},{},{gr},{gc},{},{},{},{},{},{:.0}\n",
            r.variant,
            r.seed,
            r.global_step,
            r.policy_loss,
            r.value_loss,
            r.entropy,
            r.episodic_return,
            r.sps
        ));
    }
    let path = out.join("train.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))
}

/// Prints, per variant, how spread the policies fine-tuning starts from
/// are, and writes every run's figures to `start_policy.csv`.
fn write_start_policies(
    out: &std::path::Path,
    order: &[String],
    starts: &[empower::experiment::run::StartPolicy],
) -> Result<()> {
    let mut starts = starts.to_vec();
    // Runs start in any order: sorted, the file is the same every time.
    starts.sort_by(|a, b| (&a.variant, a.seed, a.goal).cmp(&(&b.variant, b.seed, b.goal)));
    let mut csv = String::from("variant,seed,goal_row,goal_col,entropy_nats,max_prob,still_prob\n");
    for s in &starts {
        let (gr, gc) = goal_columns(s.goal);
        csv.push_str(&format!(
            "{},{},{gr},{gc},{},{},{}\n",
            s.variant, s.seed, s.entropy, s.max_prob, s.still_prob
        ));
    }
    let path = out.join("start_policy.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    println!(
        "{:<24} {:>30} {:>22} {:>20}",
        "policy at fine-tuning start",
        "entropy (nats; uniform 1.609)",
        "P(most likely action)",
        "P(not moving)"
    );
    for v in order {
        let xs: Vec<_> = starts.iter().filter(|s| &s.variant == v).collect();
        if xs.is_empty() {
            continue;
        }
        let n = xs.len() as f64;
        println!(
            "{v:<24} {:>30.3} {:>22.3} {:>20.3}",
            xs.iter().map(|s| s.entropy).sum::<f64>() / n,
            xs.iter().map(|s| s.max_prob).sum::<f64>() / n,
            xs.iter().map(|s| s.still_prob).sum::<f64>() / n
        );
    }
    Ok(())
}

/// Prints, per variant, what the Q-networks fine-tuning starts from look
/// like, and writes every run's figures to `start_q.csv`.
fn write_start_q(
    out: &std::path::Path,
    order: &[String],
    starts: &[empower::experiment::run::StartQ],
) -> Result<()> {
    let mut starts = starts.to_vec();
    starts.sort_by(|a, b| (&a.variant, a.seed, a.goal).cmp(&(&b.variant, b.seed, b.goal)));
    let mut csv = String::from(
        "variant,seed,goal_row,goal_col,dead_units,active_units,feature_norm,goal_share,srank,q_abs,q_spread\n",
    );
    for s in &starts {
        let (gr, gc) = goal_columns(s.goal);
        let t = &s.stats;
        csv.push_str(&format!(
            "{},{},{gr},{gc},{},{},{},{},{},{},{}\n",
            s.variant,
            s.seed,
            t.dead,
            t.active,
            t.feature_norm,
            t.goal_share,
            t.srank,
            t.q_abs,
            t.q_spread
        ));
    }
    let path = out.join("start_q.csv");
    std::fs::write(&path, csv).with_context(|| format!("writing {}", path.display()))?;
    println!(
        "{:<24} {:>11} {:>13} {:>13} {:>11} {:>6} {:>9} {:>11}",
        "Q-net at fine-tuning start",
        "dead units",
        "active units",
        "feature norm",
        "goal share",
        "srank",
        "mean |Q|",
        "Q max−min"
    );
    for v in order {
        let xs: Vec<_> = starts.iter().filter(|s| &s.variant == v).collect();
        if xs.is_empty() {
            continue;
        }
        let mean = |f: fn(&empower::rl::dqn::TorsoStats) -> f64| {
            xs.iter().map(|s| f(&s.stats)).sum::<f64>() / xs.len() as f64
        };
        println!(
            "{v:<24} {:>11.3} {:>13.3} {:>13.3} {:>11.3} {:>6.1} {:>9.4} {:>11.4}",
            mean(|t| t.dead),
            mean(|t| t.active),
            mean(|t| t.feature_norm),
            mean(|t| t.goal_share),
            mean(|t| t.srank as f64),
            mean(|t| t.q_abs),
            mean(|t| t.q_spread)
        );
    }
    Ok(())
}

fn print_summary(summary: &[empower::experiment::Summary]) {
    println!(
        "{:<24} {:>5} {:>22} {:>22}",
        "variant", "runs", "AUC (return/optimal)", "final (return/optimal)"
    );
    for s in summary {
        println!(
            "{:<24} {:>5} {:>14.3} ± {:<5.3} {:>14.3} ± {:<5.3}",
            s.variant, s.runs, s.auc, s.auc_sem, s.final_fraction, s.final_sem
        );
    }
}

/// `experiment compare DIR:VARIANT DIR:VARIANT`.
fn compare(a: &ExperimentArgs) -> Result<()> {
    let [_, x, y] = &a.args[..] else {
        bail!("experiment compare: give two DIR:VARIANT, e.g. results/fig3_capacity_1m:maximising results/fig3_capacity_1m:achieving");
    };
    let load = |s: &str| -> Result<(String, Vec<EvalRow>)> {
        let (dir, variant) = s
            .rsplit_once(':')
            .with_context(|| format!("experiment compare: {s:?} is not DIR:VARIANT"))?;
        let rows = read_csv(&PathBuf::from(dir).join("evals.csv")).map_err(anyhow::Error::msg)?;
        Ok((variant.to_string(), rows))
    };
    let ((va, mut ra), (vb, mut rb)) = (load(x)?, load(y)?);
    if let Some(only) = &a.runs_of {
        let (vo, ro) = load(only)?;
        let keep: std::collections::BTreeSet<_> = ro
            .iter()
            .filter(|r| r.variant == vo)
            .map(|r| (r.seed, r.goal))
            .collect();
        if keep.is_empty() {
            bail!("--runs-of {only}: no runs of variant {vo}");
        }
        ra.retain(|r| keep.contains(&(r.seed, r.goal)));
        rb.retain(|r| keep.contains(&(r.seed, r.goal)));
    }
    let c = empower::experiment::compare::compare(&ra, &va, &rb, &vb)
        .with_context(|| format!("experiment compare {x} {y}"))?;
    println!("{} runs (seed, goal) in both", c.pairs);
    for (label, s) in [(x, &c.a), (y, &c.b)] {
        println!(
            "{label:<56} AUC {:.3} ± {:.3}  final {:.3} ± {:.3}",
            s.auc, s.auc_sem, s.final_fraction, s.final_sem
        );
    }
    println!(
        "paired AUC, second − first: {:+.4} ± {:.4}; the second ahead in {} of {} runs ({} ties)",
        c.diff, c.diff_sem, c.b_ahead, c.pairs, c.ties
    );
    Ok(())
}

fn merge(a: &ExperimentArgs) -> Result<()> {
    let dirs = &a.args[1..];
    if dirs.is_empty() {
        bail!("experiment merge: give the shard result folders to merge");
    }
    let out = a
        .out
        .clone()
        .context("experiment merge: --out DIR is required")?;
    let mut rows = Vec::new();
    let mut order: Vec<String> = Vec::new();
    for d in dirs {
        let path = PathBuf::from(d).join("evals.csv");
        let r = read_csv(&path).map_err(anyhow::Error::msg)?;
        for x in &r {
            if !order.contains(&x.variant) {
                order.push(x.variant.clone());
            }
        }
        rows.extend(r);
    }
    // The figure's title: the experiment's name as its shards recorded it.
    let cfg_text = std::fs::read_to_string(PathBuf::from(&dirs[0]).join("experiment.yaml")).ok();
    let cfg = cfg_text
        .as_deref()
        .and_then(|t| ExperimentConfig::parse(t, "experiment.yaml").ok());
    let name = cfg
        .as_ref()
        .map_or("merged".to_string(), |c| format!("{} (merged)", c.name));
    let summary = write_results(&out, &name, &rows, &order)?;
    // The shards' training metrics, where they have them, one after another.
    let mut train = String::new();
    for d in dirs {
        let path = PathBuf::from(d).join("train.csv");
        let Ok(text) = std::fs::read_to_string(&path) else {
            continue;
        };
        let mut lines = text.lines();
        if lines.next() != Some(TRAIN_HEADER) {
            bail!(
                "{}: not a train.csv of this version (its header differs)",
                path.display()
            );
        }
        if train.is_empty() {
            train = format!("{TRAIN_HEADER}\n");
        }
        for l in lines {
            train.push_str(l);
            train.push('\n');
        }
    }
    if !train.is_empty() {
        std::fs::write(out.join("train.csv"), train)
            .with_context(|| format!("writing {}", out.join("train.csv").display()))?;
    }
    println!(
        "merged {} evaluations from {} folders into {}",
        rows.len(),
        dirs.len(),
        out.display()
    );
    print_summary(&summary);
    if let (Some(cfg), Some(text)) = (&cfg, &cfg_text) {
        // The merged folder is a results folder like its shards: it can be
        // merged again, and its floor recomputed.
        std::fs::write(out.join("experiment.yaml"), text)
            .with_context(|| format!("writing {}", out.display()))?;
        let (world, goals, _) = plan(cfg, Shard::ALL)?;
        report_floor(cfg, &world, &goals, &rows, &out)?;
    }
    Ok(())
}

/// Prints every setting of `cfg` that is not the paper's; returns them.
fn print_deviations(cfg: &ExperimentConfig) -> Vec<String> {
    let deviations = empower::experiment::deviations(cfg);
    for d in &deviations {
        println!("not the paper's: {d}");
    }
    deviations
}

/// Prints and writes (`floor.txt`) the floor under the table's AUCs: a
/// policy that never moves, as a fraction of optimal, over the runs' goals
/// (`goals`: the plan's, from which goals drawn per episode come).
fn report_floor(
    cfg: &ExperimentConfig,
    world: &Gridworld,
    goals: &[usize],
    rows: &[EvalRow],
    out: &std::path::Path,
) -> Result<()> {
    let floor = rows_floor(cfg, world, goals, rows)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("the floor of {}", out.display()))?;
    println!("floor (a policy that never moves): {floor:.3} of optimal, mean over the runs' goals");
    std::fs::write(
        out.join("floor.txt"),
        format!("never_moving_fraction_of_optimal,{floor}\n"),
    )
    .with_context(|| format!("writing {}", out.join("floor.txt").display()))?;
    Ok(())
}
