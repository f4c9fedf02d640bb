//! [`Int8Engine`]: an engine for int8 models only, its buffers in int8 (docs/ENGINE.md, docs/QUANTIZATION.md).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::ball_query::Grid;
use crate::blob::Model;
use crate::engine::{DEFAULT_HEAD, DEFAULT_INSTANCES, DEFAULT_NSAMPLE, DEFAULT_POINTS, DEFAULT_WIDTH};
use crate::error::{Error, Resource};
use crate::kernels::{Kernel, Scalar};
use crate::observer::{NoObserver, Observer};
use crate::output::{AgentForecast, Prediction};
use crate::preprocess::Instance;
use crate::scene::Scene;
use crate::voxel_hash::CellTable;

use super::net::{self, Work};

/// Default voxel capacity of the int8 engine (per block; a block has at most as many voxels as points).
pub const INT8_DEFAULT_VOXELS: usize = 4096;
/// Default forecast agent capacity of the int8 engine: 56, above the 54 forecast agents of the densest AV1
/// validation scene, and the most that keeps the engine under 2 MiB at the other defaults (each agent's forecast
/// is 4,384 bytes; 56 leaves 216 bytes).
pub const INT8_DEFAULT_AGENTS: usize = 56;

/// The int8 path's rows: two per-point arrays and one per-voxel array (8-bit activations: unsigned ReLU outputs,
/// signed input features), and the points of each voxel.
/// Part of [`Int8Engine`]; [`crate::Engine`] holds one too, so that it runs int8 models as well.
#[derive(Clone, Debug)]
pub struct Rows<const P: usize, const V: usize, const W: usize> {
    fa: [[u8; W]; P],
    fb: [[u8; W]; P],
    xv: [[u8; W]; V],
    vorder: [u32; P],
}

impl<const P: usize, const V: usize, const W: usize> Rows<P, V, W> {
    /// All zeros (`const`).
    pub const fn new() -> Self {
        Rows { fa: [[0; W]; P], fb: [[0; W]; P], xv: [[0; W]; V], vorder: [0; P] }
    }
}

impl<const P: usize, const V: usize, const W: usize> Default for Rows<P, V, W> {
    fn default() -> Self {
        Self::new()
    }
}

/// The buffers of the int8 path that are not rows (an engine lends its own).
pub(crate) struct Shared<'a, const P: usize, const V: usize> {
    pub pos: &'a mut [[f32; 2]; P],
    pub ins: &'a mut [u32; P],
    pub kt: &'a mut [u8; P],
    pub inst: &'a mut [Instance],
    pub grid: &'a mut Grid<P>,
    pub vtable: &'a mut CellTable<V>,
    pub vox_of: &'a mut [u32; P],
    pub vcount: &'a mut [u32; V],
}

/// Runs an int8 model with the given buffers (shared by [`Int8Engine`] and [`crate::Engine`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn run<
    'e,
    K: Kernel,
    O: Observer,
    const SP: usize,
    const SI: usize,
    const P: usize,
    const V: usize,
    const NS: usize,
    const W: usize,
    const H: usize,
>(
    kernel: &K,
    model: &Model<'_>,
    scene: &Scene<SP, SI>,
    sh: Shared<'_, P, V>,
    rows: &mut Rows<P, V, W>,
    agents: &'e mut [AgentForecast],
    n_points: &mut usize,
    obs: &mut O,
) -> Result<Prediction<'e>, Error> {
    *n_points = 0;
    if !model.is_int8() {
        return Err(Error::Capacity { resource: Resource::Precision, capacity: 0, needed: 1 });
    }
    let wk = Work {
        pos: sh.pos,
        ins: sh.ins,
        kt: sh.kt,
        inst: sh.inst,
        grid: sh.grid,
        vtable: sh.vtable,
        vox_of: sh.vox_of,
        vcount: sh.vcount,
        vorder: &mut rows.vorder,
        fa: &mut rows.fa,
        fb: &mut rows.fb,
        xv: &mut rows.xv,
    };
    let (counters, frame) =
        net::predict::<K, O, SP, SI, P, V, NS, W, H>(kernel, model, scene, wk, agents, n_points, obs)?;
    Ok(Prediction { agents: agents.get(..counters.agents).unwrap_or(&[]), counters, frame })
}

