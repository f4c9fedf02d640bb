//! The kernels behind every layer of the network: the f32 matrix-vector product and the int8 tile product.
//!
//! Weights are read in place from the model blob (a `&[u8]` that may live in flash), little-endian, decoded on the
//! fly: no alignment requirement, no `unsafe` outside the SIMD code. [`Kernel`] is the one interface the
//! network calls: the f32 matrix-vector product (portable) and the int8 tile product ([`TileSpec`]), with one
//! implementation per instruction set ([`Portable`] the reference, `Sse2`, `Avx2`, `Neon`) and [`Native`], the best
//! one this CPU runs ([`Native::isa`]): on x86-64 AVX2 where the build enables it (`-C target-feature=+avx2`) or
//! where run-time detection (`cpuid`, no std needed) finds it; SSE2 otherwise; on aarch64 NEON, with `SDOT`
//! (`NeonDot`) where the build enables `dotprod` or, with std, run-time detection finds it.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::quant::record::Quant;

/// Element type of a stored tensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    /// IEEE binary32, little-endian.
    F32,
    /// IEEE binary16, little-endian.
    F16,
    /// Signed 8-bit integer (int8 weights, docs/QUANTIZATION.md).
    I8,
    /// Signed 32-bit integer, little-endian (int8 models' biases, in accumulator units).
    I32,
}

impl DType {
    /// Bytes per element.
    pub const fn size(self) -> usize {
        match self {
            DType::F32 | DType::I32 => 4,
            DType::F16 => 2,
            DType::I8 => 1,
        }
    }

