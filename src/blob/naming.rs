//! Tensor ids and their MODEL.md section 6 names and shapes.

use core::fmt;

use crate::config::{Config, BLOCKS};

/// Per-block tensor slots (id = block * 32 + slot); MIL interval `j` uses slots `16 + 2j` (weight), `17 + 2j` (bias).
const BLOCK_LAYERS: [&str; 8] =
    ["point", "voxel.proj", "voxel.down", "voxel.conv", "voxel.up", "voxel.to_point", "fuse", "temporal.out"];
const HEAD_LAYERS: [&str; 5] = ["fc1", "fc2", "traj", "disp", "score"];
const HEAD_BASE: u16 = 128;
/// One more than the largest tensor id.
pub(crate) const ID_LIMIT: usize = HEAD_BASE as usize + 2 * HEAD_LAYERS.len();

/// Identifies one tensor of MODEL.md section 6; [`fmt::Display`] writes its name there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TensorId(pub u16);

/// Which layer a tensor belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Slot {
    /// Block `b`, layer index into `BLOCK_LAYERS`.
    Block(usize, usize),
    /// Block `b`, MIL interval `j`.
    Mil(usize, usize),
    /// Head layer index into `HEAD_LAYERS`.
    Head(usize),
}

impl TensorId {
    /// The layer and whether it is the bias, `None` for an id no config has.
    pub(crate) fn decode(self) -> Option<(Slot, bool)> {
        let v = self.0 as usize;
        if v < HEAD_BASE as usize {
            let (b, s) = (v / 32, v % 32);
            let bias = s % 2 == 1;
            if s < 16 {
                Some((Slot::Block(b, s / 2), bias))
            } else {
                Some((Slot::Mil(b, (s - 16) / 2), bias))
            }
        } else {
            let s = v - HEAD_BASE as usize;
            (s < 2 * HEAD_LAYERS.len()).then_some((Slot::Head(s / 2), s % 2 == 1))
        }
    }

    /// True for a bias vector.
    pub fn is_bias(self) -> bool {
        self.decode().is_some_and(|(_, b)| b)
    }

    /// The shape this tensor has under `cfg` (`rank` dims, the rest 0), or `None` if `cfg` has no such tensor.
    pub fn shape(self, cfg: &Config) -> Option<Shape> {
        let (slot, bias) = self.decode()?;
        let (c, cb, cm, h) = (cfg.width, cfg.bottleneck, cfg.temporal, cfg.head);
        let (out, inp) = match slot {
            Slot::Block(b, l) => {
                if b >= BLOCKS {
                    return None;
                }
                let cin = if b == 0 { cfg.in_features } else { c };
                match l {
                    0 => (c, 2 + cin),
                    1 => (c, cin),
                    2 => (cb, c),
                    3 => {
                        return Some(if bias { Shape::new(&[cb]) } else { Shape::new(&[9, cb, cb]) });
                    }
                    4 => (c, cb),
                    5 => (c, c + 2),
                    6 => (c, 2 * c),
                    _ => (c, 4 * cm),
                }
            }
            Slot::Mil(b, j) => {
                if b >= BLOCKS || j >= cfg.n_intervals {
                    return None;
                }
                (cm, if j == 0 { c } else { 2 * cm })
            }
            Slot::Head(l) => match l {
                0 => (h, cfg.head_input()),
                1 => (h, h),
                2 => (cfg.modes * cfg.horizon * 2, h),
                3 => (cfg.modes, h),
                4 if cfg.mode_scores => (cfg.modes, h),
                _ => return None,
            },
        };
        Some(if bias { Shape::new(&[out]) } else { Shape::new(&[out, inp]) })
    }

    /// Every tensor of `cfg`, in id order.
    pub fn all(cfg: &Config) -> impl Iterator<Item = (TensorId, Shape)> + '_ {
        (0..ID_LIMIT as u16).filter_map(move |v| TensorId(v).shape(cfg).map(|s| (TensorId(v), s)))
    }
}

impl fmt::Display for TensorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some((slot, bias)) = self.decode() else {
            return write!(f, "tensor#{}", self.0);
        };
        let suffix = if bias { "bias" } else { "weight" };
        match slot {
            Slot::Block(b, l) => {
                write!(f, "blocks.{b}.{}.{suffix}", BLOCK_LAYERS.get(l).copied().unwrap_or("?"))
            }
            Slot::Mil(b, j) => write!(f, "blocks.{b}.temporal.mil.{j}.{suffix}"),
            Slot::Head(l) => write!(f, "head.{}.{suffix}", HEAD_LAYERS.get(l).copied().unwrap_or("?")),
        }
    }
}

/// A tensor shape (rank 1..=3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Number of dimensions.
    pub rank: usize,
    /// Dimensions (`rank` used, the rest 0).
    pub dims: [usize; 3],
}

impl Shape {
    pub(crate) fn new(d: &[usize]) -> Shape {
        let mut dims = [0; 3];
        for (o, v) in dims.iter_mut().zip(d) {
            *o = *v;
        }
        Shape { rank: d.len().min(3), dims }
    }
    /// The used dimensions.
    pub fn dims(&self) -> &[usize] {
        self.dims.get(..self.rank).unwrap_or(&[])
    }
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }
}
