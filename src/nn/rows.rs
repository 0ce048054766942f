//! Single-row kernels for MLPs evaluated one state at a time.
//!
//! Both kernels read rows of a row-major matrix `m` (width `w`):
//! - [`axpy_rows`]: acc += Σ_t v_t · m[r_t, :] — a hidden layer's forward
//!   over the nonzero inputs only (a ReLU zeroes about half), and one row of
//!   a weight gradient summed over the samples whose input is nonzero;
//! - [`dot_rows`]: d_t = m[r_t, :] · x — an input gradient, computed only
//!   where the activation lets gradient through.
//!
//! Skipping those zeros halves the multiply-adds a dense gemm would do. The
//! hot loops use AVX2+FMA when the CPU has them (checked at run time) and
//! portable loops otherwise; both give the same sums up to rounding.

use super::F;

/// Panics unless the first `used` entries of every addressed row lie in
/// `m`: the one check that makes the unchecked loads of the fast paths
/// sound. (Only `used ≤ w` are read, so `m` may be a strided view ending
/// mid-row, e.g. one field of a table of records.)
fn check_rows(rows: &[u32], m: &[F], w: usize, used: usize) {
    if let Some(max) = rows.iter().copied().max() {
        assert!(
            max as usize * w + used <= m.len(),
            "row index past the matrix"
        );
    }
}

/// Whether the CPU has what the `x86` fast paths are compiled for
/// (`target_feature(enable = "avx2,fma")`); detection is cached by std.
#[cfg(target_arch = "x86_64")]
fn simd() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// acc[j] += Σ_t vals[t] · m[rows[t]·w + j] for j < acc.len() ≤ w.
pub fn axpy_rows(rows: &[u32], vals: &[F], m: &[F], w: usize, acc: &mut [F]) {
    assert_eq!(rows.len(), vals.len());
    assert!(acc.len() <= w);
    check_rows(rows, m, w, acc.len());
    #[cfg(target_arch = "x86_64")]
    if simd() {
        // SAFETY: the CPU supports the features; indices were checked.
        unsafe { x86::axpy_rows(rows, vals, m, w, acc) };
        return;
    }
    axpy_rows_portable(rows, vals, m, w, acc, 0);
}

fn axpy_rows_portable(rows: &[u32], vals: &[F], m: &[F], w: usize, acc: &mut [F], from: usize) {
    let n = acc.len();
    for (&r, &v) in rows.iter().zip(vals) {
        let row = &m[r as usize * w + from..r as usize * w + n];
        for (a, &x) in acc[from..].iter_mut().zip(row) {
            *a += v * x;
        }
    }
}

