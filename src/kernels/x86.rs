//! x86-64 int8 kernels: SSE2 (`pmaddwd`, every x86-64 CPU) and AVX2 (`vpmaddwd`, chosen at compile time with
//! `-C target-feature=+avx2` or detected at run time with `cpuid`, no std needed).

use super::{tile_core, Compiled, Kernel, Packed, TileSpec};

/// x86-64 SSE2 (`pmaddwd`, in every x86-64 CPU): the weight chunk kept in a register across the `N` rows.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sse2;

impl Kernel for Sse2 {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        tile_core::<N>(spec, x, acc, simd::dots_sse2::<N>);
    }
}

/// x86-64 AVX2 (`vpmaddwd` on 256-bit registers, the whole tile product compiled for AVX2), SSE2 for a length
/// that is not a multiple of 16. A value exists only on a CPU that runs AVX2 ([`Avx2::new`]).
#[derive(Clone, Copy, Debug)]
pub struct Avx2 {
    /// Private: only [`Avx2::new`] makes one, after the detection.
    _detected: (),
}

impl Avx2 {
    /// The AVX2 kernel, or `None` where this CPU does not run AVX2 ([`avx2_available`]).
    #[inline]
    pub fn new() -> Option<Self> {
        avx2_available().then_some(Avx2 { _detected: () })
    }
}

impl Kernel for Avx2 {
    #[inline]
    fn tile_i8<const N: usize>(&self, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        // SAFETY: `self` exists, so `Avx2::new` found AVX2 (`avx2_available`: enabled at compile time, or
        // detected on this CPU at run time), which is all `tile_avx2` requires.
        #[allow(unsafe_code)]
        unsafe {
            simd::tile_avx2::<N>(spec, x, acc)
        }
    }

    #[inline]
    fn pack(&self, spec: &TileSpec<'_, '_>, p: &mut super::Packed) {
        // SAFETY: `self` exists, so the CPU runs AVX2 (as for `tile_i8`), all `pack_avx2` requires.
        #[allow(unsafe_code)]
        unsafe {
            simd::pack_avx2(spec, p)
        }
    }

    #[inline]
    fn tile_i8_packed<const N: usize>(&self, spec: &TileSpec<'_, '_>, p: &Packed, x: &[i16], acc: &mut [i32]) {
        // SAFETY: `self` exists, so the CPU runs AVX2 (as for `tile_i8`), all `tile_avx2_packed` requires.
        #[allow(unsafe_code)]
        unsafe {
            simd::tile_avx2_packed::<N>(spec, p, x, acc)
        }
    }

    #[inline]
    fn requant_right(&self, acc: &[i32], mult: &[i32], e: &[u32], out: &mut [i32]) {
        // SAFETY: `self` exists, so the CPU runs AVX2 (as for `tile_i8`), all `requant_avx2` requires.
        #[allow(unsafe_code)]
        unsafe {
            simd::requant_avx2(acc, mult, e, out)
        }
    }

    #[inline]
    fn compiled<J: Compiled>(&self, job: J) -> J::Out {
        // SAFETY: `self` exists, so the CPU runs AVX2 (as for `tile_i8`), all `compiled_avx2` requires.
        #[allow(unsafe_code)]
        unsafe {
            simd::compiled_avx2(*self, job)
        }
    }
}

/// Whether this CPU runs AVX2: `true` where the build enables it (`target_feature = "avx2"`: the choice at compile
/// time); else detected at run time with `cpuid` and `xgetbv` (the CPU has AVX2 and the OS saves the YMM
/// registers), in every build, `no_std` included (the C ABI's `libtpcn.a` has no std), once: the answer is cached
/// in an atomic, so later calls are one load. `false` under Miri (which cannot run `cpuid`).
#[inline]
pub fn avx2_available() -> bool {
    #[cfg(target_feature = "avx2")]
    {
        true
    }
    #[cfg(all(not(target_feature = "avx2"), not(miri)))]
    {
        detect::avx2()
    }
    #[cfg(all(not(target_feature = "avx2"), miri))]
    {
        false
    }
}

/// Run-time AVX2 detection without std (what `std::is_x86_feature_detected!("avx2")` does), cached.
#[cfg(all(not(target_feature = "avx2"), not(miri)))]
mod detect {
    use core::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv, CpuidResult};
    use core::sync::atomic::{AtomicU8, Ordering};

    /// 0: not detected yet, 1: no AVX2, 2: AVX2.
    static AVX2: AtomicU8 = AtomicU8::new(0);

    /// Whether the CPU and the OS run AVX2 (detected on the first call; a race only detects twice).
    #[inline]
    pub(super) fn avx2() -> bool {
        match AVX2.load(Ordering::Relaxed) {
            0 => {
                let yes = probe();
                AVX2.store(if yes { 2 } else { 1 }, Ordering::Relaxed);
                yes
            }
            v => v == 2,
        }
    }

    #[allow(unused_unsafe)] // `__cpuid` is an unsafe fn in older Rust (rust-version 1.81) and safe in newer
    #[allow(unsafe_code)]
    fn cpuid(leaf: u32, sub: u32) -> CpuidResult {
        // SAFETY: `cpuid` exists on every x86-64 CPU and only reads identification registers.
        unsafe {
            if sub == 0 {
                __cpuid(leaf)
            } else {
                __cpuid_count(leaf, sub)
            }
        }
    }

    #[allow(unsafe_code)]
    fn probe() -> bool {
        if cpuid(0, 0).eax < 7 {
            return false;
        }
        // leaf 1 ECX: bit 27 OSXSAVE (the OS enabled XSAVE and XGETBV), bit 28 AVX
        let ecx = cpuid(1, 0).ecx;
        if ecx & (1 << 27) == 0 || ecx & (1 << 28) == 0 {
            return false;
        }
        // SAFETY: OSXSAVE is set, so XGETBV is enabled and `xgetbv0` runs.
        let xcr0 = unsafe { xgetbv0() };
        // XCR0 bits 1 (SSE state) and 2 (AVX state): the OS saves the YMM registers on a context switch
        if xcr0 & 0b110 != 0b110 {
            return false;
        }
        // leaf 7, sub-leaf 0, EBX bit 5: AVX2
        cpuid(7, 0).ebx & (1 << 5) != 0
    }

    /// XCR0.
    ///
    /// # Safety
    /// The CPU must support XGETBV (CPUID.1:ECX.OSXSAVE).
    #[allow(unsafe_code)]
    #[target_feature(enable = "xsave")]
    unsafe fn xgetbv0() -> u64 {
        _xgetbv(0)
    }
}

