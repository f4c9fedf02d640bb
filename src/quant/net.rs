//! The int8 network (docs/QUANTIZATION.md): MODEL.md section 3 with int8 activations, int8 weights, int32
//! accumulators and fixed-point requantization. Floating point only in the geometry (preprocessing, ball-query and
//! in-voxel offsets, once per point or neighbour, quantized at `1 / 127`) and in the dequantization of the head's
//! outputs (metres).
//!
//! Buffers: two per-point int8 row arrays that swap roles every block, one per-voxel int8 row array, and the
//! engine's geometry arrays. Within a block (`F` = the block input, `G` = the other point array):
//!
//! ```text
//! voxel means of F -> X (V0); V1 = proj(V0) in place; U = down(V1) -> G (rows 0..nv, voxels never outnumber points)
//! W2 = conv(U) per voxel (one row), V2 = ReLU(V1 + up(W2)) in place in X
//! per point: pt = max over neighbours of point([off; F_j]), vx = to_point([V2; e]), S = fuse([pt; vx]) -> G
//! temporal: Ft, G means and O in F (F is dead), F_{b+1} = out([Q; O]) -> G (S is dead after the first interval)
//! ```
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::ball_query::{Grid, Neighbours};
use crate::blob::{input_feature_scale, BlockWeights, Model};
use crate::config::{Config, BLOCKS, HORIZON, IN_FEATURES, MAX_MODES, NOW};
use crate::error::{Error, Resource};
use crate::head::{agents, finish};
use crate::kernels::{Kernel, Layer};
use crate::observer::{Observer, Tap};
use crate::output::{AgentForecast, Counters};
use crate::preprocess::{self, raw_feature, Frame, Instance, Points};
use crate::quant::{div_round, quantize, quantize_geo, relu_i8, requantize, sat_i8};
use crate::scatter::for_each_run;
use crate::scene::{Kind, Scene};
use crate::spatial::{voxel_of, CONV_OFFSETS};
use crate::voxel_hash::CellTable;

/// The buffers of the int8 path (owned by an engine).
pub(crate) struct Work<'a, const P: usize, const V: usize, const W: usize> {
    pub pos: &'a mut [[f32; 2]; P],
    pub ins: &'a mut [u32; P],
    pub kt: &'a mut [u8; P],
    pub inst: &'a mut [Instance],
    pub grid: &'a mut Grid<P>,
    pub vtable: &'a mut CellTable<V>,
    pub vox_of: &'a mut [u32; P],
    pub vcount: &'a mut [u32; V],
    pub vorder: &'a mut [u32; P],
    pub fa: &'a mut [[i8; W]; P],
    pub fb: &'a mut [[i8; W]; P],
    pub xv: &'a mut [[i8; W]; V],
}

