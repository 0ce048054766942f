//! Weights in half precision (IEEE 754 binary16) for the wire: a weights
//! message of half the bytes, for links where the bytes are what paces a
//! run (a 1500-byte MTU, lost packets; `docs/performance.md`). The learner
//! keeps and updates its float32 weights; what travels, and what workers
//! act on, is each value rounded to the nearest binary16 (ties to even),
//! widened back to float32 on arrival (exactly). The `half` crate does the
//! conversions (F16C instructions where the CPU has them).

use super::F;
use half::slice::{HalfBitsSliceExt, HalfFloatSliceExt};
use serde::{Deserialize, Serialize};

/// How weights messages carry their values (`weights_precision`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Precision {
    /// float32, the learner's own values (the default: workers act on
    /// exactly the learner's policy).
    #[default]
    F32,
    /// binary16: half the bytes; workers act on the rounded policy, and the
    /// learner corrects for the difference as for an older policy
    /// (`rl::lag`).
    F16,
}

impl Precision {
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::F16 => "f16",
        }
    }
}

/// Each value rounded to the nearest binary16 (ties to even; beyond
/// ±65504 it becomes ±inf), as bit patterns.
pub fn to_f16_bits(values: &[F]) -> Vec<u16> {
    let mut out = vec![half::f16::ZERO; values.len()];
    out.convert_from_f32_slice(values);
    out.iter().map(|h| h.to_bits()).collect()
}

/// binary16 bit patterns widened to float32 (every one exactly).
pub fn widen(bits: &[u16]) -> Vec<F> {
    let mut out = vec![0.0; bits.len()];
    bits.reinterpret_cast::<half::f16>()
        .convert_to_f32_slice(&mut out);
    out
}

/// `values` as a receiver of them in binary16 acts on them.
pub fn rounded(values: &[F]) -> Vec<F> {
    widen(&to_f16_bits(values))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit patterns from IEEE 754's binary16 definition (1 sign, 5
    /// exponent bits of bias 15, 10 fraction bits).
    #[test]
    fn known_values_round_to_their_binary16_bits() {
        let cases: &[(F, u16)] = &[
            (0.0, 0x0000),
            (-0.0, 0x8000),
            (1.0, 0x3c00),
            (-2.0, 0xc000),
            (0.5, 0x3800),
            (65504.0, 0x7bff),            // the largest finite
            (65520.0, 0x7c00),            // rounds up to +inf
            (1.0 / 3.0, 0x3555),          // 0.333251953125
            (6.103_515_6e-5, 0x0400),     // the smallest normal, 2^-14
            (5.960_464_5e-8, 0x0001),     // the smallest subnormal, 2^-24
            (1.0 + 1.0 / 2048.0, 0x3c00), // a tie: to even (down)
            (1.0 + 3.0 / 2048.0, 0x3c02), // a tie: to even (up)
        ];
        let values: Vec<F> = cases.iter().map(|c| c.0).collect();
        let bits = to_f16_bits(&values);
        for (&(v, want), got) in cases.iter().zip(&bits) {
            assert_eq!(*got, want, "{v:e}: {got:#06x}, expected {want:#06x}");
        }
    }

    #[test]
    fn widening_is_exact_and_rounding_is_idempotent() {
        let values: Vec<F> = (0..4096).map(|i| (i as F - 2048.0) * 0.001_37).collect();
        let once = rounded(&values);
        assert_eq!(rounded(&once), once, "a binary16 value rounds to itself");
        for (v, r) in values.iter().zip(&once) {
            // Half a unit in the last place: 2^-11 relative, for normals.
            assert!(
                (v - r).abs() <= v.abs() * (1.0 / 2048.0) + 3e-8,
                "{v} → {r}"
            );
        }
        assert_eq!(
            widen(&[0x3c00, 0x7bff, 0x0001]),
            vec![1.0, 65504.0, 2f32.powi(-24)]
        );
    }
}
