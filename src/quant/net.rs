//! The int8 network (docs/QUANTIZATION.md): MODEL.md section 3 with 8- or 12-bit activations (the model's
//! [`ActFormat`]: every ReLU output unsigned `0..=relu_max`, the input features signed), stored one per word `T`
//! ([`ActWord`]: `u8` or `u16`), int8 weights, int32 accumulators and fixed-point requantization. Floating point only in the geometry (preprocessing, ball-query and
//! in-voxel offsets, once per point or neighbour, quantized at `1 / 127`) and in the dequantization of the head's
//! outputs (metres).
//!
//! Buffers: two per-point row arrays that swap roles every block, one per-voxel row array, and the
//! engine's geometry arrays. Within a block (`F` = the block input, `G` = the other point array):
//!
//! ```text
//! voxel means of F -> X (V0); V1 = proj(V0) in place; U = down(V1) -> G (rows 0..nv, voxels never outnumber points)
//! W2 = conv(U) per voxel (one row), V2 = ReLU(V1 + up(W2)) in place in X
//! per point: pt = max over neighbours of point([off; F_j]), vx = to_point([V2; e]), S = fuse([pt; vx]) -> G
//! temporal: Ft, G means and O in F (F is dead), F_{b+1} = out([Q; O]) -> G (S is dead after the first interval)
//! ```
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::ball_query::Neighbours;
use crate::blob::Model;
use crate::config::{HISTORY_INPUTS, HORIZON, IN_FEATURES};
use crate::error::Error;
use crate::geometry::Block;
use crate::head::{each_agent_batch, traj_mode, Agents};
use crate::kernels::{padded, Kernel, Layer, Matrix, Packed, TileSpec, PACKS, TILE};
use crate::observer::{Observer, Tap};
use crate::quant::input_feature_scale;
use crate::quant::{quantize_geo, ActFormat, ActWord, Multiplier, Requant, RoundDiv};
use crate::scatter::for_each_run;
use crate::voxel_hash::CONV_OFFSETS;

#[inline]
fn sat32(x: i64) -> i32 {
    x.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

#[inline]
fn head<T: ActWord, const W: usize>(r: &[T; W], n: usize) -> &[T] {
    r.get(..n).unwrap_or(&[])
}

/// Widest input piece [`product`] widens on the stack (fc1's pooled input, `C`).
const AFFINE_MAX: usize = 512;

/// `acc = W x` (int32, no bias) for the first `acc.len()` outputs and the first columns of `W`, `x` given as
/// i16 values (through the tile kernel, one row, pieces of up to [`AFFINE_MAX`] columns).
#[cfg_attr(target_arch = "x86_64", inline(always))]
fn product<K: Kernel>(kernel: &K, l: &Layer<'_>, xs: impl Iterator<Item = i16>, acc: &mut [i32]) {
    acc.fill(0);
    let mut x = [0i16; AFFINE_MAX];
    let rows = acc.len();
    let (mut k0, mut k) = (0, 0);
    let mut run = |x: &mut [i16; AFFINE_MAX], k0: usize, k: usize| {
        // the columns past the inputs up to the padded length are zero (the kernel multiplies them)
        let kp = padded(k).min(AFFINE_MAX);
        if let Some(pad) = x.get_mut(k..kp) {
            pad.fill(0);
        }
        let spec = TileSpec { w: &l.weight, k0, kp, rows, xstride: AFFINE_MAX, astride: rows };
        kernel.tile_i8::<1>(&spec, x, acc);
    };
    for v in xs {
        if let Some(d) = x.get_mut(k) {
            *d = v;
        }
        k += 1;
        if k == AFFINE_MAX {
            run(&mut x, k0, k);
            (k0, k) = (k0 + AFFINE_MAX, 0);
        }
    }
    if k > 0 {
        run(&mut x, k0, k);
    }
}

/// `acc = W s` for column sums `s` of up to `top` each (non-negative): the kernel takes i16 inputs, so where `top`
/// exceeds `i16::MAX` (an agent's 20 rows of 12-bit activations: 81,900) the product is split exactly as
/// `2^k W (s >> k) + W (s mod 2^k)` with the smallest `k` that makes `s >> k` fit (8-bit: 20 * 255 fits, one
/// product).
#[cfg_attr(target_arch = "x86_64", inline(always))]
fn pooled_product<K: Kernel, const H: usize>(kernel: &K, l: &Layer<'_>, s: &[i32], top: i64, acc: &mut [i32]) {
    let k = (0..16u32).find(|&k| top >> k <= i16::MAX as i64).unwrap_or(15);
    product(kernel, l, s.iter().map(|&v| (v.max(0) >> k).min(i16::MAX as i32) as i16), acc);
    if k == 0 {
        return;
    }
    let mut lo = [0i32; H];
    let lo = lo.get_mut(..acc.len()).unwrap_or(&mut []);
    let mask = (1i32 << k) - 1;
    product(kernel, l, s.iter().map(|&v| (v.max(0) & mask) as i16), lo);
    for (a, &l) in acc.iter_mut().zip(lo.iter()) {
        *a = a.saturating_mul(1 << k).saturating_add(l);
    }
}

/// `acc += b` (saturating).
#[cfg_attr(target_arch = "x86_64", inline(always))]
fn add_bias(l: &Layer<'_>, acc: &mut [i32]) {
    for (o, a) in acc.iter_mut().enumerate() {
        *a = a.saturating_add(l.bias.get_i32(o));
    }
}

/// How an activation row's words are read: every ReLU output (and every mean or max of ReLU outputs) is unsigned,
/// `0..=relu_max`; the network's input features (and block 0's voxel means of them) are signed (two's complement).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Act {
    /// Unsigned, `0..=relu_max` ([`ActFormat::relu`]).
    Relu,
    /// Signed ([`ActFormat::sat`]).
    Signed,
}

impl Act {
    /// Read as two's complement.
    #[inline(always)]
    fn signed(self) -> bool {
        self == Act::Signed
    }

    /// `x` saturated to this kind in format `a`, as its word.
    #[inline(always)]
    fn store<T: ActWord>(self, a: ActFormat, x: i32) -> T {
        T::of(match self {
            Act::Relu => a.relu(x),
            Act::Signed => a.sat(x),
        })
    }
}

/// Reports a row of ReLU outputs (unsigned) to the observer, dequantized with `scale` (dead code with
/// [`crate::NoObserver`]).
#[inline(always)]
fn tap<O: Observer, T: ActWord, const N: usize>(obs: &mut O, t: Tap, i: usize, row: &[T], scale: f32) {
    tap_as::<O, T, N>(obs, t, i, row, scale, Act::Relu);
}

