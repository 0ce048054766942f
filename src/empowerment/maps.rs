//! Empowerment over a whole map: every requested horizon, E_λ, π*, with
//! exact sharing across symmetric neighbourhoods and certified intervals
//! where a horizon's channel exceeds the memory budget.

use super::blahut_arimoto::{capacity, BaOptions, Channel};
use super::channel::{exact_fits, exact_weights, extend, Level, LocalWorld, Mass};
use super::deterministic;
use super::symmetry::{bounded_bfs, classes, Transform};
use crate::gridworld::{Gridworld, ACTIONS, NUM_ACTIONS};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// Errors in an empowerment request.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EmpowermentError {
    #[error("horizon must be ≥ 1 action, got {0}")]
    BadHorizon(usize),
    #[error("lambda must be in (0, 1], got {0}")]
    BadLambda(f64),
    #[error("tolerance must be a positive number of bits, got {0}")]
    BadTolerance(f64),
    #[error("nothing to compute: give at least one horizon or the discounted sum")]
    Nothing,
}

/// Discounted empowerment E_λ = Σ_{k=0..H} λ^k E_{k+1}.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Discount {
    /// λ (paper: 0.95).
    pub lambda: f64,
    /// H (paper: 32): horizons 1..=H+1 enter the sum.
    pub h: usize,
}

impl Default for Discount {
    fn default() -> Self {
        Discount {
            lambda: 0.95,
            h: 32,
        }
    }
}

/// What to compute and how hard to try.
#[derive(Debug, Clone)]
pub struct EmpowermentConfig {
    /// Slip probability p (0 = deterministic).
    pub slip: f64,
    /// n-step horizons to report.
    pub horizons: Vec<usize>,
    /// Discounted empowerment, if wanted.
    pub discounted: Option<Discount>,
    /// Certified BA gap, bits (default 1e-4).
    pub tol_bits: f64,
    /// Memory budget: max stored nonzeros of one level's distinct rows per
    /// neighbourhood; beyond it, a horizon gets a certified interval.
    pub max_nnz: usize,
    /// Rows kept (by BA mass) when extending past the budget.
    pub beam_rows: usize,
    /// BA gap for the lower-bound channels in beam mode, bits.
    pub beam_tol_bits: f64,
    /// Horizon whose π* is reported (default: largest requested horizon,
    /// else H + 1).
    pub policy_horizon: Option<usize>,
    /// Compute π* (deterministic worlds can skip it to save time; the
    /// stochastic path gets it from BA for free).
    pub policy: bool,
    /// Which π* a deterministic world reports (stochastic worlds: always
    /// BA's).
    pub pi_star: PiStar,
}

/// π* on a deterministic map, where the capacity-achieving input is not
/// unique (SPEC §1.3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PiStar {
    /// Blahut–Arimoto's output from the uniform input: each first action
    /// weighted by the sequences through it (the paper's "output of the
    /// Blahut-Arimoto algorithm").
    #[default]
    Ba,
    /// Each endpoint's mass split evenly over the first actions that can
    /// still reach it (a shortcut; kept to measure the difference).
    Split,
}

impl PiStar {
    pub fn name(self) -> &'static str {
        match self {
            PiStar::Ba => "ba",
            PiStar::Split => "split",
        }
    }
}

impl Default for EmpowermentConfig {
    fn default() -> Self {
        EmpowermentConfig {
            slip: 0.0,
            horizons: vec![1, 3, 5, 32],
            discounted: Some(Discount::default()),
            tol_bits: 1e-4,
            max_nnz: 300_000,
            beam_rows: 64,
            beam_tol_bits: 1e-2,
            policy_horizon: None,
            policy: true,
            pi_star: PiStar::Ba,
        }
    }
}

