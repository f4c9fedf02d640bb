//! `tpcn-tools bench`: latency, throughput, multiply-accumulates and memory of the core engine on a dataset
//! (docs/PERFORMANCE.md).
//!
//! Each scene is timed from copying it into the core's `Scene` to the end of `Engine::predict` (preprocessing,
//! network, head, world coordinates); converting the dataset's scenes into core points happens before. With
//! `--threads N`, N threads each own an engine and a scene buffer on their own stack (a thread spawned with a stack
//! large enough for both: no heap, no `unsafe`) and take scenes from a shared counter.
//!
//! `--tile K` (1..=8) makes larger scenes: every lane and agent is copied under the first K of the 8 symmetries of
//! the square around the target's frame (identity, rotations by 90, 180, 270 degrees, the mirror images). The crop
//! square is symmetric under all of them, so a K-times tiled scene has K times the points of the original, less
//! K - 1 copies of the target's points (the target is not copied); rounding may move a point on the crop border.
//!
//! `--kernel` picks the int8 kernel (`native`, the default: the best this CPU runs, as `Engine::predict`; or
//! `avx2`, `sse2`, `portable`), so that the instruction sets can be compared in one build; the report names the one
//! that ran.

use std::collections::HashSet;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use tpcn::config::BLOCKS;
use tpcn::kernels::{Isa, Native};
use tpcn::output::Macs;
use tpcn::preprocess::Frame;

use crate::dataset::{self, Dataset, Instance, Kind, Scene};
use crate::error::flat;
use crate::eval;
use crate::import::av1::Split;

/// Arguments of `tpcn-tools bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model file (`.tpcn`, from `tpcn-tools convert`).
    #[arg(long)]
    pub model: PathBuf,
    /// A dataset file (`.tpcnd`) or a directory of Argoverse 1 `<n>.csv` files.
    #[arg(long)]
    pub data: PathBuf,
    /// For a CSV directory: which files (train = all but the last 500, val = the last 500).
    #[arg(long, value_enum, default_value_t = Split::All)]
    pub split: Split,
    /// Only scenes with at least this many points inside the crop (before tiling; counted in f64, so a point on
    /// the border may count differently from the engine).
    #[arg(long, default_value_t = 0)]
    pub min_points: usize,
    /// Only scenes with at most this many points inside the crop (before tiling).
    #[arg(long, default_value_t = usize::MAX)]
    pub max_points: usize,
    /// Only the first N scenes (after the point filter; 0 = all).
    #[arg(long, default_value_t = 0)]
    pub limit: usize,
    /// Threads, one engine each.
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Timed passes over the scenes.
    #[arg(long, default_value_t = 1)]
    pub passes: usize,
    /// Untimed forecasts per thread before the timed ones (the first scenes, cycled).
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    /// Copies of every lane and agent (1..=8), under the symmetries of the crop square (module docs).
    #[arg(long, default_value_t = 1)]
    pub tile: usize,
    /// Write the benchmarked (tiled) scenes to this dataset file, e.g. for `tools/reference/bench.py`.
    #[arg(long)]
    pub save_scenes: Option<PathBuf>,
    /// Latency clock: `wall` (elapsed time) or `cpu` (the thread's CPU time: excludes the time other processes
    /// hold the core, for a shared machine; throughput stays wall-clock).
    #[arg(long, value_enum, default_value_t = Clock::Wall)]
    pub clock: Clock,
    /// Print exactly one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// The int8 kernel: `native` (the best this CPU runs: what `Engine::predict` uses), or one instruction set.
    #[arg(long, value_enum, default_value_t = KernelArg::Native)]
    pub kernel: KernelArg,
}

/// The int8 kernel a bench runs (`tpcn::kernels`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelArg {
    /// `tpcn::kernels::Native`: the best this CPU runs.
    Native,
    /// x86-64 AVX2 (refused on a CPU without it).
    Avx2,
    /// x86-64 SSE2.
    Sse2,
    /// The portable loops.
    Portable,
}