    #[inline(always)]
    fn decode(self, b: &[u8]) -> f32 {
        match self {
            DType::F32 => b.first_chunk::<4>().map_or(0.0, |c| f32::from_le_bytes(*c)),
            DType::F16 => b.first_chunk::<2>().map_or(0.0, |c| half::f16::from_le_bytes(*c).to_f32()),
            // the stored integer, unscaled (the int8 path reads integers through `row_i8` and `Vector::get_i32`)
            DType::I8 => b.first().map_or(0.0, |&v| v as i8 as f32),
            DType::I32 => b.first_chunk::<4>().map_or(0.0, |c| i32::from_le_bytes(*c) as f32),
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

    /// Row `r` of an int8 matrix as bytes (each byte an `i8`); empty if out of range or not int8.
    #[inline]
    pub fn row_i8(&self, r: usize) -> &'a [u8] {
        if self.dtype != DType::I8 {
            return &[];
        }
        self.bytes.get(r * self.cols..(r + 1) * self.cols).unwrap_or(&[])
    }

    /// Rows `o .. o + R` of an int8 matrix, columns `c .. c + n` of each (the tile kernels' group of weight rows):
    /// one range check for the group instead of one per row; `None` unless int8 with all of them in range.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn rows_i8<const R: usize>(&self, o: usize, c: usize, n: usize) -> Option<[&'a [u8]; R]> {
        let cols = self.cols;
        if self.dtype != DType::I8 || R == 0 || c.checked_add(n)? > cols {
            return None;
        }
        let start = o.checked_mul(cols)?.checked_add(c)?;
        let span = (R - 1).checked_mul(cols)?.checked_add(n)?;
        let block = self.bytes.get(start..start.checked_add(span)?)?;
        Some(core::array::from_fn(|j| block.get(j * cols..j * cols + n).unwrap_or(&[])))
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
    /// Element `k` of an int32 vector (0 if out of range or not int32).
    #[inline]
    pub fn get_i32(&self, k: usize) -> i32 {
        if self.dtype != DType::I32 {
            return 0;
        }
        self.bytes.get(4 * k..).and_then(|b| b.first_chunk::<4>()).map_or(0, |c| i32::from_le_bytes(*c))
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
    /// Quantization record (int8 layers; [`Quant::EMPTY`] otherwise).
    pub q: Quant<'a>,
}

impl Layer<'_> {
    /// A placeholder with no weights.
    pub const EMPTY: Layer<'static> = Layer { weight: Matrix::EMPTY, bias: Vector::EMPTY, q: Quant::EMPTY };

    /// Outputs.
    pub fn out(&self) -> usize {
        self.weight.rows
    }
    /// Inputs.
    pub fn inp(&self) -> usize {
        self.weight.cols
    }
}

/// The shape of one int8 tile product (the kernel's spec; the data go beside it): `acc[p * astride + o] +=
/// sum_{k < kp} W[o, k0 + k] * x[p * xstride + k]` for input rows `p < N` and outputs `o < rows`, exact in i32.
/// `x` holds the `N` input rows, 8-bit activations (int8 or uint8) widened to i16, each `kp` long (columns past
/// the matrix or past the layer's inputs must be zero in `x`; `kp` a multiple of [`KSTEP`] is fastest).
/// Out-of-range pieces (a short `x` or `acc`) contribute nothing; nothing panics.
#[derive(Clone, Copy, Debug)]
pub struct TileSpec<'a, 'w> {
    /// The int8 weights.
    pub w: &'a Matrix<'w>,
    /// First weight column multiplied.
    pub k0: usize,
    /// Columns multiplied.
    pub kp: usize,
    /// Output rows (weight rows `0..rows`).
    pub rows: usize,
    /// Distance between two input rows in `x`.
    pub xstride: usize,
    /// Distance between two accumulator rows in `acc`.
    pub astride: usize,
}

/// Capacity of a [`Packed`] in i16 weights: on x86-64 a layer of up to 64 output rows x 128 input columns (16 KiB;
/// the AVX2 kernel packs), none elsewhere (no other kernel packs, and the buffer takes no room).
pub const PACK_CAP: usize = if PACKS { 64 * 128 } else { 0 };

/// Whether a kernel of this build packs weights ([`Kernel::pack`]; x86-64, where the AVX2 kernel does): elsewhere
/// a caller need not try.
pub const PACKS: bool = cfg!(target_arch = "x86_64");

/// One layer's int8 weights widened and laid out once in a kernel's own layout ([`Kernel::pack`]), for the whole
/// tiles of a loop over many tiles ([`Kernel::tile_i8_packed`]): each tile product then skips the widening and
/// the transpose of the weights it would otherwise do per tile. A caller-provided buffer (no allocation; the blob's
/// weights stay row-major, the same blob for every target); it holds the weights of one [`TileSpec`]'s matrix,
/// first column and column count, checked on every use. The buffer is not initialised: only the values a pack
/// wrote are read, and only after it has recorded what it wrote.
pub struct Packed {
    // read by the x86-64 kernels only (elsewhere `PACK_CAP` is 0 and no kernel packs)
    #[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
    buf: core::mem::MaybeUninit<[i16; PACK_CAP]>,
    key: Option<PackKey>,
}

/// What a [`Packed`] holds: the matrix bytes (address and length), the first column and the columns of the tile
/// products it is for, and the `i16` values written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct PackKey {
    at: usize,
    len: usize,
    cols: usize,
    k0: usize,
    kp: usize,
    written: usize,
}

impl PackKey {
    /// The key of `spec`'s weights (`written` left 0: [`Packed::holds`] compares the rest).
    fn of(spec: &TileSpec<'_, '_>) -> Self {
        let w = spec.w;
        PackKey {
            at: w.bytes.as_ptr() as usize,
            len: w.bytes.len(),
            cols: w.cols,
            k0: spec.k0,
            kp: spec.kp,
            written: 0,
        }
    }
}

impl Packed {
    /// An empty buffer (holds nothing).
    #[inline]
    pub const fn new() -> Self {
        Packed { buf: core::mem::MaybeUninit::uninit(), key: None }
    }

    /// Whether this buffer holds the weights of `spec` (its matrix, first column and columns).
    #[inline]
    pub fn holds(&self, spec: &TileSpec<'_, '_>) -> bool {
        self.key.is_some_and(|k| PackKey { written: 0, ..k } == PackKey::of(spec))
    }

    /// Holds nothing from now on.
    #[inline]
    pub fn clear(&mut self) {
        self.key = None;
    }
}

impl Default for Packed {
    fn default() -> Self {
        Self::new()
    }
}

impl core::fmt::Debug for Packed {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Packed").field("key", &self.key).finish_non_exhaustive()
    }
}

