//! Channel capacity by an accelerated Blahut–Arimoto iteration that stops on
//! Blahut's certified bounds.
//!
//! For an input distribution p with output q = pW and D_x = KL(W_x ‖ q):
//! `L = log Σ_x p_x e^{D_x} ≤ C ≤ U = max_x D_x`. We stop when U − L ≤ tol.
//! The update is the over-relaxed (natural-gradient, Matz & Duhamel 2004)
//! step p'_x ∝ p_x e^{μ D_x}; μ = 1 is plain BA (monotone), larger μ is tried
//! and kept while the mutual information keeps increasing.
//! Inputs whose mass has collapsed are set aside to save work; the final
//! upper bound is always taken over *all* inputs, and set-aside inputs that
//! would break the gap are brought back, so the bounds stay certified.

use std::f64::consts::LN_2;

/// A discrete memoryless channel as sparse rows (CSR): row x is W(·|x).
#[derive(Debug, Clone, Default)]
pub struct Channel {
    pub num_outputs: usize,
    /// Row x spans `offsets[x]..offsets[x+1]` of `cols`/`probs`.
    pub offsets: Vec<usize>,
    pub cols: Vec<u32>,
    pub probs: Vec<f64>,
}

impl Channel {
    pub fn new(num_outputs: usize) -> Channel {
        Channel {
            num_outputs,
            offsets: vec![0],
            cols: Vec::new(),
            probs: Vec::new(),
        }
    }

    /// From a dense row-stochastic matrix (tests, small channels).
    pub fn from_dense(rows: &[Vec<f64>]) -> Channel {
        let mut ch = Channel::new(rows.first().map_or(0, |r| r.len()));
        for r in rows {
            ch.push_row(
                r.iter()
                    .enumerate()
                    .filter(|(_, &p)| p > 0.0)
                    .map(|(j, &p)| (j as u32, p)),
            );
        }
        ch
    }

    pub fn push_row(&mut self, entries: impl IntoIterator<Item = (u32, f64)>) {
        for (j, p) in entries {
            self.cols.push(j);
            self.probs.push(p);
        }
        self.offsets.push(self.cols.len());
    }

    pub fn num_inputs(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn nnz(&self) -> usize {
        self.cols.len()
    }

    fn row(&self, x: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.offsets[x], self.offsets[x + 1]);
        (&self.cols[a..b], &self.probs[a..b])
    }
}

/// Stopping rule and limits.
#[derive(Debug, Clone, Copy)]
pub struct BaOptions {
    /// Certified gap U − L to reach, in bits (default 1e-4).
    pub tol_bits: f64,
    /// Safety cap on iterations; if reached, the bounds are still valid.
    pub max_iter: usize,
}

impl Default for BaOptions {
    fn default() -> Self {
        BaOptions {
            tol_bits: 1e-4,
            max_iter: 100_000,
        }
    }
}

/// Result of a capacity computation; values in bits.
#[derive(Debug, Clone)]
pub struct BaResult {
    /// The certified lower bound L (within `upper - lower` of C).
    pub value: f64,
    pub lower: f64,
    pub upper: f64,
    pub iterations: usize,
    /// Input distribution reaching `value` (capacity-achieving up to the gap).
    pub input: Vec<f64>,
}

/// Computes D_x = Σ_y W log(W/q) for the listed inputs, given log q.
fn divergences(ch: &Channel, neg_h: &[f64], log_q: &[f64], xs: &[u32], d: &mut [f64]) {
    for &x in xs {
        let (cols, probs) = ch.row(x as usize);
        let mut cross = 0.0;
        for (j, p) in cols.iter().zip(probs) {
            cross += p * log_q[*j as usize];
        }
        d[x as usize] = neg_h[x as usize] - cross;
    }
}

fn output_log(ch: &Channel, p: &[f64], xs: &[u32], q: &mut [f64], log_q: &mut [f64]) {
    q.iter_mut().for_each(|v| *v = 0.0);
    for &x in xs {
        let px = p[x as usize];
        let (cols, probs) = ch.row(x as usize);
        for (j, w) in cols.iter().zip(probs) {
            q[*j as usize] += px * w;
        }
    }
    for (lq, &v) in log_q.iter_mut().zip(q.iter()) {
        // Outputs with q = 0 are only hit by rows with p = 0; a huge finite
        // value keeps D of such rows large (as it truly is) without NaNs.
        *lq = if v > 0.0 { v.ln() } else { -745.0 };
    }
}

/// Gap at which BA hands over to the Newton polish (nats).
const POLISH_GAP: f64 = 1e-3;

