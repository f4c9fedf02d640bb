//! The int8 network (docs/QUANTIZATION.md): MODEL.md section 3 with 8-bit activations (every ReLU output
//! unsigned `0..=255`, the input features signed int8), int8 weights, int32 accumulators and fixed-point
//! requantization. Floating point only in the geometry (preprocessing, ball-query and
//! in-voxel offsets, once per point or neighbour, quantized at `1 / 127`) and in the dequantization of the head's
//! outputs (metres).
//!
//! Buffers: two per-point 8-bit row arrays that swap roles every block, one per-voxel 8-bit row array, and the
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
use crate::kernels::{padded, Kernel, Layer, Matrix, TILE};
use crate::observer::{Observer, Tap};
use crate::output::{AgentForecast, Counters};
use crate::preprocess::{self, raw_feature, Frame, Instance, Points};
use crate::quant::{div_round, quantize, quantize_geo, relu_u8, requantize, sat_i8};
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
    pub fa: &'a mut [[u8; W]; P],
    pub fb: &'a mut [[u8; W]; P],
    pub xv: &'a mut [[u8; W]; V],
}

#[inline]
fn sat32(x: i64) -> i32 {
    x.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

#[inline]
fn head<const W: usize>(r: &[u8; W], n: usize) -> &[u8] {
    r.get(..n).unwrap_or(&[])
}

/// Widest input [`affine`] widens on the stack (the head's layers: `C`, `H`).
const AFFINE_MAX: usize = 512;

/// `acc = W x + b` (int32, saturating bias add) for the first `acc.len()` outputs, `x` the concatenation of
/// `parts` (unsigned ReLU outputs); geometry terms added by the caller. The input goes through the tile kernel
/// (one row) in pieces of up to [`AFFINE_MAX`] columns widened on the stack.
#[inline]
fn affine<K: Kernel>(kernel: &K, l: &Layer<'_>, parts: &[&[u8]], acc: &mut [i32]) {
    acc.fill(0);
    let mut x = [0i16; AFFINE_MAX];
    let rows = acc.len();
    let (mut k0, mut k) = (0, 0);
    let mut run = |x: &mut [i16; AFFINE_MAX], k0: usize, k: usize| {
        kernel.tile_i8::<1>(&l.weight, k0, x, AFFINE_MAX, padded(k), acc, rows, rows);
        x.fill(0);
    };
    for part in parts {
        for &v in part.iter() {
            if let Some(d) = x.get_mut(k) {
                *d = v as i16;
            }
            k += 1;
            if k == AFFINE_MAX {
                run(&mut x, k0, k);
                (k0, k) = (k0 + AFFINE_MAX, 0);
            }
        }
    }
    if k > 0 {
        run(&mut x, k0, k);
    }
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

/// `out = ReLU(requant(acc))` as uint8.
#[inline]
fn relu_out(l: &Layer<'_>, acc: &[i32], out: &mut [u8]) {
    for (o, (d, &a)) in out.iter_mut().zip(acc).enumerate() {
        *d = relu_u8(rq(l, o, a));
    }
}

/// How an activation row's bytes are read: every ReLU output (and every mean or max of ReLU outputs) is unsigned
/// 8-bit, `0..=255`; the network's input features (and block 0's voxel means of them) are signed int8.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Act {
    /// `u8`, `0..=255`.
    U8,
    /// `i8` in two's complement, `-128..=127`.
    I8,
}

impl Act {
    /// The stored byte's value.
    #[inline(always)]
    fn widen(self, v: u8) -> i16 {
        match self {
            Act::U8 => v as i16,
            Act::I8 => v as i8 as i16,
        }
    }

    /// `x` saturated to this format, as its byte.
    #[inline(always)]
    fn store(self, x: i32) -> u8 {
        match self {
            Act::U8 => relu_u8(x),
            Act::I8 => sat_i8(x) as u8,
        }
    }
}

/// Reports a row of ReLU outputs (unsigned) to the observer, dequantized with `scale` (dead code with
/// [`crate::NoObserver`]).
#[inline(always)]
fn tap<O: Observer, const N: usize>(obs: &mut O, t: Tap, i: usize, row: &[u8], scale: f32) {
    tap_as::<O, N>(obs, t, i, row, scale, Act::U8);
}

/// [`tap`] for a row stored in format `fmt`.
#[inline(always)]
fn tap_as<O: Observer, const N: usize>(obs: &mut O, t: Tap, i: usize, row: &[u8], scale: f32, fmt: Act) {
    let mut buf = [0f32; N];
    for (d, &v) in buf.iter_mut().zip(row) {
        *d = fmt.widen(v) as f32 * scale;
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
    f: &mut [[u8; W]],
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
                    *d = quantize(s, i) as u8;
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
            *d = Act::I8.widen(v) as f32 * input_feature_scale(k, s_in0);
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

/// A tile of rows (points or voxels) for the int8 tile kernel: each row's input widened to i16 (up to `2 W`
/// values, at stride `2 W`), and the int32 accumulators (stride `W`).
struct Tile<const W: usize> {
    x: [[i16; W]; 2 * TILE],
    acc: [[i32; W]; TILE],
}

impl<const W: usize> Tile<W> {
    fn new() -> Self {
        Tile { x: [[0; W]; 2 * TILE], acc: [[0; W]; TILE] }
    }

    /// Widens the concatenation of `parts` into input row `p` and returns the columns to multiply: the inputs,
    /// zero padded to a multiple of [`KSTEP`](crate::kernels::KSTEP) where the row has room.
    #[inline]
    fn put(&mut self, p: usize, parts: &[&[u8]]) -> usize {
        self.put_as(p, parts, Act::U8)
    }

    /// [`Tile::put`] for rows stored in format `fmt`.
    #[inline]
    fn put_as(&mut self, p: usize, parts: &[&[u8]], fmt: Act) -> usize {
        let stride = 2 * W;
        let Some(row) = self.x.as_flattened_mut().get_mut(p * stride..(p + 1) * stride) else { return 0 };
        let mut k = 0;
        for part in parts {
            let dst = row.iter_mut().skip(k).zip(part.iter());
            match fmt {
                Act::U8 => dst.for_each(|(d, &v)| *d = v as i16),
                Act::I8 => dst.for_each(|(d, &v)| *d = v as i8 as i16),
            }
            k += part.len();
        }
        let k = k.min(stride);
        let kp = padded(k).min(stride);
        for d in row.iter_mut().take(kp).skip(k) {
            *d = 0;
        }
        kp
    }

    /// `acc[p][..rows] += W[.., k0 .. k0 + kp] x[p]` for rows `p < m` of the tile (exact).
    #[inline]
    fn mul<K: Kernel>(&mut self, kernel: &K, w: &Matrix<'_>, k0: usize, kp: usize, m: usize, rows: usize) {
        let (xs, acc) = (self.x.as_flattened(), self.acc.as_flattened_mut());
        let rows = rows.min(W);
        if m == TILE {
            kernel.tile_i8::<TILE>(w, k0, xs, 2 * W, kp, acc, W, rows);
        } else {
            for p in 0..m {
                let x = xs.get(p * 2 * W..).unwrap_or(&[]);
                let a = acc.get_mut(p * W..).unwrap_or(&mut []);
                kernel.tile_i8::<1>(w, k0, x, 2 * W, kp, a, W, rows);
            }
        }
    }

    /// `acc[p][..rows] = W[.., k0 .. k0 + kp] x[p] + b` (saturating bias add) for rows `p < m`.
    #[inline]
    fn dense<K: Kernel>(&mut self, kernel: &K, l: &Layer<'_>, pre: &Pre<W>, kp: usize, m: usize, rows: usize) {
        for a in self.acc.iter_mut().take(m) {
            a.fill(0);
        }
        self.mul(kernel, &l.weight, 0, kp, m, rows);
        self.bias(pre, m, rows);
    }

    /// Adds the bias to the first `m` accumulator rows (saturating).
    #[inline]
    fn bias(&mut self, pre: &Pre<W>, m: usize, rows: usize) {
        for a in self.acc.iter_mut().take(m) {
            for (x, &b) in a.iter_mut().zip(pre.bias.iter()).take(rows) {
                *x = x.saturating_add(b);
            }
        }
    }

    /// Accumulator row `p`, its first `rows` values.
    #[inline]
    fn acc(&self, p: usize, rows: usize) -> &[i32] {
        self.acc.get(p).and_then(|a| a.get(..rows)).unwrap_or(&[])
    }
}

/// A layer's per-output-channel integers, decoded from the blob once per block: bias, multiplier, shift, and
/// whether every channel takes [`requantize_right`] (multiplier `>= 0`, shift `<= 0`: the blob's validation
/// allows only multipliers `>= 0`, and the converter's shifts are right shifts for every layer of a trained model).
struct Pre<const W: usize> {
    bias: [i32; W],
    mult: [i32; W],
    shift: [i32; W],
    /// `-shift` where `right`.
    e: [u32; W],
    right: bool,
}

impl<const W: usize> Pre<W> {
    fn of(l: &Layer<'_>) -> Self {
        let mut p = Pre { bias: [0; W], mult: [0; W], shift: [0; W], e: [0; W], right: true };
        for (o, (((b, m), s), e)) in
            p.bias.iter_mut().zip(p.mult.iter_mut()).zip(p.shift.iter_mut()).zip(p.e.iter_mut()).enumerate()
        {
            let ch = l.q.channel(o);
            (*b, *m, *s) = (l.bias.get_i32(o), ch.mult, ch.shift.clamp(-31, 31));
            *e = (*s).min(0).unsigned_abs();
            p.right &= *m >= 0 && *s <= 0;
        }
        p
    }

    /// Requantizes `acc` channel by channel into `out` (as [`requantize`]).
    #[inline]
    fn rq(&self, acc: &[i32], out: &mut [i32]) {
        if self.right {
            for (((d, &a), &m), &e) in out.iter_mut().zip(acc).zip(self.mult.iter()).zip(self.e.iter()) {
                *d = requantize_right(a, m, e);
            }
        } else {
            for (((d, &a), &m), &s) in out.iter_mut().zip(acc).zip(self.mult.iter()).zip(self.shift.iter()) {
                *d = requantize(a, m, s);
            }
        }
    }

    /// `out = ReLU(requant(acc))` as uint8.
    #[inline]
    fn relu_out(&self, acc: &[i32], out: &mut [u8]) {
        let mut r = [0i32; W];
        self.rq(acc, &mut r);
        for (d, &v) in out.iter_mut().zip(r.iter()).take(acc.len()) {
            *d = relu_u8(v);
        }
    }
}

/// [`requantize`]`(x, mult, -(e as i32))` for `mult >= 0` and `e <= 31`, bit for bit, written without branches so
/// that the per-channel loop vectorises: the high multiply with its nudge, the division by `2^31` toward zero,
/// then the rounding right shift by `e` (ties away from zero). `mult >= 0` rules out `srdhm`'s one saturating
/// case (`i32::MIN * i32::MIN`). Tested against [`requantize`] in this module's tests.
#[inline(always)]
fn requantize_right(x: i32, mult: i32, e: u32) -> i32 {
    let e = e.min(31);
    let ab = x as i64 * mult as i64;
    let neg = ab >> 63; // 0 or -1
    let t = ab + ((1i64 << 30) + (neg & (1 - (1i64 << 31))));
    let hi = ((t + ((t >> 63) & ((1i64 << 31) - 1))) >> 31) as i32;
    let mask = ((1i64 << e) - 1) as i32;
    let rem = hi & mask;
    let thr = (mask >> 1) + ((hi >> 31) & 1);
    (hi >> e) + i32::from(rem > thr)
}

/// The point layer's feature part `Wp[:, 2:] F_j` of every point, kept in `count` slots laid over the free end of
/// a row buffer (4 bytes per value, little-endian): a ring over the points' positions in the grid's row order
/// (the point branch in [`spatial`] computes ahead and reads behind; a part that is not in the ring is recomputed
/// per neighbour). In the fast case (bounded bias and geometry weights, so that no sum can overflow i32) a slot
/// holds the part plus the bias; otherwise the part alone, and the bias is added in i64 as before.
struct Parts<'s> {
    slots: &'s mut [u8],
    size: usize,
    count: usize,
}

impl Parts<'_> {
    #[inline]
    fn slot(&mut self, j: usize) -> Option<&mut [u8]> {
        let k = j.checked_rem(self.count)?;
        self.slots.get_mut(k * self.size..(k + 1) * self.size)
    }
}

#[inline]
fn put_i32(d: &mut [u8], v: i32) {
    for (d, b) in d.iter_mut().zip(v.to_le_bytes()) {
        *d = b;
    }
}

#[inline]
fn get_i32(c: &[u8]) -> i32 {
    match *c {
        [a, b, d, e, ..] => i32::from_le_bytes([a, b, d, e]),
        _ => 0,
    }
}

/// One neighbour's term of the point branch's max, MODEL.md 3.1:
/// `m[o] = max(m[o], sat32(part[o] + bias[o] + geo[o][0] qo[0] + geo[o][1] qo[1]))`, in i64.
#[inline]
fn neighbour_max(m: &mut [i32], part: &[i32], geo: &[[i32; 2]], bias: &[i32], qo: [i32; 2]) {
    for (((m, &x), gw), &b) in m.iter_mut().zip(part).zip(geo).zip(bias) {
        let v = x as i64 + b as i64 + gw[0] as i64 * qo[0] as i64 + gw[1] as i64 * qo[1] as i64;
        *m = (*m).max(sat32(v));
    }
}

/// [`neighbour_max`] when no sum can leave i32 (`part` already holds the bias, `|part| < 2^29`, the geometry
/// weights fit i16, `|qo| <= 127`): the same values in i32 arithmetic, which vectorises (`pmaddwd` for the two
/// geometry products).
#[inline]
fn neighbour_max_fast(m: &mut [i32], part: &[i32], geo: &[[i16; 2]], qo: [i32; 2]) {
    let (q0, q1) = (qo[0] as i16 as i32, qo[1] as i16 as i32);
    for ((m, &x), gw) in m.iter_mut().zip(part).zip(geo) {
        let v = x + (gw[0] as i32 * q0 + gw[1] as i32 * q1);
        *m = (*m).max(v);
    }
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
    f: &mut [[u8; W]; P],
    g: &mut [[u8; W]; P],
    xv: &mut [[u8; W]; V],
    obs: &mut O,
) -> Result<(usize, usize), Error> {
    let bt = b as u8;
    let cin = if b == 0 { cfg.in_features } else { cfg.width };
    // the block's input: block 0's are the signed input features, the others a temporal module's ReLU output
    let fmt = if b == 0 { Act::I8 } else { Act::U8 };
    let (c, cb) = (cfg.width, cfg.bottleneck);
    let radius = cfg.radii.get(b).copied().unwrap_or(1.0);
    let vsize = cfg.voxel_sizes.get(b).copied().unwrap_or(1.0);
    let pos = geo.pos.get(..n).unwrap_or(&[]);
    let mut t: Tile<W> = Tile::new();
    let mut sum = [0i32; W];
    let mut r0 = [0u8; W];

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
    let (pproj, pdown, pconv, pup) = (Pre::<W>::of(proj), Pre::<W>::of(down), Pre::<W>::of(conv), Pre::<W>::of(up));
    let s_f = proj.q.s_in();
    for v0 in (0..nv).step_by(TILE) {
        let m = (nv - v0).min(TILE);
        let mut kp = 0;
        for p in 0..m {
            let v = v0 + p;
            let start = vc.get(v).copied().unwrap_or(0) as usize;
            let end = vc.get(v + 1).map_or(n, |&e| e as usize);
            let s = sum.get_mut(..cin).unwrap_or(&mut []);
            s.fill(0);
            for &i in geo.vorder.get(start..end).unwrap_or(&[]) {
                if let Some(row) = f.get(i as usize) {
                    for (s, &x) in s.iter_mut().zip(row) {
                        *s += fmt.widen(x) as i32;
                    }
                }
            }
            let cnt = (end - start) as u32;
            for (d, &s) in r0.iter_mut().zip(s.iter()) {
                *d = fmt.store(div_round(s, cnt));
            }
            tap_as::<O, W>(obs, Tap::VoxelMean(bt), v, head(&r0, cin), s_f, fmt);
            kp = t.put_as(p, &[head(&r0, cin)], fmt);
        }
        t.dense(kernel, proj, &pproj, kp, m, c);
        for p in 0..m {
            let Some(x) = xv.get_mut(v0 + p) else { continue };
            pproj.relu_out(t.acc(p, c), x.get_mut(..c).unwrap_or(&mut []));
            tap::<O, W>(obs, Tap::VoxelProj(bt), v0 + p, head(x, c), proj.q.s_out());
            kp = t.put(p, &[head(x, c)]);
        }
        t.dense(kernel, down, &pdown, kp, m, cb);
        for p in 0..m {
            let Some(u) = g.get_mut(v0 + p) else { continue };
            pdown.relu_out(t.acc(p, cb), u.get_mut(..cb).unwrap_or(&mut []));
            tap::<O, W>(obs, Tap::VoxelDown(bt), v0 + p, head(u, cb), down.q.s_out());
        }
    }
    // ---- submanifold conv and residual, per voxel ----
    let (am, ash) = up.q.aux();
    let ash = ash.clamp(-31, 31);
    let aux_right = am >= 0 && ash <= 0;
    for v0 in (0..nv).step_by(TILE) {
        let m = (nv - v0).min(TILE);
        let mut kp = 0;
        for p in 0..m {
            let v = v0 + p;
            if let Some(a) = t.acc.get_mut(p) {
                a.fill(0);
            }
            let key = geo.vtable.key(v as u32).unwrap_or([0, 0]);
            for (k, o) in CONV_OFFSETS.iter().enumerate() {
                let nkey = [key[0].wrapping_add(o[0]), key[1].wrapping_add(o[1])];
                let Some(nbv) = geo.vtable.get(nkey) else { continue };
                let Some(u) = g.get(nbv as usize) else { continue };
                let kq = t.put(p, &[head(u, cb)]);
                let xs = t.x.as_flattened().get(p * 2 * W..).unwrap_or(&[]);
                let a = t.acc.as_flattened_mut().get_mut(p * W..).unwrap_or(&mut []);
                kernel.tile_i8::<1>(&conv.weight.row_block(k * cb, cb), 0, xs, 2 * W, kq, a, W, cb);
            }
        }
        t.bias(&pconv, m, cb);
        for p in 0..m {
            pconv.relu_out(t.acc(p, cb), r0.get_mut(..cb).unwrap_or(&mut []));
            tap::<O, W>(obs, Tap::VoxelConv(bt), v0 + p, head(&r0, cb), conv.q.s_out());
            kp = t.put(p, &[head(&r0, cb)]);
        }
        t.dense(kernel, up, &pup, kp, m, c);
        for p in 0..m {
            let Some(x) = xv.get_mut(v0 + p) else { continue };
            let mut z = [0i32; W];
            pup.rq(t.acc(p, c), &mut z);
            for (d, &zz) in x.iter_mut().zip(z.iter()).take(c) {
                let res = if aux_right {
                    requantize_right(*d as i32, am, ash.unsigned_abs())
                } else {
                    requantize(*d as i32, am, ash)
                };
                *d = relu_u8(zz.saturating_add(res));
            }
            tap::<O, W>(obs, Tap::VoxelOut(bt), v0 + p, head(x, c), up.q.s_out());
        }
    }

    // ---- point branch: the feature part once per point, then the max over neighbours ----
    geo.grid.build(pos, radius).map_err(|e| Error::Capacity {
        resource: Resource::Points,
        capacity: e.capacity,
        needed: e.capacity + 1,
    })?;
    let (pl, tp, fu) = (&w.point, &w.to_point, &w.fuse);
    let (ppl, ptp, pfu) = (Pre::<W>::of(pl), Pre::<W>::of(tp), Pre::<W>::of(fu));
    let s_pv = pl.q.s_out();
    // the point layer's geometry weights; fast: every sum fits i32 (|part| <= 255 * 127 cin < 2^23,
    // |bias| <= 2^28, |geo| < 2^15 so |geo * offset| < 2^22)
    let mut pgeo = [[0i32; 2]; W];
    let mut fast = cin <= 256;
    for (o, gw) in pgeo.iter_mut().enumerate().take(c) {
        let ch = pl.q.channel(o);
        *gw = ch.geo;
        let small = |x: i32| (-(1 << 15) < x) && (x < (1 << 15));
        fast &= small(ch.geo[0]) && small(ch.geo[1]) && ppl.bias.get(o).is_some_and(|b| b.unsigned_abs() <= 1 << 28);
    }
    let pgeo16: [[i16; 2]; W] = core::array::from_fn(|o| pgeo.get(o).map_or([0; 2], |g| g.map(|v| v as i16)));
    // S_b's rows hold the point branch's output first; the rows past the points are free for the parts: a ring of
    // `count` slots (4 bytes per value, little-endian), the part of the point at position q of the grid's row order
    // in slot q % count
    let (pts, free) = g.split_at_mut(n.min(P));
    let size = 4 * c;
    let free = free.as_flattened_mut();
    let slots = free.len().checked_div(size).unwrap_or(0);
    // fewer slots than a tile and than the points: no ring (a tile could overwrite itself), every part is
    // recomputed per neighbour
    let count = if slots >= n || slots >= TILE { slots } else { 0 };
    let mut parts = Parts { slots: free, size, count };
    let kp_pl = padded(cin);
    let order = geo.grid.order(n);
    let row = |q: usize| order.get(q).map_or(i32::MAX, |&j| geo.grid.row(j as usize));
    // every point's position in that order (`vox_of` is free once the voxels are grouped)
    let at = &mut *geo.vox_of;
    for (q, &j) in order.iter().enumerate() {
        if let Some(d) = at.get_mut(j as usize) {
            *d = q as u32;
        }
    }
    // the parts of the points at positions q0 .. q0 + m (m <= TILE, m <= count: distinct slots), tile kernel
    let fill = |t: &mut Tile<W>, parts: &mut Parts<'_>, q0: usize, m: usize| {
        for p in 0..m {
            let j = order.get(q0 + p).map_or(usize::MAX, |&j| j as usize);
            t.put_as(p, &[f.get(j).map_or(&[][..], |r| head(r, cin))], fmt);
        }
        for a in t.acc.iter_mut().take(m) {
            a.fill(0);
        }
        t.mul(kernel, &pl.weight, 2, kp_pl, m, c);
        if fast {
            t.bias(&ppl, m, c);
        }
        for p in 0..m {
            let Some(s) = parts.slot(q0 + p) else { continue };
            for (d, &v) in s.chunks_exact_mut(4).zip(t.acc(p, c)) {
                put_i32(d, v);
            }
        }
    };
    let mut nb: Neighbours<NS> = Neighbours::new();
    let mut kept = 0;
    let mut amax = [0i32; W];
    let mut part = [0i32; W];
    // The points in the grid's row order (docs/PERFORMANCE.md, Scaling): the neighbours of a point of cell row y
    // lie in rows y - 1 ..= y + 1, so the parts are computed ahead in that order, whole tiles as far as the ring has
    // room (all of them up front when every point fits), at least through row y + 1, and kept until row y - 1 is
    // behind: each part once while three rows fit the ring, wherever the instances' indices put the points.
    // `lo`: the first position of row y - 1 or later (still needed); `hi`: parts computed for positions below it.
    // Each point's result does not depend on the order.
    let (mut lo, mut hi) = (0usize, 0usize);
    for (q, &i) in order.iter().enumerate() {
        let i = i as usize;
        let y = row(q);
        while lo < q && row(lo) < y.saturating_sub(1) {
            lo += 1;
        }
        while count > 0 && hi < n {
            let full = TILE.min(n - hi);
            let m = full.min((lo + count).saturating_sub(hi));
            // a short tile (the ring nearly full) only for a row that this point's neighbours may be in
            if m == 0 || (m < full && row(hi) > y.saturating_add(1)) {
                break;
            }
            fill(&mut t, &mut parts, hi, m);
            hi += m;
        }
        geo.grid.query(pos, i, cfg.nsample, &mut nb);
        kept += nb.as_slice().len();
        let amax = amax.get_mut(..c).unwrap_or(&mut []);
        amax.fill(i32::MIN);
        for nq in nb.as_slice() {
            // MODEL.md 3.1's offset `e / r` (f32), quantized at 1/127
            let qo = [quantize_geo(nq.e[0] / radius), quantize_geo(nq.e[1] / radius)];
            let j = nq.j as usize;
            // in the ring while computed and not yet overwritten by the position `count` later
            let qj = at.get(j).map_or(usize::MAX, |&v| v as usize);
            let ring = count > 0 && qj < hi && hi - qj <= count;
            match if ring { parts.slot(qj) } else { None } {
                Some(s) => {
                    for (d, c4) in part.iter_mut().zip(s.chunks_exact(4)) {
                        *d = get_i32(c4);
                    }
                }
                None => {
                    // not in the ring (a dense row, or no room for a tile of slots): this point's part alone
                    t.put_as(0, &[f.get(j).map_or(&[][..], |r| head(r, cin))], fmt);
                    if let Some(a) = t.acc.get_mut(0) {
                        a.fill(0);
                    }
                    t.mul(kernel, &pl.weight, 2, kp_pl, 1, c);
                    if fast {
                        t.bias(&ppl, 1, c);
                    }
                    for (d, &v) in part.iter_mut().zip(t.acc(0, c)) {
                        *d = v;
                    }
                }
            }
            let part = part.get(..c).unwrap_or(&[]);
            if fast {
                neighbour_max_fast(amax, part, &pgeo16, qo);
            } else {
                neighbour_max(amax, part, &pgeo, &ppl.bias, qo);
            }
        }
        let Some(pt) = pts.get_mut(i) else { continue };
        ppl.relu_out(amax, pt.get_mut(..c).unwrap_or(&mut []));
        tap::<O, W>(obs, Tap::PointBranch(bt), i, head(pt, c), s_pv);
    }

    // ---- voxel -> point once per voxel (its geometry term per point), fusion per point, tile by tile ----
    // `to_point`'s product `W [V2_v; 0]` is the same for every point of voxel v: computed per voxel (a tile of
    // voxels), then each point of the voxel (in `vorder`) adds its in-voxel offset term and goes into the tile
    // `tf` of the fusion, which runs whenever it is full.
    let mut tf: Tile<W> = Tile::new();
    let mut vx = [0u8; W];
    let mut pending = [0usize; TILE];
    let mut m_f = 0;
    let mut kp_f = 0;
    let flush = |tf: &mut Tile<W>, pending: &[usize], kp: usize, pts: &mut [[u8; W]], obs: &mut O| {
        tf.dense(kernel, fu, &pfu, kp, pending.len(), c);
        for (p, &i) in pending.iter().enumerate() {
            let Some(s) = pts.get_mut(i) else { continue };
            pfu.relu_out(tf.acc(p, c), s.get_mut(..c).unwrap_or(&mut []));
            tap::<O, W>(obs, Tap::Spatial(bt), i, head(s, c), fu.q.s_out());
        }
    };
    let mut tgeo = [[0i64; 2]; W];
    for (o, gw) in tgeo.iter_mut().enumerate().take(c) {
        let ch = tp.q.channel(o);
        *gw = [ch.geo[0] as i64, ch.geo[1] as i64];
    }
    for v0 in (0..nv).step_by(TILE) {
        let m = (nv - v0).min(TILE);
        let mut kp = 0;
        for p in 0..m {
            kp = t.put(p, &[xv.get(v0 + p).map_or(&[][..], |r| head(r, c))]);
        }
        t.dense(kernel, tp, &ptp, kp, m, c);
        for p in 0..m {
            let v = v0 + p;
            let start = vc.get(v).copied().unwrap_or(0) as usize;
            let end = vc.get(v + 1).map_or(n, |&e| e as usize);
            for &i in geo.vorder.get(start..end).unwrap_or(&[]) {
                let i = i as usize;
                let (_, e) = voxel_of(pos.get(i).copied().unwrap_or([0.0; 2]), vsize);
                let qe = [quantize_geo(e[0]) as i64, quantize_geo(e[1]) as i64];
                let mut a = [0i32; W];
                for ((d, &x), gw) in a.iter_mut().zip(t.acc(p, c)).zip(tgeo.iter()) {
                    *d = sat32(x as i64 + gw[0] * qe[0] + gw[1] * qe[1]);
                }
                ptp.relu_out(a.get(..c).unwrap_or(&[]), vx.get_mut(..c).unwrap_or(&mut []));
                tap::<O, W>(obs, Tap::VoxelToPoint(bt), i, head(&vx, c), s_pv);
                kp_f = tf.put(m_f, &[pts.get(i).map_or(&[][..], |r| head(r, c)), head(&vx, c)]);
                if let Some(d) = pending.get_mut(m_f) {
                    *d = i;
                }
                m_f += 1;
                if m_f == TILE {
                    flush(&mut tf, &pending, kp_f, pts, obs);
                    m_f = 0;
                }
            }
        }
    }
    if m_f > 0 {
        flush(&mut tf, pending.get(..m_f).unwrap_or(&[]), kp_f, pts, obs);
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
    s: &mut [[u8; W]],
    o: &mut [[u8; W]],
    obs: &mut O,
) {
    let bt = b as u8;
    let (c, cm) = (cfg.width, cfg.temporal);
    let mut t: Tile<W> = Tile::new();
    let mut acc = [0i32; W];
    let mut ft = [0u8; W];
    let o = o.get_mut(..n).unwrap_or(&mut []);
    let mut s_last = 1.0;
    for (j, (&iv, layer)) in cfg.intervals().iter().zip(w.mil.iter()).enumerate() {
        s_last = layer.q.s_out();
        let pre = Pre::<W>::of(layer);
        for i0 in (0..n).step_by(TILE) {
            let m = (n - i0).min(TILE);
            let mut kp = 0;
            for p in 0..m {
                let i = i0 + p;
                kp = if j == 0 {
                    t.put(p, &[s.get(i).map_or(&[][..], |r| head(r, c))])
                } else {
                    t.put(p, &[o.get(i).map_or(&[][..], |r| head(r, 2 * cm))])
                };
            }
            t.dense(kernel, layer, &pre, kp, m, cm);
            for p in 0..m {
                let Some(row) = o.get_mut(i0 + p) else { continue };
                pre.relu_out(t.acc(p, cm), row.get_mut(cm..2 * cm).unwrap_or(&mut []));
                tap::<O, W>(obs, Tap::Mil(bt, j as u8), i0 + p, row.get(cm..2 * cm).unwrap_or(&[]), s_last);
            }
        }
        let iv = iv.max(1);
        let key = |i: usize| {
            let ins = ins.get(i).copied().unwrap_or(0) as u64;
            let k = kt.get(i).copied().unwrap_or(0) as u32 / iv;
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
                *d = relu_u8(div_round(x, cnt));
            }
            for row in rows.iter_mut() {
                for (d, &v) in row.iter_mut().zip(head(&ft, cm)) {
                    *d = v;
                }
            }
        });
    }
    let mut pool = [0u8; W];
    let out = &w.out;
    let pout = Pre::<W>::of(out);
    // `out`'s product with the pooled half of its input, `W[:, :2 Cm] pool`, once per instance (row 0 of `tp`);
    // each point's own half goes into the tile `t` (which may span instances: each row keeps its pool term)
    let mut tp: Tile<W> = Tile::new();
    let mut pterm = [[0i32; W]; TILE];
    let mut pending = [0usize; TILE];
    let mut m = 0;
    let mut kp = 0;
    let k0 = 2 * cm;
    let flush = |t: &mut Tile<W>, pterm: &[[i32; W]], pending: &[usize], kp: usize, s: &mut [[u8; W]], obs: &mut O| {
        for (a, pt) in t.acc.iter_mut().zip(pterm).take(pending.len()) {
            a.copy_from_slice(pt);
        }
        t.mul(kernel, &out.weight, k0, kp, pending.len(), c);
        t.bias(&pout, pending.len(), c);
        for (p, &i) in pending.iter().enumerate() {
            let Some(d) = s.get_mut(i) else { continue };
            pout.relu_out(t.acc(p, c), d.get_mut(..c).unwrap_or(&mut []));
            tap::<O, W>(obs, Tap::Temporal(bt), i, head(d, c), out.q.s_out());
        }
    };
    for (q, ins) in inst.iter().enumerate() {
        let rows = o.get(ins.range()).unwrap_or(&[]);
        let pl = pool.get_mut(..2 * cm).unwrap_or(&mut []);
        pl.fill(0);
        for row in rows {
            for (d, &x) in pl.iter_mut().zip(row.iter()) {
                *d = (*d).max(x);
            }
        }
        tap::<O, W>(obs, Tap::Pool(bt), q, pl, s_last);
        // the pool's columns (the padding past 2 Cm is zero in the input, so the point's columns add nothing)
        let kq = tp.put(0, &[head(&pool, 2 * cm)]);
        if let Some(a) = tp.acc.get_mut(0) {
            a.fill(0);
        }
        tp.mul(kernel, &out.weight, 0, kq, 1, c);
        for (k, row) in rows.iter().enumerate() {
            kp = t.put(m, &[head(row, 2 * cm)]);
            if let (Some(d), Some(pt), Some(a)) = (pending.get_mut(m), pterm.get_mut(m), tp.acc.first()) {
                *d = ins.start as usize + k;
                pt.copy_from_slice(a);
            }
            m += 1;
            if m == TILE {
                flush(&mut t, &pterm, &pending, kp, s, obs);
                m = 0;
            }
        }
    }
    if m > 0 {
        flush(&mut t, &pterm, pending.get(..m).unwrap_or(&[]), kp, s, obs);
    }
}

