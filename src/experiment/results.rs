//! Results of a sweep: one CSV row per evaluation, a per-variant summary
//! (area under the fine-tuning curve), and learning-curve PNGs.

use crate::plot::{line_chart, Series};
use crate::rl::eval::Evaluation;
use std::collections::BTreeMap;
use std::path::Path;

/// One evaluation of one fine-tuning run.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRow {
    pub variant: String,
    pub seed: u64,
    /// The fine-tuning goal [row, col]; none when goals are drawn per
    /// episode (PPO/DQN on RGB), written as empty CSV fields.
    pub goal: Option<(usize, usize)>,
    pub eval: Evaluation,
}

pub const CSV_HEADER: &str =
    "variant,seed,goal_row,goal_col,env_steps,mean_return,optimal_return,fraction_of_optimal,success_rate,episode_length";

/// A goal cell as the `goal_row,goal_col` columns (both empty without one).
pub fn goal_columns(goal: Option<(usize, usize)>) -> (String, String) {
    goal.map_or((String::new(), String::new()), |(r, c)| {
        (r.to_string(), c.to_string())
    })
}

pub fn write_csv(rows: &[EvalRow], path: &Path) -> std::io::Result<()> {
    let mut s = String::from(CSV_HEADER);
    s.push('\n');
    for r in rows {
        let (gr, gc) = goal_columns(r.goal);
        s.push_str(&format!(
            "{},{},{gr},{gc},{},{},{},{},{},{}\n",
            r.variant,
            r.seed,
            r.eval.env_steps,
            r.eval.mean_return,
            r.eval.optimal_return,
            r.eval.fraction_of_optimal,
            r.eval.success_rate,
            r.eval.episode_length
        ));
    }
    std::fs::write(path, s)
}

/// Reads a CSV written by [`write_csv`]; errors name the line.
pub fn read_csv(path: &Path) -> Result<Vec<EvalRow>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut lines = text.lines();
    if lines.next() != Some(CSV_HEADER) {
        return Err(format!(
            "{}: line 1: expected header {CSV_HEADER:?}",
            path.display()
        ));
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        let err = |what: &str| format!("{}: line {}: bad {what}", path.display(), i + 2);
        if f.len() != 10 {
            return Err(err("number of fields (expected 10)"));
        }
        let num = |k: usize, what: &str| f[k].parse::<f64>().map_err(|_| err(what));
        rows.push(EvalRow {
            variant: f[0].to_string(),
            seed: f[1].parse().map_err(|_| err("seed"))?,
            goal: match (f[2], f[3]) {
                ("", "") => None,
                (r, c) => Some((
                    r.parse().map_err(|_| err("goal_row"))?,
                    c.parse().map_err(|_| err("goal_col"))?,
                )),
            },
            eval: Evaluation {
                env_steps: f[4].parse().map_err(|_| err("env_steps"))?,
                mean_return: num(5, "mean_return")?,
                optimal_return: num(6, "optimal_return")?,
                fraction_of_optimal: num(7, "fraction_of_optimal")?,
                success_rate: num(8, "success_rate")?,
                episode_length: num(9, "episode_length")?,
            },
        });
    }
    Ok(rows)
}

/// Per variant: runs, area under the fraction-of-optimal curve (mean over
/// the evaluation points, so 1.0 = optimal from the start) ± s.e.m. over
/// runs, and the final fraction ± s.e.m.
#[derive(Debug, Clone)]
pub struct Summary {
    pub variant: String,
    pub runs: usize,
    pub auc: f64,
    pub auc_sem: f64,
    pub final_fraction: f64,
    pub final_sem: f64,
}

/// Mean and standard error of the mean (0 for fewer than two values).
pub fn mean_sem(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

type RunKey = (String, u64, Option<(usize, usize)>);

fn by_run(rows: &[EvalRow]) -> BTreeMap<RunKey, Vec<&EvalRow>> {
    let mut runs: BTreeMap<RunKey, Vec<&EvalRow>> = BTreeMap::new();
    for r in rows {
        runs.entry((r.variant.clone(), r.seed, r.goal))
            .or_default()
            .push(r);
    }
    for v in runs.values_mut() {
        v.sort_by_key(|r| r.eval.env_steps);
    }
    runs
}

/// Summaries in the order variants first appear in `order`.
pub fn summarise(rows: &[EvalRow], order: &[String]) -> Vec<Summary> {
    let runs = by_run(rows);
    order
        .iter()
        .filter_map(|name| {
            let (aucs, finals): (Vec<f64>, Vec<f64>) = runs
                .iter()
                .filter(|(k, _)| &k.0 == name)
                .map(|(_, v)| {
                    let f: Vec<f64> = v.iter().map(|r| r.eval.fraction_of_optimal).collect();
                    (
                        f.iter().sum::<f64>() / f.len() as f64,
                        *f.last().unwrap_or(&f64::NAN),
                    )
                })
                .unzip();
            if aucs.is_empty() {
                return None;
            }
            let (auc, auc_sem) = mean_sem(&aucs);
            let (fin, fin_sem) = mean_sem(&finals);
            Some(Summary {
                variant: name.clone(),
                runs: aucs.len(),
                auc,
                auc_sem,
                final_fraction: fin,
                final_sem: fin_sem,
            })
        })
        .collect()
}

/// Mean ± s.e.m. curves over runs of `value(row)`, one per variant.
pub fn curves(rows: &[EvalRow], order: &[String], value: impl Fn(&EvalRow) -> f64) -> Vec<Series> {
    order
        .iter()
        .filter_map(|name| {
            let mut at: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for r in rows.iter().filter(|r| &r.variant == name) {
                at.entry(r.eval.env_steps).or_default().push(value(r));
            }
            if at.is_empty() {
                return None;
            }
            let (mut xs, mut mean, mut sem) = (vec![], vec![], vec![]);
            for (x, v) in at {
                let (m, e) = mean_sem(&v);
                xs.push(x as f64);
                mean.push(m);
                sem.push(e);
            }
            Some(Series {
                name: name.clone(),
                xs,
                mean,
                sem,
            })
        })
        .collect()
}

/// A chart file: name, y label, and the plotted value of a row.
type Chart = (&'static str, &'static str, fn(&EvalRow) -> f64);

/// Writes evals.csv, summary.csv and curves.png into `dir`; returns the summary.
pub fn write_results(
    dir: &Path,
    title: &str,
    rows: &[EvalRow],
    order: &[String],
) -> std::io::Result<Vec<Summary>> {
    std::fs::create_dir_all(dir)?;
    write_csv(rows, &dir.join("evals.csv"))?;
    let summary = summarise(rows, order);
    let mut s = String::from(
        "variant,runs,auc_fraction_of_optimal,auc_sem,final_fraction_of_optimal,final_sem\n",
    );
    for x in &summary {
        s.push_str(&format!(
            "{},{},{},{},{},{}\n",
            x.variant, x.runs, x.auc, x.auc_sem, x.final_fraction, x.final_sem
        ));
    }
    std::fs::write(dir.join("summary.csv"), s)?;
    let charts: [Chart; 2] = [
        ("curves.png", "return / optimal", |r| {
            r.eval.fraction_of_optimal
        }),
        ("returns.png", "mean return", |r| r.eval.mean_return),
    ];
    for (file, ylabel, value) in charts {
        line_chart(
            title,
            "fine-tuning environment steps",
            ylabel,
            &curves(rows, order, value),
        )
        .save(&dir.join(file))?;
    }
    Ok(summary)
}
