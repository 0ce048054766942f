//! The gridworld of SPEC §1.1: map, dynamics (explicit kernel), distances,
//! reward maps, observations and value iteration.

pub mod map;
pub mod observation;
pub mod rewards;
pub mod value_iteration;

pub use map::{Map, MapError, BUILTIN_MAPS};

use std::collections::VecDeque;

/// The five actions, in the order used everywhere (policies, messages, JSON).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    Up = 0,
    Down = 1,
    Left = 2,
    Right = 3,
    Stay = 4,
}

pub const NUM_ACTIONS: usize = 5;
pub const ACTIONS: [Action; NUM_ACTIONS] = [
    Action::Up,
    Action::Down,
    Action::Left,
    Action::Right,
    Action::Stay,
];
pub const ACTION_NAMES: [&str; NUM_ACTIONS] = ["up", "down", "left", "right", "stay"];

impl Action {
    /// (d_row, d_col) of the move.
    pub fn delta(self) -> (isize, isize) {
        match self {
            Action::Up => (-1, 0),
            Action::Down => (1, 0),
            Action::Left => (0, -1),
            Action::Right => (0, 1),
            Action::Stay => (0, 0),
        }
    }

    pub fn from_delta(d: (isize, isize)) -> Action {
        match d {
            (-1, 0) => Action::Up,
            (1, 0) => Action::Down,
            (0, -1) => Action::Left,
            (0, 1) => Action::Right,
            _ => Action::Stay,
        }
    }

    /// The directions 90° left and right of a move (none for `stay`).
    pub fn slips(self) -> Option<(Action, Action)> {
        match self {
            Action::Up => Some((Action::Left, Action::Right)),
            Action::Down => Some((Action::Right, Action::Left)),
            Action::Left => Some((Action::Down, Action::Up)),
            Action::Right => Some((Action::Up, Action::Down)),
            Action::Stay => None,
        }
    }
}

/// Errors building a world from a map and dynamics parameters.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error(transparent)]
    Map(#[from] MapError),
    #[error("slip must be a probability in [0, 1], got {0}")]
    BadSlip(f64),
    #[error("cell ({row}, {col}) is {what} in map {map:?} ({rows}x{cols})")]
    BadCell {
        map: String,
        row: usize,
        col: usize,
        rows: usize,
        cols: usize,
        what: &'static str,
    },
}

/// Slip probability as integer weights over a common denominator, so that
/// n-step probabilities are exact integers over `denom^n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RationalSlip {
    pub intended: u64,
    pub side: u64,
    pub denom: u64,
}

/// A gridworld: the map plus slip dynamics, indexed over free cells.
#[derive(Debug, Clone)]
pub struct Gridworld {
    pub map: Map,
    /// Probability that a move slips (half to each side).
    pub slip: f64,
    /// Free cells (row, col) in row-major order; a state is an index here.
    pub cells: Vec<(usize, usize)>,
    /// Grid index (row*cols+col) → state index.
    index: Vec<Option<u32>>,
    /// moves[s][a]: the state a deterministic move `a` leads to.
    moves: Vec<[u32; NUM_ACTIONS]>,
}

impl Gridworld {
    /// The world of a built-in map's name or a map file, with `slip`.
    pub fn load(map: &str, slip: f64) -> Result<Gridworld, WorldError> {
        Gridworld::new(Map::load(map)?, slip)
    }

    pub fn new(map: Map, slip: f64) -> Result<Gridworld, WorldError> {
        if !(0.0..=1.0).contains(&slip) || slip.is_nan() {
            return Err(WorldError::BadSlip(slip));
        }
        let mut cells = Vec::new();
        let mut index = vec![None; map.rows * map.cols];
        for r in 0..map.rows {
            for c in 0..map.cols {
                if !map.walls[r * map.cols + c] {
                    index[r * map.cols + c] = Some(cells.len() as u32);
                    cells.push((r, c));
                }
            }
        }
        let mut moves = Vec::with_capacity(cells.len());
        for (s, &(r, c)) in cells.iter().enumerate() {
            let mut m = [s as u32; NUM_ACTIONS];
            for a in ACTIONS {
                let (dr, dc) = a.delta();
                let (nr, nc) = (r as isize + dr, c as isize + dc);
                if map.is_free(nr, nc) {
                    m[a as usize] = index[nr as usize * map.cols + nc as usize].unwrap();
                }
            }
            moves.push(m);
        }
        Ok(Gridworld {
            map,
            slip,
            cells,
            index,
            moves,
        })
    }