impl EmpowermentConfig {
    pub fn validate(&self) -> Result<(), EmpowermentError> {
        if let Some(&h) = self.horizons.iter().find(|&&h| h == 0) {
            return Err(EmpowermentError::BadHorizon(h));
        }
        if let Some(d) = self.discounted {
            if !(d.lambda > 0.0 && d.lambda <= 1.0) {
                return Err(EmpowermentError::BadLambda(d.lambda));
            }
        }
        if !(self.tol_bits > 0.0 && self.tol_bits.is_finite()) {
            return Err(EmpowermentError::BadTolerance(self.tol_bits));
        }
        if self.horizons.is_empty() && self.discounted.is_none() {
            return Err(EmpowermentError::Nothing);
        }
        Ok(())
    }

    /// Every horizon that has to be computed (requested ∪ 1..=H+1).
    pub fn all_horizons(&self) -> Vec<usize> {
        let mut hs = self.horizons.clone();
        if let Some(d) = self.discounted {
            hs.extend(1..=d.h + 1);
        }
        hs.sort_unstable();
        hs.dedup();
        hs
    }

    pub fn policy_horizon(&self) -> usize {
        self.policy_horizon.unwrap_or_else(|| {
            self.horizons
                .iter()
                .copied()
                .max()
                .unwrap_or_else(|| self.discounted.map_or(1, |d| d.h + 1))
        })
    }
}

/// A value with certified bounds (bits). `lower == upper == value` when exact
/// to the BA tolerance; otherwise `value` is the certified lower bound.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    pub value: f64,
    pub lower: f64,
    pub upper: f64,
    /// True when the channel was complete (bounds are BA's, within tol).
    pub exact: bool,
}

impl Interval {
    pub fn exact(v: f64) -> Interval {
        Interval {
            value: v,
            lower: v,
            upper: v,
            exact: true,
        }
    }
    pub fn width(&self) -> f64 {
        self.upper - self.lower
    }
    pub fn scaled(&self, f: f64) -> Interval {
        Interval {
            value: self.value * f,
            lower: self.lower * f,
            upper: self.upper * f,
            exact: self.exact,
        }
    }
}

/// Per-state results.
#[derive(Debug, Clone)]
pub struct StateResult {
    /// Every computed horizon → interval (bits).
    pub horizons: BTreeMap<usize, Interval>,
    pub discounted: Option<Interval>,
    /// π*(a|s) over [up, down, left, right, stay] at the policy horizon.
    pub policy: [f64; NUM_ACTIONS],
}

/// Per-horizon statistics over the map.
#[derive(Debug, Clone, Default, Serialize)]
pub struct HorizonStats {
    pub horizon: usize,
    /// 5^n open-loop action sequences.
    pub sequences: f64,
    /// Distinct rows summed over neighbourhood classes with a complete channel.
    pub rows_total: usize,
    pub rows_max: usize,
    /// Classes whose channel was complete / bounded by an interval.
    pub classes_exact: usize,
    pub classes_interval: usize,
    pub ba_iterations_total: usize,
    pub ba_iterations_max: usize,
}

/// The result for a whole map.
#[derive(Debug, Clone)]
pub struct EmpowermentTable {
    pub states: Vec<StateResult>,
    pub stats: Vec<HorizonStats>,
    /// Number of distinct canonical neighbourhoods computed.
    pub classes: usize,
    pub seconds: f64,
    /// Whether u128-exact row merging was used (else quantised f64).
    pub exact_keys: bool,
}

impl EmpowermentTable {
    /// Values of one horizon (bits), by state.
    pub fn horizon_values(&self, n: usize) -> Option<Vec<f64>> {
        self.states
            .iter()
            .map(|s| s.horizons.get(&n).map(|i| i.value))
            .collect()
    }
    pub fn discounted_values(&self) -> Option<Vec<f64>> {
        self.states
            .iter()
            .map(|s| s.discounted.map(|i| i.value))
            .collect()
    }
}