/// The head on `F_4` (int8); the trajectories and displacements are dequantized from their int32 accumulators.
#[allow(clippy::too_many_arguments)]
fn head_run<K: Kernel, O: Observer, const W: usize, const H: usize>(
    kernel: &K,
    model: &Model<'_>,
    feat: &[[u8; W]],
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
    let mut gm = [0u8; W];
    let mut acc = [0i32; H];
    let mut h1 = [0u8; H];
    let mut h2 = [0u8; H];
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
            *d = relu_u8(div_round(x, rows.len() as u32));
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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    /// A deterministic stream of pseudo-random 64-bit values (splitmix64).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
    }

    #[test]
    fn requantize_right_is_requantize() {
        let edges = [i32::MIN, i32::MIN + 1, -(1 << 30), -65_536, -3, -1, 0, 1, 2, 3, 1 << 20, i32::MAX - 1, i32::MAX];
        let mults = [0, 1, 3 << 29, 1 << 30, (1 << 30) + 12_345, i32::MAX - 1, i32::MAX];
        for &x in &edges {
            for &m in &mults {
                for e in 0..=31u32 {
                    assert_eq!(requantize_right(x, m, e), requantize(x, m, -(e as i32)), "x {x} m {m} e {e}");
                }
            }
        }
        let mut r = Rng(7);
        // fewer random cases under Miri, which interprets each one (the edge cases above all run)
        for _ in 0..if cfg!(miri) { 2_000 } else { 200_000 } {
            let x = r.next() as i32 >> (r.next() % 24);
            let m = (r.next() as u32 >> 1) as i32;
            let e = (r.next() % 32) as u32;
            assert_eq!(requantize_right(x, m, e), requantize(x, m, -(e as i32)), "x {x} m {m} e {e}");
        }
        // shifts past 31 clamp as `requantize` clamps them
        assert_eq!(requantize_right(1 << 30, 1 << 30, 40), requantize(1 << 30, 1 << 30, -40));
    }

    #[test]
    fn neighbour_max_fast_is_neighbour_max() {
        let mut r = Rng(11);
        for _ in 0..if cfg!(miri) { 40 } else { 2_000 } {
            let n = 1 + (r.next() % 64) as usize;
            let part: std::vec::Vec<i32> = (0..n).map(|_| (r.next() % (1 << 23)) as i32 - (1 << 22)).collect();
            let bias: std::vec::Vec<i32> = (0..n).map(|_| (r.next() % (1 << 29)) as i32 - (1 << 28)).collect();
            let geo: std::vec::Vec<[i32; 2]> =
                (0..n).map(|_| [(r.next() % 65_535) as i32 - 32_767, (r.next() % 65_535) as i32 - 32_767]).collect();
            let geo16: std::vec::Vec<[i16; 2]> = geo.iter().map(|g| [g[0] as i16, g[1] as i16]).collect();
            let with_bias: std::vec::Vec<i32> = part.iter().zip(&bias).map(|(p, b)| p + b).collect();
            let mut a = std::vec![i32::MIN; n];
            let mut b = std::vec![i32::MIN; n];
            for _ in 0..8 {
                let qo = [(r.next() % 255) as i32 - 127, (r.next() % 255) as i32 - 127];
                neighbour_max(&mut a, &part, &geo, &bias, qo);
                neighbour_max_fast(&mut b, &with_bias, &geo16, qo);
            }
            assert_eq!(a, b);
        }
        // saturation: only the i64 path sees it, and it clamps
        let mut m = [i32::MIN];
        neighbour_max(&mut m, &[i32::MAX], &[[i32::MAX, 0]], &[i32::MAX], [127, 0]);
        assert_eq!(m, [i32::MAX]);
    }
}
