//! The engine: fixed-capacity buffers and the forecast pipeline scene -> preprocess -> 4 x (plan, spatial,
//! temporal) -> head -> output, written once for every backend (`backend.rs`): the geometry
//! (`geometry.rs`) is shared, the arithmetic is the backend's (f32 [`Float`], int8 [`Int8`], or
//! [`AnyPrecision`], which picks one per model).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::backend::{Arith, Backend, Job};
use crate::blob::Model;
use crate::config::BLOCKS;
use crate::error::{Error, Resource};
use crate::geometry::Geometry;
use crate::head::Agents;
use crate::kernels::{Kernel, Native};
use crate::observer::{NoObserver, Observer};
use crate::output::{AgentForecast, Counters, Prediction};
use crate::preprocess::Frame;
use crate::scene::Scene;

pub use crate::float::Float;
pub use crate::quant::engine::{Int8, INT8_DEFAULT_AGENTS, INT8_DEFAULT_VOXELS};

/// Default point capacity (points surviving the crop).
pub const DEFAULT_POINTS: usize = 8192;
/// Default instance capacity.
pub const DEFAULT_INSTANCES: usize = 1024;
/// Default voxel capacity per block.
pub const DEFAULT_VOXELS: usize = 8192;
/// Default forecast agent capacity.
pub const DEFAULT_AGENTS: usize = 256;
/// Default nsample capacity.
pub const DEFAULT_NSAMPLE: usize = 32;
/// Default row width capacity: max(8, C, Cb, 2Cm) of the model.
pub const DEFAULT_WIDTH: usize = 64;
/// Default head width capacity.
pub const DEFAULT_HEAD: usize = 512;

/// The forecasting engine, all memory inside, capacities fixed at compile time:
/// `P` points after the crop, `I` instances, `V` voxels per block, `A` forecast agents, `NS` max nsample,
/// `W` max row width (max(8, C, Cb, 2Cm)), `H` max head width; `B` the arithmetic ([`AnyPrecision`]: f32, f16
/// and int8 models; [`Int8Engine`] is the engine with the int8 backend alone). `size_of::<Engine<..>>()` is all
/// the memory a forecast uses besides a few KiB of stack (docs/ENGINE.md, "Memory").
///
/// Large: put it in a `static` ([`Engine::new`] is `const` and the value is all zeros, so it lands in `.bss`) or in
/// memory the caller provides. Reusable: every call overwrites what it reads; nothing leaks between scenes.
#[derive(Clone, Debug)]
pub struct Engine<
    const P: usize = DEFAULT_POINTS,
    const I: usize = DEFAULT_INSTANCES,
    const V: usize = DEFAULT_VOXELS,
    const A: usize = DEFAULT_AGENTS,
    const NS: usize = DEFAULT_NSAMPLE,
    const W: usize = DEFAULT_WIDTH,
    const H: usize = DEFAULT_HEAD,
    B = AnyPrecision<P, V, W, H>,
> {
    geo: Geometry<P, I, V>,
    backend: B,
    agents: [AgentForecast; A],
}

/// An engine for int8 models only (docs/QUANTIZATION.md), its buffers integers, one word `T` per activation
/// ([`crate::quant::ActWord`]): `u16` (the default) runs 8- and 12-bit models, 3.25 MiB at the Argoverse capacity
/// (8192 points, 1024 instances, 4096 voxels, 55 agents); `u8` runs 8-bit models under 2 MiB
/// ([`Engine::MEMORY_BYTES`], docs/ENGINE.md). Capacities as [`Engine`]'s. Its results are bit-identical to
/// [`Engine`]'s on the same int8 model. A float model is refused (`Error::Capacity { resource: Precision }`), a
/// 12-bit model by a `u8` engine (`resource: ActivationBits`).
pub type Int8Engine<
    const P: usize = DEFAULT_POINTS,
    const I: usize = DEFAULT_INSTANCES,
    const V: usize = INT8_DEFAULT_VOXELS,
    const A: usize = INT8_DEFAULT_AGENTS,
    const NS: usize = DEFAULT_NSAMPLE,
    const W: usize = DEFAULT_WIDTH,
    const H: usize = DEFAULT_HEAD,
    T = u16,
