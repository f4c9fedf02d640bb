//! aarch64 int8 kernels: NEON (Advanced SIMD, part of the aarch64 baseline, so no detection): `smlal`/`smlal2`
//! multiply-accumulates of i16 lanes into i32 lanes; and `SDOT` (the `dotprod` extension: optional from Armv8.2,
//! in Cortex-A55, A75, A76 and later), chosen at compile time (`-C target-feature=+dotprod`) or, in builds with
//! std, detected at run time.

use super::{DType, Kernel, Portable, TileSpec};

/// aarch64 NEON: its own tile loop (not `tile_core`'s): each 16-column chunk of a weight row is loaded
/// as int8 and widened in registers (`sxtl`/`sxtl2`, no stack buffer), then multiplied into one i32x4
/// accumulator per input row and output (`smlal`/`smlal2`), the weight chunk kept in registers across the `N`
/// input rows and each input chunk across 8 or 4 outputs (one input row) or 2 (several); each accumulator is
/// reduced once per output (`addv`, or `addp` for four outputs together). The same exact sums as [`Portable`] (integer
/// additions in another order); where an input row or an accumulator is out of range it runs [`Portable`], which
/// skips the pieces out of range.
#[derive(Clone, Copy, Debug, Default)]
pub struct Neon;

impl Kernel for Neon {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        if !simd::tile_neon::<N>(spec, x, acc) {
            Portable.tile_i8::<N>(spec, x, acc);
        }
    }
}

/// aarch64 NEON with `SDOT` (`dotprod`: 16 int8 products into 4 i32 lanes per instruction): the tile's inputs are
/// narrowed to int8 once per tile product (uint8 activations as `x - 128`, the weights' row sums times 128 added
/// back, exact), then each 16-column weight chunk is multiplied by each input row with one `sdot`, the chunk kept
/// across the `N` input rows and each input chunk across 8 or 4 outputs (one row) or 2 (a tile). Inputs that are
/// neither int8 nor uint8 (the head's first layer reads wider values) take [`Neon`]. The same exact sums as
/// [`Portable`]. A value exists only on a CPU with `dotprod` ([`NeonDot::new`]).
#[derive(Clone, Copy, Debug)]
pub struct NeonDot {
    /// Private: only [`NeonDot::new`] makes one, after the detection.
    _detected: (),
}

impl NeonDot {
    /// The `SDOT` kernel, or `None` where this CPU has no `dotprod` ([`dotprod_available`]).
    #[inline]
    pub fn new() -> Option<Self> {
        dotprod_available().then_some(NeonDot { _detected: () })
    }
}

impl Kernel for NeonDot {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        // SAFETY: `self` exists, so `NeonDot::new` found `dotprod` (enabled at compile time, or detected on this
        // CPU at run time), which is all `tile_dot` requires.
        #[allow(unsafe_code)]
        let done = unsafe { dot::tile_dot::<N>(spec, x, acc) };
        if !done {
            Neon.tile_i8::<N>(spec, x, acc);
        }
    }
}

/// Whether this CPU runs `SDOT` (`dotprod`): `true` where the build enables it (`target_feature = "dotprod"`);
/// else, in builds with std (feature `std`, tests), detected at run time (`is_aarch64_feature_detected!`, cached
/// by std); `false` in `no_std` builds without the compile-time feature (and under Miri).
#[inline]
pub fn dotprod_available() -> bool {
    #[cfg(target_feature = "dotprod")]
    {
        true
    }
    #[cfg(all(not(target_feature = "dotprod"), any(test, feature = "std"), not(miri)))]
    {
        std::arch::is_aarch64_feature_detected!("dotprod")
    }
    #[cfg(all(not(target_feature = "dotprod"), not(all(any(test, feature = "std"), not(miri)))))]
    {
        false
    }
}

mod simd {
    use core::arch::aarch64::{
        int16x8_t, int32x4_t, int8x16_t, vaddq_s32, vaddvq_s32, vdupq_n_s32, vget_low_s16, vget_low_s8, vmlal_high_s16,
        vmlal_s16, vmovl_high_s8, vmovl_s8, vpaddq_s32,
    };

    use super::{DType, TileSpec};

    /// Columns of one chunk: 16 int8 weights (one 128-bit load), two 128-bit registers of i16 inputs.
    const CHUNK: usize = 16;

    /// 16 int8 at `p`.
    ///
    /// # Safety
    /// `p` must be readable for 16 bytes.
    #[allow(unsafe_code)]
    #[inline(always)]
    pub(super) unsafe fn load_i8(p: *const i8) -> int8x16_t {
        #[cfg(target_os = "none")]
        {
            let v: int8x16_t;
            // SAFETY: `p` is readable for 16 bytes (this function's contract); `ld1` of bytes needs no alignment.
            // Bare-metal aarch64 targets are built with `+strict-align`, under which LLVM splits `vld1q_s8` into
            // 16 byte loads: `ld1` is the one instruction that loads them there.
            unsafe {
                core::arch::asm!("ld1 {{{v:v}.16b}}, [{p}]", v = lateout(vreg) v, p = in(reg) p,
                    options(pure, readonly, nostack, preserves_flags));
            }
            v
        }
        #[cfg(not(target_os = "none"))]
        // SAFETY: `p` is readable for 16 bytes (this function's contract); NEON is baseline.
        unsafe {
            core::arch::aarch64::vld1q_s8(p)
        }
    }