#[inline]
fn sat32(x: i64) -> i32 {
    x.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

#[inline]
fn head<const W: usize>(r: &[i8; W], n: usize) -> &[i8] {
    r.get(..n).unwrap_or(&[])
}

/// `acc = W x + b` (int32, saturating bias add) for the first `acc.len()` outputs; geometry terms added by the caller.
#[inline]
fn affine<K: Kernel>(kernel: &K, l: &Layer<'_>, parts: &[&[i8]], acc: &mut [i32]) {
    acc.fill(0);
    kernel.matvec_i8(&l.weight, parts, acc);
    for (o, a) in acc.iter_mut().enumerate() {
        *a = a.saturating_add(l.bias.get_i32(o));
    }
}

/// Requantizes channel `o` of `l`'s accumulator to its output scale.
#[inline]
fn rq(l: &Layer<'_>, o: usize, acc: i32) -> i32 {
    let ch = l.q.channel(o);
    requantize(acc, ch.mult, ch.shift)
}

/// `out = ReLU(requant(acc))` as int8.
#[inline]
fn relu_out(l: &Layer<'_>, acc: &[i32], out: &mut [i8]) {
    for (o, (d, &a)) in out.iter_mut().zip(acc).enumerate() {
        *d = relu_i8(rq(l, o, a));
    }
}

/// Reports an int8 row to the observer, dequantized with `scale` (dead code with [`crate::NoObserver`]).
#[inline(always)]
fn tap<O: Observer, const N: usize>(obs: &mut O, t: Tap, i: usize, row: &[i8], scale: f32) {
    let mut buf = [0f32; N];
    for (d, &v) in buf.iter_mut().zip(row) {
        *d = v as f32 * scale;
    }
    obs.row(t, i, buf.get(..row.len()).unwrap_or(&[]));
}

/// Quantizes the input features of every surviving point into `f` (MODEL.md 2.4-2.7, the f32 values of
/// `preprocess::run` rounded at the input scale).
fn input_features<const SP: usize, const SI: usize, const W: usize>(
    scene: &Scene<SP, SI>,
    frame: &Frame,
    crop: f32,
    inst: &[Instance],
    dxdy: f32,
    f: &mut [[i8; W]],
) {
    let mut inv = [0f32; IN_FEATURES];
    for (k, v) in inv.iter_mut().enumerate() {
        *v = 1.0 / input_feature_scale(k, dxdy);
    }
    let infos = scene.instances();
    for ins in inst {
        let Some(info) = infos.get(ins.source as usize) else { continue };
        let xy = scene.xy(info);
        let fr = scene.frames(info);
        let n = xy.len();
        let loc = |k: usize| xy.get(k).map_or([0.0, 0.0], |p| frame.to_local(*p));
        let frm = |k: usize| fr.get(k).copied().unwrap_or(0);
        let mut i = ins.start as usize;
        for k in 0..n {
            let l = loc(k);
            if !(libm::fabsf(l[0]) <= crop && libm::fabsf(l[1]) <= crop) {
                continue;
            }
            let raw = raw_feature(info.kind, k, n, loc, frm);
            let mut v = [0.0f32; IN_FEATURES];
            v[0] = l[0] / crop;
            v[1] = l[1] / crop;
            v[2] = raw[0];
            v[3] = raw[1];
            if info.kind.is_agent() {
                v[4] = (frm(k) as f32 - NOW as f32) / NOW as f32;
            }
            match info.kind {
                Kind::Target => v[5] = 1.0,
                Kind::Agent => v[6] = 1.0,
                Kind::Lane => v[7] = 1.0,
            }
            if let Some(row) = f.get_mut(i) {
                for ((d, s), i) in row.iter_mut().zip(v).zip(inv) {
                    *d = quantize(s, i);
                }
            }
            i += 1;
        }
    }
}

/// Runs the int8 network on `scene`; fills `agents` and returns (points used, counters, frame).
pub(crate) fn predict<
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
    wk: Work<'_, P, V, W>,
    out: &mut [AgentForecast],
    n_points: &mut usize,
    obs: &mut O,
) -> Result<(Counters, Frame), Error> {
    let target = scene.validate()?;
    let cfg = model.config();
    let mut nofeat = [[0f32; 0]; P];
    let (frame, counts) = preprocess::run(
        scene,
        target,
        cfg.crop,
        Points { pos: wk.pos, feat: &mut nofeat, ins: wk.ins, kt: wk.kt, inst: wk.inst },
    )?;
    let n = counts.points;
    *n_points = n;
    let s_in0 = model.blocks[0].point.q.s_in();
    input_features(scene, &frame, cfg.crop, wk.inst.get(..counts.instances).unwrap_or(&[]), s_in0, wk.fa);
    for (i, row) in wk.fa.iter().enumerate().take(n) {
        let mut buf = [0f32; IN_FEATURES];
        for (k, (d, &v)) in buf.iter_mut().zip(row.iter()).enumerate() {
            *d = v as f32 * input_feature_scale(k, s_in0);
        }
        obs.row(Tap::Input, i, &buf);
    }
    let mut counters =
        Counters { points_used: n, points_cropped: counts.cropped, instances: counts.instances, ..Counters::default() };
    let inst = wk.inst.get(..counts.instances).unwrap_or(&[]);
    for (b, w) in model.blocks.iter().enumerate().take(BLOCKS) {
        let (f, g) = if b % 2 == 0 { (&mut *wk.fa, &mut *wk.fb) } else { (&mut *wk.fb, &mut *wk.fa) };
        let geo = Geo {
            pos: wk.pos,
            grid: &mut *wk.grid,
            vtable: &mut *wk.vtable,
            vox_of: &mut *wk.vox_of,
            vcount: &mut *wk.vcount,
            vorder: &mut *wk.vorder,
        };
        let (nv, nb) = spatial::<K, O, P, V, NS, W>(kernel, w, b, cfg, n, geo, f, g, wk.xv, obs)?;
        if let (Some(v), Some(k)) = (counters.voxels.get_mut(b), counters.neighbours.get_mut(b)) {
            *v = nv;
            *k = nb;
        }
        temporal::<K, O, W>(kernel, w, b, cfg, n, wk.ins, wk.kt, inst, g, f, obs);
    }
    // F_4 is in `fa` (blocks 0, 2 write `fb`, blocks 1, 3 write `fa`)
    let na = head_run::<K, O, W, H>(kernel, model, wk.fa, wk.pos, inst, &frame, out, obs)?;
    counters.agents = na;
    Ok((counters, frame))
}

