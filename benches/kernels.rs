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
//! - `attainable_i8_tile`: the ceiling of that kernel form, i.e. its inner loop alone: weights already widened
//!   to i16 (outside the timing), `TILE` input rows, 16 i32 lanes of i16 products (`pmaddwd` after LLVM's
//!   reduction rewrite), 64 x 64.

use criterion::{black_box, BenchmarkId, Criterion, Throughput};
use tpcn::kernels::{padded, DType, Kernel, Matrix, Native, Portable, TileSpec, TILE};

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