/// An engine for int8 models (docs/QUANTIZATION.md) whose buffers are int8: at the Argoverse capacity (8192
/// points, 1024 instances, 4096 voxels, 56 agents) it is under 2 MiB ([`Int8Engine::MEMORY_BYTES`],
/// docs/ENGINE.md). Capacities as [`crate::Engine`]'s. Its results are bit-identical to [`crate::Engine`]'s on
/// the same int8 model. A float model is refused (`Error::Capacity { resource: Precision }`).
#[derive(Clone, Debug)]
pub struct Int8Engine<
    const P: usize = DEFAULT_POINTS,
    const I: usize = DEFAULT_INSTANCES,
    const V: usize = INT8_DEFAULT_VOXELS,
    const A: usize = INT8_DEFAULT_AGENTS,
    const NS: usize = DEFAULT_NSAMPLE,
    const W: usize = DEFAULT_WIDTH,
    const H: usize = DEFAULT_HEAD,
> {
    pos: [[f32; 2]; P],
    ins: [u32; P],
    kt: [u8; P],
    inst: [Instance; I],
    grid: Grid<P>,
    vtable: CellTable<V>,
    vox_of: [u32; P],
    vcount: [u32; V],
    rows: Rows<P, V, W>,
    agents: [AgentForecast; A],
    n_points: usize,
}

impl<
        const P: usize,
        const I: usize,
        const V: usize,
        const A: usize,
        const NS: usize,
        const W: usize,
        const H: usize,
    > Default for Int8Engine<P, I, V, A, NS, W, H>
{
    fn default() -> Self {
        Self::new()
    }
}

impl<
        const P: usize,
        const I: usize,
        const V: usize,
        const A: usize,
        const NS: usize,
        const W: usize,
        const H: usize,
    > Int8Engine<P, I, V, A, NS, W, H>
{
    /// Bytes of memory the engine occupies (all of it; nothing else is allocated).
    pub const MEMORY_BYTES: usize = core::mem::size_of::<Self>();

    /// A new engine (all zeros; `const`, so it can initialise a `static`).
    pub const fn new() -> Self {
        Int8Engine {
            pos: [[0.0; 2]; P],
            ins: [0; P],
            kt: [0; P],
            inst: [Instance::EMPTY; I],
            grid: Grid::new(),
            vtable: CellTable::new(),
            vox_of: [0; P],
            vcount: [0; V],
            rows: Rows::new(),
            agents: [AgentForecast::ZERO; A],
            n_points: 0,
        }
    }

    /// Checks that `model` is int8 and fits this engine's capacities (widths, head width, nsample).
    pub fn check(&self, model: &Model<'_>) -> Result<(), Error> {
        let c = model.config();
        let need = |resource, capacity: usize, needed: usize| {
            if needed > capacity {
                Err(Error::Capacity { resource, capacity, needed })
            } else {
                Ok(())
            }
        };
        need(Resource::Precision, usize::from(model.is_int8()), 1)?;
        need(Resource::Width, W, c.max_row_width())?;
        need(Resource::HeadWidth, H, c.head)?;
        need(Resource::Nsample, NS, c.nsample)
    }

    /// Debug view of the last forecast's preprocessed points, as [`crate::Engine::points`].
    pub fn points(&self) -> (&[[f32; 2]], &[u32], &[u8]) {
        let n = self.n_points;
        (self.pos.get(..n).unwrap_or(&[]), self.ins.get(..n).unwrap_or(&[]), self.kt.get(..n).unwrap_or(&[]))
    }

    /// Forecasts every agent of `scene` (portable scalar kernel, no observer).
    pub fn predict<const SP: usize, const SI: usize>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
    ) -> Result<Prediction<'_>, Error> {
        self.predict_with(&Scalar, model, scene, &mut NoObserver)
    }

    /// As [`Int8Engine::predict`], reporting every activation (dequantized) to `obs`.
    pub fn predict_observed<const SP: usize, const SI: usize, O: Observer>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
        obs: &mut O,
    ) -> Result<Prediction<'_>, Error> {
        self.predict_with(&Scalar, model, scene, obs)
    }

    /// As [`Int8Engine::predict`] with a chosen kernel and observer.
    pub fn predict_with<const SP: usize, const SI: usize, K: Kernel, O: Observer>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
        obs: &mut O,
    ) -> Result<Prediction<'_>, Error> {
        self.n_points = 0;
        self.check(model)?;
        let sh = Shared {
            pos: &mut self.pos,
            ins: &mut self.ins,
            kt: &mut self.kt,
            inst: &mut self.inst,
            grid: &mut self.grid,
            vtable: &mut self.vtable,
            vox_of: &mut self.vox_of,
            vcount: &mut self.vcount,
        };
        run::<K, O, SP, SI, P, V, NS, W, H>(
            kernel,
            model,
            scene,
            sh,
            &mut self.rows,
            &mut self.agents,
            &mut self.n_points,
            obs,
        )
    }
}
