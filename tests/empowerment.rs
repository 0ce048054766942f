//! Empowerment engine against independent brute force.

use empower::empowerment::{
    capacity, compute, BaOptions, Channel, Discount, EmpowermentConfig, PiStar,
};
use empower::gridworld::{Gridworld, Map, ACTIONS};
use std::collections::HashSet;

fn world(name: &str, slip: f64) -> Gridworld {
    Gridworld::new(Map::load(name).unwrap(), slip).unwrap()
}

/// Endpoints of all 5^n deterministic sequences, by explicit enumeration.
fn brute_reachable(w: &Gridworld, s: usize, n: usize) -> usize {
    let mut set = HashSet::new();
    set.insert(s);
    for _ in 0..n {
        let mut next = HashSet::new();
        for &u in &set {
            for a in ACTIONS {
                next.insert(w.step_det(u, a));
            }
        }
        set = next;
    }
    set.len()
}

/// All 5^n rows of the n-step channel, without any merging.
fn naive_rows(w: &Gridworld, s: usize, n: usize) -> Vec<Vec<f64>> {
    let mut rows = vec![{
        let mut d = vec![0.0; w.num_states()];
        d[s] = 1.0;
        d
    }];
    for _ in 0..n {
        let mut next = Vec::with_capacity(rows.len() * 5);
        for d in &rows {
            for a in ACTIONS {
                let mut e = vec![0.0; w.num_states()];
                for (u, &pu) in d.iter().enumerate() {
                    if pu > 0.0 {
                        for (t, p) in w.kernel(u, a) {
                            e[t] += pu * p;
                        }
                    }
                }
                next.push(e);
            }
        }
        rows = next;
    }
    rows
}

fn cfg(slip: f64, horizons: Vec<usize>, tol: f64) -> EmpowermentConfig {
    EmpowermentConfig {
        slip,
        horizons,
        discounted: None,
        tol_bits: tol,
        ..Default::default()
    }
}

#[test]
fn deterministic_is_log_ball_size_brute_force() {
    for name in ["small", "four_rooms"] {
        let w = world(name, 0.0);
        let m = compute(&w, &cfg(0.0, vec![1, 2, 3, 4, 5], 1e-4), None).unwrap();
        for s in 0..w.num_states() {
            let mut prev = -1.0;
            for n in 1..=5 {
                let e = m.states[s].horizons[&n].value;
                assert!(
                    (e - (brute_reachable(&w, s, n) as f64).log2()).abs() < 1e-12,
                    "{name} s {s} n {n}"
                );
                assert!(e >= prev, "non-decreasing");
                prev = e;
            }
            let (r, c) = w.cells[s];
            let free_nb = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
                .iter()
                .filter(|(dr, dc)| {
                    w.map
                        .is_free(r as isize + *dr as isize, c as isize + *dc as isize)
                })
                .count();
            assert!((m.states[s].horizons[&1].value - ((1 + free_nb) as f64).log2()).abs() < 1e-12);
            let p: f64 = m.states[s].policy.iter().sum();
            assert!((p - 1.0).abs() < 1e-12);
        }
    }
}

#[test]
fn deterministic_policy_achieves_capacity() {
    // Uniform over endpoints needs, in the open interior at n = 1, a uniform policy.
    let w = world("open", 0.0);
    let c = w.state_of(5, 5).unwrap();
    let m = compute(&w, &cfg(0.0, vec![1], 1e-4), None).unwrap();
    for p in m.states[c].policy {
        assert!((p - 0.2).abs() < 1e-12);
    }
}

