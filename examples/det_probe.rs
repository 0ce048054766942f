use empower::empowerment::deterministic::*;
use empower::gridworld::*;
use rayon::prelude::*;
use std::time::Instant;
fn main() {
    let w = Gridworld::new(GridMap::load("paper").unwrap(), 0.0).unwrap();
    for _ in 0..3 {
        let t = Instant::now();
        let d = all_distances(&w);
        let t1 = t.elapsed();
        let b: Vec<Vec<u32>> = (0..w.num_states())
            .into_par_iter()
            .map(|s| ball_sizes(&d, s, 33))
            .collect();
        let t2 = t.elapsed();
        let p: Vec<[f64; 5]> = (0..w.num_states())
            .into_par_iter()
            .map(|s| policy(&w, &d, s, 33))
            .collect();
        let t3 = t.elapsed();
        println!(
            "dist {:?} balls {:?} policy {:?} {}",
            t1,
            t2 - t1,
            t3 - t2,
            b.len() + p.len()
        );
    }
}