struct Geo<'a, const P: usize, const V: usize> {
    pos: &'a [[f32; 2]; P],
    grid: &'a mut Grid<P>,
    vtable: &'a mut CellTable<V>,
    vox_of: &'a mut [u32; P],
    vcount: &'a mut [u32; V],
    vorder: &'a mut [u32; P],
}

/// The spatial module of block `b`: `F` in `f`, `S_b` into `g`; returns (voxels, kept neighbours).
#[allow(clippy::too_many_arguments)]
fn spatial<K: Kernel, O: Observer, const P: usize, const V: usize, const NS: usize, const W: usize>(
    kernel: &K,
    w: &BlockWeights<'_>,
    b: usize,
    cfg: &Config,
    n: usize,
    geo: Geo<'_, P, V>,
    f: &mut [[i8; W]; P],
    g: &mut [[i8; W]; P],
    xv: &mut [[i8; W]; V],
    obs: &mut O,
) -> Result<(usize, usize), Error> {
    let bt = b as u8;
    let cin = if b == 0 { cfg.in_features } else { cfg.width };
    let (c, cb) = (cfg.width, cfg.bottleneck);
    let radius = cfg.radii.get(b).copied().unwrap_or(1.0);
    let vsize = cfg.voxel_sizes.get(b).copied().unwrap_or(1.0);
    let pos = geo.pos.get(..n).unwrap_or(&[]);
    let mut acc = [0i32; W];
    let mut acc2 = [0i32; W];
    let mut r0 = [0i8; W];
    let mut r1 = [0i8; W];

    // ---- voxels: hash, points grouped by voxel (counting sort), means ----
    geo.vtable.clear();
    for (vo, p) in geo.vox_of.iter_mut().zip(pos) {
        let (key, _) = voxel_of(*p, vsize);
        *vo = geo.vtable.insert(key).map_err(|e| Error::Capacity {
            resource: Resource::Voxels,
            capacity: e.capacity,
            needed: e.capacity + 1,
        })?;
    }
    let nv = geo.vtable.len();
    let vox_of = geo.vox_of.get(..n).unwrap_or(&[]);
    let vc = geo.vcount.get_mut(..nv).unwrap_or(&mut []);
    vc.fill(0);
    for &v in vox_of {
        if let Some(c) = vc.get_mut(v as usize) {
            *c += 1;
        }
    }
    let mut run = 0;
    for c in vc.iter_mut() {
        run += *c;
        *c = run;
    }
    for (i, &v) in vox_of.iter().enumerate().rev() {
        if let Some(c) = vc.get_mut(v as usize) {
            *c -= 1;
            if let Some(o) = geo.vorder.get_mut(*c as usize) {
                *o = i as u32;
            }
        }
    }
    let (proj, down, conv, up) = (&w.proj, &w.down, &w.conv, &w.up);
    let s_f = proj.q.s_in();
    for v in 0..nv {
        let start = vc.get(v).copied().unwrap_or(0) as usize;
        let end = vc.get(v + 1).map_or(n, |&e| e as usize);
        let sum = acc.get_mut(..cin).unwrap_or(&mut []);
        sum.fill(0);
        for &i in geo.vorder.get(start..end).unwrap_or(&[]) {
            if let Some(row) = f.get(i as usize) {
                for (s, &x) in sum.iter_mut().zip(row) {
                    *s += x as i32;
                }
            }
        }
        let cnt = (end - start) as u32;
        for (d, &s) in r0.iter_mut().zip(sum.iter()) {
            *d = sat_i8(div_round(s, cnt));
        }
        tap::<O, W>(obs, Tap::VoxelMean(bt), v, head(&r0, cin), s_f);
        let a = acc.get_mut(..c).unwrap_or(&mut []);
        affine(kernel, proj, &[head(&r0, cin)], a);
        let Some(x) = xv.get_mut(v) else { continue };
        relu_out(proj, a, x.get_mut(..c).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::VoxelProj(bt), v, head(x, c), proj.q.s_out());
        let a = acc.get_mut(..cb).unwrap_or(&mut []);
        affine(kernel, down, &[head(x, c)], a);
        let Some(u) = g.get_mut(v) else { continue };
        relu_out(down, a, u.get_mut(..cb).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::VoxelDown(bt), v, head(u, cb), down.q.s_out());
    }
    // ---- submanifold conv and residual, per voxel ----
    let (am, ash) = up.q.aux();
    for v in 0..nv {
        let a = acc.get_mut(..cb).unwrap_or(&mut []);
        a.fill(0);
        let key = geo.vtable.key(v as u32).unwrap_or([0, 0]);
        for (k, o) in CONV_OFFSETS.iter().enumerate() {
            let nkey = [key[0].wrapping_add(o[0]), key[1].wrapping_add(o[1])];
            let Some(nbv) = geo.vtable.get(nkey) else { continue };
            let Some(u) = g.get(nbv as usize) else { continue };
            kernel.matvec_i8(&conv.weight.row_block(k * cb, cb), &[head(u, cb)], a);
        }
        for (o, x) in a.iter_mut().enumerate() {
            *x = x.saturating_add(conv.bias.get_i32(o));
        }
        relu_out(conv, a, r1.get_mut(..cb).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::VoxelConv(bt), v, head(&r1, cb), conv.q.s_out());
        let z = acc2.get_mut(..c).unwrap_or(&mut []);
        affine(kernel, up, &[head(&r1, cb)], z);
        let Some(x) = xv.get_mut(v) else { continue };
        for (o, (d, &zz)) in x.iter_mut().zip(z.iter()).enumerate() {
            let res = requantize(*d as i32, am, ash);
            *d = relu_i8(rq(up, o, zz).saturating_add(res));
        }
        tap::<O, W>(obs, Tap::VoxelOut(bt), v, head(x, c), up.q.s_out());
    }

    // ---- point branch, voxel -> point, fusion (per point) ----
    geo.grid.build(pos, radius).map_err(|e| Error::Capacity {
        resource: Resource::Points,
        capacity: e.capacity,
        needed: e.capacity + 1,
    })?;
    let (pl, tp, fu) = (&w.point, &w.to_point, &w.fuse);
    let s_pv = pl.q.s_out();
    let mut nb: Neighbours<NS> = Neighbours::new();
    let mut kept = 0;
    let mut pt = [0i8; W];
    let mut vx = [0i8; W];
    // the point layer's bias and geometry weights, decoded once per block
    let mut pgeo = [[0i64; 3]; W];
    for (o, g) in pgeo.iter_mut().enumerate().take(c) {
        let ch = pl.q.channel(o);
        *g = [pl.bias.get_i32(o) as i64, ch.geo[0] as i64, ch.geo[1] as i64];
    }
    for i in 0..n {
        geo.grid.query(pos, i, cfg.nsample, &mut nb);
        kept += nb.as_slice().len();
        let amax = acc2.get_mut(..c).unwrap_or(&mut []);
        amax.fill(i32::MIN);
        for q in nb.as_slice() {
            // MODEL.md 3.1's offset `e / r` (f32), quantized at 1/127
            let qo = [quantize_geo(q.e[0] / radius) as i64, quantize_geo(q.e[1] / radius) as i64];
            let fj = f.get(q.j as usize).map_or(&[][..], |r| head(r, cin));
            let a = acc.get_mut(..c).unwrap_or(&mut []);
            a.fill(0);
            kernel.matvec_i8(&pl.weight, &[&[0, 0], fj], a);
            for ((m, &x), g) in amax.iter_mut().zip(a.iter()).zip(pgeo.iter()) {
                let v = x as i64 + g[0] + g[1] * qo[0] + g[2] * qo[1];
                *m = (*m).max(sat32(v));
            }
        }
        relu_out(pl, amax, pt.get_mut(..c).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::PointBranch(bt), i, head(&pt, c), s_pv);
        let (_, e) = voxel_of(pos.get(i).copied().unwrap_or([0.0; 2]), vsize);
        let qe = [quantize_geo(e[0]) as i64, quantize_geo(e[1]) as i64];
        let v2 = vox_of.get(i).and_then(|&v| xv.get(v as usize)).map_or(&[][..], |r| head(r, c));
        let a = acc.get_mut(..c).unwrap_or(&mut []);
        affine(kernel, tp, &[v2, &[0, 0]], a);
        for (o, x) in a.iter_mut().enumerate() {
            let ch = tp.q.channel(o);
            *x = sat32(*x as i64 + ch.geo[0] as i64 * qe[0] + ch.geo[1] as i64 * qe[1]);
        }
        relu_out(tp, a, vx.get_mut(..c).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::VoxelToPoint(bt), i, head(&vx, c), s_pv);
        let a = acc.get_mut(..c).unwrap_or(&mut []);
        affine(kernel, fu, &[head(&pt, c), head(&vx, c)], a);
        let Some(s) = g.get_mut(i) else { continue };
        relu_out(fu, a, s.get_mut(..c).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::Spatial(bt), i, head(s, c), fu.q.s_out());
    }
    Ok((nv, kept))
}

