//! The f32 matrix-vector kernel behind every `Linear` of the network.
//!
//! Weights are read in place from the model blob (a `&[u8]` that may live in flash), little-endian, decoded on the
//! fly: no alignment requirement, no `unsafe`. [`Kernel`] is the one interface the network calls; the portable
//! [`Scalar`] kernel implements it for f32 and f16 weights, and int8 or SIMD kernels can implement it later.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

/// Element type of a stored tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    /// IEEE binary32, little-endian.
    F32,
    /// IEEE binary16, little-endian.
    F16,
}

impl DType {
    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 => 4,
            DType::F16 => 2,
        }
    }

    #[inline(always)]
    fn decode(self, b: &[u8]) -> f32 {
        match self {
            DType::F32 => b.first_chunk::<4>().map_or(0.0, |c| f32::from_le_bytes(*c)),
            DType::F16 => b.first_chunk::<2>().map_or(0.0, |c| half::f16::from_le_bytes(*c).to_f32()),
        }
    }
}

/// A row-major `[rows, cols]` matrix in blob bytes (validated by [`crate::Model::from_bytes`]).
#[derive(Clone, Copy, Debug)]
pub struct Matrix<'a> {
    dtype: DType,
    rows: usize,
    cols: usize,
    bytes: &'a [u8],
}

impl<'a> Matrix<'a> {
    /// An empty matrix (no rows).
    pub const EMPTY: Matrix<'static> = Matrix { dtype: DType::F32, rows: 0, cols: 0, bytes: &[] };

    /// A matrix over `bytes`, or `None` unless `bytes` holds exactly `rows * cols` elements.
    pub fn new(dtype: DType, rows: usize, cols: usize, bytes: &'a [u8]) -> Option<Self> {
        let n = rows.checked_mul(cols)?.checked_mul(dtype.size())?;
        (bytes.len() == n).then_some(Matrix { dtype, rows, cols, bytes })
    }

    /// Element type.
    pub fn dtype(&self) -> DType {
        self.dtype
    }
    /// Rows (outputs).
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// Columns (inputs).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// Rows `start .. start + n` (empty if out of range).
    pub fn row_block(&self, start: usize, n: usize) -> Matrix<'a> {
        let rb = self.cols * self.dtype.size();
        let bytes = self.bytes.get(start * rb..(start + n) * rb).unwrap_or(&[]);
        let rows = if bytes.is_empty() { 0 } else { n };
        Matrix { dtype: self.dtype, rows, cols: self.cols, bytes }
    }

    /// Element `[r, c]` (0 if out of range).
    pub fn get(&self, r: usize, c: usize) -> f32 {
        let s = self.dtype.size();
        self.bytes.get((r * self.cols + c) * s..).map_or(0.0, |b| self.dtype.decode(b))
    }

    /// Iterator over the rows as byte slices.
    fn row_bytes(&self) -> core::slice::ChunksExact<'a, u8> {
        let rb = (self.cols * self.dtype.size()).max(1);
        self.bytes.chunks_exact(rb)
    }
}

/// A vector (bias) in blob bytes.
#[derive(Clone, Copy, Debug)]
pub struct Vector<'a> {
    dtype: DType,
    bytes: &'a [u8],
}

impl<'a> Vector<'a> {
    /// An empty vector.
    pub const EMPTY: Vector<'static> = Vector { dtype: DType::F32, bytes: &[] };

    /// A vector over `bytes`, or `None` unless `bytes` holds exactly `len` elements.
    pub fn new(dtype: DType, len: usize, bytes: &'a [u8]) -> Option<Self> {
        (bytes.len() == len.checked_mul(dtype.size())?).then_some(Vector { dtype, bytes })
    }
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.bytes.len() / self.dtype.size()
    }
    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
    /// Elements `start .. start + n` (empty if out of range).
    pub fn slice(&self, start: usize, n: usize) -> Vector<'a> {
        let s = self.dtype.size();
        Vector { dtype: self.dtype, bytes: self.bytes.get(start * s..(start + n) * s).unwrap_or(&[]) }
    }
    /// Iterator over the values.
    pub fn iter(&self) -> impl Iterator<Item = f32> + 'a {
        let d = self.dtype;
        self.bytes.chunks_exact(d.size()).map(move |c| d.decode(c))
    }
}

/// `y = W x + b`, `W` of shape `[out, in]` (PyTorch convention).
#[derive(Clone, Copy, Debug)]
pub struct Layer<'a> {
    /// Weight `[out, in]`.
    pub weight: Matrix<'a>,
    /// Bias `[out]`.
    pub bias: Vector<'a>,
}

impl Layer<'_> {
    /// A placeholder with no weights.
    pub const EMPTY: Layer<'static> = Layer { weight: Matrix::EMPTY, bias: Vector::EMPTY };

    /// Outputs.
    pub fn out(&self) -> usize {
        self.weight.rows
    }
    /// Inputs.
    pub fn inp(&self) -> usize {
        self.weight.cols
    }
}