impl KernelArg {
    /// The instruction set this choice runs on this CPU, or an error where it cannot run here.
    pub fn isa(self) -> Result<Isa> {
        match self {
            KernelArg::Native => Ok(Native::isa()),
            KernelArg::Portable => Ok(Isa::Portable),
            #[cfg(target_arch = "x86_64")]
            KernelArg::Sse2 => Ok(Isa::Sse2),
            #[cfg(target_arch = "x86_64")]
            KernelArg::Avx2 if tpcn::kernels::avx2_available() => Ok(Isa::Avx2),
            _ => bail!("the {self:?} kernel does not run on this CPU"),
        }
    }
}

/// The clock latencies are measured with.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Clock {
    /// Elapsed (monotonic) time.
    Wall,
    /// CPU time of the forecasting thread.
    Cpu,
}

/// A start time on `clock`.
enum Stamp {
    Wall(Instant),
    Cpu(cpu_time::ThreadTime),
}

impl Stamp {
    fn now(clock: Clock) -> Stamp {
        match clock {
            Clock::Wall => Stamp::Wall(Instant::now()),
            Clock::Cpu => Stamp::Cpu(cpu_time::ThreadTime::now()),
        }
    }
    fn elapsed_ns(&self) -> u64 {
        match self {
            Stamp::Wall(t) => t.elapsed().as_nanos() as u64,
            Stamp::Cpu(t) => t.elapsed().as_nanos() as u64,
        }
    }
}

/// The 8 symmetries of the square, as local-frame maps `(x, y) -> (a x + b y, c x + d y)`.
const SYMMETRIES: [[f32; 4]; 8] = [
    [1.0, 0.0, 0.0, 1.0],
    [0.0, -1.0, 1.0, 0.0],
    [-1.0, 0.0, 0.0, -1.0],
    [0.0, 1.0, -1.0, 0.0],
    [1.0, 0.0, 0.0, -1.0],
    [-1.0, 0.0, 0.0, 1.0],
    [0.0, 1.0, 1.0, 0.0],
    [0.0, -1.0, -1.0, 0.0],
];

/// Track ids of copy `k` are `track + k * TILE_TRACK_STEP`.
pub const TILE_TRACK_STEP: i64 = 1 << 40;

/// The target's frame of `scene` (MODEL.md 2.1-2.3, the core's rule).
fn frame_of(scene: &Scene) -> Result<Frame> {
    scene.frame().ok_or_else(|| anyhow!("scene {}: no single target", scene.id))
}

/// Local coordinates of `p` in frame `f`, as the core computes them ([`Frame::to_local`]).
fn local(f: &Frame, p: &dataset::Point) -> (f64, f64) {
    let [x, y] = f.to_local(p.xy());
    (f64::from(x), f64::from(y))
}

/// Observed points of `scene` inside the crop square of half side `crop`, in the core's f32 local coordinates.
pub fn points_in_crop(scene: &Scene, crop: f64) -> Result<usize> {
    let f = frame_of(scene)?;
    let inside = |p: &dataset::Point| {
        let (x, y) = local(&f, p);
        x.abs() <= crop && y.abs() <= crop
    };
    Ok(scene.instances.iter().flat_map(|i| &i.points).filter(|p| inside(p)).count())
}

