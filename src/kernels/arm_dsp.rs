//! Arm int8 kernel for the DSP extension of Armv7E-M and Armv8-M Mainline (Cortex-M4F, M7, M33, M55 with DSP):
//! `SMLAD`, two 16 x 16-bit products and their sum added to a 32-bit accumulator in one instruction, on the
//! packed i16 pairs of a 32-bit load of the widened weight row and of each input row.
//!
//! Compiled where the build script sets `tpcn_arm_dsp` (`build.rs`: every `thumbv7em-*` target, and any Arm
//! target built with `-C target-feature=+dsp` or a `-C target-cpu` that has the DSP extension, e.g.
//! `cortex-m33`; stable Rust does not expose `target_feature = "dsp"` to `cfg`). `SMLAD` is written with
//! `core::arch::asm!` (the `__smlad` intrinsic is unstable).

use super::{tile_core, Kernel, TileSpec};

/// Arm DSP extension (`SMLAD`, two MACs per instruction): the weight row's 32-bit word (two widened weights) is
/// loaded once per group of four input rows and multiplied with each row's word. The sums are the exact integer
/// sums of [`super::Portable`] (the same products, added in another order; tested against it).
#[derive(Clone, Copy, Debug, Default)]
pub struct Dsp;

impl Kernel for Dsp {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        tile_core::<N>(spec, x, acc, dots_dsp::<N>);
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

/// `[sum_k w[k] x_p[k] for p < R]` over `k < w.len()` for `R` input rows: per pair of columns one load of the
/// weight word and, per row, one load and one `SMLAD`; an odd last column by one multiply. Every `x_p` is at least
/// `w.len()` long (the caller checks).
#[inline(always)]
fn dots_rows<const R: usize>(w: &[i16], xs: &[&[i16]; R]) -> [i32; R] {
    let len = w.len();
    let pairs = len / 2;
    let mut acc = [0i32; R];
    if xs.iter().any(|x| x.len() < len) {
        return acc;
    }
    for i in 0..pairs {
        // SAFETY: `i < len / 2`, so `2 i + 1 < len <= w.len()` and `<= x_p.len()` (checked above).
        #[allow(unsafe_code)]
        let wv = unsafe { pair(w, i) };
        for (a, xp) in acc.iter_mut().zip(xs.iter()) {
            // SAFETY: as for `wv`: `2 i + 1 < len <= x_p.len()`.
            #[allow(unsafe_code)]
            let xv = unsafe { pair(xp, i) };
            *a = smlad(wv, xv, *a);
        }
    }
    if len % 2 == 1 {
        let k = len - 1;
        let wk = w.get(k).map_or(0, |&v| v as i32);
        for (a, xp) in acc.iter_mut().zip(xs.iter()) {
            *a = a.wrapping_add(wk * xp.get(k).map_or(0, |&v| v as i32));
        }
    }
    acc
}

/// The dot products of one widened weight row with the `N` input rows, four rows at a time (four accumulators,
/// four row pointers, the weight word: they fit the 13 general registers), then two, then one; `None` (the
/// portable loop) only if an input row is shorter than the weight row.
#[inline(always)]
fn dots_dsp<const N: usize>(w: &[i16], xs: &[&[i16]; N]) -> Option<[i32; N]> {
    let len = w.len();
    if xs.iter().any(|x| x.len() < len) {
        return None;
    }
    let mut out = [0i32; N];
    let mut g = 0;
    while g + 4 <= N {
        if let (Some(o), Some(x)) = (out.get_mut(g..g + 4), xs.get(g..g + 4)) {
            if let (Ok(o), Ok(x)) = (<&mut [i32; 4]>::try_from(o), <&[&[i16]; 4]>::try_from(x)) {
                *o = dots_rows::<4>(w, x);
            }
        }
        g += 4;
    }
    if g + 2 <= N {
        if let (Some(o), Some(x)) = (out.get_mut(g..g + 2), xs.get(g..g + 2)) {
            if let (Ok(o), Ok(x)) = (<&mut [i32; 2]>::try_from(o), <&[&[i16]; 2]>::try_from(x)) {
                *o = dots_rows::<2>(w, x);
            }
        }
        g += 2;
    }
    if g < N {
        if let (Some(o), Some(x)) = (out.get_mut(g), xs.get(g)) {
            let [s] = dots_rows::<1>(w, &[*x]);
            *o = s;
        }
    }
    Some(out)
}