/// [`tap`] for a row of kind `kind`.
#[inline(always)]
fn tap_as<O: Observer, T: ActWord, const N: usize>(obs: &mut O, t: Tap, i: usize, row: &[T], scale: f32, kind: Act) {
    let mut buf = [0f32; N];
    for (d, &v) in buf.iter_mut().zip(row) {
        *d = v.widen(kind.signed()) as f32 * scale;
    }
    obs.row(t, i, buf.get(..row.len()).unwrap_or(&[]));
}

/// Quantizes the input features `f` of one point (MODEL.md 2.7) into `row` at the input scales of `model`
/// (`quant::input_feature_scale`): signed, in the model's activation format.
#[inline]
pub(crate) fn quantize_input<T: ActWord>(model: &Model<'_>, f: &[f32; IN_FEATURES], row: &mut [T]) {
    let (s_in0, a) = (model.blocks[0].point.q.s_in(), model.act_format());
    for (k, (d, &s)) in row.iter_mut().zip(f).enumerate() {
        *d = T::of(a.quantize(s, 1.0 / input_feature_scale(k, s_in0, a)));
    }
}

/// Reports the quantized input features of the first `n` rows of `fa` to `obs`, dequantized.
pub(crate) fn observe_input<O: Observer, T: ActWord, const W: usize>(
    model: &Model<'_>,
    fa: &[[T; W]],
    n: usize,
    obs: &mut O,
) {
    let (s_in0, a) = (model.blocks[0].point.q.s_in(), model.act_format());
    for (i, row) in fa.iter().enumerate().take(n) {
        let mut buf = [0f32; IN_FEATURES];
        for (k, (d, &v)) in buf.iter_mut().zip(row.iter()).enumerate() {
            *d = v.widen(true) as f32 * input_feature_scale(k, s_in0, a);
        }
        obs.row(Tap::Input, i, &buf);
    }
}

/// The rows one block works in: `f` the block input `F_b`, `g` the other per-point array (`S_b`, then
/// `F_{b+1}`), `xv` the per-voxel rows.
pub(crate) struct Rows<'a, T, const P: usize, const V: usize, const W: usize> {
    /// `F_b`.
    pub f: &'a mut [[T; W]; P],
    /// `S_b`, `F_{b+1}`.
    pub g: &'a mut [[T; W]; P],
    /// Per-voxel rows.
    pub xv: &'a mut [[T; W]; V],
}

/// A tile of rows (points or voxels) for the int8 tile kernel: each row's input widened to i16 (up to `2 W`
/// values, at stride `2 W`), and the int32 accumulators (stride `W`).
struct Tile<const W: usize> {
    x: [[i16; W]; 2 * TILE],
    acc: [[i32; W]; TILE],
    /// The weights of the last two layers multiplied over whole tiles, packed by the kernel where it packs
    /// ([`Kernel::pack`]: AVX2; no room elsewhere, [`crate::kernels::PACK_CAP`]): a loop's tiles go through one or two layers.
    packs: [Packed; 2],
    /// The slot the next pack overwrites.
    next: usize,
}

impl<const W: usize> Tile<W> {
    fn new() -> Self {
        Tile { x: [[0; W]; 2 * TILE], acc: [[0; W]; TILE], packs: [Packed::new(), Packed::new()], next: 0 }
    }

    /// Widens the concatenation of `parts` into input row `p` and returns the columns to multiply: the inputs,
    /// zero padded to a multiple of [`KSTEP`](crate::kernels::KSTEP) where the row has room.
    #[inline]
    fn put<T: ActWord>(&mut self, p: usize, parts: &[&[T]]) -> usize {
        self.put_as(p, parts, Act::Relu)
    }

    /// [`Tile::put`] for rows of kind `kind`.
    #[inline]
    fn put_as<T: ActWord>(&mut self, p: usize, parts: &[&[T]], kind: Act) -> usize {
        let stride = 2 * W;
        let Some(row) = self.x.as_flattened_mut().get_mut(p * stride..(p + 1) * stride) else { return 0 };
        let mut k = 0;
        for part in parts {
            row.iter_mut().skip(k).zip(part.iter()).for_each(|(d, &v)| *d = v.widen(kind.signed()));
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
        let spec = TileSpec { w, k0, kp, rows, xstride: 2 * W, astride: W };
        if PACKS && m == TILE {
            // a whole tile: the weights packed once for the loop's tiles (the same sums)
            let i = match self.packs.iter().position(|p| p.holds(&spec)) {
                Some(i) => i,
                None => {
                    let i = self.next;
                    self.next = 1 - i;
                    if let Some(p) = self.packs.get_mut(i) {
                        kernel.pack(&spec, p);
                    }
                    i
                }
            };
            if let Some(p) = self.packs.get(i) {
                kernel.tile_i8_packed::<TILE>(&spec, p, xs, acc);
                return;
            }
        }
        rows_product::<K, TILE>(kernel, &spec, xs, acc, m);
    }

    /// `acc[p][..rows] = W[.., k0 .. k0 + kp] x[p] + b` (saturating bias add) for rows `p < m`.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn dense<K: Kernel>(&mut self, kernel: &K, l: &Layer<'_>, pre: &Requant<W>, kp: usize, m: usize, rows: usize) {
        let first = self.start(pre, l.inp(), m, rows);
        self.mul(kernel, &l.weight, 0, kp, m, rows);
        if !first {
            self.bias(pre, m, rows);
        }
    }

    /// `acc[p][..rows] = terms[p] + W[.., k0 .. k0 + kp] x[p]` for the rows `p < terms.len()` (exact; the bias,
    /// where the terms do not hold it, is the caller's).
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn with_terms<K: Kernel>(
        &mut self,
        kernel: &K,
        w: &Matrix<'_>,
        terms: &[[i32; W]],
        k0: usize,
        kp: usize,
        rows: usize,
    ) {
        for (a, pt) in self.acc.iter_mut().zip(terms) {
            a.copy_from_slice(pt);
        }
        self.mul(kernel, w, k0, kp, terms.len().min(TILE), rows);
    }

