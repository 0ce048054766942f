//! The stochastic n-step channel, built level by level over *distinct*
//! state distributions: D_0 = {δ_s}, D_{k+1} = unique{ d·P_a }. Equal
//! prefixes give equal rows for every extension (Markov), so merging at each
//! level never changes any horizon's capacity, and one pass yields them all.
//!
//! Probabilities are exact integers over `denom^k` (u128) when the slip is a
//! small rational and `denom^k` fits; otherwise f64 rows merged by a
//! quantised key (values equal to within [`QUANT_TOL`]).

use super::blahut_arimoto::Channel;
use super::symmetry::Neighbourhood;
use crate::gridworld::{RationalSlip, ACTIONS, NUM_ACTIONS};
use rustc_hash::FxHashMap;
use std::hash::Hasher;

/// Absolute tolerance under which f64 row entries are considered equal.
pub const QUANT_TOL: f64 = 1.0 / (1u64 << 40) as f64;

/// Probability mass: exact integer numerators or floats.
pub trait Mass: Copy + Default + PartialEq + Send + Sync + 'static {
    /// Probability one (before any step).
    fn unit() -> Self;
    fn add(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    fn is_zero(self) -> bool;
    /// Hash/equality key (exact for integers, quantised for floats).
    fn key(self) -> u128;
    /// The probability, given the level's denominator.
    fn prob(self, denom: f64) -> f64;
}

impl Mass for u128 {
    fn unit() -> Self {
        1
    }
    fn add(self, o: Self) -> Self {
        self + o
    }
    fn mul(self, o: Self) -> Self {
        self * o
    }
    fn is_zero(self) -> bool {
        self == 0
    }
    fn key(self) -> u128 {
        self
    }
    fn prob(self, denom: f64) -> f64 {
        self as f64 / denom
    }
}

impl Mass for f64 {
    fn unit() -> Self {
        1.0
    }
    fn add(self, o: Self) -> Self {
        self + o
    }
    fn mul(self, o: Self) -> Self {
        self * o
    }
    fn is_zero(self) -> bool {
        self <= 0.0
    }
    fn key(self) -> u128 {
        (self / QUANT_TOL).round() as u128
    }
    fn prob(self, _denom: f64) -> f64 {
        self
    }
}

/// The dynamics restricted to a neighbourhood, in its canonical frame.
#[derive(Debug, Clone)]
pub struct LocalWorld {
    /// Offsets of local cells (index = local state); index 0..n.
    pub offsets: Vec<(i32, i32)>,
    pub dist: Vec<u32>,
    /// Local index of the origin.
    pub origin: u16,
    /// moves[c][a]: deterministic successor.
    pub moves: Vec<[u16; NUM_ACTIONS]>,
}

impl LocalWorld {
    pub fn new(nb: &Neighbourhood) -> LocalWorld {
        let offsets: Vec<(i32, i32)> = nb.cells.iter().map(|c| c.0).collect();
        let dist: Vec<u32> = nb.cells.iter().map(|c| c.1).collect();
        let find = |o: (i32, i32)| offsets.binary_search(&o).ok().map(|i| i as u16);
        let origin = find((0, 0)).expect("origin is reachable");
        let moves = offsets
            .iter()
            .enumerate()
            .map(|(i, &(r, c))| {
                let mut m = [i as u16; NUM_ACTIONS];
                for a in ACTIONS {
                    let (dr, dc) = a.delta();
                    if let Some(j) = find((r + dr as i32, c + dc as i32)) {
                        m[a as usize] = j;
                    }
                }
                m
            })
            .collect();
        LocalWorld {
            offsets,
            dist,
            origin,
            moves,
        }
    }

    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// Kernel rows as (successor, weight) for a given per-branch weighting.
    pub fn kernel<M: Mass>(
        &self,
        intended: M,
        side: M,
        one: M,
    ) -> Vec<[Vec<(u16, M)>; NUM_ACTIONS]> {
        (0..self.len())
            .map(|c| {
                ACTIONS.map(|a| {
                    let mut out: Vec<(u16, M)> = Vec::with_capacity(3);
                    let mut add = |t: u16, w: M| {
                        if w.is_zero() {
                            return;
                        }
                        if let Some(e) = out.iter_mut().find(|e| e.0 == t) {
                            e.1 = e.1.add(w);
                        } else {
                            out.push((t, w));
                        }
                    };
                    match a.slips() {
                        None => add(c as u16, one),
                        Some((l, r)) => {
                            add(self.moves[c][a as usize], intended);
                            add(self.moves[c][l as usize], side);
                            add(self.moves[c][r as usize], side);
                        }
                    }
                    out
                })
            })
            .collect()
    }
}

/// One level: distinct rows (distributions over local cells) with, for each,
/// how many action sequences lead to it by first action.
#[derive(Debug, Clone, Default)]
pub struct Level<M: Mass> {
    pub offsets: Vec<u32>,
    pub cells: Vec<u16>,
    pub mass: Vec<M>,
    /// Per row: number of sequences (as f64) mapping to it, by first action.
    pub first: Vec<[f64; NUM_ACTIONS]>,
    /// The level's denominator (probability = mass / denom).
    pub denom: f64,
    /// Whether this level holds *all* distinct rows (false in beam mode).
    pub complete: bool,
}

impl<M: Mass> Level<M> {
    pub fn initial(origin: u16) -> Level<M> {
        Level {
            offsets: vec![0, 1],
            cells: vec![origin],
            mass: vec![M::unit()],
            first: vec![[0.0; NUM_ACTIONS]],
            denom: 1.0,
            complete: true,
        }
    }

    pub fn num_rows(&self) -> usize {
        self.offsets.len() - 1
    }

