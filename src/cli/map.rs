//! `empower map`: compute, summarise, and write JSON / PNG.

use super::progress::DelayedBar;
use anyhow::{bail, Context, Result};
use clap::Args;
use empower::empowerment::{self, Discount, EmpowermentConfig, EmpowermentTable, Interval, PiStar};
use empower::gridworld::rewards::{goal_reward, GoalReward};
use empower::gridworld::{Gridworld, Map};
use empower::plot::{heatmap_figure, Panel};
use serde_json::{json, Value};
use std::path::PathBuf;

#[derive(Args, Debug, Clone)]
pub struct MapArgs {
    /// Built-in map name (open, four_rooms, paper, large, small) or a map file.
    #[arg(long)]
    pub map: String,
    /// Slip probability p: a move goes 90° left or right with p/2 each.
    #[arg(long, default_value_t = 0.0)]
    pub slip: f64,
    /// n-step horizons (default 1,3,5,32 for p = 0; 1,3,5 for p > 0).
    #[arg(long, value_delimiter = ',')]
    pub horizons: Option<Vec<usize>>,
    /// Also compute discounted empowerment E_λ = Σ_{k=0..H} λ^k E_{k+1}.
    #[arg(long)]
    pub discounted: bool,
    /// λ of the discounted sum.
    #[arg(long, default_value_t = 0.95)]
    pub lambda: f64,
    /// H of the discounted sum (horizons 1..=H+1).
    #[arg(long = "H", default_value_t = 32)]
    pub h: usize,
    /// Write the figure (paper Figure 2 layout) to this PNG file.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Write per-state values, bounds and π* to this JSON file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Units of every output: bits or nats.
    #[arg(long, default_value = "bits")]
    pub units: String,
    /// Certified Blahut–Arimoto gap, in bits.
    #[arg(long, default_value_t = 1e-4)]
    pub tol: f64,
    /// Goal cell "ROW,COL" of the reward panel (default: the most central free cell).
    #[arg(long)]
    pub goal: Option<String>,
    /// Horizon whose capacity-achieving policy π* is reported.
    #[arg(long)]
    pub policy_horizon: Option<usize>,
    /// π* on a deterministic map: ba (Blahut–Arimoto's output from the
    /// uniform input) or split (each endpoint's mass split over its first
    /// actions). Both are printed, with their per-cell KL divergence.
    #[arg(long, default_value = "ba", value_parser = parse_pi_star)]
    pub pi_star: PiStar,
    /// Memory budget: stored nonzeros per level and neighbourhood before
    /// falling back to certified intervals.
    #[arg(long, default_value_t = 300_000)]
    pub max_nnz: usize,
    /// Rows kept per level in interval (beam) mode.
    #[arg(long, default_value_t = 64)]
    pub beam: usize,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

fn parse_pi_star(s: &str) -> Result<PiStar, String> {
    match s {
        "ba" => Ok(PiStar::Ba),
        "split" => Ok(PiStar::Split),
        _ => Err(format!("expected ba or split, got {s:?}")),
    }
}

pub fn units_factor(units: &str) -> Result<f64> {
    match units {
        "bits" => Ok(1.0),
        "nats" => Ok(std::f64::consts::LN_2),
        other => bail!("--units: expected bits or nats, got {other:?}"),
    }
}

pub fn parse_cell(s: &str, what: &str) -> Result<(usize, usize)> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        bail!("{what}: expected ROW,COL (two 0-based integers), got {s:?}");
    }
    let r = parts[0]
        .parse()
        .with_context(|| format!("{what}: row {:?} is not a non-negative integer", parts[0]))?;
    let c = parts[1].parse().with_context(|| {
        format!(
            "{what}: column {:?} is not a non-negative integer",
            parts[1]
        )
    })?;
    Ok((r, c))
}

pub fn config_from(a: &MapArgs) -> Result<EmpowermentConfig> {
    if !(0.0..=1.0).contains(&a.slip) {
        bail!("--slip: expected a probability in [0, 1], got {}", a.slip);
    }
    let horizons = match &a.horizons {
        Some(h) => h.clone(),
        None if a.slip == 0.0 => vec![1, 3, 5, 32],
        None => vec![1, 3, 5],
    };
    if let Some(&0) = horizons.iter().find(|&&h| h == 0) {
        bail!("--horizons: every horizon must be ≥ 1 action, got 0");
    }
    if a.discounted && !(a.lambda > 0.0 && a.lambda <= 1.0) {
        bail!("--lambda: expected a value in (0, 1], got {}", a.lambda);
    }
    if !(a.tol > 0.0 && a.tol.is_finite()) {
        bail!("--tol: expected a positive gap in bits, got {}", a.tol);
    }
    if a.beam == 0 {
        bail!("--beam: expected at least 1 row");
    }
    Ok(EmpowermentConfig {
        slip: a.slip,
        horizons,
        discounted: a.discounted.then_some(Discount {
            lambda: a.lambda,
            h: a.h,
        }),
        tol_bits: a.tol,
        max_nnz: a.max_nnz,
        beam_rows: a.beam,
        policy_horizon: a.policy_horizon,
        pi_star: a.pi_star,
        ..Default::default()
    })
}

