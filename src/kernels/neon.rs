//! aarch64 int8 kernel: NEON (Advanced SIMD, part of the aarch64 baseline, so no detection): `smlal`/`smlal2`
//! multiply-accumulates of i16 lanes into i32 lanes.

use super::{Kernel, Portable, TileSpec};

/// aarch64 NEON: its own tile loop (not [`super::tile_core`]'s): each 16-column chunk of a weight row is loaded
/// as int8 and widened in registers (`sxtl`/`sxtl2`, no stack buffer), then multiplied into one i32x4
/// accumulator per input row and output (`smlal`/`smlal2`), the weight chunk kept in registers across the `N`
/// input rows and each input chunk across 4 outputs (one input row) or 2 (several); each accumulator is reduced
/// once per output (`addv`, or `addp` for four outputs together). The same exact sums as [`Portable`] (integer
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

mod simd {
    use core::arch::aarch64::{
        int16x8_t, int32x4_t, int8x16_t, vaddq_s32, vaddvq_s32, vdupq_n_s32, vget_low_s16, vget_low_s8, vld1q_s32,
        vmlal_high_s16, vmlal_s16, vmovl_high_s8, vmovl_s8, vpaddq_s32, vst1q_s32,
    };

    use super::TileSpec;

    /// Columns of one chunk: 16 int8 weights (one 128-bit load), two 128-bit registers of i16 inputs.
    const CHUNK: usize = 16;

    /// 16 int8 at `p`.
    ///
    /// # Safety
    /// `p` must be readable for 16 bytes.
    #[allow(unsafe_code)]
    #[inline(always)]
    unsafe fn load_i8(p: *const i8) -> int8x16_t {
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
    unsafe fn load_i16(p: *const i16) -> int16x8_t {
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
    /// the caller runs the portable loop, which skips the pieces out of range. Output rows go 4 at a time for one
    /// input row (the input chunk shared, the four sums reduced together), 2 at a time for several.
    #[inline]
    pub(super) fn tile_neon<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) -> bool {
        let TileSpec { w, kp, rows, xstride, astride, .. } = *spec;
        // rows past the matrix have no weights: their products are zero and add nothing
        let rows = rows.min(w.rows());
        if N == 0 || rows == 0 {
            return true;
        }
        let last = N - 1;
        let x_end = last.checked_mul(xstride).and_then(|v| v.checked_add(kp));
        let a_end = last.checked_mul(astride).and_then(|v| v.checked_add(rows));
        if !matches!(x_end, Some(e) if e <= x.len()) || !matches!(a_end, Some(e) if e <= acc.len()) {
            return false;
        }
        let mut o = 0;
        if N == 1 {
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
        let rws: [&[u8]; R] = core::array::from_fn(|r| w.row_i8(o0 + r).get(k0..k0 + real).unwrap_or(&[]));
        if rws.iter().any(|r| r.len() != real) {
            // not reached (the rows are inside the matrix); the rows one by one, each skipped if out of range
            if R > 1 {
                for r in 0..R {
                    rows_neon::<N, 1>(spec, o0 + r, x, acc);
                }
            }
            return;
        }
        // SAFETY: NEON is baseline; `vdupq_n_s32` only sets a register.
        #[allow(unused_unsafe)]
        let zero = unsafe { vdupq_n_s32(0) };
        let mut s = [[zero; R]; N];
        let mut c = 0;
        while c < full {
            let ws = rws.map(|r| r.as_ptr().wrapping_add(c).cast::<i8>());
            let xs: [*const i16; N] = core::array::from_fn(|p| x.as_ptr().wrapping_add(p * xstride + c));
            // SAFETY: `c + 16 <= full <= real = rws[r].len()`, so the weights are inside each row; `c + 16 <= kp`
            // (`real <= kp`) and `p * xstride + kp <= x.len()` for `p < N` (checked by `tile_neon`), so each input
            // row's 16 values are inside `x` (a `&[i16]`: aligned).
            unsafe { chunk::<N, R>(&ws, &xs, &mut s) };
            c += CHUNK;
        }
        if c < vec && c < real {
            // the last real weights (fewer than 16) zero-padded; the inputs have 16 values here
            let mut wt = [[0u8; CHUNK]; R];
            for (d, r) in wt.iter_mut().zip(&rws) {
                let src = r.get(c..).unwrap_or(&[]);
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
            if R == 4 {
                if let (Some(out), [a0, a1, a2, a3, ..]) = (acc.get_mut(base..base + 4), sp.as_slice()) {
                    // SAFETY: NEON is baseline; `out` has 4 i32 (the load and the store stay inside it).
                    unsafe {
                        let t = vpaddq_s32(vpaddq_s32(*a0, *a1), vpaddq_s32(*a2, *a3));
                        let d = out.as_mut_ptr();
                        vst1q_s32(d, vaddq_s32(vld1q_s32(d), t));
                    }
                    // the columns left (`kp` not a multiple of 16), one by one
                    for (d, r) in out.iter_mut().zip(&rws) {
                        let tail = r.get(c..).unwrap_or(&[]);
                        for (&wv, &xv) in tail.iter().zip(xp) {
                            *d = d.wrapping_add(wv as i8 as i32 * xv as i32);
                        }
                    }
                    continue;
                }
            }
            for ((v, a), r) in v.iter_mut().zip(sp).zip(&rws) {
                // SAFETY: NEON is baseline; `addv` reads a register.
                #[allow(unused_unsafe)]
                let mut t = unsafe { vaddvq_s32(*a) };
                // the columns left (`kp` not a multiple of 16), one by one
                for (&wv, &xv) in r.get(c..).unwrap_or(&[]).iter().zip(xp) {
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