/// Capacity of `ch` (bits) with certified bounds, from the uniform input.
pub fn capacity(ch: &Channel, opts: &BaOptions) -> BaResult {
    let n = ch.num_inputs();
    if n == 0 {
        return BaResult {
            value: 0.0,
            lower: 0.0,
            upper: 0.0,
            iterations: 0,
            input: vec![],
        };
    }
    let tol = opts.tol_bits.max(1e-13) * LN_2;
    let neg_h: Vec<f64> = (0..n)
        .map(|x| {
            let (_, probs) = ch.row(x);
            probs.iter().filter(|&&w| w > 0.0).map(|w| w * w.ln()).sum()
        })
        .collect();
    let mut p = vec![1.0 / n as f64; n];
    let mut iterations = 0;
    let (mut lower, mut upper) = iterate(
        ch,
        &neg_h,
        &mut p,
        tol.max(POLISH_GAP),
        opts.max_iter,
        &mut iterations,
    );
    // Newton polish on the support, kept only when it narrows the gap; if it
    // fails, BA runs on for a while (sharpening the support) and it is
    // tried again.
    let mut stride = 50;
    while upper - lower > tol && iterations < opts.max_iter {
        let saved = p.clone();
        let mut improved = false;
        for thresh in [1e-3, 1e-6, -1.0] {
            newton_polish(ch, &neg_h, &mut p, thresh);
            let budget = (iterations + 3).min(opts.max_iter);
            let (l, u) = iterate(ch, &neg_h, &mut p, tol, budget, &mut iterations);
            if u - l < 0.5 * (upper - lower) {
                lower = lower.max(l);
                upper = u;
                improved = true;
                break;
            }
            p.clone_from(&saved);
        }
        if !improved && upper - lower > tol {
            let budget = (iterations + stride).min(opts.max_iter);
            let (l, u) = iterate(ch, &neg_h, &mut p, tol, budget, &mut iterations);
            lower = lower.max(l);
            upper = u;
            stride = (stride * 2).min(5000);
        }
    }
    let lower = lower.min(upper);
    BaResult {
        value: lower / LN_2,
        lower: lower / LN_2,
        upper: upper / LN_2,
        iterations,
        input: p,
    }
}

/// Accelerated BA from `p` until the certified gap is ≤ `gap` or the
/// iteration count reaches `max_iter`; returns (L, U) in nats, with U taken
/// over all rows for the final p.
fn iterate(
    ch: &Channel,
    neg_h: &[f64],
    p: &mut Vec<f64>,
    gap: f64,
    max_iter: usize,
    iterations: &mut usize,
) -> (f64, f64) {
    let n = ch.num_inputs();
    let all: Vec<u32> = (0..n as u32).collect();
    let mut active: Vec<u32> = all
        .iter()
        .copied()
        .filter(|&x| p[x as usize] > 0.0)
        .collect();
    if active.is_empty() {
        p.iter_mut().for_each(|v| *v = 1.0 / n as f64);
        active = all.clone();
    }
    let mut q = vec![0.0; ch.num_outputs];
    let mut log_q = vec![0.0; ch.num_outputs];
    let mut d = vec![0.0; n];
    let mut p_new = vec![0.0; n];
    let mut d_new = vec![0.0; n];
    let info = |p: &[f64], d: &[f64], xs: &[u32]| {
        xs.iter()
            .map(|&x| p[x as usize] * d[x as usize])
            .sum::<f64>()
    };

    output_log(ch, p, &active, &mut q, &mut log_q);
    divergences(ch, neg_h, &log_q, &active, &mut d);
    let mut i_cur = info(p, &d, &active);
    let mut mu = 1.0f64;
    let mut best_lower = f64::NEG_INFINITY;
    loop {
        // Bounds for the current p over the active set.
        let u_act = active
            .iter()
            .map(|&x| d[x as usize])
            .fold(f64::NEG_INFINITY, f64::max);
        let lse = active
            .iter()
            .map(|&x| p[x as usize] * (d[x as usize] - u_act).exp())
            .sum::<f64>()
            .ln()
            + u_act;
        best_lower = best_lower.max(lse).max(i_cur);
        if u_act - best_lower <= gap || *iterations >= max_iter {
            // Certify over every input, including those set aside.
            if active.len() < n {
                let mut mark = vec![false; n];
                active.iter().for_each(|&x| mark[x as usize] = true);
                let inactive: Vec<u32> =
                    all.iter().copied().filter(|&x| !mark[x as usize]).collect();
                divergences(ch, neg_h, &log_q, &inactive, &mut d);
                let back: Vec<u32> = inactive
                    .iter()
                    .copied()
                    .filter(|&x| d[x as usize] > best_lower + gap)
                    .collect();
                if !back.is_empty() && *iterations < max_iter {
                    for &x in &back {
                        p[x as usize] = 1e-9;
                    }
                    let s: f64 = p.iter().sum();
                    p.iter_mut().for_each(|v| *v /= s);
                    active = all
                        .iter()
                        .copied()
                        .filter(|&x| p[x as usize] > 0.0)
                        .collect();
                    output_log(ch, p, &active, &mut q, &mut log_q);
                    divergences(ch, neg_h, &log_q, &active, &mut d);
                    i_cur = info(p, &d, &active);
                    mu = 1.0;
                    continue;
                }
            }
            let upper = d.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            return (best_lower.min(upper), upper);
        }
        *iterations += 1;
        // Over-relaxed step with adaptive μ.
        loop {
            let mut s = 0.0;
            for &x in &active {
                let v = p[x as usize] * (mu * (d[x as usize] - u_act)).exp();
                p_new[x as usize] = v;
                s += v;
            }
            for &x in &active {
                p_new[x as usize] /= s;
            }
            output_log(ch, &p_new, &active, &mut q, &mut log_q);
            divergences(ch, neg_h, &log_q, &active, &mut d_new);
            let i_new = info(&p_new, &d_new, &active);
            if i_new >= i_cur || mu <= 1.0 {
                std::mem::swap(p, &mut p_new);
                std::mem::swap(&mut d, &mut d_new);
                i_cur = i_new;
                mu = (mu * 1.5).min(256.0);
                break;
            }
            mu = (mu * 0.5).max(1.0);
        }
        // Set aside inputs whose mass has collapsed.
        if (*iterations).is_multiple_of(8) && active.len() > 1 {
            let thresh = 1e-14;
            let before = active.len();
            active.retain(|&x| p[x as usize] > thresh);
            if active.len() < before {
                for v in p.iter_mut() {
                    if *v <= thresh {
                        *v = 0.0;
                    }
                }
                let s: f64 = active.iter().map(|&x| p[x as usize]).sum();
                active.iter().for_each(|&x| p[x as usize] /= s);
                output_log(ch, p, &active, &mut q, &mut log_q);
                divergences(ch, neg_h, &log_q, &active, &mut d);
                i_cur = info(p, &d, &active);
            }
        }
    }
}

