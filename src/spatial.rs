//! MODEL.md 3.1-3.2: the spatial module of one block (point branch, voxel branch, fusion).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::ball_query::Neighbours;
use crate::blob::BlockWeights;
use crate::config::Config;
use crate::geometry::Block;
use crate::kernels::{linear, relu_in_place, Kernel};
use crate::observer::{Observer, Tap};
use crate::scatter::copy;

/// Buffers the spatial module works in (owned by the f32 backend).
pub(crate) struct Buffers<'a, const W: usize> {
    /// `F_b` (input).
    pub feat: &'a [[f32; W]],
    /// Feature part of the point layer, then the output `S_b`.
    pub out: &'a mut [[f32; W]],
    /// Point branch output `pt`.
    pub pt: &'a mut [[f32; W]],
    /// `V0`, `V1`, `V2` per voxel.
    pub va: &'a mut [[f32; W]],
    /// `U` per voxel.
    pub ub: &'a mut [[f32; W]],
    /// `W2` per voxel.
    pub wb: &'a mut [[f32; W]],
    /// Scratch rows.
    pub tmp: &'a mut [[f32; W]; 4],
}

#[inline]
fn head<const W: usize>(r: &[f32; W], n: usize) -> &[f32] {
    r.get(..n).unwrap_or(&[])
}
#[inline]
fn head_mut<const W: usize>(r: &mut [f32; W], n: usize) -> &mut [f32] {
    r.get_mut(..n).unwrap_or(&mut [])
}

/// Runs the spatial module (f32) of block `geo.b` on its plan; returns the number of kept neighbours.
pub(crate) fn run<K: Kernel, O: Observer, const P: usize, const V: usize, const NS: usize, const W: usize>(
    kernel: &K,
    w: &BlockWeights<'_>,
    cfg: &Config,
    geo: &Block<'_, P, V>,
    buf: Buffers<'_, W>,
    obs: &mut O,
) -> usize {
    let (b, n, radius) = (geo.b, geo.n, geo.radius);
    let cin = if b == 0 { cfg.in_features } else { cfg.width };
    let (c, cb) = (cfg.width, cfg.bottleneck);
    let bt = b as u8;
    let pos = geo.pos;
    let [t0, t1, t2, t3] = buf.tmp;

    // ---- point branch ----
    // feature part `Wp[:, 2:] F_j` once per point (the offset columns get a zero input)
    for (o, f) in buf.out.iter_mut().zip(buf.feat).take(n) {
        let o = head_mut(o, c);
        o.fill(0.0);
        kernel.matvec_add(&w.point.weight, &[&[0.0, 0.0], head(f, cin)], o);
    }
    for (ch, ((a, bb), bias)) in t0.iter_mut().zip(t1.iter_mut()).zip(w.point.bias.iter()).enumerate().take(c) {
        *a = w.point.weight.get(ch, 0);
        *bb = w.point.weight.get(ch, 1);
        if let Some(v) = t2.get_mut(ch) {
            *v = bias;
        }
    }
    let mut nb: Neighbours<NS> = Neighbours::new();
    let mut kept = 0;
    for (i, pt) in buf.pt.iter_mut().enumerate().take(n) {
        geo.grid.query(pos, i, cfg.nsample, &mut nb);
        let pt = head_mut(pt, c);
        kept += nb.as_slice().len();
        pt.fill(0.0); // ReLU outputs are >= 0 and i is its own neighbour: 0 is neutral for the max
        for q in nb.as_slice() {
            let (ox, oy) = (q.e[0] / radius, q.e[1] / radius);
            let pre = buf.out.get(q.j as usize).map_or(&[][..], |r| head(r, c));
            for ((((m, &p), &w0), &w1), &bias) in pt.iter_mut().zip(pre).zip(t0.iter()).zip(t1.iter()).zip(t2.iter()) {
                let v = (ox * w0 + oy * w1) + p + bias;
                *m = m.max(v);
            }
        }
        obs.row(Tap::PointBranch(bt), i, pt);
    }

    // ---- voxel branch ----
    let nv = geo.voxels();
    for (v, row) in buf.va.iter_mut().enumerate().take(nv) {
        // the voxel mean `V0`: the sum in point order, divided by the count
        let mean = head_mut(row, cin);
        mean.fill(0.0);
        let members = geo.voxel_points(v);
        for f in members.iter().filter_map(|&i| buf.feat.get(i as usize)) {
            for (d, s) in mean.iter_mut().zip(f) {
                *d += *s;
            }
        }
        let d = members.len().max(1) as f32;
        for x in mean.iter_mut() {
            *x /= d;
        }
        obs.row(Tap::VoxelMean(bt), v, head(row, cin));
        let t = head_mut(t0, c);
        linear(kernel, &w.proj, &[head(row, cin)], t, true);
        copy(head_mut(row, c), t);
        obs.row(Tap::VoxelProj(bt), v, t);
    }
    for (v, (row, u)) in buf.va.iter().zip(buf.ub.iter_mut()).enumerate().take(nv) {
        let u = head_mut(u, cb);
        linear(kernel, &w.down, &[head(row, c)], u, true);
        obs.row(Tap::VoxelDown(bt), v, u);
    }
    for (v, out) in buf.wb.iter_mut().enumerate().take(nv) {
        let out = head_mut(out, cb);
        out.fill(0.0);
        for (k, nbv) in geo.conv_neighbours(v) {
            let Some(u) = buf.ub.get(nbv) else { continue };
            kernel.matvec_add(&w.conv.weight.row_block(k * cb, cb), &[head(u, cb)], out);
        }
        for (o, bias) in out.iter_mut().zip(w.conv.bias.iter()) {
            *o += bias;
        }
        relu_in_place(out);
        obs.row(Tap::VoxelConv(bt), v, out);
    }
    for (v, (row, w2)) in buf.va.iter_mut().zip(buf.wb.iter()).enumerate().take(nv) {
        let z = head_mut(t0, c);
        linear(kernel, &w.up, &[head(w2, cb)], z, false);
        for (a, zz) in head_mut(row, c).iter_mut().zip(z.iter()) {
            *a = (*a + *zz).max(0.0);
        }
        obs.row(Tap::VoxelOut(bt), v, head(row, c));
    }

    // ---- voxel -> point, fusion ----
    for (i, (vo, (out, pt))) in geo.vox_of.iter().zip(buf.out.iter_mut().zip(buf.pt.iter())).enumerate() {
        let e = geo.in_voxel(i);
        let v2 = buf.va.get(*vo as usize).map_or(&[][..], |r| head(r, c));
        let vx = head_mut(t0, c);
        linear(kernel, &w.to_point, &[v2, &e], vx, true);
        obs.row(Tap::VoxelToPoint(bt), i, vx);
        let s = head_mut(t3, c);
        linear(kernel, &w.fuse, &[head(pt, c), vx], s, true);
        copy(head_mut(out, c), s);
        obs.row(Tap::Spatial(bt), i, s);
    }
    kept
}