/// π* (`ba`, the default) is the first-action marginal of what the
/// general Blahut–Arimoto solver returns for the explicit channel of all
/// 5^n action sequences from the uniform input; `split` is a different
/// capacity-achieving choice, so the two differ somewhere.
#[test]
fn ba_pi_star_is_blahut_arimotos_output_on_every_sequence() {
    for (name, n) in [("small", 2), ("small", 4), ("four_rooms", 3)] {
        let w = world(name, 0.0);
        let mut c = cfg(0.0, vec![n], 1e-9);
        c.policy_horizon = Some(n);
        let ours = compute(&w, &c, None).unwrap();
        c.pi_star = PiStar::Split;
        let split = compute(&w, &c, None).unwrap();
        let mut largest_gap: f64 = 0.0;
        for s in 0..w.num_states() {
            let rows = naive_rows(&w, s, n);
            let ba = capacity(
                &Channel::from_dense(&rows),
                &BaOptions {
                    tol_bits: 1e-9,
                    ..Default::default()
                },
            );
            // Sequence x's first action is its most significant base-5 digit.
            let per_first = rows.len() / 5;
            let mut marginal = [0.0; 5];
            for (x, p) in ba.input.iter().enumerate() {
                marginal[x / per_first] += p;
            }
            for (a, &want) in marginal.iter().enumerate() {
                let got = ours.states[s].policy[a];
                assert!(
                    (got - want).abs() < 1e-9,
                    "{name}, n = {n}, state {s}, action {a}: {got} vs BA's {want}"
                );
                largest_gap = largest_gap.max((split.states[s].policy[a] - got).abs());
            }
        }
        assert!(
            largest_gap > 1e-3,
            "{name}, n = {n}: split equals BA ({largest_gap})"
        );
    }
}

#[test]
fn discounted_sum_matches_definition() {
    let w = world("four_rooms", 0.0);
    let d = Discount { lambda: 0.9, h: 6 };
    let c = EmpowermentConfig {
        horizons: vec![],
        discounted: Some(d),
        ..Default::default()
    };
    let m = compute(&w, &c, None).unwrap();
    for s in [0, 40, 103] {
        let expected: f64 = (0..=6)
            .map(|k| 0.9f64.powi(k) * (brute_reachable(&w, s, k as usize + 1) as f64).log2())
            .sum();
        assert!((m.states[s].discounted.unwrap().value - expected).abs() < 1e-9);
    }
}

fn naive_capacity(w: &Gridworld, s: usize, n: usize) -> (f64, usize) {
    let rows = naive_rows(w, s, n);
    let ch = Channel::from_dense(&rows);
    (
        capacity(
            &ch,
            &BaOptions {
                tol_bits: 1e-9,
                max_iter: 1_000_000,
            },
        )
        .value,
        rows.len(),
    )
}

#[test]
fn stochastic_dedup_matches_naive_enumeration() {
    // Exact u128 path (p = 0.2, 0.4) and quantised f64 path (irrational-ish p).
    for slip in [0.2, 0.4, 0.123_456_789] {
        let w = world("small", slip);
        assert_eq!(w.rational_slip().is_some(), slip != 0.123_456_789);
        let m = compute(&w, &cfg(slip, vec![1, 2, 3, 4], 1e-8), None).unwrap();
        for s in 0..w.num_states() {
            for n in 1..=4 {
                let (exact, _) = naive_capacity(&w, s, n);
                let iv = m.states[s].horizons[&n];
                assert!(iv.exact);
                assert!(
                    (iv.value - exact).abs() < 1e-6,
                    "slip {slip} s {s} n {n}: {} vs {}",
                    iv.value,
                    exact
                );
                assert!(iv.lower <= exact + 1e-8 && exact <= iv.upper + 1e-8);
            }
        }
        // Merging: strictly fewer rows than sequences from n = 2 on (the
        // small map's walls make some moves equal to `stay` already at n = 1).
        assert!(m.stats[0].rows_max <= 5);
        for st in m.stats.iter().skip(1) {
            assert!(
                (st.rows_max as f64) < st.sequences,
                "n {}: {} rows",
                st.horizon,
                st.rows_max
            );
        }
    }
}

