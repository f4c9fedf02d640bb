//! The core's cell table (`tpcn::voxel_hash::CellTable`) against `heapless::FnvIndexMap` on the voxel keys of real
//! scenes (docs/PERFORMANCE.md, "Hash table: why not heapless"). `cargo bench -p tpcn-benches --bench voxel_hash`.
//!
//! Keys: every preprocessed point's voxel at block 0's voxel size (`tpcn::voxel_hash::voxel_of`), as
//! `Geometry::plan` computes them. Per scene and table:
//! - `insert`: clear, then insert-or-get every point's key (the slot of each point; `Geometry::plan`);
//! - `get`: the slot of every point's key in the filled table (all hits);
//! - `neighbours`: for every voxel, its 9 conv neighbour keys (`tpcn::voxel_hash::CONV_OFFSETS`; hits and misses), as
//!   the submanifold conv's neighbour lookup does.
//!
//! Tables at the engines' voxel capacities (`Int8Engine` 4096, `Engine` 8192) and `FnvIndexMap` at 16384 (as many
//! probe slots as `CellTable<8192>`, which keeps two per entry). The sizes (`size_of`) are printed first.

mod common;

use std::hint::black_box;
use std::mem::size_of;
use std::time::Duration;

use criterion::{BenchmarkGroup, BenchmarkId, Criterion};
use heapless::{Entry, FnvIndexMap};
use tpcn::preprocess::{self, Instance, Points};
use tpcn::voxel_hash::{voxel_of, CellTable, CONV_OFFSETS};

/// What the bench needs of a cell -> slot table (slots numbered in order of first insertion).
trait Table {
    fn clear(&mut self);
    fn insert(&mut self, k: [i32; 2]) -> Option<u32>;
    fn get(&self, k: [i32; 2]) -> Option<u32>;
    fn len(&self) -> usize;
    /// Calls `f` with each key in slot order.
    fn each_key(&self, f: impl FnMut([i32; 2]));
}

impl<const N: usize> Table for CellTable<N> {
    fn clear(&mut self) {
        CellTable::clear(self)
    }
    #[inline]
    fn insert(&mut self, k: [i32; 2]) -> Option<u32> {
        CellTable::insert(self, k).ok()
    }
    #[inline]
    fn get(&self, k: [i32; 2]) -> Option<u32> {
        CellTable::get(self, k)
    }
    fn len(&self) -> usize {
        CellTable::len(self)
    }
    fn each_key(&self, mut f: impl FnMut([i32; 2])) {
        for e in 0..self.len() as u32 {
            if let Some(k) = self.key(e) {
                f(k)
            }
        }
    }
}

type Heap<const N: usize> = FnvIndexMap<[i32; 2], u32, N>;

impl<const N: usize> Table for Heap<N> {
    fn clear(&mut self) {
        FnvIndexMap::clear(self)
    }
    #[inline]
    fn insert(&mut self, k: [i32; 2]) -> Option<u32> {
        let next = FnvIndexMap::len(self) as u32;
        match self.entry(k) {
            Entry::Occupied(o) => Some(*o.get()),
            Entry::Vacant(v) => v.insert(next).ok().map(|s| *s),
        }
    }
    #[inline]
    fn get(&self, k: [i32; 2]) -> Option<u32> {
        FnvIndexMap::get(self, &k).copied()
    }
    fn len(&self) -> usize {
        FnvIndexMap::len(self)
    }
    fn each_key(&self, mut f: impl FnMut([i32; 2])) {
        for k in self.keys() {
            f(*k)
        }
    }
}

fn fill<T: Table>(t: &mut T, keys: &[[i32; 2]], slots: &mut [u32]) -> usize {
    t.clear();
    for (o, k) in slots.iter_mut().zip(keys) {
        *o = t.insert(*k).expect("table full");
    }
    t.len()
}

fn neighbours<T: Table>(t: &T) -> u64 {
    let mut hits = 0u64;
    t.each_key(|k| {
        for o in CONV_OFFSETS {
            if let Some(s) = t.get([k[0].wrapping_add(o[0]), k[1].wrapping_add(o[1])]) {
                hits += 1 + u64::from(s & 1);
            }
        }
    });
    hits
}