    /// Sets the first `m` accumulator rows to the bias (the first `rows` values, zero past them) where
    /// [`Requant::bias_first`] allows it for `fan_in`, and returns true; else to zero, and returns false (the
    /// caller then adds the bias after the product, [`Tile::bias`]). One pass instead of a zero fill and a bias
    /// pass, with the same values.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn start(&mut self, pre: &Requant<W>, fan_in: usize, m: usize, rows: usize) -> bool {
        let first = pre.bias_first(fan_in);
        for a in self.acc.iter_mut().take(m) {
            if first {
                for (o, (d, &b)) in a.iter_mut().zip(pre.bias.iter()).enumerate() {
                    *d = if o < rows { b } else { 0 };
                }
            } else {
                a.fill(0);
            }
        }
        first
    }

    /// Adds the bias to the first `m` accumulator rows (saturating).
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    #[cfg_attr(not(target_arch = "x86_64"), inline)]
    fn bias(&mut self, pre: &Requant<W>, m: usize, rows: usize) {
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

/// The point layer's feature part `Wp[:, 2:] F_j` of every point, kept in `count` slots laid over the free end of
/// a row buffer ([`ActWord::PER_I32`] words per value, low word first): a ring over the points' positions in the grid's row order
/// (the point branch in [`spatial`] computes ahead and reads behind; a part that is not in the ring is recomputed
/// per neighbour). In the fast case (bounded bias and geometry weights, so that no sum can overflow i32) a slot
/// holds the part plus the bias; otherwise the part alone, and the bias is added in i64 as before.
struct Parts<'s, T> {
    slots: &'s mut [T],
    size: usize,
    count: usize,
}

