//! The f32 backend (MODEL.md section 3 in f32; f16 weights are widened as they are read): the reference
//! arithmetic, one row at a time through [`crate::kernels::Kernel::matvec_add`].
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::backend::Arith;
use crate::blob::Model;
use crate::config::IN_FEATURES;
use crate::error::Error;
use crate::geometry::Block;
use crate::head::{self, Agents};
use crate::kernels::Kernel;
use crate::observer::{Observer, Tap};
use crate::{spatial, temporal};

/// The f32 activation buffers of an engine of `P` points, `V` voxels, row width `W` and head width `H`.
#[derive(Clone, Debug)]
pub struct Float<const P: usize, const V: usize, const W: usize, const H: usize> {
    /// `F_b`: the block input (the input features before block 0), then the temporal module's output.
    feat: [[f32; W]; P],
    /// The point layer's feature part, then `S_b`.
    pre: [[f32; W]; P],
    /// The point branch output, then the MIL rows `O`.
    mil: [[f32; W]; P],
    /// `V0`, `V1`, `V2` per voxel.
    va: [[f32; W]; V],
    /// `U` per voxel.
    ub: [[f32; W]; V],
    /// `W2` per voxel.
    wb: [[f32; W]; V],
    tmp: [[f32; W]; 4],
    hid: [[f32; H]; 2],
}

impl<const P: usize, const V: usize, const W: usize, const H: usize> Arith<P, V, W, H> for Float<P, V, W, H> {
    const MAX_ACT_BITS: u32 = 0;
    const ZERO: Self = Float {
        feat: [[0.0; W]; P],
        pre: [[0.0; W]; P],
        mil: [[0.0; W]; P],
        va: [[0.0; W]; V],
        ub: [[0.0; W]; V],
        wb: [[0.0; W]; V],
        tmp: [[0.0; W]; 4],
        hid: [[0.0; H]; 2],
    };

    fn accepts(_model: &Model<'_>) -> Result<(), Error> {
        Ok(())
    }

    #[inline]
    fn input(&mut self, _model: &Model<'_>, i: usize, f: &[f32; IN_FEATURES]) {
        if let Some(row) = self.feat.get_mut(i) {
            for (d, s) in row.iter_mut().zip(f) {
                *d = *s;
            }
        }
    }

    fn observe_input<O: Observer>(&self, model: &Model<'_>, n: usize, obs: &mut O) {
        let k = model.config().in_features;
        for (i, row) in self.feat.iter().enumerate().take(n) {
            obs.row(Tap::Input, i, row.get(..k).unwrap_or(&[]));
        }
    }

    fn block<K: Kernel, O: Observer, const NS: usize>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        geo: Block<'_, P, V>,
        obs: &mut O,
    ) -> usize {
        let cfg = model.config();
        let Some(w) = model.blocks.get(geo.b) else { return 0 };
        let buf = spatial::Buffers {
            feat: &self.feat,
            out: &mut self.pre,
            pt: &mut self.mil,
            va: &mut self.va,
            ub: &mut self.ub,
            wb: &mut self.wb,
            tmp: &mut self.tmp,
        };
        let kept = spatial::run::<K, O, P, V, NS, W>(kernel, w, cfg, &geo, buf, obs);
        let buf = temporal::Buffers {
            s: &self.pre,
            o: &mut self.mil,
            out: &mut self.feat,
            ins: geo.ins,
            kt: geo.kt,
            inst: geo.inst,
            tmp: &mut self.tmp,
        };
        temporal::run(kernel, w, cfg, geo.b, buf, obs);
        kept
    }

    fn head<K: Kernel, O: Observer>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        agents: Agents<'_, '_>,
        obs: &mut O,
    ) -> Result<usize, Error> {
        head::run(kernel, model, &self.feat, agents, &mut self.tmp, &mut self.hid, obs)
    }
}