/// SIMD dot products of one widened weight row with `N` input rows (`None`: not for these lengths; the caller
/// then takes the portable loop).
mod simd {
    /// The tile product compiled for AVX2: [`lanes`] for whole tiles, [`grouped_wide`] / [`grouped`] for groups of
    /// four output rows, and for the rows left [`super::tile_core`] with the dot products of [`dots_avx2`] (SSE2
    /// [`dots_sse2`] for a length that is a multiple of 8 but not 16).
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn tile_avx2<const N: usize>(spec: &super::TileSpec<'_, '_>, x: &[i16], acc: &mut [i32]) {
        let rows = spec.rows.min(spec.w.rows());
        // a whole tile (N >= 8 input rows): groups of eight output rows with the outputs in the lanes (`lanes`), the
        // rest in groups of four (`grouped_wide`); 3 to 7 input rows (the head's batches): groups of four with the
        // weights widened into a buffer; one or two: groups of four widened in registers (`grouped`). Measured in
        // docs/PERFORMANCE.md ("Output channels in the lanes").
        let mut done = 0;
        if N >= L {
            // SAFETY: the CPU runs AVX2 (this function's contract), all `lanes` requires.
            done = unsafe { lanes::<N>(spec, rows, x, acc) };
        }
        if N > 2 && done < rows {
            let w = spec.w.row_block(done, rows - done);
            let rest = super::TileSpec { w: &w, rows: rows - done, ..*spec };
            if let Some(acc) = acc.get_mut(done..) {
                // SAFETY: as above, all `grouped_wide` requires.
                done += unsafe { grouped_wide::<N>(&rest, rows - done, x, acc) };
            }
        } else if N <= 2 {
            // SAFETY: as above, all `grouped` requires.
            done = unsafe { grouped::<N>(spec, rows, x, acc) };
        }
        // the output rows the groups left (fewer than a group, or all of them for lengths they do not take), one
        // weight row at a time
        if done < rows {
            let w = spec.w.row_block(done, rows - done);
            let rest = super::TileSpec { w: &w, rows: rows - done, ..*spec };
            let Some(acc) = acc.get_mut(done..) else { return };
            super::tile_core::<N>(&rest, x, acc, |w, xs| {
                // SAFETY: called only here, inside `tile_avx2`, which runs only where the CPU has AVX2 (this
                // function's contract).
                unsafe { dots_avx2::<N>(w, xs) }.or_else(|| dots_sse2::<N>(w, xs))
            });
        }
    }

    /// [`super::Kernel::requant_right`] compiled for AVX2 (`vpmuldq`, `vpsllvq`, `vpsravd`: eight channels at once;
    /// the same integer arithmetic as the portable loop).
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn requant_avx2(acc: &[i32], mult: &[i32], e: &[u32], out: &mut [i32]) {
        super::super::requant_right_loop(acc, mult, e, out);
    }

    /// `job` on the AVX2 kernel, in a function compiled with AVX2 enabled: what the job inlines is compiled for
    /// AVX2 too ([`super::Kernel::compiled`]).
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn compiled_avx2<J: super::Compiled>(k: super::Avx2, job: J) -> J::Out {
        job.run(&k)
    }

    /// Output rows per group of [`grouped`]: four weight rows widened together, each input chunk loaded once for
    /// the four.
    const G: usize = 4;

    /// Weight columns widened per pass (as [`super::tile_core`]).
    const KB: usize = 256;

