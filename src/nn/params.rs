//! Flat parameter export/import with layer shapes (what a weights message
//! carries).

use super::F;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shapes(pub Vec<(usize, usize)>);

impl Shapes {
    pub fn len(&self) -> usize {
        self.0.iter().map(|(r, c)| r * c).sum()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl std::fmt::Display for Shapes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self.0.iter().map(|(r, c)| format!("{r}x{c}")).collect();
        write!(f, "[{}]", parts.join(", "))
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub shapes: Shapes,
    pub data: Vec<F>,
}

impl Params {
    /// FNV-1a over the bit patterns: a cheap integrity check.
    pub fn checksum(&self) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for v in &self.data {
            for b in v.to_bits().to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x100_0000_01b3);
            }
        }
        h
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ParamError {
    #[error("weights have layer shapes {found}, this network expects {expected}")]
    ShapeMismatch { expected: String, found: String },
    #[error("weights carry {found} values, the shapes need {expected}")]
    Length { expected: usize, found: usize },
}