impl<T> Parts<'_, T> {
    #[inline]
    fn slot(&mut self, j: usize) -> Option<&mut [T]> {
        let k = j.checked_rem(self.count)?;
        self.slots.get_mut(k * self.size..(k + 1) * self.size)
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

/// The spatial module of block `geo.b` on its plan: `F` in `rows.f`, `S_b` into `rows.g`; returns the kept
/// neighbours.
#[cfg_attr(target_arch = "x86_64", inline(always))]
pub(crate) fn spatial<
    K: Kernel,
    O: Observer,
    T: ActWord,
    const P: usize,
    const V: usize,
    const NS: usize,
    const W: usize,
>(
    kernel: &K,
    model: &Model<'_>,
    geo: &mut Block<'_, P, V>,
    rows: Rows<'_, T, P, V, W>,
    obs: &mut O,
) -> usize {
    let (cfg, af) = (model.config(), model.act_format());
    let Some(w) = model.blocks.get(geo.b) else { return 0 };
    let Rows { f, g, xv } = rows;
    let (b, n, radius) = (geo.b, geo.n, geo.radius);
    let bt = b as u8;
    let cin = if b == 0 { cfg.in_features } else { cfg.width };
    // the block's input: block 0's are the signed input features, the others a temporal module's ReLU output
    let fmt = if b == 0 { Act::Signed } else { Act::Relu };
    let (c, cb) = (cfg.width, cfg.bottleneck);
    let pos = geo.pos;
    let mut t: Tile<W> = Tile::new();
    let mut sum = [0i32; W];
    let mut r0 = [T::ZERO; W];

    // ---- voxel means (the points of each voxel from the plan) ----
    let nv = geo.voxels();
    let (proj, down, conv, up) = (&w.proj, &w.down, &w.conv, &w.up);
    let (pproj, pdown, pconv, pup) =
        (Requant::<W>::of(proj), Requant::<W>::of(down), Requant::<W>::of(conv), Requant::<W>::of(up));
    let s_f = proj.q.s_in();
    for v0 in (0..nv).step_by(TILE) {
        let m = (nv - v0).min(TILE);
        let mut kp = 0;
        for p in 0..m {
            let v = v0 + p;
            let s = sum.get_mut(..cin).unwrap_or(&mut []);
            s.fill(0);
            let members = geo.voxel_points(v);
            for &i in members {
                if let Some(row) = f.get(i as usize) {
                    for (s, &x) in s.iter_mut().zip(row) {
                        *s += x.widen(fmt.signed()) as i32;
                    }
                }
            }
            let div = RoundDiv::new(members.len() as u32);
            for (d, &s) in r0.iter_mut().zip(s.iter()) {
                *d = fmt.store(af, div.apply(s));
            }
            tap_as::<O, T, W>(obs, Tap::VoxelMean(bt), v, head(&r0, cin), s_f, fmt);
            kp = t.put_as(p, &[head(&r0, cin)], fmt);
        }
        t.dense(kernel, proj, &pproj, kp, m, c);
        for p in 0..m {
            let Some(x) = xv.get_mut(v0 + p) else { continue };
            pproj.relu_out(kernel, af, t.acc(p, c), x.get_mut(..c).unwrap_or(&mut []));
            tap::<O, T, W>(obs, Tap::VoxelProj(bt), v0 + p, head(x, c), proj.q.s_out());
            kp = t.put(p, &[head(x, c)]);
        }
        t.dense(kernel, down, &pdown, kp, m, cb);
        for p in 0..m {
            let Some(u) = g.get_mut(v0 + p) else { continue };
            pdown.relu_out(kernel, af, t.acc(p, cb), u.get_mut(..cb).unwrap_or(&mut []));
            tap::<O, T, W>(obs, Tap::VoxelDown(bt), v0 + p, head(u, cb), down.q.s_out());
        }
    }
    // ---- submanifold conv and residual, per voxel ----
    let aux = Multiplier::new(up.q.aux());
    let mut conv_acc = ConvAcc::<W>::new();
    for v0 in (0..nv).step_by(TILE) {
        let m = (nv - v0).min(TILE);
        let mut kp = 0;
        let first = t.start(&pconv, CONV_OFFSETS.len() * conv.inp(), m, cb);
        if CONV_GATHER {
            conv_gathered(kernel, geo, conv, g, v0, m, cb, &mut t, &mut conv_acc);
        } else {
            for p in 0..m {
                let v = v0 + p;
                for (k, nbv) in geo.conv_neighbours(v) {
                    let Some(u) = g.get(nbv) else { continue };
                    let kq = t.put(p, &[head(u, cb)]);
                    let xs = t.x.as_flattened().get(p * 2 * W..).unwrap_or(&[]);
                    let a = t.acc.as_flattened_mut().get_mut(p * W..).unwrap_or(&mut []);
                    let wk = conv.weight.row_block(k * cb, cb);
                    let spec = TileSpec { w: &wk, k0: 0, kp: kq, rows: cb, xstride: 2 * W, astride: W };
                    kernel.tile_i8::<1>(&spec, xs, a);
                }
            }
        }
        if !first {
            t.bias(&pconv, m, cb);
        }
        for p in 0..m {
            pconv.relu_out(kernel, af, t.acc(p, cb), r0.get_mut(..cb).unwrap_or(&mut []));
            tap::<O, T, W>(obs, Tap::VoxelConv(bt), v0 + p, head(&r0, cb), conv.q.s_out());
            kp = t.put(p, &[head(&r0, cb)]);
        }
        t.dense(kernel, up, &pup, kp, m, c);
        for p in 0..m {
            let Some(x) = xv.get_mut(v0 + p) else { continue };
            let mut z = [0i32; W];
            pup.rq(kernel, t.acc(p, c), &mut z);
            for (d, &zz) in x.iter_mut().zip(z.iter()).take(c) {
                *d = T::of(af.relu(zz.saturating_add(aux.apply(d.widen(false) as i32))));
            }
            tap::<O, T, W>(obs, Tap::VoxelOut(bt), v0 + p, head(x, c), up.q.s_out());
        }
    }

    // ---- point branch: the feature part once per point, then the max over neighbours ----
    let (pl, tp, fu) = (&w.point, &w.to_point, &w.fuse);
    let (ppl, ptp, pfu) = (Requant::<W>::of(pl), Requant::<W>::of(tp), Requant::<W>::of(fu));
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
    // `count` slots (`PER_I32` words per value), the part of the point at position q of the grid's row order
    // in slot q % count
    let (pts, free) = g.split_at_mut(n.min(P));
    let size = T::PER_I32 * c;
    let free = free.as_flattened_mut();
    let slots = free.len().checked_div(size).unwrap_or(0);
    // fewer slots than a tile and than the points: no ring (a tile could overwrite itself), every part is
    // recomputed per neighbour
    let count = if slots >= n || slots >= TILE { slots } else { 0 };
    let mut parts = Parts { slots: free, size, count };
    let kp_pl = padded(cin);
    let order = geo.grid.order(n);
    let row = |q: usize| order.get(q).map_or(i32::MAX, |&j| geo.grid.row(j as usize));
    // every point's position in that order (`vox_of` is free once the voxel means are taken)
    let at = &mut *geo.vox_of;
    for (q, &j) in order.iter().enumerate() {
        if let Some(d) = at.get_mut(j as usize) {
            *d = q as u32;
        }
    }
    // the parts of the points at positions q0 .. q0 + m (m <= TILE, m <= count: distinct slots), tile kernel
    let fill = |t: &mut Tile<W>, parts: &mut Parts<'_, T>, q0: usize, m: usize| {
        for p in 0..m {
            let j = order.get(q0 + p).map_or(usize::MAX, |&j| j as usize);
            t.put_as(p, &[f.get(j).map_or(&[][..], |r| head(r, cin))], fmt);
        }
        // the bias only in the fast case (the parts hold it there)
        let first = if fast {
            t.start(&ppl, pl.inp(), m, c)
        } else {
            for a in t.acc.iter_mut().take(m) {
                a.fill(0);
            }
            false
        };
        t.mul(kernel, &pl.weight, 2, kp_pl, m, c);
        if fast && !first {
            t.bias(&ppl, m, c);
        }
        for p in 0..m {
            let Some(s) = parts.slot(q0 + p) else { continue };
            for (d, &v) in s.chunks_exact_mut(T::PER_I32).zip(t.acc(p, c)) {
                T::put_i32(d, v);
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
                    for (d, cw) in part.iter_mut().zip(s.chunks_exact(T::PER_I32)) {
                        *d = T::get_i32(cw);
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
        ppl.relu_out(kernel, af, amax, pt.get_mut(..c).unwrap_or(&mut []));
        tap::<O, T, W>(obs, Tap::PointBranch(bt), i, head(pt, c), s_pv);
    }

    // ---- voxel -> point once per voxel (its geometry term per point), fusion per point, tile by tile ----
    // `to_point`'s product `W [V2_v; 0]` is the same for every point of voxel v: computed per voxel (a tile of
    // voxels), then each point of the voxel (in `vorder`) adds its in-voxel offset term and goes into the tile
    // `tf` of the fusion, which runs whenever it is full.
    let mut tf: Tile<W> = Tile::new();
    let mut vx = [T::ZERO; W];
    let mut pending = [0usize; TILE];
    let mut m_f = 0;
    let mut kp_f = 0;
    let to_pts = Store { pre: &pfu, af, c, tap: Tap::Spatial(bt), s_out: fu.q.s_out() };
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
            for &i in geo.voxel_points(v0 + p) {
                let i = i as usize;
                let e = geo.in_voxel(i);
                let qe = [quantize_geo(e[0]) as i64, quantize_geo(e[1]) as i64];
                let mut a = [0i32; W];
                for ((d, &x), gw) in a.iter_mut().zip(t.acc(p, c)).zip(tgeo.iter()) {
                    *d = sat32(x as i64 + gw[0] * qe[0] + gw[1] * qe[1]);
                }
                ptp.relu_out(kernel, af, a.get(..c).unwrap_or(&[]), vx.get_mut(..c).unwrap_or(&mut []));
                tap::<O, T, W>(obs, Tap::VoxelToPoint(bt), i, head(&vx, c), s_pv);
                kp_f = tf.put(m_f, &[pts.get(i).map_or(&[][..], |r| head(r, c)), head(&vx, c)]);
                if let Some(d) = pending.get_mut(m_f) {
                    *d = i;
                }
                m_f += 1;
                if m_f == TILE {
                    tf.dense(kernel, fu, &pfu, kp_f, TILE, c);
                    store_rows(kernel, &to_pts, &tf, &pending, pts, obs);
                    m_f = 0;
                }
            }
        }
    }
    if m_f > 0 {
        tf.dense(kernel, fu, &pfu, kp_f, m_f, c);
        store_rows(kernel, &to_pts, &tf, pending.get(..m_f).unwrap_or(&[]), pts, obs);
    }
    kept
}

/// The temporal module of block `geo.b`: `S_b` in `s`, `O` in `o`, `F_{b+1}` into `s`.
#[cfg_attr(target_arch = "x86_64", inline(always))]
pub(crate) fn temporal<K: Kernel, O: Observer, T: ActWord, const P: usize, const V: usize, const W: usize>(
    kernel: &K,
    model: &Model<'_>,
    geo: &Block<'_, P, V>,
    s: &mut [[T; W]],
    o: &mut [[T; W]],
    obs: &mut O,
) {
    let (cfg, af) = (model.config(), model.act_format());
    let Some(w) = model.blocks.get(geo.b) else { return };
    let (n, ins, kt, inst) = (geo.n, geo.ins, geo.kt, geo.inst);
    let bt = geo.b as u8;
    let (c, cm) = (cfg.width, cfg.temporal);
    let mut t: Tile<W> = Tile::new();
    let mut acc = [0i32; W];
    let mut ft = [T::ZERO; W];
    let o = o.get_mut(..n).unwrap_or(&mut []);
    let mut s_last = 1.0;
    for (j, (&iv, layer)) in cfg.intervals().iter().zip(w.mil.iter()).enumerate() {
        s_last = layer.q.s_out();
        let pre = Requant::<W>::of(layer);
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
                pre.relu_out(kernel, af, t.acc(p, cm), row.get_mut(cm..2 * cm).unwrap_or(&mut []));
                tap::<O, T, W>(obs, Tap::Mil(bt, j as u8), i0 + p, row.get(cm..2 * cm).unwrap_or(&[]), s_last);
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
                    *d += x.widen(false) as i32;
                }
            }
            let div = RoundDiv::new(rows.len() as u32);
            for (d, &x) in ft.iter_mut().zip(sum.iter()) {
                *d = T::of(af.relu(div.apply(x)));
            }
            for row in rows.iter_mut() {
                for (d, &v) in row.iter_mut().zip(head(&ft, cm)) {
                    *d = v;
                }
            }
        });
    }
    let mut pool = [T::ZERO; W];
    let out = &w.out;
    let pout = Requant::<W>::of(out);
    // the bias goes into each instance's pool term (so into every point's accumulators) where it may start them
    let pool_bias = pout.bias_first(out.inp());
    // `out`'s product with the pooled half of its input, `W[:, :2 Cm] pool`, once per instance (row 0 of `tp`);
    // each point's own half goes into the tile `t` (which may span instances: each row keeps its pool term)
    let mut tp: Tile<W> = Tile::new();
    let mut pterm = [[0i32; W]; TILE];
    let mut pending = [0usize; TILE];
    let mut m = 0;
    let mut kp = 0;
    let k0 = 2 * cm;
    let to_s = Store { pre: &pout, af, c, tap: Tap::Temporal(bt), s_out: out.q.s_out() };
    for (q, ins) in inst.iter().enumerate() {
        let rows = o.get(ins.range()).unwrap_or(&[]);
        let pl = pool.get_mut(..2 * cm).unwrap_or(&mut []);
        pl.fill(T::ZERO);
        for row in rows {
            for (d, &x) in pl.iter_mut().zip(row.iter()) {
                *d = (*d).max(x);
            }
        }
        tap::<O, T, W>(obs, Tap::Pool(bt), q, pl, s_last);
        // the pool's columns (the padding past 2 Cm is zero in the input, so the point's columns add nothing)
        let kq = tp.put(0, &[head(&pool, 2 * cm)]);
        tp.start(&pout, out.inp(), 1, c);
        tp.mul(kernel, &out.weight, 0, kq, 1, c);
        for (k, row) in rows.iter().enumerate() {
            kp = t.put(m, &[head(row, 2 * cm)]);
            if let (Some(d), Some(pt), Some(a)) = (pending.get_mut(m), pterm.get_mut(m), tp.acc.first()) {
                *d = ins.start as usize + k;
                pt.copy_from_slice(a);
            }
            m += 1;
            if m == TILE {
                t.with_terms(kernel, &out.weight, &pterm, k0, kp, c);
                if !pool_bias {
                    t.bias(&pout, TILE, c);
                }
                store_rows(kernel, &to_s, &t, &pending, s, obs);
                m = 0;
            }
        }
    }
    if m > 0 {
        t.with_terms(kernel, &out.weight, pterm.get(..m).unwrap_or(&[]), k0, kp, c);
        if !pool_bias {
            t.bias(&pout, m, c);
        }
        store_rows(kernel, &to_s, &t, pending.get(..m).unwrap_or(&[]), s, obs);
    }
}

