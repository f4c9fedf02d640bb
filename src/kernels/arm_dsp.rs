//! Arm int8 kernel for the DSP extension of Armv7E-M and Armv8-M Mainline (Cortex-M4F, M7, M33, M55 with DSP):
//! `SMLAD`, two 16 x 16-bit products and their sum added to a 32-bit accumulator in one instruction, on packed
//! i16 pairs: the int8 weights widened in registers by `SXTB16` (four per 32-bit load, straight from the blob),
//! the input rows reordered once per tile to match.
//!
//! Compiled where the build script sets `tpcn_arm_dsp` (`build.rs`: every `thumbv7em-*` target, and any Arm
//! target built with `-C target-feature=+dsp` or a `-C target-cpu` that has the DSP extension, e.g.
//! `cortex-m33`; stable Rust does not expose `target_feature = "dsp"` to `cfg`). `SMLAD` is written with
//! `core::arch::asm!` (the `__smlad` intrinsic is unstable).

use super::{DType, Kernel, Matrix, TileSpec};

/// Arm DSP extension (`SMLAD`, two MACs per instruction): four int8 weights per 32-bit load, widened by `SXTB16`
/// in registers and used for four input rows (reordered once per tile so that their pairs match the widened
/// weights'); one-row products the same way with one row. The sums are the exact integer sums of
/// [`super::Portable`] (the same products, added in another order; tested against it).
#[derive(Clone, Copy, Debug, Default)]
pub struct Dsp;

impl Kernel for Dsp {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        tile_dsp::<N>(spec, x, acc);
    }
}

/// Input columns per pass of the one-row path (its reordered row: 512 bytes on the stack, as `tile_core`'s
/// widened weight row; wider inputs take several passes).
const KB: usize = 256;

/// Input columns per pass of the tile path (`N` = 4 or 8): the reordered input rows are 8 x 128 i16 on the stack
/// (2 KiB); the network's tiles are at most 128 wide (`2 W`).
const KM: usize = 128;

/// The input rows of a group of four, reordered for [`group4`]: entry `j` holds, for each row `p < 4`, the pairs
/// `(x_p[4 j], x_p[4 j + 2])` and `(x_p[4 j + 1], x_p[4 j + 3])` at `2 p` and `2 p + 1`.
type Group = [[u32; 8]; KM / 4];

/// The tile product of [`TileSpec`] (what `super::tile_core` computes). `N = 1` goes to [`tile_one`], `N` = 4
/// or 8 (the network's [`super::TILE`]) here: the input rows are reordered once per pass and each weight row is
/// read straight from the blob, four int8 weights per 32-bit load, widened by two `SXTB16` once per group of four
/// input rows and multiplied with each row's two reordered words (two `SMLAD`). Other `N`: the portable loop.
/// Not inlined: one copy per `N` (the firmware's code size), called once per tile, not per row.
#[inline(never)]
fn tile_dsp<const N: usize>(spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
    if N == 1 {
        return tile_one(spec, x, acc);
    }
    if N % 4 != 0 || N > 8 {
        return super::tile_core::<N>(spec, x, acc, |_, _| None);
    }
    let TileSpec { w, k0, kp, rows, xstride, astride } = *spec;
    // rows past the matrix have no weights: their products are zero and add nothing
    let rows = rows.min(w.rows());
    let mut xq: [Group; 2] = [[[0u32; 8]; KM / 4]; 2];
    let mut kb = 0;
    while kb < kp {
        let len = (kp - kb).min(KM);
        // a row of `x` too short for this pass contributes nothing (an empty slice: zeros), as in `tile_core`; so
        // do the weight columns past the matrix (`real`): they are zero there
        let xr: [&[i16]; N] = core::array::from_fn(|p| x.get(p * xstride + kb..p * xstride + kb + len).unwrap_or(&[]));
        let real = w.cols().saturating_sub(k0 + kb).min(len);
        let quads = (real / 4).min(KM / 4);
        for (p, xp) in xr.iter().enumerate() {
            let Some(g) = xq.get_mut(p / 4) else { continue };
            let l = 2 * (p % 4);
            let xp: &[i16] = if xp.len() >= 4 * quads { xp } else { &[] };
            let mut src = xp.chunks_exact(4);
            for d in g.iter_mut().take(quads) {
                let (e, o) = match src.next() {
                    Some(&[a, b, c, e]) => (pack(a, c), pack(b, e)),
                    _ => (0, 0),
                };
                if let Some([de, dd]) = d.get_mut(l..l + 2) {
                    (*de, *dd) = (e, o);
                }
            }
        }
        for (o, row) in weight_rows(w, rows).enumerate() {
            let Some(row) = row.get(k0 + kb..k0 + kb + real) else { continue };
            let mut sums = [0i32; N];
            let wq = row.get(..4 * quads).unwrap_or(&[]);
            for (s, g) in sums.chunks_exact_mut(4).zip(xq.iter()) {
                if let [s0, s1, s2, s3] = s {
                    [*s0, *s1, *s2, *s3] = group4(wq, g.get(..quads).unwrap_or(&[]));
                }
            }
            // the last `real % 4` columns one by one
            for (c, &wk) in row.iter().enumerate().skip(4 * quads) {
                for (s, xp) in sums.iter_mut().zip(xr.iter()) {
                    *s = s.wrapping_add(wk as i8 as i32 * xp.get(c).map_or(0, |&v| v as i32));
                }
            }
            for (p, s) in sums.iter().enumerate() {
                if let Some(a) = acc.get_mut(p * astride + o) {
                    *a = a.wrapping_add(*s);
                }
            }
        }
        kb += len;
    }
}

