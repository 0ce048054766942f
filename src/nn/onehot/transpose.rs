//! Matrix transposition between the one-hot net's storage layout and
//! [`crate::nn::Mlp`]'s (checkpoints, experiments, weights in the `mlp-v1`
//! layout; weights messages travel in the storage layout since 2026-12-24,
//! where each was transposed twice), 1.1 MB for the paper's 2×256 net on
//! 835 states, so on x86 with AVX it moves 8 × 8 blocks through registers;
//! elsewhere it falls back to cache-sized blocks of scalar copies.

use crate::nn::F;

/// `dst` (cols × rows, column-major) = transpose of `src` (rows × cols,
/// column-major): `dst[c + r·cols] = src[r + c·rows]`.
pub fn transpose_into(src: &[F], rows: usize, cols: usize, dst: &mut [F]) {
    assert!(src.len() == rows * cols && dst.len() == rows * cols);
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU has AVX (checked) and the lengths are asserted.
        unsafe { x86::transpose_into(src, rows, cols, dst) };
        return;
    }
    scalar_blocks(src, rows, cols, dst);
}

/// The scalar transpose (no AVX).
fn scalar_blocks(src: &[F], rows: usize, cols: usize, dst: &mut [F]) {
    // 32 × 32 blocks, each destination row written contiguously: measured
    // 1.9× (835 × 256) to 2.2× (256 × 256) faster than 16 × 16 blocks.
    const B: usize = 32;
    for c0 in (0..cols).step_by(B) {
        let ce = (c0 + B).min(cols);
        for r0 in (0..rows).step_by(B) {
            for r in r0..(r0 + B).min(rows) {
                for c in c0..ce {
                    dst[c + r * cols] = src[r + c * rows];
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::F;
    use std::arch::x86_64::*;

    /// 8 × 8 register blocks over the largest multiple-of-8 corner, the
    /// scalar path for the edges.
    #[target_feature(enable = "avx")]
    pub unsafe fn transpose_into(src: &[F], rows: usize, cols: usize, dst: &mut [F]) {
        let (r8, c8) = (rows / 8 * 8, cols / 8 * 8);
        let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
        for c0 in (0..c8).step_by(8) {
            for r0 in (0..r8).step_by(8) {
                // SAFETY: r0 + 8 ≤ rows and c0 + 8 ≤ cols: every load reads
                // src[r0 .. r0 + 8 + (c0 + k)·rows] and every store writes
                // dst[c0 .. c0 + 8 + (r0 + k)·cols], inside rows · cols.
                block(s.add(r0 + c0 * rows), rows, d.add(c0 + r0 * cols), cols);
            }
        }
        if r8 < rows || c8 < cols {
            // Rows past r8 (every column) and columns past c8 (every row).
            edges(src, rows, cols, dst, r8, c8);
        }
    }

    /// The cells with row ≥ r8 or column ≥ c8.
    fn edges(src: &[F], rows: usize, cols: usize, dst: &mut [F], r8: usize, c8: usize) {
        for c in 0..cols {
            let r_start = if c < c8 { r8 } else { 0 };
            for r in r_start..rows {
                dst[c + r * cols] = src[r + c * rows];
            }
        }
    }

    /// Transposes the 8 × 8 block whose 8 source lines (8 values each)
    /// start at `s`, `s + ss`, …, into 8 destination lines at `d`,
    /// `d + ds`, ….
    #[target_feature(enable = "avx")]
    unsafe fn block(s: *const F, ss: usize, d: *mut F, ds: usize) {
        let v: [__m256; 8] = std::array::from_fn(|k| _mm256_loadu_ps(s.add(k * ss)));
        // Interleave pairs of lines, then pairs of pairs within each
        // 128-bit half, then swap the halves across.
        let t0 = _mm256_unpacklo_ps(v[0], v[1]);
        let t1 = _mm256_unpackhi_ps(v[0], v[1]);
        let t2 = _mm256_unpacklo_ps(v[2], v[3]);
        let t3 = _mm256_unpackhi_ps(v[2], v[3]);
        let t4 = _mm256_unpacklo_ps(v[4], v[5]);
        let t5 = _mm256_unpackhi_ps(v[4], v[5]);
        let t6 = _mm256_unpacklo_ps(v[6], v[7]);
        let t7 = _mm256_unpackhi_ps(v[6], v[7]);
        let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
        let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
        let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
        let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
        let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
        let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
        let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
        let out = [
            _mm256_permute2f128_ps::<0x20>(u0, u4),
            _mm256_permute2f128_ps::<0x20>(u1, u5),
            _mm256_permute2f128_ps::<0x20>(u2, u6),
            _mm256_permute2f128_ps::<0x20>(u3, u7),
            _mm256_permute2f128_ps::<0x31>(u0, u4),
            _mm256_permute2f128_ps::<0x31>(u1, u5),
            _mm256_permute2f128_ps::<0x31>(u2, u6),
            _mm256_permute2f128_ps::<0x31>(u3, u7),
        ];
        for (k, o) in out.iter().enumerate() {
            _mm256_storeu_ps(d.add(k * ds), *o);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shape, edges included, against the definition; the scalar
    /// path too.
    #[test]
    fn transposes_by_definition() {
        for (rows, cols) in [
            (1, 1),
            (1, 9),
            (9, 1),
            (8, 8),
            (7, 9),
            (16, 24),
            (13, 835),
            (256, 835),
            (835, 256),
            (256, 256),
            (256, 5),
        ] {
            let src: Vec<F> = (0..rows * cols).map(|i| i as F * 0.5 - 3.0).collect();
            let mut want = vec![0.0; rows * cols];
            for r in 0..rows {
                for c in 0..cols {
                    want[c + r * cols] = src[r + c * rows];
                }
            }
            let mut got = vec![F::NAN; rows * cols];
            transpose_into(&src, rows, cols, &mut got);
            assert_eq!(got, want, "{rows} × {cols}");
            let mut got = vec![F::NAN; rows * cols];
            scalar_blocks(&src, rows, cols, &mut got);
            assert_eq!(got, want, "{rows} × {cols}, scalar");
        }
    }
}