    /// 8 i16 at `p`.
    ///
    /// # Safety
    /// `p` must be readable for 8 i16 and aligned to 2 bytes.
    #[allow(unsafe_code)]
    #[inline(always)]
    pub(super) unsafe fn load_i16(p: *const i16) -> int16x8_t {
        #[cfg(target_os = "none")]
        {
            let v: int16x8_t;
            // SAFETY: `p` is readable for 8 i16 and aligned to 2 bytes (this function's contract), all `ld1` of
            // halfwords needs under `+strict-align` (where LLVM splits `vld1q_s16` into 8 halfword loads).
            unsafe {
                core::arch::asm!("ld1 {{{v:v}.8h}}, [{p}]", v = lateout(vreg) v, p = in(reg) p,
                    options(pure, readonly, nostack, preserves_flags));
            }
            v
        }
        #[cfg(not(target_os = "none"))]
        // SAFETY: `p` is readable for 8 i16 and aligned (this function's contract); NEON is baseline.
        unsafe {
            core::arch::aarch64::vld1q_s16(p)
        }
    }

    /// 4 i32 at `p`.
    ///
    /// # Safety
    /// `p` must be readable for 4 i32 and aligned to 4 bytes.
    #[allow(unsafe_code)]
    #[inline(always)]
    pub(super) unsafe fn load_i32(p: *const i32) -> int32x4_t {
        #[cfg(target_os = "none")]
        {
            let v: int32x4_t;
            // SAFETY: `p` is readable for 4 i32 and aligned to 4 bytes (this function's contract), all `ld1` of
            // words needs under `+strict-align` (where LLVM splits `vld1q_s32`).
            unsafe {
                core::arch::asm!("ld1 {{{v:v}.4s}}, [{p}]", v = lateout(vreg) v, p = in(reg) p,
                    options(pure, readonly, nostack, preserves_flags));
            }
            v
        }
        #[cfg(not(target_os = "none"))]
        // SAFETY: `p` is readable for 4 i32 and aligned (this function's contract); NEON is baseline.
        unsafe {
            core::arch::aarch64::vld1q_s32(p)
        }
    }

    /// Stores 4 i32 at `p`.
    ///
    /// # Safety
    /// `p` must be writable for 4 i32 and aligned to 4 bytes.
    #[allow(unsafe_code)]
    #[inline(always)]
    pub(super) unsafe fn store_i32(p: *mut i32, v: int32x4_t) {
        #[cfg(target_os = "none")]
        // SAFETY: `p` is writable for 4 i32 and aligned to 4 bytes (this function's contract), all `st1` of words
        // needs under `+strict-align` (where LLVM splits `vst1q_s32`).
        unsafe {
            core::arch::asm!("st1 {{{v:v}.4s}}, [{p}]", v = in(vreg) v, p = in(reg) p,
                options(nostack, preserves_flags));
        }
        #[cfg(not(target_os = "none"))]
        // SAFETY: `p` is writable for 4 i32 and aligned (this function's contract); NEON is baseline.
        unsafe {
            core::arch::aarch64::vst1q_s32(p, v)
        }
    }

    /// Stores 16 int8 at `p`.
    ///
    /// # Safety
    /// `p` must be writable for 16 bytes.
    #[allow(unsafe_code)]
    #[inline(always)]
    pub(super) unsafe fn store_i8(p: *mut i8, v: int8x16_t) {
        #[cfg(target_os = "none")]
        // SAFETY: `p` is writable for 16 bytes (this function's contract); `st1` of bytes needs no alignment
        // (LLVM splits `vst1q_s8` into byte stores under `+strict-align`).
        unsafe {
            core::arch::asm!("st1 {{{v:v}.16b}}, [{p}]", v = in(vreg) v, p = in(reg) p,
                options(nostack, preserves_flags));
        }
        #[cfg(not(target_os = "none"))]
        // SAFETY: `p` is writable for 16 bytes (this function's contract); NEON is baseline.
        unsafe {
            core::arch::aarch64::vst1q_s8(p, v)
        }
    }

    /// `s[p][r] += w_r[..16] * x_p[..16]` for `p < N`, `r < R` (i32 lanes), `w[r]` the chunk's 16 int8 weights of
    /// output row `r`: each input chunk is loaded once for the `R` rows, each weight chunk once for the `N` rows.
    ///
    /// # Safety
    /// Each `w[r]` must be readable for 16 bytes, and each `xs[p]` for 16 i16 (aligned to 2 bytes).
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn chunk<const N: usize, const R: usize>(
        w: &[*const i8; R],
        xs: &[*const i16; N],
        s: &mut [[int32x4_t; R]; N],
    ) {
        // SAFETY: NEON is part of the aarch64 baseline; the loads read 16 bytes at each `w[r]` and 16 i16 at each
        // `xs[p]`, readable by this function's contract.
        unsafe {
            let wv: [(int16x8_t, int16x8_t); R] = w.map(|p| {
                let v = load_i8(p);
                (vmovl_s8(vget_low_s8(v)), vmovl_high_s8(v))
            });
            for (sp, &xp) in s.iter_mut().zip(xs) {
                let (x0, x1) = (load_i16(xp), load_i16(xp.add(8)));
                for (a, &(wl, wh)) in sp.iter_mut().zip(&wv) {
                    *a = vmlal_s16(*a, vget_low_s16(wl), vget_low_s16(x0));
                    *a = vmlal_high_s16(*a, wl, x0);
                    *a = vmlal_s16(*a, vget_low_s16(wh), vget_low_s16(x1));
                    *a = vmlal_high_s16(*a, wh, x1);
                }
            }
        }
    }