/// Per-class output in the canonical frame.
struct ClassOut {
    levels: BTreeMap<usize, (Interval, Option<usize>, usize)>,
    policy: [f64; NUM_ACTIONS],
}

/// Computes the map. `progress` (if given) counts states done.
pub fn compute(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    progress: Option<&AtomicUsize>,
) -> Result<EmpowermentTable, EmpowermentError> {
    cfg.validate()?;
    let start = Instant::now();
    let hs = cfg.all_horizons();
    let k_max = *hs.last().unwrap();
    let pol_h = cfg.policy_horizon();
    let n = world.num_states();
    let mut map = if world.slip == 0.0 {
        let dist = deterministic::all_distances(world);
        let states: Vec<StateResult> = (0..n)
            .into_par_iter()
            .map(|s| {
                // Distances never exceed the number of states, so the ball
                // stops growing there; long horizons reuse the last size.
                let cap = k_max.min(n);
                let balls = deterministic::ball_sizes(&dist, s, cap);
                let horizons = hs
                    .iter()
                    .map(|&k| (k, Interval::exact((balls[k.min(cap)] as f64).log2())))
                    .collect();
                let r = StateResult {
                    horizons,
                    discounted: None,
                    policy: match (cfg.policy, cfg.pi_star) {
                        (true, PiStar::Ba) => deterministic::policy_ba(world, &dist, s, pol_h),
                        (true, PiStar::Split) => {
                            deterministic::policy_split(world, &dist, s, pol_h)
                        }
                        (false, _) => [0.2; NUM_ACTIONS],
                    },
                };
                if let Some(p) = progress {
                    p.fetch_add(1, Ordering::Relaxed);
                }
                r
            })
            .collect();
        let stats = hs
            .iter()
            .map(|&k| HorizonStats {
                horizon: k,
                sequences: 5f64.powi(k as i32),
                classes_exact: n,
                ..Default::default()
            })
            .collect();
        EmpowermentTable {
            states,
            stats,
            classes: n,
            seconds: 0.0,
            exact_keys: true,
        }
    } else {
        stochastic(world, cfg, &hs, pol_h, progress)
    };
    if let Some(d) = cfg.discounted {
        for s in &mut map.states {
            let mut acc = Interval::exact(0.0);
            let mut w = 1.0;
            for k in 1..=d.h + 1 {
                let i = s.horizons[&k];
                acc.value += w * i.value;
                acc.lower += w * i.lower;
                acc.upper += w * i.upper;
                acc.exact &= i.exact;
                w *= d.lambda;
            }
            s.discounted = Some(acc);
        }
    }
    map.seconds = start.elapsed().as_secs_f64();
    Ok(map)
}