/// `scene` with every lane and agent copied under the first `k` symmetries of the crop square around the target's
/// frame (module docs); the target stays once. Copy `k` of track `t` gets track `t + k * TILE_TRACK_STEP`.
/// For `k > 1` an instance none of whose points lies within 1 m of the crop square (half side `crop`) is left out
/// (it adds no point to the network, only scene capacity); `k = 1` returns the scene unchanged.
pub fn tile(scene: &Scene, k: usize, crop: f64) -> Result<Scene> {
    if !(1..=SYMMETRIES.len()).contains(&k) {
        bail!("--tile {k}: must be in 1..=8");
    }
    if k == 1 {
        return Ok(scene.clone());
    }
    let f = frame_of(scene)?;
    let near = |i: &Instance| {
        i.points.iter().any(|p| {
            let (x, y) = local(&f, p);
            x.abs() <= crop + 1.0 && y.abs() <= crop + 1.0
        })
    };
    let map = |g: &[f32; 4], p: &dataset::Point| {
        let [lx, ly] = f.to_local(p.xy());
        let [x, y] = f.to_world([g[0] * lx + g[1] * ly, g[2] * lx + g[3] * ly]);
        dataset::Point { x, y, frame: p.frame }
    };
    let mut out = Scene { id: scene.id, name: scene.name.clone(), instances: Vec::new() };
    for (copy, g) in SYMMETRIES.iter().enumerate().take(k) {
        for inst in &scene.instances {
            if inst.kind == Kind::Target {
                if copy == 0 {
                    out.instances.push(inst.clone());
                }
                continue;
            }
            if !near(inst) {
                continue;
            }
            out.instances.push(Instance {
                kind: inst.kind,
                track: inst.track.wrapping_add(copy as i64 * TILE_TRACK_STEP),
                points: inst.points.iter().map(|p| map(g, p)).collect(),
                future: inst.future.iter().map(|p| map(g, p)).collect(),
            });
        }
    }
    Ok(out)
}

/// One scene as the core takes it.
type CoreScene = Vec<(tpcn::Kind, i64, Vec<tpcn::Point>)>;

/// Active (voxel, neighbour voxel) pairs of the submanifold conv, the voxel itself included, per block: the voxels
/// of the points the engine used (`positions`, [`tpcn::Engine::points`]) under each block's voxel size.
pub fn conv_pairs(positions: &[[f32; 2]], cfg: &tpcn::Config) -> [usize; BLOCKS] {
    let mut out = [0; BLOCKS];
    for (o, &s) in out.iter_mut().zip(&cfg.voxel_sizes) {
        let keys: HashSet<[i32; 2]> = positions.iter().map(|&p| tpcn::voxel_hash::voxel_of(p, s).0).collect();
        *o = keys
            .iter()
            .map(|k| {
                tpcn::voxel_hash::CONV_OFFSETS
                    .iter()
                    .filter(|d| keys.contains(&[k[0].wrapping_add(d[0]), k[1].wrapping_add(d[1])]))
                    .count()
            })
            .sum();
    }
    out
}

/// What the first timed forecast of each scene reports (the same on every pass and thread).
#[derive(Clone, Copy, Debug, Default)]
pub struct SceneStats {
    /// Points after the crop.
    pub points: usize,
    /// Most voxels in one block.
    pub voxels: usize,
    /// Surviving instances.
    pub instances: usize,
    /// Forecast agents.
    pub agents: usize,
    /// Multiply-accumulates ([`tpcn::Counters::macs`]).
    pub macs: Macs,
}

