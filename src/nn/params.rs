//! Flat parameter export/import with layer shapes and their layout (what a
//! weights message carries).

use super::F;
use std::borrow::Cow;

/// How a flat parameter list lays out its network's weight tensors. Each
/// tensor is `rows × cols`, column-major, as its shape says; the layout
/// says what the rows are, so a reader can run the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Layout {
    /// `mlp-v1`: every weight tensor is `inputs × outputs` (one output's
    /// weights contiguous), each followed by its `1 × outputs` bias; a
    /// CNN's convolutions come first. What [`super::Mlp`] and
    /// [`super::cnn::Cnn`] store, and what concatenations (actor | critic)
    /// and checkpoints use.
    #[default]
    Mlp,
    /// `rows-v1`: one MLP of `n` layers (`2n` tensors, weight then bias)
    /// whose first and hidden weight tensors are stored transposed,
    /// `outputs × inputs` (one input's weights contiguous: a one-hot
    /// state's first-layer weights are one run), and whose output layer is
    /// `inputs × outputs`; a one-layer net's only layer counts as first.
    /// What [`super::OneHotNet`] stores, so its weights travel without a
    /// transpose on either side.
    Rows,
}

impl Layout {
    /// The name a weights message carries.
    pub fn name(self) -> &'static str {
        match self {
            Layout::Mlp => "mlp-v1",
            Layout::Rows => "rows-v1",
        }
    }

    pub fn parse(name: &str) -> Option<Layout> {
        [Layout::Mlp, Layout::Rows]
            .into_iter()
            .find(|l| l.name() == name)
    }

    /// Whether tensor `t` of `count` is a weight stored `outputs × inputs`.
    pub fn is_transposed(self, t: usize, count: usize) -> bool {
        let layers = count / 2;
        self == Layout::Rows && t.is_multiple_of(2) && (t == 0 || t / 2 + 1 < layers)
    }
}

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
    pub layout: Layout,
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
    pub layout: Layout,
}

impl Params {
    pub fn view(&self) -> ParamsRef<'_> {
        ParamsRef {
            shapes: &self.shapes,
            data: &self.data,
            layout: self.layout,
        }
    }
}

impl ParamsRef<'_> {
    pub fn to_params(&self) -> Params {
        Params {
            shapes: self.shapes.clone(),
            data: self.data.to_vec(),
            layout: self.layout,
        }
    }

    /// Copies into tensors of exactly these shapes, in this layout (no
    /// conversion), or says what differs; nothing is written then.
    pub fn copy_into(&self, mut tensors: Vec<&mut super::Mat>) -> Result<(), ParamError> {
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
    #[error(
        "weights in layout {layout} must be whole layers (weight, bias), found shapes {found}"
    )]
    Layout { layout: &'static str, found: String },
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
            layout: Layout::Mlp,
        }
    }

    /// These parameters in [`Layout::Mlp`] (a copy only if they are not;
    /// an error if a [`Layout::Rows`] list is not whole layers).
    pub fn to_mlp_layout(&self) -> Result<Cow<'_, Params>, ParamError> {
        if self.layout == Layout::Mlp {
            return Ok(Cow::Borrowed(self));
        }
        let count = self.shapes.0.len();
        if !count.is_multiple_of(2) || self.data.len() != self.shapes.len() {
            return Err(ParamError::Layout {
                layout: self.layout.name(),
                found: self.shapes.to_string(),
            });
        }
        let (mut shapes, mut data) = (Vec::with_capacity(count), vec![0.0; self.data.len()]);
        let mut off = 0;
        for (t, &(r, c)) in self.shapes.0.iter().enumerate() {
            let (src, dst) = (&self.data[off..off + r * c], &mut data[off..off + r * c]);
            if self.layout.is_transposed(t, count) {
                super::onehot::transpose::transpose_into(src, r, c, dst);
                shapes.push((c, r));
            } else {
                dst.copy_from_slice(src);
                shapes.push((r, c));
            }
            off += r * c;
        }
        Ok(Cow::Owned(Params {
            shapes: Shapes(shapes),
            data,
            layout: Layout::Mlp,
        }))
    }

    /// Copies into tensors of exactly these shapes (in [`Layout::Mlp`];
    /// other layouts are converted first), or says what differs.
    pub fn load_into(&self, tensors: Vec<&mut super::Mat>) -> Result<(), ParamError> {
        self.to_mlp_layout()?.view().copy_into(tensors)
    }

    /// Whether these parameters fit a receiver of shapes `mine` exactly.
    pub fn check_shapes(&self, mine: &Shapes) -> Result<(), ParamError> {
        self.view().check_shapes(mine)
    }

    /// Splits concatenated parameters after `n` tensors (e.g. actor | critic);
    /// [`Layout::Mlp`] only (`None` otherwise), as are the concatenation
    /// and the blends below: [`Layout::Rows`] is one net's wire form.
    pub fn split_at(&self, n: usize) -> Option<(Params, Params)> {
        if n > self.shapes.0.len() || self.layout != Layout::Mlp {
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
                layout: Layout::Mlp,
            },
            Params {
                shapes: b,
                data: self.data[k..].to_vec(),
                layout: Layout::Mlp,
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
        if self.shapes != fresh.shapes
            || self.data.len() != fresh.data.len()
            || self.layout != fresh.layout
        {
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
            layout: self.layout,
        })
    }

    /// Both lists one after the other, in [`Layout::Mlp`] (the learners
    /// concatenate their nets' `export`s, which are).
    pub fn concat(&self, other: &Params) -> Params {
        debug_assert!(self.layout == Layout::Mlp && other.layout == Layout::Mlp);
        let mut shapes = self.shapes.0.clone();
        shapes.extend_from_slice(&other.shapes.0);
        let mut data = self.data.clone();
        data.extend_from_slice(&other.data);
        Params {
            shapes: Shapes(shapes),
            data,
            layout: Layout::Mlp,
        }
    }
}
