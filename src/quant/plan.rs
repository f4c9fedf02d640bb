//! How the int8 writer quantizes each weight: the activation scales a calibration chose ([`ActScales`]) and, per
//! weight, the input and output scales, residual rescale and geometry columns it is quantized for (`plan`).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::naming::Slot;
use crate::config::{Config, BLOCKS, MAX_INTERVALS};
use crate::quant::ActFormat;
use crate::TensorId;

/// Calibrated activation scales of one block (real value = scale * int8 value; docs/QUANTIZATION.md).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BlockScales {
    /// `V1` (projection output).
    pub proj: f32,
    /// `U` (bottleneck down).
    pub down: f32,
    /// `W2` (submanifold conv).
    pub conv: f32,
    /// `V2` (bottleneck output).
    pub vout: f32,
    /// The shared scale of `pt` and `vx`, the two halves of the fusion's input.
    pub pv: f32,
    /// `S_b` (spatial output).
    pub spatial: f32,
    /// `O` after MIL interval `j` (its `Ft` and the group means `G` share it); the first `n_intervals` used.
    pub mil: [f32; MAX_INTERVALS],
    /// `F_{b+1}` (temporal output).
    pub out: f32,
}

/// Every activation scale an int8 blob needs, and the activation format they are scales of.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ActScales {
    /// The integer format the scales were calibrated for (`scale = amax / relu_max`): the blob's `act_bits`.
    pub format: ActFormat,
    /// The input features `F_0`.
    pub input: f32,
    /// Per block.
    pub blocks: [BlockScales; BLOCKS],
    /// Head `h1`.
    pub h1: f32,
    /// Head `h2`.
    pub h2: f32,
}

/// How the int8 writer quantizes one weight: its input and output scales, the optional residual rescale
/// (`voxel.up`), and the first of its two geometry columns.
pub(crate) struct LayerPlan {
    /// Scale of the input activation.
    pub s_in: f64,
    /// Scale of the output activation (0: dequantized output).
    pub s_out: f64,
    /// The residual rescale (`voxel.up`: `V1` scale over `V2` scale).
    pub aux: Option<f64>,
    /// The first of the two geometry columns.
    pub geo: Option<usize>,
    /// Block 0's layers on `F_0`: the first column of the 8 input features (their scales are folded into the
    /// weights, docs/QUANTIZATION.md).
    pub feat0: Option<usize>,
}

/// The scale of input feature `k` (MODEL.md 2.7) in activation format `a`: `dxdy` for the displacement / direction
/// features 2 and 3, the fixed `1 / signed_max` (`1/127`, `1/2047`) for the others, which are bounded by `[-1, 1]`
/// by construction.
pub fn input_feature_scale(k: usize, dxdy: f32, a: ActFormat) -> f32 {
    if k == 2 || k == 3 {
        dxdy
    } else {
        1.0 / a.signed_max() as f32
    }
}

/// How weight `id` of `cfg` is quantized under the activation scales `a`; `None` for a bias or an unknown id.
pub(crate) fn plan(id: TensorId, cfg: &Config, a: &ActScales) -> Option<LayerPlan> {
    let (slot, bias) = id.decode()?;
    if bias {
        return None;
    }
    let p =
        |s_in: f32, s_out: f32| LayerPlan { s_in: s_in as f64, s_out: s_out as f64, aux: None, geo: None, feat0: None };
    Some(match slot {
        Slot::Block(b, l) => {
            let bs = a.blocks.get(b)?;
            let s_f = if b == 0 { a.input } else { a.blocks.get(b - 1)?.out };
            match l {
                0 if b == 0 => LayerPlan { geo: Some(0), feat0: Some(2), ..p(s_f, bs.pv) },
                0 => LayerPlan { geo: Some(0), ..p(s_f, bs.pv) },
                1 if b == 0 => LayerPlan { feat0: Some(0), ..p(s_f, bs.proj) },
                1 => p(s_f, bs.proj),
                2 => p(bs.proj, bs.down),
                3 => p(bs.down, bs.conv),
                4 => LayerPlan { aux: Some(bs.proj as f64 / bs.vout as f64), ..p(bs.conv, bs.vout) },
                5 => LayerPlan { geo: Some(cfg.width), ..p(bs.vout, bs.pv) },
                6 => p(bs.pv, bs.spatial),
                _ => p(*bs.mil.get(cfg.n_intervals.checked_sub(1)?)?, bs.out),
            }
        }
        Slot::Mil(b, j) => {
            let bs = a.blocks.get(b)?;
            let s_in = if j == 0 { bs.spatial } else { *bs.mil.get(j - 1)? };
            p(s_in, *bs.mil.get(j)?)
        }
        Slot::Head(l) => {
            let s_f4 = a.blocks.get(BLOCKS - 1)?.out;
            match l {
                0 => p(s_f4, a.h1),
                1 => p(a.h1, a.h2),
                _ => p(a.h2, 0.0),
            }
        }
    })
}

/// Every scale `cfg` uses is finite and positive.
pub(crate) fn act_scales_ok(cfg: &Config, a: &ActScales) -> bool {
    let ok = |v: f32| v.is_finite() && v > 0.0;
    ok(a.input)
        && ok(a.h1)
        && ok(a.h2)
        && a.blocks.iter().all(|b| {
            [b.proj, b.down, b.conv, b.vout, b.pv, b.spatial, b.out].into_iter().all(ok)
                && b.mil.iter().take(cfg.n_intervals).all(|&m| ok(m))
        })
}
