//! Gridworld: parsing errors, kernel, distances, rewards, observations, VI.

use empower::gridworld::observation::{one_hot, rgb, AGENT_RGB, GOAL_RGB, WALL_RGB};
use empower::gridworld::rewards::{
    goal_reward, normalise, GoalReward, NormalisationError, RewardNormalisation,
};
use empower::gridworld::value_iteration::optimal_return;
use empower::gridworld::{Action, Gridworld, Map, MapError, ACTIONS};

fn parse(s: &str) -> Result<Map, MapError> {
    Map::parse(s, "test.txt")
}

#[test]
fn malformed_maps_name_line_and_column() {
    let e = parse("; c\n...\n..\n").unwrap_err();
    assert!(
        matches!(
            e,
            MapError::Ragged {
                line: 3,
                column: 3,
                found: 2,
                expected: 3,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("line 3, column 3"), "{e}");
    let e = parse("..\n.x\n").unwrap_err();
    assert!(
        matches!(
            e,
            MapError::UnknownChar {
                line: 2,
                column: 2,
                ch: 'x',
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("test.txt: line 2, column 2"), "{e}");
    let e = parse("; only a comment\n\n").unwrap_err();
    assert!(matches!(e, MapError::Empty { .. }), "{e:?}");
    assert!(e.to_string().contains("line 2, column 1"), "{e}");
    let e = parse("").unwrap_err();
    assert!(
        matches!(
            e,
            MapError::Empty {
                line: 1,
                column: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let e = parse(";x\n###\n###\n").unwrap_err();
    assert!(
        matches!(
            e,
            MapError::NoFreeCell {
                line: 2,
                column: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let e = parse("S.\n.S\n").unwrap_err();
    assert!(
        matches!(
            e,
            MapError::DuplicateStart {
                line: 2,
                column: 2,
                first_line: 1,
                first_column: 1,
                ..
            }
        ),
        "{e:?}"
    );
    let e = Map::load("/nonexistent/map.txt").unwrap_err();
    assert!(e.to_string().contains("paper"), "{e}");
}

#[test]
fn comments_do_not_count_as_rows() {
    let m = parse("; header\n#.S\n; mid\n...\n").unwrap();
    assert_eq!((m.rows, m.cols), (2, 3));
    assert_eq!(m.start, Some((0, 2)));
    assert!(m.walls[0] && !m.walls[1]);
}

#[test]
fn shipped_maps() {
    let large = Gridworld::new(Map::load("large").unwrap(), 0.0).unwrap();
    assert_eq!(large.num_states(), 835);
    assert!(
        large.distances(0).iter().all(|&d| d != u32::MAX),
        "large map is connected"
    );
    let fr = Gridworld::new(Map::load("four_rooms").unwrap(), 0.0).unwrap();
    assert_eq!(fr.num_states(), 104);
    assert!(fr.distances(0).iter().all(|&d| d != u32::MAX));
    let open = Gridworld::new(Map::load("open").unwrap(), 0.0).unwrap();
    assert_eq!(open.num_states(), open.map.rows * open.map.cols);
}

/// The paper's map as the paper describes it (835 runs = 5 seeds × 167
/// goals; E_32 "mostly uniform ... most other states can be reached from
/// any state in a horizon of 32 steps"), checked by BFS distances alone.
#[test]
fn paper_map_has_167_cells_most_within_32_moves() {
    let w = Gridworld::new(Map::load("paper").unwrap(), 0.0).unwrap();
    let n = w.num_states();
    assert_eq!(n, 167);
    let mut ball5 = std::collections::BTreeSet::new();
    for s in 0..n {
        let d = w.distances(s);
        assert!(d.iter().all(|&x| x != u32::MAX), "paper map is connected");
        let within32 = d.iter().filter(|&&x| x <= 32).count();
        assert!(
            within32 * 10 >= n * 9,
            "cell {s}: only {within32} of {n} cells within 32 moves"
        );
        ball5.insert(d.iter().filter(|&&x| x <= 5).count());
    }
    // E_5 = log2 |ball of radius 5| must vary across cells.
    assert!(ball5.len() > 10, "5-step balls: {ball5:?}");
}

#[test]
fn kernel_rows_sum_to_one_walls_stay_stay_never_slips() {
    let map = Map::load("four_rooms").unwrap();
    for p in [0.0, 0.2, 0.4, 1.0 / 3.0, 1.0] {
        let w = Gridworld::new(map.clone(), p).unwrap();
        for s in 0..w.num_states() {
            for a in ACTIONS {
                let row = w.kernel(s, a);
                let sum: f64 = row.iter().map(|e| e.1).sum();
                assert!((sum - 1.0).abs() < 1e-12, "p {p} s {s} {a:?}: {sum}");
            }
            assert_eq!(w.kernel(s, Action::Stay), vec![(s, 1.0)]);
        }
    }
    // Top-left interior corner (1,1): up and left are walls.
    let w = Gridworld::new(map, 0.2).unwrap();
    let s = w.state_of(1, 1).unwrap();
    let right = w.state_of(1, 2).unwrap();
    let down = w.state_of(2, 1).unwrap();
    let up = w.kernel(s, Action::Up);
    // Up: intended blocked (stay 0.8), slips left (blocked, stay 0.1) and right (0.1).
    assert!(
        up.contains(&(s, 0.9)) || up.iter().any(|&(t, p)| t == s && (p - 0.9).abs() < 1e-12),
        "{up:?}"
    );
    assert!(
        up.iter()
            .any(|&(t, p)| t == right && (p - 0.1).abs() < 1e-12),
        "{up:?}"
    );
    let r = w.kernel(s, Action::Right);
    assert!(
        r.iter()
            .any(|&(t, p)| t == right && (p - 0.8).abs() < 1e-12),
        "{r:?}"
    );
    assert!(
        r.iter().any(|&(t, p)| t == down && (p - 0.1).abs() < 1e-12),
        "{r:?}"
    );
    assert!(
        r.iter().any(|&(t, p)| t == s && (p - 0.1).abs() < 1e-12),
        "{r:?}"
    );
    assert_eq!(
        w.rational_slip().map(|r| (r.intended, r.side, r.denom)),
        Some((8, 1, 10))
    );
    let w4 = Gridworld::new(w.map.clone(), 0.4).unwrap();
    assert_eq!(
        w4.rational_slip().map(|r| (r.intended, r.side, r.denom)),
        Some((3, 1, 5))
    );
    assert!(Gridworld::new(w.map.clone(), 1.5).is_err());
}

#[test]
fn distances_match_floyd_warshall() {
    let w = Gridworld::new(Map::load("four_rooms").unwrap(), 0.0).unwrap();
    let n = w.num_states();
    let inf = u32::MAX / 4;
    let mut d = vec![vec![inf; n]; n];
    for (s, row) in d.iter_mut().enumerate() {
        row[s] = 0;
        for a in ACTIONS {
            let t = w.step_det(s, a);
            if t != s {
                row[t] = 1;
            }
        }
    }
    for k in 0..n {
        for i in 0..n {
            for j in 0..n {
                if d[i][k] + d[k][j] < d[i][j] {
                    d[i][j] = d[i][k] + d[k][j];
                }
            }
        }
    }
    for s in [0, 17, 50, n - 1] {
        assert_eq!(w.distances(s), d[s]);
    }
}

#[test]
fn rewards_and_value_iteration() {
    let w = Gridworld::new(Map::load("open").unwrap(), 0.0).unwrap();
    let g = w.state_of(5, 5).unwrap();
    let dense = goal_reward(&w, g, GoalReward::Dense);
    assert_eq!(dense[g], 1.0);
    let corner = w.state_of(0, 0).unwrap();
    assert_eq!(dense[corner], 0.0); // farthest cell (distance 10)
    assert!((dense[w.state_of(5, 6).unwrap()] - 0.9).abs() < 1e-12);
    let sparse = goal_reward(&w, g, GoalReward::Sparse);
    assert_eq!(sparse.iter().sum::<f64>(), 1.0);
    // Sparse, undiscounted, 32 steps, deterministic: reach in d steps then stay.
    let v = optimal_return(&w, &sparse, 32, 1.0, &[corner]);
    assert!((v - (32.0 - 10.0 + 1.0)).abs() < 1e-9, "{v}");
    let minmax = normalise(&[2.0, 4.0, 3.0], RewardNormalisation::Minmax).unwrap();
    assert_eq!(minmax, vec![0.0, 1.0, 0.5]);
    let max = normalise(&[2.0, 4.0, 3.0], RewardNormalisation::Max).unwrap();
    assert_eq!(max, vec![0.5, 1.0, 0.75]);
    // A flat map: max keeps it flat (all 1), minmax refuses it.
    let flat = [7.0; 3];
    assert_eq!(
        normalise(&flat, RewardNormalisation::Max).unwrap(),
        [1.0; 3]
    );
    assert_eq!(
        normalise(&flat, RewardNormalisation::Minmax),
        Err(NormalisationError::Flat(7.0))
    );
    assert_eq!(
        normalise(&[0.0], RewardNormalisation::Max),
        Err(NormalisationError::NoEmpowerment(0.0))
    );
    // Discounted, sparse: Σ_{t=d-1..T-1} γ^t.
    let gam: f64 = 0.9;
    let expected: f64 = (9..32).map(|t| gam.powi(t)).sum();
    let v = optimal_return(&w, &sparse, 32, gam, &[corner]);
    assert!((v - expected).abs() < 1e-9);
}

#[test]
fn observations() {
    let w = Gridworld::new(Map::load("small").unwrap(), 0.0).unwrap();
    let oh = one_hot(&w, 3);
    assert_eq!(oh.iter().sum::<f32>(), 1.0);
    assert_eq!(oh[3], 1.0);
    let ppc = 3;
    let (agent, goal) = (0, w.num_states() - 1);
    let img = rgb(&w, agent, Some(goal), ppc);
    let width = w.map.cols * ppc;
    let px = |r: usize, c: usize| {
        let i = ((r * ppc + 1) * width + c * ppc + 1) * 3;
        [img[i], img[i + 1], img[i + 2]]
    };
    let (ar, ac) = w.cells[agent];
    let (gr, gc) = w.cells[goal];
    assert_eq!(px(ar, ac), AGENT_RGB);
    assert_eq!(px(gr, gc), GOAL_RGB);
    assert_eq!(px(0, 0), WALL_RGB);
    assert_eq!(img.len(), w.map.rows * ppc * width * 3);
}

#[test]
fn rgb_batches_are_chw_in_unit_range() {
    use empower::gridworld::observation::rgb_batch_chw;
    let w = Gridworld::new(Map::load("small").unwrap(), 0.0).unwrap();
    let ppc = 2;
    let (h, wd) = (w.map.rows * ppc, w.map.cols * ppc);
    let b = rgb_batch_chw(&w, &[0, 3], &[Some(5), None], ppc);
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].len(), 3 * h * wd);
    let (ar, ac) = w.cells[0];
    let i = (ar * ppc) * wd + ac * ppc;
    // Agent is red: R = 1, G = 0, B = 0 at its pixel.
    assert_eq!(
        (b[0][i], b[0][h * wd + i], b[0][2 * h * wd + i]),
        (1.0, 0.0, 0.0)
    );
    let (gr, gc) = w.cells[5];
    let j = (gr * ppc) * wd + gc * ppc;
    assert_eq!((b[0][j], b[0][h * wd + j]), (0.0, 1.0));
    // No goal drawn in the second observation.
    assert_eq!(b[1][h * wd + j], 0.0);
    assert!(b.iter().flatten().all(|&v| (0.0..=1.0).contains(&v)));
}

#[test]
fn fast_renderer_matches_reference_images() {
    use empower::gridworld::observation::{rgb_batch_chw, RgbRenderer};
    let w = Gridworld::new(Map::load("small").unwrap(), 0.0).unwrap();
    for ppc in [1, 2] {
        let r = RgbRenderer::new(&w, ppc);
        let mut out = vec![0.0; r.len()];
        for agent in 0..w.num_states() {
            for goal in [None, Some(0), Some(w.num_states() - 1), Some(agent)] {
                r.fill(agent, goal, &mut out);
                let want = &rgb_batch_chw(&w, &[agent], &[goal], ppc)[0];
                assert_eq!(&out, want, "agent {agent} goal {goal:?} ppc {ppc}");
            }
        }
    }
}
