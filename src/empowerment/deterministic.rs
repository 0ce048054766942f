//! Deterministic fast path: E_n(s) = log2 |ball of radius n around s|
//! (with `stay`, the states reachable in exactly n steps are those within n
//! moves). One BFS per state gives every horizon.

use crate::gridworld::{Gridworld, ACTIONS, NUM_ACTIONS};
use rayon::prelude::*;

/// All-pairs shortest-path distances, one BFS per state (row-major n×n,
/// `u16::MAX` = unreachable).
pub struct Distances {
    pub n: usize,
    pub d: Vec<u16>,
}

impl Distances {
    pub fn get(&self, a: usize, b: usize) -> u16 {
        self.d[a * self.n + b]
    }
}

pub fn all_distances(world: &Gridworld) -> Distances {
    let n = world.num_states();
    // Flat neighbour table (blocked moves point back to the state itself,
    // which BFS then ignores as already visited).
    let nbr: Vec<u32> = (0..n)
        .flat_map(|s| {
            ACTIONS[..4]
                .iter()
                .map(move |&a| world.step_det(s, a) as u32)
        })
        .collect();
    let mut d = vec![u16::MAX; n * n];
    d.par_chunks_mut(n).enumerate().for_each_init(
        || Vec::with_capacity(n),
        |queue: &mut Vec<u32>, (s, row)| {
            queue.clear();
            queue.push(s as u32);
            row[s] = 0;
            let mut head = 0;
            while head < queue.len() {
                let u = queue[head] as usize;
                head += 1;
                let du = row[u] + 1;
                for &v in &nbr[u * 4..u * 4 + 4] {
                    let v = v as usize;
                    if row[v] == u16::MAX {
                        row[v] = du;
                        queue.push(v as u32);
                    }
                }
            }
        },
    );
    Distances { n, d }
}

/// ball[k] = number of states within k moves of s, for k = 0..=max_k.
pub fn ball_sizes(dist: &Distances, s: usize, max_k: usize) -> Vec<u32> {
    let mut counts = vec![0u32; max_k + 1];
    for &x in &dist.d[s * dist.n..(s + 1) * dist.n] {
        if (x as usize) <= max_k {
            counts[x as usize] += 1;
        }
    }
    for k in 1..=max_k {
        counts[k] += counts[k - 1];
    }
    counts
}

/// π* as Blahut–Arimoto leaves it for horizon n, started from the uniform
/// input over the 5^n action sequences: one iteration makes the output
/// uniform over the ball Y (p(x) = 1 / (|Y| N_y), N_y the sequences that end
/// at y), and that is a fixed point. Its first-action marginal weights each
/// first action by the share of y's sequences that start with it:
/// π*(a) = (1/|Y|) Σ_y P_{n−1}(s_a → y) / Σ_a' P_{n−1}(s_a' → y), where
/// P_k(u → y) is the chance that k uniformly random actions take u to y.
pub fn policy_ba(world: &Gridworld, dist: &Distances, s: usize, n: usize) -> [f64; NUM_ACTIONS] {
    let n = n.max(1);
    let m = dist.n;
    let lim = n as u16;
    // Only cells of the ball matter: a walk of n − 1 steps from a neighbour
    // of s never leaves it.
    let ball: Vec<usize> = (0..m).filter(|&e| dist.get(s, e) <= lim).collect();
    let mut index = vec![usize::MAX; m];
    for (i, &e) in ball.iter().enumerate() {
        index[e] = i;
    }
    let next: Vec<[usize; NUM_ACTIONS]> = ball
        .iter()
        .map(|&e| ACTIONS.map(|a| index[world.step_det(e, a)]))
        .collect();
    let walk = |u: usize| -> Vec<f64> {
        let mut p = vec![0.0; ball.len()];
        p[index[u]] = 1.0;
        let mut q = vec![0.0; ball.len()];
        for _ in 1..n {
            q.iter_mut().for_each(|v| *v = 0.0);
            for (i, &pi) in p.iter().enumerate() {
                if pi != 0.0 {
                    for &j in &next[i] {
                        q[j] += pi / NUM_ACTIONS as f64;
                    }
                }
            }
            std::mem::swap(&mut p, &mut q);
        }
        p
    };
    // Blocked moves and `stay` lead to the same cell: walk from each
    // distinct successor once.
    let succ = ACTIONS.map(|a| world.step_det(s, a));
    let mut walks: Vec<(usize, Vec<f64>)> = Vec::with_capacity(NUM_ACTIONS);
    for &u in &succ {
        if !walks.iter().any(|(v, _)| *v == u) {
            walks.push((u, walk(u)));
        }
    }
    let of = succ.map(|u| walks.iter().position(|(v, _)| *v == u).expect("walked"));
    let mut out = [0.0; NUM_ACTIONS];
    for y in 0..ball.len() {
        let total: f64 = of.iter().map(|&w| walks[w].1[y]).sum();
        for a in 0..NUM_ACTIONS {
            out[a] += walks[of[a]].1[y] / total;
        }
    }
    out.iter_mut().for_each(|v| *v /= ball.len() as f64);
    out
}

/// A capacity-achieving first-action distribution for horizon n (the
/// `split` option, not BA's output): the output must be uniform over the
/// ball; each endpoint's mass is split uniformly over the first actions
/// from which it is still reachable in n − 1 moves.
pub fn policy_split(world: &Gridworld, dist: &Distances, s: usize, n: usize) -> [f64; NUM_ACTIONS] {
    let n = n.max(1);
    let m = dist.n;
    let row = |t: usize| &dist.d[t * m..(t + 1) * m];
    let from_s = row(s);
    let succ: [&[u16]; NUM_ACTIONS] = ACTIONS.map(|a| row(world.step_det(s, a)));
    let mut out = [0.0; NUM_ACTIONS];
    let mut total = 0.0;
    let lim = n as u16;
    for e in 0..m {
        if from_s[e] > lim {
            continue;
        }
        // Actions after which e is still within n − 1 moves.
        let ok = succ.map(|r| r[e] < lim);
        let k = ok.iter().filter(|&&b| b).count() as f64;
        for a in 0..NUM_ACTIONS {
            if ok[a] {
                out[a] += 1.0 / k;
            }
        }
        total += 1.0;
    }
    out.iter_mut().for_each(|v| *v /= total);
    out
}
