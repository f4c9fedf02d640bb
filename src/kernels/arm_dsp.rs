//! Arm int8 kernel for the DSP extension of Armv7E-M and Armv8-M Mainline (Cortex-M4F, M7, M33, M55 with DSP):
//! `SMLAD`, two 16 x 16-bit products and their sum added to a 32-bit accumulator in one instruction, on the
//! packed i16 pairs of a 32-bit load of the widened weight row and of each input row.
//!
//! Compiled where the build script sets `tpcn_arm_dsp` (`build.rs`: every `thumbv7em-*` target, and any Arm
//! target built with `-C target-feature=+dsp` or a `-C target-cpu` that has the DSP extension, e.g.
//! `cortex-m33`; stable Rust does not expose `target_feature = "dsp"` to `cfg`). `SMLAD` is written with
//! `core::arch::asm!` (the `__smlad` intrinsic is unstable).

use super::{DType, Kernel, Matrix, TileSpec};

/// Arm DSP extension (`SMLAD`, two MACs per instruction): each weight row is widened to packed i16 pairs with
/// `SXTB16` (four weights per load), then each 32-bit word of it (two weights) is loaded once per group of four
/// input rows and multiplied with each row's word. The sums are the exact integer sums of [`super::Portable`]
/// (the same products, added in another order; tested against it).
#[derive(Clone, Copy, Debug, Default)]
pub struct Dsp;

impl Kernel for Dsp {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        tile_dsp::<N>(spec, x, acc);
    }
}

/// Weight columns widened per pass (as `tile_core`'s stack buffer: 512 bytes; wider inputs take several passes).
const KB: usize = 256;

/// The tile product of [`TileSpec`] (what `super::tile_core` computes, with the widened weight row held as packed
/// i16 pairs, `SXTB16` widening and the `SMLAD` dot products). Not inlined: one copy per `N` (the firmware's
/// code size), called once per tile, not per row.
#[inline(never)]
fn tile_dsp<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
    if N == 1 {
        return tile_one(spec, x, acc);
    }
    let TileSpec { w, k0, kp, rows, xstride, astride } = *spec;
    // rows past the matrix have no weights: their products are zero and add nothing
    let rows = rows.min(w.rows());
    let mut wb = [0u32; KB / 2];
    let mut kb = 0;
    while kb < kp {
        let len = (kp - kb).min(KB);
        // a row of `x` too short for this pass contributes nothing (an empty slice), as in `tile_core`
        let xr: [&[i16]; N] = core::array::from_fn(|p| x.get(p * xstride + kb..p * xstride + kb + len).unwrap_or(&[]));
        // the weight columns of this pass inside the matrix; the words past them stay zero (set once per pass: no
        // row writes them)
        let real = w.cols().saturating_sub(k0 + kb).min(len);
        let wbk = wb.get_mut(..len.div_ceil(2)).unwrap_or(&mut []);
        if let Some(pad) = wbk.get_mut(real.div_ceil(2)..) {
            pad.fill(0);
        }
        for (o, row) in weight_rows(w, rows).enumerate() {
            let Some(row) = row.get(k0 + kb..k0 + kb + real) else { continue };
            widen(wbk, row);
            let sums = dots(wbk, len, &xr);
            for (p, s) in sums.iter().enumerate() {
                if let Some(a) = acc.get_mut(p * astride + o) {
                    *a = a.wrapping_add(*s);
                }
            }
        }
        kb += len;
    }
}

