//! The engine: fixed-capacity buffers and the forecast pipeline scene -> preprocess -> 4 x (spatial, temporal) ->
//! head -> output.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::ball_query::Grid;
use crate::blob::Model;
use crate::config::BLOCKS;
use crate::error::{Error, Resource};
use crate::head;
use crate::kernels::{Kernel, Scalar};
use crate::observer::{NoObserver, Observer, Tap};
use crate::output::{AgentForecast, Counters, Prediction};
use crate::preprocess::{self, Frame, Instance, Points};
use crate::quant::engine::{self as qengine, Rows, Shared};
use crate::scene::Scene;
use crate::spatial::{self, Widths};
use crate::temporal;
use crate::voxel_hash::CellTable;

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
pub const DEFAULT_HEAD: usize = 128;

/// The forecasting engine, all memory inside, capacities fixed at compile time:
/// `P` points after the crop, `I` instances, `V` voxels per block, `A` forecast agents, `NS` max nsample,
/// `W` max row width (max(8, C, Cb, 2Cm)), `H` max head width. `size_of::<Engine<..>>()` is all the memory a
/// forecast uses besides a few KiB of stack (docs/ENGINE.md, "Memory").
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
> {
    pos: [[f32; 2]; P],
    feat: [[f32; W]; P],
    pre: [[f32; W]; P],
    mil: [[f32; W]; P],
    ins: [u32; P],
    kt: [u8; P],
    inst: [Instance; I],
    grid: Grid<P>,
    vtable: CellTable<V>,
    vox_of: [u32; P],
    vcount: [u32; V],
    va: [[f32; W]; V],
    ub: [[f32; W]; V],
    wb: [[f32; W]; V],
    tmp: [[f32; W]; 4],
    hid: [[f32; H]; 2],
    agents: [AgentForecast; A],
    q8: Rows<P, V, W>,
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
    > Default for Engine<P, I, V, A, NS, W, H>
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
    > Engine<P, I, V, A, NS, W, H>
{
    /// Bytes of memory the engine occupies (all of it; nothing else is allocated).
    pub const MEMORY_BYTES: usize = core::mem::size_of::<Self>();

    /// A new engine (all zeros; `const`, so it can initialise a `static`).
    pub const fn new() -> Self {
        Engine {
            pos: [[0.0; 2]; P],
            feat: [[0.0; W]; P],
            pre: [[0.0; W]; P],
            mil: [[0.0; W]; P],
            ins: [0; P],
            kt: [0; P],
            inst: [Instance::EMPTY; I],
            grid: Grid::new(),
            vtable: CellTable::new(),
            vox_of: [0; P],
            vcount: [0; V],
            va: [[0.0; W]; V],
            ub: [[0.0; W]; V],
            wb: [[0.0; W]; V],
            tmp: [[0.0; W]; 4],
            hid: [[0.0; H]; 2],
            agents: [AgentForecast::ZERO; A],
            q8: Rows::new(),
            n_points: 0,
        }
    }

    /// Checks that `model` fits this engine's capacities (widths, head width, nsample).
    pub fn check(&self, model: &Model<'_>) -> Result<(), Error> {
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
        let n = self.n_points;
        (self.pos.get(..n).unwrap_or(&[]), self.ins.get(..n).unwrap_or(&[]), self.kt.get(..n).unwrap_or(&[]))
    }

    /// Forecasts every agent of `scene` (portable scalar kernel, no observer). An int8 model runs on the integer
    /// path (docs/QUANTIZATION.md), bit-identical to [`crate::Int8Engine`]; f32 and f16 models in f32.
    pub fn predict<const SP: usize, const SI: usize>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
    ) -> Result<Prediction<'_>, Error> {
        self.predict_with(&Scalar, model, scene, &mut NoObserver)
    }

    /// As [`Engine::predict`], reporting every activation to `obs`.
    pub fn predict_observed<const SP: usize, const SI: usize, O: Observer>(
        &mut self,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
        obs: &mut O,
    ) -> Result<Prediction<'_>, Error> {
        self.predict_with(&Scalar, model, scene, obs)
    }

    /// As [`Engine::predict`] with a chosen kernel and observer.
    pub fn predict_with<const SP: usize, const SI: usize, K: Kernel, O: Observer>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        scene: &Scene<SP, SI>,
        obs: &mut O,
    ) -> Result<Prediction<'_>, Error> {
        self.check(model)?;
        self.n_points = 0;
        if model.is_int8() {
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
            return qengine::run::<K, O, SP, SI, P, V, NS, W, H>(
                kernel,
                model,
                scene,
                sh,
                &mut self.q8,
                &mut self.agents,
                &mut self.n_points,
                obs,
            );
        }
        let target = scene.validate()?;
        let cfg = model.config();
        let (frame, counts): (Frame, preprocess::Counts) = preprocess::run(
            scene,
            target,
            cfg.crop,
            Points {
                pos: &mut self.pos,
                feat: &mut self.feat,
                ins: &mut self.ins,
                kt: &mut self.kt,
                inst: &mut self.inst,
            },
        )?;
        let n = counts.points;
        self.n_points = n;
        for (i, row) in self.feat.iter().enumerate().take(n) {
            obs.row(Tap::Input, i, row.get(..cfg.in_features).unwrap_or(&[]));
        }
        let mut counters = Counters {
            points_used: n,
            points_cropped: counts.cropped,
            instances: counts.instances,
            ..Counters::default()
        };
        let inst = self.inst.get(..counts.instances).unwrap_or(&[]);
        for (b, w) in model.blocks.iter().enumerate().take(BLOCKS) {
            let cin = if b == 0 { cfg.in_features } else { cfg.width };
            let wd = Widths { cin, c: cfg.width, cb: cfg.bottleneck };
            let radius = cfg.radii.get(b).copied().unwrap_or(1.0);
            let voxel = cfg.voxel_sizes.get(b).copied().unwrap_or(1.0);
            let (nv, nb) = spatial::run::<K, O, P, V, NS, W>(
                kernel,
                w,
                b,
                wd,
                radius,
                voxel,
                cfg.nsample,
                n,
                spatial::Buffers {
                    pos: &self.pos,
                    feat: &self.feat,
                    out: &mut self.pre,
                    pt: &mut self.mil,
                    grid: &mut self.grid,
                    vtable: &mut self.vtable,
                    vox_of: &mut self.vox_of,
                    vcount: &mut self.vcount,
                    va: &mut self.va,
                    ub: &mut self.ub,
                    wb: &mut self.wb,
                    tmp: &mut self.tmp,
                },
                obs,
            )?;
            if let (Some(v), Some(k)) = (counters.voxels.get_mut(b), counters.neighbours.get_mut(b)) {
                *v = nv;
                *k = nb;
            }
            temporal::run(
                kernel,
                w,
                b,
                cfg.width,
                cfg.temporal,
                cfg.intervals(),
                n,
                temporal::Buffers {
                    s: &self.pre,
                    o: &mut self.mil,
                    out: &mut self.feat,
                    ins: &self.ins,
                    kt: &self.kt,
                    inst,
                    tmp: &mut self.tmp,
                },
                obs,
            );
        }
        let na = head::run(
            kernel,
            &model.head,
            cfg,
            &self.feat,
            &self.pos,
            inst,
            &frame,
            &mut self.agents,
            &mut self.tmp,
            &mut self.hid,
            obs,
        )?;
        counters.agents = na;
        Ok(Prediction { agents: self.agents.get(..na).unwrap_or(&[]), counters, frame })
    }
}
