//! The dot-product kernels and this machine's attainable multiply-accumulate rate (docs/PERFORMANCE.md).
//! `cargo bench -p tpcn-benches --bench kernels`; throughput is reported in elements = MACs.
//!
//! - `engine_f32/RxC`, `engine_f16/RxC`: the core's `Kernel::matvec_add` (weights decoded from little-endian blob
//!   bytes) on the layer shapes of the default model: 64x64 (point layer, to_point, MIL inputs), 32x64 (down,
//!   MIL), 64x128 (fuse, temporal out), 128x128 (head fc2), 360x128 (head traj).
//! - `attainable_f32`, `attainable_i8`: plain dot products over aligned slices (f32 with 8 independent
//!   accumulators; i8 x i8 -> i16 products summed pairwise into 8 i32 lanes), written for the compiler's auto-vectoriser: the rate a straightforward kernel
//!   reaches with the build's target features (baseline x86-64 = SSE2 unless `RUSTFLAGS="-C target-cpu=native"`).
//!   Each processes a 64 x 64 matrix (4 KiB int8 / 16 KiB f32: in L1) times a vector, repeatedly.
//! - `engine_i8_tile/RxC`, `avx2_i8_tile/RxC`, `sse2_i8_tile/RxC`, `portable_i8_tile/RxC`: the int8 path's tile
//!   product (`tpcn::kernels::Native`, the best this CPU runs, printed at the start; `Avx2` where this CPU has
//!   it, `Sse2` on x86-64, and `Portable`) on the same shapes, `TILE` input rows per weight read, every kernel in
//!   one run; elements = MACs of the tile.
//! - `peak_vpmaddwd`, `peak_pmaddwd` (x86-64; AVX2 where the CPU has it): the instruction set's exact-int8 peak,
//!   twelve independent chains of `madd` (i16 pairs -> i32) and `add` on registers, no loads: the rate the int8 tile
//!   kernels are measured against (elements = MACs: 16 per `vpmaddwd`, 8 per `pmaddwd`).
//! - `attainable_i8_tile`: the ceiling of that kernel form, i.e. its inner loop alone: weights already widened
//!   to i16 (outside the timing), `TILE` input rows, 16 i32 lanes of i16 products (`pmaddwd` after LLVM's
//!   reduction rewrite), 64 x 64.
//! - `o8i4_prepacked_i8_tile/RxC` (x86-64 with AVX2, rows a multiple of 8): the tile product on weights packed
//!   beforehand in blocks of 8 output rows x 4 columns (module `o8i4`; checked against `Native` before timing): the
//!   kernel a converter-packed blob would allow (docs/PERFORMANCE.md, "Output channels in the lanes").
//! - `packed_i8_tile/RxC`: `Native`'s tile product on weights packed once beforehand by `Kernel::pack`
//!   (what the network's loops over whole tiles run; only the shapes the kernel packs: AVX2, up to 64 x 128),
//!   checked against the unpacked product before timing.

use criterion::{black_box, BenchmarkId, Criterion, Throughput};
use tpcn::kernels::{padded, DType, Kernel, Matrix, Native, Packed, Portable, TileSpec, TILE};

/// One tile-product benchmark per kernel of this build and CPU.
fn tile_bench<K: Kernel>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    k: &K,
    shape: &str,
    spec: &TileSpec<'_, '_>,
    x: &[i16],
    acc: &mut [i32],
) {
    g.bench_function(BenchmarkId::new(name, shape), |b| {
        b.iter(|| {
            k.tile_i8::<TILE>(spec, black_box(x), acc);
            acc[0]
        })
    });
}

/// The layout proposed for int8 weights in the blob (docs/PERFORMANCE.md, "Output channels in the lanes"): blocks
/// of 8 output rows x 4 columns, 32 bytes each (`W[o, k]` at `((o / 8) * ceil(cols / 4) + k / 4) * 32 + (o % 8) * 4 +
/// k % 4`, zero-padded), and an AVX2 tile product that reads it as it is: the input quad broadcast (`vpbroadcastq`),
/// two `vpmaddwd` per quad and 4 input rows into 2 x 4 accumulators of the 8 outputs (two lanes per output, added
/// once at the end). Bench-only: the core's blob keeps row-major int8 weights.
#[cfg(target_arch = "x86_64")]
mod o8i4 {
    use std::arch::x86_64::*;

