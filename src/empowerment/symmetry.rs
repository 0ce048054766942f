//! Exact sharing across states: the n-step channel from s depends only on
//! the set of cells reachable from s within n moves (their free/wall status
//! is all the dynamics can see), and the ±90° slip is invariant under the 8
//! rotations/reflections of the square. States are grouped by the canonical
//! (lexicographically smallest over the 8 transforms) reachable pattern.

use crate::gridworld::{Action, Gridworld};
use std::collections::HashMap;

/// One of the 8 symmetries of the square as an integer 2×2 matrix acting on
/// (d_row, d_col).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transform(pub [[i32; 2]; 2]);

pub const TRANSFORMS: [Transform; 8] = [
    Transform([[1, 0], [0, 1]]),
    Transform([[0, -1], [1, 0]]),
    Transform([[-1, 0], [0, -1]]),
    Transform([[0, 1], [-1, 0]]),
    Transform([[1, 0], [0, -1]]),
    Transform([[-1, 0], [0, 1]]),
    Transform([[0, 1], [1, 0]]),
    Transform([[0, -1], [-1, 0]]),
];

impl Transform {
    pub fn apply(&self, (r, c): (i32, i32)) -> (i32, i32) {
        let m = self.0;
        (m[0][0] * r + m[0][1] * c, m[1][0] * r + m[1][1] * c)
    }

    /// The inverse (these matrices are orthogonal: inverse = transpose).
    pub fn inverse(&self) -> Transform {
        let m = self.0;
        Transform([[m[0][0], m[1][0]], [m[0][1], m[1][1]]])
    }

    /// The action whose direction is the image of `a`'s direction.
    pub fn map_action(&self, a: Action) -> Action {
        let (dr, dc) = a.delta();
        let (r, c) = self.apply((dr as i32, dc as i32));
        Action::from_delta((r as isize, c as isize))
    }
}

/// A state's neighbourhood in its canonical frame: the reachable offsets
/// within `radius` moves (sorted), and the transform from the state's frame
/// to the canonical one.
#[derive(Debug, Clone)]
pub struct Neighbourhood {
    /// Offsets (canonical frame) of cells reachable within the radius,
    /// with their BFS distance; sorted by offset.
    pub cells: Vec<((i32, i32), u32)>,
    pub transform: Transform,
}

/// Reachable cells within `radius` of `s`, as (offset, distance).
pub fn reachable_offsets(world: &Gridworld, s: usize, radius: u32) -> Vec<((i32, i32), u32)> {
    let d = bounded_bfs(world, s, radius);
    let (r0, c0) = world.cells[s];
    d.into_iter()
        .map(|(t, dist)| {
            let (r, c) = world.cells[t];
            ((r as i32 - r0 as i32, c as i32 - c0 as i32), dist)
        })
        .collect()
}

/// BFS from s limited to `radius`: (state, distance) in BFS order.
pub fn bounded_bfs(world: &Gridworld, s: usize, radius: u32) -> Vec<(usize, u32)> {
    let mut seen: HashMap<usize, u32> = HashMap::new();
    let mut order = vec![(s, 0u32)];
    seen.insert(s, 0);
    let mut head = 0;
    while head < order.len() {
        let (u, du) = order[head];
        head += 1;
        if du == radius {
            continue;
        }
        for a in [Action::Up, Action::Down, Action::Left, Action::Right] {
            let v = world.step_det(u, a);
            if v != u && !seen.contains_key(&v) {
                seen.insert(v, du + 1);
                order.push((v, du + 1));
            }
        }
    }
    order
}

/// The canonical neighbourhood of `s` at `radius` (distances are invariant
/// under the transforms, so only offsets are compared).
pub fn canonical(world: &Gridworld, s: usize, radius: u32) -> Neighbourhood {
    let base = reachable_offsets(world, s, radius);
    let mut best: Option<Neighbourhood> = None;
    for t in TRANSFORMS {
        let mut cells: Vec<((i32, i32), u32)> =
            base.iter().map(|&(o, d)| (t.apply(o), d)).collect();
        cells.sort_unstable();
        let better = match &best {
            None => true,
            Some(b) => cells.iter().map(|c| c.0).lt(b.cells.iter().map(|c| c.0)),
        };
        if better {
            best = Some(Neighbourhood {
                cells,
                transform: t,
            });
        }
    }
    best.expect("8 transforms")
}

/// Groups states by canonical neighbourhood: returns, per class, its
/// neighbourhood (from the first member) and members with their transforms.
pub fn classes(world: &Gridworld, radius: u32) -> Vec<(Neighbourhood, Vec<(usize, Transform)>)> {
    let mut by_key: HashMap<Vec<(i32, i32)>, usize> = HashMap::new();
    let mut out: Vec<(Neighbourhood, Vec<(usize, Transform)>)> = Vec::new();
    for s in 0..world.num_states() {
        let nb = canonical(world, s, radius);
        let key: Vec<(i32, i32)> = nb.cells.iter().map(|c| c.0).collect();
        match by_key.get(&key) {
            Some(&i) => out[i].1.push((s, nb.transform)),
            None => {
                by_key.insert(key, out.len());
                let t = nb.transform;
                out.push((nb, vec![(s, t)]));
            }
        }
    }
    out
}
