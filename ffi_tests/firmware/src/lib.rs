//! What the bare-metal firmware and the hosted checker share (docs/EMBEDDED.md): the scene dump reader, the
//! capacity-filling scene, the output hash and report, and the stack probe.
//!
//! Both programs call [`run`] with their engine and scene (static memory), the model blob and the scene dump, and
//! print the same report, so a target's output is compared with the host's by text: identical `scene`, `target`
//! and `total` lines mean bit-identical outputs, and the `val` lines (every output as f32/f64 bit patterns) let
//! `compare.py` apply a tolerance where they are not.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use core::fmt::{self, Write};

use tpcn::config::HORIZON;
#[cfg(feature = "float")]
use tpcn::Engine;
use tpcn::{Kind, Model, Point, Prediction, Scene, SceneError};

pub mod kernel_check;
pub mod probe;

/// The capacities of a build: `Engine<P, I, V, A, NS, W, H>` (or `Int8Engine<..>`) and `Scene<SP, SI>`.
///
/// Four configurations: the engine is [`tpcn::Int8Engine`] (int8 buffers, int8 models only) unless feature
/// `float` selects [`tpcn::Engine`] (f32 buffers, every precision); feature `small` selects the microcontroller
/// capacities instead of the Argoverse defaults of that engine (docs/EMBEDDED.md, "Configurations").
pub mod caps {
    #[cfg(all(feature = "small", not(feature = "float")))]
    mod values {
        pub const NAME: &str = "int8-small";
        /// 8-bit activation words (8-bit models: `models/default-a8.tpcn`), half the activation memory.
        pub type Word = u8;
        pub const P: usize = 1024;
        pub const I: usize = 128;
        pub const V: usize = 1024;
        pub const A: usize = 16;
        pub const SP: usize = 2048;
        pub const SI: usize = 128;
    }
    #[cfg(all(not(feature = "small"), not(feature = "float")))]
    mod values {
        pub const NAME: &str = "int8-default";
        /// 16-bit activation words (8- and 12-bit models).
        pub type Word = u16;
        pub const P: usize = tpcn::engine::DEFAULT_POINTS;
        pub const I: usize = tpcn::engine::DEFAULT_INSTANCES;
        pub const V: usize = tpcn::quant::engine::INT8_DEFAULT_VOXELS;
        pub const A: usize = tpcn::quant::engine::INT8_DEFAULT_AGENTS;
        pub const SP: usize = tpcn::engine::DEFAULT_POINTS;
        pub const SI: usize = tpcn::engine::DEFAULT_INSTANCES;
    }
    #[cfg(all(feature = "small", feature = "float"))]
    mod values {
        pub const NAME: &str = "float-small";
        pub const P: usize = 512;
        pub const I: usize = 64;
        pub const V: usize = 512;
        pub const A: usize = 16;
        pub const SP: usize = 1024;
        pub const SI: usize = 128;
    }
    #[cfg(all(not(feature = "small"), feature = "float"))]
    mod values {
        pub const NAME: &str = "float-default";
        pub const P: usize = tpcn::engine::DEFAULT_POINTS;
        pub const I: usize = tpcn::engine::DEFAULT_INSTANCES;
        pub const V: usize = tpcn::engine::DEFAULT_VOXELS;
        pub const A: usize = tpcn::engine::DEFAULT_AGENTS;
        pub const SP: usize = tpcn::engine::DEFAULT_POINTS;
        pub const SI: usize = tpcn::engine::DEFAULT_INSTANCES;
    }
    /// Configuration name printed in the report.
    pub const NAME: &str = values::NAME;
    /// The int8 engine's activation word (`tpcn::quant::ActWord`).
    #[cfg(not(feature = "float"))]
    pub type Word = values::Word;
    /// Points after the crop.
    pub const P: usize = values::P;
    /// Instances after the crop.
    pub const I: usize = values::I;
    /// Voxels per block.
    pub const V: usize = values::V;
    /// Forecast agents.
    pub const A: usize = values::A;
    /// nsample.
    pub const NS: usize = tpcn::engine::DEFAULT_NSAMPLE;
    /// Row width.
    pub const W: usize = tpcn::engine::DEFAULT_WIDTH;
    /// Head width.
    pub const H: usize = tpcn::engine::DEFAULT_HEAD;
    /// Scene points (before the crop).
    pub const SP: usize = values::SP;
    /// Scene instances (before the crop).
    pub const SI: usize = values::SI;
}

/// The engine of this build.
#[cfg(not(feature = "float"))]
pub type FwEngine =
    tpcn::Int8Engine<{ caps::P }, { caps::I }, { caps::V }, { caps::A }, { caps::NS }, { caps::W }, { caps::H }, caps::Word>;
/// The engine of this build.
#[cfg(feature = "float")]
pub type FwEngine = Engine<{ caps::P }, { caps::I }, { caps::V }, { caps::A }, { caps::NS }, { caps::W }, { caps::H }>;
/// The scene of this build.
pub type FwScene = Scene<{ caps::SP }, { caps::SI }>;