    /// The tile product for the output rows `0 .. rows / G * G` in groups of [`G`]: per pass of up to [`KB`]
    /// columns and per group of four weight rows, for each pair of input rows eight `vpmaddwd` accumulators (2 rows
    /// x 4 outputs) and one horizontal reduction (`vphaddd`) that yields the four sums of a row in one register,
    /// added to `acc` in one 128-bit add. The weights are widened in registers as they are loaded (`vpmovsxbw`
    /// straight from the blob's int8 rows), only a last chunk of fewer than 16 weight columns through a small
    /// zero-padded buffer; chunks past the matrix's columns have zero weights and are skipped. Returns the output
    /// rows done: 0 (nothing added) unless `kp` is a multiple of 16 and every input row holds `kp` columns. The
    /// same exact sums as the portable loop (integer additions in another order).
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn grouped<const N: usize>(
        spec: &super::TileSpec<'_, '_>,
        rows: usize,
        x: &[i16],
        acc: &mut [i32],
    ) -> usize {
        let super::TileSpec { w, k0, kp, astride, .. } = *spec;
        let groups = groups::<N, G>(spec, rows, x);
        let mut tail = [[0i16; 16]; G];
        let mut kb = 0;
        while kb < kp {
            let (xr, len, real) = pass::<N>(spec, x, kb);
            // the weight columns of this pass inside the matrix: `full` of them in whole chunks of 16, the rest (if
            // any) in one chunk through `tail`
            let full = real / 16 * 16;
            for g in 0..groups {
                let o = g * G;
                // not an int8 matrix of these rows (the caller checked): nothing to add
                let Some(wr) = w.rows_i8::<G>(o, k0 + kb, real) else { continue };
                if full < real {
                    for (t, r) in tail.iter_mut().zip(&wr) {
                        t.fill(0);
                        for (d, &v) in t.iter_mut().zip(r.get(full..).unwrap_or(&[])) {
                            *d = v as i8 as i16;
                        }
                    }
                }
                let wv = Weights { rows: &wr, full, tail: (full < real).then_some(&tail) };
                // the input rows two at a time (8 accumulators), the last one alone where N is odd
                let mut pairs = xr.chunks_exact(2);
                let mut p = 0;
                for pair in pairs.by_ref() {
                    // SAFETY: AVX2 (this function's contract); both input rows hold `len >= full + 16` columns
                    // where there is a tail (`real <= len`, `len` a multiple of 16), else `len >= full`.
                    let s: [_; 2] = unsafe { dot4(&wv, pair) };
                    // SAFETY: AVX2 (this function's contract).
                    s.iter().enumerate().for_each(|(r, &s)| unsafe { add4(acc, (p + r) * astride + o, s) });
                    p += 2;
                }
                if !pairs.remainder().is_empty() {
                    // SAFETY: as above, one row.
                    unsafe { add4(acc, p * astride + o, dot4::<1>(&wv, pairs.remainder())[0]) };
                }
            }
            kb += len;
        }
        groups * G
    }

    /// [`grouped`] for tiles of more than two input rows (where widening the weights once per tile pays): per
    /// pass of up to [`KB`] columns, the group's four weight rows widened once into a buffer, then for each pair of input rows eight `vpmaddwd`
    /// accumulators (2 rows x 4 outputs) and one horizontal reduction (`vphaddd`) that yields the four sums of a
    /// row in one register, added to `acc` in one 128-bit add. Returns the output rows done: 0 (nothing added)
    /// unless `kp` is a multiple of 16 and every input row holds `kp` columns. The same exact sums as the
    /// portable loop (integer additions in another order).
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn grouped_wide<const N: usize>(
        spec: &super::TileSpec<'_, '_>,
        rows: usize,
        x: &[i16],
        acc: &mut [i32],
    ) -> usize {
        let super::TileSpec { w, k0, kp, astride, .. } = *spec;
        let groups = groups::<N, G>(spec, rows, x);
        let mut wb = [[0i16; KB]; G];
        let mut kb = 0;
        while kb < kp {
            let (xr, len, real) = pass::<N>(spec, x, kb);
            // the columns past the matrix are zero, set once per pass
            for r in wb.iter_mut() {
                if let Some(pad) = r.get_mut(real..len) {
                    pad.fill(0);
                }
            }
            for g in 0..groups {
                let o = g * G;
                // not an int8 matrix of these rows (the caller checked): nothing to add
                let Some(rs) = w.rows_i8::<G>(o, k0 + kb, real) else { continue };
                for (wr, row) in wb.iter_mut().zip(rs) {
                    for (d, &s) in wr.iter_mut().zip(row) {
                        *d = s as i8 as i16;
                    }
                }
                // the input rows two at a time (8 accumulators), the last one alone where N is odd
                let mut pairs = xr.chunks_exact(2);
                let mut p = 0;
                for pair in pairs.by_ref() {
                    // SAFETY: AVX2 (this function's contract); `len <= KB` and both rows hold `len` columns.
                    let s: [_; 2] = unsafe { dot4_wide(&wb, pair, len) };
                    // SAFETY: AVX2 (this function's contract).
                    s.iter().enumerate().for_each(|(r, &s)| unsafe { add4(acc, (p + r) * astride + o, s) });
                    p += 2;
                }
                if !pairs.remainder().is_empty() {
                    // SAFETY: as above, one row.
                    unsafe { add4(acc, p * astride + o, dot4_wide::<1>(&wb, pairs.remainder(), len)[0]) };
                }
            }
            kb += len;
        }
        groups * G
    }

    /// Output rows per group of [`lanes`]: eight, one per i32 lane of a 256-bit register.
    const L: usize = 8;