/// Results of a benchmark run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Report {
    /// Model file.
    pub model: String,
    /// Data file or directory.
    pub data: String,
    /// Weight storage of the model (`f32`, `f16`, ...).
    pub precision: String,
    /// Threads (one engine each).
    pub threads: usize,
    /// Scenes per pass.
    pub scenes: usize,
    /// Timed passes.
    pub passes: usize,
    /// Tiling factor.
    pub tile: usize,
    /// Latency clock.
    pub clock: Clock,
    /// The int8 kernel's instruction set (`avx2`, `sse2`, `portable`; float models use the portable f32 product).
    pub kernel: &'static str,
    /// Latency percentiles over every timed forecast, ms (nearest rank).
    pub p50_ms: f64,
    /// 90th percentile, ms.
    pub p90_ms: f64,
    /// 99th percentile, ms.
    pub p99_ms: f64,
    /// Slowest forecast, ms.
    pub max_ms: f64,
    /// Mean latency, ms.
    pub mean_ms: f64,
    /// Timed forecasts per second of wall time (all threads).
    pub scenes_per_s: f64,
    /// Points after the crop per second of wall time.
    pub points_per_s: f64,
    /// Mean points after the crop per scene.
    pub points_per_scene: f64,
    /// Most points after the crop in one scene.
    pub max_points: usize,
    /// Most voxels in one block of one scene.
    pub max_voxels: usize,
    /// Most surviving instances in one scene.
    pub max_instances: usize,
    /// Most forecast agents in one scene.
    pub max_agents: usize,
    /// Mean multiply-accumulates per scene ([`tpcn::Counters::macs`]).
    pub macs_per_scene: f64,
    /// Mean multiply-accumulates per scene by stage.
    pub macs_by_stage: MacsMean,
    /// Network MACs per second of one thread's forecast time (total MACs / summed latency).
    pub macs_per_s: f64,
    /// `Engine::MEMORY_BYTES` of the engine used (default capacities).
    pub engine_bytes: usize,
    /// `Int8Engine::MEMORY_BYTES` at its default capacities (int8 buffers only; runs int8 models, bit-identical
    /// to [`tpcn::Engine`]): the engine an int8-only deployment needs.
    pub int8_engine_bytes: usize,
    /// Bytes of the core `Scene` buffer.
    pub scene_bytes: usize,
    /// The engine memory of each engine kind of the C ABI (`tpcn_engine_size_of`, this host: engine, scene and
    /// model views): what a C program provides to `tpcn_engine_init_kind`.
    pub c_engine_bytes: Vec<CEngineBytes>,
    /// Bytes of the model blob.
    pub model_bytes: usize,
}

/// One engine kind of the C ABI and its memory.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CEngineBytes {
    /// The C name (`TPCN_ENGINE_INT8_SMALL`).
    pub kind: String,
    /// `tpcn_engine_size_of(kind)`.
    pub bytes: usize,
    /// Whether it runs the benchmarked model (`tpcn_model_check_kind`).
    pub runs_model: bool,
}

/// The C ABI's engine kinds, their memory and whether they run `model_bytes`.
fn c_engine_bytes(model_bytes: &[u8]) -> Vec<CEngineBytes> {
    crate::inspect::c_engines(model_bytes)
        .into_iter()
        .map(|e| CEngineBytes { kind: e.kind, bytes: e.memory_bytes, runs_model: e.refuses.is_none() })
        .collect()
}

/// Mean MACs per scene by stage.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct MacsMean {
    /// Point branch.
    pub point: f64,
    /// Voxel 1x1 layers.
    pub voxel: f64,
    /// Submanifold conv.
    pub conv: f64,
    /// Voxel -> point and fusion.
    pub to_point: f64,
    /// Multi-interval learning.
    pub mil: f64,
    /// Temporal output.
    pub out: f64,
    /// Head.
    pub head: f64,
}

/// Nearest-rank percentile of sorted values.
fn percentile(sorted: &[u64], q: f64) -> u64 {
    let n = sorted.len();
    if n == 0 {
        return 0;
    }
    let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
    sorted.get(rank - 1).copied().unwrap_or(0)
}

/// The engine of every bench thread: default capacities (docs/ENGINE.md).
type DefaultEngine = tpcn::Engine;

/// The int8-only engine at its default capacities (reported, not run).
type DefaultInt8Engine = tpcn::Int8Engine;

/// Bytes of stack a bench thread gets: the engine, the scene buffer and room for the forecast itself.
const STACK_BYTES: usize = DefaultEngine::MEMORY_BYTES + std::mem::size_of::<tpcn::Scene>() + (16 << 20);

