//! The int8 backend (docs/QUANTIZATION.md): the activations of every block in rows of 8- or 12-bit words, the layers through the
//! tiled integer kernels of `quant/net.rs`. [`crate::Int8Engine`] is the engine with this backend alone (docs/ENGINE.md);
//! [`crate::Engine`] holds it beside the f32 one.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::backend::Arith;
use crate::blob::Model;
use crate::config::IN_FEATURES;
use crate::error::{Error, Resource};
use crate::geometry::Block;
use crate::head::Agents;
use crate::kernels::{Compiled, Kernel};
use crate::observer::Observer;
use crate::quant::ActWord;

use super::net::{self, Rows};

/// Default voxel capacity of the int8 engine (per block; a block has at most as many voxels as points).
pub const INT8_DEFAULT_VOXELS: usize = 4096;
/// Default forecast agent capacity of the int8 engine: 55, above the 54 forecast agents of the densest AV1
/// validation scene, and the most that keeps the engine of 8-bit words under 2 MiB at the other defaults (each
/// agent's forecast is 4,408 bytes; 55 leaves 3,280 bytes).
pub const INT8_DEFAULT_AGENTS: usize = 55;

/// The int8 activation buffers of an engine of `P` points, `V` voxels and row width `W`, one word `T` per
/// activation ([`ActWord`]: `u16` runs 8- and 12-bit models, `u8` 8-bit ones in half the memory): two per-point
/// row arrays that swap roles every block and one per-voxel array (unsigned ReLU outputs, signed input features).
#[derive(Clone, Debug)]
pub struct Int8<const P: usize, const V: usize, const W: usize, T = u16> {
    fa: [[T; W]; P],
    fb: [[T; W]; P],
    xv: [[T; W]; V],
}

impl<const P: usize, const V: usize, const W: usize, const H: usize, T: ActWord> Arith<P, V, W, H>
    for Int8<P, V, W, T>
{
    const ZERO: Self = Int8 { fa: [[T::ZERO; W]; P], fb: [[T::ZERO; W]; P], xv: [[T::ZERO; W]; V] };
    const MAX_ACT_BITS: u32 = T::MAX_BITS;

    fn accepts(model: &Model<'_>) -> Result<(), Error> {
        let bits = model.act_format().bits();
        if !model.is_int8() {
            Err(Error::Capacity { resource: Resource::Precision, capacity: 0, needed: 1 })
        } else if bits > T::MAX_BITS {
            Err(Error::Capacity {
                resource: Resource::ActivationBits,
                capacity: T::MAX_BITS as usize,
                needed: bits as usize,
            })
        } else {
            Ok(())
        }
    }

    #[inline]
    fn input(&mut self, model: &Model<'_>, i: usize, f: &[f32; IN_FEATURES]) {
        if let Some(row) = self.fa.get_mut(i) {
            net::quantize_input(model, f, row);
        }
    }

    fn observe_input<O: Observer>(&self, model: &Model<'_>, n: usize, obs: &mut O) {
        net::observe_input(model, &self.fa, n, obs);
    }

    fn block<K: Kernel, O: Observer, const NS: usize>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        geo: Block<'_, P, V>,
        obs: &mut O,
    ) -> usize {
        // block b reads F_b from one point array and writes F_{b+1} into the other
        let (f, g) = if geo.b % 2 == 0 { (&mut self.fa, &mut self.fb) } else { (&mut self.fb, &mut self.fa) };
        kernel.compiled(BlockJob::<O, T, P, V, W, NS> { model, geo, f, g, xv: &mut self.xv, obs })
    }

    fn head<K: Kernel, O: Observer>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        agents: Agents<'_, '_>,
        obs: &mut O,
    ) -> Result<usize, Error> {
        // F_4 is in `fa` (blocks 0, 2 write `fb`, blocks 1, 3 write `fa`)
        kernel.compiled(HeadJob::<O, T, W, H> {
            model,
            feat: &self.fa,
            scratch: self.fb.as_flattened_mut(),
            agents,
            obs,
        })
    }
}

/// One block of the int8 network (spatial then temporal module) as a [`Compiled`] job: run on the kernel the
/// engine was given, compiled for its instruction set.
struct BlockJob<'a, 'm, 'g, O, T, const P: usize, const V: usize, const W: usize, const NS: usize> {
    model: &'a Model<'m>,
    geo: Block<'g, P, V>,
    f: &'a mut [[T; W]; P],
    g: &'a mut [[T; W]; P],
    xv: &'a mut [[T; W]; V],
    obs: &'a mut O,
}

impl<O: Observer, T: ActWord, const P: usize, const V: usize, const W: usize, const NS: usize> Compiled
    for BlockJob<'_, '_, '_, O, T, P, V, W, NS>
{
    type Out = usize;

    #[cfg_attr(target_arch = "x86_64", inline(always))]
    fn run<K: Kernel>(self, kernel: &K) -> usize {
        let BlockJob { model, mut geo, f, g, xv, obs } = self;
        let rows = Rows { f: &mut *f, g: &mut *g, xv };
        let kept = net::spatial::<K, O, T, P, V, NS, W>(kernel, model, &mut geo, rows, obs);
        net::temporal::<K, O, T, P, V, W>(kernel, model, &geo, g, f, obs);
        kept
    }
}

/// The int8 head on `F_4` as a [`Compiled`] job.
struct HeadJob<'a, 'm, 'g, 'o, O, T, const W: usize, const H: usize> {
    model: &'a Model<'m>,
    feat: &'a [[T; W]],
    /// The other point array, free once the blocks are done.
    scratch: &'a mut [T],
    agents: Agents<'g, 'o>,
    obs: &'a mut O,
}

impl<O: Observer, T: ActWord, const W: usize, const H: usize> Compiled for HeadJob<'_, '_, '_, '_, O, T, W, H> {
    type Out = Result<usize, Error>;

    #[cfg_attr(target_arch = "x86_64", inline(always))]
    fn run<K: Kernel>(self, kernel: &K) -> Result<usize, Error> {
        net::head_run::<K, O, T, W, H>(kernel, self.model, self.feat, self.scratch, self.agents, self.obs)
    }
}
