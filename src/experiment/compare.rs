//! Two variants' fine-tuning runs side by side, paired: a run of one is
//! held against the run of the other with the same seed and goal (the same
//! pre-training seed, the same goal's difficulty), so the difference of
//! their AUCs is free of the spread between goals. The variants may come
//! from different result folders (e.g. one reading against another); only
//! the runs both have are compared.

use super::results::{mean_sem, EvalRow};
use std::collections::BTreeMap;

/// One side of a comparison, over the paired runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Side {
    pub auc: f64,
    pub auc_sem: f64,
    pub final_fraction: f64,
    pub final_sem: f64,
}

/// `b` against `a`, run by run.
#[derive(Debug, Clone, PartialEq)]
pub struct Comparison {
    /// Runs (seed, goal) both variants have.
    pub pairs: usize,
    pub a: Side,
    pub b: Side,
    /// Mean and s.e.m. of AUC(b) − AUC(a) over the pairs.
    pub diff: f64,
    pub diff_sem: f64,
    /// Pairs in which b's AUC is above a's, and equal to it.
    pub b_ahead: usize,
    pub ties: usize,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CompareError {
    #[error("variant `{0}` has no runs (variants: {1})")]
    NoVariant(String, String),
    #[error("no run (seed, goal) is in both")]
    NoPairs,
    #[error(
        "seed {seed}, goal {goal:?}: evaluated at other steps in the two ({a} and {b} points)"
    )]
    OtherPoints {
        seed: u64,
        goal: Option<(usize, usize)>,
        a: usize,
        b: usize,
    },
}

type Run = (u64, Option<(usize, usize)>);

/// Per run of `variant`: its evaluation points (steps, fraction of optimal).
fn runs(rows: &[EvalRow], variant: &str) -> Result<BTreeMap<Run, Vec<(u64, f64)>>, CompareError> {
    let mut m: BTreeMap<Run, Vec<(u64, f64)>> = BTreeMap::new();
    for r in rows.iter().filter(|r| r.variant == variant) {
        m.entry((r.seed, r.goal))
            .or_default()
            .push((r.eval.env_steps, r.eval.fraction_of_optimal));
    }
    if m.is_empty() {
        let mut names: Vec<&str> = rows.iter().map(|r| r.variant.as_str()).collect();
        names.dedup();
        names.sort();
        names.dedup();
        return Err(CompareError::NoVariant(variant.into(), names.join(", ")));
    }
    for v in m.values_mut() {
        v.sort_by_key(|p| p.0);
    }
    Ok(m)
}

/// The AUC (mean fraction of optimal over the evaluation points) and the
/// final fraction of one run.
fn auc_final(points: &[(u64, f64)]) -> (f64, f64) {
    let auc = points.iter().map(|p| p.1).sum::<f64>() / points.len() as f64;
    (auc, points.last().map_or(f64::NAN, |p| p.1))
}

fn side(v: &[(f64, f64)]) -> Side {
    let (auc, auc_sem) = mean_sem(&v.iter().map(|x| x.0).collect::<Vec<_>>());
    let (final_fraction, final_sem) = mean_sem(&v.iter().map(|x| x.1).collect::<Vec<_>>());
    Side {
        auc,
        auc_sem,
        final_fraction,
        final_sem,
    }
}

/// Compares variant `vb` of `b` against variant `va` of `a`.
pub fn compare(
    a: &[EvalRow],
    va: &str,
    b: &[EvalRow],
    vb: &str,
) -> Result<Comparison, CompareError> {
    let (ra, rb) = (runs(a, va)?, runs(b, vb)?);
    let (mut sa, mut sb, mut diffs) = (Vec::new(), Vec::new(), Vec::new());
    for (run, pa) in &ra {
        let Some(pb) = rb.get(run) else { continue };
        let steps = |p: &[(u64, f64)]| p.iter().map(|x| x.0).collect::<Vec<_>>();
        if steps(pa) != steps(pb) {
            return Err(CompareError::OtherPoints {
                seed: run.0,
                goal: run.1,
                a: pa.len(),
                b: pb.len(),
            });
        }
        let (x, y) = (auc_final(pa), auc_final(pb));
        diffs.push(y.0 - x.0);
        sa.push(x);
        sb.push(y);
    }
    if diffs.is_empty() {
        return Err(CompareError::NoPairs);
    }
    let (diff, diff_sem) = mean_sem(&diffs);
    Ok(Comparison {
        pairs: diffs.len(),
        a: side(&sa),
        b: side(&sb),
        diff,
        diff_sem,
        b_ahead: diffs.iter().filter(|d| **d > 0.0).count(),
        ties: diffs.iter().filter(|d| **d == 0.0).count(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::eval::Evaluation;

    fn row(variant: &str, seed: u64, goal: (usize, usize), steps: u64, f: f64) -> EvalRow {
        EvalRow {
            variant: variant.into(),
            seed,
            goal: Some(goal),
            eval: Evaluation {
                env_steps: steps,
                mean_return: f,
                optimal_return: 1.0,
                fraction_of_optimal: f,
                success_rate: f64::NAN,
                episode_length: 0.0,
            },
        }
    }

    #[test]
    fn runs_are_paired_by_seed_and_goal() {
        // a: run (0,[1,1]) AUC 0.5 final 0.75; run (1,[1,1]) AUC 0.25.
        // b: run (0,[1,1]) AUC 0.75 final 1; run (1,[1,1]) AUC 0.25; and a
        // run a lacks, which is left out.
        let a = [
            row("x", 0, (1, 1), 0, 0.25),
            row("x", 0, (1, 1), 10, 0.75),
            row("x", 1, (1, 1), 0, 0.25),
            row("x", 1, (1, 1), 10, 0.25),
            row("other", 0, (1, 1), 0, 0.0),
        ];
        let b = [
            row("y", 1, (1, 1), 10, 0.25),
            row("y", 0, (1, 1), 0, 0.5),
            row("y", 0, (1, 1), 10, 1.0),
            row("y", 1, (1, 1), 0, 0.25),
            row("y", 2, (3, 4), 0, 1.0),
            row("y", 2, (3, 4), 10, 1.0),
        ];
        let c = compare(&a, "x", &b, "y").unwrap();
        assert_eq!(c.pairs, 2);
        assert_eq!((c.a.auc, c.b.auc), (0.375, 0.5));
        assert_eq!((c.a.final_fraction, c.b.final_fraction), (0.5, 0.625));
        // Differences 0.25 and 0: mean 0.125, s.e.m. sd/√2 = 0.125.
        assert_eq!((c.diff, c.diff_sem), (0.125, 0.125));
        assert_eq!((c.b_ahead, c.ties), (1, 1));
    }

    #[test]
    fn what_cannot_be_paired_is_named() {
        let a = [row("x", 0, (1, 1), 0, 0.5), row("x", 0, (1, 1), 10, 0.5)];
        let b = [row("y", 0, (1, 1), 0, 0.5)];
        assert!(matches!(
            compare(&a, "x", &b, "y"),
            Err(CompareError::OtherPoints {
                seed: 0,
                a: 2,
                b: 1,
                ..
            })
        ));
        assert_eq!(
            compare(&a, "z", &b, "y"),
            Err(CompareError::NoVariant("z".into(), "x".into()))
        );
        let c = [row("y", 5, (1, 1), 0, 0.5)];
        assert_eq!(compare(&a, "x", &c, "y"), Err(CompareError::NoPairs));
    }
}