/// The products every layer of the network goes through: the f32 matrix-vector product of the float path
/// (portable, shared by every implementation) and the int8 tile product of the int8 path, which each
/// implementation computes with its instruction set ([`Portable`], [`Sse2`], `Avx2`, [`Native`]: the best
/// one the build enables). The int8 product is exact, so every implementation gives the same sums (tested).
pub trait Kernel {
    /// `out[o] += sum_i W[o, i] * x[i]` for `o < out.len()`, where `x` is the concatenation of `parts`
    /// (`W.cols()` values in all). Summation order: parts in order, inputs ascending.
    #[inline]
    fn matvec_add(&self, w: &Matrix<'_>, parts: &[&[f32]], out: &mut [f32]) {
        match w.dtype {
            DType::F32 => matvec_f32(w, parts, out),
            DType::F16 => matvec_f16(w, parts, out),
            // integer matrices are the int8 path's ([`Kernel::tile_i8`]); the float path never gets one
            DType::I8 | DType::I32 => {}
        }
    }

    /// The int8 tile product of `N` input rows described by `spec` ([`TileSpec`]; exact for any i16 input whose
    /// pairs of products fit i32, so for uint8 `0..=255` as for int8). Each weight row is widened once per tile
    /// and used for all `N` rows.
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32])
    where
        Self: Sized;

    /// Packs the weights of `spec` into `p` for [`Kernel::tile_i8_packed`] where this kernel has a packed form and
    /// `p` has room for them ([`PACK_CAP`]); otherwise `p` is left holding nothing ([`Packed::holds`] false). Worth
    /// it for a layer multiplied over many whole tiles ([`TILE`] input rows) with the same columns. The default:
    /// no packed form.
    #[inline]
    fn pack(&self, spec: &TileSpec<'_, '_>, p: &mut Packed) {
        let _ = spec;
        p.clear();
    }

    /// [`Kernel::tile_i8`], with the weights read from `p` where it holds those of `spec` (packed by this kernel's
    /// [`Kernel::pack`]); the same sums either way. The default ignores `p`.
    #[inline]
    fn tile_i8_packed<const N: usize>(&self, spec: &TileSpec<'_, '_>, p: &Packed, x: &[i16], acc: &mut [i32])
    where
        Self: Sized,
    {
        let _ = p;
        self.tile_i8::<N>(spec, x, acc);
    }

    /// The int8 layers' requantization of one row: `out[o] = requantize_right(acc[o], mult[o], e[o])`
    /// ([`crate::quant::requantize_right`]) over the common length. Integer arithmetic: every implementation gives
    /// the same values (the same code, compiled for the instruction set: with AVX2 its 64-bit products and
    /// variable shifts vectorise).
    #[inline]
    fn requant_right(&self, acc: &[i32], mult: &[i32], e: &[u32], out: &mut [i32]) {
        requant_right_loop(acc, mult, e, out);
    }

    /// Runs `job` on this kernel, the whole job compiled for the kernel's instruction set: `Avx2` (and [`Native`]
    /// where it picks AVX2, once per job) runs it in a function built with AVX2 enabled, so that the int8 code
    /// around the tile products (means, requantization, the point branch's max, the head's f32 history term)
    /// is vectorised with 256-bit registers as well; every other kernel runs it as it is. The same values either
    /// way: the integer arithmetic is exact, and the f32 code is the same IEEE operations in the same order (Rust
    /// never contracts `a * b + c` into a fused multiply-add, and AVX2 does not enable FMA).
    #[inline(always)]
    fn compiled<J: Compiled>(&self, job: J) -> J::Out
    where
        Self: Sized,
    {
        job.run(self)
    }
}

/// A computation over the int8 kernels, generic in the kernel (a block of the int8 network, its head), for
/// [`Kernel::compiled`]. `run` should be `#[inline(always)]` and inline the code it wants compiled for the
/// kernel's instruction set: a function it calls that is not inlined keeps the build's baseline instructions.
pub trait Compiled {
    /// The result.
    type Out;
    /// Runs on `kernel`.
    fn run<K: Kernel>(self, kernel: &K) -> Self::Out;
}

/// [`Kernel::requant_right`]'s loop, inlined into each implementation (and so compiled for its instruction set).
#[inline(always)]
fn requant_right_loop(acc: &[i32], mult: &[i32], e: &[u32], out: &mut [i32]) {
    for (((d, &a), &m), &e) in out.iter_mut().zip(acc).zip(mult).zip(e) {
        *d = crate::quant::requantize_right(a, m, e);
    }
}