/// Where a flushed tile's rows go: requantized by `pre` with ReLU in format `af` (the first `c` channels),
/// observed as `tap` at scale `s_out`.
struct Store<'a, const W: usize> {
    pre: &'a Requant<W>,
    af: ActFormat,
    c: usize,
    tap: Tap,
    s_out: f32,
}

/// The first `pending.len()` accumulator rows of `t` into the rows `pending` of `dst` ([`Store`]). A function,
/// not a closure, so that it is inlined into the job and compiled for its kernel's instruction set
/// ([`Kernel::compiled`]; a closure called from two places was kept out of line, with the build's baseline
/// instructions).
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline)]
fn store_rows<K: Kernel, O: Observer, T: ActWord, const W: usize>(
    kernel: &K,
    to: &Store<'_, W>,
    t: &Tile<W>,
    pending: &[usize],
    dst: &mut [[T; W]],
    obs: &mut O,
) {
    let c = to.c;
    for (p, &i) in pending.iter().enumerate() {
        let Some(d) = dst.get_mut(i) else { continue };
        to.pre.relu_out(kernel, to.af, t.acc(p, c), d.get_mut(..c).unwrap_or(&mut []));
        tap::<O, T, W>(obs, to.tap, i, head(d, c), to.s_out);
    }
}

