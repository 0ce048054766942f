//! BA against channels with known capacities (SPEC §1.2 fixtures).

use empower::empowerment::{capacity, BaOptions, Channel};

fn h2(p: f64) -> f64 {
    -(p * p.log2() + (1.0 - p) * (1.0 - p).log2())
}

fn check(rows: &[Vec<f64>], exact: f64, tol: f64) -> Vec<f64> {
    let ch = Channel::from_dense(rows);
    let r = capacity(
        &ch,
        &BaOptions {
            tol_bits: tol,
            ..Default::default()
        },
    );
    assert!(
        r.upper - r.lower <= tol,
        "gap {} > tol {}",
        r.upper - r.lower,
        tol
    );
    assert!(
        r.lower <= exact + 1e-12 && exact <= r.upper + 1e-12,
        "[{}, {}] does not bracket {}",
        r.lower,
        r.upper,
        exact
    );
    assert!(
        (r.value - exact).abs() <= tol + 1e-12,
        "value {} vs {}",
        r.value,
        exact
    );
    let s: f64 = r.input.iter().sum();
    assert!((s - 1.0).abs() < 1e-9);
    r.input
}

#[test]
fn bsc_0_2() {
    let c = 1.0 - h2(0.2);
    assert!((c - 0.278072).abs() < 1e-6);
    let p = check(&[vec![0.8, 0.2], vec![0.2, 0.8]], c, 1e-4);
    assert!((p[0] - 0.5).abs() < 1e-6);
    check(&[vec![0.8, 0.2], vec![0.2, 0.8]], c, 1e-9);
}

#[test]
fn bec_0_2() {
    check(&[vec![0.8, 0.2, 0.0], vec![0.0, 0.2, 0.8]], 0.8, 1e-4);
    check(&[vec![0.8, 0.2, 0.0], vec![0.0, 0.2, 0.8]], 0.8, 1e-10);
}

#[test]
fn z_channel_value_and_input() {
    let c = 1.25f64.log2();
    assert!((c - 0.321928).abs() < 1e-6);
    let p = check(&[vec![1.0, 0.0], vec![0.5, 0.5]], c, 1e-10);
    assert!(
        (p[0] - 0.6).abs() < 1e-4 && (p[1] - 0.4).abs() < 1e-4,
        "input {p:?}"
    );
}

#[test]
fn three_by_three_with_unused_input() {
    let rows = vec![
        vec![0.6, 0.3, 0.1],
        vec![0.7, 0.1, 0.2],
        vec![0.5, 0.05, 0.45],
    ];
    // 0.161632 in the SPEC, to 6 decimals; more digits from a long plain BA run.
    let exact = 0.161_631_860_956_243_5;
    assert!((exact - 0.161632f64).abs() < 5e-7);
    check(&rows, exact, 1e-4);
    let p = check(&rows, exact, 1e-10);
    assert!((p[0] - 0.501735).abs() < 1e-4, "{p:?}");
    assert!(p[1] < 1e-4, "{p:?}");
    assert!((p[2] - 0.498265).abs() < 1e-4, "{p:?}");
}

#[test]
fn noiseless_channels_are_log_inputs() {
    for n in [1usize, 2, 5, 7, 16] {
        let rows: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
            .collect();
        check(&rows, (n as f64).log2(), 1e-6);
    }
    // Duplicated inputs do not add capacity.
    check(&[vec![1.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]], 1.0, 1e-6);
}

#[test]
fn useless_channel_has_zero_capacity() {
    check(&[vec![0.3, 0.7], vec![0.3, 0.7], vec![0.3, 0.7]], 0.0, 1e-8);
}