/// The temporal module of block `b`: `S_b` in `s`, `O` in `o`, `F_{b+1}` into `s`.
#[allow(clippy::too_many_arguments)]
fn temporal<K: Kernel, O: Observer, const W: usize>(
    kernel: &K,
    w: &BlockWeights<'_>,
    b: usize,
    cfg: &Config,
    n: usize,
    ins: &[u32],
    kt: &[u8],
    inst: &[Instance],
    s: &mut [[i8; W]],
    o: &mut [[i8; W]],
    obs: &mut O,
) {
    let bt = b as u8;
    let (c, cm) = (cfg.width, cfg.temporal);
    let mut acc = [0i32; W];
    let mut ft = [0i8; W];
    let o = o.get_mut(..n).unwrap_or(&mut []);
    let mut s_last = 1.0;
    for (j, (&t, layer)) in cfg.intervals().iter().zip(w.mil.iter()).enumerate() {
        s_last = layer.q.s_out();
        for (i, row) in o.iter_mut().enumerate() {
            let a = acc.get_mut(..cm).unwrap_or(&mut []);
            if j == 0 {
                affine(kernel, layer, &[s.get(i).map_or(&[][..], |r| head(r, c))], a);
            } else {
                affine(kernel, layer, &[head(row, 2 * cm)], a);
            }
            relu_out(layer, a, ft.get_mut(..cm).unwrap_or(&mut []));
            for (d, &v) in row.iter_mut().skip(cm).zip(head(&ft, cm)) {
                *d = v;
            }
            tap::<O, W>(obs, Tap::Mil(bt, j as u8), i, head(&ft, cm), s_last);
        }
        let t = t.max(1);
        let key = |i: usize| {
            let ins = ins.get(i).copied().unwrap_or(0) as u64;
            let k = kt.get(i).copied().unwrap_or(0) as u32 / t;
            (ins << 32) | k as u64
        };
        for_each_run(n, key, |a0, e| {
            let rows = o.get_mut(a0..e).unwrap_or(&mut []);
            let sum = acc.get_mut(..cm).unwrap_or(&mut []);
            sum.fill(0);
            for row in rows.iter() {
                for (d, &x) in sum.iter_mut().zip(row.iter().skip(cm)) {
                    *d += x as i32;
                }
            }
            let cnt = rows.len() as u32;
            for (d, &x) in ft.iter_mut().zip(sum.iter()) {
                *d = sat_i8(div_round(x, cnt));
            }
            for row in rows.iter_mut() {
                for (d, &v) in row.iter_mut().zip(head(&ft, cm)) {
                    *d = v;
                }
            }
        });
    }
    let mut pool = [0i8; W];
    let out = &w.out;
    for (q, ins) in inst.iter().enumerate() {
        let rows = o.get(ins.range()).unwrap_or(&[]);
        let p = pool.get_mut(..2 * cm).unwrap_or(&mut []);
        p.fill(i8::MIN);
        for row in rows {
            for (d, &x) in p.iter_mut().zip(row.iter()) {
                *d = (*d).max(x);
            }
        }
        tap::<O, W>(obs, Tap::Pool(bt), q, p, s_last);
        for (k, row) in rows.iter().enumerate() {
            let i = ins.start as usize + k;
            let a = acc.get_mut(..c).unwrap_or(&mut []);
            affine(kernel, out, &[head(&pool, 2 * cm), head(row, 2 * cm)], a);
            let Some(d) = s.get_mut(i) else { continue };
            relu_out(out, a, d.get_mut(..c).unwrap_or(&mut []));
            tap::<O, W>(obs, Tap::Temporal(bt), i, head(d, c), out.q.s_out());
        }
    }
}