#[test]
fn walls_break_symmetry_and_dedup_counts_distinct_rows() {
    // Count distinct naive rows independently (exact rational keys) and compare.
    let w = world("small", 0.2);
    let m = compute(&w, &cfg(0.2, vec![3], 1e-6), None).unwrap();
    let total_naive_distinct: usize = {
        // per class rows: compare the max over states of distinct naive rows
        (0..w.num_states())
            .map(|s| {
                let rows = naive_rows(&w, s, 3);
                let keys: HashSet<Vec<i64>> = rows
                    .iter()
                    .map(|r| r.iter().map(|p| (p * 1e9).round() as i64).collect())
                    .collect();
                keys.len()
            })
            .max()
            .unwrap()
    };
    assert_eq!(m.stats[0].rows_max, total_naive_distinct);
    assert!(total_naive_distinct < 125);
}

#[test]
fn symmetric_states_share_values_and_policies_map_back() {
    let w = world("open", 0.2);
    let m = compute(&w, &cfg(0.2, vec![3], 1e-8), None).unwrap();
    // Corners are one class under the 8 symmetries.
    let corners = [(0, 0), (0, 10), (10, 0), (10, 10)].map(|(r, c)| w.state_of(r, c).unwrap());
    let v0 = m.states[corners[0]].horizons[&3].value;
    for &c in &corners {
        let (exact, _) = naive_capacity(&w, c, 3);
        assert!((m.states[c].horizons[&3].value - v0).abs() < 1e-12);
        assert!((v0 - exact).abs() < 1e-6);
    }
    // The top-left corner's π* cannot favour moving into the outer walls more
    // than the bottom-right's mirrored actions: check the mapping is a mirror.
    let tl = m.states[corners[0]].policy;
    let br = m.states[corners[3]].policy;
    // up<->down, left<->right under the 180° rotation (or the diagonal reflection).
    let rot = [br[1], br[0], br[3], br[2], br[4]];
    let refl = [br[3], br[2], br[1], br[0], br[4]];
    let close = |a: [f64; 5], b: [f64; 5]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9);
    assert!(
        close(tl, rot) || close(tl, refl) || close(tl, [tl[2], tl[3], tl[0], tl[1], tl[4]]),
        "{tl:?} vs {br:?}"
    );
    // Moving into walls from the top-left corner is the same as staying:
    // mass on up/left should not exceed that on down/right.
    assert!(tl[1] + tl[3] >= tl[0] + tl[2] - 1e-9, "{tl:?}");
}

#[test]
fn certified_intervals_contain_exact_values() {
    let w = world("four_rooms", 0.2);
    let exact = compute(&w, &cfg(0.2, vec![1, 2, 3, 4, 5, 6], 1e-6), None).unwrap();
    let small_budget = EmpowermentConfig {
        max_nnz: 150,
        beam_rows: 8,
        ..cfg(0.2, vec![1, 2, 3, 4, 5, 6], 1e-6)
    };
    let bounded = compute(&w, &small_budget, None).unwrap();
    let mut intervals = 0;
    for s in 0..w.num_states() {
        for n in 1..=6 {
            let e = exact.states[s].horizons[&n];
            let b = bounded.states[s].horizons[&n];
            assert!(e.exact);
            if !b.exact {
                intervals += 1;
            }
            assert!(
                b.lower <= e.upper + 1e-9,
                "s {s} n {n}: lower {} > exact {}",
                b.lower,
                e.value
            );
            assert!(
                b.upper >= e.lower - 1e-9,
                "s {s} n {n}: upper {} < exact {}",
                b.upper,
                e.value
            );
        }
    }
    assert!(
        intervals > 100,
        "budget should force intervals, got {intervals}"
    );
}

#[test]
fn bad_requests_are_errors() {
    let w = world("small", 0.2);
    assert!(compute(&w, &cfg(0.2, vec![0], 1e-4), None).is_err());
    assert!(compute(&w, &cfg(0.2, vec![2], -1.0), None).is_err());
    assert!(compute(&w, &cfg(0.2, vec![], 1e-4), None).is_err());
}