/// Largest support handled by the dense Newton polish.
const NEWTON_MAX_SUPPORT: usize = 400;

/// Newton's method on the KKT conditions restricted to the current support
/// S: D_x(p) = C for x ∈ S, Σ p = 1 (Jacobian −W_S diag(1/q) W_Sᵀ). It only
/// moves `p`; the caller re-certifies with the bounds over all rows, so a
/// poor step can cost time but never validity.
fn newton_polish(ch: &Channel, neg_h: &[f64], p: &mut [f64], thresh: f64) {
    let pmax = p.iter().copied().fold(0.0, f64::max);
    let n_out = ch.num_outputs;
    let mut support: Vec<usize> = if thresh > 0.0 {
        // Support guess by mass.
        (0..p.len()).filter(|&x| p[x] > thresh * pmax).collect()
    } else {
        // Support guess by divergence: inputs whose D_x is near the top are
        // the candidates for D_x = C, whatever their current mass.
        let xs: Vec<u32> = (0..p.len() as u32).collect();
        let (mut q, mut lq, mut d) = (vec![0.0; n_out], vec![0.0; n_out], vec![0.0; p.len()]);
        output_log(ch, p, &xs, &mut q, &mut lq);
        divergences(ch, neg_h, &lq, &xs, &mut d);
        let mut by_d: Vec<usize> = (0..p.len()).collect();
        by_d.sort_by(|&a, &b| d[b].total_cmp(&d[a]));
        let top = d[by_d[0]];
        by_d.into_iter()
            .take_while(|&x| d[x] >= top - 1e-3)
            .take(n_out)
            .collect()
    };
    support.sort_unstable();
    // An optimal input needs at most as many inputs as outputs; more would
    // make the Jacobian singular. Keep the heaviest.
    if support.len() > n_out {
        support.sort_by(|&a, &b| p[b].total_cmp(&p[a]));
        support.truncate(n_out);
        support.sort_unstable();
        let keep: std::collections::HashSet<usize> = support.iter().copied().collect();
        for (x, v) in p.iter_mut().enumerate() {
            if !keep.contains(&x) {
                *v = 0.0;
            }
        }
    }
    if support.is_empty() || support.len() > NEWTON_MAX_SUPPORT {
        return;
    }
    let mut q = vec![0.0; n_out];
    for _ in 0..80 {
        q.iter_mut().for_each(|v| *v = 0.0);
        for &x in &support {
            let (cols, probs) = ch.row(x);
            for (j, w) in cols.iter().zip(probs) {
                q[*j as usize] += p[x] * w;
            }
        }
        // Divergences of every row: the support's residuals, and whether an
        // input outside the support should enter it.
        let log_q: Vec<f64> = q
            .iter()
            .map(|&v| if v > 0.0 { v.ln() } else { -745.0 })
            .collect();
        let d_all: Vec<f64> = (0..p.len())
            .map(|x| {
                let (cols, probs) = ch.row(x);
                neg_h[x]
                    - cols
                        .iter()
                        .zip(probs)
                        .map(|(j, w)| w * log_q[*j as usize])
                        .sum::<f64>()
            })
            .collect();
        let dvals: Vec<f64> = support.iter().map(|&x| d_all[x]).collect();
        let c_est: f64 = support.iter().zip(&dvals).map(|(&x, d)| p[x] * d).sum();
        let resid = dvals.iter().map(|d| (d - c_est).abs()).fold(0.0, f64::max);
        if resid < 1e-13 {
            let (best, dmax) =
                d_all
                    .iter()
                    .enumerate()
                    .fold(
                        (0, f64::NEG_INFINITY),
                        |acc, (x, &d)| if d > acc.1 { (x, d) } else { acc },
                    );
            if dmax <= c_est + 1e-13
                || support.contains(&best)
                || support.len() >= n_out.min(NEWTON_MAX_SUPPORT)
            {
                return;
            }
            support.push(best);
            support.sort_unstable();
            continue;
        }
        let m = support.len();
        // Dense rows scaled by 1/sqrt(q) so that A = B Bᵀ.
        let mut b = vec![0.0; m * n_out];
        for (i, &x) in support.iter().enumerate() {
            let (cols, probs) = ch.row(x);
            for (j, w) in cols.iter().zip(probs) {
                b[i * n_out + *j as usize] = w / q[*j as usize].max(1e-300).sqrt();
            }
        }
        // System [[A, 1], [1ᵀ, 0]] [δp; C] = [D; 1 − Σp].
        let k = m + 1;
        let mut a = vec![0.0; k * k];
        let mut rhs = vec![0.0; k];
        for i in 0..m {
            for j in i..m {
                let v: f64 = b[i * n_out..(i + 1) * n_out]
                    .iter()
                    .zip(&b[j * n_out..(j + 1) * n_out])
                    .map(|(x, y)| x * y)
                    .sum();
                a[i * k + j] = v;
                a[j * k + i] = v;
            }
            a[i * k + i] *= 1.0 + 1e-9;
            a[i * k + m] = 1.0;
            a[m * k + i] = 1.0;
            rhs[i] = dvals[i];
        }
        rhs[m] = 1.0 - support.iter().map(|&x| p[x]).sum::<f64>();
        let Some(sol) = solve(&mut a, &mut rhs, k) else {
            return;
        };
        // Inputs Newton wants negative leave the support (without stepping);
        // otherwise take the full step.
        let neg = (0..m)
            .filter(|&i| p[support[i]] + sol[i] <= 0.0)
            .min_by(|&i, &j| (p[support[i]] + sol[i]).total_cmp(&(p[support[j]] + sol[j])));
        if let Some(i) = neg {
            if m == 1 {
                return;
            }
            p[support[i]] = 0.0;
            support.remove(i);
        } else {
            for (i, &x) in support.iter().enumerate() {
                p[x] += sol[i];
            }
        }
        let s: f64 = p.iter().sum();
        if s.is_nan() || s <= 0.0 || !s.is_finite() {
            return;
        }
        p.iter_mut().for_each(|v| *v /= s);
    }
}

/// Gaussian elimination with partial pivoting; None if singular.
fn solve(a: &mut [f64], b: &mut [f64], n: usize) -> Option<Vec<f64>> {
    for col in 0..n {
        let piv =
            (col..n).max_by(|&i, &j| a[i * n + col].abs().total_cmp(&a[j * n + col].abs()))?;
        if a[piv * n + col].abs() < 1e-300 {
            return None;
        }
        if piv != col {
            for j in 0..n {
                a.swap(piv * n + j, col * n + j);
            }
            b.swap(piv, col);
        }
        let d = a[col * n + col];
        for i in col + 1..n {
            let f = a[i * n + col] / d;
            if f != 0.0 {
                for j in col..n {
                    a[i * n + j] -= f * a[col * n + j];
                }
                b[i] -= f * b[col];
            }
        }
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let s: f64 = (i + 1..n).map(|j| a[i * n + j] * x[j]).sum();
        x[i] = (b[i] - s) / a[i * n + i];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}
