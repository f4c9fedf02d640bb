//! MODEL.md 3.3: the temporal module of one block (multi-interval learning, instance max pooling, output).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::BlockWeights;
use crate::config::Config;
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
    /// Instance index per point (one per point: its length is the number of points).
    pub ins: &'a [u32],
    /// Key frame per point.
    pub kt: &'a [u8],
    /// Surviving instances.
    pub inst: &'a [Instance],
    /// Scratch rows.
    pub tmp: &'a mut [[f32; W]; 4],
}

/// Runs the temporal module (f32) of block `b` on the points of `buf` (`buf.ins.len()` of them), widths C and Cm
/// and the intervals from `cfg`.
pub fn run<K: Kernel, O: Observer, const W: usize>(
    kernel: &K,
    w: &BlockWeights<'_>,
    cfg: &Config,
    b: usize,
    buf: Buffers<'_, W>,
    obs: &mut O,
) {
    let (c, cm, intervals, n) = (cfg.width, cfg.temporal, cfg.intervals(), buf.ins.len());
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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;
    use crate::kernels::{DType, Layer, Matrix, Portable, Vector};
    use crate::observer::NoObserver;
    use crate::quant::Quant;
    use crate::scene::Kind;

    fn le(v: &[f32]) -> std::vec::Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// C = 1, Cm = 1, one interval t = 2, `mil.0` the identity: `O = [G ; S]` where `G` is the mean of `S` over
    /// the key `(ins, floor(kt / 2))`, and `out` picks one column of `[Q ; O]`.
    fn run_with(out_w: [f32; 4]) -> [f32; 7] {
        let (one, zero) = (le(&[1.0]), le(&[0.0]));
        let ow = le(&out_w);
        let mil = Layer {
            weight: Matrix::new(DType::F32, 1, 1, &one).unwrap(),
            bias: Vector::new(DType::F32, 1, &zero).unwrap(),
            q: Quant::EMPTY,
        };
        let out = Layer {
            weight: Matrix::new(DType::F32, 1, 4, &ow).unwrap(),
            bias: Vector::new(DType::F32, 1, &zero).unwrap(),
            q: Quant::EMPTY,
        };
        let mut w = BlockWeights::EMPTY;
        w.mil[0] = mil;
        w.out = out;
        // instance 0: kt 0, 1, 2, 3, 5 with S = 1..5; instance 1 (a lane): kt 0, 0 with S = 10, 20
        let s: [[f32; 4]; 7] = [1.0, 2.0, 3.0, 4.0, 5.0, 10.0, 20.0].map(|v| [v, 0.0, 0.0, 0.0]);
        let ins = [0, 0, 0, 0, 0, 1, 1];
        let kt = [0, 1, 2, 3, 5, 0, 0];
        let inst = [
            Instance { start: 0, len: 5, kind: Kind::Agent, source: 0, track: 0 },
            Instance { start: 5, len: 2, kind: Kind::Lane, source: 1, track: 0 },
        ];
        let mut o = [[0.0f32; 4]; 7];
        let mut f = [[0.0f32; 4]; 7];
        let mut tmp = [[0.0f32; 4]; 4];
        let mut intervals = [0; crate::config::MAX_INTERVALS];
        intervals[0] = 2;
        let cfg = Config { width: 1, temporal: 1, intervals, n_intervals: 1, ..Config::default() };
        run(
            &Portable,
            &w,
            &cfg,
            0,
            Buffers { s: &s, o: &mut o, out: &mut f, ins: &ins, kt: &kt, inst: &inst, tmp: &mut tmp },
            &mut NoObserver,
        );
        f.map(|r| r[0])
    }

    #[test]
    fn mil_keys_and_instance_pooling() {
        // F = G: groups {kt 0, 1} -> 1.5, {2, 3} -> 3.5, {5} -> 5; the lane is one group -> 15
        assert_eq!(run_with([0.0, 0.0, 1.0, 0.0]), [1.5, 1.5, 3.5, 3.5, 5.0, 15.0, 15.0]);
        // F = Ft (= S)
        assert_eq!(run_with([0.0, 0.0, 0.0, 1.0]), [1.0, 2.0, 3.0, 4.0, 5.0, 10.0, 20.0]);
        // F = Q[ins][0] = max of G over the instance
        assert_eq!(run_with([1.0, 0.0, 0.0, 0.0]), [5.0, 5.0, 5.0, 5.0, 5.0, 15.0, 15.0]);
        // F = Q[ins][1] = max of Ft; with weight -1 the ReLU clips to 0
        assert_eq!(run_with([0.0, 1.0, 0.0, 0.0]), [5.0, 5.0, 5.0, 5.0, 5.0, 20.0, 20.0]);
        assert_eq!(run_with([0.0, -1.0, 0.0, 0.0]), [0.0; 7]);
    }
}