fn stochastic(
    world: &Gridworld,
    cfg: &EmpowermentConfig,
    hs: &[usize],
    pol_h: usize,
    progress: Option<&AtomicUsize>,
) -> EmpowermentTable {
    let k_max = *hs.iter().chain(std::iter::once(&pol_h)).max().unwrap();
    let groups = classes(world, k_max as u32);
    // One-step capacities of every state, for the chain upper bound.
    let c1: Vec<f64> = (0..world.num_states())
        .into_par_iter()
        .map(|s| {
            let rows: Vec<Vec<(u32, f64)>> = ACTIONS
                .iter()
                .map(|&a| {
                    world
                        .kernel(s, a)
                        .into_iter()
                        .map(|(t, p)| (t as u32, p))
                        .collect()
                })
                .collect();
            let mut ch = Channel::new(world.num_states());
            for r in rows {
                ch.push_row(r);
            }
            capacity(
                &ch,
                &BaOptions {
                    tol_bits: 1e-9,
                    max_iter: 100_000,
                },
            )
            .upper
        })
        .collect();
    // c[y] = max over moves a and cells z of P(y | z, a): no open-loop
    // sequence whose last non-`stay` action is a move lands on y ≠ s with
    // higher probability (Σ_z P(S_{k-1}=z) P(y|z,a) ≤ max_z P(y|z,a)), so
    // C ≤ log2 Σ_y max_x W_x(y) ≤ log2(1 + Σ_{y≠s} c[y]).
    let mut c_last = vec![0.0f64; world.num_states()];
    for z in 0..world.num_states() {
        for &a in &ACTIONS[..4] {
            for (y, p) in world.kernel(z, a) {
                c_last[y] = c_last[y].max(p);
            }
        }
    }
    let rational = world.rational_slip().filter(|r| exact_fits(r.denom, k_max));
    let mut order: Vec<usize> = (0..groups.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(groups[i].0.cells.len()));
    let outs: Vec<(usize, ClassOut)> = order
        .par_iter()
        .map(|&gi| {
            let (nb, members) = &groups[gi];
            let lw = LocalWorld::new(nb);
            let rep = members[0].0;
            let near = bounded_bfs(world, rep, k_max as u32);
            let mut max_c1 = vec![0.0f64; k_max + 1];
            for &(t, d) in &near {
                for m in max_c1.iter_mut().skip(d as usize) {
                    *m = m.max(c1[t]);
                }
            }
            // Upper bound from the output support, sharpened by the
            // max-row-sum bound: log2(1 + Σ_{y≠s, d(y)≤k} c[y]) ≤ log2|ball_k|.
            let mut log_support = vec![0.0f64; k_max + 1];
            let mut mass = vec![1.0f64; k_max + 1];
            for &(t, d) in &near {
                if t != rep {
                    for m in mass.iter_mut().skip(d as usize) {
                        *m += c_last[t];
                    }
                }
            }
            for (l, m) in log_support.iter_mut().zip(&mass) {
                *l = m.log2();
            }
            let ctx = ClassCtx {
                lw: &lw,
                cfg,
                hs,
                pol_h,
                k_max,
                log_support: &log_support,
                max_c1: &max_c1,
            };
            let out = match rational {
                Some(r) => {
                    let (i, s, one, d) = exact_weights(r);
                    run_class::<u128>(&ctx, lw.kernel(i, s, one), d)
                }
                None => {
                    let p = world.slip;
                    run_class::<f64>(&ctx, lw.kernel(1.0 - p, p / 2.0, 1.0), 1.0)
                }
            };
            if let Some(p) = progress {
                p.fetch_add(members.len(), Ordering::Relaxed);
            }
            (gi, out)
        })
        .collect();
    let mut states: Vec<Option<StateResult>> = vec![None; world.num_states()];
    let mut stats: BTreeMap<usize, HorizonStats> = hs
        .iter()
        .map(|&k| {
            (
                k,
                HorizonStats {
                    horizon: k,
                    sequences: 5f64.powi(k as i32),
                    ..Default::default()
                },
            )
        })
        .collect();
    for (gi, out) in &outs {
        for (&k, &(iv, rows, iters)) in &out.levels {
            if let Some(st) = stats.get_mut(&k) {
                if let Some(r) = rows {
                    st.rows_total += r;
                    st.rows_max = st.rows_max.max(r);
                }
                if iv.exact {
                    st.classes_exact += 1;
                } else {
                    st.classes_interval += 1;
                }
                st.ba_iterations_total += iters;
                st.ba_iterations_max = st.ba_iterations_max.max(iters);
            }
        }
        for &(s, t) in &groups[*gi].1 {
            states[s] = Some(StateResult {
                horizons: hs.iter().map(|k| (*k, out.levels[k].0)).collect(),
                discounted: None,
                policy: map_policy(&out.policy, t),
            });
        }
    }
    EmpowermentTable {
        states: states
            .into_iter()
            .map(|s| s.expect("every state is in a class"))
            .collect(),
        stats: stats.into_values().collect(),
        classes: groups.len(),
        seconds: 0.0,
        exact_keys: rational.is_some(),
    }
}