> = Engine<P, I, V, A, NS, W, H, Int8<P, V, W, T>>;

/// The backend of an engine that runs every precision: an f32 model (or f16, widened on the fly) on [`Float`], an
/// int8 model on [`Int8`] (bit-identical to [`Int8Engine`]). Holds the buffers of both.
#[derive(Clone, Debug)]
pub struct AnyPrecision<const P: usize, const V: usize, const W: usize, const H: usize> {
    float: Float<P, V, W, H>,
    int8: Int8<P, V, W>,
}

impl<const P: usize, const V: usize, const W: usize, const H: usize> Backend<P, V, W, H> for AnyPrecision<P, V, W, H> {
    const ZERO: Self = AnyPrecision {
        float: <Float<P, V, W, H> as Arith<P, V, W, H>>::ZERO,
        int8: <Int8<P, V, W> as Arith<P, V, W, H>>::ZERO,
    };
    const MAX_ACT_BITS: u32 = <Int8<P, V, W> as Arith<P, V, W, H>>::MAX_ACT_BITS;

    fn accepts(_model: &Model<'_>) -> Result<(), Error> {
        Ok(())
    }

    fn run<K: Kernel, O: Observer, const I: usize, const NS: usize, const SP: usize, const SI: usize>(
        &mut self,
        geo: &mut Geometry<P, I, V>,
        out: &mut [AgentForecast],
        job: Job<'_, '_, K, O, SP, SI>,
    ) -> Result<(Counters, Frame), Error> {
        if job.model.is_int8() {
            pipeline::<_, K, O, P, I, V, NS, W, H, SP, SI>(&mut self.int8, geo, out, job)
        } else {
            pipeline::<_, K, O, P, I, V, NS, W, H, SP, SI>(&mut self.float, geo, out, job)
        }
    }
}

/// An engine with one number format runs it directly.
impl<const P: usize, const V: usize, const W: usize, const H: usize, T: Arith<P, V, W, H>> Backend<P, V, W, H> for T {
    const ZERO: Self = <T as Arith<P, V, W, H>>::ZERO;
    const MAX_ACT_BITS: u32 = <T as Arith<P, V, W, H>>::MAX_ACT_BITS;

    fn accepts(model: &Model<'_>) -> Result<(), Error> {
        <T as Arith<P, V, W, H>>::accepts(model)
    }

    fn run<K: Kernel, O: Observer, const I: usize, const NS: usize, const SP: usize, const SI: usize>(
        &mut self,
        geo: &mut Geometry<P, I, V>,
        out: &mut [AgentForecast],
        job: Job<'_, '_, K, O, SP, SI>,
    ) -> Result<(Counters, Frame), Error> {
        pipeline::<_, K, O, P, I, V, NS, W, H, SP, SI>(self, geo, out, job)
    }
}

/// The forecast pipeline, once for every number format: preprocessing (the input features into `t`), per block
/// the geometry plan then `t`'s spatial and temporal modules, the head into `out`.
fn pipeline<
    T: Arith<P, V, W, H>,
    K: Kernel,
    O: Observer,
    const P: usize,
    const I: usize,
    const V: usize,
    const NS: usize,
    const W: usize,
    const H: usize,
    const SP: usize,
    const SI: usize,
>(
    t: &mut T,
    geo: &mut Geometry<P, I, V>,
    out: &mut [AgentForecast],
    job: Job<'_, '_, K, O, SP, SI>,
) -> Result<(Counters, Frame), Error> {
    let Job { kernel, model, scene, obs } = job;
    let cfg = model.config();
    let (frame, counts) = geo.prepare(scene, cfg.crop, |i, f| t.input(model, i, f))?;
    let n = counts.points;
    t.observe_input(model, n, obs);
    let mut counters =
        Counters { points_used: n, points_cropped: counts.cropped, instances: counts.instances, ..Counters::default() };
    for b in 0..BLOCKS {
        let plan = geo.plan(b, cfg, &counts)?;
        let nv = plan.voxels();
        let kept = t.block::<K, O, NS>(kernel, model, plan, obs);
        if let (Some(v), Some(k)) = (counters.voxels.get_mut(b), counters.neighbours.get_mut(b)) {
            *v = nv;
            *k = kept;
        }
    }
    let (pos, _, kt) = geo.points();
    let agents = Agents { pos, kt, inst: geo.instances(&counts), frame: &frame, out };
    counters.agents = t.head(kernel, model, agents, obs)?;
    let in_scene = scene.instances().iter().filter(|i| i.kind.is_agent()).count();
    counters.agents_not_forecast = in_scene.saturating_sub(counters.agents);
    Ok((counters, frame))
}