    pub fn nnz(&self) -> usize {
        self.cells.len()
    }

    pub fn row(&self, i: usize) -> (&[u16], &[M]) {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        (&self.cells[a..b], &self.mass[a..b])
    }

    /// The BA channel (outputs: local cells that appear in some row).
    pub fn to_channel(&self, num_cells: usize) -> Channel {
        let mut remap = vec![u32::MAX; num_cells];
        let mut used = 0u32;
        for &c in &self.cells {
            if remap[c as usize] == u32::MAX {
                remap[c as usize] = used;
                used += 1;
            }
        }
        let mut ch = Channel::new(used as usize);
        ch.cols.reserve(self.nnz());
        ch.probs.reserve(self.nnz());
        for i in 0..self.num_rows() {
            let (cells, mass) = self.row(i);
            ch.push_row(
                cells
                    .iter()
                    .zip(mass)
                    .map(|(&c, &m)| (remap[c as usize], m.prob(self.denom))),
            );
        }
        ch
    }

    /// The first-action marginal of an input distribution over this level's
    /// rows (each row's mass split uniformly over the sequences reaching it).
    pub fn first_action_marginal(&self, input: &[f64]) -> [f64; NUM_ACTIONS] {
        let mut out = [0.0; NUM_ACTIONS];
        for (p, f) in input.iter().zip(&self.first) {
            let tot: f64 = f.iter().sum();
            if tot > 0.0 && *p > 0.0 {
                for a in 0..NUM_ACTIONS {
                    out[a] += p * f[a] / tot;
                }
            }
        }
        let s: f64 = out.iter().sum();
        if s > 0.0 {
            out.iter_mut().for_each(|v| *v /= s);
        }
        out
    }
}

/// Builds the next level from the rows of `prev` selected by `which`
/// (all rows when `None`): every extension by every action, merged exactly.
pub fn extend<M: Mass>(
    prev: &Level<M>,
    which: Option<&[usize]>,
    kernel: &[[Vec<(u16, M)>; NUM_ACTIONS]],
    denom: f64,
    max_nnz: usize,
) -> Option<Level<M>> {
    let n = kernel.len();
    let mut acc = vec![M::default(); n];
    let mut touched: Vec<u16> = Vec::with_capacity(n);
    let mut mark = vec![false; n];
    let mut out = Level::<M> {
        offsets: vec![0],
        denom: prev.denom * denom,
        complete: prev.complete && which.is_none(),
        ..Default::default()
    };
    let mut index: FxHashMap<u64, u32> = FxHashMap::default();
    let mut chain: Vec<u32> = Vec::new(); // next row with the same hash
    let rows: Vec<usize> = match which {
        Some(w) => w.to_vec(),
        None => (0..prev.num_rows()).collect(),
    };
    let is_root = prev.num_rows() == 1 && prev.first[0].iter().all(|&v| v == 0.0);
    for &i in &rows {
        let (cells, mass) = prev.row(i);
        for a in ACTIONS {
            for (&c, &m) in cells.iter().zip(mass) {
                for &(t, w) in &kernel[c as usize][a as usize] {
                    if !mark[t as usize] {
                        mark[t as usize] = true;
                        touched.push(t);
                        acc[t as usize] = M::default();
                    }
                    acc[t as usize] = acc[t as usize].add(m.mul(w));
                }
            }
            touched.sort_unstable();
            let mut h = rustc_hash::FxHasher::default();
            for &t in &touched {
                h.write_u16(t);
                h.write_u128(acc[t as usize].key());
            }
            let hash = h.finish();
            let mut counts = if is_root {
                let mut f = [0.0; NUM_ACTIONS];
                f[a as usize] = 1.0;
                f
            } else {
                prev.first[i]
            };
            // Look for an equal row among those with this hash.
            let mut found = None;
            let mut cur = index.get(&hash).copied();
            while let Some(r) = cur {
                let (rc, rm) = out.row(r as usize);
                if rc.len() == touched.len()
                    && rc.iter().zip(&touched).all(|(x, y)| x == y)
                    && rm
                        .iter()
                        .zip(&touched)
                        .all(|(m, &t)| m.key() == acc[t as usize].key())
                {
                    found = Some(r);
                    break;
                }
                cur = if chain[r as usize] == u32::MAX {
                    None
                } else {
                    Some(chain[r as usize])
                };
            }
            match found {
                Some(r) => {
                    let f = &mut out.first[r as usize];
                    for k in 0..NUM_ACTIONS {
                        f[k] += counts[k];
                    }
                }
                None => {
                    let r = out.num_rows() as u32;
                    for &t in &touched {
                        out.cells.push(t);
                        out.mass.push(acc[t as usize]);
                    }
                    out.offsets.push(out.cells.len() as u32);
                    if out.cells.len() > max_nnz {
                        return None;
                    }
                    out.first.push(std::mem::take(&mut counts));
                    let prev_head = index.insert(hash, r);
                    chain.push(prev_head.unwrap_or(u32::MAX));
                }
            }
            for &t in &touched {
                mark[t as usize] = false;
            }
            touched.clear();
        }
    }
    Some(out)
}

/// Kernel weights for the exact path: (intended, side, one, denom).
pub fn exact_weights(r: RationalSlip) -> (u128, u128, u128, f64) {
    (
        r.intended as u128,
        r.side as u128,
        r.denom as u128,
        r.denom as f64,
    )
}

/// Whether `denom^levels` fits in u128 (so exact masses cannot overflow).
pub fn exact_fits(denom: u64, levels: usize) -> bool {
    let mut v: u128 = 1;
    for _ in 0..levels {
        match v.checked_mul(denom as u128) {
            Some(n) => v = n,
            None => return false,
        }
    }
    true
}
