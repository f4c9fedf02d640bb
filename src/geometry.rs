//! The precision-independent geometry of a forecast, computed once and read by both arithmetic backends (the f32
//! reference, [`crate::float`], and the int8 product, [`crate::quant::engine`]):
//!
//! - per scene (MODEL.md 2): the preprocessed points (local position, instance and key frame of each point) and the
//!   surviving instances; the input features go to the backend as they are computed ([`Geometry::prepare`]);
//! - per block (MODEL.md 3.1-3.2), the [`Block`] plan: the voxel of each point, the points of each voxel (in point
//!   order), the ball-query grid, the submanifold conv's neighbour voxels ([`Geometry::plan`]).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::ball_query::Grid;
use crate::config::{Config, IN_FEATURES};
use crate::error::{Error, Resource};
use crate::preprocess::{self, Counts, Frame, Instance, Points};
use crate::scene::Scene;
use crate::voxel_hash::{voxel_of, CONV_OFFSETS};
use crate::voxel_hash::{CellTable, TableFull};

/// The geometry buffers of an engine: `P` points, `I` instances, `V` voxels per block.
#[derive(Clone, Debug)]
pub struct Geometry<const P: usize, const I: usize, const V: usize> {
    pos: [[f32; 2]; P],
    ins: [u32; P],
    kt: [u8; P],
    inst: [Instance; I],
    grid: Grid<P>,
    vtable: CellTable<V>,
    vox_of: [u32; P],
    /// First position in `vorder` of each voxel's points.
    vstart: [u32; V],
    /// The points grouped by voxel (counting sort: in point order within a voxel).
    vorder: [u32; P],
    /// Points of the last preprocessed scene.
    n: usize,
}

/// The full voxel table as an engine error.
fn voxels_full(e: TableFull) -> Error {
    Error::Capacity { resource: Resource::Voxels, capacity: e.capacity, needed: e.capacity + 1 }
}

impl<const P: usize, const I: usize, const V: usize> Geometry<P, I, V> {
    /// All zeros (`const`).
    pub const fn new() -> Self {
        Geometry {
            pos: [[0.0; 2]; P],
            ins: [0; P],
            kt: [0; P],
            inst: [Instance::EMPTY; I],
            grid: Grid::new(),
            vtable: CellTable::new(),
            vox_of: [0; P],
            vstart: [0; V],
            vorder: [0; P],
            n: 0,
        }
    }

    /// Forgets the last scene (its points are no longer reported by [`Geometry::points`]).
    pub fn reset(&mut self) {
        self.n = 0;
    }

    /// Local positions, instance index and key frame of the last scene's points (canonical order).
    pub fn points(&self) -> (&[[f32; 2]], &[u32], &[u8]) {
        let n = self.n;
        (self.pos.get(..n).unwrap_or(&[]), self.ins.get(..n).unwrap_or(&[]), self.kt.get(..n).unwrap_or(&[]))
    }

    /// The surviving instances of the last scene (`counts.instances` of them).
    pub fn instances(&self, counts: &Counts) -> &[Instance] {
        self.inst.get(..counts.instances).unwrap_or(&[])
    }

    /// Validates `scene` and runs MODEL.md section 2 on it: the frame, the crop, the per-point arrays; each
    /// surviving point's input features go to `feat(index, features)`.
    pub fn prepare<const SP: usize, const SI: usize>(
        &mut self,
        scene: &Scene<SP, SI>,
        crop: f32,
        feat: impl FnMut(usize, &[f32; IN_FEATURES]),
    ) -> Result<(Frame, Counts), Error> {
        self.n = 0;
        let target = scene.validate()?;
        let out = Points { pos: &mut self.pos, ins: &mut self.ins, kt: &mut self.kt, inst: &mut self.inst };
        let (frame, counts) = preprocess::run(scene, target, crop, out, feat)?;
        self.n = counts.points;
        Ok((frame, counts))
    }