/// Benches one table on one scene's keys; `reference` is the core's slot of each key (checked first).
fn bench<T: Table>(
    g: &mut BenchmarkGroup<'_, criterion::measurement::WallTime>,
    label: &str,
    scene: &str,
    t: &mut T,
    keys: &[[i32; 2]],
    reference: &[u32],
) {
    let mut slots = vec![0u32; keys.len()];
    fill(t, keys, &mut slots);
    assert_eq!(slots, reference, "{label}: slots differ from the core's table");
    g.bench_function(BenchmarkId::new(format!("insert/{label}"), scene), |b| {
        b.iter(|| fill(black_box(&mut *t), black_box(keys), &mut slots))
    });
    fill(t, keys, &mut slots);
    g.bench_function(BenchmarkId::new(format!("get/{label}"), scene), |b| {
        b.iter(|| keys.iter().map(|k| u64::from(t.get(black_box(*k)).unwrap_or(0))).sum::<u64>())
    });
    g.bench_function(BenchmarkId::new(format!("neighbours/{label}"), scene), |b| b.iter(|| neighbours(black_box(&*t))));
}

fn main() {
    println!("size_of (bytes):");
    println!("  CellTable<4096>              {:>8}", size_of::<CellTable<4096>>());
    println!("  FnvIndexMap<[i32;2],u32,4096>  {:>8}", size_of::<Heap<4096>>());
    println!("  CellTable<8192>              {:>8}", size_of::<CellTable<8192>>());
    println!("  FnvIndexMap<[i32;2],u32,8192>  {:>8}", size_of::<Heap<8192>>());
    println!("  FnvIndexMap<[i32;2],u32,16384> {:>8}", size_of::<Heap<16384>>());

    let mut c = Criterion::default()
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    let all = common::scenes();
    let pick = ["av1_0", "synth_0", "tiled_x4"];
    let models = common::models();
    let cfg = *tpcn::Model::from_bytes(&models[0].1).expect("model").config();
    let s = cfg.voxel_sizes[0];
    let mut core: Box<tpcn::Scene> = Box::default();
    let mut pos = vec![[0.0f32; 2]; 8192];
    let mut ins = vec![0u32; 8192];
    let mut kt = vec![0u8; 8192];
    let mut inst = vec![Instance::EMPTY; 1024];

    let mut core4: Box<CellTable<4096>> = Box::default();
    let mut core8: Box<CellTable<8192>> = Box::default();
    let mut heap4: Box<Heap<4096>> = Box::default();
    let mut heap8: Box<Heap<8192>> = Box::default();
    let mut heap16: Box<Heap<16384>> = Box::default();
    let mut g = c.benchmark_group("voxel_hash");
    for (name, scene) in all.iter().filter(|(n, _)| pick.contains(&n.as_str())) {
        common::fill(&common::insts(scene), &mut core);
        let target = core.validate().expect("scene");
        let n = preprocess::run(
            &core,
            target,
            cfg.crop,
            Points { pos: &mut pos, ins: &mut ins, kt: &mut kt, inst: &mut inst },
            |_, _| {},
        )
        .expect("preprocess")
        .1
        .points;
        let keys: Vec<[i32; 2]> = pos[..n].iter().map(|p| voxel_of(*p, s).0).collect();
        let mut reference = vec![0u32; n];
        let nv = fill(&mut *core8, &keys, &mut reference);
        let mut hits = 0;
        core8.each_key(|k| {
            hits += CONV_OFFSETS.iter().filter(|o| core8.get([k[0] + o[0], k[1] + o[1]]).is_some()).count()
        });
        println!("{name}: {n} points, {nv} voxels of {s} m, {hits} of {} conv neighbour lookups hit", 9 * nv);
        if nv <= 4096 {
            bench(&mut g, "core_4096", name, &mut *core4, &keys, &reference);
            bench(&mut g, "heapless_4096", name, &mut *heap4, &keys, &reference);
        }
        bench(&mut g, "core_8192", name, &mut *core8, &keys, &reference);
        bench(&mut g, "heapless_8192", name, &mut *heap8, &keys, &reference);
        bench(&mut g, "heapless_16384", name, &mut *heap16, &keys, &reference);
    }
    g.finish();
    c.final_summary();
}