/// Magic of the scene dump (docs/EMBEDDED.md, "Scene dump").
pub const DUMP_MAGIC: [u8; 8] = *b"TPCNSCN1";
/// Bytes of one point in the dump: f64 x, f64 y, i32 frame.
pub const DUMP_POINT: usize = 20;
/// Most points of one instance in a dump (the reader's scratch buffer).
pub const MAX_INSTANCE_POINTS: usize = 512;

/// A fault of the scene dump or of a scene in it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DumpError {
    /// Wrong magic.
    Magic,
    /// The dump ends inside scene `scene`.
    Truncated {
        /// Scene index.
        scene: usize,
    },
    /// Bytes after the last scene.
    Trailing,
    /// An instance kind byte that is not 0, 1 or 2.
    Kind {
        /// Scene index.
        scene: usize,
        /// Instance index.
        instance: usize,
        /// The byte.
        kind: u8,
    },
    /// An instance with more than [`MAX_INSTANCE_POINTS`] points.
    LongInstance {
        /// Scene index.
        scene: usize,
        /// Instance index.
        instance: usize,
    },
}

impl fmt::Display for DumpError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DumpError::Magic => write!(f, "scene dump: bad magic"),
            DumpError::Truncated { scene } => write!(f, "scene dump: truncated in scene {scene}"),
            DumpError::Trailing => write!(f, "scene dump: bytes after the last scene"),
            DumpError::Kind { scene, instance, kind } => {
                write!(f, "scene dump: scene {scene} instance {instance}: kind {kind}")
            }
            DumpError::LongInstance { scene, instance } => {
                write!(f, "scene dump: scene {scene} instance {instance}: over {MAX_INSTANCE_POINTS} points")
            }
        }
    }
}

/// Little-endian reader over a byte slice; every read is bounds-checked.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take<const N: usize>(&mut self) -> Option<[u8; N]> {
        let s = self.bytes.get(self.at..self.at.checked_add(N)?)?;
        self.at += N;
        s.try_into().ok()
    }
    fn u8(&mut self) -> Option<u8> {
        self.take::<1>().map(|b| b[0])
    }
    fn u32(&mut self) -> Option<u32> {
        self.take().map(u32::from_le_bytes)
    }
    fn i32(&mut self) -> Option<i32> {
        self.take().map(i32::from_le_bytes)
    }
    fn i64(&mut self) -> Option<i64> {
        self.take().map(i64::from_le_bytes)
    }
    fn f64(&mut self) -> Option<f64> {
        self.take().map(f64::from_le_bytes)
    }
}

/// The scenes of a dump, read one at a time into a caller's [`Scene`].
pub struct Dump<'a> {
    r: Reader<'a>,
    count: usize,
    next: usize,
}

