//! The row kernels of a one-hot net: one state's forward pass, and the
//! backward pass over the distinct states of a batch. They read and write
//! the storage layout ([`super::layout`]) and skip the zeros a ReLU leaves.

use super::layout::{dims, transposed, RowLayout};
use crate::nn::rows::{axpy_rows, dot_rows};
use crate::nn::{Activation, Mlp, F};

/// Whether a pass of `work` multiply-adds is worth splitting over the
/// cores. Inside the rayon pool a join is cheap (a few µs), so three
/// 256×256 rows already are, and PPO's 64-sample minibatches on 64×64 are
/// split; DQN's 32-sample batches (1.3–1.4·10⁵), whose pool thread sleeps
/// between env steps, are left whole. From outside the pool (node threads)
/// a join wakes the pool and keeps its threads spinning, and only big
/// passes pay for that.
pub fn worth_splitting(work: usize) -> bool {
    if crate::nn::serial() {
        false
    } else if crate::nn::in_pool() {
        work >= 150_000
    } else {
        work >= 1 << 21
    }
}

/// Reused buffers of one pass's forward rows.
#[derive(Default)]
pub struct Scratch {
    idx: Vec<u32>,
    val: Vec<F>,
}

fn activate(act: Activation, h: &mut [F]) {
    match act {
        Activation::Relu => h.iter_mut().for_each(|v| *v = v.max(0.0)),
        Activation::Tanh => h.iter_mut().for_each(|v| *v = v.tanh()),
    }
}

/// The nonzero entries of `h` (the only inputs that contribute). Branch
/// free: whether a ReLU output is zero is a coin flip to the predictor.
fn nonzeros(h: &[F], idx: &mut Vec<u32>, val: &mut Vec<F>) {
    idx.resize(h.len(), 0);
    val.resize(h.len(), 0.0);
    let mut n = 0;
    for (k, &v) in h.iter().enumerate() {
        idx[n] = k as u32;
        val[n] = v;
        n += usize::from(v != 0.0);
    }
    idx.truncate(n);
    val.truncate(n);
}

/// Layer 0 of state `s`'s row: the state's (contiguous) row of W0 plus
/// the bias, activated unless it is the output layer. A lookup, not a
/// product: what a row shared between nets leaves out
/// ([`RowLayout::shared_from`]).
pub fn first_layer(mlp: &Mlp, lay: &RowLayout, s: usize, row: &mut [F]) {
    let last = mlp.layers.len() - 1;
    let first = &mlp.layers[0];
    let (_, width0) = dims(first, true);
    let (w0, b0) = (first.w.as_slice(), first.b.as_slice());
    let dst0 = if last == 0 {
        lay.outputs
    } else {
        lay.hidden[0]
    };
    let w0s = &w0[s * width0..(s + 1) * width0];
    for ((v, &w), &b) in row[dst0..dst0 + width0].iter_mut().zip(w0s).zip(b0) {
        *v = w + b;
    }
    if last > 0 {
        activate(mlp.act, &mut row[dst0..dst0 + width0]);
    }
}

/// One state's activations, outputs, log-softmax and softmax into `row`.
pub fn forward_row(mlp: &Mlp, lay: &RowLayout, s: usize, row: &mut [F], sc: &mut Scratch) {
    let (hid, out_at) = (&lay.hidden, lay.outputs);
    let layers = &mlp.layers;
    let last = layers.len() - 1;
    let n_out = lay.n_out;
    first_layer(mlp, lay, s, row);
    // Hidden → hidden: z = b + Σ_{h_k ≠ 0} h_k W[k, :].
    for l in 1..last {
        let lin = &layers[l];
        let (wi, wo) = dims(lin, true);
        let (prev, cur) = row.split_at_mut(hid[l]);
        let h = &prev[hid[l - 1]..hid[l - 1] + wi];
        nonzeros(h, &mut sc.idx, &mut sc.val);
        let z = &mut cur[..wo];
        z.copy_from_slice(lin.b.as_slice());
        axpy_rows(&sc.idx, &sc.val, lin.w.as_slice(), wo, z);
        activate(mlp.act, z);
    }
    // Output layer: one dot product per (few) output.
    if last > 0 {
        let lin = &layers[last];
        let wi = lin.inputs();
        let (prev, cur) = row.split_at_mut(out_at);
        let h = &prev[hid[last - 1]..hid[last - 1] + wi];
        // Column j of the column-major W is row j of Wᵀ.
        sc.idx.clear();
        sc.idx.extend(0..n_out as u32);
        dot_rows(&sc.idx, lin.w.as_slice(), wi, h, &mut cur[..n_out]);
        for (o, &b) in cur[..n_out].iter_mut().zip(lin.b.as_slice()) {
            *o += b;
        }
    }
    if !lay.softmax {
        return;
    }
    let (outs, rest) = row[out_at..].split_at_mut(n_out);
    let (logp, probs) = rest.split_at_mut(n_out);
    let m = outs.iter().copied().fold(F::NEG_INFINITY, F::max);
    let lse = outs.iter().map(|v| (v - m).exp()).sum::<F>().ln() + m;
    for (l, &o) in logp.iter_mut().zip(outs.iter()) {
        *l = o - lse;
    }
    // Once per state here, not once per env step in the rollout.
    for (p, &l) in probs.iter_mut().zip(logp.iter()) {
        *p = l.exp();
    }
}

