//! Each stage of a forecast on its own (docs/PERFORMANCE.md). `cargo bench -p tpcn-benches --bench stages`.
//!
//! - `preprocess`, `ball_query` (grid build + query of every point, per block radius) and `voxel_hash` (table
//!   build + slot of every point + scatter mean of the input features) call the stage's public function directly.
//! - The network stages are timed inside whole forecasts: an [`Observer`] reads the clock at every activation row
//!   the engine reports and charges the time since the previous row to the stage of the new row (the work that
//!   produced it). `iter_custom` reports one stage's share of each forecast. Stages: `point_branch` (feature part of
//!   the point layer, ball query, neighbour max), `voxel_mean` (voxel hash, scatter mean), `voxel_layers`
//!   (projection, down, up), `sparse_conv`, `point_mlps` (voxel -> point, fusion), `mil` (multi-interval learning
//!   with its scatter means), `pool_out` (instance pooling and the temporal output layer), `head`.
//!   The clock reads add about 2% to a forecast (compare the sum with `predict`).

mod common;

use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion};
use tpcn::ball_query::{Grid, Neighbours};
use tpcn::preprocess::{self, Instance, Points};
use tpcn::voxel_hash::CellTable;
use tpcn::{Observer, Tap};

const STAGES: [&str; 9] = [
    "preprocess",
    "point_branch",
    "voxel_mean",
    "voxel_layers",
    "sparse_conv",
    "point_mlps",
    "mil",
    "pool_out",
    "head",
];

fn stage(t: Tap) -> usize {
    match t {
        Tap::Input => 0,
        Tap::PointBranch(_) => 1,
        Tap::VoxelMean(_) => 2,
        Tap::VoxelProj(_) | Tap::VoxelDown(_) | Tap::VoxelOut(_) => 3,
        Tap::VoxelConv(_) => 4,
        Tap::VoxelToPoint(_) | Tap::Spatial(_) => 5,
        Tap::Mil(..) => 6,
        Tap::Pool(_) | Tap::Temporal(_) => 7,
        _ => 8,
    }
}

/// Charges the time between activation rows to the stage of the later row.
struct StageClock {
    last: Instant,
    spent: [Duration; STAGES.len()],
}

impl Observer for StageClock {
    #[inline]
    fn row(&mut self, tap: Tap, _index: usize, _values: &[f32]) {
        let now = Instant::now();
        if let Some(s) = self.spent.get_mut(stage(tap)) {
            *s += now - self.last;
        }
        self.last = now;
    }
}

fn main() {
    let mut c = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let all = common::scenes();
    let pick = ["av1_0", "synth_0", "tiled_x4"];
    let scenes: Vec<(String, common::Insts)> =
        all.iter().filter(|(n, _)| pick.contains(&n.as_str())).map(|(n, s)| (n.clone(), common::insts(s))).collect();
    let mut engine = common::ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core: Box<tpcn::Scene> = Box::default();
    let models = common::models();
    let cfg = *tpcn::Model::from_bytes(&models[0].1).expect("model").config();

    // ---- stages with their own public function ----
    let mut pos = vec![[0.0f32; 2]; 8192];
    let mut feat = vec![[0.0f32; 64]; 8192];
    let mut ins = vec![0u32; 8192];
    let mut kt = vec![0u8; 8192];
    let mut inst = vec![Instance::EMPTY; 1024];
    let mut grid: Box<Grid<8192>> = Box::default();
    let mut table: Box<CellTable<8192>> = Box::default();
    let mut slot = vec![0u32; 8192];
    let mut count = vec![0u32; 8192];
    let mut vmean = vec![[0.0f32; 64]; 8192];
    let mut g = c.benchmark_group("stage");
    for (name, scene) in &scenes {
        common::fill(scene, &mut core);
        let target = core.validate().expect("scene");
        let run_pre =
            |pos: &mut [[f32; 2]], feat: &mut [[f32; 64]], ins: &mut [u32], kt: &mut [u8], inst: &mut [Instance]| {
                preprocess::run(&core, target, cfg.crop, Points { pos, ins, kt, inst }, |i, f| {
                    if let Some(row) = feat.get_mut(i) {
                        row[..8].copy_from_slice(f);
                    }
                })
                .expect("preprocess")
                .1
            };
        let n = run_pre(&mut pos, &mut feat, &mut ins, &mut kt, &mut inst).points;
        g.bench_function(BenchmarkId::new("preprocess", name), |b| {
            b.iter(|| run_pre(&mut pos, &mut feat, &mut ins, &mut kt, &mut inst).points)
        });
        let p = &pos[..n];
        for (blk, &r) in cfg.radii.iter().enumerate() {
            g.bench_function(BenchmarkId::new(format!("ball_query/r{r}"), name), |b| {
                b.iter(|| {
                    grid.build(p, r).expect("grid");
                    let mut nb: Neighbours<32> = Neighbours::new();
                    let mut kept = 0;
                    for i in 0..n {
                        grid.query(p, i, cfg.nsample, &mut nb);
                        kept += nb.as_slice().len();
                    }
                    kept
                })
            });
            let s = cfg.voxel_sizes[blk];
            if blk == 0 {
                g.bench_function(BenchmarkId::new(format!("voxel_hash/s{s}"), name), |b| {
                    b.iter(|| {
                        table.clear();
                        for (o, q) in slot.iter_mut().zip(p) {
                            *o = table.insert(tpcn::voxel_hash::voxel_of(*q, s).0).expect("voxel table");
                        }
                        let nv = table.len();
                        tpcn::scatter::scatter_mean(&feat[..n], &slot[..n], 8, nv, &mut vmean, &mut count);
                        nv
                    })
                });
            }
        }
    }
    g.finish();

    // ---- network stages, timed inside forecasts ----
    for (label, bytes) in &models {
        if label == "f16" {
            continue; // the f16 kernel differs from f32 only in decoding; see predict
        }
        let model = tpcn::Model::from_bytes(bytes).expect("model");
        let mut g = c.benchmark_group(format!("stage/{label}"));
        for (name, scene) in &scenes {
            common::fill(scene, &mut core);
            for (si, st) in STAGES.iter().enumerate() {
                g.bench_function(BenchmarkId::new(*st, name), |b| {
                    b.iter_custom(|iters| {
                        let mut total = Duration::ZERO;
                        for _ in 0..iters {
                            let mut clock = StageClock { last: Instant::now(), spent: [Duration::ZERO; STAGES.len()] };
                            let p = engine.predict_observed(&model, &core, &mut clock).expect("forecast");
                            criterion::black_box(p.agents.len());
                            total += clock.spent[si];
                        }
                        total
                    })
                });
            }
        }
        g.finish();
    }
    c.final_summary();
}