/// The head (int8) on `F_4` in `feat` (`scratch`: free activation words, for [`HistoryT`]); the trajectories, displacements and scores are dequantized from their
/// int32 accumulators. With `head_history` the history input `x_h` enters `fc1` unquantized (f32): its columns of
/// the int8 weight multiply it and the sum is rounded into the accumulator's units ([`history_into`]).
#[cfg_attr(target_arch = "x86_64", inline(always))]
pub(crate) fn head_run<K: Kernel, O: Observer, T: ActWord, const W: usize, const H: usize>(
    kernel: &K,
    model: &Model<'_>,
    feat: &[[T; W]],
    scratch: &mut [T],
    ag: Agents<'_, '_>,
    obs: &mut O,
) -> Result<usize, Error> {
    let cfg = model.config();
    let hw = &model.head;
    let (c, h, af) = (cfg.width, cfg.head, model.act_format());
    // the history part of fc1's weight transposed once for every agent (where `scratch` has room)
    let hist_t = HistoryT::of(&hw.fc1, c, h, cfg.head_history, scratch);
    let mut sum = [0i32; W];
    let mut gm = [T::ZERO; W];
    let mut hr = [T::ZERO; H];
    // the batch's hidden rows widened (h1, then h2) and fc2's accumulators, one row per agent
    let mut xt = [[0i16; H]; HEAD_BATCH];
    let mut at = [[0i32; H]; HEAD_BATCH];
    let kp = padded(h).min(H);
    let (r1, r2) = (Requant::<H>::of(&hw.fc1), Requant::<H>::of(&hw.fc2));
    each_agent_batch::<HEAD_BATCH>(ag, cfg, |slots, modes| {
        let n = slots.len();
        for ((sl, x), a1) in slots.iter().zip(xt.iter_mut()).zip(at.iter_mut()) {
            let (a, ins, hist) = (sl.a, sl.ins, sl.hist);
            let rows = feat.get(ins.range()).unwrap_or(&[]);
            let s = sum.get_mut(..c).unwrap_or(&mut []);
            s.fill(0);
            for row in rows {
                for (d, &x) in s.iter_mut().zip(row.iter()) {
                    *d += x.widen(false) as i32;
                }
            }
            let div = RoundDiv::new(rows.len() as u32);
            for (d, &x) in gm.iter_mut().zip(s.iter()) {
                *d = T::of(af.relu(div.apply(x)));
            }
            tap::<O, T, W>(obs, Tap::HeadMean, a, head(&gm, c), hw.fc1.q.s_in());
            if !hist.is_empty() {
                obs.row(Tap::HeadHistory, a, hist);
            }
            // (fc1's accumulators in the agent's row of `at`, free until fc2)
            let ac = a1.get_mut(..h).unwrap_or(&mut []);
            // W g = (W sum) / n, rounded once: the mean's own rounding (gm, the tap) stays out of the product
            pooled_product::<K, H>(kernel, &hw.fc1, s, rows.len() as i64 * af.relu_max() as i64, ac);
            for v in ac.iter_mut() {
                *v = div.apply(*v);
            }
            add_bias(&hw.fc1, ac);
            history_into(&hw.fc1, c, hist, hist_t.as_ref(), ac);
            r1.relu_out(kernel, af, ac, hr.get_mut(..h).unwrap_or(&mut []));
            tap::<O, T, H>(obs, Tap::HeadHidden1, a, hr.get(..h).unwrap_or(&[]), hw.fc1.q.s_out());
            widen_row(hr.get(..h).unwrap_or(&[]), kp, x);
        }
        // fc2 on the batch's h1 rows, one tile product
        batch_product(kernel, &hw.fc2, kp, n, &xt, &mut at);
        for ((sl, x), a2) in slots.iter().zip(xt.iter_mut()).zip(at.iter_mut()) {
            let ac = a2.get_mut(..h).unwrap_or(&mut []);
            add_bias(&hw.fc2, ac);
            r2.relu_out(kernel, af, ac, hr.get_mut(..h).unwrap_or(&mut []));
            tap::<O, T, H>(obs, Tap::HeadHidden2, sl.a, hr.get(..h).unwrap_or(&[]), hw.fc2.q.s_out());
            widen_row(hr.get(..h).unwrap_or(&[]), kp, x);
        }
        // the output layers on the batch's h2 rows
        let k = modes.first().map_or(0, |m| m.k);
        // (fc2's accumulators `at` are free again: the output layers' go there)
        let out_layer = |l: &Layer<'_>, ot: &mut [[i32; H]; HEAD_BATCH], put: &mut dyn FnMut(usize, &[f32])| {
            batch_product(kernel, l, kp, n, &xt, ot);
            let s_in = l.q.s_in();
            for (b, a) in ot.iter_mut().enumerate().take(n) {
                let mut v = [0f32; HORIZON * 2];
                let a = a.get_mut(..l.out().min(HORIZON * 2)).unwrap_or(&mut []);
                add_bias(l, a);
                for (o, (d, &x)) in v.iter_mut().zip(a.iter()).enumerate() {
                    *d = x as f32 * (l.q.w_scale(o) * s_in);
                }
                put(b, v.get(..a.len()).unwrap_or(&[]));
            }
        };
        out_layer(&hw.disp, &mut at, &mut |b, v| {
            if let Some(m) = modes.get_mut(b) {
                m.disp.iter_mut().take(k).zip(v).for_each(|(d, &x)| *d = x);
            }
        });
        if cfg.mode_scores {
            out_layer(&hw.score, &mut at, &mut |b, v| {
                if let Some(m) = modes.get_mut(b) {
                    m.score.iter_mut().take(k).zip(v).for_each(|(d, &x)| *d = x);
                }
            });
        }
        for mo in 0..k {
            out_layer(&traj_mode(&hw.traj, mo), &mut at, &mut |b, v| {
                if let Some(r) = modes.get_mut(b).and_then(|m| m.raw.get_mut(mo)) {
                    r.as_flattened_mut().iter_mut().zip(v).for_each(|(d, &x)| *d = x);
                }
            });
        }
        // the outputs' taps agent by agent (each tap's rows in index order, as the f32 head reports them)
        for (sl, m) in slots.iter().zip(modes.iter()) {
            obs.row(Tap::HeadDisp, sl.a, m.disp.get(..k).unwrap_or(&[]));
            if cfg.mode_scores {
                obs.row(Tap::HeadScore, sl.a, m.score.get(..k).unwrap_or(&[]));
            }
            for (mo, r) in m.raw.iter().enumerate().take(k) {
                obs.row(Tap::HeadTraj, sl.a * k + mo, r.as_flattened());
            }
        }
    })
}

/// Agents whose head layers after `fc1` run as one tile product: 4 on x86-64 and aarch64 (each weight row read
/// once for four agents), 1 on the 32-bit microcontroller targets (whose stack budget the batch's rows would
/// strain: docs/EMBEDDED.md). The results do not depend on it.
const HEAD_BATCH: usize = if cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) { 4 } else { 1 };

/// `x[..kp]` = the ReLU outputs `r` widened, zero past them.
#[inline(always)]
fn widen_row<T: ActWord, const H: usize>(r: &[T], kp: usize, x: &mut [i16; H]) {
    let x = x.get_mut(..kp).unwrap_or(&mut []);
    x.fill(0);
    for (d, &v) in x.iter_mut().zip(r) {
        *d = v.widen(false);
    }
}

/// `acc[b][..rows] = W[.., ..kp] x[b]` (no bias) for the first `n` rows of the batch, the `rows` of `l` at most
/// `H`: one tile product of [`HEAD_BATCH`] rows where the batch is full, else row by row.
#[cfg_attr(target_arch = "x86_64", inline(always))]
fn batch_product<K: Kernel, const H: usize>(
    kernel: &K,
    l: &Layer<'_>,
    kp: usize,
    n: usize,
    x: &[[i16; H]; HEAD_BATCH],
    acc: &mut [[i32; H]; HEAD_BATCH],
) {
    let rows = l.out().min(H);
    for a in acc.iter_mut() {
        if let Some(a) = a.get_mut(..rows) {
            a.fill(0);
        }
    }
    let spec = TileSpec { w: &l.weight, k0: 0, kp, rows, xstride: H, astride: H };
    rows_product::<K, HEAD_BATCH>(kernel, &spec, x.as_flattened(), acc.as_flattened_mut(), n);
}

/// Whether the submanifold conv gathers, per kernel offset, the neighbour rows of a tile's voxels into one tile
/// product ([`conv_gathered`]; x86-64 and aarch64) or runs one product per voxel and offset (elsewhere: no extra
/// stack for the gathered accumulators on the microcontrollers, whose kernels gain little from whole tiles).
const CONV_GATHER: bool = cfg!(any(target_arch = "x86_64", target_arch = "aarch64"));