/// Maps a canonical-frame policy back to a member's frame.
fn map_policy(p: &[f64; NUM_ACTIONS], t: Transform) -> [f64; NUM_ACTIONS] {
    let inv = t.inverse();
    let mut out = [0.0; NUM_ACTIONS];
    for a in ACTIONS {
        out[inv.map_action(a) as usize] = p[a as usize];
    }
    out
}

struct ClassCtx<'a> {
    lw: &'a LocalWorld,
    cfg: &'a EmpowermentConfig,
    hs: &'a [usize],
    pol_h: usize,
    k_max: usize,
    /// Per horizon, a certified upper bound from the reachable outputs.
    log_support: &'a [f64],
    max_c1: &'a [f64],
}

fn run_class<M: Mass>(
    ctx: &ClassCtx,
    kernel: Vec<[Vec<(u16, M)>; NUM_ACTIONS]>,
    denom: f64,
) -> ClassOut {
    let cfg = ctx.cfg;
    let exact_opts = BaOptions {
        tol_bits: cfg.tol_bits,
        ..Default::default()
    };
    let beam_opts = BaOptions {
        tol_bits: cfg.beam_tol_bits.max(cfg.tol_bits),
        max_iter: 300,
    };
    let mut level = Level::<M>::initial(ctx.lw.origin);
    let mut input: Option<Vec<f64>> = None; // BA input over `level`, if run
    let (mut lower_prev, mut upper_prev) = (0.0f64, 0.0f64);
    let mut out = ClassOut {
        levels: BTreeMap::new(),
        policy: [0.0, 0.0, 0.0, 0.0, 1.0],
    };
    for k in 1..=ctx.k_max {
        let full = if level.complete {
            extend(&level, None, &kernel, denom, cfg.max_nnz)
        } else {
            None
        };
        let next = match full {
            Some(l) => l,
            None => {
                let p = input
                    .take()
                    .unwrap_or_else(|| capacity(&level.to_channel(ctx.lw.len()), &beam_opts).input);
                let mut idx: Vec<usize> = (0..level.num_rows()).collect();
                idx.sort_by(|&a, &b| p[b].total_cmp(&p[a]));
                idx.truncate(cfg.beam_rows.max(1));
                extend(&level, Some(&idx), &kernel, denom, usize::MAX).expect("no limit")
            }
        };
        level = next;
        let wanted = ctx.hs.binary_search(&k).is_ok() || k == ctx.pol_h;
        let log_ball = ctx.log_support[k];
        let (iv, rows, iters) = if level.complete {
            if wanted {
                let res = capacity(&level.to_channel(ctx.lw.len()), &exact_opts);
                if k == ctx.pol_h {
                    out.policy = level.first_action_marginal(&res.input);
                }
                let iv = Interval {
                    value: res.value,
                    lower: res.lower,
                    upper: res.upper,
                    exact: true,
                };
                input = Some(res.input);
                (iv, Some(level.num_rows()), res.iterations)
            } else {
                input = None;
                let up = log_ball.min((level.num_rows() as f64).log2());
                (
                    Interval {
                        value: lower_prev,
                        lower: lower_prev,
                        upper: up,
                        exact: false,
                    },
                    Some(level.num_rows()),
                    0,
                )
            }
        } else {
            let res = capacity(&level.to_channel(ctx.lw.len()), &beam_opts);
            if k == ctx.pol_h {
                out.policy = level.first_action_marginal(&res.input);
            }
            let lower = res.lower.max(lower_prev);
            let upper = log_ball.min(upper_prev + ctx.max_c1[k - 1]).max(lower);
            input = Some(res.input);
            (
                Interval {
                    value: lower,
                    lower,
                    upper,
                    exact: false,
                },
                None,
                res.iterations,
            )
        };
        lower_prev = lower_prev.max(iv.lower);
        upper_prev = iv.upper;
        out.levels.insert(k, (iv, rows, iters));
    }
    out
}