    /// `w` row-major `[rows, cols]` in the o8i4 layout.
    pub fn pack(w: &[u8], rows: usize, cols: usize) -> Vec<u8> {
        let kq = cols.div_ceil(4);
        let mut p = vec![0u8; rows.div_ceil(8) * kq * 32];
        for o in 0..rows {
            for k in 0..cols {
                p[((o / 8) * kq + k / 4) * 32 + (o % 8) * 4 + k % 4] = w[o * cols + k];
            }
        }
        p
    }

    /// `acc[r * astride + o] += sum_k W[o, k] x[r * xs + k]` for 8 input rows (`cols` a multiple of 4, `rows` of 8).
    ///
    /// # Safety
    /// The CPU must run AVX2; `p` from [`pack`] of `[rows, cols]`, `x` holds `8 xs` values, `acc` `8 astride`.
    #[target_feature(enable = "avx2")]
    pub unsafe fn tile8(p: &[u8], rows: usize, cols: usize, x: &[i16], xs: usize, acc: &mut [i32], astride: usize) {
        let kq = cols / 4;
        assert!(cols % 4 == 0 && rows % 8 == 0 && p.len() >= rows / 8 * kq * 32);
        assert!(x.len() >= 7 * xs + cols && acc.len() >= 7 * astride + rows);
        for ob in 0..rows / 8 {
            let wp = p.as_ptr().add(ob * kq * 32);
            for rg in 0..2 {
                let mut a = [[_mm256_setzero_si256(); 2]; 4];
                let xp = x.as_ptr().add(rg * 4 * xs);
                for q in 0..kq {
                    let lo = _mm256_cvtepi8_epi16(_mm_loadu_si128(wp.add(q * 32).cast()));
                    let hi = _mm256_cvtepi8_epi16(_mm_loadu_si128(wp.add(q * 32 + 16).cast()));
                    for (r, a) in a.iter_mut().enumerate() {
                        let b = _mm256_set1_epi64x(xp.add(r * xs + 4 * q).cast::<i64>().read_unaligned());
                        a[0] = _mm256_add_epi32(a[0], _mm256_madd_epi16(lo, b));
                        a[1] = _mm256_add_epi32(a[1], _mm256_madd_epi16(hi, b));
                    }
                }
                for (r, a) in a.iter().enumerate() {
                    // [o0 o1 o4 o5 | o2 o3 o6 o7] -> [o0 .. o7]
                    let h = _mm256_permute4x64_epi64::<0b11_01_10_00>(_mm256_hadd_epi32(a[0], a[1]));
                    let d = acc.as_mut_ptr().add((rg * 4 + r) * astride + ob * 8);
                    _mm256_storeu_si256(d.cast(), _mm256_add_epi32(_mm256_loadu_si256(d.cast()), h));
                }
            }
        }
    }
}

/// The exact-int8 peak of x86-64 SIMD: `n` rounds of twelve independent `acc = acc + madd(acc, m)` chains
/// (independent, so the multiplier pipes, not the latency, bound the rate), on registers only.
#[cfg(target_arch = "x86_64")]
mod peak {
    use std::arch::x86_64::*;

    /// Chains (registers) in flight.
    pub const CHAINS: usize = 12;

    /// 256-bit `vpmaddwd` + `vpaddd`; `n * CHAINS * 16` MACs.
    ///
    /// # Safety
    /// The CPU must run AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn vpmaddwd(n: usize, seed: i32) -> i32 {
        let m = _mm256_set1_epi32(seed | 0x0001_0001);
        let mut acc: [__m256i; CHAINS] = core::array::from_fn(|i| _mm256_set1_epi32(seed + i as i32));
        for _ in 0..n {
            for a in acc.iter_mut() {
                *a = _mm256_add_epi32(*a, _mm256_madd_epi16(*a, m));
            }
        }
        acc.iter().fold(0, |s, a| s ^ _mm256_extract_epi32::<0>(*a))
    }

    /// 128-bit `pmaddwd` + `paddd` (SSE2, every x86-64 CPU); `n * CHAINS * 8` MACs.
    pub fn pmaddwd(n: usize, seed: i32) -> i32 {
        // SAFETY: SSE2 is part of the x86-64 baseline; register operations only.
        unsafe {
            let m = _mm_set1_epi32(seed | 0x0001_0001);
            let mut acc: [__m128i; CHAINS] = core::array::from_fn(|i| _mm_set1_epi32(seed + i as i32));
            for _ in 0..n {
                for a in acc.iter_mut() {
                    *a = _mm_add_epi32(*a, _mm_madd_epi16(*a, m));
                }
            }
            acc.iter().fold(0, |s, a| s ^ _mm_cvtsi128_si32(*a))
        }
    }
}