impl<'a> Dump<'a> {
    /// Checks the header; the scenes are read by [`Dump::next_into`].
    pub fn new(bytes: &'a [u8]) -> Result<Dump<'a>, DumpError> {
        let mut r = Reader { bytes, at: 0 };
        if r.take::<8>() != Some(DUMP_MAGIC) {
            return Err(DumpError::Magic);
        }
        let count = r.u32().ok_or(DumpError::Truncated { scene: 0 })? as usize;
        Ok(Dump { r, count, next: 0 })
    }

    /// Number of scenes.
    pub fn len(&self) -> usize {
        self.count
    }

    /// No scene.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Reads the next scene into `scene` (cleared first), using `buf` for one instance's points. `Ok(None)` after
    /// the last scene (an error if bytes follow it); `Ok(Some((index, Err(e))))` when the core rejected an instance
    /// (e.g. the scene's capacity): the rest of that scene is skipped and the next call reads the next one.
    #[allow(clippy::type_complexity)]
    pub fn next_into<const SP: usize, const SI: usize>(
        &mut self,
        scene: &mut Scene<SP, SI>,
        buf: &mut [Point; MAX_INSTANCE_POINTS],
    ) -> Result<Option<(usize, Result<(), tpcn::SceneError>)>, DumpError> {
        let s = self.next;
        if s >= self.count {
            return if self.r.at == self.r.bytes.len() { Ok(None) } else { Err(DumpError::Trailing) };
        }
        let trunc = DumpError::Truncated { scene: s };
        scene.clear();
        let mut status = Ok(());
        let n_inst = self.r.u32().ok_or(trunc)? as usize;
        for instance in 0..n_inst {
            let kind_byte = self.r.u8().ok_or(trunc)?;
            let kind = match kind_byte {
                0 => Kind::Target,
                1 => Kind::Agent,
                2 => Kind::Lane,
                kind => return Err(DumpError::Kind { scene: s, instance, kind }),
            };
            let track = self.r.i64().ok_or(trunc)?;
            let n = self.r.u32().ok_or(trunc)? as usize;
            let pts = buf.get_mut(..n).ok_or(DumpError::LongInstance { scene: s, instance })?;
            for p in pts.iter_mut() {
                let (x, y, frame) = (self.r.f64(), self.r.f64(), self.r.i32());
                *p = Point::new(x.ok_or(trunc)?, y.ok_or(trunc)?, frame.ok_or(trunc)?);
            }
            if status.is_ok() {
                status = scene.add(kind, track, pts).map(|_| ());
            }
        }
        self.next += 1;
        Ok(Some((s, status)))
    }
}

/// Fills `scene` to exactly `points` points and `instances` instances, `agents` of them forecast (the target and
/// `agents - 1` others, 20 frames each; the rest lanes): every point inside the crop on a square grid, so the forecast uses every capacity of an engine with `P = V = points`, `I = instances`,
/// `A = agents`, given a `spacing` above the model's largest voxel size (every point has its own voxel). The points
/// are filled in row-major grid order from a fixed world offset; the target moves along +x.
///
/// Only `cells` distinct grid cells are used (the engine's voxel capacity `V`): point `k` lies on cell
/// `k mod cells`, so with `points > cells` later lane points repeat earlier positions and the forecast has exactly
/// `min(points, cells)` voxels per block.
///
/// Needs `points >= 20 * agents + (instances - agents)`, `cells >= 20 * agents` and `instances >= agents >= 1`;
/// returns the scene's error otherwise (or if the scene is smaller).
pub fn fill_capacity<const SP: usize, const SI: usize>(
    scene: &mut Scene<SP, SI>,
    buf: &mut [Point; MAX_INSTANCE_POINTS],
    points: usize,
    instances: usize,
    agents: usize,
    cells: usize,
    spacing: f64,
) -> Result<(), tpcn::SceneError> {
    scene.clear();
    let cells = cells.clamp(1, points.max(1));
    let side = isqrt(cells) + 1;
    let cell = |k: usize| {
        let k = k % cells;
        let (i, j) = ((k % side) as f64, (k / side) as f64);
        (1000.0 + i * spacing, -500.0 + j * spacing)
    };
    let lanes = instances.saturating_sub(agents).max(1);
    let lane_points = points.saturating_sub(20 * agents);
    let mut k = 0;
    for a in 0..instances {
        let (kind, n) = if a < agents {
            (if a == 0 { Kind::Target } else { Kind::Agent }, 20)
        } else {
            let l = a - agents;
            // lane l gets an even share of the remaining points; the first ones take the remainder
            (Kind::Lane, lane_points / lanes + usize::from(l < lane_points % lanes))
        };
        let n = n.min(MAX_INSTANCE_POINTS);
        for (f, p) in buf.iter_mut().take(n).enumerate() {
            let (x, y) = cell(k);
            k += 1;
            *p = Point::new(x, y, if kind == Kind::Lane { 0 } else { f as i32 });
        }
        scene.add(kind, a as i64, buf.get(..n).unwrap_or(&[]))?;
    }
    Ok(())
}

fn isqrt(n: usize) -> usize {
    let mut r = 0;
    while (r + 1) * (r + 1) <= n {
        r += 1;
    }
    r
}

/// FNV-1a, 64 bits.
#[derive(Clone, Copy, Debug)]
pub struct Fnv(pub u64);

impl Default for Fnv {
    fn default() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv {
    /// Feeds bytes.
    pub fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    /// Feeds a u64, little-endian.
    pub fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
}

/// The hash of one forecast (docs/EMBEDDED.md, "Output hash"): FNV-1a 64 over, little-endian, the counters (points
/// used, cropped, instances, agents, voxels and neighbours per block, each as u64), then per agent its track
/// (i64), instance (u64), modes (u64) and, per used mode, `disp` (f32 bits), `prob` (f32 bits), `order` (u8), the
/// local trajectory (f32 bits, `[t][xy]`) and the world trajectory (f64 bits).
pub fn hash_prediction(p: &Prediction<'_>) -> u64 {
    let mut h = Fnv::default();
    let c = &p.counters;
    for v in [c.points_used, c.points_cropped, c.instances, c.agents] {
        h.u64(v as u64);
    }
    for v in c.voxels.iter().chain(c.neighbours.iter()) {
        h.u64(*v as u64);
    }
    for a in p.agents {
        h.u64(a.track as u64);
        h.u64(u64::from(a.instance));
        h.u64(a.modes as u64);
        for m in 0..a.modes.min(tpcn::config::MAX_MODES) {
            h.bytes(&a.disp.get(m).copied().unwrap_or(0.0).to_le_bytes());
            h.bytes(&a.prob.get(m).copied().unwrap_or(0.0).to_le_bytes());
            h.bytes(&[a.order.get(m).copied().unwrap_or(0)]);
            for xy in a.local.get(m).iter().flat_map(|t| t.iter()) {
                h.bytes(&xy[0].to_le_bytes());
                h.bytes(&xy[1].to_le_bytes());
            }
            for xy in a.world.get(m).iter().flat_map(|t| t.iter()) {
                h.bytes(&xy[0].to_le_bytes());
                h.bytes(&xy[1].to_le_bytes());
            }
        }
    }
    h.0
}

/// The hash of `tools/tests/int8_engine.rs` (the golden int8 outputs of `tests/golden/int8/`): FNV-1a 64 over,
/// per agent, its track (i64), modes (u32), `order[..modes]`, the used `disp` and `prob` (f32 bits) and local
/// trajectories (f32 bits), little-endian.
pub fn golden_hash(p: &Prediction<'_>) -> u64 {
    let mut h = Fnv::default();
    for a in p.agents {
        let k = a.modes.min(tpcn::config::MAX_MODES);
        h.bytes(&a.track.to_le_bytes());
        h.bytes(&(a.modes as u32).to_le_bytes());
        h.bytes(a.order.get(..k).unwrap_or(&[]));
        for d in a.disp().iter().chain(a.prob()) {
            h.bytes(&d.to_bits().to_le_bytes());
        }
        for xy in a.local().iter().flat_map(|m| m.iter()) {
            h.bytes(&xy[0].to_bits().to_le_bytes());
            h.bytes(&xy[1].to_bits().to_le_bytes());
        }
    }
    h.0
}

/// The hash of what the C API returns of one forecast (`tpcn_result_counters`, `tpcn_result_agent`; the C firmware
/// of `ffi_tests/firmware_c/` computes the same): FNV-1a 64 over, little-endian, the counters as in
/// [`hash_prediction`], then per agent its track (i64), instance (u64), modes (u64) and, per used mode, `disp` (f32
/// bits), `prob` (f32 bits) and the world trajectory (f64 bits, `[t][xy]`).
pub fn api_hash(p: &Prediction<'_>) -> u64 {
    let mut h = Fnv::default();
    let c = &p.counters;
    for v in [c.points_used, c.points_cropped, c.instances, c.agents] {
        h.u64(v as u64);
    }
    for v in c.voxels.iter().chain(c.neighbours.iter()) {
        h.u64(*v as u64);
    }
    for a in p.agents {
        h.u64(a.track as u64);
        h.u64(u64::from(a.instance));
        h.u64(a.modes as u64);
        for m in 0..a.modes.min(tpcn::config::MAX_MODES) {
            h.bytes(&a.disp.get(m).copied().unwrap_or(0.0).to_bits().to_le_bytes());
            h.bytes(&a.prob.get(m).copied().unwrap_or(0.0).to_bits().to_le_bytes());
            for xy in a.world.get(m).iter().flat_map(|t| t.iter()) {
                h.bytes(&xy[0].to_bits().to_le_bytes());
                h.bytes(&xy[1].to_bits().to_le_bytes());
            }
        }
    }
    h.0
}

/// The report lines of one forecast as the C API sees it (what the C firmware prints too): an `api scene` line
/// ([`api_hash`]) and one `wval` line per agent and mode (`disp` and `prob` as f32 bits, then the world trajectory
/// as f64 bits, in hex). Returns the hash.
pub fn report_api<Wr: Write>(out: &mut Wr, scene: usize, p: &Prediction<'_>) -> Result<u64, fmt::Error> {
    let h = api_hash(p);
    writeln!(out, "api scene {scene} {h:016x}")?;
    for (ai, a) in p.agents.iter().enumerate() {
        for m in 0..a.modes.min(tpcn::config::MAX_MODES) {
            let (d, pr) = (a.disp.get(m).copied().unwrap_or(0.0), a.prob.get(m).copied().unwrap_or(0.0));
            write!(out, "wval {scene} {ai} {m} {:08x} {:08x}", d.to_bits(), pr.to_bits())?;
            for xy in a.world.get(m).iter().flat_map(|t| t.iter()) {
                write!(out, " {:016x} {:016x}", xy[0].to_bits(), xy[1].to_bits())?;
            }
            writeln!(out)?;
        }
    }
    Ok(h)
}

/// Writes the report lines of one forecast: a `scene` line (counters and hash), a `golden` line (agents, the
/// [`golden_hash`], the best mode's local endpoint bits: the fields of a `tests/golden/int8` line), a `target`
/// line (a few values), and one `val` line per agent and mode (disp, then the local trajectory, f32 bits in hex).
/// The C API view's lines ([`report_api`]) are written by [`run`].
pub fn report<Wr: Write>(out: &mut Wr, scene: usize, p: &Prediction<'_>) -> Result<u64, fmt::Error> {
    let c = &p.counters;
    let h = hash_prediction(p);
    let v = c.voxels;
    writeln!(
        out,
        "scene {scene} points {} cropped {} instances {} agents {} voxels {},{},{},{} hash {h:016x}",
        c.points_used, c.points_cropped, c.instances, c.agents, v[0], v[1], v[2], v[3]
    )?;
    if let Some(t) = p.target() {
        let e = t.local.first().and_then(|m| m.get(HORIZON - 1)).copied().unwrap_or([0.0; 2]);
        let g = golden_hash(p);
        writeln!(out, "golden {scene} {} {g:016x} {:08x} {:08x}", p.agents.len(), e[0].to_bits(), e[1].to_bits())?;
        let end = t.world.first().and_then(|m| m.get(HORIZON - 1)).copied().unwrap_or([0.0; 2]);
        writeln!(
            out,
            "target {scene} track {} disp0 {:.6} end0 {:.4} {:.4}",
            t.track,
            t.disp.first().copied().unwrap_or(0.0),
            end[0],
            end[1]
        )?;
    }
    for (ai, a) in p.agents.iter().enumerate() {
        for m in 0..a.modes.min(tpcn::config::MAX_MODES) {
            write!(out, "val {scene} {ai} {m} {:08x}", a.disp.get(m).copied().unwrap_or(0.0).to_bits())?;
            for xy in a.local.get(m).iter().flat_map(|t| t.iter()) {
                write!(out, " {:08x} {:08x}", xy[0].to_bits(), xy[1].to_bits())?;
            }
            writeln!(out)?;
        }
    }
    Ok(h)
}

/// What [`run`] measured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// Scenes forecast.
    pub ok: usize,
    /// Scenes this configuration rejects (a capacity).
    pub rejected: usize,
    /// Largest stack use of one `predict` over all scenes, bytes (0 where the probe cannot measure).
    pub stack_peak: usize,
}

/// A failure of [`run`]: the report could not be written, the model or dump is bad, or the capacity scene failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RunError {
    /// Writing the report failed.
    Fmt,
    /// `Model::from_bytes` rejected the blob.
    Model(tpcn::ModelError),
    /// The model does not fit the engine.
    Engine(tpcn::Error),
    /// The scene dump is bad.
    Dump(DumpError),
    /// Scene `.0` of the dump is invalid.
    Scene(usize, SceneError),
    /// The capacity scene could not be built.
    FillScene(tpcn::SceneError),
    /// The capacity scene's forecast failed.
    Fill(tpcn::Error),
    /// The capacity scene's forecast did not use every capacity.
    FillCounters,
    /// The int8 tile kernel of this target differs from the portable one ([`kernel_check::kernel_check`]).
    Kernel(kernel_check::KernelMismatch),
}