/// The reference kernel: portable loops only (LLVM vectorises the int8 dot products with what the target has:
/// SSE2 `pmaddwd`, NEON `smlal`).
#[derive(Clone, Copy, Debug, Default)]
pub struct Portable;

impl Kernel for Portable {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        tile_core::<N>(spec, x, acc, |_, _| None);
    }
}

#[cfg(target_arch = "x86_64")]
mod x86;
#[cfg(target_arch = "x86_64")]
pub use x86::{avx2_available, Avx2, Sse2};
#[cfg(target_arch = "aarch64")]
mod neon;
#[cfg(target_arch = "aarch64")]
pub use neon::{dotprod_available, Neon, NeonDot};

#[cfg(all(target_arch = "arm", tpcn_arm_dsp))]
mod arm_dsp;
#[cfg(all(target_arch = "arm", tpcn_arm_dsp))]
pub use arm_dsp::Dsp;

/// An instruction set an int8 kernel runs on (what [`Native`] chose: [`Native::isa`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// [`Portable`]: the portable loops (whatever the compiler vectorises them to).
    Portable,
    /// `Sse2`: x86-64 SSE2 `pmaddwd`.
    Sse2,
    /// `Avx2`: x86-64 AVX2 `vpmaddwd`.
    Avx2,
    /// `Neon`: aarch64 NEON `smlal`.
    Neon,
    /// `NeonDot`: aarch64 NEON `sdot` (the `dotprod` extension).
    NeonDot,
    /// `Dsp`: Arm DSP extension `SMLAD` (Armv7E-M, Armv8-M Mainline with DSP: Cortex-M4F, M7, M33).
    Dsp,
}

impl Isa {
    /// Lower-case name (`portable`, `sse2`, `avx2`, `neon`, `neon-dotprod`, `dsp`).
    pub const fn name(self) -> &'static str {
        match self {
            Isa::Portable => "portable",
            Isa::Sse2 => "sse2",
            Isa::Avx2 => "avx2",
            Isa::Neon => "neon",
            Isa::NeonDot => "neon-dotprod",
            Isa::Dsp => "dsp",
        }
    }
}

/// The best kernel this CPU runs, the engine's default: `Avx2` where [`avx2_available`], else `Sse2` on x86-64,
/// `NeonDot` where `dotprod_available`, else `Neon` on aarch64; `Dsp` on Arm with the DSP extension (`build.rs`
/// sets `tpcn_arm_dsp`: `thumbv7em-*`, or `+dsp`); else [`Portable`]. On x86-64 without compile-time AVX2 the
/// choice is made per tile product from the cached detection (one load and branch); on aarch64 with std and
/// without compile-time `dotprod` likewise (std's cached detection).
#[derive(Clone, Copy, Debug, Default)]
pub struct Native;

impl Native {
    /// The instruction set [`Native`]'s int8 products run on, on this CPU.
    pub fn isa() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if avx2_available() {
                Isa::Avx2
            } else {
                Isa::Sse2
            }
        }
        #[cfg(target_arch = "aarch64")]
        {
            if dotprod_available() {
                Isa::NeonDot
            } else {
                Isa::Neon
            }
        }
        #[cfg(all(target_arch = "arm", tpcn_arm_dsp))]
        {
            Isa::Dsp
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64", all(target_arch = "arm", tpcn_arm_dsp))))]
        {
            Isa::Portable
        }
    }
}