/// Two i16 into a word: `lo` in the low half.
#[inline(always)]
fn pack(lo: i16, hi: i16) -> u32 {
    (lo as u16 as u32) | ((hi as u16 as u32) << 16)
}

/// `[sum_k w[k] x_p[k] for p < 4]` over the first `4 min(w.len() / 4, x.len())` columns, the four input rows
/// reordered in `x` ([`Group`]): per four weights one load and two `SXTB16`, then per row one `LDRD` and two
/// `SMLAD` (17 instructions for 16 MACs with the loop's). The whole loop is one `asm!` block: with one block per
/// iteration LLVM shuffled the accumulators between registers in every iteration of the second group, and with
/// one `asm!` per instruction it hoisted all eight input loads and spilled the accumulators.
#[inline(always)]
fn group4(w: &[u8], x: &[[u32; 8]]) -> [i32; 4] {
    let [mut s0, mut s1, mut s2, mut s3] = [0i32; 4];
    let n = (w.len() / 4).min(x.len());
    if n == 0 {
        return [0; 4];
    }
    // SAFETY: the loop runs `n >= 1` times; each iteration reads 4 bytes at `wp` and 32 bytes (8 words, 4-byte
    // aligned: a `[u32; 8]`) at `xp` and advances both by as much, with `4 n <= w.len()` and `n <= x.len()`, so every
    // read is inside `w` and `x`. The weight load is unaligned (`LDR`, allowed on Armv7-M and Armv8-M Mainline);
    // `LDRD` is aligned. `SXTB16` and `SMLAD` exist where this module is compiled (the DSP extension,
    // `tpcn_arm_dsp`); `SUBS` and `SMLAD` write the flags (not preserved). No stack, no writes to memory.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {v}, [{wp}], #4",
            "sxtb16 {e}, {v}",
            "sxtb16 {o}, {v}, ror #8",
            "ldrd {v}, {b}, [{xp}], #8",
            "smlad {s0}, {e}, {v}, {s0}",
            "smlad {s0}, {o}, {b}, {s0}",
            "ldrd {v}, {b}, [{xp}], #8",
            "smlad {s1}, {e}, {v}, {s1}",
            "smlad {s1}, {o}, {b}, {s1}",
            "ldrd {v}, {b}, [{xp}], #8",
            "smlad {s2}, {e}, {v}, {s2}",
            "smlad {s2}, {o}, {b}, {s2}",
            "ldrd {v}, {b}, [{xp}], #8",
            "smlad {s3}, {e}, {v}, {s3}",
            "smlad {s3}, {o}, {b}, {s3}",
            "subs {n}, {n}, #1",
            "bne 2b",
            wp = inout(reg) w.as_ptr() => _,
            xp = inout(reg) x.as_ptr() => _,
            n = inout(reg) n => _,
            s0 = inout(reg) s0,
            s1 = inout(reg) s1,
            s2 = inout(reg) s2,
            s3 = inout(reg) s3,
            v = out(reg) _,
            e = out(reg) _,
            o = out(reg) _,
            b = out(reg) _,
            options(readonly, nostack),
        );
    }
    [s0, s1, s2, s3]
}