impl From<fmt::Error> for RunError {
    fn from(_: fmt::Error) -> Self {
        RunError::Fmt
    }
}

impl fmt::Display for RunError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RunError::Fmt => write!(f, "report: write failed"),
            RunError::Model(e) => write!(f, "model: {e}"),
            RunError::Engine(e) => write!(f, "model does not fit the engine: {e}"),
            RunError::Dump(e) => write!(f, "{e}"),
            RunError::Scene(s, e) => write!(f, "scene {s}: {e}"),
            RunError::FillScene(e) => write!(f, "capacity scene: {e}"),
            RunError::Fill(e) => write!(f, "capacity scene forecast: {e}"),
            RunError::FillCounters => write!(f, "capacity scene: a capacity was not reached"),
            RunError::Kernel(m) => write!(f, "int8 kernel differs from the portable one: {m:?}"),
        }
    }
}

/// Checks the int8 kernel against the portable one ([`kernel_check::kernel_check`], a `kernel` line), validates
/// the model, forecasts every scene of the dump, then the capacity-filled scene ([`fill_capacity`]), writing the
/// report; each `predict` runs inside `probe` (stack painting).
pub fn run<Wr: Write, Pr: probe::Probe>(
    out: &mut Wr,
    probe: &mut Pr,
    engine: &mut FwEngine,
    scene: &mut FwScene,
    buf: &mut [Point; MAX_INSTANCE_POINTS],
    model_bytes: &[u8],
    dump: &[u8],
) -> Result<Summary, RunError> {
    let tiles = kernel_check::kernel_check().map_err(RunError::Kernel)?;
    writeln!(out, "kernel {} equals portable on {tiles} tile products", tpcn::kernels::Native::isa().name())?;
    let model = Model::from_bytes(model_bytes).map_err(RunError::Model)?;
    engine.check(&model).map_err(RunError::Engine)?;
    writeln!(
        out,
        "config {} P {} I {} V {} A {} NS {} W {} H {} scene {} {} engine_bytes {} scene_bytes {} model_bytes {}",
        caps::NAME,
        caps::P,
        caps::I,
        caps::V,
        caps::A,
        caps::NS,
        caps::W,
        caps::H,
        caps::SP,
        caps::SI,
        FwEngine::MEMORY_BYTES,
        core::mem::size_of::<FwScene>(),
        model_bytes.len()
    )?;
    let mut dump = Dump::new(dump).map_err(RunError::Dump)?;
    let mut sum = Summary::default();
    let mut total = Fnv::default();
    let mut api_total = Fnv::default();
    while let Some((s, status)) = dump.next_into(scene, buf).map_err(RunError::Dump)? {
        match status {
            Err(e @ (SceneError::TooManyPoints { .. } | SceneError::TooManyInstances { .. })) => {
                writeln!(out, "scene {s} rejected: scene capacity {} points {} instances: {e}", caps::SP, caps::SI)?;
                sum.rejected += 1;
                continue;
            }
            Err(e) => return Err(RunError::Scene(s, e)),
            Ok(()) => {}
        }
        let (e, sc, m) = (&mut *engine, &*scene, &model);
        let (result, stack) = probe.measure(move || e.predict(m, sc));
        match result {
            Ok(p) => {
                let h = report(out, s, &p)?;
                total.u64(h);
                api_total.u64(report_api(out, s, &p)?);
                sum.ok += 1;
                sum.stack_peak = sum.stack_peak.max(stack);
                writeln!(out, "stack {s} {stack}")?;
            }
            Err(e @ tpcn::Error::Capacity { .. }) => {
                writeln!(out, "scene {s} rejected: {e}")?;
                sum.rejected += 1;
            }
            Err(e) => return Err(RunError::Engine(e)),
        }
    }
    writeln!(out, "total {} scenes {} rejected {} hash {:016x}", caps::NAME, sum.ok, sum.rejected, total.0)?;
    writeln!(out, "api total {:016x}", api_total.0)?;
    let voxel = model.config().voxel_sizes.iter().fold(0.0f32, |a, &b| a.max(b));
    let spacing = 1.25 * f64::from(voxel);
    fill_capacity(scene, buf, caps::P, caps::I, caps::A, caps::V, spacing).map_err(RunError::FillScene)?;
    let (e, sc, m) = (&mut *engine, &*scene, &model);
    let (result, stack) =
        probe.measure(move || e.predict(m, sc).map(|p| (p.counters, hash_prediction(&p), api_hash(&p))));
    let (c, h, api) = result.map_err(RunError::Fill)?;
    let full = c.points_used == caps::P
        && c.instances == caps::I
        && c.agents == caps::A
        && c.voxels.iter().all(|&v| v == caps::V.min(caps::P));
    writeln!(
        out,
        "capacity points {} instances {} agents {} voxels {:?} neighbours {:?} hash {h:016x} stack {stack}",
        c.points_used, c.instances, c.agents, c.voxels, c.neighbours
    )?;
    writeln!(out, "api capacity {api:016x}")?;
    if !full {
        return Err(RunError::FillCounters);
    }
    sum.stack_peak = sum.stack_peak.max(stack);
    writeln!(out, "stack_peak {}", sum.stack_peak)?;
    Ok(sum)
}