/// `engine.predict` with the kernel of `isa` (which must run on this CPU: [`KernelArg::isa`]; else `Native`).
fn predict<'e>(
    engine: &'e mut DefaultEngine,
    isa: Isa,
    model: &tpcn::Model<'_>,
    scene: &tpcn::Scene,
) -> Result<tpcn::Prediction<'e>, tpcn::Error> {
    use tpcn::kernels::Portable;
    let obs = &mut tpcn::NoObserver;
    match isa {
        Isa::Portable => engine.predict_with(&Portable, model, scene, obs),
        #[cfg(target_arch = "x86_64")]
        Isa::Sse2 => engine.predict_with(&tpcn::kernels::Sse2, model, scene, obs),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => match tpcn::kernels::Avx2::new() {
            Some(k) => engine.predict_with(&k, model, scene, obs),
            None => engine.predict_with(&Native, model, scene, obs),
        },
        #[allow(unreachable_patterns)]
        _ => engine.predict_with(&Native, model, scene, obs),
    }
}

/// Runs the benchmark on `scenes` (already tiled): every thread forecasts `warmup` scenes untimed, then the threads
/// share `passes` timed passes over the scenes. `progress` is called after each timed forecast. Returns the
/// latencies (ns, unsorted), the wall time of the whole run (s) and the figures of each scene.
#[allow(clippy::too_many_arguments)] // the bench's knobs, each a plain value
pub fn measure(
    model_bytes: &[u8],
    scenes: &[Scene],
    threads: usize,
    passes: usize,
    warmup: usize,
    clock: Clock,
    isa: Isa,
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<u64>, f64, Vec<SceneStats>)> {
    if threads == 0 || passes == 0 {
        bail!("--threads and --passes must be at least 1");
    }
    if scenes.is_empty() {
        bail!("no scene to benchmark");
    }
    let model = tpcn::Model::from_bytes(model_bytes).map_err(|e| anyhow!("{e}"))?;
    let cfg = *model.config();
    let core: Vec<CoreScene> = scenes.iter().map(|s| s.core_instances().collect()).collect();
    let jobs = scenes.len() * passes;
    let next = AtomicUsize::new(0);
    let stats: Mutex<Vec<Option<SceneStats>>> = Mutex::new(vec![None; scenes.len()]);
    let start = Instant::now();
    let per_thread: Vec<Result<Vec<u64>>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                std::thread::Builder::new().stack_size(STACK_BYTES).spawn_scoped(s, || -> Result<Vec<u64>> {
                    let mut engine = DefaultEngine::new();
                    let mut scene: tpcn::Scene = tpcn::Scene::new();
                    engine.check(&model).map_err(|e| anyhow!("the model does not fit the engine: {e}"))?;
                    let mut run = |si: usize, keep: Option<&mut Vec<u64>>| -> Result<()> {
                        let insts = core.get(si).ok_or_else(|| anyhow!("scene {si} out of range"))?;
                        let at = || {
                            let sc = scenes.get(si);
                            format!("scene {si} (id {})", sc.map_or(0, |x| x.id))
                        };
                        let t0 = Stamp::now(clock);
                        scene.clear();
                        for (kind, track, pts) in insts {
                            scene.add(*kind, *track, pts).map_err(|e| anyhow!("{}: {e}", at()))?;
                        }
                        let pred = predict(&mut engine, isa, &model, &scene).map_err(|e| anyhow!("{}: {e}", at()))?;
                        let counters = pred.counters;
                        let ns = t0.elapsed_ns();
                        std::hint::black_box(pred.agents.first().map(|a| a.world[0][29]));
                        if let Some(keep) = keep {
                            keep.push(ns);
                            let mut st = stats.lock().unwrap_or_else(|e| e.into_inner());
                            if let Some(slot @ None) = st.get_mut(si) {
                                let pairs = conv_pairs(engine.points().0, &cfg);
                                *slot = Some(SceneStats {
                                    points: counters.points_used,
                                    voxels: counters.voxels.iter().copied().max().unwrap_or(0),
                                    instances: counters.instances,
                                    agents: counters.agents,
                                    macs: counters.macs(&cfg, &pairs),
                                });
                            }
                        }
                        Ok(())
                    };
                    for w in 0..warmup {
                        run(w % core.len(), None)?;
                    }
                    let mut samples = Vec::new();
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        if j >= jobs {
                            break;
                        }
                        run(j % core.len(), Some(&mut samples))?;
                        progress();
                    }
                    Ok(samples)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| match h {
                Ok(h) => h.join().unwrap_or_else(|_| Err(anyhow!("a bench thread panicked"))),
                Err(e) => Err(anyhow!("cannot start a bench thread: {e}")),
            })
            .collect()
    });
    let wall = start.elapsed().as_secs_f64();
    let mut ns = Vec::with_capacity(jobs);
    for r in per_thread {
        ns.extend(r?);
    }
    let stats = stats.into_inner().unwrap_or_else(|e| e.into_inner());
    let stats = stats.into_iter().map(Option::unwrap_or_default).collect();
    Ok((ns, wall, stats))
}