fn dot_f32(w: &[f32], x: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    for (wc, xc) in w.chunks_exact(8).zip(x.chunks_exact(8)) {
        for l in 0..8 {
            acc[l] += wc[l] * xc[l];
        }
    }
    acc.iter().sum()
}

fn dot_i8(w: &[i8], x: &[i8]) -> i32 {
    // 16 lanes of i16 products summed pairwise into i32 (the shape of `pmaddwd` / `vpdpwssd`)
    let mut acc = [0i32; 8];
    for (wc, xc) in w.chunks_exact(16).zip(x.chunks_exact(16)) {
        for l in 0..8 {
            let p0 = i32::from(i16::from(wc[2 * l]) * i16::from(xc[2 * l]));
            let p1 = i32::from(i16::from(wc[2 * l + 1]) * i16::from(xc[2 * l + 1]));
            acc[l] += p0 + p1;
        }
    }
    acc.iter().sum()
}

#[inline(never)]
fn dot_i16(w: &[i16], x: &[i16]) -> i32 {
    let mut acc = [0i32; 16];
    for (wc, xc) in w.chunks_exact(16).zip(x.chunks_exact(16)) {
        for ((a, &wv), &xv) in acc.iter_mut().zip(wc).zip(xc) {
            *a += i32::from(wv) * i32::from(xv);
        }
    }
    acc.iter().sum()
}