/// A `static` value handed out once as `&'static mut` (the firmware's and checker's engine, scene and buffers).
pub struct Take<T> {
    taken: core::sync::atomic::AtomicBool,
    value: core::cell::UnsafeCell<T>,
}

// SAFETY: the value is reachable only through `take`, which hands out one `&mut` for the program's life; sending
// that reference to another thread requires `T: Send`.
unsafe impl<T: Send> Sync for Take<T> {}

impl<T> Take<T> {
    /// Wraps a value (`const`: for a `static`).
    pub const fn new(value: T) -> Take<T> {
        Take { taken: core::sync::atomic::AtomicBool::new(false), value: core::cell::UnsafeCell::new(value) }
    }

    /// The value, the first time; `None` after that.
    #[allow(clippy::mut_from_ref)] // unique: the atomic flag hands the reference out once (a one-shot singleton)
    pub fn take(&'static self) -> Option<&'static mut T> {
        if self.taken.swap(true, core::sync::atomic::Ordering::AcqRel) {
            None
        } else {
            // SAFETY: the swap above returns `false` exactly once, so this is the only reference ever made.
            Some(unsafe { &mut *self.value.get() })
        }
    }
}

/// Everything a program needs besides the model and dump, in one `static` (all zeros: `.bss`).
pub struct State {
    /// The engine.
    pub engine: FwEngine,
    /// The scene.
    pub scene: FwScene,
    /// One instance's points while a scene is read.
    pub buf: [Point; MAX_INSTANCE_POINTS],
}

impl State {
    /// All zeros.
    pub const fn new() -> State {
        State { engine: FwEngine::new(), scene: Scene::new(), buf: [Point::new(0.0, 0.0, 0); MAX_INSTANCE_POINTS] }
    }
}

impl Default for State {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;
    use crate::probe::Probe;
    use std::vec::Vec;