/// f'(z) written through h = f(z).
fn act_grad(act: Activation, h: F) -> F {
    match act {
        Activation::Relu => {
            if h > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        Activation::Tanh => 1.0 - h * h,
    }
}

/// Accumulates parameter gradients for output gradients `bufs[0]`
/// (row-major, one row per state of `uniq`), reading the cached
/// activations; `bufs` are the layers' gradient buffers, reused (every
/// consumer overwrites what it reads).
pub fn backward_rows(
    net: &mut Mlp,
    lay: &RowLayout,
    rows: &[F],
    uniq: &[usize],
    bufs: &mut [Vec<F>; 2],
) {
    let (hid, stride) = (&lay.hidden, lay.stride);
    let act = net.act;
    let n = net.layers.len();
    let last = n - 1;
    let m = uniq.len();
    let row: Vec<&[F]> = uniq
        .iter()
        .map(|&s| &rows[s * stride..(s + 1) * stride])
        .collect();
    let every: Vec<u32> = (0..m as u32).collect();
    let ones = vec![1.0; m];
    for l in (0..=last).rev() {
        // dz: gradient w.r.t. the pre-activation of the layer being
        // processed; next: the layer below's, filled here.
        let (cur, below) = bufs.split_at_mut(1);
        let (dz, next) = (&cur[0], &mut below[0]);
        let lin = &mut net.layers[l];
        let (wi, wo) = dims(lin, transposed(l, n));
        debug_assert_eq!(dz.len(), m * wo);
        // gb += Σ_i dz_i (in sample order, as a plain sum would).
        axpy_rows(&every, &ones, dz, wo, lin.gb.as_mut_slice());
        if l == 0 {
            // One-hot input: gW0[s, :] += dz_s, a contiguous row.
            let gw = lin.gw.as_mut_slice();
            for (&s, d) in uniq.iter().zip(dz.chunks_exact(wo)) {
                for (g, &v) in gw[s * wo..(s + 1) * wo].iter_mut().zip(d) {
                    *g += v;
                }
            }
            break;
        }
        let h_at = hid[l - 1];
        let hs: Vec<&[F]> = row.iter().map(|r| &r[h_at..h_at + wi]).collect();
        if l == last {
            // Few outputs, W stored as in Mlp (output j's weights
            // contiguous): the weight and the input gradient, one core each,
            // both on the row kernels.
            let (w, gw) = (lin.w.as_slice(), lin.gw.as_mut_slice());
            next.resize(m * wi, 0.0);
            let dzr = dz;
            // gW[j, :] += Σ_i dz_ij h_i, reading each h_i in the row cache
            // (a strided view: state s's h at s·stride + h_at).
            let mut weights = || {
                let (mut idx, mut val) = (Vec::with_capacity(m), Vec::with_capacity(m));
                for (j, acc) in gw.chunks_exact_mut(wi).enumerate() {
                    idx.clear();
                    val.clear();
                    for (&s, d) in uniq.iter().zip(dzr.chunks_exact(wo)) {
                        if d[j] != 0.0 {
                            idx.push(s as u32);
                            val.push(d[j]);
                        }
                    }
                    axpy_rows(&idx, &val, &rows[h_at..], stride, acc);
                }
            };
            // dz_prev_i = f'(h_i) ⊙ Σ_j dz_ij W[j, :].
            let mut inputs = || {
                let outs: Vec<u32> = (0..wo as u32).collect();
                let samples = hs.iter().zip(dzr.chunks_exact(wo));
                for ((hi, d), dst) in samples.zip(next.chunks_exact_mut(wi)) {
                    dst.fill(0.0);
                    axpy_rows(&outs, d, w, wi, dst);
                    for (o, &x) in dst.iter_mut().zip(*hi) {
                        *o *= act_grad(act, x);
                    }
                }
            };
            if worth_splitting(2 * m * wi * wo) {
                rayon::join(&mut weights, &mut inputs);
            } else {
                weights();
                inputs();
            }
            bufs.swap(0, 1);
            continue;
        }
        // Hidden → hidden (Wᵀ stored: input k's weights contiguous). Four
        // quarters: the weight gradient's rows k and the input gradient's
        // samples, each in halves, so both cores get equal work.
        let (w, gw) = (lin.w.as_slice(), lin.gw.as_mut_slice());
        next.resize(m * wi, 0.0);
        if worth_splitting(m * wi * wo) {
            let (kh, ih) = (wi / 2, m / 2);
            let (gw_lo, gw_hi) = gw.split_at_mut(kh * wo);
            let (n_lo, n_hi) = next.split_at_mut(ih * wi);
            let (dz_lo, dz_hi) = dz.split_at(ih * wo);
            let (h_lo, h_hi) = hs.split_at(ih);
            rayon::join(
                || {
                    rayon::join(
                        || weight_grad(0, wo, &hs, dz, gw_lo),
                        || input_grad(wo, act, h_lo, w, dz_lo, n_lo),
                    )
                },
                || {
                    rayon::join(
                        || weight_grad(kh, wo, &hs, dz, gw_hi),
                        || input_grad(wo, act, h_hi, w, dz_hi, n_hi),
                    )
                },
            );
        } else {
            weight_grad(0, wo, &hs, dz, gw);
            input_grad(wo, act, &hs, w, dz, next);
        }
        bufs.swap(0, 1);
    }
}

/// gWᵀ[k, :] += Σ_i h_i[k] dz_i over the samples with h_i[k] ≠ 0, for the
/// rows k0.. of `gw` (input k's row contiguous), straight into the stored
/// gradient: each row is one accumulator.
fn weight_grad(k0: usize, wo: usize, hs: &[&[F]], dz: &[F], gw: &mut [F]) {
    let nk = gw.len() / wo;
    // Inputs' (sample, value) lists, built branch free: each list has one
    // spare slot that absorbs the writes of zero entries.
    let mut start = vec![0usize; nk + 1];
    for h in hs {
        for (c, &v) in start[1..].iter_mut().zip(&h[k0..k0 + nk]) {
            *c += usize::from(v != 0.0);
        }
    }
    for k in 0..nk {
        start[k + 1] += start[k] + 1;
    }
    let mut fill = start.clone();
    let mut who = vec![0u32; start[nk]];
    let mut val = vec![0.0; start[nk]];
    for (i, h) in hs.iter().enumerate() {
        for (f, &v) in fill[..nk].iter_mut().zip(&h[k0..k0 + nk]) {
            who[*f] = i as u32;
            val[*f] = v;
            *f += usize::from(v != 0.0);
        }
    }
    for (k, acc) in gw.chunks_exact_mut(wo).enumerate() {
        let (a, b) = (start[k], fill[k]);
        axpy_rows(&who[a..b], &val[a..b], dz, wo, acc);
    }
}

/// dz_prev_i[k] = f'(h_i[k]) · (W[k, :] · dz_i), only where f' ≠ 0 (`w`:
/// input k's weights contiguous), into `next` (a row per sample, all of it
/// written).
fn input_grad(wo: usize, act: Activation, hs: &[&[F]], w: &[F], dz: &[F], next: &mut [F]) {
    let wi = hs.first().map_or(0, |h| h.len());
    let mut ks = vec![0u32; wi];
    let mut d = vec![0.0; wi];
    for ((hi, dst), dzi) in hs
        .iter()
        .zip(next.chunks_exact_mut(wi.max(1)))
        .zip(dz.chunks_exact(wo))
    {
        let mut n = 0;
        for (k, &h) in hi.iter().enumerate() {
            ks[n] = k as u32;
            n += usize::from(act_grad(act, h) != 0.0);
        }
        dot_rows(&ks[..n], w, wo, dzi, &mut d[..n]);
        dst.fill(0.0);
        for (&k, &v) in ks[..n].iter().zip(&d[..n]) {
            dst[k as usize] = v * act_grad(act, hi[k as usize]);
        }
    }
}
