//! Observations: one-hot cell index, or an RGB image (SPEC §1.1).

use super::Gridworld;

/// Colours of the RGB observation.
pub const WALL_RGB: [u8; 3] = [128, 128, 128];
pub const FREE_RGB: [u8; 3] = [0, 0, 0];
pub const AGENT_RGB: [u8; 3] = [255, 0, 0];
pub const GOAL_RGB: [u8; 3] = [0, 255, 0];

/// One-hot vector of the agent's state (length = number of free cells).
pub fn one_hot(world: &Gridworld, state: usize) -> Vec<f32> {
    let mut v = vec![0.0; world.num_states()];
    v[state] = 1.0;
    v
}

/// Image height, width and channels for a pixels-per-cell scale.
pub fn rgb_shape(world: &Gridworld, pixels_per_cell: usize) -> (usize, usize, usize) {
    (
        world.map.rows * pixels_per_cell,
        world.map.cols * pixels_per_cell,
        3,
    )
}

/// Row-major HWC RGB image: walls grey, free black, agent red, goal green
/// (the agent is drawn over the goal when they coincide).
pub fn rgb(
    world: &Gridworld,
    agent: usize,
    goal: Option<usize>,
    pixels_per_cell: usize,
) -> Vec<u8> {
    let (h, w, _) = rgb_shape(world, pixels_per_cell);
    let mut img = vec![0u8; h * w * 3];
    let cols = world.map.cols;
    let paint = |img: &mut Vec<u8>, r: usize, c: usize, rgb: [u8; 3]| {
        for y in r * pixels_per_cell..(r + 1) * pixels_per_cell {
            for x in c * pixels_per_cell..(c + 1) * pixels_per_cell {
                img[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&rgb);
            }
        }
    };
    for r in 0..world.map.rows {
        for c in 0..cols {
            let col = if world.map.walls[r * cols + c] {
                WALL_RGB
            } else {
                FREE_RGB
            };
            paint(&mut img, r, c, col);
        }
    }
    if let Some(g) = goal {
        let (r, c) = world.cells[g];
        paint(&mut img, r, c, GOAL_RGB);
    }
    let (r, c) = world.cells[agent];
    paint(&mut img, r, c, AGENT_RGB);
    img
}

/// A batch of RGB observations as network input: one row per (agent, goal)
/// pair, channel-major (CHW) floats in [0, 1] — the layout `nn::cnn` reads.
pub fn rgb_batch_chw(
    world: &Gridworld,
    agents: &[usize],
    goals: &[Option<usize>],
    pixels_per_cell: usize,
) -> Vec<Vec<f32>> {
    let (h, w, _) = rgb_shape(world, pixels_per_cell);
    agents
        .iter()
        .zip(goals)
        .map(|(&a, &g)| {
            let img = rgb(world, a, g, pixels_per_cell);
            let mut chw = vec![0.0f32; 3 * h * w];
            for (i, px) in img.chunks_exact(3).enumerate() {
                for c in 0..3 {
                    chw[c * h * w + i] = px[c] as f32 / 255.0;
                }
            }
            chw
        })
        .collect()
}

/// Renders CHW float observations fast: the walls are drawn once, each
/// observation copies that background and paints goal and agent.
#[derive(Debug, Clone)]
pub struct RgbRenderer {
    background: Vec<f32>,
    cells: Vec<(usize, usize)>,
    ppc: usize,
    h: usize,
    w: usize,
}

impl RgbRenderer {
    pub fn new(world: &Gridworld, pixels_per_cell: usize) -> RgbRenderer {
        let ppc = pixels_per_cell.max(1);
        let (h, w, _) = rgb_shape(world, ppc);
        let img = rgb(world, 0, None, ppc);
        let mut background = vec![0.0f32; 3 * h * w];
        for (i, px) in img.chunks_exact(3).enumerate() {
            for c in 0..3 {
                background[c * h * w + i] = px[c] as f32 / 255.0;
            }
        }
        let mut r = RgbRenderer {
            background,
            cells: world.cells.clone(),
            ppc,
            h,
            w,
        };
        // `rgb` drew an agent at state 0; paint that cell free again.
        let bg = r.background.clone();
        let mut clean = bg;
        r.paint(&mut clean, 0, FREE_RGB);
        r.background = clean;
        r
    }

    /// (channels, height, width).
    pub fn shape(&self) -> (usize, usize, usize) {
        (3, self.h, self.w)
    }

    /// Floats per observation.
    pub fn len(&self) -> usize {
        3 * self.h * self.w
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn paint(&self, out: &mut [f32], state: usize, rgb: [u8; 3]) {
        let (r, c) = self.cells[state];
        let hw = self.h * self.w;
        for y in r * self.ppc..(r + 1) * self.ppc {
            for x in c * self.ppc..(c + 1) * self.ppc {
                for (ch, &v) in rgb.iter().enumerate() {
                    out[ch * hw + y * self.w + x] = v as f32 / 255.0;
                }
            }
        }
    }

    /// Writes the observation of (agent, goal) into `out` (len() floats),
    /// identical to [`rgb_batch_chw`].
    pub fn fill(&self, agent: usize, goal: Option<usize>, out: &mut [f32]) {
        out.copy_from_slice(&self.background);
        if let Some(g) = goal {
            self.paint(out, g, GOAL_RGB);
        }
        self.paint(out, agent, AGENT_RGB);
    }
}