    /// (kind, track, points (x, y, frame)) of one instance.
    type Inst<'a> = (u8, i64, &'a [(f64, f64, i32)]);

    /// Dump bytes written by hand (the format of docs/EMBEDDED.md), not by the reader's inverse.
    fn dump(scenes: &[&[Inst<'_>]]) -> Vec<u8> {
        let mut b = b"TPCNSCN1".to_vec();
        b.extend((scenes.len() as u32).to_le_bytes());
        for s in scenes {
            b.extend((s.len() as u32).to_le_bytes());
            for (kind, track, pts) in s.iter() {
                b.push(*kind);
                b.extend(track.to_le_bytes());
                b.extend((pts.len() as u32).to_le_bytes());
                for (x, y, f) in pts.iter() {
                    b.extend(x.to_le_bytes());
                    b.extend(y.to_le_bytes());
                    b.extend(f.to_le_bytes());
                }
            }
        }
        b
    }

    fn buf() -> std::boxed::Box<[Point; MAX_INSTANCE_POINTS]> {
        std::boxed::Box::new([Point::default(); MAX_INSTANCE_POINTS])
    }

    #[test]
    fn reads_scenes_and_skips_one_over_capacity() {
        let target: &[(f64, f64, i32)] = &[(1.5, -2.0, 18), (2.5, -2.0, 19)];
        let lane: &[(f64, f64, i32)] = &[(0.0, 0.0, 0), (10.0, 0.25, 0), (20.0, 0.5, 0)];
        let bytes = dump(&[&[(0, 7, target), (2, -3, lane)], &[(2, 1, lane), (0, 7, target)], &[(0, 9, target)]]);
        let mut d = Dump::new(&bytes).unwrap();
        assert_eq!(d.len(), 3);
        // 4 points of capacity: scene 0 has 5, scene 1 too (lane first), scene 2 has 2
        let mut scene: Scene<4, 2> = Scene::new();
        let mut b = buf();
        let (s, st) = d.next_into(&mut scene, &mut b).unwrap().unwrap();
        assert_eq!(s, 0);
        assert_eq!(st, Err(SceneError::TooManyPoints { instance: 1, point: 2, capacity: 4 }));
        let (s, st) = d.next_into(&mut scene, &mut b).unwrap().unwrap();
        assert_eq!((s, st), (1, Err(SceneError::TooManyPoints { instance: 1, point: 1, capacity: 4 })));
        let (s, st) = d.next_into(&mut scene, &mut b).unwrap().unwrap();
        assert_eq!((s, st), (2, Ok(())));
        let inst = scene.instances()[0];
        assert_eq!((inst.kind, inst.track, inst.len), (Kind::Target, 9, 2));
        assert_eq!(scene.xy(&inst), &[[1.5, -2.0], [2.5, -2.0]]);
        assert_eq!(scene.frames(&inst), &[18, 19]);
        assert_eq!(d.next_into(&mut scene, &mut b).unwrap(), None);

        let mut big: Scene<8, 4> = Scene::new();
        let mut d = Dump::new(&bytes).unwrap();
        assert_eq!(d.next_into(&mut big, &mut b).unwrap(), Some((0, Ok(()))));
        assert_eq!((big.instance_count(), big.point_count()), (2, 5));
        assert_eq!(big.xy(&big.instances()[1])[2], [20.0, 0.5]);
        assert_eq!(big.instances()[1].track, -3);
    }

    #[test]
    fn dump_faults_are_named() {
        let one: &[(f64, f64, i32)] = &[(0.0, 0.0, 19)];
        let good = dump(&[&[(0, 1, one)]]);
        let mut scene: Scene<8, 4> = Scene::new();
        let mut b = buf();
        let mut bad = good.clone();
        bad[0] = b'X';
        assert!(matches!(Dump::new(&bad), Err(DumpError::Magic)));
        let mut d = Dump::new(&good[..good.len() - 1]).unwrap();
        assert_eq!(d.next_into(&mut scene, &mut b), Err(DumpError::Truncated { scene: 0 }));
        let mut long = good.clone();
        long.push(0);
        let mut d = Dump::new(&long).unwrap();
        assert_eq!(d.next_into(&mut scene, &mut b).unwrap(), Some((0, Ok(()))));
        assert_eq!(d.next_into(&mut scene, &mut b), Err(DumpError::Trailing));
        let mut kind = good.clone();
        kind[16] = 3; // magic 8 + count 4 + instances 4: the kind byte
        let mut d = Dump::new(&kind).unwrap();
        assert_eq!(d.next_into(&mut scene, &mut b), Err(DumpError::Kind { scene: 0, instance: 0, kind: 3 }));
        let mut n = good.clone();
        n[25..29].copy_from_slice(&(MAX_INSTANCE_POINTS as u32 + 1).to_le_bytes());
        let mut d = Dump::new(&n).unwrap();
        assert_eq!(d.next_into(&mut scene, &mut b), Err(DumpError::LongInstance { scene: 0, instance: 0 }));
    }

    #[test]
    fn capacity_scene_has_the_requested_counts() {
        // 50 points, 5 instances, 2 agents: 2 x 20 agent points, 3 lanes share 10 points as 4, 3, 3
        let mut scene: Scene<64, 8> = Scene::new();
        let mut b = buf();
        fill_capacity(&mut scene, &mut b, 50, 5, 2, 64, 0.25).unwrap();
        let lens: Vec<u32> = scene.instances().iter().map(|i| i.len).collect();
        assert_eq!(lens, [20, 20, 4, 3, 3]);
        let kinds: Vec<Kind> = scene.instances().iter().map(|i| i.kind).collect();
        assert_eq!(kinds, [Kind::Target, Kind::Agent, Kind::Lane, Kind::Lane, Kind::Lane]);
        assert_eq!(scene.validate(), Ok(0));
        // isqrt(50) + 1 = 8 columns: point 9 is column 1 of row 1
        let t = scene.instances()[0];
        assert_eq!(scene.xy(&t)[9], [1000.25, -499.75]);
        assert_eq!(scene.frames(&t)[19], 19);
        // every point on its own grid cell
        let mut all: Vec<[u64; 2]> = scene
            .instances()
            .iter()
            .flat_map(|i| scene.xy(i).iter().map(|p| [p[0].to_bits(), p[1].to_bits()]))
            .collect();
        all.sort_unstable();
        all.dedup();
        assert_eq!(all.len(), 50);
        // 70 points: lanes of 10 each end at 50, 60, 70; the last lane starts at 60 and only 4 of 64 are free
        let e = fill_capacity(&mut scene, &mut b, 70, 5, 2, 70, 0.25);
        assert_eq!(e, Err(SceneError::TooManyPoints { instance: 4, point: 4, capacity: 64 }));
        // 45 cells for 50 points: isqrt(45) + 1 = 7 columns; points 45..49 repeat the positions of points 0..4
        fill_capacity(&mut scene, &mut b, 50, 5, 2, 45, 0.25).unwrap();
        let xy: Vec<[f64; 2]> = scene.instances().iter().flat_map(|i| scene.xy(i).iter().copied()).collect();
        assert_eq!(xy.len(), 50);
        assert_eq!(&xy[45..], &xy[..5]);
        assert_eq!(xy[8], [1000.25, -499.75]);
        let mut distinct: Vec<[u64; 2]> = xy.iter().map(|p| [p[0].to_bits(), p[1].to_bits()]).collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), 45);
    }