    /// The tile product of `spec` ([`TileSpec`]) with NEON; `false` (nothing written) unless every input row
    /// (`kp` values at `p * xstride`) and every accumulator (`p * astride + o`, `o < rows`) is in range, so that
    /// the caller runs the portable loop, which skips the pieces out of range. Output rows go 8, then 4 at a time
    /// for one input row (the input chunk shared, four sums reduced together), 2 at a time for several.
    #[inline]
    pub(super) fn tile_neon<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) -> bool {
        let TileSpec { w, kp, rows, xstride, astride, .. } = *spec;
        // rows past the matrix have no weights: their products are zero and add nothing
        let rows = rows.min(w.rows());
        if N == 0 || rows == 0 {
            return true;
        }
        // a matrix that is not int8 has no int8 rows (the portable loop adds nothing either); an int8 one holds
        // `rows * cols` bytes (`Matrix::new`), checked again as the row offsets rely on it
        if w.dtype != DType::I8 {
            return true;
        }
        if !matches!(w.rows.checked_mul(w.cols), Some(n) if n <= w.bytes.len()) {
            return false;
        }
        let last = N - 1;
        let x_end = last.checked_mul(xstride).and_then(|v| v.checked_add(kp));
        let a_end = last.checked_mul(astride).and_then(|v| v.checked_add(rows));
        if !matches!(x_end, Some(e) if e <= x.len()) || !matches!(a_end, Some(e) if e <= acc.len()) {
            return false;
        }
        let mut o = 0;
        if N == 1 {
            while o + 8 <= rows {
                rows_neon::<N, 8>(spec, o, x, acc);
                o += 8;
            }
            while o + 4 <= rows {
                rows_neon::<N, 4>(spec, o, x, acc);
                o += 4;
            }
        } else {
            while o + 2 <= rows {
                rows_neon::<N, 2>(spec, o, x, acc);
                o += 2;
            }
        }
        while o < rows {
            rows_neon::<N, 1>(spec, o, x, acc);
            o += 1;
        }
        true
    }

    /// Output rows `o0 .. o0 + R` of [`tile_neon`] (whose range checks hold: every input row has `kp` values and
    /// every accumulator is in `acc`).
    #[allow(unsafe_code)]
    #[inline(always)]
    fn rows_neon<const N: usize, const R: usize>(spec: &TileSpec<'_, '_>, o0: usize, x: &[i16], acc: &mut [i32]) {
        let TileSpec { w, k0, kp, xstride, astride, .. } = *spec;
        // the weight columns inside the matrix (those past it are zero and add nothing); `full`: the chunks with
        // 16 of them, `vec`: the chunks with 16 inputs in every row
        let real = w.cols().saturating_sub(k0).min(kp);
        let full = real / CHUNK * CHUNK;
        let vec = kp / CHUNK * CHUNK;
        // row `o0 + r`'s weights are `w.bytes[off[r] .. off[r] + real]`: `o0 + r < rows <= w.rows()` and
        // `k0 + real <= cols` where `real > 0`, so inside the matrix (`rows * cols` bytes, checked by the caller)
        let (wb, cols) = (w.bytes, w.cols);
        let off: [usize; R] = core::array::from_fn(|r| (o0 + r) * cols + k0);
        let wrow = |r: usize, from: usize| off.get(r).and_then(|&o| wb.get(o + from..o + real)).unwrap_or(&[]);
        // SAFETY: NEON is baseline; `vdupq_n_s32` only sets a register.
        #[allow(unused_unsafe)]
        let zero = unsafe { vdupq_n_s32(0) };
        let mut s = [[zero; R]; N];
        let mut c = 0;
        while c < full {
            let ws = off.map(|o| wb.as_ptr().wrapping_add(o + c).cast::<i8>());
            let xs: [*const i16; N] = core::array::from_fn(|p| x.as_ptr().wrapping_add(p * xstride + c));
            // SAFETY: `c + 16 <= full <= real`, so the weights are inside each row (above); `c + 16 <= kp`
            // (`real <= kp`) and `p * xstride + kp <= x.len()` for `p < N` (checked by `tile_neon`), so each input
            // row's 16 values are inside `x` (a `&[i16]`: aligned).
            unsafe { chunk::<N, R>(&ws, &xs, &mut s) };
            c += CHUNK;
        }
        if c < vec && c < real {
            // the last real weights (fewer than 16) zero-padded; the inputs have 16 values here
            let mut wt = [[0u8; CHUNK]; R];
            for (r, d) in wt.iter_mut().enumerate() {
                let src = wrow(r, c);
                if let Some(d) = d.get_mut(..src.len()) {
                    d.copy_from_slice(src);
                }
            }
            let ws: [*const i8; R] = core::array::from_fn(|r| wt.as_ptr().wrapping_add(r).cast::<i8>());
            let xs: [*const i16; N] = core::array::from_fn(|p| x.as_ptr().wrapping_add(p * xstride + c));
            // SAFETY: each `wt[r]` has 16 bytes; `c + 16 <= vec <= kp` and `p * xstride + kp <= x.len()` for
            // `p < N` (checked by `tile_neon`), so each input row's 16 values are inside `x`.
            unsafe { chunk::<N, R>(&ws, &xs, &mut s) };
            c += CHUNK;
        }
        for (p, sp) in s.iter().enumerate() {
            let base = p * astride + o0;
            let xp = x.get(p * xstride + c..p * xstride + kp).unwrap_or(&[]);
            let mut v = [0i32; R];
            if R % 4 == 0 {
                if let Some(out) = acc.get_mut(base..base + R) {
                    for (o4, a4) in out.chunks_exact_mut(4).zip(sp.chunks_exact(4)) {
                        if let [a0, a1, a2, a3] = a4 {
                            // SAFETY: NEON is baseline; `o4` has 4 i32 (the load and the store stay inside it).
                            unsafe {
                                let t = vpaddq_s32(vpaddq_s32(*a0, *a1), vpaddq_s32(*a2, *a3));
                                let d = o4.as_mut_ptr();
                                store_i32(d, vaddq_s32(load_i32(d), t));
                            }
                        }
                    }
                    // the columns left (`kp` not a multiple of 16), one by one
                    if c < real {
                        for (r, d) in out.iter_mut().enumerate() {
                            for (&wv, &xv) in wrow(r, c).iter().zip(xp) {
                                *d = d.wrapping_add(wv as i8 as i32 * xv as i32);
                            }
                        }
                    }
                    continue;
                }
            }
            for (r, (v, a)) in v.iter_mut().zip(sp).enumerate() {
                // SAFETY: NEON is baseline; `addv` reads a register.
                #[allow(unused_unsafe)]
                let mut t = unsafe { vaddvq_s32(*a) };
                // the columns left (`kp` not a multiple of 16), one by one
                for (&wv, &xv) in wrow(r, c.min(real)).iter().zip(xp) {
                    t = t.wrapping_add(wv as i8 as i32 * xv as i32);
                }
                *v = t;
            }
            for (r, v) in v.iter().enumerate() {
                if let Some(d) = acc.get_mut(base + r) {
                    *d = d.wrapping_add(*v);
                }
            }
        }
    }
}