    pub fn num_states(&self) -> usize {
        self.cells.len()
    }

    /// State index of a free cell, or None for walls / outside.
    pub fn state_of(&self, row: usize, col: usize) -> Option<usize> {
        if row >= self.map.rows || col >= self.map.cols {
            return None;
        }
        self.index[row * self.map.cols + col].map(|i| i as usize)
    }

    /// Like [`state_of`](Self::state_of) with an error naming the cell.
    pub fn require_state(&self, row: usize, col: usize) -> Result<usize, WorldError> {
        self.state_of(row, col).ok_or_else(|| WorldError::BadCell {
            map: self.map.name.clone(),
            row,
            col,
            rows: self.map.rows,
            cols: self.map.cols,
            what: if row >= self.map.rows || col >= self.map.cols {
                "outside the grid"
            } else {
                "a wall"
            },
        })
    }

    /// Where a deterministic move leads (blocked moves stay).
    pub fn step_det(&self, s: usize, a: Action) -> usize {
        self.moves[s][a as usize] as usize
    }

    /// The transition kernel row P(·|s, a): distinct successors with
    /// probabilities summing to 1.
    pub fn kernel(&self, s: usize, a: Action) -> Vec<(usize, f64)> {
        let mut out: Vec<(usize, f64)> = Vec::with_capacity(3);
        let mut add = |t: usize, p: f64| {
            if p <= 0.0 {
                return;
            }
            if let Some(e) = out.iter_mut().find(|e| e.0 == t) {
                e.1 += p;
            } else {
                out.push((t, p));
            }
        };
        match a.slips() {
            None => add(s, 1.0),
            Some((l, r)) => {
                add(self.step_det(s, a), 1.0 - self.slip);
                add(self.step_det(s, l), self.slip / 2.0);
                add(self.step_det(s, r), self.slip / 2.0);
            }
        }
        out
    }

    /// Samples a successor with `u` uniform in [0, 1).
    pub fn sample_step(&self, s: usize, a: Action, u: f64) -> usize {
        match a.slips() {
            None => s,
            Some((l, r)) => {
                let half = self.slip / 2.0;
                if u < half {
                    self.step_det(s, l)
                } else if u < self.slip {
                    self.step_det(s, r)
                } else {
                    self.step_det(s, a)
                }
            }
        }
    }

    /// The slip as exact integer weights `intended/denom`, `side/denom`, if
    /// it is a rational with a small denominator (≤ 1000).
    pub fn rational_slip(&self) -> Option<RationalSlip> {
        for denom in 1..=1000u64 {
            let side = self.slip / 2.0 * denom as f64;
            let rs = side.round();
            if (side - rs).abs() < 1e-9 {
                let side = rs as u64;
                return Some(RationalSlip {
                    intended: denom - 2 * side,
                    side,
                    denom,
                });
            }
        }
        None
    }

    /// Shortest-path distances (moves over free cells) from `from`;
    /// `u32::MAX` where unreachable.
    pub fn distances(&self, from: usize) -> Vec<u32> {
        let mut d = vec![u32::MAX; self.num_states()];
        let mut q = VecDeque::new();
        d[from] = 0;
        q.push_back(from);
        while let Some(s) = q.pop_front() {
            for &t in &self.moves[s][..4] {
                let t = t as usize;
                if d[t] == u32::MAX {
                    d[t] = d[s] + 1;
                    q.push_back(t);
                }
            }
        }
        d
    }

    /// The free cell nearest the grid centre (ties: row-major first); the
    /// default goal of figures.
    pub fn central_state(&self) -> usize {
        let (cr, cc) = (
            (self.map.rows as f64 - 1.0) / 2.0,
            (self.map.cols as f64 - 1.0) / 2.0,
        );
        let mut best = (f64::INFINITY, 0);
        for (s, &(r, c)) in self.cells.iter().enumerate() {
            let d = (r as f64 - cr).abs() + (c as f64 - cc).abs();
            if d < best.0 {
                best = (d, s);
            }
        }
        best.1
    }
}