    #[test]
    fn api_hash_covers_what_the_c_api_returns() {
        let mut a = tpcn::AgentForecast::ZERO;
        a.track = -7;
        a.instance = 3;
        a.modes = 2;
        a.disp = [1.5, 2.25, 9.0, 9.0, 9.0, 9.0];
        a.prob = [0.75, 0.25, 0.0, 0.0, 0.0, 0.0];
        for (m, t) in a.world.iter_mut().enumerate() {
            for (i, xy) in t.iter_mut().enumerate() {
                *xy = [100.0 + (m * 30 + i) as f64, -0.5 * i as f64];
            }
        }
        let counters = tpcn::Counters {
            points_used: 11,
            points_cropped: 2,
            instances: 4,
            agents: 1,
            voxels: [5, 6, 7, 8],
            neighbours: [9, 10, 11, 12],
            // not in the C API view's hash (docs/EMBEDDED.md: the 12 counters above)
            agents_not_forecast: 13,
        };
        let frame = tpcn::preprocess::Frame { origin: [0.0; 2], c: 1.0, s: 0.0 };
        let agents = [a];
        let p = Prediction { agents: &agents, counters, frame };
        // the bytes of docs/EMBEDDED.md's C API view, written out here: 12 counters, track, instance, modes, then
        // per used mode disp, prob and the 30 world points
        let mut bytes = Vec::new();
        for v in [11u64, 2, 4, 1, 5, 6, 7, 8, 9, 10, 11, 12] {
            bytes.extend(v.to_le_bytes());
        }
        bytes.extend((-7i64).to_le_bytes());
        bytes.extend(3u64.to_le_bytes());
        bytes.extend(2u64.to_le_bytes());
        for m in 0..2 {
            bytes.extend([1.5f32, 2.25][m].to_le_bytes());
            bytes.extend([0.75f32, 0.25][m].to_le_bytes());
            for i in 0..HORIZON {
                bytes.extend((100.0 + (m * 30 + i) as f64).to_le_bytes());
                bytes.extend((-0.5 * i as f64).to_le_bytes());
            }
        }
        let mut want = Fnv::default();
        want.bytes(&bytes);
        assert_eq!(api_hash(&p), want.0);
        // the local trajectories, the mode order and the unused modes are not part of it
        let mut b = a;
        b.local[0][0] = [1.0, 2.0];
        b.order = [1, 0, 2, 3, 4, 5];
        b.world[2][0] = [5.0, 5.0];
        let agents_b = [b];
        assert_eq!(api_hash(&Prediction { agents: &agents_b, counters, frame }), want.0);
        let mut out = String::new();
        assert_eq!(report_api(&mut out, 4, &p).unwrap(), want.0);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0], format!("api scene 4 {:016x}", want.0));
        // 1.5 = 0x3fc00000, 0.75 = 0x3f400000; 100.0 = 0x4059000000000000, -0.5 * 0 = -0.0 = 0x8000000000000000
        assert!(lines[1].starts_with("wval 4 0 0 3fc00000 3f400000 4059000000000000 8000000000000000 "));
        assert_eq!(lines[2].split(' ').count(), 6 + 2 * HORIZON);
    }

    #[test]
    fn fnv_matches_the_reference_vectors() {
        // FNV-1a 64 test vectors (the published table): "" and "a", "foobar"
        assert_eq!(Fnv::default().0, 0xcbf2_9ce4_8422_2325);
        let mut h = Fnv::default();
        h.bytes(b"a");
        assert_eq!(h.0, 0xaf63_dc4c_8601_ec8c);
        let mut h = Fnv::default();
        h.bytes(b"foobar");
        assert_eq!(h.0, 0x8594_4171_f739_67e8);
    }

    #[test]
    fn painter_measures_a_known_frame() {
        #[inline(never)]
        fn use_stack(n: usize) -> u8 {
            let mut a = [0u8; 16384];
            for (i, x) in a.iter_mut().enumerate().take(n) {
                *x = i as u8;
            }
            core::hint::black_box(&mut a);
            a[n - 1]
        }
        let peak = std::thread::Builder::new()
            .stack_size(1 << 20)
            .spawn(|| {
                let mut p = probe::Painter::new(probe::sp() - (512 << 10));
                let (r, used) = p.measure(|| use_stack(16384));
                assert_eq!(r, 255);
                assert!(!p.exhausted);
                used
            })
            .unwrap()
            .join()
            .unwrap();
        // the 16 KiB array plus a few frames, not more
        assert!((16384..16384 + 2048).contains(&peak), "peak {peak}");
    }
}
