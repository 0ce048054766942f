//! `empower bag compare BAG…`: several recorded runs as one learning-curve
//! figure, mean ± s.e.m. per group, and a table of AUC and final return
//! per group (printed as Markdown, written as CSV and Markdown).
//!
//! A group is a phase, or — with `--label REGEX` — the part of each run's
//! id the regex matches (its first capture group if it has one) and the
//! phase: `--label 'seed\d+'` would pool nothing, `--label '^(.*)_s\d+$'`
//! pools the seeds of each configuration.

use anyhow::{bail, Context, Result};
use empower::experiment::results::mean_sem;
use empower::experiment::Summary;
use empower::msgs::{EvalResult, Message};
use empower::plot::{line_chart, Series};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One run's evaluations of one phase: phase steps → return / optimal.
type Curve = BTreeMap<u64, f64>;

/// One group's runs.
#[derive(Debug, Default)]
struct Group {
    runs: Vec<Curve>,
}

pub fn compare(bags: &[PathBuf], label: Option<&str>, out: Option<PathBuf>) -> Result<()> {
    let re = label
        .map(regex::Regex::new)
        .transpose()
        .context("--label: not a regular expression")?;
    // Keyed by (group, bag index): a run is one bag's phase.
    let mut groups: BTreeMap<String, Group> = BTreeMap::new();
    let mut order: Vec<String> = Vec::new();
    for b in bags {
        let mut runs: BTreeMap<String, Curve> = BTreeMap::new();
        let mut run_id = None;
        super::bag_files::stream(std::slice::from_ref(b), |m| {
            if m.ros_type != EvalResult::ros_type() {
                return;
            }
            let Ok(e) = EvalResult::decode(&m.data) else {
                return;
            };
            // One bag is one run: other runs' messages are left out.
            let id = run_id.get_or_insert_with(|| e.header.run_id.clone());
            if *id != e.header.run_id || !e.fraction_of_optimal.is_finite() {
                return;
            }
            // The latest result for an evaluation point.
            runs.entry(e.phase.clone())
                .or_default()
                .insert(e.phase_env_steps, e.fraction_of_optimal);
        })?;
        let Some(id) = run_id else {
            bail!("{}: no EvalResult messages", b.display());
        };
        let prefix = match &re {
            None => None,
            Some(re) => {
                let c = re.captures(&id).with_context(|| {
                    format!(
                        "{}: run id {id:?} does not match --label {:?}",
                        b.display(),
                        re.as_str()
                    )
                })?;
                let m = c.get(1).or_else(|| c.get(0)).map_or("", |m| m.as_str());
                Some(m.to_string())
            }
        };
        for (phase, curve) in runs {
            let g = match &prefix {
                Some(p) => format!("{p} {phase}"),
                None => phase,
            };
            if !order.contains(&g) {
                order.push(g.clone());
            }
            groups.entry(g).or_default().runs.push(curve);
        }
    }
    let mut summaries = Vec::new();
    let mut series = Vec::new();
    for name in &order {
        let g = &groups[name];
        let aucs: Vec<f64> = g
            .runs
            .iter()
            .map(|c| c.values().sum::<f64>() / c.len() as f64)
            .collect();
        let finals: Vec<f64> = g
            .runs
            .iter()
            .filter_map(|c| c.values().last().copied())
            .collect();
        let (auc, auc_sem) = mean_sem(&aucs);
        let (final_fraction, final_sem) = mean_sem(&finals);
        // A group's statistics as an experiment's variant's.
        summaries.push(Summary {
            variant: name.clone(),
            runs: g.runs.len(),
            auc,
            auc_sem,
            final_fraction,
            final_sem,
        });
        // Each evaluation point: mean ± s.e.m. over the runs that have it.
        let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
        for c in &g.runs {
            for (&x, &y) in c {
                at.entry(x).or_default().push(y);
            }
        }
        let stats: Vec<(f64, (f64, f64))> =
            at.iter().map(|(&x, v)| (x as f64, mean_sem(v))).collect();
        series.push(Series {
            name: format!("{name} (n={})", g.runs.len()),
            xs: stats.iter().map(|s| s.0).collect(),
            mean: stats.iter().map(|s| s.1 .0).collect(),
            sem: stats.iter().map(|s| s.1 .1).collect(),
        });
    }
    let out = out.unwrap_or_else(|| PathBuf::from("compare.png"));
    line_chart(
        &format!("{} runs: evaluation return / optimal", bags.len()),
        "environment steps of the phase",
        "return / optimal",
        &series,
    )
    .save(&out)
    .with_context(|| format!("writing {}", out.display()))?;
    let mut csv = String::from("group,runs,auc,auc_sem,final,final_sem\n");
    let mut md = String::from(
        "| group | runs | AUC (return/optimal) | final (return/optimal) |\n|---|---|---|---|\n",
    );
    for s in &summaries {
        csv.push_str(&format!(
            "{},{},{},{},{},{}\n",
            s.variant, s.runs, s.auc, s.auc_sem, s.final_fraction, s.final_sem
        ));
        md.push_str(&format!(
            "| {} | {} | {:.3} ± {:.3} | {:.3} ± {:.3} |\n",
            s.variant, s.runs, s.auc, s.auc_sem, s.final_fraction, s.final_sem
        ));
    }
    for (ext, text) in [("csv", &csv), ("md", &md)] {
        let p = out.with_extension(ext);
        std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    print!("{md}");
    println!(
        "{} ({}, {}, {})",
        out.display(),
        out.with_extension("svg").display(),
        out.with_extension("csv").display(),
        out.with_extension("md").display()
    );
    Ok(())
}