/// The `SDOT` tile product ([`NeonDot`]).
mod dot {
    use core::arch::aarch64::{
        int32x4_t, int8x16_t, vaddq_s32, vaddvq_s32, vandq_s16, vcombine_s8, vdupq_n_s16, vdupq_n_s32, vdupq_n_s8,
        vmaxq_s16, vmaxvq_s16, vminq_s16, vminvq_s16, vmovn_s16, vpaddq_s32, vshlq_n_s32, vshrq_n_s16, vsubq_s16,
    };

    use super::simd::{load_i16, load_i32, load_i8, store_i32, store_i8};
    use super::{DType, TileSpec};

    /// Columns of one chunk (one `sdot` per input row and output).
    const CHUNK: usize = 16;
    /// Input columns narrowed per pass (a stack buffer of `N` rows; wider inputs take several passes).
    const KB: usize = 256;

    /// `a += sum of the four products of each i32 lane` (`SDOT`, 16 int8 products).
    #[allow(unsafe_code)]
    #[inline(always)]
    fn sdot(a: int32x4_t, b: int8x16_t, c: int8x16_t) -> int32x4_t {
        let mut a = a;
        // SAFETY: only inlined into `tile_dot` (a `dotprod` function, run only on a CPU with `dotprod`); the
        // instruction reads and writes registers only.
        unsafe {
            core::arch::asm!("sdot {a:v}.4s, {b:v}.16b, {c:v}.16b", a = inout(vreg) a, b = in(vreg) b,
                c = in(vreg) c, options(pure, nomem, nostack, preserves_flags));
        }
        a
    }

    /// Bits of an input's low part in the split form of [`tile_dot`]: `x = 2^SPLIT h + l`, `l` in `0..2^SPLIT`.
    const SPLIT: i32 = 6;