/// Load the model and the scenes, tile them, run [`measure`] (with a progress bar if `show_bar`), summarise.
pub fn bench(args: &Args, show_bar: bool) -> Result<Report> {
    let model_bytes = std::fs::read(&args.model).with_context(|| args.model.display().to_string())?;
    let model = tpcn::Model::from_bytes(&model_bytes).map_err(|e| anyhow!("{}: {e}", args.model.display()))?;
    let precision = format!("{:?}", model.head.fc1.weight.dtype()).to_lowercase();
    let crop = f64::from(model.config().crop);
    let mut scenes = Vec::new();
    for (i, s) in eval::load(&args.data, args.split)?.scenes.into_iter().enumerate() {
        let n = points_in_crop(&s, crop).map_err(|e| anyhow!("{}: scene {i}: {e}", args.data.display()))?;
        if (args.min_points..=args.max_points).contains(&n) {
            scenes.push(s);
        }
    }
    if args.limit > 0 {
        scenes.truncate(args.limit);
    }
    let scenes = scenes.iter().map(|s| tile(s, args.tile, crop)).collect::<Result<Vec<_>>>()?;
    if let Some(out) = &args.save_scenes {
        let source = format!("tpcn-tools bench --tile {} --data {}", args.tile, file_name(&args.data));
        dataset::write(out, &Dataset { scenes: scenes.clone(), source }).map_err(flat)?;
    }
    let bar = show_bar.then(|| {
        let b = indicatif::ProgressBar::new((scenes.len() * args.passes) as u64);
        if let Ok(style) = indicatif::ProgressStyle::with_template("bench {bar:40} {pos}/{len} forecasts ({eta})") {
            b.set_style(style);
        }
        b
    });
    let tick = || {
        if let Some(b) = &bar {
            b.inc(1);
        }
    };
    let isa = args.kernel.isa()?;
    let measured = measure(&model_bytes, &scenes, args.threads, args.passes, args.warmup, args.clock, isa, &tick);
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    let (mut ns, wall, stats) = measured.map_err(|e| anyhow!("{}: {e}", args.data.display()))?;
    ns.sort_unstable();
    let ms = |v: u64| v as f64 / 1e6;
    let n = stats.len() as f64;
    let mean = |f: &dyn Fn(&SceneStats) -> f64| stats.iter().map(f).sum::<f64>() / n;
    let macs_per_scene = mean(&|s| s.macs.total() as f64);
    let points_per_scene = mean(&|s| s.points as f64);
    let timed = ns.len() as f64;
    let busy_s = ns.iter().sum::<u64>() as f64 / 1e9;
    Ok(Report {
        model: args.model.display().to_string(),
        data: args.data.display().to_string(),
        precision,
        threads: args.threads,
        scenes: scenes.len(),
        passes: args.passes,
        tile: args.tile,
        clock: args.clock,
        kernel: isa.name(),
        p50_ms: ms(percentile(&ns, 0.5)),
        p90_ms: ms(percentile(&ns, 0.9)),
        p99_ms: ms(percentile(&ns, 0.99)),
        max_ms: ms(ns.last().copied().unwrap_or(0)),
        mean_ms: busy_s * 1e3 / timed,
        scenes_per_s: timed / wall,
        points_per_s: points_per_scene * timed / wall,
        points_per_scene,
        max_points: stats.iter().map(|s| s.points).max().unwrap_or(0),
        max_voxels: stats.iter().map(|s| s.voxels).max().unwrap_or(0),
        max_instances: stats.iter().map(|s| s.instances).max().unwrap_or(0),
        max_agents: stats.iter().map(|s| s.agents).max().unwrap_or(0),
        macs_per_scene,
        macs_by_stage: MacsMean {
            point: mean(&|s| s.macs.point as f64),
            voxel: mean(&|s| s.macs.voxel as f64),
            conv: mean(&|s| s.macs.conv as f64),
            to_point: mean(&|s| s.macs.to_point as f64),
            mil: mean(&|s| s.macs.mil as f64),
            out: mean(&|s| s.macs.out as f64),
            head: mean(&|s| s.macs.head as f64),
        },
        macs_per_s: macs_per_scene * timed / busy_s,
        engine_bytes: DefaultEngine::MEMORY_BYTES,
        int8_engine_bytes: DefaultInt8Engine::MEMORY_BYTES,
        scene_bytes: std::mem::size_of::<tpcn::Scene>(),
        c_engine_bytes: c_engine_bytes(&model_bytes),
        model_bytes: model_bytes.len(),
    })
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// Run the subcommand.
pub fn run(args: Args) -> Result<()> {
    let r = bench(&args, !args.json && std::io::stderr().is_terminal())?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!("model       {} ({}, {} bytes)", r.model, r.precision, r.model_bytes);
    println!("data        {} ({} scenes x {} passes, tile {})", r.data, r.scenes, r.passes, r.tile);
    println!("threads     {} (latency clock: {:?})", r.threads, r.clock);
    println!("kernel      {} (int8 tile product)", r.kernel);
    println!(
        "latency     p50 {:.3} ms  p90 {:.3} ms  p99 {:.3} ms  max {:.3} ms  mean {:.3} ms",
        r.p50_ms, r.p90_ms, r.p99_ms, r.max_ms, r.mean_ms
    );
    println!("throughput  {:.1} scenes/s  {:.0} points/s", r.scenes_per_s, r.points_per_s);
    println!("points      {:.1} per scene (max {}), max voxels {}", r.points_per_scene, r.max_points, r.max_voxels);
    let m = &r.macs_by_stage;
    println!(
        "MACs        {:.3} M per scene (point {:.3}, voxel {:.3}, conv {:.3}, to_point+fuse {:.3}, mil {:.3}, out {:.3}, head {:.3}); {:.2} GMAC/s per thread",
        r.macs_per_scene / 1e6,
        m.point / 1e6,
        m.voxel / 1e6,
        m.conv / 1e6,
        m.to_point / 1e6,
        m.mil / 1e6,
        m.out / 1e6,
        m.head / 1e6,
        r.macs_per_s / 1e9
    );
    println!(
        "memory      engine {} bytes ({:.2} MiB; Int8Engine {} bytes, {:.2} MiB), scene buffer {} bytes, model blob {} bytes",
        r.engine_bytes,
        r.engine_bytes as f64 / (1u64 << 20) as f64,
        r.int8_engine_bytes,
        r.int8_engine_bytes as f64 / (1u64 << 20) as f64,
        r.scene_bytes,
        r.model_bytes
    );
    let kinds: Vec<String> = r
        .c_engine_bytes
        .iter()
        .map(|e| {
            let runs = if e.runs_model { "" } else { ", not this model" };
            format!("{} {} bytes ({:.2} MiB{runs})", e.kind, e.bytes, e.bytes as f64 / (1u64 << 20) as f64)
        })
        .collect();
    println!("C engines   {} (tpcn_engine_size_of: engine, scene, model views)", kinds.join("; "));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(x: f64, y: f64, frame: i32) -> dataset::Point {
        dataset::Point { x, y, frame }
    }

    #[test]
    fn percentiles_nearest_rank() {
        let v: Vec<u64> = (1..=100).collect();
        assert_eq!(percentile(&v, 0.5), 50);
        assert_eq!(percentile(&v, 0.99), 99);
        assert_eq!(percentile(&v, 1.0), 100);
        assert_eq!(percentile(&[7], 0.9), 7);
        assert_eq!(percentile(&[], 0.5), 0);
    }

    #[test]
    fn tiling_copies_under_square_symmetries() {
        // target heading +x from (10, 20): local frame = world frame shifted by (10, 20)
        let target = Instance {
            kind: Kind::Target,
            track: 1,
            points: vec![pt(9.0, 20.0, 18), pt(10.0, 20.0, 19)],
            future: vec![],
        };
        let lane = Instance { kind: Kind::Lane, track: 2, points: vec![pt(13.0, 21.0, 0)], future: vec![] };
        let s = Scene { id: 5, name: String::new(), instances: vec![target.clone(), lane] };
        let t = tile(&s, 4, 48.0).unwrap();
        assert_eq!(t.instances.len(), 5);
        assert_eq!(t.instances[0], target);
        // local (3, 1) under identity, rotation by 90, 180, 270 degrees: (3, 1), (-1, 3), (-3, -1), (1, -3)
        let got: Vec<(f64, f64, i64)> =
            t.instances[1..].iter().map(|i| (i.points[0].x - 10.0, i.points[0].y - 20.0, i.track)).collect();
        let want = [(3.0, 1.0, 2), (-1.0, 3.0, 2 + TILE_TRACK_STEP), (-3.0, -1.0, 2 + 2 * TILE_TRACK_STEP)];
        for (g, w) in got.iter().zip(want.iter().chain([(1.0, -3.0, 2 + 3 * TILE_TRACK_STEP)].iter())) {
            assert!((g.0 - w.0).abs() < 1e-12 && (g.1 - w.1).abs() < 1e-12 && g.2 == w.2, "{g:?} vs {w:?}");
        }
        // mirror images: (3, -1), (-3, 1), (1, 3), (-1, -3)
        let t8 = tile(&s, 8, 48.0).unwrap();
        let mirrored: Vec<(f64, f64)> =
            t8.instances[5..].iter().map(|i| (i.points[0].x - 10.0, i.points[0].y - 20.0)).collect();
        for (g, w) in mirrored.iter().zip([(3.0, -1.0), (-3.0, 1.0), (1.0, 3.0), (-1.0, -3.0)]) {
            assert!((g.0 - w.0).abs() < 1e-12 && (g.1 - w.1).abs() < 1e-12, "{g:?} vs {w:?}");
        }
        assert!(tile(&s, 0, 48.0).is_err() && tile(&s, 9, 48.0).is_err());
        assert_eq!(tile(&s, 1, 48.0).unwrap(), s);
        // a lane 2 m outside the crop is left out of a tiled scene; points_in_crop counts the target and the lane
        let mut far = s.clone();
        far.instances.push(Instance { kind: Kind::Lane, track: 3, points: vec![pt(60.0, 20.0, 0)], future: vec![] });
        assert_eq!(tile(&far, 2, 48.0).unwrap().instances.len(), 3);
        assert_eq!(points_in_crop(&far, 48.0).unwrap(), 3);
    }

    #[test]
    fn conv_pairs_count_neighbours() {
        // voxel size 1 (every block): voxels (0, 0), (1, 0), (1, 1), (5, 5)
        // pairs: (0,0): itself, (1,0), (1,1) = 3; (1,0): 3; (1,1): 3; (5,5): 1 -> 10
        // block 3 has voxel size 10: one voxel, 1 pair
        let cfg = tpcn::Config { voxel_sizes: [1.0, 1.0, 1.0, 10.0], ..tpcn::Config::default() };
        let pos = [[0.5, 0.5], [1.5, 0.2], [1.2, 1.7], [5.5, 5.5], [0.1, 0.9]];
        assert_eq!(conv_pairs(&pos, &cfg), [10, 10, 10, 1]);
    }
}