/// The tile product of one input row (`N = 1`: the sparse convolution's per-neighbour products, the head's
/// layers): nothing to share a widened weight row with, so the input row is reordered instead, once per pass, into
/// the pairs `(x[4 j], x[4 j + 2])`, `(x[4 j + 1], x[4 j + 3])`, and each weight row is read straight from the blob,
/// four int8 weights per 32-bit load: `SXTB16` gives `(w[4 j], w[4 j + 2])` and `(w[4 j + 1], w[4 j + 3])`, two
/// `SMLAD`s with the two input words ([`one16`]: 26 instructions per 16 MACs, no widened copy of the row).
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
            // sixteen weights per iteration (four loads), then groups of four, then the last columns one by one
            let n16 = (row.len() / 16).min(xq.len() / 8);
            let mut s = one16(row, xq, n16);
            let mut w4 = row.get(16 * n16..).unwrap_or(&[]).chunks_exact(4);
            for (wq, xp) in w4.by_ref().zip(xq.get(8 * n16..).unwrap_or(&[]).chunks_exact(2)) {
                if let (Some(b), [xe, xo]) = (wq.first_chunk::<4>(), xp) {
                    let v = u32::from_le_bytes(*b);
                    s = smlad(sxtb16::<false>(v), *xe, s);
                    s = smlad(sxtb16::<true>(v), *xo, s);
                }
            }
            for (&wk, &xk) in w4.remainder().iter().zip(xr.get(tail..).unwrap_or(&[])) {
                s = s.wrapping_add(wk as i8 as i32 * xk as i32);
            }
            *a = a.wrapping_add(s);
        }
        kb += len;
    }
}

/// `sum_{k < 16 n} w[k] x'[k]`, `x` the reordered input words of [`tile_one`] (`16 n <= w.len()`,
/// `8 n <= x.len()`: the caller's `n`): per four weights one load, two `SXTB16`, one `LDRD` and two `SMLAD`, 26
/// instructions for 16 MACs with the loop's, in one `asm!` block (as separate `asm!` instructions, 30).
#[inline(always)]
fn one16(w: &[u8], x: &[u32], n: usize) -> i32 {
    let mut s = 0i32;
    if n == 0 || w.len() < 16 * n || x.len() < 8 * n {
        return 0;
    }
    // SAFETY: the loop runs `n >= 1` times; each iteration reads 16 bytes at `wp` and 32 bytes (8 words, 4-byte
    // aligned: `u32`s) at `xp` and advances both by as much, with `16 n <= w.len()` and `8 n <= x.len()` (checked
    // above), so every read is inside `w` and `x`. The weight loads are unaligned (`LDR`, allowed on Armv7-M and
    // Armv8-M Mainline); `LDRD` is aligned. `SXTB16` and `SMLAD` exist where this module is compiled (the DSP
    // extension, `tpcn_arm_dsp`); `SUBS` and `SMLAD` write the flags (not preserved). No stack, no writes to memory.
    #[allow(unsafe_code)]
    unsafe {
        core::arch::asm!(
            "2:",
            "ldr {v}, [{wp}], #4",
            "ldrd {a}, {b}, [{xp}], #8",
            "sxtb16 {e}, {v}",
            "sxtb16 {v}, {v}, ror #8",
            "smlad {s}, {e}, {a}, {s}",
            "smlad {s}, {v}, {b}, {s}",
            "ldr {v}, [{wp}], #4",
            "ldrd {a}, {b}, [{xp}], #8",
            "sxtb16 {e}, {v}",
            "sxtb16 {v}, {v}, ror #8",
            "smlad {s}, {e}, {a}, {s}",
            "smlad {s}, {v}, {b}, {s}",
            "ldr {v}, [{wp}], #4",
            "ldrd {a}, {b}, [{xp}], #8",
            "sxtb16 {e}, {v}",
            "sxtb16 {v}, {v}, ror #8",
            "smlad {s}, {e}, {a}, {s}",
            "smlad {s}, {v}, {b}, {s}",
            "ldr {v}, [{wp}], #4",
            "ldrd {a}, {b}, [{xp}], #8",
            "sxtb16 {e}, {v}",
            "sxtb16 {v}, {v}, ror #8",
            "smlad {s}, {e}, {a}, {s}",
            "smlad {s}, {v}, {b}, {s}",
            "subs {n}, {n}, #1",
            "bne 2b",
            wp = inout(reg) w.as_ptr() => _,
            xp = inout(reg) x.as_ptr() => _,
            n = inout(reg) n => _,
            s = inout(reg) s,
            v = out(reg) _,
            e = out(reg) _,
            a = out(reg) _,
            b = out(reg) _,
            options(readonly, nostack),
        );
    }
    s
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