fn main() {
    println!("Native int8 kernel on this CPU: {}", Native::isa().name());
    let mut c = Criterion::default().configure_from_args();
    let mut g = c.benchmark_group("kernel");
    for (rows, cols) in [(64usize, 64usize), (32, 64), (64, 128), (128, 128), (360, 128)] {
        let n = rows * cols;
        let wf: Vec<f32> = (0..n).map(|i| ((i * 37 % 101) as f32 - 50.0) / 400.0).collect();
        let x: Vec<f32> = (0..cols).map(|i| ((i * 13 % 17) as f32 - 8.0) / 8.0).collect();
        let b32: Vec<u8> = wf.iter().flat_map(|v| v.to_le_bytes()).collect();
        let b16: Vec<u8> = wf.iter().flat_map(|v| half::f16::from_f32(*v).to_le_bytes()).collect();
        let mut out = vec![0.0f32; rows];
        g.throughput(Throughput::Elements(n as u64));
        for (name, dt, bytes) in [("engine_f32", DType::F32, &b32), ("engine_f16", DType::F16, &b16)] {
            let m = Matrix::new(dt, rows, cols, bytes).expect("matrix");
            g.bench_function(BenchmarkId::new(name, format!("{rows}x{cols}")), |b| {
                b.iter(|| {
                    out.fill(0.0);
                    Native.matvec_add(&m, &[black_box(&x)], &mut out);
                    out[0]
                })
            });
        }
    }
    for (rows, cols) in [(64usize, 64usize), (32, 64), (64, 128), (128, 128), (360, 128)] {
        let n = rows * cols;
        let w: Vec<u8> = (0..n).map(|i| (i * 37 % 255) as u8).collect();
        let m = Matrix::new(DType::I8, rows, cols, &w).expect("matrix");
        let kp = padded(cols);
        let x: Vec<i16> = (0..TILE * kp).map(|i| (i * 13 % 251) as i32 as i8 as i16).collect();
        let mut acc = vec![0i32; TILE * rows];
        g.throughput(Throughput::Elements((TILE * n) as u64));
        let spec = TileSpec { w: &m, k0: 0, kp, rows, xstride: kp, astride: rows };
        let shape = format!("{rows}x{cols}");
        tile_bench(&mut g, "engine_i8_tile", &Native, &shape, &spec, &x, &mut acc);
        #[cfg(target_arch = "x86_64")]
        if let Some(k) = tpcn::kernels::Avx2::new() {
            tile_bench(&mut g, "avx2_i8_tile", &k, &shape, &spec, &x, &mut acc);
        }
        #[cfg(target_arch = "x86_64")]
        tile_bench(&mut g, "sse2_i8_tile", &tpcn::kernels::Sse2, &shape, &spec, &x, &mut acc);
        tile_bench(&mut g, "portable_i8_tile", &Portable, &shape, &spec, &x, &mut acc);
        // the core's tile product on weights packed once (`Kernel::pack`, as the network's loops do) where the
        // kernel packs this shape: the same sums as without (checked once, before timing)
        let mut pk = Box::new(Packed::new());
        Native.pack(&spec, &mut pk);
        if pk.holds(&spec) {
            let (mut want, mut got) = (vec![0i32; TILE * rows], vec![0i32; TILE * rows]);
            Native.tile_i8::<TILE>(&spec, &x, &mut want);
            Native.tile_i8_packed::<TILE>(&spec, &pk, &x, &mut got);
            assert_eq!(got, want, "packed tile product {shape}");
            g.bench_function(BenchmarkId::new("packed_i8_tile", &shape), |b| {
                b.iter(|| {
                    Native.tile_i8_packed::<TILE>(&spec, &pk, black_box(&x), &mut acc);
                    acc[0]
                })
            });
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && rows % 8 == 0 {
            let p = o8i4::pack(&w, rows, cols);
            // the same sums as the core's kernel (checked once, before timing)
            let mut want = vec![0i32; TILE * rows];
            Native.tile_i8::<TILE>(&spec, &x, &mut want);
            let mut got = vec![0i32; TILE * rows];
            // SAFETY: AVX2 detected above; `p` packed from `[rows, cols]`, `x` and `acc` hold 8 rows.
            unsafe { o8i4::tile8(&p, rows, cols, &x, kp, &mut got, rows) };
            assert_eq!(got, want, "o8i4 tile product {shape}");
            g.bench_function(BenchmarkId::new("o8i4_prepacked_i8_tile", &shape), |b| {
                // SAFETY: as above.
                b.iter(|| unsafe {
                    o8i4::tile8(black_box(&p), rows, cols, black_box(&x), kp, &mut acc, rows);
                    acc[0]
                })
            });
        }
    }
    #[cfg(target_arch = "x86_64")]
    {
        const ROUNDS: usize = 1024;
        if std::is_x86_feature_detected!("avx2") {
            g.throughput(Throughput::Elements((ROUNDS * peak::CHAINS * 16) as u64));
            g.bench_function(BenchmarkId::new("peak_vpmaddwd", "registers"), |b| {
                // SAFETY: AVX2 detected just above.
                b.iter(|| unsafe { peak::vpmaddwd(ROUNDS, black_box(3)) })
            });
        }
        g.throughput(Throughput::Elements((ROUNDS * peak::CHAINS * 8) as u64));
        g.bench_function(BenchmarkId::new("peak_pmaddwd", "registers"), |b| {
            b.iter(|| peak::pmaddwd(ROUNDS, black_box(3)))
        });
    }
    let (rows, cols) = (64usize, 64usize);
    let w16: Vec<i16> = (0..rows * cols).map(|i| (i * 37 % 255) as i32 as i8 as i16).collect();
    let x16: Vec<i16> = (0..TILE * cols).map(|i| (i * 13 % 251) as i32 as i8 as i16).collect();
    let mut acc = vec![0i32; TILE * rows];
    g.throughput(Throughput::Elements((TILE * rows * cols) as u64));
    g.bench_function(BenchmarkId::new("attainable_i8_tile", "64x64"), |b| {
        b.iter(|| {
            for (o, row) in w16.chunks_exact(cols).enumerate() {
                for (p, xp) in black_box(&x16).chunks_exact(cols).enumerate() {
                    acc[p * rows + o] = dot_i16(row, xp);
                }
            }
            acc[0]
        })
    });
    let wf: Vec<f32> = (0..rows * cols).map(|i| ((i * 37 % 101) as f32 - 50.0) / 400.0).collect();
    let xf: Vec<f32> = (0..cols).map(|i| ((i * 13 % 17) as f32 - 8.0) / 8.0).collect();
    let wi: Vec<i8> = (0..rows * cols).map(|i| (i * 37 % 255) as i32 as i8).collect();
    let xi: Vec<i8> = (0..cols).map(|i| (i * 13 % 251) as i32 as i8).collect();
    g.throughput(Throughput::Elements((rows * cols) as u64));
    let mut of = vec![0.0f32; rows];
    g.bench_function(BenchmarkId::new("attainable_f32", "64x64"), |b| {
        b.iter(|| {
            for (o, row) in of.iter_mut().zip(wf.chunks_exact(cols)) {
                *o = dot_f32(row, black_box(&xf));
            }
            of[0]
        })
    });
    let mut oi = vec![0i32; rows];
    g.bench_function(BenchmarkId::new("attainable_i8", "64x64"), |b| {
        b.iter(|| {
            for (o, row) in oi.iter_mut().zip(wi.chunks_exact(cols)) {
                *o = dot_i8(row, black_box(&xi));
            }
            oi[0]
        })
    });
    g.finish();
    c.final_summary();
}