pub fn run(a: MapArgs) -> Result<()> {
    let factor = units_factor(&a.units)?;
    let cfg = config_from(&a)?;
    let map = Map::load(&a.map).with_context(|| format!("--map {}", a.map))?;
    let world = Gridworld::new(map, a.slip)?;
    let goal = match &a.goal {
        Some(g) => {
            let (r, c) = parse_cell(g, "--goal")?;
            world.require_state(r, c).context("--goal")?
        }
        None => world.central_state(),
    };
    let bar = DelayedBar::start(world.num_states(), "states", a.quiet);
    let result = empowerment::compute(&world, &cfg, Some(&bar.counter));
    bar.finish();
    let em = result?;
    print_summary(&world, &cfg, &em, &a.units, factor);
    if world.slip == 0.0 {
        compare_pi_star(&world, &cfg, &em)?;
    }
    if let Some(path) = &a.json {
        let v = to_json(&world, &cfg, &em, &a.units, factor);
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("writing --json {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &a.png {
        let img = figure(&world, &cfg, &em, goal, &a.units, factor);
        img.save(path)
            .with_context(|| format!("writing --png {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

/// The other π* reading on the same map: per-cell KL(ours ‖ other), so the
/// choice's weight is visible wherever π* is printed.
fn compare_pi_star(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    em: &EmpowermentTable,
) -> Result<()> {
    let other = match cfg.pi_star {
        PiStar::Ba => PiStar::Split,
        PiStar::Split => PiStar::Ba,
    };
    let h = cfg.policy_horizon();
    let alt = empowerment::compute(
        world,
        &EmpowermentConfig {
            horizons: vec![h],
            discounted: None,
            policy_horizon: Some(h),
            pi_star: other,
            ..cfg.clone()
        },
        None,
    )?;
    let kl: Vec<f64> = em
        .states
        .iter()
        .zip(&alt.states)
        .map(|(p, q)| {
            p.policy
                .iter()
                .zip(&q.policy)
                .filter(|(&x, _)| x > 0.0)
                .map(|(&x, &y)| x * (x / y).log2())
                .sum()
        })
        .collect();
    let mean = kl.iter().sum::<f64>() / kl.len() as f64;
    let (worst, max) = kl
        .iter()
        .enumerate()
        .fold((0, 0.0), |b, (s, &v)| if v > b.1 { (s, v) } else { b });
    let (r, c) = world.cells[worst];
    println!(
        "π* at horizon {h}: {} (other reading: {}); KL({} ‖ {}) per cell: mean {mean:.4} bits, max {max:.4} bits at ({r},{c})",
        cfg.pi_star.name(),
        other.name(),
        cfg.pi_star.name(),
        other.name()
    );
    Ok(())
}

fn stats(values: &[Interval]) -> (f64, f64, f64, f64, usize) {
    let min = values.iter().map(|i| i.value).fold(f64::INFINITY, f64::min);
    let max = values
        .iter()
        .map(|i| i.value)
        .fold(f64::NEG_INFINITY, f64::max);
    let mean = values.iter().map(|i| i.value).sum::<f64>() / values.len() as f64;
    let width = values.iter().map(|i| i.width()).sum::<f64>() / values.len() as f64;
    let inexact = values.iter().filter(|i| !i.exact).count();
    (min, max, mean, width, inexact)
}

pub fn print_summary(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    em: &EmpowermentTable,
    units: &str,
    f: f64,
) {
    println!(
        "map {} ({}x{}, {} free cells), slip {}, units {}, {} neighbourhood classes, {:.3} s",
        world.map.name,
        world.map.rows,
        world.map.cols,
        world.num_states(),
        world.slip,
        units,
        em.classes,
        em.seconds
    );
    println!(
        "{:>16} {:>10} {:>10} {:>10} {:>11} {:>12}  status",
        "horizon", "min", "max", "mean", "spread/max", "mean width"
    );
    let mut rows: Vec<(String, Vec<Interval>)> = cfg
        .horizons
        .iter()
        .map(|&k| {
            (
                format!("E_{k}"),
                em.states.iter().map(|s| s.horizons[&k].scaled(f)).collect(),
            )
        })
        .collect();
    if let Some(d) = cfg.discounted {
        rows.push((
            format!("E_λ(λ={},H={})", d.lambda, d.h),
            em.states
                .iter()
                .filter_map(|s| s.discounted.map(|i| i.scaled(f)))
                .collect(),
        ));
    }
    for (name, vals) in rows {
        let (min, max, mean, width, inexact) = stats(&vals);
        let status = if inexact == 0 {
            "exact (BA gap ≤ tol)".to_string()
        } else {
            format!("certified interval at {inexact} states")
        };
        // (max − min) / max: how far from flat (a flat map is a trivial reward).
        let spread = if max > 0.0 { (max - min) / max } else { 0.0 };
        let spread = format!("{:.2} %", 100.0 * spread);
        println!(
            "{name:>16} {min:>10.4} {max:>10.4} {mean:>10.4} {spread:>11} {width:>12.2e}  {status}"
        );
    }
}

fn iv_json(i: Interval) -> Value {
    json!({"value": i.value, "lower": i.lower, "upper": i.upper, "exact": i.exact})
}

pub fn to_json(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    em: &EmpowermentTable,
    units: &str,
    f: f64,
) -> Value {
    let d = cfg.discounted.unwrap_or_default();
    let states: Vec<Value> = em
        .states
        .iter()
        .enumerate()
        .map(|(s, st)| {
            let (r, c) = world.cells[s];
            let hz: serde_json::Map<String, Value> = st
                .horizons
                .iter()
                .map(|(k, i)| (k.to_string(), iv_json(i.scaled(f))))
                .collect();
            let mut o = json!({"cell": [r, c], "horizons": hz});
            if let Some(i) = st.discounted {
                o["discounted"] = iv_json(i.scaled(f));
            }
            o["policy"] = json!(st.policy);
            o
        })
        .collect();
    json!({
        "map": world.map.name,
        "slip": world.slip,
        "units": units,
        "lambda": d.lambda,
        "H": d.h,
        "discounted": cfg.discounted.is_some(),
        "tolerance_bits": cfg.tol_bits,
        "policy_horizon": cfg.policy_horizon(),
        "pi_star": cfg.pi_star.name(),
        "exact_keys": em.exact_keys,
        "seconds": em.seconds,
        "states": states,
    })
}

/// Paper Figure 2 layout: one heatmap per requested horizon, E_λ, and the
/// dense reward map of a goal.
pub fn figure(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    em: &EmpowermentTable,
    goal: usize,
    units: &str,
    f: f64,
) -> empower::plot::Figure {
    let grid = |vals: &[f64]| {
        let mut g = vec![None; world.map.rows * world.map.cols];
        for (s, &(r, c)) in world.cells.iter().enumerate() {
            g[r * world.map.cols + c] = Some(vals[s]);
        }
        g
    };
    let mut panels = Vec::new();
    for &k in &cfg.horizons {
        let v: Vec<f64> = em.states.iter().map(|s| s.horizons[&k].value * f).collect();
        let exact = em.states.iter().all(|s| s.horizons[&k].exact);
        panels.push(Panel {
            title: format!("E_{{{k}}}{}", if exact { "" } else { " (lower bound)" }),
            rows: world.map.rows,
            cols: world.map.cols,
            values: grid(&v),
            marker: None,
        });
    }
    if let Some(d) = em.discounted_values() {
        let v: Vec<f64> = d.iter().map(|x| x * f).collect();
        panels.push(Panel {
            title: "E_{λ}".into(),
            rows: world.map.rows,
            cols: world.map.cols,
            values: grid(&v),
            marker: None,
        });
    }
    let (gr, gc) = world.cells[goal];
    panels.push(Panel {
        title: format!("reward, goal ({gr},{gc})"),
        rows: world.map.rows,
        cols: world.map.cols,
        values: grid(&goal_reward(world, goal, GoalReward::Dense)),
        marker: Some((gr, gc)),
    });
    let disc = cfg
        .discounted
        .map(|d| format!(", λ = {}, H = {}", d.lambda, d.h))
        .unwrap_or_default();
    let title = format!(
        "empowerment of '{}', slip {}{}, {}",
        world.map.name, world.slip, disc, units
    );
    heatmap_figure(&title, &panels)
}