/// out[t] = Σ_j m[rows[t]·w + j] · x[j], for j < x.len() ≤ w.
pub fn dot_rows(rows: &[u32], m: &[F], w: usize, x: &[F], out: &mut [F]) {
    assert_eq!(rows.len(), out.len());
    assert!(x.len() <= w);
    check_rows(rows, m, w, x.len());
    #[cfg(target_arch = "x86_64")]
    if simd() {
        // SAFETY: the CPU supports the features; indices were checked.
        unsafe { x86::dot_rows(rows, m, w, x, out) };
        return;
    }
    for (o, &r) in out.iter_mut().zip(rows) {
        let row = &m[r as usize * w..r as usize * w + x.len()];
        *o = row.iter().zip(x).map(|(a, b)| a * b).sum();
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::F;
    use std::arch::x86_64::*;

    const PREFETCH: usize = 4;

    /// 64 columns (8 registers) at a time, the rest 8 and then 1 at a time.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn axpy_rows(rows: &[u32], vals: &[F], m: &[F], w: usize, acc: &mut [F]) {
        let n = acc.len();
        let base = m.as_ptr();
        let out = acc.as_mut_ptr();
        let mut c = 0;
        while c + 64 <= n {
            let mut a = [_mm256_setzero_ps(); 8];
            for (r, reg) in a.iter_mut().enumerate() {
                *reg = _mm256_loadu_ps(out.add(c + 8 * r));
            }
            for (t, (&row, &v)) in rows.iter().zip(vals).enumerate() {
                let p = base.add(row as usize * w + c);
                // The rows are scattered: fetch the next one's block early.
                // (Wrapping: the block may run past the last row's end; a
                // prefetch never faults.)
                if let Some(&next) = rows.get(t + PREFETCH) {
                    let q = base.wrapping_add(next as usize * w + c) as *const i8;
                    for line in 0..4 {
                        _mm_prefetch::<_MM_HINT_T0>(q.wrapping_add(64 * line));
                    }
                }
                let v = _mm256_set1_ps(v);
                for (r, reg) in a.iter_mut().enumerate() {
                    *reg = _mm256_fmadd_ps(v, _mm256_loadu_ps(p.add(8 * r)), *reg);
                }
            }
            for (r, reg) in a.iter().enumerate() {
                _mm256_storeu_ps(out.add(c + 8 * r), *reg);
            }
            c += 64;
        }
        while c + 8 <= n {
            let mut a = _mm256_loadu_ps(out.add(c));
            for (&row, &v) in rows.iter().zip(vals) {
                let p = base.add(row as usize * w + c);
                a = _mm256_fmadd_ps(_mm256_set1_ps(v), _mm256_loadu_ps(p), a);
            }
            _mm256_storeu_ps(out.add(c), a);
            c += 8;
        }
        if c < n {
            super::axpy_rows_portable(rows, vals, m, w, acc, c);
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn hsum(v: __m256) -> F {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }

    /// Four rows at a time share each load of `x`.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn dot_rows(rows: &[u32], m: &[F], w: usize, x: &[F], out: &mut [F]) {
        let n = x.len();
        let full = n / 8 * 8;
        let base = m.as_ptr();
        let xp = x.as_ptr();
        let tail = |p: *const F| -> F { (full..n).map(|j| *p.add(j) * *xp.add(j)).sum() };
        let mut t = 0;
        while t + 4 <= rows.len() {
            let p: [*const F; 4] = std::array::from_fn(|q| base.add(rows[t + q] as usize * w));
            let mut a = [_mm256_setzero_ps(); 4];
            let mut j = 0;
            while j < full {
                let xv = _mm256_loadu_ps(xp.add(j));
                for q in 0..4 {
                    a[q] = _mm256_fmadd_ps(_mm256_loadu_ps(p[q].add(j)), xv, a[q]);
                }
                j += 8;
            }
            for q in 0..4 {
                out[t + q] = hsum(a[q]) + tail(p[q]);
            }
            t += 4;
        }
        while t < rows.len() {
            let p = base.add(rows[t] as usize * w);
            let mut a = _mm256_setzero_ps();
            let mut j = 0;
            while j < full {
                a = _mm256_fmadd_ps(_mm256_loadu_ps(p.add(j)), _mm256_loadu_ps(xp.add(j)), a);
                j += 8;
            }
            out[t] = hsum(a) + tail(p);
            t += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn matrix(rows: usize, w: usize) -> Vec<F> {
        (0..rows * w)
            .map(|i| ((i * 7919 % 1000) as F - 500.0) / 250.0)
            .collect()
    }

    /// Widths that exercise the 64-, 8- and 1-column paths.
    #[test]
    fn axpy_rows_matches_the_definition() {
        for w in [1usize, 7, 8, 64, 71, 136, 256] {
            let m = matrix(9, w);
            let rows = [3u32, 0, 8, 3, 5];
            let vals = [0.5, -1.25, 2.0, 0.75, -0.125];
            let mut acc: Vec<F> = (0..w).map(|j| j as F).collect();
            let mut want = acc.clone();
            for (&r, &v) in rows.iter().zip(&vals) {
                for j in 0..w {
                    want[j] += v * m[r as usize * w + j];
                }
            }
            axpy_rows(&rows, &vals, &m, w, &mut acc);
            for j in 0..w {
                assert!(
                    (acc[j] - want[j]).abs() <= 1e-4 * (1.0 + want[j].abs()),
                    "w {w} j {j}"
                );
            }
        }
    }

    #[test]
    fn dot_rows_matches_the_definition() {
        for w in [1usize, 7, 8, 64, 71, 256] {
            let m = matrix(9, w);
            let x: Vec<F> = (0..w).map(|j| (j as F * 0.37).sin()).collect();
            for n in 0..7 {
                let rows: Vec<u32> = (0..n).map(|t| (t * 5 % 9) as u32).collect();
                let mut out = vec![0.0; n];
                dot_rows(&rows, &m, w, &x, &mut out);
                for (t, &r) in rows.iter().enumerate() {
                    let want: F = (0..w).map(|j| m[r as usize * w + j] * x[j]).sum();
                    assert!(
                        (out[t] - want).abs() <= 1e-4 * (1.0 + want.abs()),
                        "w {w} n {n}"
                    );
                }
            }
        }
    }

    /// Rows of a strided view that ends mid-row (the last row is short).
    #[test]
    fn a_view_may_end_mid_row() {
        let (stride, at, used) = (80usize, 8usize, 64usize);
        let table = matrix(5, stride);
        let view = &table[at..];
        let rows = [4u32, 1, 4];
        let vals = [1.5, -0.5, 0.25];
        let mut acc = vec![0.0; used];
        axpy_rows(&rows, &vals, view, stride, &mut acc);
        let x: Vec<F> = (0..used).map(|j| j as F / 64.0).collect();
        let mut dots = vec![0.0; 3];
        dot_rows(&rows, view, stride, &x, &mut dots);
        for j in 0..used {
            let want: F = rows
                .iter()
                .zip(&vals)
                .map(|(&r, &v)| v * table[r as usize * stride + at + j])
                .sum();
            assert!((acc[j] - want).abs() <= 1e-4 * (1.0 + want.abs()));
        }
        for (t, &r) in rows.iter().enumerate() {
            let want: F = (0..used)
                .map(|j| table[r as usize * stride + at + j] * x[j])
                .sum();
            assert!((dots[t] - want).abs() <= 1e-4 * (1.0 + want.abs()));
        }
    }

    #[test]
    #[should_panic(expected = "row index past the matrix")]
    fn a_row_past_the_end_is_refused() {
        let m = matrix(2, 8);
        let mut acc = vec![0.0; 8];
        axpy_rows(&[2], &[1.0], &m, 8, &mut acc);
    }
}