    /// The tile product for the output rows `0 .. rows / L * L` in groups of [`L`] with the output channels in the
    /// vector lanes: per pass of up to [`KB`] columns and per group of eight weight rows, the rows' columns are
    /// widened and transposed once into `buf` (for each pair of columns one 256-bit register holding the eight
    /// rows' pairs of weights: [`pack8x16`]), then for each of the `N` input rows one accumulator register of the
    /// eight outputs gathers `vpmaddwd(weights of the pair, the input pair broadcast)` pair by pair: no horizontal
    /// reduction, one 256-bit add into `acc` per input row and group. Chunks past the matrix's columns have zero
    /// weights and are skipped; a last chunk of fewer than 16 columns goes through a zero-padded copy. Returns the
    /// output rows done: 0 (nothing added) unless `kp` is a multiple of 16 and every input row holds `kp` columns.
    /// The same exact sums as the portable loop (integer additions in another order).
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn lanes<const N: usize>(spec: &super::TileSpec<'_, '_>, rows: usize, x: &[i16], acc: &mut [i32]) -> usize {
        let super::TileSpec { w, k0, kp, astride, .. } = *spec;
        let groups = groups::<N, L>(spec, rows, x);
        // per pair of columns `j` of the pass, `buf[16 j .. 16 j + 16]`: the eight rows' weights of the pair. Not
        // initialised (zeroing 4 KiB per tile product measured slower): every value read below was written first
        // for the same group (the first `8 used` of them: `pack_group`).
        let mut buf = core::mem::MaybeUninit::<[i16; KB * L]>::uninit();
        let bp = buf.as_mut_ptr().cast::<i16>();
        let mut kb = 0;
        while kb < kp {
            let (xr, len, real) = pass::<N>(spec, x, kb);
            // `used` columns multiplied: the pass's columns inside the matrix, to a whole chunk of 16 (the chunks
            // past the matrix are zero)
            let used = real.div_ceil(16) * 16;
            for g in 0..groups {
                let o = g * L;
                // not an int8 matrix of these rows (the caller checked): nothing to add
                let Some(wr) = w.rows_i8::<L>(o, k0 + kb, real) else { continue };
                // SAFETY: AVX2 (this function's contract); every row holds `real` bytes, `buf` `8 KB >= 8 used`
                // values. Then each weight load of `madd_group` reads the `8 used` values just written, each input
                // load 2 i16 at `2 j + 2 <= used <= len`, inside each input row (`len` long).
                let sums: [_; N] = unsafe {
                    pack_group(&wr, real, bp);
                    madd_group::<N>(bp, used, &xr)
                };
                for (p, s) in sums.iter().enumerate() {
                    // SAFETY: AVX2 (this function's contract).
                    unsafe { add8(acc, p * astride + o, *s) };
                }
            }
            kb += len;
        }
        groups * L
    }

