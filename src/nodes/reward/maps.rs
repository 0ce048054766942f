//! The reward node's maps (the rewards per state, the messages that carry
//! them, the standard views) and its view of recent visits.

use crate::empowerment::{self, Discount, EmpowermentConfig, Interval};
use crate::gridworld::rewards::{goal_reward, normalise, GoalReward};
use crate::gridworld::Gridworld;
use crate::msgs::{EmpowermentMap, GridMap, MsgHeader, OccupancyGrid, TransitionBatch};
use crate::nodes::params::RunParams;
use crate::nodes::NodeCtx;
use crate::rl::agent::{Empowerment, PhaseReward};
use crate::transport::Publisher;
use anyhow::Result;
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// The visitation view covers this many recent transitions…
const VISITS_WINDOW: usize = 100_000;
/// …and is refreshed this often.
const VISITS_EVERY: Duration = Duration::from_secs(1);

/// The run's maps: the reward of each phase kind per state, and the
/// messages that carry them (kept: they are sent again on request).
pub(super) struct Maps {
    pub intrinsic: Vec<f64>,
    pub extrinsic: Vec<f64>,
    pub grid: GridMap,
    pub empowerment: EmpowermentMap,
}

impl Maps {
    pub fn compute(ctx: &NodeCtx, world: &Gridworld, goal: usize) -> Result<Maps> {
        let run = &ctx.params.run;
        let t0 = Instant::now();
        let (horizons, discounted) = match run.empowerment {
            Empowerment::Discounted => (
                vec![],
                Some(Discount {
                    lambda: run.lambda,
                    h: run.h,
                }),
            ),
            Empowerment::Horizon(n) => (vec![n], None),
        };
        let cfg = EmpowermentConfig {
            slip: run.slip,
            horizons,
            discounted,
            // The reward needs E only, not π*.
            policy: false,
            ..Default::default()
        };
        let em = empowerment::compute(world, &cfg, None)?;
        let intervals: Vec<Option<Interval>> = em
            .states
            .iter()
            .map(|s| match run.empowerment {
                Empowerment::Discounted => s.discounted,
                Empowerment::Horizon(n) => s.horizons.get(&n).copied(),
            })
            .collect();
        let values: Vec<f64> = match run.empowerment {
            Empowerment::Discounted => em.discounted_values().unwrap_or_default(),
            Empowerment::Horizon(n) => em.horizon_values(n).unwrap_or_default(),
        };
        let intrinsic = normalise(&values, run.reward_normalisation)?;
        ctx.log(format!(
            "empowerment map ({:?}, {} cells) in {:.2} s",
            run.empowerment,
            world.num_states(),
            t0.elapsed().as_secs_f64()
        ));
        Ok(Maps {
            extrinsic: goal_reward(world, goal, GoalReward::Dense),
            grid: grid_msg(run, world),
            empowerment: empowerment_msg(run, world, values, &intervals, intrinsic.clone()),
            intrinsic,
        })
    }

    /// The reward map of a phase kind, and the batch's reward kind.
    pub fn of(&self, reward: PhaseReward) -> (&[f64], u8) {
        if reward == PhaseReward::Intrinsic {
            (&self.intrinsic, TransitionBatch::REWARD_INTRINSIC)
        } else {
            (&self.extrinsic, TransitionBatch::REWARD_EXTRINSIC)
        }
    }
}

/// Maps are data in the gridworld's frame (as the OccupancyGrid views).
fn in_map() -> MsgHeader {
    MsgHeader {
        frame_id: "map".into(),
        ..Default::default()
    }
}

fn grid_msg(run: &RunParams, world: &Gridworld) -> GridMap {
    let map = &world.map;
    GridMap {
        header: in_map(),
        name: map.name.clone(),
        rows: map.rows as u32,
        cols: map.cols as u32,
        walls: map.walls.iter().map(|&w| w as u8).collect(),
        slip: run.slip,
        start_row: map.start.map_or(-1, |s| s.0 as i32),
        start_col: map.start.map_or(-1, |s| s.1 as i32),
    }
}

fn empowerment_msg(
    run: &RunParams,
    world: &Gridworld,
    values: Vec<f64>,
    intervals: &[Option<Interval>],
    reward: Vec<f64>,
) -> EmpowermentMap {
    let bound = |f: fn(&Interval) -> f64| -> Vec<f64> {
        intervals
            .iter()
            .map(|i| i.as_ref().map_or(f64::NAN, f))
            .collect()
    };
    let (kind, horizon) = match run.empowerment {
        Empowerment::Discounted => (EmpowermentMap::KIND_DISCOUNTED, run.h),
        Empowerment::Horizon(n) => (EmpowermentMap::KIND_N_STEP, n),
    };
    EmpowermentMap {
        header: in_map(),
        map_name: world.map.name.clone(),
        slip: run.slip,
        units: "bits".into(),
        kind,
        horizon: horizon as u32,
        discount: run.lambda,
        cell_rows: world.cells.iter().map(|c| c.0 as u32).collect(),
        cell_cols: world.cells.iter().map(|c| c.1 as u32).collect(),
        values,
        lower: bound(|i| i.lower),
        upper: bound(|i| i.upper),
        reward,
    }
}

/// An OccupancyGrid view of a per-state value: walls 100, free cells
/// scaled 0–100.
pub(super) fn view(world: &Gridworld, free: &dyn Fn(usize) -> f64) -> OccupancyGrid {
    let map = &world.map;
    let mut cells = vec![100i8; map.rows * map.cols];
    for (s, &(r, c)) in world.cells.iter().enumerate() {
        cells[r * map.cols + c] = (free(s).clamp(0.0, 1.0) * 100.0).round() as i8;
    }
    OccupancyGrid::from_rows(map.rows, map.cols, &cells)
}

/// Visits of the last [`VISITS_WINDOW`] transitions, published every
/// [`VISITS_EVERY`] (the first view with the first batch).
pub(super) struct Visits {
    window: VecDeque<Vec<u32>>,
    in_window: usize,
    counts: Vec<u64>,
    pub next_view: Instant,
}

impl Visits {
    pub fn new(n_states: usize) -> Visits {
        Visits {
            window: VecDeque::new(),
            in_window: 0,
            counts: vec![0; n_states],
            next_view: Instant::now() + Duration::from_secs(3600),
        }
    }

    pub fn add(&mut self, states: &[u32]) {
        for &s in states {
            self.counts[s as usize] += 1;
        }
        self.in_window += states.len();
        self.window.push_back(states.to_vec());
        if self.window.len() == 1 {
            self.next_view = Instant::now();
        }
        while self.in_window > VISITS_WINDOW {
            let Some(old) = self.window.pop_front() else {
                break;
            };
            self.in_window -= old.len();
            for s in old {
                self.counts[s as usize] -= 1;
            }
        }
    }

    /// Publishes the view if it is due (`force`: now).
    pub fn publish(
        &mut self,
        world: &Gridworld,
        out: &mut Publisher<OccupancyGrid>,
        force: bool,
    ) -> Result<()> {
        if force || Instant::now() >= self.next_view {
            let top = self.counts.iter().copied().max().unwrap_or(0).max(1) as f64;
            out.publish(&mut view(world, &|s| self.counts[s] as f64 / top))?;
            self.next_view = Instant::now() + VISITS_EVERY;
        }
        Ok(())
    }
}
