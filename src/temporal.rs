//! MODEL.md 3.3: the temporal module of one block (multi-interval learning, instance max pooling, output).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::BlockWeights;
use crate::kernels::{linear, Kernel};
use crate::observer::{Observer, Tap};
use crate::preprocess::Instance;
use crate::scatter::{copy, for_each_run, run_max, run_mean};

/// Buffers the temporal module works in.
pub struct Buffers<'a, const W: usize> {
    /// `S_b` (input, width C).
    pub s: &'a [[f32; W]],
    /// `O` (width 2Cm).
    pub o: &'a mut [[f32; W]],
    /// `F_{b+1}` (output, width C).
    pub out: &'a mut [[f32; W]],
    /// Instance index per point.
    pub ins: &'a [u32],
    /// Key frame per point.
    pub kt: &'a [u8],
    /// Surviving instances.
    pub inst: &'a [Instance],
    /// Scratch rows.
    pub tmp: &'a mut [[f32; W]; 4],
}

/// Runs the temporal module of block `b` on `n` points with widths `c` (C) and `cm` (Cm).
#[allow(clippy::too_many_arguments)]
pub fn run<K: Kernel, O: Observer, const W: usize>(
    kernel: &K,
    w: &BlockWeights<'_>,
    b: usize,
    c: usize,
    cm: usize,
    intervals: &[u32],
    n: usize,
    buf: Buffers<'_, W>,
    obs: &mut O,
) {
    let bt = b as u8;
    let [t0, t1, _, _] = buf.tmp;
    let o = buf.o.get_mut(..n).unwrap_or(&mut []);
    for (j, (&t, layer)) in intervals.iter().zip(w.mil.iter()).enumerate() {
        for (i, (row, s)) in o.iter_mut().zip(buf.s).enumerate() {
            let ft = t0.get_mut(..cm).unwrap_or(&mut []);
            if j == 0 {
                linear(kernel, layer, &[s.get(..c).unwrap_or(&[])], ft, true);
            } else {
                linear(kernel, layer, &[row.get(..2 * cm).unwrap_or(&[])], ft, true);
            }
            copy(row.get_mut(cm..2 * cm).unwrap_or(&mut []), ft);
            obs.row(Tap::Mil(bt, j as u8), i, ft);
        }
        let t = t.max(1);
        let key = |i: usize| {
            let ins = buf.ins.get(i).copied().unwrap_or(0) as u64;
            let k = buf.kt.get(i).copied().unwrap_or(0) as u32 / t;
            (ins << 32) | k as u64
        };
        for_each_run(n, key, |a, e| {
            let g = t1.get_mut(..cm).unwrap_or(&mut []);
            let rows = o.get_mut(a..e).unwrap_or(&mut []);
            run_mean(rows, cm, cm, g);
            for row in rows.iter_mut() {
                copy(row.get_mut(..cm).unwrap_or(&mut []), g);
            }
        });
    }
    for (q, inst) in buf.inst.iter().enumerate() {
        let rows = o.get(inst.range()).unwrap_or(&[]);
        let pool = t1.get_mut(..2 * cm).unwrap_or(&mut []);
        run_max(rows, 2 * cm, pool);
        obs.row(Tap::Pool(bt), q, pool);
        for (i, (row, out)) in rows.iter().zip(buf.out.get_mut(inst.range()).unwrap_or(&mut [])).enumerate() {
            let f = t0.get_mut(..c).unwrap_or(&mut []);
            linear(kernel, &w.out, &[pool, row.get(..2 * cm).unwrap_or(&[])], f, true);
            copy(out.get_mut(..c).unwrap_or(&mut []), f);
            obs.row(Tap::Temporal(bt), inst.start as usize + i, f);
        }
    }
}