/// The tile product of one input row (`N = 1`: the sparse convolution's per-neighbour products, the head's
/// layers): nothing to share a widened weight row with, so the input row is reordered instead, once per pass, into
/// the pairs `(x[4 j], x[4 j + 2])`, `(x[4 j + 1], x[4 j + 3])`, and each weight row is read straight from the blob,
/// four int8 weights per 32-bit load: `SXTB16` gives `(w[4 j], w[4 j + 2])` and `(w[4 j + 1], w[4 j + 3])`, two
/// `SMLAD`s with the two input words (7 instructions per 4 MACs, no widened copy of the row).
#[inline(always)]
fn tile_one(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
    let TileSpec { w, k0, kp, rows, .. } = *spec;
    let rows = rows.min(w.rows());
    let mut xb = [0u32; KB / 2];
    let mut kb = 0;
    while kb < kp {
        let len = (kp - kb).min(KB);
        // an input row too short for this pass contributes nothing, as in `tile_core`; so do the weight columns
        // past the matrix (`real`): they are zero there
        let real = w.cols().saturating_sub(k0 + kb).min(len);
        let (Some(xr), Some(xq)) = (x.get(kb..kb + len), xb.get_mut(..real / 4 * 2)) else {
            kb += len;
            continue;
        };
        for (d, s) in xq.chunks_exact_mut(2).zip(xr.chunks_exact(4)) {
            if let ([d0, d1], [a, b, c, e]) = (d, s) {
                *d0 = (*a as u16 as u32) | ((*c as u16 as u32) << 16);
                *d1 = (*b as u16 as u32) | ((*e as u16 as u32) << 16);
            }
        }
        let xq = &*xq;
        let tail = real / 4 * 4;
        for (a, row) in acc.iter_mut().zip(weight_rows(w, rows)) {
            let Some(row) = row.get(k0 + kb..k0 + kb + real) else { continue };
            // eight weights per iteration (two loads), then a last four, then the last columns one by one
            let mut s = 0i32;
            let mut w8 = row.chunks_exact(8);
            let mut x8 = xq.chunks_exact(4);
            for (wq, xp) in w8.by_ref().zip(x8.by_ref()) {
                if let (Some((b0, b1)), [x0, x1, x2, x3]) = (wq.split_first_chunk::<4>(), xp) {
                    let (v0, v1) =
                        (u32::from_le_bytes(*b0), b1.first_chunk::<4>().map_or(0, |b| u32::from_le_bytes(*b)));
                    s = smlad(sxtb16::<false>(v0), *x0, s);
                    s = smlad(sxtb16::<true>(v0), *x1, s);
                    s = smlad(sxtb16::<false>(v1), *x2, s);
                    s = smlad(sxtb16::<true>(v1), *x3, s);
                }
            }
            let mut w4 = w8.remainder().chunks_exact(4);
            if let (Some(b), Some([xe, xo])) =
                (w4.next().and_then(|c| c.first_chunk::<4>()), x8.remainder().first_chunk::<2>())
            {
                let v = u32::from_le_bytes(*b);
                s = smlad(sxtb16::<false>(v), *xe, s);
                s = smlad(sxtb16::<true>(v), *xo, s);
            }
            for (&wk, &xk) in w4.remainder().iter().zip(xr.get(tail..).unwrap_or(&[])) {
                s = s.wrapping_add(wk as i8 as i32 * xk as i32);
            }
            *a = a.wrapping_add(s);
        }
        kb += len;
    }
}

/// The first `rows` rows of an int8 matrix as byte slices (none if it is not int8): `Matrix::row_i8` without its
/// per-row type check and index arithmetic.
#[inline(always)]
fn weight_rows<'w>(w: &Matrix<'w>, rows: usize) -> impl Iterator<Item = &'w [u8]> {
    let bytes = if w.dtype == DType::I8 { w.bytes } else { &[] };
    bytes.chunks_exact(w.cols.max(1)).take(rows)
}

/// `SXTB16`: the bytes 0 and 2 of `v` sign-extended to the low and the high i16 half (`ROR8`: bytes 1 and 3).
#[inline(always)]
fn sxtb16<const ROR8: bool>(v: u32) -> u32 {
    let r: u32;
    // SAFETY: `SXTB16` only reads one register and writes one; this module is compiled only for targets with the
    // DSP extension (`tpcn_arm_dsp`), where the instruction exists; no memory, no stack, no flags.
    #[allow(unsafe_code)]
    unsafe {
        if ROR8 {
            core::arch::asm!("sxtb16 {r}, {v}, ror #8", r = lateout(reg) r, v = in(reg) v,
                options(pure, nomem, nostack, preserves_flags));
        } else {
            core::arch::asm!("sxtb16 {r}, {v}", r = lateout(reg) r, v = in(reg) v,
                options(pure, nomem, nostack, preserves_flags));
        }
    }
    r
}

/// The int8 weights `src` widened into packed i16 pairs: word `i` of `dst` holds weights `2 i` (low half) and
/// `2 i + 1` (high half); an odd last weight gets a zero high half. Four weights per 32-bit load: `SXTB16` gives
/// `(w0, w2)` and `(w1, w3)`, two packs (`PKHBT`/`PKHTB`) the pairs `(w0, w1)` and `(w2, w3)`.
#[inline(always)]
fn widen(dst: &mut [u32], src: &[u8]) {
    let mut s4 = src.chunks_exact(4);
    let mut d2 = dst.chunks_exact_mut(2);
    for (s, d) in s4.by_ref().zip(d2.by_ref()) {
        let (Some(b), [d0, d1]) = (s.first_chunk::<4>(), d) else { continue };
        let v = u32::from_le_bytes(*b);
        let (even, odd) = (sxtb16::<false>(v), sxtb16::<true>(v));
        *d0 = (even & 0xffff) | (odd << 16);
        *d1 = (odd & 0xffff_0000) | (even >> 16);
    }
    let rest = s4.remainder();
    let done = src.len() - rest.len();
    for (i, pair) in rest.chunks(2).enumerate() {
        let lo = pair.first().map_or(0, |&b| b as i8 as i16 as u16 as u32);
        let hi = pair.get(1).map_or(0, |&b| b as i8 as i16 as u16 as u32);
        if let Some(d) = dst.get_mut(done / 2 + i) {
            *d = lo | (hi << 16);
        }
    }
}