    /// The eight weight rows `wr` (`real` columns each) widened and transposed into the `8 used` values at `d`
    /// (`used` = `real` to a whole chunk of 16): for each pair `j` of columns, `d[16 j .. 16 j + 16]` the eight rows'
    /// two weights ([`pack8x16`]); a last chunk of fewer than 16 columns through a zero-padded copy.
    ///
    /// # Safety
    /// The CPU must run AVX2; every row of `wr` holds at least `real` bytes; `d` is valid for `8 used` i16 writes.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn pack_group(wr: &[&[u8]; L], real: usize, d: *mut i16) {
        // `full` columns in whole chunks of 16, the rest (if any) in one chunk through `tail`
        let full = real / 16 * 16;
        let mut c = 0;
        while c < full {
            // SAFETY: AVX2 (this function's contract); `c + 16 <= full <= real`, inside every row, and
            // `8 (c + 16) <= 8 used` values at `d`.
            unsafe { pack8x16(wr, c, d.add(8 * c)) };
            c += 16;
        }
        if full < real {
            let mut tail = [[0u8; 16]; L];
            for (t, r) in tail.iter_mut().zip(wr) {
                for (d, &v) in t.iter_mut().zip(r.get(full..real).unwrap_or(&[])) {
                    *d = v;
                }
            }
            let mut tr: [&[u8]; L] = [&[]; L];
            for (r, t) in tr.iter_mut().zip(&tail) {
                *r = t;
            }
            // SAFETY: AVX2; each `tail` row holds 16 bytes, and `8 (full + 16) = 8 used` values at `d`.
            unsafe { pack8x16(&tr, 0, d.add(8 * full)) };
        }
    }

    /// The eight outputs of one group for each of the `N` input rows `xr`: `used / 2` pairs of columns, the
    /// weights of pair `j` at `bp[16 j ..]` ([`pack_group`]), `vpmaddwd` with the input pair broadcast.
    ///
    /// # Safety
    /// The CPU must run AVX2; `bp` valid for `8 used` i16 reads (written); every row of `xr` holds `used` values.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn madd_group<const N: usize>(
        bp: *const i16,
        used: usize,
        xr: &[&[i16]; N],
    ) -> [core::arch::x86_64::__m256i; N] {
        use core::arch::x86_64::{
            __m256i, _mm256_add_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_set1_epi32, _mm256_setzero_si256,
        };
        // SAFETY: AVX2 (this function's contract); weight loads 16 i16 at `16 j + 16 <= 8 used`, input loads 2 i16
        // at `2 j + 2 <= used`.
        unsafe {
            let mut a = [_mm256_setzero_si256(); N];
            for j in 0..used / 2 {
                let wv = _mm256_loadu_si256(bp.add(16 * j).cast::<__m256i>());
                for (a, xp) in a.iter_mut().zip(xr) {
                    let pair = xp.as_ptr().add(2 * j).cast::<i32>().read_unaligned();
                    *a = _mm256_add_epi32(*a, _mm256_madd_epi16(wv, _mm256_set1_epi32(pair)));
                }
            }
            a
        }
    }

    /// [`super::Kernel::pack`] for AVX2: where `kp` is a multiple of 16 and one pass ([`KB`]) and every group of
    /// [`L`] output rows fits [`super::super::PACK_CAP`], the groups packed one after the other as [`lanes`] packs each
    /// per tile ([`pack_group`]: group `g` at `g L used`), and `p` records what it holds; else `p` holds nothing.
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn pack_avx2(spec: &super::TileSpec<'_, '_>, p: &mut super::Packed) {
        p.clear();
        let super::TileSpec { w, k0, kp, .. } = *spec;
        let groups = spec.rows.min(w.rows()) / L;
        let real = w.cols().saturating_sub(k0).min(kp);
        let used = real.div_ceil(16) * 16;
        let written = groups * L * used;
        if kp % 16 != 0 || kp > KB || groups == 0 || written > super::super::PACK_CAP {
            return;
        }
        let bp = p.buf.as_mut_ptr().cast::<i16>();
        for g in 0..groups {
            // not an int8 matrix of these rows: holds nothing
            let Some(wr) = w.rows_i8::<L>(g * L, k0, real) else { return };
            // SAFETY: AVX2 (this function's contract); every row holds `real` bytes; `g L used + L used <=
            // written <= PACK_CAP` values of the buffer.
            unsafe { pack_group(&wr, real, bp.add(g * L * used)) };
        }
        p.key = Some(super::super::PackKey { written, ..super::super::PackKey::of(spec) });
    }

    /// [`super::Kernel::tile_i8_packed`] for AVX2: a whole tile (N >= 8) whose weights `p` holds runs [`lanes`]'
    /// products on them (no widening, no transpose), the output rows past the groups as [`tile_avx2`] does; any
    /// other product is [`tile_avx2`]'s.
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    pub(super) unsafe fn tile_avx2_packed<const N: usize>(
        spec: &super::TileSpec<'_, '_>,
        p: &super::Packed,
        x: &[i16],
        acc: &mut [i32],
    ) {
        let rows = spec.rows.min(spec.w.rows());
        let (Some(key), true) = (p.key, N >= L && p.holds(spec)) else {
            // SAFETY: AVX2 (this function's contract), all `tile_avx2` requires.
            return unsafe { tile_avx2::<N>(spec, x, acc) };
        };
        let groups = groups::<N, L>(spec, rows, x);
        // one pass: `pack_avx2` packed only `kp <= KB`
        let (xr, _, real) = pass::<N>(spec, x, 0);
        let used = real.div_ceil(16) * 16;
        let mut done = 0;
        if groups * L * used <= key.written {
            let bp = p.buf.as_ptr().cast::<i16>();
            for g in 0..groups {
                // SAFETY: AVX2 (this function's contract); group `g`'s `L used` values at `g L used`, inside the
                // `written` values the pack wrote for these weights and columns (the key); each input row holds
                // `kp >= used` values (`groups`).
                let sums: [_; N] = unsafe { madd_group::<N>(bp.add(g * L * used), used, &xr) };
                for (p, s) in sums.iter().enumerate() {
                    // SAFETY: AVX2 (this function's contract).
                    unsafe { add8(acc, p * spec.astride + g * L, *s) };
                }
            }
            done = groups * L;
        }
        if done < rows {
            let w = spec.w.row_block(done, rows - done);
            let rest = super::TileSpec { w: &w, rows: rows - done, ..*spec };
            let Some(acc) = acc.get_mut(done..) else { return };
            // SAFETY: AVX2 (this function's contract), all `tile_avx2` requires.
            unsafe { tile_avx2::<N>(&rest, x, acc) };
        }
    }

    /// Columns `c .. c + 16` of the eight weight rows `wr`, widened to i16 and transposed into the 128 values at
    /// `d`: for each pair `j < 8` of those columns, `d[16 j ..][2 r ..= 2 r + 1]` = row `r`'s two weights (an
    /// 8 x 8 transpose of 32-bit pairs: `vpunpck{l,h}dq`, `vpunpck{l,h}qdq`, `vperm2i128`).
    ///
    /// # Safety
    /// The CPU must run AVX2; `c + 16 <= wr[r].len()` for every row; `d` valid for 128 i16 writes.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn pack8x16(wr: &[&[u8]; L], c: usize, d: *mut i16) {
        use core::arch::x86_64::{
            __m128i, __m256i, _mm256_cvtepi8_epi16, _mm256_permute2x128_si256, _mm256_setzero_si256,
            _mm256_storeu_si256, _mm256_unpackhi_epi32, _mm256_unpackhi_epi64, _mm256_unpacklo_epi32,
            _mm256_unpacklo_epi64, _mm_loadu_si128,
        };
        // SAFETY: AVX2 (this function's contract); each load reads 16 bytes of a row at `c` (`c + 16` inside it),
        // each store 16 i16 at `d + 16 j`, `j < 8` (128 values valid at `d`).
        unsafe {
            // r[i]: row i's eight pairs p0..p7 (32-bit elements)
            let mut r = [_mm256_setzero_si256(); L];
            for (v, row) in r.iter_mut().zip(wr) {
                *v = _mm256_cvtepi8_epi16(_mm_loadu_si128(row.as_ptr().add(c).cast::<__m128i>()));
            }
            // [r0p0 r1p0 r0p1 r1p1 | r0p4 r1p4 r0p5 r1p5] and the like
            let t0 = _mm256_unpacklo_epi32(r[0], r[1]);
            let t1 = _mm256_unpackhi_epi32(r[0], r[1]);
            let t2 = _mm256_unpacklo_epi32(r[2], r[3]);
            let t3 = _mm256_unpackhi_epi32(r[2], r[3]);
            let t4 = _mm256_unpacklo_epi32(r[4], r[5]);
            let t5 = _mm256_unpackhi_epi32(r[4], r[5]);
            let t6 = _mm256_unpacklo_epi32(r[6], r[7]);
            let t7 = _mm256_unpackhi_epi32(r[6], r[7]);
            // [r0..r3 of p0 | r0..r3 of p4], p1 | p5, p2 | p6, p3 | p7; then the same of rows 4..7
            let u = [
                _mm256_unpacklo_epi64(t0, t2),
                _mm256_unpackhi_epi64(t0, t2),
                _mm256_unpacklo_epi64(t1, t3),
                _mm256_unpackhi_epi64(t1, t3),
            ];
            let v = [
                _mm256_unpacklo_epi64(t4, t6),
                _mm256_unpackhi_epi64(t4, t6),
                _mm256_unpacklo_epi64(t5, t7),
                _mm256_unpackhi_epi64(t5, t7),
            ];
            for (j, (&u, &v)) in u.iter().zip(&v).enumerate() {
                _mm256_storeu_si256(d.add(16 * j).cast::<__m256i>(), _mm256_permute2x128_si256::<0x20>(u, v));
                _mm256_storeu_si256(d.add(16 * (j + 4)).cast::<__m256i>(), _mm256_permute2x128_si256::<0x31>(u, v));
            }
        }
    }

    /// `acc[i .. i + 8] += s` (the elements inside `acc`): [`add4`] of its two halves.
    ///
    /// # Safety
    /// The CPU must run AVX2.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn add8(acc: &mut [i32], i: usize, s: core::arch::x86_64::__m256i) {
        use core::arch::x86_64::{_mm256_castsi256_si128, _mm256_extracti128_si256};
        // SAFETY: AVX2 (this function's contract), all `add4` requires.
        unsafe {
            add4(acc, i, _mm256_castsi256_si128(s));
            add4(acc, i + 4, _mm256_extracti128_si256::<1>(s));
        }
    }

    /// The groups of `S` output rows that [`lanes`] (`S` = [`L`]), [`grouped`] and [`grouped_wide`] (`S` = [`G`])
    /// take: `rows / S`, or 0 unless `kp` is a multiple of 16 and every one of the `N` input rows holds `kp` columns.
    #[inline(always)]
    fn groups<const N: usize, const S: usize>(spec: &super::TileSpec<'_, '_>, rows: usize, x: &[i16]) -> usize {
        let super::TileSpec { kp, xstride, .. } = *spec;
        if kp % 16 != 0 || (0..N).any(|p| x.len() < p * xstride + kp) {
            return 0;
        }
        rows / S
    }

    /// The pass of up to [`KB`] columns from column `kb` of the tile product: the `N` input rows' pieces, the
    /// pass's length and how many of its columns lie inside the weight matrix.
    #[inline(always)]
    fn pass<'x, const N: usize>(
        spec: &super::TileSpec<'_, '_>,
        x: &'x [i16],
        kb: usize,
    ) -> ([&'x [i16]; N], usize, usize) {
        let super::TileSpec { w, k0, kp, xstride, .. } = *spec;
        let len = kp.saturating_sub(kb).min(KB);
        let xr = core::array::from_fn(|p| x.get(p * xstride + kb..p * xstride + kb + len).unwrap_or(&[]));
        (xr, len, w.cols().saturating_sub(k0 + kb).min(len))
    }

    /// The weights of one group of [`G`] output rows for one pass: `rows[j]` the int8 row (at least `full`
    /// bytes), multiplied in chunks of 16 up to `full`; `tail` the widened, zero-padded chunk at `full` (the last
    /// columns, fewer than 16) where there is one.
    struct Weights<'a, 'w> {
        rows: &'a [&'w [u8]; G],
        full: usize,
        tail: Option<&'a [[i16; 16]; G]>,
    }

    /// The four sums `[sum_k w_j[k] x_r[k] for j < 4]` of each of the `R` input rows `xs[..R]` over the columns of
    /// `wv` ([`Weights`]): `R x 4` accumulators, each input chunk loaded once for the four weight rows, each
    /// weight chunk widened in a register (`vpmovsxbw`) once for the `R` rows.
    ///
    /// # Safety
    /// The CPU must run AVX2; each of the rows is at least `wv.full` long, and `wv.full + 16` where `wv.tail` is
    /// `Some`.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn dot4<const R: usize>(wv: &Weights<'_, '_>, xs: &[&[i16]]) -> [core::arch::x86_64::__m128i; R] {
        use core::arch::x86_64::{
            __m128i, __m256i, _mm256_add_epi32, _mm256_cvtepi8_epi16, _mm256_loadu_si256, _mm256_madd_epi16,
            _mm256_setzero_si256, _mm_loadu_si128,
        };
        // SAFETY: AVX2 (this function's contract). Every weight load reads 16 bytes at offset `c` with
        // `c + 16 <= full`, inside each weight row (at least `full` bytes: `Weights`); every input load 16 i16 at
        // `c <= full` with `c + 16` inside each input row (the contract); the tail loads read the 16 i16 of `tail`.
        unsafe {
            let mut acc = [[_mm256_setzero_si256(); G]; R];
            let mut xv = [_mm256_setzero_si256(); R];
            let mut c = 0;
            while c + 16 <= wv.full {
                for (v, x) in xv.iter_mut().zip(xs) {
                    *v = _mm256_loadu_si256(x.as_ptr().add(c).cast::<__m256i>());
                }
                for (j, wr) in wv.rows.iter().enumerate() {
                    let w = _mm256_cvtepi8_epi16(_mm_loadu_si128(wr.as_ptr().add(c).cast::<__m128i>()));
                    for (a, v) in acc.iter_mut().zip(&xv) {
                        if let Some(s) = a.get_mut(j) {
                            *s = _mm256_add_epi32(*s, _mm256_madd_epi16(w, *v));
                        }
                    }
                }
                c += 16;
            }
            if let Some(tail) = wv.tail {
                for (v, x) in xv.iter_mut().zip(xs) {
                    *v = _mm256_loadu_si256(x.as_ptr().add(c).cast::<__m256i>());
                }
                for (j, t) in tail.iter().enumerate() {
                    let w = _mm256_loadu_si256(t.as_ptr().cast::<__m256i>());
                    for (a, v) in acc.iter_mut().zip(&xv) {
                        if let Some(s) = a.get_mut(j) {
                            *s = _mm256_add_epi32(*s, _mm256_madd_epi16(w, *v));
                        }
                    }
                }
            }
            let mut out = [core::arch::x86_64::_mm_setzero_si128(); R];
            for (o, a) in out.iter_mut().zip(&acc) {
                *o = reduce4(a);
            }
            out
        }
    }

    /// [`dot4`] on weights widened beforehand (`wb`, for tiles of more than 2 input rows, where widening once
    /// per tile pays): the four sums `[sum_k wb[j][k] x_r[k] for j < 4]` of each of the `R` input rows `xs[..R]`, over `k < len`
    /// (a multiple of 16): `R x 4` accumulators, each input chunk loaded once for the four weight rows.
    ///
    /// # Safety
    /// The CPU must run AVX2; `len <= KB` and each of the rows is at least `len` long.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn dot4_wide<const R: usize>(
        wb: &[[i16; KB]; G],
        xs: &[&[i16]],
        len: usize,
    ) -> [core::arch::x86_64::__m128i; R] {
        use core::arch::x86_64::{
            __m256i, _mm256_add_epi32, _mm256_loadu_si256, _mm256_madd_epi16, _mm256_setzero_si256,
        };
        // SAFETY: AVX2 (this function's contract). Every load reads 16 i16 at offset `c` with `c + 16 <= len`,
        // inside each weight row (`KB >= len`) and each input row (at least `len` long: the contract).
        unsafe {
            let mut acc = [[_mm256_setzero_si256(); G]; R];
            let mut xv = [_mm256_setzero_si256(); R];
            let mut c = 0;
            while c + 16 <= len {
                for (v, x) in xv.iter_mut().zip(xs) {
                    *v = _mm256_loadu_si256(x.as_ptr().add(c).cast::<__m256i>());
                }
                for (j, wr) in wb.iter().enumerate() {
                    let wv = _mm256_loadu_si256(wr.as_ptr().add(c).cast::<__m256i>());
                    for (a, v) in acc.iter_mut().zip(&xv) {
                        if let Some(s) = a.get_mut(j) {
                            *s = _mm256_add_epi32(*s, _mm256_madd_epi16(wv, *v));
                        }
                    }
                }
                c += 16;
            }
            let mut out = [core::arch::x86_64::_mm_setzero_si128(); R];
            for (o, a) in out.iter_mut().zip(&acc) {
                *o = reduce4(a);
            }
            out
        }
    }

    /// `[sum of the 8 lanes of a[j] for j < 4]` in one register (`vphaddd` twice per pair, then the two halves).
    ///
    /// # Safety
    /// The CPU must run AVX2.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn reduce4(a: &[core::arch::x86_64::__m256i; G]) -> core::arch::x86_64::__m128i {
        use core::arch::x86_64::{_mm256_castsi256_si128, _mm256_extracti128_si256, _mm256_hadd_epi32, _mm_add_epi32};
        // SAFETY: AVX2 (this function's contract); register operations only. (`unsafe` for rust-version 1.81,
        // where the intrinsics are unsafe functions.)
        #[allow(unused_unsafe)]
        unsafe {
            // per 128-bit half: [a0 lanes 0+1, 2+3, a1 lanes 0+1, 2+3], then [a0, a1, a2, a3] half sums
            let h01 = _mm256_hadd_epi32(a[0], a[1]);
            let h23 = _mm256_hadd_epi32(a[2], a[3]);
            let h = _mm256_hadd_epi32(h01, h23);
            _mm_add_epi32(_mm256_castsi256_si128(h), _mm256_extracti128_si256::<1>(h))
        }
    }

    /// `acc[i .. i + 4] += s` (the elements inside `acc`).
    ///
    /// # Safety
    /// The CPU must run AVX2.
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn add4(acc: &mut [i32], i: usize, s: core::arch::x86_64::__m128i) {
        use core::arch::x86_64::{__m128i, _mm_add_epi32, _mm_loadu_si128, _mm_storeu_si128};
        match acc.get_mut(i..i + 4) {
            // SAFETY: `d` is 4 i32 (16 bytes): the unaligned load and store stay inside it.
            Some(d) => unsafe {
                let v = _mm_loadu_si128(d.as_ptr().cast::<__m128i>());
                _mm_storeu_si128(d.as_mut_ptr().cast::<__m128i>(), _mm_add_epi32(v, s));
            },
            None => {
                let mut t = [0i32; 4];
                // SAFETY: `t` is 4 i32 (16 bytes).
                unsafe { _mm_storeu_si128(t.as_mut_ptr().cast::<__m128i>(), s) };
                for (k, v) in t.iter().enumerate() {
                    if let Some(a) = acc.get_mut(i + k) {
                        *a += v;
                    }
                }
            }
        }
    }

    /// [`dots_sse2`] on 256-bit registers (AVX2 `vpmaddwd`, the weight chunk kept in a register across the `N`
    /// rows); `None` unless `w.len()` is a multiple of 16 and every `x_p` is at least as long. The same exact
    /// sums (integer additions in another order), tested against the portable loop.
    ///
    /// # Safety
    /// The CPU must run AVX2 (`super::avx2_available()`).
    #[allow(unsafe_code)]
    #[target_feature(enable = "avx2")]
    #[inline]
    unsafe fn dots_avx2<const N: usize>(w: &[i16], xs: &[&[i16]; N]) -> Option<[i32; N]> {
        use core::arch::x86_64::{
            __m256i, _mm256_add_epi32, _mm256_castsi256_si128, _mm256_extracti128_si256, _mm256_loadu_si256,
            _mm256_madd_epi16, _mm256_setzero_si256, _mm_add_epi32, _mm_cvtsi128_si32, _mm_shuffle_epi32,
        };
        let len = w.len();
        if len % 16 != 0 || xs.iter().any(|x| x.len() < len) {
            return None;
        }
        let mut out = [0i32; N];
        // SAFETY: the CPU runs AVX2 (this function's contract), so the intrinsics are available. Every load reads
        // 16 i16 (32 bytes, unaligned load) at offset `c` with `c + 16 <= len`, inside `w` (length `len`) and
        // inside each `x_p` (length >= `len`, checked above).
        unsafe {
            let mut acc: [__m256i; N] = [_mm256_setzero_si256(); N];
            let mut c = 0;
            while c + 16 <= len {
                let wv = _mm256_loadu_si256(w.as_ptr().add(c).cast::<__m256i>());
                for (a, xp) in acc.iter_mut().zip(xs.iter()) {
                    let xv = _mm256_loadu_si256(xp.as_ptr().add(c).cast::<__m256i>());
                    *a = _mm256_add_epi32(*a, _mm256_madd_epi16(wv, xv));
                }
                c += 16;
            }
            for (o, a) in out.iter_mut().zip(acc.iter()) {
                let s = _mm_add_epi32(_mm256_castsi256_si128(*a), _mm256_extracti128_si256::<1>(*a));
                let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0x4e>(s));
                let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0xb1>(s));
                *o = _mm_cvtsi128_si32(s);
            }
        }
        Some(out)
    }

    /// `[sum_k w[k] x_p[k] for p < N]` over `k < w.len()` with SSE2 (`pmaddwd`, baseline on every x86-64, so no
    /// run-time detection); `None` unless `w.len()` is a multiple of 8 and every `x_p` is at least as long.
    #[allow(unsafe_code)]
    #[inline(always)]
    pub(super) fn dots_sse2<const N: usize>(w: &[i16], xs: &[&[i16]; N]) -> Option<[i32; N]> {
        use core::arch::x86_64::{
            __m128i, _mm_add_epi32, _mm_cvtsi128_si32, _mm_loadu_si128, _mm_madd_epi16, _mm_setzero_si128,
            _mm_shuffle_epi32,
        };
        let len = w.len();
        if len % 8 != 0 || xs.iter().any(|x| x.len() < len) {
            return None;
        }
        let mut out = [0i32; N];
        // SAFETY: SSE2 is part of the x86-64 baseline, so the intrinsics are available on every target this
        // compiles for. Every load reads 8 i16 (16 bytes, unaligned load) at offset `c` with `c + 8 <= len`,
        // inside `w` (length `len`) and inside each `x_p` (length >= `len`, checked above).
        unsafe {
            let mut acc: [__m128i; N] = [_mm_setzero_si128(); N];
            let mut c = 0;
            while c + 8 <= len {
                let wv = _mm_loadu_si128(w.as_ptr().add(c).cast::<__m128i>());
                for (a, xp) in acc.iter_mut().zip(xs.iter()) {
                    let xv = _mm_loadu_si128(xp.as_ptr().add(c).cast::<__m128i>());
                    *a = _mm_add_epi32(*a, _mm_madd_epi16(wv, xv));
                }
                c += 8;
            }
            for (o, a) in out.iter_mut().zip(acc.iter()) {
                let s = _mm_add_epi32(*a, _mm_shuffle_epi32::<0x4e>(*a));
                let s = _mm_add_epi32(s, _mm_shuffle_epi32::<0xb1>(s));
                *o = _mm_cvtsi128_si32(s);
            }
        }
        Some(out)
    }
}
