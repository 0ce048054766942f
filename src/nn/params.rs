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
    /// XXH64 (seed 0) of the data's little-endian bytes.
    pub fn checksum(&self) -> u64 {
        Params::checksum_of(&self.data)
    }

    /// XXH64 (seed 0) of the little-endian bytes of `data`.
    pub fn checksum_of(data: &[F]) -> u64 {
        if cfg!(target_endian = "little") {
            // SAFETY: f32 has no padding and any byte may be read; on a
            // little-endian machine these are the wire bytes.
            let bytes =
                unsafe { std::slice::from_raw_parts(data.as_ptr().cast::<u8>(), data.len() * 4) };
            super::xxh64::xxh64(bytes)
        } else {
            let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
            super::xxh64::xxh64(&bytes)
        }
    }
}

/// Parameters read where they lie (a received message's buffer, shared
/// memory on iceoryx2): what an import needs, without a copy of the data.
#[derive(Debug, Clone, Copy)]
pub struct ParamsRef<'a> {
    pub shapes: &'a Shapes,
    pub data: &'a [F],
}

impl Params {
    pub fn view(&self) -> ParamsRef<'_> {
        ParamsRef {
            shapes: &self.shapes,
            data: &self.data,
        }
    }
}

impl ParamsRef<'_> {
    pub fn to_params(&self) -> Params {
        Params {
            shapes: self.shapes.clone(),
            data: self.data.to_vec(),
        }
    }

    /// Whether these parameters fit a receiver of shapes `mine` exactly.
    pub fn check_shapes(&self, mine: &Shapes) -> Result<(), ParamError> {
        if mine != self.shapes {
            return Err(ParamError::ShapeMismatch {
                expected: mine.to_string(),
                found: self.shapes.to_string(),
            });
        }
        if self.data.len() != mine.len() {
            return Err(ParamError::Length {
                expected: mine.len(),
                found: self.data.len(),
            });
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ParamError {
    #[error("weights have layer shapes {found}, this network expects {expected}")]
    ShapeMismatch { expected: String, found: String },
    #[error("weights carry {found} values, the shapes need {expected}")]
    Length { expected: usize, found: usize },
}

impl Params {
    /// Concatenates tensors (in order) with their shapes.
    pub fn from_tensors(tensors: &[&super::Mat]) -> Params {
        let mut data = Vec::with_capacity(tensors.iter().map(|m| m.len()).sum());
        for m in tensors {
            data.extend_from_slice(m.as_slice());
        }
        Params {
            shapes: Shapes(tensors.iter().map(|m| (m.nrows(), m.ncols())).collect()),
            data,
        }
    }

    /// Copies into tensors of exactly these shapes, or says what differs.
    pub fn load_into(&self, mut tensors: Vec<&mut super::Mat>) -> Result<(), ParamError> {
        let mine = Shapes(tensors.iter().map(|m| (m.nrows(), m.ncols())).collect());
        self.check_shapes(&mine)?;
        let mut off = 0;
        for m in tensors.iter_mut() {
            let n = m.len();
            m.as_mut_slice().copy_from_slice(&self.data[off..off + n]);
            off += n;
        }
        Ok(())
    }

    /// Whether these parameters fit a receiver of shapes `mine` exactly.
    pub fn check_shapes(&self, mine: &Shapes) -> Result<(), ParamError> {
        self.view().check_shapes(mine)
    }

    /// Splits concatenated parameters after `n` tensors (e.g. actor | critic).
    pub fn split_at(&self, n: usize) -> Option<(Params, Params)> {
        if n > self.shapes.0.len() {
            return None;
        }
        let a = Shapes(self.shapes.0[..n].to_vec());
        let b = Shapes(self.shapes.0[n..].to_vec());
        let k = a.len();
        if self.data.len() < k {
            return None;
        }
        Some((
            Params {
                shapes: a,
                data: self.data[..k].to_vec(),
            },
            Params {
                shapes: b,
                data: self.data[k..].to_vec(),
            },
        ))
    }

    /// Concatenation (inverse of [`Params::split_at`]).
    /// These parameters with the output layer (the last weight and bias
    /// tensors) of `other`, a network of the same shapes; `None` if the
    /// shapes differ.
    pub fn with_output_layer_of(&self, other: &Params) -> Option<Params> {
        if self.shapes != other.shapes || self.shapes.0.len() < 2 {
            return None;
        }
        let torso = self.shapes.0.len() - 2;
        let (body, _) = self.split_at(torso)?;
        let (_, head) = other.split_at(torso)?;
        Some(body.concat(&head))
    }

    /// `keep · self + (1 − keep) · fresh`, value by value: shrink-and-
    /// perturb towards a freshly initialised network of the same shapes
    /// (the interpolation form of D'Oro et al., 2023); `None` if the shapes
    /// differ.
    pub fn shrunk_towards(&self, fresh: &Params, keep: F) -> Option<Params> {
        if self.shapes != fresh.shapes || self.data.len() != fresh.data.len() {
            return None;
        }
        let data = self
            .data
            .iter()
            .zip(&fresh.data)
            .map(|(&a, &b)| keep * a + (1.0 - keep) * b)
            .collect();
        Some(Params {
            shapes: self.shapes.clone(),
            data,
        })
    }

    pub fn concat(&self, other: &Params) -> Params {
        let mut shapes = self.shapes.0.clone();
        shapes.extend_from_slice(&other.shapes.0);
        let mut data = self.data.clone();
        data.extend_from_slice(&other.data);
        Params {
            shapes: Shapes(shapes),
            data,
        }
    }
}