/// `acc + lo(a) * lo(b) + hi(a) * hi(b)`, the halves signed 16-bit (`SMLAD`; the sum wraps like the portable
/// loop's release arithmetic; the Q flag it may set is read by nothing).
#[inline(always)]
fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let mut r = acc;
    // SAFETY: `SMLAD` only reads three registers and writes one (and the APSR.Q flag, which the asm! contract lets
    // it clobber as flags are not preserved); this module is compiled only for targets with the DSP extension
    // (`tpcn_arm_dsp`), where the instruction exists, and it touches no memory and no stack.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!("smlad {r}, {a}, {b}, {r}", r = inout(reg) r, a = in(reg) a, b = in(reg) b,
            options(pure, nomem, nostack));
    }
    r
}

/// The 32-bit word of the i16 pair at `s[2 i], s[2 i + 1]` (little-endian: element `2 i` in the low half).
///
/// # Safety
/// `2 i + 1 < s.len()`.
#[allow(unsafe_code)]
#[inline(always)]
unsafe fn pair(s: &[i16], i: usize) -> u32 {
    // SAFETY: the caller guarantees `2 i + 1 < s.len()`, so the 4 bytes read are inside `s`; the load is unaligned
    // (an `i16` slice is only 2-byte aligned; Armv7-M and Armv8-M Mainline `LDR` allow unaligned addresses).
    unsafe { s.as_ptr().add(2 * i).cast::<u32>().read_unaligned() }
}

/// `[sum_{k < len} w[k] x_p[k] for p < R]`, `w` the packed pairs of [`widen`] (`len.div_ceil(2)` words) and every
/// `x_p` at least `len` long (the caller checks): per pair of columns one load of the weight word and, per row,
/// one load and one `SMLAD`; an odd last column by one multiply.
#[inline(always)]
fn dots_rows<const R: usize>(w: &[u32], len: usize, xs: &[&[i16]; R]) -> [i32; R] {
    let pairs = len / 2;
    let mut acc = [0i32; R];
    if xs.iter().any(|x| x.len() < len) || w.len() < len.div_ceil(2) {
        return acc;
    }
    for (i, &wv) in w.get(..pairs).unwrap_or(&[]).iter().enumerate() {
        for (a, xp) in acc.iter_mut().zip(xs.iter()) {
            // SAFETY: `i < len / 2`, so `2 i + 1 < len <= x_p.len()` (checked above).
            #[allow(unsafe_code)]
            let xv = unsafe { pair(xp, i) };
            *a = smlad(wv, xv, *a);
        }
    }
    if len % 2 == 1 {
        let wk = w.get(pairs).map_or(0, |&v| v as u16 as i16 as i32);
        for (a, xp) in acc.iter_mut().zip(xs.iter()) {
            *a = a.wrapping_add(wk * xp.get(len - 1).map_or(0, |&v| v as i32));
        }
    }
    acc
}

/// The dot products of one widened weight row (`len` columns) with the `N` input rows, four rows at a time (four
/// accumulators, four row pointers, the weight word: they fit the general registers), then two, then one. A row
/// shorter than `len` (outside `x`) gives 0.
#[inline(always)]
fn dots<const N: usize>(w: &[u32], len: usize, xs: &[&[i16]; N]) -> [i32; N] {
    let mut out = [0i32; N];
    if xs.iter().any(|x| x.len() < len) {
        for (o, x) in out.iter_mut().zip(xs.iter()) {
            let [s] = dots_rows::<1>(w, len, &[*x]);
            *o = s;
        }
        return out;
    }
    let mut g = 0;
    while g + 4 <= N {
        if let (Some(o), Some(x)) = (out.get_mut(g..g + 4), xs.get(g..g + 4)) {
            if let (Ok(o), Ok(x)) = (<&mut [i32; 4]>::try_from(o), <&[&[i16]; 4]>::try_from(x)) {
                *o = dots_rows::<4>(w, len, x);
            }
        }
        g += 4;
    }
    if g + 2 <= N {
        if let (Some(o), Some(x)) = (out.get_mut(g..g + 2), xs.get(g..g + 2)) {
            if let (Ok(o), Ok(x)) = (<&mut [i32; 2]>::try_from(o), <&[&[i16]; 2]>::try_from(x)) {
                *o = dots_rows::<2>(w, len, x);
            }
        }
        g += 2;
    }
    if g < N {
        if let (Some(o), Some(x)) = (out.get_mut(g), xs.get(g)) {
            let [s] = dots_rows::<1>(w, len, &[*x]);
            *o = s;
        }
    }
    out
}