impl Kernel for Native {
    #[inline]
    fn pack(&self, spec: &TileSpec<'_, '_>, p: &mut Packed) {
        #[cfg(target_arch = "x86_64")]
        match Avx2::new() {
            Some(k) => k.pack(spec, p),
            None => p.clear(),
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = spec;
            p.clear();
        }
    }
    #[inline]
    fn tile_i8_packed<const N: usize>(&self, spec: &TileSpec<'_, '_>, p: &Packed, x: &[i16], acc: &mut [i32]) {
        #[cfg(target_arch = "x86_64")]
        match Avx2::new() {
            Some(k) => k.tile_i8_packed::<N>(spec, p, x, acc),
            None => Sse2.tile_i8::<N>(spec, x, acc),
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = p;
            self.tile_i8::<N>(spec, x, acc);
        }
    }
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        #[cfg(target_arch = "x86_64")]
        match Avx2::new() {
            Some(k) => k.tile_i8::<N>(spec, x, acc),
            None => Sse2.tile_i8::<N>(spec, x, acc),
        }
        #[cfg(target_arch = "aarch64")]
        match NeonDot::new() {
            Some(k) => k.tile_i8::<N>(spec, x, acc),
            None => Neon.tile_i8::<N>(spec, x, acc),
        }
        #[cfg(all(target_arch = "arm", tpcn_arm_dsp))]
        Dsp.tile_i8::<N>(spec, x, acc);
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64", all(target_arch = "arm", tpcn_arm_dsp))))]
        Portable.tile_i8::<N>(spec, x, acc);
    }
    #[inline]
    fn requant_right(&self, acc: &[i32], mult: &[i32], e: &[u32], out: &mut [i32]) {
        #[cfg(target_arch = "x86_64")]
        match Avx2::new() {
            Some(k) => k.requant_right(acc, mult, e, out),
            None => requant_right_loop(acc, mult, e, out),
        }
        #[cfg(not(target_arch = "x86_64"))]
        requant_right_loop(acc, mult, e, out);
    }
    #[inline(always)]
    fn compiled<J: Compiled>(&self, job: J) -> J::Out {
        // x86-64: the instruction set chosen once for the whole job (and the job compiled for it); elsewhere the
        // job runs on `Native`, which picks per tile product (aarch64's `NeonDot` adds only `sdot`)
        #[cfg(target_arch = "x86_64")]
        match Avx2::new() {
            Some(k) => k.compiled(job),
            None => job.run(&Sse2),
        }
        #[cfg(not(target_arch = "x86_64"))]
        job.run(self)
    }
}

/// Rows (points or voxels) per int8 tile: each weight row is read and widened once per tile.
pub const TILE: usize = 8;

/// Input columns of a widened int8 tile are padded (with zeros) to a multiple of this (one 256-bit register of
/// i16, two 128-bit ones).
pub const KSTEP: usize = 16;

/// `n` rounded up to a multiple of [`KSTEP`].
#[inline]
pub const fn padded(n: usize) -> usize {
    n.div_ceil(KSTEP) * KSTEP
}

/// The tile product of [`TileSpec`] with the dot products of `dots` (an instruction set's; `None`: not for these
/// lengths, the portable loop runs).
#[inline(always)]
fn tile_core<const N: usize>(
    spec: &TileSpec<'_, '_>,
    x: &[i16],
    acc: &mut [i32],
    dots: impl Fn(&[i16], &[&[i16]; N]) -> Option<[i32; N]>,
) {
    /// Weight columns widened per pass (a stack buffer; wider inputs take several passes).
    const KB: usize = 256;
    let TileSpec { w, k0, kp, rows, xstride, astride } = *spec;
    // rows past the matrix have no weights: their products are zero and add nothing
    let rows = rows.min(w.rows());
    let mut wb = [0i16; KB];
    let mut kb = 0;
    while kb < kp {
        let len = (kp - kb).min(KB);
        let xr: [&[i16]; N] = core::array::from_fn(|p| x.get(p * xstride + kb..p * xstride + kb + len).unwrap_or(&[]));
        let wbk = wb.get_mut(..len).unwrap_or(&mut []);
        // the weight columns of this pass inside the matrix, the same for every row; the columns past it are zero,
        // set once per pass (no row writes them)
        let real = w.cols().saturating_sub(k0 + kb).min(len);
        if let Some(pad) = wbk.get_mut(real..) {
            pad.fill(0);
        }
        for o in 0..rows {
            let Some(row) = w.row_i8(o).get(k0 + kb..k0 + kb + real) else { continue };
            for (d, &s) in wbk.iter_mut().zip(row) {
                *d = s as i8 as i16;
            }
            match dots(wbk, &xr) {
                Some(sums) => {
                    for (p, s) in sums.iter().enumerate() {
                        if let Some(a) = acc.get_mut(p * astride + o) {
                            *a += s;
                        }
                    }
                }
                None => {
                    for (p, xp) in xr.iter().enumerate() {
                        if let Some(a) = acc.get_mut(p * astride + o) {
                            *a += dot_i16(wbk, xp);
                        }
                    }
                }
            }
        }
        kb += len;
    }
}