impl<
        const P: usize,
        const I: usize,
        const V: usize,
        const A: usize,
        const NS: usize,
        const W: usize,
        const H: usize,
        B: Backend<P, V, W, H>,
    > Default for Engine<P, I, V, A, NS, W, H, B>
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
        B: Backend<P, V, W, H>,
    > Engine<P, I, V, A, NS, W, H, B>
{
    /// Bytes of memory the engine occupies (all of it; nothing else is allocated).
    pub const MEMORY_BYTES: usize = core::mem::size_of::<Self>();

    /// The most activation bits (`act_bits`) of an int8 model it runs: 12, or 8 for an [`Int8Engine`] of `u8` words
    /// (0: float models only). A model with more is refused by [`Engine::check`] (`Resource::ActivationBits`).
    pub const MAX_ACT_BITS: u32 = B::MAX_ACT_BITS;

    /// A new engine (all zeros; `const`, so it can initialise a `static`).
    pub const fn new() -> Self {
        Engine { geo: Geometry::new(), backend: B::ZERO, agents: [AgentForecast::ZERO; A] }
    }

    /// Checks that `model` fits this engine: its backend runs the model's precision ([`Int8Engine`]: int8 only),
    /// and the widths, head width and nsample fit the capacities.
    pub fn check(&self, model: &Model<'_>) -> Result<(), Error> {
        Self::fits(model)
    }

    /// [`Engine::check`] without an engine (the C ABI checks a model before it places an engine).
    pub(crate) fn fits(model: &Model<'_>) -> Result<(), Error> {
        B::accepts(model)?;
        let c = model.config();
        let need = |resource, capacity: usize, needed: usize| {
            if needed > capacity {
                Err(Error::Capacity { resource, capacity, needed })
            } else {
                Ok(())
            }
        };
        need(Resource::Width, W, c.max_row_width())?;
        need(Resource::HeadWidth, H, c.head)?;
        need(Resource::Nsample, NS, c.nsample)
    }

    /// Debug view of the last forecast's preprocessed points (MODEL.md 2.3-2.6): local positions, surviving
    /// instance index and key frame of each point, in canonical order. Empty before the first forecast; after a
    /// failed one it may hold a partial scene.
    pub fn points(&self) -> (&[[f32; 2]], &[u32], &[u8]) {
        self.geo.points()
    }

    /// Forecasts every agent of `scene` (the build's default kernel, no observer). With [`AnyPrecision`] an int8
    /// model runs on the integer path (docs/QUANTIZATION.md), f32 and f16 models in f32.
    pub fn predict<const SP: usize, const SI: usize>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
    ) -> Result<Prediction<'_>, Error> {
        self.predict_with(&Native, model, scene, &mut NoObserver)
    }

    /// As [`Engine::predict`], reporting every activation to `obs` (an int8 model's dequantized).
    pub fn predict_observed<const SP: usize, const SI: usize, O: Observer>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
        obs: &mut O,
    ) -> Result<Prediction<'_>, Error> {
        self.predict_with(&Native, model, scene, obs)
    }

    /// As [`Engine::predict`] with a chosen kernel and observer.
    pub fn predict_with<const SP: usize, const SI: usize, K: Kernel, O: Observer>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
        obs: &mut O,
    ) -> Result<Prediction<'_>, Error> {
        self.geo.reset();
        self.check(model)?;
        let job = Job { kernel, model, scene, obs };
        let (counters, frame) = self.backend.run::<K, O, I, NS, SP, SI>(&mut self.geo, &mut self.agents, job)?;
        let na = counters.agents;
        Ok(Prediction { agents: self.agents.get(..na).unwrap_or(&[]), counters, frame })
    }
}
