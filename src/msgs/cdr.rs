//! OMG CDR (XCDR1, little endian) as ROS 2 puts it on the wire: a 4-byte
//! encapsulation header `00 01 00 00`, then the fields in order, each
//! primitive aligned to its size (relative to the end of the header),
//! strings as u32 length (incl. NUL) + bytes + NUL, sequences as u32 count
//! + elements. Reading never panics: every length is checked.

/// CDR_LE encapsulation header.
pub const ENCAPSULATION_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum CdrError {
    #[error("{ty}: message is {len} bytes, shorter than the 4-byte CDR header")]
    NoHeader { ty: &'static str, len: usize },
    #[error("{ty}: encapsulation {found:02x?} is not CDR little-endian (00 01)")]
    Encapsulation { ty: &'static str, found: [u8; 2] },
    #[error("{ty}.{field}: truncated at byte {at} (needs {need} more, {left} left)")]
    Truncated {
        ty: &'static str,
        field: &'static str,
        at: usize,
        need: usize,
        left: usize,
    },
    #[error("{ty}.{field}: {what}")]
    Invalid {
        ty: &'static str,
        field: &'static str,
        what: String,
    },
    #[error("{ty}: {extra} bytes after the last field")]
    Trailing { ty: &'static str, extra: usize },
}

/// Where a [`CdrWriter`] puts its bytes.
#[derive(Debug)]
enum Out<'a> {
    Vec(Vec<u8>),
    /// A buffer sized with [`CdrWriter::counter`] first (e.g. a loaned
    /// shared-memory sample), possibly uninitialised: written front to back,
    /// every byte once; writes past its end are counted, not done.
    Slice(&'a mut [std::mem::MaybeUninit<u8>]),
    /// Only counts (the encoded size).
    Count,
}

/// Serialises into a byte buffer, a caller's slice, or nowhere (to size a
/// message); the encapsulation header is included in every case.
#[derive(Debug)]
pub struct CdrWriter<'a> {
    out: Out<'a>,
    len: usize,
}

impl Default for CdrWriter<'static> {
    fn default() -> Self {
        CdrWriter::new()
    }
}

impl CdrWriter<'static> {
    /// Into a new vector.
    pub fn new() -> CdrWriter<'static> {
        let mut buf = Vec::with_capacity(256);
        buf.extend_from_slice(&ENCAPSULATION_LE);
        CdrWriter {
            out: Out::Vec(buf),
            len: 4,
        }
    }

    /// Counts the encoded size without writing.
    pub fn counter() -> CdrWriter<'static> {
        CdrWriter {
            out: Out::Count,
            len: 4,
        }
    }

    /// The bytes written (empty for a counter).
    pub fn into_bytes(self) -> Vec<u8> {
        match self.out {
            Out::Vec(v) => v,
            _ => Vec::new(),
        }
    }
}

impl<'a> CdrWriter<'a> {
    /// Into `buf` (the header first); see [`Self::len`] for what fitted.
    pub fn into_slice(buf: &'a mut [std::mem::MaybeUninit<u8>]) -> CdrWriter<'a> {
        let mut w = CdrWriter {
            out: Out::Slice(buf),
            len: 0,
        };
        w.put(&ENCAPSULATION_LE);
        w
    }

    /// Bytes produced so far, header included.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends raw bytes.
    pub fn put(&mut self, bytes: &[u8]) {
        match &mut self.out {
            Out::Vec(v) => v.extend_from_slice(bytes),
            Out::Slice(s) => {
                if let Some(dst) = s.get_mut(self.len..self.len + bytes.len()) {
                    // SAFETY: u8 and MaybeUninit<u8> have the same layout;
                    // the ranges are equally long and do not overlap.
                    unsafe {
                        std::ptr::copy_nonoverlapping(
                            bytes.as_ptr(),
                            dst.as_mut_ptr().cast::<u8>(),
                            bytes.len(),
                        );
                    }
                }
            }
            Out::Count => {}
        }
        self.len += bytes.len();
    }

    fn zeros(&mut self, n: usize) {
        match &mut self.out {
            Out::Vec(v) => v.resize(v.len() + n, 0),
            Out::Slice(s) => {
                if let Some(dst) = s.get_mut(self.len..self.len + n) {
                    dst.fill(std::mem::MaybeUninit::new(0));
                }
            }
            Out::Count => {}
        }
        self.len += n;
    }

    /// Pads with zeros to a multiple of `n` (relative to the header's end).
    pub fn align(&mut self, n: usize) {
        let pos = self.len - 4;
        let pad = (n - pos % n) % n;
        self.zeros(pad);
    }

    pub fn put_bytes_aligned(&mut self, align: usize, bytes: &[u8]) {
        self.align(align);
        self.put(bytes);
    }

    pub fn put_u32(&mut self, v: u32) {
        self.put_bytes_aligned(4, &v.to_le_bytes());
    }
}

/// Deserialises from a byte buffer (header included).
#[derive(Debug)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    /// Message type and field being read, for errors.
    pub ty: &'static str,
    pub field: &'static str,
}