/// `sum w[k] x[k]` over the common length: whole [`KSTEP`]-chunks into [`KSTEP`] i32 lanes (LLVM turns the
/// lane sums of i16 products into `pmaddwd` on x86-64 SSE2 and `smlal` on aarch64), then the remainder one by
/// one; exact. Not inlined: inlined into the tile loop, LLVM keeps the 16 lanes apart (`pmullw`/`pmulhw`) instead
/// of forming `pmaddwd`, and runs at half the rate (measured, docs/PERFORMANCE.md).
#[inline(never)]
fn dot_i16(w: &[i16], x: &[i16]) -> i32 {
    let mut acc = [0i32; KSTEP];
    let mut wc = w.chunks_exact(KSTEP);
    let mut xc = x.chunks_exact(KSTEP);
    for (wc, xc) in wc.by_ref().zip(xc.by_ref()) {
        for ((a, &wv), &xv) in acc.iter_mut().zip(wc).zip(xc) {
            *a += wv as i32 * xv as i32;
        }
    }
    let mut s: i32 = acc.iter().sum();
    for (&wv, &xv) in wc.remainder().iter().zip(xc.remainder()) {
        s += wv as i32 * xv as i32;
    }
    s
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

    #[cfg(all(target_arch = "x86_64", not(miri)))]
    #[test]
    fn avx2_detection_is_std_detection() {
        // the core's cpuid/xgetbv detection against std's (a second implementation), twice (the cached answer)
        assert_eq!(super::avx2_available(), std::is_x86_feature_detected!("avx2"));
        assert_eq!(super::avx2_available(), std::is_x86_feature_detected!("avx2"));
    }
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
            q: Quant::EMPTY,
        };
        let mut out = [0.0; 2];
        linear(&Portable, &layer, &[&[1.0, 2.0], &[3.0]], &mut out, false);
        assert_eq!(out, [0.5 + 1.0 + 4.0 + 9.0, -10.0 - 1.0 + 1.0 + 12.0]);
        linear(&Portable, &layer, &[&[1.0, 2.0, -5.0]], &mut out, true);
        // row 0: 0.5 + 1 + 4 - 15 = -9.5 -> 0; row 1: -10 - 1 + 1 - 20 = -30 -> 0
        assert_eq!(out, [0.0, 0.0]);
        assert_eq!(layer.weight.get(1, 2), 4.0);
        assert_eq!(layer.weight.row_block(1, 1).get(0, 0), -1.0);
    }

    #[test]
    fn int8_tile_kernels_are_exact() {
        // pseudo-random int8 matrices and inputs in the network's formats (int8 with -128, uint8 with 255, 12-bit
        // unsigned and signed), shapes around the chunk sizes; the portable and the SIMD tile products against a
        // naive i64 sum, for N = 1, 2 and TILE rows
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let shapes: &[(usize, usize, usize)] = if cfg!(miri) {
            // Miri interprets every MAC (the three shapes of before took 1,100 s there): two small shapes still
            // cover both kernels, one row and several, an offset column start and a tail
            &[(1, 8, 0), (5, 40, 3)]
        } else {
            &[(1, 8, 0), (64, 64, 0), (64, 66, 2), (33, 128, 0), (7, 300, 5), (60, 128, 0), (12, 300, 5), (9, 40, 0)]
        };
        for &(rows, cols, k0) in shapes {
            let w: std::vec::Vec<u8> = (0..rows * cols).map(|_| next() as u8).collect();
            let m = Matrix::new(DType::I8, rows, cols, &w).unwrap();
            let k = cols - k0;
            // input formats: int8, uint8, the 12-bit ReLU outputs (0..=4095) and signed 12-bit inputs
            for (kp, fmt) in [(k, 0), (padded(k), 0), (k, 1), (padded(k), 1), (padded(k), 2), (k, 3), (padded(k), 3)] {
                let stride = kp + 3;
                let mut x = std::vec![0i16; TILE * stride];
                for p in 0..TILE {
                    for j in 0..k {
                        let v = next();
                        x[p * stride + j] = match fmt {
                            0 => v as u8 as i8 as i16,
                            1 => v as u8 as i16,
                            2 => (v % 4096) as i16,
                            _ => (v % 4096) as i16 - 2048,
                        };
                    }
                }
                let naive = |p: usize, o: usize| -> i64 {
                    (0..k).map(|j| (w[o * cols + k0 + j] as i8 as i64) * x[p * stride + j] as i64).sum()
                };
                let spec = TileSpec { w: &m, k0, kp, rows, xstride: stride, astride: rows };
                // every kernel of this build: a whole tile, row by row, in pairs and in fours of rows (the AVX2
                // kernel widens the weights in registers for one or two rows, and for more transposes them into a
                // buffer with the output channels in the lanes: groups of eight output rows, then four, then one)
                type Part<'a> = &'a dyn Fn(usize, &mut [i32]);
                let check = |name: &str, tile: &dyn Fn(&mut [i32]), parts: [(usize, Part<'_>); 3]| {
                    let mut a = std::vec![7i32; TILE * rows];
                    tile(&mut a);
                    for p in 0..TILE {
                        for o in 0..rows {
                            let want = 7 + naive(p, o);
                            assert_eq!(a[p * rows + o] as i64, want, "{name} rows {rows} cols {cols} kp {kp}");
                        }
                    }
                    for (n, part) in parts {
                        let mut c = std::vec![7i32; TILE * rows];
                        for p in (0..TILE).step_by(n) {
                            part(p, &mut c[p * rows..]);
                        }
                        for p in 0..TILE {
                            for o in 0..rows {
                                let want = 7 + naive(p, o);
                                assert_eq!(
                                    c[p * rows + o] as i64,
                                    want,
                                    "{name} N={n} rows {rows} cols {cols} kp {kp}"
                                );
                            }
                        }
                    }
                };
                // the packed form (`Kernel::pack`, `tile_i8_packed`): a whole tile on the weights packed for this
                // spec; the same buffer then given a spec of other weights (a copy of the matrix with one weight
                // changed), which it does not hold: the product must be that matrix's, not the packed one's
                let mut w2 = w.clone();
                w2[cols - 1] = w2[cols - 1].wrapping_add(1);
                let m2 = Matrix::new(DType::I8, rows, cols, &w2).unwrap();
                let spec2 = TileSpec { w: &m2, ..spec };
                let packed = |name: &str,
                              packs: bool,
                              tile: &dyn Fn(&Packed, &TileSpec<'_, '_>, &mut [i32]),
                              pack: &dyn Fn(&mut Packed)| {
                    let mut pk = Packed::new();
                    pack(&mut pk);
                    // the AVX2 kernel packs every shape of 8 rows or more, columns a multiple of 16, one pass and room
                    let want_pack =
                        packs && rows >= 8 && kp % 16 == 0 && kp <= 256 && (rows / 8) * 8 * padded(k) <= PACK_CAP;
                    assert_eq!(pk.holds(&spec), want_pack, "{name} packs rows {rows} cols {cols} kp {kp}");
                    for (sp, wm) in [(&spec, &w), (&spec2, &w2)] {
                        let mut a = std::vec![7i32; TILE * rows];
                        tile(&pk, sp, &mut a);
                        for p in 0..TILE {
                            for o in 0..rows {
                                let want = 7
                                    + (0..k)
                                        .map(|j| (wm[o * cols + k0 + j] as i8 as i64) * x[p * stride + j] as i64)
                                        .sum::<i64>();
                                assert_eq!(
                                    a[p * rows + o] as i64,
                                    want,
                                    "{name} packed rows {rows} cols {cols} kp {kp}"
                                );
                            }
                        }
                    }
                };
                packed("Portable", false, &|pk, sp, a| Portable.tile_i8_packed::<TILE>(sp, pk, &x, a), &|pk| {
                    Portable.pack(&spec, pk)
                });
                packed(
                    "Native",
                    cfg!(target_arch = "x86_64") && Native::isa() == Isa::Avx2,
                    &|pk, sp, a| Native.tile_i8_packed::<TILE>(sp, pk, &x, a),
                    &|pk| Native.pack(&spec, pk),
                );
                #[cfg(target_arch = "x86_64")]
                if let Some(avx2) = Avx2::new() {
                    packed("Avx2", true, &|pk, sp, a| avx2.tile_i8_packed::<TILE>(sp, pk, &x, a), &|pk| {
                        avx2.pack(&spec, pk)
                    });
                }
                macro_rules! each_kernel {
                    ($($k:expr),*) => {$(
                        check(
                            stringify!($k),
                            &|a| $k.tile_i8::<TILE>(&spec, &x, a),
                            [
                                (1, &|p, a| $k.tile_i8::<1>(&spec, &x[p * stride..], a)),
                                (2, &|p, a| $k.tile_i8::<2>(&spec, &x[p * stride..], a)),
                                (4, &|p, a| $k.tile_i8::<4>(&spec, &x[p * stride..], a)),
                            ],
                        );
                    )*};
                }
                each_kernel!(Portable, Native);
                #[cfg(target_arch = "x86_64")]
                each_kernel!(Sse2);
                #[cfg(target_arch = "x86_64")]
                if let Some(avx2) = Avx2::new() {
                    each_kernel!(avx2);
                }
                #[cfg(all(target_arch = "arm", tpcn_arm_dsp))]
                each_kernel!(Dsp);
                #[cfg(target_arch = "aarch64")]
                each_kernel!(Neon);
                #[cfg(target_arch = "aarch64")]
                if let Some(dot) = NeonDot::new() {
                    each_kernel!(dot);
                }
            }
        }
        // the extreme products: -128 * -128 over 256 columns
        let w = [0x80u8; 256];
        let m = Matrix::new(DType::I8, 1, 256, &w).unwrap();
        let x = [-128i16; 256];
        let one = |m| TileSpec { w: m, k0: 0, kp: 256, rows: 1, xstride: 256, astride: 1 };
        let mut a = [0i32; 1];
        Native.tile_i8::<1>(&one(&m), &x, &mut a);
        assert_eq!(a[0], 256 * 16_384);
        // and the largest uint8 ones: 255 * -128 and 255 * 127
        let x = [255i16; 256];
        let mut a = [0i32; 1];
        Native.tile_i8::<1>(&one(&m), &x, &mut a);
        assert_eq!(a[0], 256 * 255 * -128);
        let w = [0x7fu8; 256];
        let m = Matrix::new(DType::I8, 1, 256, &w).unwrap();
        let mut a = [0i32; 1];
        Portable.tile_i8::<1>(&one(&m), &x, &mut a);
        assert_eq!(a[0], 256 * 255 * 127);
    }

    #[test]
    fn requant_right_is_the_same_in_every_kernel() {
        // random accumulators over the whole i32 range and shifted down, multipliers >= 0, right shifts 0..=31
        // (the clamp past 31 as well), lengths around the vector widths; each kernel against the scalar function
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for len in [0usize, 1, 7, 8, 9, 31, 64, 130] {
            for _ in 0..if cfg!(miri) { 2 } else { 200 } {
                let acc: std::vec::Vec<i32> = (0..len).map(|_| next() as i32 >> (next() % 24)).collect();
                let mult: std::vec::Vec<i32> = (0..len).map(|_| (next() as u32 >> 1) as i32).collect();
                let e: std::vec::Vec<u32> = (0..len).map(|_| (next() % 34) as u32).collect();
                let want: std::vec::Vec<i32> =
                    (0..len).map(|o| crate::quant::requantize_right(acc[o], mult[o], e[o])).collect();
                let check = |name: &str, k: &dyn Fn(&mut [i32])| {
                    let mut out = std::vec![0i32; len];
                    k(&mut out);
                    assert_eq!(out, want, "{name}, {len} channels");
                };
                check("Portable", &|o| Portable.requant_right(&acc, &mult, &e, o));
                check("Native", &|o| Native.requant_right(&acc, &mult, &e, o));
                #[cfg(target_arch = "x86_64")]
                if let Some(avx2) = Avx2::new() {
                    check("Avx2", &|o| avx2.requant_right(&acc, &mult, &e, o));
                }
            }
        }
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
        Portable.matvec_add(&w, &[&[2.0, 4.0]], &mut out);
        assert_eq!(out, [1.0 + 3.0 - 1.0, 1.0 + 4.0]);
        assert!(Matrix::new(DType::F16, 2, 3, &wb).is_none());
    }
}
