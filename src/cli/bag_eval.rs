//! `empower bag eval BAG [--goal R,C] [--map M] [--slip P]`: the recorded
//! weights evaluated again elsewhere; a curve per phase (PNG and SVG), the
//! rows as CSV, and per phase the first, best and last result printed.

use anyhow::{Context, Result};
use empower::bag::eval::{reevaluate, EvalRow, Transfer};
use empower::plot::{line_chart, Series};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

pub fn eval(bag: &Path, params: Option<&Path>, t: &Transfer, out: Option<PathBuf>) -> Result<()> {
    let files = super::bag_files::files(bag)?;
    let tty = std::io::stderr().is_terminal();
    let mut n = 0usize;
    let (setting, rows) = reevaluate(&files, params, t, |r| {
        n += 1;
        // Progress: one line, rewritten (a bag holds hundreds of versions).
        if tty {
            eprint!(
                "\revaluated {n} weights ({} v{})   ",
                r.phase, r.policy_version
            );
        }
    })
    .with_context(|| format!("re-evaluating {}", bag.display()))?;
    if tty && n > 0 {
        eprintln!();
    }
    if rows.is_empty() {
        anyhow::bail!(
            "{}: no recorded weights of the run to evaluate",
            bag.display()
        );
    }
    let out = out.unwrap_or_else(|| {
        if bag.is_dir() {
            bag.join("eval.png")
        } else {
            bag.with_extension("eval.png")
        }
    });
    let [gr, gc] = setting.goal;
    let mut csv = String::from("phase,policy_version,env_steps,phase_env_steps,map,slip,goal_row,goal_col,episodes,mean_return,optimal_return,fraction_of_optimal,success_rate,episode_length\n");
    let mut by: BTreeMap<&str, Vec<&EvalRow>> = BTreeMap::new();
    for r in &rows {
        let e = &r.result;
        csv.push_str(&format!(
            "{},{},{},{},{},{},{gr},{gc},{},{},{},{},{},{}\n",
            r.phase,
            r.policy_version,
            r.env_steps,
            r.phase_env_steps,
            setting.map,
            setting.slip,
            setting.episodes,
            e.mean_return,
            e.optimal_return,
            e.fraction_of_optimal,
            e.success_rate,
            e.episode_length
        ));
        by.entry(&r.phase).or_default().push(r);
    }
    let csv_path = out.with_extension("csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("writing {}", csv_path.display()))?;
    let mut series = Vec::new();
    println!(
        "{} weights on map {}, slip {}, goal [{gr}, {gc}], {} episodes each:",
        rows.len(),
        setting.map,
        setting.slip,
        setting.episodes
    );
    println!("| phase | weights | first | best | last |");
    println!("|---|---|---|---|---|");
    for (phase, mut v) in by {
        v.sort_by_key(|r| (r.phase_env_steps, r.policy_version));
        let f = |r: &EvalRow| r.result.fraction_of_optimal;
        let best = v.iter().map(|r| f(r)).fold(f64::NEG_INFINITY, f64::max);
        println!(
            "| {phase} | {} | {:.3} | {best:.3} | {:.3} |",
            v.len(),
            f(v[0]),
            f(v[v.len() - 1])
        );
        series.push(Series {
            name: phase.to_string(),
            xs: v.iter().map(|r| r.phase_env_steps as f64).collect(),
            mean: v.iter().map(|r| f(r)).collect(),
            sem: vec![0.0; v.len()],
        });
    }
    line_chart(
        &format!(
            "recorded weights on {} (slip {}), goal [{gr}, {gc}]",
            setting.map, setting.slip
        ),
        "environment steps of the phase",
        "return / optimal",
        &series,
    )
    .save(&out)?;
    println!("{} ({})", out.display(), csv_path.display());
    Ok(())
}