    /// The tile product of `spec` with `SDOT`; `false` (nothing written) where an input row or accumulator is out
    /// of range or an input is outside `-8192..=8191`: the caller runs [`super::Neon`]. int8 inputs (`-128..=127`)
    /// go through one `sdot` as they are, uint8 ones (`0..=255`) minus 128 (the shift corrected per output); wider
    /// ones (the 12-bit activations, `0..=4095`, and signed inputs in `-2048..=2047`) are split exactly into
    /// `x = 64 h + l` (`h = x >> 6` in `-128..=127`, `l = x & 63`), two int8 planes, two `sdot` per chunk, and
    /// `sum w x = 64 sum w h + sum w l` (wrapping i32 arithmetic: exact wherever the sum fits i32).
    ///
    /// # Safety
    /// The CPU must run `dotprod` (`super::dotprod_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "dotprod")]
    pub(super) unsafe fn tile_dot<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) -> bool {
        let TileSpec { w, k0, kp, rows, xstride, astride } = *spec;
        let rows = rows.min(w.rows());
        if N == 0 || rows == 0 {
            return true;
        }
        // a matrix that is not int8 has no int8 rows (the portable loop adds nothing either); an int8 one holds
        // `rows * cols` bytes (`Matrix::new`), checked again as the row offsets rely on it
        if w.dtype != DType::I8 {
            return true;
        }
        if !matches!(w.rows.checked_mul(w.cols), Some(n) if n <= w.bytes.len()) {
            return false;
        }
        let last = N - 1;
        let x_end = last.checked_mul(xstride).and_then(|v| v.checked_add(kp));
        let a_end = last.checked_mul(astride).and_then(|v| v.checked_add(rows));
        if !matches!(x_end, Some(e) if e <= x.len()) || !matches!(a_end, Some(e) if e <= acc.len()) {
            return false;
        }
        // the weight columns inside the matrix; the columns through `sdot`: whole chunks of inputs that meet a real
        // weight (the rest of a chunk's weights zero-padded); the columns left one by one
        let real = w.cols().saturating_sub(k0).min(kp);
        let lim = (real.div_ceil(CHUNK) * CHUNK).min(kp / CHUNK * CHUNK);
        // the inputs' format: int8 (as they are) or uint8 (minus 128)
        // SAFETY: NEON is baseline; the loads read 8 i16 at `p * xstride + c` with `c + 8 <= lim <= kp` and
        // `p * xstride + kp <= x.len()` (checked above).
        let (lo, hi) = unsafe {
            let (mut lo, mut hi) = (vdupq_n_s16(i16::MAX), vdupq_n_s16(i16::MIN));
            for p in 0..N {
                let xp = x.as_ptr().wrapping_add(p * xstride);
                let mut c = 0;
                while c < lim {
                    let v = load_i16(xp.add(c));
                    (lo, hi) = (vminq_s16(lo, v), vmaxq_s16(hi, v));
                    c += 8;
                }
            }
            (vminvq_s16(lo), vmaxvq_s16(hi))
        };
        let (shift, split): (i16, bool) = if lim == 0 || (lo >= -128 && hi <= 127) {
            (0, false)
        } else if lo >= 0 && hi <= 255 {
            (128, false)
        } else if lo >= -(128 << SPLIT) && hi < (128 << SPLIT) {
            (0, true)
        } else {
            return false;
        };
        if split {
            // SAFETY: the CPU runs `dotprod` (this function's contract); the range checks above hold.
            unsafe { tile_split::<N>(spec, x, acc, real, lim) };
            return true;
        }
        // the narrowed inputs of one pass, row `p` at `p * KB`: only the `len` bytes a pass writes are read, so
        // the buffer is not cleared (2 KiB per tile product)
        let mut xbuf = core::mem::MaybeUninit::<[[i8; KB]; N]>::uninit();
        let xb = xbuf.as_mut_ptr().cast::<i8>();
        let mut kb = 0;
        while kb < lim {
            let len = (lim - kb).min(KB);
            // SAFETY: NEON is baseline; the loads read 16 i16 at `p * xstride + kb + c` with `kb + c + 16 <= lim
            // <= kp` and `p * xstride + kp <= x.len()`; the stores write 16 bytes at `p * KB + c` of `xbuf`
            // (`p < N`, `c + 16 <= len <= KB`).
            unsafe {
                let sh = vdupq_n_s16(shift);
                for p in 0..N {
                    let xp = x.as_ptr().wrapping_add(p * xstride + kb);
                    let xd = xb.add(p * KB);
                    let mut c = 0;
                    while c < len {
                        let (a, b) = (vsubq_s16(load_i16(xp.add(c)), sh), vsubq_s16(load_i16(xp.add(c + 8)), sh));
                        store_i8(xd.add(c), vcombine_s8(vmovn_s16(a), vmovn_s16(b)));
                        c += CHUNK;
                    }
                }
            }
            let pass = Pass { k0: k0 + kb, len, real: real.saturating_sub(kb).min(len), shift: shift != 0 };
            let mut o = 0;
            if N == 1 {
                while o + 8 <= rows {
                    // SAFETY: `xb` has `N` rows of `KB` bytes, the first `len` of each written above.
                    unsafe { rows_dot::<N, 8>(spec, &pass, o, xb, acc) };
                    o += 8;
                }
                while o + 4 <= rows {
                    // SAFETY: `xb` has `N` rows of `KB` bytes, the first `len` of each written above.
                    unsafe { rows_dot::<N, 4>(spec, &pass, o, xb, acc) };
                    o += 4;
                }
            } else {
                while o + 2 <= rows {
                    // SAFETY: `xb` has `N` rows of `KB` bytes, the first `len` of each written above.
                    unsafe { rows_dot::<N, 2>(spec, &pass, o, xb, acc) };
                    o += 2;
                }
            }
            while o < rows {
                // SAFETY: `xb` has `N` rows of `KB` bytes, the first `len` of each written above.
                unsafe { rows_dot::<N, 1>(spec, &pass, o, xb, acc) };
                o += 1;
            }
            kb += len;
        }
        tail_columns::<N>(spec, x, acc, real, lim);
        true
    }

    /// The columns `lim .. real` of [`tile_dot`] (those past the whole chunks: `kp` not a multiple of 16), one by
    /// one from the i16 inputs.
    #[inline(always)]
    fn tail_columns<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32], real: usize, lim: usize) {
        let TileSpec { w, k0, kp, rows, xstride, astride } = *spec;
        let rows = rows.min(w.rows());
        let end = real.min(kp);
        if lim < end {
            for o in 0..rows {
                let Some(tail) = w.row_i8(o).get(k0 + lim..k0 + end) else { continue };
                for p in 0..N {
                    let xp = x.get(p * xstride + lim..p * xstride + end).unwrap_or(&[]);
                    let mut v = 0i32;
                    for (&wv, &xv) in tail.iter().zip(xp) {
                        v = v.wrapping_add(wv as i8 as i32 * xv as i32);
                    }
                    if let Some(d) = acc.get_mut(p * astride + o) {
                        *d = d.wrapping_add(v);
                    }
                }
            }
        }
    }

    /// [`tile_dot`]'s split form (inputs in `-8192..=8191`): per pass the inputs narrowed into two int8 planes,
    /// the high parts `x >> 6` and the low parts `x & 63`, then per output row and input row two `sdot` per
    /// chunk, combined as `64 hi + lo` once per output.
    ///
    /// # Safety
    /// The CPU must run `dotprod`; `tile_dot`'s range checks hold (every input row holds `kp` values, every
    /// accumulator is in `acc`, the matrix holds `rows * cols` bytes), `lim <= kp` a multiple of 16, and every
    /// input in the chunks below `lim` is in `-8192..=8191`.
    #[allow(unsafe_code)]
    #[target_feature(enable = "dotprod")]
    unsafe fn tile_split<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32], real: usize, lim: usize) {
        let TileSpec { w, k0, rows, xstride, .. } = *spec;
        let rows = rows.min(w.rows());
        // the two planes of one pass, row `p` at `p * KB` of each: only the `len` bytes a pass writes are read
        let mut hbuf = core::mem::MaybeUninit::<[[i8; KB]; N]>::uninit();
        let mut lbuf = core::mem::MaybeUninit::<[[i8; KB]; N]>::uninit();
        let (hb, lb) = (hbuf.as_mut_ptr().cast::<i8>(), lbuf.as_mut_ptr().cast::<i8>());
        let mut kb = 0;
        while kb < lim {
            let len = (lim - kb).min(KB);
            // SAFETY: NEON is baseline; the loads read 16 i16 at `p * xstride + kb + c` with `kb + c + 16 <= lim
            // <= kp` and `p * xstride + kp <= x.len()` (this function's contract); the stores write 16 bytes at
            // `p * KB + c` of each plane (`p < N`, `c + 16 <= len <= KB`). Each value is in `-8192..=8191`, so its
            // high part fits i8 and the narrowing keeps it.
            unsafe {
                let mask = vdupq_n_s16((1 << SPLIT) - 1);
                for p in 0..N {
                    let xp = x.as_ptr().wrapping_add(p * xstride + kb);
                    let mut c = 0;
                    while c < len {
                        let (a, b) = (load_i16(xp.add(c)), load_i16(xp.add(c + 8)));
                        let h = vcombine_s8(vmovn_s16(vshrq_n_s16::<SPLIT>(a)), vmovn_s16(vshrq_n_s16::<SPLIT>(b)));
                        let l = vcombine_s8(vmovn_s16(vandq_s16(a, mask)), vmovn_s16(vandq_s16(b, mask)));
                        store_i8(hb.add(p * KB + c), h);
                        store_i8(lb.add(p * KB + c), l);
                        c += CHUNK;
                    }
                }
            }
            let pass = Pass { k0: k0 + kb, len, real: real.saturating_sub(kb).min(len), shift: false };
            // register blocks: 4 outputs of one input row, or 2 outputs of 4 input rows (two accumulators per
            // output and row: 16 of the 32 registers)
            let mut o = 0;
            if N == 1 {
                while o + 4 <= rows {
                    // SAFETY: both planes have `N` rows of `KB` bytes, the first `len` of each written above.
                    unsafe { rows_split::<1, 4>(spec, &pass, o, 0, hb, lb, acc) };
                    o += 4;
                }
            } else if N % 4 == 0 {
                while o + 2 <= rows {
                    for p0 in (0..N).step_by(4) {
                        // SAFETY: as above (input rows `p0 .. p0 + 4` of the `N`).
                        unsafe { rows_split::<4, 2>(spec, &pass, o, p0, hb, lb, acc) };
                    }
                    o += 2;
                }
            }
            while o < rows {
                // SAFETY: as above.
                unsafe { rows_split::<N, 1>(spec, &pass, o, 0, hb, lb, acc) };
                o += 1;
            }
            kb += len;
        }
        tail_columns::<N>(spec, x, acc, real, lim);
    }

    /// `hi[p][r] += sdot(w_r, hb_p[c..c + 16])`, `lo[p][r] += sdot(w_r, lb_p[c..c + 16])`.
    ///
    /// # Safety
    /// Each `w[r]` must be readable for 16 bytes, and `hb + p * KB + c`, `lb + p * KB + c` for 16 bytes (`p < N`);
    /// the CPU must run `dotprod` (only inlined into [`tile_split`]).
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn split_chunk<const N: usize, const R: usize>(
        w: &[*const i8; R],
        hb: *const i8,
        lb: *const i8,
        c: usize,
        hi: &mut [[int32x4_t; R]; N],
        lo: &mut [[int32x4_t; R]; N],
    ) {
        // SAFETY: the loads are inside what this function's contract makes readable; NEON is baseline.
        unsafe {
            let wv: [int8x16_t; R] = w.map(|p| load_i8(p));
            for (p, (hp, lp)) in hi.iter_mut().zip(lo.iter_mut()).enumerate() {
                let (hv, lv) = (load_i8(hb.add(p * KB + c)), load_i8(lb.add(p * KB + c)));
                for ((h, l), &wr) in hp.iter_mut().zip(lp.iter_mut()).zip(&wv) {
                    *h = sdot(*h, wr, hv);
                    *l = sdot(*l, wr, lv);
                }
            }
        }
    }

    /// Output rows `o0 .. o0 + R` of input rows `p0 .. p0 + M` of one pass of [`tile_split`]: `hi[p][r]`,
    /// `lo[p][r]` the `sdot` sums of the two planes, added to the accumulators as `64 hi + lo`.
    ///
    /// # Safety
    /// `hb` and `lb` must point at rows of `KB` bytes (row `p` at `p * KB`), rows `p0 .. p0 + M` among the
    /// tile's, the first `pass.len` of each written; [`tile_split`]'s contract holds (only inlined into it).
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn rows_split<const M: usize, const R: usize>(
        spec: &TileSpec<'_, '_>,
        pass: &Pass,
        o0: usize,
        p0: usize,
        hb: *const i8,
        lb: *const i8,
        acc: &mut [i32],
    ) {
        // the planes from input row `p0` on
        let (hb, lb) = (hb.wrapping_add(p0 * KB), lb.wrapping_add(p0 * KB));
        let w = spec.w;
        let Pass { k0, len, real, .. } = *pass;
        let full = real / CHUNK * CHUNK;
        // row `o0 + r`'s weights are `w.bytes[off[r] .. off[r] + real]` (inside the matrix, as in `rows_dot`)
        let (wb, cols) = (w.bytes, w.cols);
        let off: [usize; R] = core::array::from_fn(|r| (o0 + r) * cols + k0);
        // SAFETY: NEON is baseline; this only sets a register.
        #[allow(unused_unsafe)]
        let zero = unsafe { vdupq_n_s32(0) };
        let mut hi = [[zero; R]; M];
        let mut lo = [[zero; R]; M];
        let mut c = 0;
        while c < full {
            let ws = off.map(|o| wb.as_ptr().wrapping_add(o + c).cast::<i8>());
            // SAFETY: each `ws[r]` points at 16 readable bytes (`c + 16 <= full <= real`: inside row `o0 + r`);
            // each plane's row `p` has its first `len >= full` bytes written (this function's contract).
            unsafe { split_chunk::<M, R>(&ws, hb, lb, c, &mut hi, &mut lo) };
            c += CHUNK;
        }
        if c < real.min(len) {
            // the last real weights (fewer than 16) zero-padded
            let wt = last_chunk::<R>(wb, &off, c, real);
            let ws: [*const i8; R] = core::array::from_fn(|r| wt.as_ptr().wrapping_add(r).cast::<i8>());
            // SAFETY: each `ws[r]` points at the 16 bytes of `wt[r]`; each plane's row `p` has its first `len >= c
            // + 16` bytes written (`c < len`, both multiples of 16; this function's contract).
            unsafe { split_chunk::<M, R>(&ws, hb, lb, c, &mut hi, &mut lo) };
        }
        let astride = spec.astride;
        for (p, (hp, lp)) in hi.iter().zip(lo.iter()).enumerate() {
            let base = (p0 + p) * astride + o0;
            if R % 4 == 0 {
                if let Some(out) = acc.get_mut(base..base + R) {
                    for ((o4, h4), l4) in out.chunks_exact_mut(4).zip(hp.chunks_exact(4)).zip(lp.chunks_exact(4)) {
                        if let ([h0, h1, h2, h3], [l0, l1, l2, l3]) = (h4, l4) {
                            // SAFETY: NEON is baseline; `o4` has 4 i32 (the load and the store stay inside it).
                            unsafe {
                                let th = vpaddq_s32(vpaddq_s32(*h0, *h1), vpaddq_s32(*h2, *h3));
                                let tl = vpaddq_s32(vpaddq_s32(*l0, *l1), vpaddq_s32(*l2, *l3));
                                let d = o4.as_mut_ptr();
                                let t = vaddq_s32(vshlq_n_s32::<SPLIT>(th), tl);
                                store_i32(d, vaddq_s32(load_i32(d), t));
                            }
                        }
                    }
                    continue;
                }
            }
            for (r, (h, l)) in hp.iter().zip(lp).enumerate() {
                // SAFETY: NEON is baseline; `addv` reads a register.
                #[allow(unused_unsafe)]
                let v = unsafe { vaddvq_s32(*h).wrapping_shl(SPLIT as u32).wrapping_add(vaddvq_s32(*l)) };
                if let Some(d) = acc.get_mut(base + r) {
                    *d = d.wrapping_add(v);
                }
            }
        }
    }

    /// `s[p][r] += sdot(w_r, xb_p[c..c + 16])`, and `corr[r] += sdot(w_r, -128)` where `shift`.
    ///
    /// # Safety
    /// Each `w[r]` must be readable for 16 bytes, and `xb + p * KB + c` for 16 bytes (`p < N`); the CPU must run
    /// `dotprod` (only inlined into [`tile_dot`]).
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn dot_chunk<const N: usize, const R: usize>(
        w: &[*const i8; R],
        xb: *const i8,
        c: usize,
        shift: bool,
        m128: int8x16_t,
        s: &mut [[int32x4_t; R]; N],
        corr: &mut [int32x4_t; R],
    ) {
        // SAFETY: the loads are inside what this function's contract makes readable; NEON is baseline.
        unsafe {
            let wv: [int8x16_t; R] = w.map(|p| load_i8(p));
            if shift {
                for (cr, &wr) in corr.iter_mut().zip(&wv) {
                    *cr = sdot(*cr, wr, m128);
                }
            }
            for (p, sp) in s.iter_mut().enumerate() {
                let xv = load_i8(xb.add(p * KB + c));
                for (a, &wr) in sp.iter_mut().zip(&wv) {
                    *a = sdot(*a, wr, xv);
                }
            }
        }
    }

    /// The weights `c .. real` (fewer than [`CHUNK`]) of each row `wb[off[r]..]`, zero-padded to a chunk.
    #[inline(always)]
    fn last_chunk<const R: usize>(wb: &[u8], off: &[usize; R], c: usize, real: usize) -> [[u8; CHUNK]; R] {
        let mut wt = [[0u8; CHUNK]; R];
        for (d, &o) in wt.iter_mut().zip(off) {
            let src = wb.get(o + c..o + real).unwrap_or(&[]);
            if let Some(d) = d.get_mut(..src.len()) {
                d.copy_from_slice(src);
            }
        }
        wt
    }

    /// One pass of [`tile_dot`]: weight columns `k0 .. k0 + len` (`len` a multiple of 16), `real` of them inside
    /// the matrix, inputs narrowed (minus 128 where `shift`).
    struct Pass {
        k0: usize,
        len: usize,
        real: usize,
        shift: bool,
    }

    /// Output rows `o0 .. o0 + R` of one pass of [`tile_dot`] (whose range checks hold).
    ///
    /// # Safety
    /// `xb` must point at `N` rows of `KB` bytes (row `p` at `p * KB`), the first `pass.len` of each written.
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn rows_dot<const N: usize, const R: usize>(
        spec: &TileSpec<'_, '_>,
        pass: &Pass,
        o0: usize,
        xb: *const i8,
        acc: &mut [i32],
    ) {
        let w = spec.w;
        let Pass { k0, len, real, shift } = *pass;
        let full = real / CHUNK * CHUNK;
        // row `o0 + r`'s weights are `w.bytes[off[r] .. off[r] + real]`: `o0 + r < rows <= w.rows()` and
        // `k0 + real <= cols` where `real > 0`, so inside the matrix (`rows * cols` bytes, checked by the caller)
        let (wb, cols) = (w.bytes, w.cols);
        let off: [usize; R] = core::array::from_fn(|r| (o0 + r) * cols + k0);
        // SAFETY: NEON is baseline; these only set registers.
        #[allow(unused_unsafe)]
        let (zero, m128) = unsafe { (vdupq_n_s32(0), vdupq_n_s8(-128)) };
        let mut s = [[zero; R]; N];
        // `sum_k w_k * -128` per output (the correction of the uint8 inputs' shift)
        let mut corr = [zero; R];
        let mut c = 0;
        while c < full {
            let ws = off.map(|o| wb.as_ptr().wrapping_add(o + c).cast::<i8>());
            // SAFETY: each `ws[r]` points at 16 readable bytes (`c + 16 <= full <= real`: inside row `o0 + r`,
            // above); each row of `xb` has its first `len >= full` bytes written (this function's contract).
            unsafe { dot_chunk::<N, R>(&ws, xb, c, shift, m128, &mut s, &mut corr) };
            c += CHUNK;
        }
        if c < real.min(len) {
            // the last real weights (fewer than 16) zero-padded
            let wt = last_chunk::<R>(wb, &off, c, real);
            let ws: [*const i8; R] = core::array::from_fn(|r| wt.as_ptr().wrapping_add(r).cast::<i8>());
            // SAFETY: each `ws[r]` points at the 16 bytes of `wt[r]`; each row of `xb` has its first `len` bytes
            // written, `len >= c + 16` (`c < len`, both multiples of 16; this function's contract).
            unsafe { dot_chunk::<N, R>(&ws, xb, c, shift, m128, &mut s, &mut corr) };
        }
        let astride = spec.astride;
        for (p, sp) in s.iter().enumerate() {
            let base = p * astride + o0;
            if R % 4 == 0 {
                if let Some(out) = acc.get_mut(base..base + R) {
                    for ((o4, a4), c4) in out.chunks_exact_mut(4).zip(sp.chunks_exact(4)).zip(corr.chunks_exact(4)) {
                        if let ([a0, a1, a2, a3], [c0, c1, c2, c3]) = (a4, c4) {
                            // SAFETY: NEON is baseline; `o4` has 4 i32 (the load and the store stay inside it).
                            unsafe {
                                let t = vpaddq_s32(vpaddq_s32(*a0, *a1), vpaddq_s32(*a2, *a3));
                                let k = vpaddq_s32(vpaddq_s32(*c0, *c1), vpaddq_s32(*c2, *c3));
                                let d = o4.as_mut_ptr();
                                // `sum w x = sum w (x - 128) - sum w (-128)`
                                store_i32(d, vaddq_s32(load_i32(d), core::arch::aarch64::vsubq_s32(t, k)));
                            }
                        }
                    }
                    continue;
                }
            }
            for (r, (a, k)) in sp.iter().zip(&corr).enumerate() {
                // SAFETY: NEON is baseline; `addv` reads a register.
                #[allow(unused_unsafe)]
                let v = unsafe { vaddvq_s32(*a).wrapping_sub(vaddvq_s32(*k)) };
                if let Some(d) = acc.get_mut(base + r) {
                    *d = d.wrapping_add(v);
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::indexing_slicing)]
mod tests {
    use super::*;
    use crate::kernels::{padded, DType, Matrix, TILE};

    #[test]
    fn wide_and_mixed_inputs_match_portable() {
        // inputs that are neither int8 nor uint8 (the head's first layer reads values up to i16::MAX), uint8 with
        // one negative value, a short input (the portable fallback), and the 12-bit formats
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let (rows, cols) = (37, 300);
        let w: std::vec::Vec<u8> = (0..rows * cols).map(|_| next() as u8).collect();
        let m = Matrix::new(DType::I8, rows, cols, &w).unwrap();
        let kp = padded(cols);
        // cases: wide (to `Neon`), uint8 with a negative value, short, 12-bit unsigned and signed (`NeonDot`'s
        // split form), the split form's limits -8192 and 8191, and just past them (8192: to `Neon`)
        for case in 0..7 {
            let mut x = std::vec![0i16; TILE * kp];
            for v in x.iter_mut().take(TILE * kp - (kp - cols)) {
                *v = match case {
                    0 => (next() % 32_768) as i16,
                    3 => (next() % 4096) as i16,
                    4 => (next() % 4096) as i16 - 2048,
                    5 | 6 => (next() % 16_384) as i16 - 8192,
                    _ => (next() % 256) as i16,
                };
            }
            match case {
                1 => x[5] = -3,
                5 => (x[7], x[kp + 9]) = (-8192, 8191),
                6 => x[kp + 9] = 8192,
                _ => {}
            }
            let spec = TileSpec { w: &m, k0: 0, kp, rows, xstride: kp, astride: rows };
            let short = if case == 2 { &x[..x.len() - 40] } else { &x[..] };
            let mut want = std::vec![3i32; TILE * rows];
            Portable.tile_i8::<TILE>(&spec, short, &mut want);
            let mut got = std::vec![3i32; TILE * rows];
            Neon.tile_i8::<TILE>(&spec, short, &mut got);
            assert_eq!(got, want, "Neon case {case}");
            if let Some(k) = NeonDot::new() {
                let mut got = std::vec![3i32; TILE * rows];
                k.tile_i8::<TILE>(&spec, short, &mut got);
                assert_eq!(got, want, "NeonDot case {case}");
            }
        }
    }
}