/// The head on `F_4` (int8); the trajectories and displacements are dequantized from their int32 accumulators.
#[allow(clippy::too_many_arguments)]
fn head_run<K: Kernel, O: Observer, const W: usize, const H: usize>(
    kernel: &K,
    model: &Model<'_>,
    feat: &[[i8; W]],
    pos: &[[f32; 2]],
    inst: &[Instance],
    frame: &Frame,
    out: &mut [AgentForecast],
    obs: &mut O,
) -> Result<usize, Error> {
    let cfg = model.config();
    let hw = &model.head;
    let (c, h, k) = (cfg.width, cfg.head, cfg.modes.min(MAX_MODES));
    let count = agents(inst).count();
    if count > out.len() {
        return Err(Error::Capacity { resource: Resource::Agents, capacity: out.len(), needed: count });
    }
    let mut sum = [0i32; W];
    let mut gm = [0i8; W];
    let mut acc = [0i32; H];
    let mut h1 = [0i8; H];
    let mut h2 = [0i8; H];
    for (a, ((q, ins), fc)) in agents(inst).zip(out.iter_mut()).enumerate() {
        let rows = feat.get(ins.range()).unwrap_or(&[]);
        let s = sum.get_mut(..c).unwrap_or(&mut []);
        s.fill(0);
        for row in rows {
            for (d, &x) in s.iter_mut().zip(row.iter()) {
                *d += x as i32;
            }
        }
        for (d, &x) in gm.iter_mut().zip(s.iter()) {
            *d = sat_i8(div_round(x, rows.len() as u32));
        }
        tap::<O, W>(obs, Tap::HeadMean, a, head(&gm, c), hw.fc1.q.s_in());
        let ac = acc.get_mut(..h).unwrap_or(&mut []);
        affine(kernel, &hw.fc1, &[head(&gm, c)], ac);
        relu_out(&hw.fc1, ac, h1.get_mut(..h).unwrap_or(&mut []));
        tap::<O, H>(obs, Tap::HeadHidden1, a, h1.get(..h).unwrap_or(&[]), hw.fc1.q.s_out());
        affine(kernel, &hw.fc2, &[h1.get(..h).unwrap_or(&[])], ac);
        relu_out(&hw.fc2, ac, h2.get_mut(..h).unwrap_or(&mut []));
        tap::<O, H>(obs, Tap::HeadHidden2, a, h2.get(..h).unwrap_or(&[]), hw.fc2.q.s_out());
        let x = h2.get(..h).unwrap_or(&[]);
        let mut disp = [0.0f32; MAX_MODES];
        let mut da = [0i32; MAX_MODES];
        let da = da.get_mut(..k).unwrap_or(&mut []);
        affine(kernel, &hw.disp, &[x], da);
        let s_h2 = hw.disp.q.s_in();
        for (o, (d, &v)) in disp.iter_mut().zip(da.iter()).enumerate() {
            *d = v as f32 * (hw.disp.q.w_scale(o) * s_h2);
        }
        obs.row(Tap::HeadDisp, a, disp.get(..k).unwrap_or(&[]));
        let mut raw = [[[0.0f32; 2]; HORIZON]; MAX_MODES];
        let rows = HORIZON * 2;
        for (m, r) in raw.iter_mut().enumerate().take(k) {
            let layer = Layer {
                weight: hw.traj.weight.row_block(m * rows, rows),
                bias: hw.traj.bias.slice(m * rows, rows),
                q: hw.traj.q.slice(m * rows, rows),
            };
            let mut ta = [0i32; HORIZON * 2];
            affine(kernel, &layer, &[x], &mut ta);
            let flat = r.as_flattened_mut();
            for (o, (d, &v)) in flat.iter_mut().zip(ta.iter()).enumerate() {
                *d = v as f32 * (layer.q.w_scale(o) * s_h2);
            }
            obs.row(Tap::HeadTraj, a * k + m, flat);
        }
        finish(fc, q, ins, k, pos, &disp, &raw, frame);
    }
    Ok(count)
}