/// A gathered offset's products, whole tiles from this many rows on (the rows past the gathered ones compute
/// products nobody reads, cheaper than one-row products from here).
const CONV_WHOLE: usize = 4;

/// The accumulators of one gathered conv offset ([`conv_gathered`]), one row per gathered voxel.
struct ConvAcc<const W: usize> {
    acc: [[i32; W]; TILE],
}

impl<const W: usize> ConvAcc<W> {
    fn new() -> Self {
        ConvAcc { acc: [[0; W]; TILE] }
    }
}

/// The submanifold conv's products for the voxels `v0 .. v0 + m` added to their accumulators `t.acc`: for each
/// kernel offset `k`, the voxels that have an active neighbour there get that neighbour's row gathered into the
/// tile's inputs, one tile product with the offset's weights (`cb` rows of the conv weight from `k cb`) into
/// `ca`, and each product row added to its voxel's accumulators. The same sums as one product per voxel and
/// offset (integer additions, wrapping as the kernels' vector additions do, in another order).
#[allow(clippy::too_many_arguments)]
#[cfg_attr(target_arch = "x86_64", inline(always))]
#[cfg_attr(not(target_arch = "x86_64"), inline)]
fn conv_gathered<K: Kernel, T: ActWord, const P: usize, const V: usize, const W: usize>(
    kernel: &K,
    geo: &Block<'_, P, V>,
    conv: &Layer<'_>,
    g: &[[T; W]],
    v0: usize,
    m: usize,
    cb: usize,
    t: &mut Tile<W>,
    ca: &mut ConvAcc<W>,
) {
    const NK: usize = CONV_OFFSETS.len();
    // each voxel's neighbour slot per offset (usize::MAX: none)
    let mut nb = [[usize::MAX; NK]; TILE];
    for (p, row) in nb.iter_mut().enumerate().take(m) {
        for (k, nbv) in geo.conv_neighbours(v0 + p) {
            if let Some(d) = row.get_mut(k) {
                *d = nbv;
            }
        }
    }
    let rows = cb.min(W);
    for k in 0..NK {
        let mut of = [0usize; TILE];
        let (mut q, mut kq) = (0, 0);
        for (p, row) in nb.iter().enumerate().take(m) {
            let Some(u) = row.get(k).and_then(|&nbv| g.get(nbv)) else { continue };
            kq = t.put(q, &[head(u, cb)]);
            if let Some(d) = of.get_mut(q) {
                *d = p;
            }
            q += 1;
        }
        if q == 0 {
            continue;
        }
        let n = if q >= CONV_WHOLE { TILE } else { q };
        for a in ca.acc.iter_mut().take(n) {
            if let Some(a) = a.get_mut(..rows) {
                a.fill(0);
            }
        }
        let wk = conv.weight.row_block(k * cb, cb);
        let spec = TileSpec { w: &wk, k0: 0, kp: kq, rows, xstride: 2 * W, astride: W };
        rows_product::<K, TILE>(kernel, &spec, t.x.as_flattened(), ca.acc.as_flattened_mut(), n);
        for (j, &p) in of.iter().enumerate().take(q) {
            let (Some(d), Some(s)) = (t.acc.get_mut(p), ca.acc.get(j)) else { continue };
            for (d, &s) in d.iter_mut().zip(s.iter()).take(rows) {
                *d = d.wrapping_add(s);
            }
        }
    }
}

/// The tile product of `spec` for the first `m` of `N` input rows: one product of `N` rows where all are wanted,
/// else row by row (each row at `p * xstride` of `x`, its accumulators at `p * astride` of `acc`).
#[inline(always)]
fn rows_product<K: Kernel, const N: usize>(kernel: &K, spec: &TileSpec<'_, '_>, x: &[i16], acc: &mut [i32], m: usize) {
    if m == N {
        kernel.tile_i8::<N>(spec, x, acc);
    } else {
        for p in 0..m.min(N) {
            let xp = x.get(p * spec.xstride..).unwrap_or(&[]);
            let ap = acc.get_mut(p * spec.astride..).unwrap_or(&mut []);
            kernel.tile_i8::<1>(spec, xp, ap);
        }
    }
}

/// The history columns of `fc1`'s int8 weight (`c .. c + HISTORY_INPUTS`) transposed, `[j][o]`, one word per
/// weight (its i8 value, read back signed), laid over free activation words: [`history_into`] reads eight outputs'
/// weights of column `j` as one contiguous run instead of gathering them from eight rows for every agent.
struct HistoryT<'s, T> {
    words: &'s [T],
    /// Outputs (`fc1`'s rows).
    h: usize,
}

impl<'s, T: ActWord> HistoryT<'s, T> {
    /// Transposes the history columns of `l` (`h` rows) into `scratch`; `None` without `head_history`, where
    /// `scratch` is too short (the per-agent gather then runs) or the matrix is not that shape.
    #[cfg_attr(target_arch = "x86_64", inline(always))]
    fn of(l: &Layer<'_>, c: usize, h: usize, history: bool, scratch: &'s mut [T]) -> Option<Self> {
        if !history || l.weight.cols() != c + HISTORY_INPUTS || l.weight.rows() < h {
            return None;
        }
        let words = scratch.get_mut(..HISTORY_INPUTS.checked_mul(h)?)?;
        for o in 0..h {
            let row = l.weight.row_i8(o).get(c..).unwrap_or(&[]);
            for (j, &w) in row.iter().enumerate().take(HISTORY_INPUTS) {
                if let Some(d) = words.get_mut(j * h + o) {
                    *d = T::of(w as i8 as i32);
                }
            }
        }
        Some(HistoryT { words, h })
    }

    /// The weights of outputs `o0 .. o0 + n` in column `j`.
    #[inline(always)]
    fn column(&self, j: usize, o0: usize, n: usize) -> &[T] {
        let at = j * self.h + o0;
        self.words.get(at..at + n).unwrap_or(&[])
    }
}