impl<'a> CdrReader<'a> {
    pub fn new(data: &'a [u8], ty: &'static str) -> Result<CdrReader<'a>, CdrError> {
        if data.len() < 4 {
            return Err(CdrError::NoHeader {
                ty,
                len: data.len(),
            });
        }
        if data[0..2] != ENCAPSULATION_LE[0..2] {
            return Err(CdrError::Encapsulation {
                ty,
                found: [data[0], data[1]],
            });
        }
        Ok(CdrReader {
            data,
            pos: 4,
            ty,
            field: "",
        })
    }

    fn truncated(&self, need: usize) -> CdrError {
        CdrError::Truncated {
            ty: self.ty,
            field: self.field,
            at: self.pos,
            need,
            left: self.data.len() - self.pos,
        }
    }

    pub fn invalid(&self, what: String) -> CdrError {
        CdrError::Invalid {
            ty: self.ty,
            field: self.field,
            what,
        }
    }

    /// `n` bytes after aligning to `align`.
    pub fn take_aligned(&mut self, align: usize, n: usize) -> Result<&'a [u8], CdrError> {
        let rel = self.pos - 4;
        let pad = (align - rel % align) % align;
        let need = pad
            .checked_add(n)
            .ok_or_else(|| self.truncated(usize::MAX))?;
        if self.data.len() - self.pos < need {
            return Err(self.truncated(need));
        }
        self.pos += pad;
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    pub fn get_u32(&mut self) -> Result<u32, CdrError> {
        let b = self.take_aligned(4, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A sequence length, checked against the bytes left (each element
    /// takes at least `min_size` bytes) so a corrupt count cannot allocate.
    pub fn get_len(&mut self, min_size: usize) -> Result<usize, CdrError> {
        let n = self.get_u32()? as usize;
        let left = self.data.len() - self.pos;
        if n.saturating_mul(min_size) > left {
            return Err(self.invalid(format!(
                "sequence of {n} elements does not fit in the {left} bytes left"
            )));
        }
        Ok(n)
    }

    /// Whether every byte was read (a field appended to a message after
    /// some of its bags were recorded is absent from those; a message that
    /// ends 4-aligned, as one ending in a u64 does, has no padding).
    pub fn at_end(&self) -> bool {
        self.pos == self.data.len()
    }

    /// Errors unless every byte was read (allowing ≤ 3 bytes of padding).
    pub fn finish(&self) -> Result<(), CdrError> {
        let extra = self.data.len() - self.pos;
        if extra > 3 {
            return Err(CdrError::Trailing { ty: self.ty, extra });
        }
        Ok(())
    }
}

/// A value with a CDR encoding.
pub trait Cdr: Sized {
    fn write(&self, w: &mut CdrWriter);
    fn read(r: &mut CdrReader) -> Result<Self, CdrError>;
    /// Smallest encoding (for sequence-length sanity checks).
    const MIN_SIZE: usize = 1;
    /// Sequences of this type; primitives override with one bulk copy.
    fn write_seq(items: &[Self], w: &mut CdrWriter) {
        w.put_u32(items.len() as u32);
        items.iter().for_each(|x| x.write(w));
    }
    fn read_seq(r: &mut CdrReader) -> Result<Vec<Self>, CdrError> {
        let n = r.get_len(Self::MIN_SIZE)?;
        (0..n).map(|_| Self::read(r)).collect()
    }
}

macro_rules! primitive {
    ($t:ty, $n:expr) => {
        impl Cdr for $t {
            const MIN_SIZE: usize = $n;
            fn write(&self, w: &mut CdrWriter) {
                w.put_bytes_aligned($n, &self.to_le_bytes());
            }
            fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
                let b = r.take_aligned($n, $n)?;
                Ok(<$t>::from_le_bytes(b.try_into().expect("length checked")))
            }
            fn write_seq(items: &[Self], w: &mut CdrWriter) {
                w.put_u32(items.len() as u32);
                // Like Fast-CDR, an empty sequence adds no padding.
                if items.is_empty() {
                    return;
                }
                w.align($n);
                if cfg!(target_endian = "little") {
                    // SAFETY: a plain numeric slice viewed as its bytes
                    // (no padding; u8 has no alignment requirement).
                    let bytes = unsafe {
                        std::slice::from_raw_parts(items.as_ptr() as *const u8, items.len() * $n)
                    };
                    w.put(bytes);
                } else {
                    for x in items {
                        w.put(&x.to_le_bytes());
                    }
                }
            }
            fn read_seq(r: &mut CdrReader) -> Result<Vec<Self>, CdrError> {
                let n = r.get_len($n)?;
                if n == 0 {
                    return Ok(Vec::new());
                }
                let b = r.take_aligned($n, n * $n)?;
                if cfg!(target_endian = "little") {
                    // Not zeroed first: a 1 MB weights message is copied once.
                    let mut v: Vec<$t> = Vec::with_capacity(n);
                    // SAFETY: every bit pattern is a valid value of these
                    // numeric types; the copy fills all n · size bytes of
                    // the reserved capacity before the length is set.
                    unsafe {
                        std::ptr::copy_nonoverlapping(
                            b.as_ptr(),
                            v.as_mut_ptr() as *mut u8,
                            n * $n,
                        );
                        v.set_len(n);
                    }
                    return Ok(v);
                }
                Ok(b.chunks_exact($n)
                    .map(|c| <$t>::from_le_bytes(c.try_into().expect("chunk size")))
                    .collect())
            }
        }
    };
}

primitive!(u8, 1);
primitive!(i8, 1);
primitive!(u16, 2);
primitive!(i32, 4);
primitive!(u32, 4);
primitive!(u64, 8);
primitive!(i64, 8);
primitive!(f32, 4);
primitive!(f64, 8);

impl Cdr for bool {
    fn write(&self, w: &mut CdrWriter) {
        w.put(&[*self as u8]);
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        match r.take_aligned(1, 1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(r.invalid(format!("bool byte {b} is neither 0 nor 1"))),
        }
    }
}

impl Cdr for String {
    const MIN_SIZE: usize = 5;
    fn write(&self, w: &mut CdrWriter) {
        w.put_u32(self.len() as u32 + 1);
        w.put(self.as_bytes());
        w.put(&[0]);
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        let n = r.get_len(1)?;
        if n == 0 {
            return Err(r.invalid("string length 0 (must count its NUL)".into()));
        }
        let b = r.take_aligned(1, n)?;
        if b[n - 1] != 0 {
            return Err(r.invalid("string is not NUL-terminated".into()));
        }
        String::from_utf8(b[..n - 1].to_vec()).map_err(|e| r.invalid(format!("string: {e}")))
    }
}

impl<T: Cdr> Cdr for Vec<T> {
    const MIN_SIZE: usize = 4;
    fn write(&self, w: &mut CdrWriter) {
        T::write_seq(self, w);
    }
    fn read(r: &mut CdrReader) -> Result<Self, CdrError> {
        T::read_seq(r)
    }
}