    /// The plan of block `b` over the last scene's points: voxels (slots in order of first point, the points of
    /// each voxel) and the ball-query grid.
    pub fn plan(&mut self, b: usize, cfg: &Config, counts: &Counts) -> Result<Block<'_, P, V>, Error> {
        let n = self.n.min(P);
        let radius = cfg.radii.get(b).copied().unwrap_or(1.0);
        let voxel = cfg.voxel_sizes.get(b).copied().unwrap_or(1.0);
        let pos = self.pos.get(..n).unwrap_or(&[]);
        self.vtable.clear();
        for (vo, p) in self.vox_of.iter_mut().zip(pos) {
            *vo = self.vtable.insert(voxel_of(*p, voxel).0).map_err(voxels_full)?;
        }
        let nv = self.vtable.len();
        // the points of each voxel, by a counting sort (stable: each voxel's points in point order)
        let vox_of = self.vox_of.get(..n).unwrap_or(&[]);
        let vs = self.vstart.get_mut(..nv).unwrap_or(&mut []);
        vs.fill(0);
        for &v in vox_of {
            if let Some(c) = vs.get_mut(v as usize) {
                *c += 1;
            }
        }
        let mut run = 0;
        for c in vs.iter_mut() {
            run += *c;
            *c = run;
        }
        for (i, &v) in vox_of.iter().enumerate().rev() {
            if let Some(c) = vs.get_mut(v as usize) {
                *c -= 1;
                if let Some(o) = self.vorder.get_mut(*c as usize) {
                    *o = i as u32;
                }
            }
        }
        // a grid never has more cells than points (its table holds `P`), so this cannot fail
        self.grid.build(pos, radius).map_err(|e| Error::Capacity {
            resource: Resource::Points,
            capacity: e.capacity,
            needed: e.capacity + 1,
        })?;
        Ok(Block {
            b,
            n,
            radius,
            voxel,
            pos,
            ins: self.ins.get(..n).unwrap_or(&[]),
            kt: self.kt.get(..n).unwrap_or(&[]),
            inst: self.inst.get(..counts.instances).unwrap_or(&[]),
            grid: &self.grid,
            vtable: &self.vtable,
            vox_of: self.vox_of.get_mut(..n).unwrap_or(&mut []),
            vstart: self.vstart.get(..nv).unwrap_or(&[]),
            vorder: self.vorder.get(..n).unwrap_or(&[]),
        })
    }
}

impl<const P: usize, const I: usize, const V: usize> Default for Geometry<P, I, V> {
    fn default() -> Self {
        Self::new()
    }
}

/// The geometry of one block, as both backends read it.
pub struct Block<'a, const P: usize, const V: usize> {
    /// Block index.
    pub b: usize,
    /// Points.
    pub n: usize,
    /// Ball radius, m.
    pub radius: f32,
    /// Voxel size, m.
    pub voxel: f32,
    /// Local positions.
    pub pos: &'a [[f32; 2]],
    /// Instance index of each point.
    pub ins: &'a [u32],
    /// Key frame of each point.
    pub kt: &'a [u8],
    /// Surviving instances.
    pub inst: &'a [Instance],
    /// The ball-query grid over `pos` for `radius`.
    pub grid: &'a Grid<P>,
    vtable: &'a CellTable<V>,
    /// Voxel slot of each point. The int8 backend no longer needs it once it has the voxel means and reuses it as a
    /// per-point scratch index (so that the engine holds no second such array).
    pub vox_of: &'a mut [u32],
    vstart: &'a [u32],
    vorder: &'a [u32],
}

impl<const P: usize, const V: usize> Block<'_, P, V> {
    /// Number of voxels.
    #[inline]
    pub fn voxels(&self) -> usize {
        self.vstart.len()
    }

    /// The points of voxel `v`, ascending.
    #[inline]
    pub fn voxel_points(&self, v: usize) -> &[u32] {
        let start = self.vstart.get(v).copied().unwrap_or(0) as usize;
        let end = self.vstart.get(v + 1).map_or(self.n, |&e| e as usize);
        self.vorder.get(start..end).unwrap_or(&[])
    }

    /// The in-voxel offset embedding `e` of point `i` (MODEL.md 3.2).
    #[inline]
    pub fn in_voxel(&self, i: usize) -> [f32; 2] {
        voxel_of(self.pos.get(i).copied().unwrap_or([0.0; 2]), self.voxel).1
    }

    /// The active voxels of voxel `v`'s 3x3 neighbourhood (itself included) as `(k, slot)`, `k` the conv's kernel
    /// position ([`CONV_OFFSETS`]), ascending.
    #[inline]
    pub fn conv_neighbours(&self, v: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
        let key = self.vtable.key(v as u32).unwrap_or([0, 0]);
        CONV_OFFSETS.iter().enumerate().filter_map(move |(k, o)| {
            let nkey = [key[0].wrapping_add(o[0]), key[1].wrapping_add(o[1])];
            self.vtable.get(nkey).map(|s| (k, s as usize))
        })
    }
}