/// Adds the history input's part of `fc1` (columns `c..c + x_h.len()` of its int8 weight) to the accumulators:
/// per output `o`, `t = sum_j w[o][c + j] * x_h[j]` (f32, `j` ascending), then `acc[o] += round(t / s_in)` (ties
/// away from zero, saturated), `s_in` the pooled input's scale. Nothing without `head_history` (`x_h` empty).
#[cfg_attr(target_arch = "x86_64", inline(always))]
fn history_into<T: ActWord>(l: &Layer<'_>, c: usize, x_h: &[f32], ht: Option<&HistoryT<'_, T>>, acc: &mut [i32]) {
    if x_h.is_empty() {
        return;
    }
    /// Outputs summed side by side: independent chains of f32 additions (one chain is bound by the adder's
    /// latency), each in its own output's order, so the same bits as one output at a time.
    const LANES: usize = 8;
    let s_in = l.q.s_in();
    // the weights of LANES outputs transposed (column j of the history part: one f32 per output) so that the
    // LANES sums step through j together in vector registers; a missing weight (a lane past the layer) is 0, and
    // `t + 0 * x` is `t` for the finite inputs the scene's contract gives (`t` starts at +0 and so is never -0)
    let mut wt = [[0.0f32; LANES]; HISTORY_INPUTS];
    for (g, accs) in acc.chunks_mut(LANES).enumerate() {
        let ws: [&[u8]; LANES] = core::array::from_fn(|k| {
            if k < accs.len() {
                l.weight.row_i8(g * LANES + k).get(c..).unwrap_or(&[])
            } else {
                &[]
            }
        });
        let mut t = [0.0f32; LANES];
        if let (Some(ht), true) = (ht, x_h.len() <= HISTORY_INPUTS) {
            // the transposed columns: the group's weights of column j are contiguous (a whole group as one array)
            for (j, &x) in x_h.iter().enumerate() {
                let col = ht.column(j, g * LANES, accs.len());
                match col.first_chunk::<LANES>() {
                    Some(col) => {
                        for (t, &w) in t.iter_mut().zip(col) {
                            *t += w.widen(true) as f32 * x;
                        }
                    }
                    None => {
                        for (t, &w) in t.iter_mut().zip(col) {
                            *t += w.widen(true) as f32 * x;
                        }
                    }
                }
            }
        } else if x_h.len() <= HISTORY_INPUTS {
            wt.iter_mut().for_each(|wj| *wj = [0.0; LANES]);
            for (lane, w) in ws.iter().enumerate() {
                for (wj, &wq) in wt.iter_mut().zip(w.iter()) {
                    if let Some(d) = wj.get_mut(lane) {
                        *d = (wq as i8) as f32;
                    }
                }
            }
            for (wj, &x) in wt.iter().zip(x_h) {
                for (t, &w) in t.iter_mut().zip(wj) {
                    *t += w * x;
                }
            }
        } else {
            for (j, &x) in x_h.iter().enumerate() {
                for (t, w) in t.iter_mut().zip(&ws) {
                    if let Some(&wq) = w.get(j) {
                        *t += (wq as i8) as f32 * x;
                    }
                }
            }
        }
        for (a, t) in accs.iter_mut().zip(t) {
            *a = a.saturating_add(libm::roundf(t / s_in) as i32);
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    use crate::quant::tests::Rng;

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

    /// `Tile::dense` against `sat32(b + sum w x)` in i64, with the bias first (small biases) and after the product
    /// (biases too large for `Requant::bias_first`, some sums saturating), for every kernel this CPU runs.
    #[test]
    fn dense_starts_at_the_bias_only_where_it_cannot_overflow() {
        use crate::kernels::{DType, Native, Portable, Vector};
        const W: usize = 32;
        let (rows, cols, m) = (W, 2 * W, TILE);
        let mut r = Rng(5);
        let w: std::vec::Vec<u8> = (0..rows * cols).map(|_| r.next() as u8).collect();
        let mut t: Tile<W> = Tile::new();
        for p in 0..m {
            for k in 0..cols {
                // input row p at stride 2 W (`Tile::put`)
                t.x.as_flattened_mut()[p * 2 * W + k] = (r.next() % 65_536) as i32 as i16;
            }
        }
        let fan_in = cols as i64 * (1 << 22);
        for (big, expect_first) in [(false, true), (true, false)] {
            let bias: std::vec::Vec<i32> = (0..rows)
                .map(|o| match (big, o % 2) {
                    (false, _) => (r.next() % (1 << 20)) as i32 - (1 << 19),
                    (true, 0) => i32::MAX - (r.next() % (1 << 24)) as i32,
                    (true, _) => i32::MIN + (r.next() % (1 << 24)) as i32,
                })
                .collect();
            let bb: std::vec::Vec<u8> = bias.iter().flat_map(|b| b.to_le_bytes()).collect();
            let layer = Layer {
                weight: Matrix::new(DType::I8, rows, cols, &w).unwrap(),
                bias: Vector::new(DType::I32, rows, &bb).unwrap(),
                q: crate::quant::Quant::EMPTY,
            };
            let pre = Requant::<W>::of(&layer);
            assert_eq!(pre.bias_first(cols), expect_first);
            // the bound itself: the largest |bias| that may start the sums, and one more
            let edge = i32::MAX as i64 - fan_in;
            assert!(big || (bias.iter().all(|b| (b.unsigned_abs() as i64) <= edge)));
            let want: std::vec::Vec<std::vec::Vec<i32>> = (0..m)
                .map(|p| {
                    (0..rows)
                        .map(|o| {
                            let s: i64 = (0..cols)
                                .map(|k| (w[o * cols + k] as i8 as i64) * t.x.as_flattened()[p * 2 * W + k] as i64)
                                .sum();
                            sat32(bias[o] as i64 + s)
                        })
                        .collect()
                })
                .collect();
            let check = |t: &Tile<W>, name: &str| {
                for (p, want) in want.iter().enumerate() {
                    assert_eq!(t.acc(p, rows), &want[..], "{name}, big {big}, row {p}");
                }
            };
            t.dense(&Portable, &layer, &pre, cols, m, rows);
            check(&t, "Portable");
            t.dense(&Native, &layer, &pre, cols, m, rows);
            check(&t, "Native");
        }
    }

    #[test]
    fn bias_first_bound() {
        use crate::kernels::{DType, Vector};
        let one = [0u8; 1];
        for (b, fan_in, first) in [
            (i32::MAX - 64 * (1 << 22), 64, true),
            (i32::MAX - 64 * (1 << 22) + 1, 64, false),
            (i32::MIN + 64 * (1 << 22) + 1, 64, true),
            (i32::MIN + 64 * (1 << 22), 64, false),
            (0, 511, true),
            (0, 512, false),
            (0, usize::MAX, false),
        ] {
            let bb = b.to_le_bytes();
            let layer = Layer {
                weight: Matrix::new(DType::I8, 1, 1, &one).unwrap(),
                bias: Vector::new(DType::I32, 1, &bb).unwrap(),
                q: crate::quant::Quant::EMPTY,
            };
            assert_eq!(Requant::<4>::of(&layer).bias_first(fan_in), first, "bias {b} fan-in {fan_in}");
        }
    }
}