/// The matrix-vector product every layer of the network goes through.
pub trait Kernel {
    /// `out[o] += sum_i W[o, i] * x[i]` for `o < out.len()`, where `x` is the concatenation of `parts`
    /// (`W.cols()` values in all). Summation order: parts in order, inputs ascending.
    fn matvec_add(&self, w: &Matrix<'_>, parts: &[&[f32]], out: &mut [f32]);
}

/// Portable scalar kernel (f32 and f16 weights, f32 accumulation).
#[derive(Clone, Copy, Debug, Default)]
pub struct Scalar;

impl Kernel for Scalar {
    #[inline]
    fn matvec_add(&self, w: &Matrix<'_>, parts: &[&[f32]], out: &mut [f32]) {
        match w.dtype {
            DType::F32 => matvec_f32(w, parts, out),
            DType::F16 => matvec_f16(w, parts, out),
        }
    }
}

/// Lanes of independent partial sums (lets the compiler vectorise; the summation order is fixed: lane `l` sums the
/// inputs `l, l + LANES, ...` of each part, then the lanes are added in order).
const LANES: usize = 8;

#[inline(always)]
fn dot<const S: usize>(row: &[u8], parts: &[&[f32]], decode: impl Fn(&[u8; S]) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let mut rest = row;
    for part in parts {
        let (mine, tail) = rest.split_at_checked(part.len() * S).unwrap_or((rest, &[]));
        rest = tail;
        let mut xs = part.chunks_exact(LANES);
        let mut ws = mine.chunks_exact(LANES * S);
        for (x, w) in xs.by_ref().zip(ws.by_ref()) {
            for ((a, xv), wc) in acc.iter_mut().zip(x).zip(w.chunks_exact(S)) {
                if let Some(b) = wc.first_chunk::<S>() {
                    *a += decode(b) * xv;
                }
            }
        }
        for ((a, xv), wc) in acc.iter_mut().zip(xs.remainder()).zip(ws.remainder().chunks_exact(S)) {
            if let Some(b) = wc.first_chunk::<S>() {
                *a += decode(b) * xv;
            }
        }
    }
    acc.iter().sum()
}

fn matvec_f32(w: &Matrix<'_>, parts: &[&[f32]], out: &mut [f32]) {
    for (o, row) in out.iter_mut().zip(w.row_bytes()) {
        *o += dot::<4>(row, parts, |b| f32::from_le_bytes(*b));
    }
}

fn matvec_f16(w: &Matrix<'_>, parts: &[&[f32]], out: &mut [f32]) {
    for (o, row) in out.iter_mut().zip(w.row_bytes()) {
        *o += dot::<2>(row, parts, |b| half::f16::from_le_bytes(*b).to_f32());
    }
}

/// `out = act(W x + b)` through `kernel`, `out.len()` = the layer's outputs; `relu` applies `max(., 0)`.
/// The bias is added after the products (as `addmm` does).
#[inline]
pub fn linear<K: Kernel + ?Sized>(kernel: &K, layer: &Layer<'_>, parts: &[&[f32]], out: &mut [f32], relu: bool) {
    out.fill(0.0);
    kernel.matvec_add(&layer.weight, parts, out);
    for (o, b) in out.iter_mut().zip(layer.bias.iter()) {
        *o += b;
    }
    if relu {
        relu_in_place(out);
    }
}

/// `x = max(x, 0)` elementwise.
#[inline]
pub fn relu_in_place(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    fn bytes_f32(v: &[f32], out: &mut [u8]) {
        for (c, x) in out.chunks_exact_mut(4).zip(v) {
            c.copy_from_slice(&x.to_le_bytes());
        }
    }

    #[test]
    fn linear_matches_hand_computation() {
        // W = [[1, 2, 3], [-1, 0.5, 4]], b = [0.5, -10], x = [1, 2] ++ [3]
        let mut wb = [0u8; 24];
        bytes_f32(&[1.0, 2.0, 3.0, -1.0, 0.5, 4.0], &mut wb);
        let mut bb = [0u8; 8];
        bytes_f32(&[0.5, -10.0], &mut bb);
        let layer = Layer {
            weight: Matrix::new(DType::F32, 2, 3, &wb).unwrap(),
            bias: Vector::new(DType::F32, 2, &bb).unwrap(),
        };
        let mut out = [0.0; 2];
        linear(&Scalar, &layer, &[&[1.0, 2.0], &[3.0]], &mut out, false);
        assert_eq!(out, [0.5 + 1.0 + 4.0 + 9.0, -10.0 - 1.0 + 1.0 + 12.0]);
        linear(&Scalar, &layer, &[&[1.0, 2.0, -5.0]], &mut out, true);
        // row 0: 0.5 + 1 + 4 - 15 = -9.5 -> 0; row 1: -10 - 1 + 1 - 20 = -30 -> 0
        assert_eq!(out, [0.0, 0.0]);
        assert_eq!(layer.weight.get(1, 2), 4.0);
        assert_eq!(layer.weight.row_block(1, 1).get(0, 0), -1.0);
    }

    #[test]
    fn f16_weights_decode() {
        let vals = [1.5f32, -0.25, 2.0, 0.0];
        let mut wb = [0u8; 8];
        for (c, x) in wb.chunks_exact_mut(2).zip(vals) {
            c.copy_from_slice(&half::f16::from_f32(x).to_le_bytes());
        }
        let w = Matrix::new(DType::F16, 2, 2, &wb).unwrap();
        let mut out = [1.0, 1.0];
        Scalar.matvec_add(&w, &[&[2.0, 4.0]], &mut out);
        assert_eq!(out, [1.0 + 3.0 - 1.0, 1.0 + 4.0]);
        assert!(Matrix::new(DType::F16, 2, 3, &wb).is_none());
    }
}
