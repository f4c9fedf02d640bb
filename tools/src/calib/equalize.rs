//! Cross-layer channel equalization and empirical bias correction of f32 weights before int8 quantization
//! (docs/QUANTIZATION.md, "Equalization" and "Bias correction").
//!
//! **Equalization.** Every ReLU activation `a = ReLU(W x + b)` of the network may have each channel `c` divided by a
//! positive factor `s_c` without changing the network's function: row `c` of the producer (`W[c, :]`, `b[c]`) is
//! divided by `s_c` (positive homogeneity of ReLU) and every column of a consumer that reads channel `c` is
//! multiplied by `s_c`. Means, max-pools and gathers of the activation commute with the per-channel factor; the
//! residual `V2 = ReLU(V1 + Z)` gives `V1`, `Z` and `V2` one factor per channel (one [`Site`]). With
//! `s_c = (range_c / max_c range_c)^alpha` (clamped to `[min_factor, 1]`) the channel ranges of a tensor become
//! (nearly, for `alpha = 1`) equal, so its single per-tensor int8 scale no longer wastes levels on the small
//! channels. The geometry columns of the point and voxel-to-point layers belong to their producer's rows and are
//! scaled with them.
//!
//! **Bias correction.** The int8 model's per-channel mean output error against the f32 model (measured on
//! calibration scenes, over the rows where the f32 value is positive for ReLU outputs) is subtracted from the
//! producing layer's f32 bias before it is quantized to int32.

use std::collections::{BTreeMap, HashMap};

use anyhow::{anyhow, Result};
use tpcn::config::BLOCKS;
use tpcn::{Config, Model, Observer, Tap, TensorId};

use crate::dataset::Scene;
use crate::weights::Tensors;

/// Per-channel statistic of every observed activation (`Tap` -> one value per channel).
pub type ChannelStats = HashMap<Tap, Vec<f64>>;

/// Options of [`equalize`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EqOptions {
    /// Migration strength: `s_c = (range_c / max range)^alpha`; 0 leaves the weights unchanged, 1 equalizes fully.
    pub alpha: f64,
    /// Smallest factor (a channel is amplified at most `1 / min_factor` times).
    pub min_factor: f64,
}

impl Default for EqOptions {
    fn default() -> Self {
        EqOptions { alpha: 1.0, min_factor: 1.0 / 64.0 }
    }
}

/// Per-channel maximum of `|x|` per tap.
#[derive(Default)]
struct RangeObs(ChannelStats);

impl Observer for RangeObs {
    fn row(&mut self, tap: Tap, _index: usize, values: &[f32]) {
        let r = self.0.entry(tap).or_insert_with(|| vec![0.0; values.len()]);
        if r.len() < values.len() {
            r.resize(values.len(), 0.0);
        }
        for (m, v) in r.iter_mut().zip(values) {
            *m = m.max(v.abs() as f64);
        }
    }
}

/// The per-channel largest `|x|` of every activation of the f32 `model` over `scenes`.
pub fn channel_ranges(model: &Model<'_>, scenes: &[Scene]) -> Result<ChannelStats> {
    let mut engine = super::F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = super::SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut obs = RangeObs::default();
    for s in crate::progress::iter(scenes, "equalization ranges", "scenes") {
        super::load_core(s, &mut core)?;
        engine.predict_observed(model, &core, &mut obs).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
    }
    Ok(obs.0)
}

/// One column range of a consumer weight that reads an activation: tensor name and the first column.
struct Read {
    weight: String,
    col: usize,
}

/// One equalization site: the activation channels that share a factor, who produces them, who reads them.
struct Site {
    /// Taps whose per-channel ranges decide the factor (geometric mean over the taps' normalized ranges).
    taps: Vec<Tap>,
    /// Producer layer names (`weight` rows and `bias` divided by the factor).
    producers: Vec<String>,
    /// Consumer column ranges (multiplied by the factor).
    readers: Vec<Read>,
    /// Index of the site whose largest range normalizes this one (sites sharing one activation scale), or own.
    norm_group: usize,
}

fn blk(b: usize, l: &str) -> String {
    format!("blocks.{b}.{l}")
}

fn rd(weight: String, col: usize) -> Read {
    Read { weight, col }
}

/// Every site of the network, in network order.
fn sites(cfg: &Config) -> Vec<Site> {
    let (c, cm, n) = (cfg.width, cfg.temporal, cfg.n_intervals);
    let mut out = Vec::new();
    let mut push = |taps: Vec<Tap>, producers: Vec<String>, readers: Vec<Read>, shared_with_prev: bool| {
        let k = out.len();
        let norm_group = if shared_with_prev { k - 1 } else { k };
        out.push(Site { taps, producers, readers, norm_group });
    };
    for b in 0..BLOCKS {
        let bt = b as u8;
        let v = |l: &str| blk(b, &format!("voxel.{l}"));
        // V1 and V2 (residual): proj and up produce, down and to_point read
        push(
            vec![Tap::VoxelProj(bt), Tap::VoxelOut(bt)],
            vec![v("proj"), v("up")],
            vec![rd(v("down.weight"), 0), rd(v("to_point.weight"), 0)],
            false,
        );
        push(vec![Tap::VoxelDown(bt)], vec![v("down")], vec![rd(v("conv.weight"), 0)], false);
        push(vec![Tap::VoxelConv(bt)], vec![v("conv")], vec![rd(v("up.weight"), 0)], false);
        // pt and vx share the fusion's input scale: normalized together
        push(vec![Tap::PointBranch(bt)], vec![blk(b, "point")], vec![rd(blk(b, "fuse.weight"), 0)], false);
        push(vec![Tap::VoxelToPoint(bt)], vec![v("to_point")], vec![rd(blk(b, "fuse.weight"), c)], true);
        let mil = |j: usize| blk(b, &format!("temporal.mil.{j}"));
        push(vec![Tap::Spatial(bt)], vec![blk(b, "fuse")], vec![rd(format!("{}.weight", mil(0)), 0)], false);
        for j in 0..n {
            // O = [G ; Ft]: both halves carry Ft's channels; the last O is read by out as R = [Q ; O]
            let readers = if j + 1 < n {
                vec![rd(format!("{}.weight", mil(j + 1)), 0), rd(format!("{}.weight", mil(j + 1)), cm)]
            } else {
                (0..4).map(|k| rd(blk(b, "temporal.out.weight"), k * cm)).collect()
            };
            push(vec![Tap::Mil(bt, j as u8)], vec![mil(j)], readers, false);
        }
        let readers = if b + 1 < BLOCKS {
            vec![rd(blk(b + 1, "point.weight"), 2), rd(blk(b + 1, "voxel.proj.weight"), 0)]
        } else {
            vec![rd("head.fc1.weight".into(), 0)]
        };
        push(vec![Tap::Temporal(bt)], vec![blk(b, "temporal.out")], readers, false);
    }
    push(vec![Tap::HeadHidden1], vec!["head.fc1".into()], vec![rd("head.fc2.weight".into(), 0)], false);
    let mut h2_readers = vec![rd("head.traj.weight".into(), 0), rd("head.disp.weight".into(), 0)];
    if cfg.mode_scores {
        h2_readers.push(rd("head.score.weight".into(), 0));
    }
    push(vec![Tap::HeadHidden2], vec!["head.fc2".into()], h2_readers, false);
    out
}

/// Tensor ids by name, with their shapes' dims.
fn ids(cfg: &Config) -> BTreeMap<String, (TensorId, Vec<usize>)> {
    TensorId::all(cfg).map(|(id, s)| (id.to_string(), (id, s.dims().to_vec()))).collect()
}

/// `(rows, cols, row index -> output channel)` view of a weight's dims: `[out, in]`, or the conv's `[9, out, in]`.
fn layout(dims: &[usize]) -> (usize, usize, usize) {
    match dims {
        [k, o, i] => (k * o, *i, *o),
        [o, i] => (*o, *i, *o),
        _ => (0, 0, 1),
    }
}

/// The equalization factors of every site from per-channel ranges: `(producer names, reader columns, factors)`.
fn factors(cfg: &Config, ranges: &ChannelStats, opt: EqOptions) -> Vec<(Site, Vec<f64>)> {
    let all = sites(cfg);
    // per site: the normalized (to the tap's max) geometric-mean range of its taps, and its raw max
    let norm: Vec<Vec<f64>> = all
        .iter()
        .map(|s| {
            let rs: Vec<&Vec<f64>> = s.taps.iter().filter_map(|t| ranges.get(t)).collect();
            let nch = rs.iter().map(|r| r.len()).max().unwrap_or(0);
            (0..nch)
                .map(|ch| {
                    let mut lg = 0.0;
                    for r in &rs {
                        let v = r.get(ch).copied().unwrap_or(0.0);
                        if v <= 0.0 {
                            return 0.0;
                        }
                        lg += v.ln();
                    }
                    (lg / rs.len().max(1) as f64).exp()
                })
                .collect()
        })
        .collect();
    let gmax: Vec<f64> = (0..all.len())
        .map(|k| {
            let g = all.get(k).map_or(k, |s| s.norm_group);
            all.iter()
                .enumerate()
                .filter(|(i, s)| *i == g || s.norm_group == g)
                .flat_map(|(i, _)| norm.get(i).into_iter().flatten().copied())
                .fold(0.0, f64::max)
        })
        .collect();
    all.into_iter()
        .zip(norm)
        .zip(gmax)
        .map(|((s, r), m)| {
            let f = r
                .iter()
                .map(|&v| if v > 0.0 && m > 0.0 { (v / m).powf(opt.alpha).clamp(opt.min_factor, 1.0) } else { 1.0 })
                .collect();
            (s, f)
        })
        .collect()
}

/// Equalized copy of `t`: every site's channels divided by its factor (producer rows and biases) and its readers'
/// columns multiplied by it. The f32 network function is unchanged (up to f32 rounding).
pub fn equalize(cfg: &Config, t: &Tensors, ranges: &ChannelStats, opt: EqOptions) -> Result<Tensors> {
    let names = ids(cfg);
    let mut out = Tensors(t.0.clone());
    fn get<'t>(
        names: &BTreeMap<String, (TensorId, Vec<usize>)>,
        out: &'t mut Tensors,
        name: &str,
    ) -> Result<(Vec<usize>, &'t mut Vec<f32>)> {
        let (id, dims) = names.get(name).ok_or_else(|| anyhow!("equalization: no tensor `{name}`"))?;
        let v = out.0.get_mut(id).ok_or_else(|| anyhow!("equalization: missing tensor `{name}`"))?;
        Ok((dims.clone(), v))
    }
    for (site, f) in factors(cfg, ranges, opt) {
        if f.iter().all(|&x| x == 1.0) {
            continue;
        }
        for p in &site.producers {
            let (dims, w) = get(&names, &mut out, &format!("{p}.weight"))?;
            let (rows, cols, nch) = layout(&dims);
            for r in 0..rows {
                let s = f.get(r % nch.max(1)).copied().unwrap_or(1.0);
                for x in w.iter_mut().skip(r * cols).take(cols) {
                    *x = (*x as f64 / s) as f32;
                }
            }
            let (_, bias) = get(&names, &mut out, &format!("{p}.bias"))?;
            for (x, s) in bias.iter_mut().zip(&f) {
                *x = (*x as f64 / s) as f32;
            }
        }
        for rdr in &site.readers {
            let (dims, w) = get(&names, &mut out, &rdr.weight)?;
            let (rows, cols, _) = layout(&dims);
            if rdr.col + f.len() > cols {
                return Err(anyhow!("equalization: `{}` has {cols} columns, reads {}..", rdr.weight, rdr.col));
            }
            for r in 0..rows {
                for (x, s) in w.iter_mut().skip(r * cols + rdr.col).take(f.len()).zip(&f) {
                    *x = (*x as f64 * s) as f32;
                }
            }
        }
    }
    Ok(out)
}

/// Per-channel mean error of an int8 model's activations against the f32 model's (real units), with the number
/// of rows counted per channel.
#[derive(Default)]
struct ErrAcc(HashMap<Tap, (Vec<f64>, Vec<u64>)>);

/// The rows of the taps in `taps` (all taps with a bias when empty), in the order the engine reports them (so
/// that every sum over them is deterministic), with an index by `(tap, row)`.
#[derive(Default)]
struct Rows {
    taps: Vec<Tap>,
    rows: Vec<((Tap, usize), Vec<f32>)>,
    at: HashMap<(Tap, usize), usize>,
}

impl Rows {
    fn new(taps: &[Tap]) -> Rows {
        Rows { taps: taps.to_vec(), ..Rows::default() }
    }

    fn get(&self, key: &(Tap, usize)) -> Option<&Vec<f32>> {
        self.at.get(key).and_then(|&k| self.rows.get(k)).map(|r| &r.1)
    }
}

impl Observer for Rows {
    fn row(&mut self, tap: Tap, index: usize, values: &[f32]) {
        if (self.taps.is_empty() && bias_of(tap).is_some()) || self.taps.contains(&tap) {
            self.at.insert((tap, index), self.rows.len());
            self.rows.push(((tap, index), values.to_vec()));
        }
    }
}

/// Taps without a ReLU (every row counts); the others count the rows where the f32 value is positive.
fn linear_tap(t: Tap) -> bool {
    matches!(t, Tap::HeadTraj | Tap::HeadDisp | Tap::HeadScore)
}

/// The bias that corrects tap `t`'s mean error and how a tap channel maps to it (`HeadTraj` rows are per mode).
fn bias_of(t: Tap) -> Option<String> {
    Some(match t {
        Tap::VoxelProj(b) => blk(b as usize, "voxel.proj.bias"),
        Tap::VoxelDown(b) => blk(b as usize, "voxel.down.bias"),
        Tap::VoxelConv(b) => blk(b as usize, "voxel.conv.bias"),
        Tap::VoxelOut(b) => blk(b as usize, "voxel.up.bias"),
        Tap::PointBranch(b) => blk(b as usize, "point.bias"),
        Tap::VoxelToPoint(b) => blk(b as usize, "voxel.to_point.bias"),
        Tap::Spatial(b) => blk(b as usize, "fuse.bias"),
        Tap::Mil(b, j) => blk(b as usize, &format!("temporal.mil.{j}.bias")),
        Tap::Temporal(b) => blk(b as usize, "temporal.out.bias"),
        Tap::HeadHidden1 => "head.fc1.bias".into(),
        Tap::HeadHidden2 => "head.fc2.bias".into(),
        Tap::HeadTraj => "head.traj.bias".into(),
        Tap::HeadDisp => "head.disp.bias".into(),
        Tap::HeadScore => "head.score.bias".into(),
        Tap::Input | Tap::VoxelMean(_) | Tap::Pool(_) | Tap::HeadMean | Tap::HeadHistory => return None,
    })
}

/// The mean error per bias element of `q` (int8) against `f` (f32, same weights) over `scenes`, for the taps
/// `only` (every tap with a bias when empty): bias name -> per-element mean of `q - f` (0 where no row counted).
/// ReLU outputs count the rows where the f32 value is positive, or every row with `all_rows` (which also sees
/// the rectified noise of rows that f32 leaves at 0).
pub fn mean_errors(
    cfg: &Config,
    f: &Model<'_>,
    q: &Model<'_>,
    scenes: &[Scene],
    only: &[Tap],
    all_rows: bool,
) -> Result<BTreeMap<String, Vec<f64>>> {
    let mut engine = super::F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = super::SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut acc = ErrAcc::default();
    let k = cfg.modes;
    for s in crate::progress::iter(scenes, "bias correction", "scenes") {
        super::load_core(s, &mut core)?;
        let (mut ra, mut rb) = (Rows::new(only), Rows::new(only));
        engine.predict_observed(f, &core, &mut ra).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        engine.predict_observed(q, &core, &mut rb).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        for ((tap, i), fa) in &ra.rows {
            if bias_of(*tap).is_none() {
                continue;
            }
            let Some(fb) = rb.get(&(*tap, *i)) else { continue };
            // HeadTraj row `agent * K + m` holds bias elements m * 2T ..
            let off = if *tap == Tap::HeadTraj { (i % k.max(1)) * fa.len() } else { 0 };
            let e = acc.0.entry(*tap).or_default();
            let need = off + fa.len();
            if e.0.len() < need {
                e.0.resize(need, 0.0);
                e.1.resize(need, 0);
            }
            for (ch, (x, y)) in fa.iter().zip(fb).enumerate() {
                if all_rows || linear_tap(*tap) || *x > 0.0 {
                    if let (Some(s), Some(n)) = (e.0.get_mut(off + ch), e.1.get_mut(off + ch)) {
                        *s += (*y - *x) as f64;
                        *n += 1;
                    }
                }
            }
        }
    }
    Ok(acc
        .0
        .into_iter()
        .filter_map(|(t, (s, n))| {
            let m = s.iter().zip(&n).map(|(s, &n)| if n > 0 { s / n as f64 } else { 0.0 }).collect();
            Some((bias_of(t)?, m))
        })
        .collect())
}

/// The taps with a bias, in network order (a layer's input is corrected before the layer): the stages of
/// sequential bias correction ([`bias_correct`]); taps of one stage do not feed each other.
pub fn correction_order(cfg: &Config) -> Vec<Vec<Tap>> {
    let mut out = Vec::new();
    for b in 0..BLOCKS as u8 {
        out.push(vec![Tap::VoxelProj(b), Tap::PointBranch(b)]);
        out.push(vec![Tap::VoxelDown(b)]);
        out.push(vec![Tap::VoxelConv(b)]);
        out.push(vec![Tap::VoxelOut(b)]);
        out.push(vec![Tap::VoxelToPoint(b)]);
        out.push(vec![Tap::Spatial(b)]);
        for j in 0..cfg.n_intervals as u8 {
            out.push(vec![Tap::Mil(b, j)]);
        }
        out.push(vec![Tap::Temporal(b)]);
    }
    out.push(vec![Tap::HeadHidden1]);
    out.push(vec![Tap::HeadHidden2]);
    out.push(vec![Tap::HeadTraj, Tap::HeadDisp, Tap::HeadScore]);
    out
}

/// Options of [`bias_correct`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BcOptions {
    /// Fraction of the measured mean error corrected.
    pub gain: f64,
    /// Mean over every row of a ReLU output, not only the rows where f32 is positive.
    pub all_rows: bool,
    /// The head's outputs (`traj`, `disp`, linear) get a per-element gain and offset fitted by least squares
    /// (f32 on int8) instead of an offset only: [`fit_head`].
    pub head_fit: bool,
}

impl Default for BcOptions {
    fn default() -> Self {
        BcOptions { gain: 1.0, all_rows: false, head_fit: false }
    }
}

/// Sequential empirical bias correction: for each stage of [`correction_order`], the int8 model of `t` (written
/// by `write`) is measured against the f32 model `f` on `scenes` and the stage's biases in `t` are corrected by
/// `gain` times the mean error; later stages see the earlier corrections. Returns the last int8 blob.
pub fn bias_correct(
    cfg: &Config,
    f: &Model<'_>,
    t: &mut Tensors,
    scenes: &[Scene],
    opt: BcOptions,
    write: &dyn Fn(&Tensors) -> Result<Vec<u8>>,
) -> Result<Vec<u8>> {
    let mut blob = write(t)?;
    for stage in correction_order(cfg) {
        let q = Model::from_bytes(&blob).map_err(|e| anyhow!("{e}"))?;
        if opt.head_fit && stage.contains(&Tap::HeadTraj) {
            let fit = fit_head(cfg, f, &q, scenes)?;
            apply_head_fit(cfg, t, &fit)?;
        } else {
            let errs = mean_errors(cfg, f, &q, scenes, &stage, opt.all_rows)?;
            correct_biases(cfg, t, &errs, opt.gain)?;
        }
        blob = write(t)?;
    }
    Ok(blob)
}

/// Per output element of `head.traj` and `head.disp` (layer name -> elements), the least-squares `(a, b)` of
/// `f ~= a q + b` between the f32 model's and the int8 model's outputs over every forecast agent of `scenes`
/// (`a = 1, b = mean(f - q)` where the int8 output barely varies; `a` clamped to `0.5..=2`).
pub fn fit_head(
    cfg: &Config,
    f: &Model<'_>,
    q: &Model<'_>,
    scenes: &[Scene],
) -> Result<BTreeMap<String, Vec<(f64, f64)>>> {
    let mut engine = super::F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = super::SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let k = cfg.modes.max(1);
    // per element: n, sum q, sum f, sum qq, sum qf
    let mut acc: BTreeMap<&str, Vec<[f64; 5]>> = BTreeMap::new();
    let taps = [Tap::HeadTraj, Tap::HeadDisp];
    for s in crate::progress::iter(scenes, "head fit", "scenes") {
        super::load_core(s, &mut core)?;
        let (mut ra, mut rb) = (Rows::new(&taps), Rows::new(&taps));
        engine.predict_observed(f, &core, &mut ra).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        engine.predict_observed(q, &core, &mut rb).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        for ((tap, i), fa) in &ra.rows {
            let Some(fb) = rb.get(&(*tap, *i)) else { continue };
            let (name, off) = if *tap == Tap::HeadTraj { ("head.traj", (i % k) * fa.len()) } else { ("head.disp", 0) };
            let e = acc.entry(name).or_default();
            if e.len() < off + fa.len() {
                e.resize(off + fa.len(), [0.0; 5]);
            }
            for (a, (x, y)) in e.iter_mut().skip(off).zip(fa.iter().zip(fb)) {
                let (x, y) = (*x as f64, *y as f64);
                *a = [a[0] + 1.0, a[1] + y, a[2] + x, a[3] + y * y, a[4] + y * x];
            }
        }
    }
    Ok(acc
        .into_iter()
        .map(|(name, v)| {
            let fit = v
                .iter()
                .map(|&[n, sq, sf, sqq, sqf]| {
                    if n < 2.0 {
                        return (1.0, 0.0);
                    }
                    let (mq, mf) = (sq / n, sf / n);
                    let var = sqq / n - mq * mq;
                    let cov = sqf / n - mq * mf;
                    let a = if var > 1e-12 * (1.0 + mq * mq) { (cov / var).clamp(0.5, 2.0) } else { 1.0 };
                    (a, mf - a * mq)
                })
                .collect();
            (name.to_string(), fit)
        })
        .collect())
}

/// Applies [`fit_head`]'s `(a, b)`: row `e` of the layer's weight times `a`, its bias `a * bias + b`.
pub fn apply_head_fit(cfg: &Config, t: &mut Tensors, fit: &BTreeMap<String, Vec<(f64, f64)>>) -> Result<()> {
    let names = ids(cfg);
    for (layer, ab) in fit {
        let get = |n: &str| names.get(n).ok_or_else(|| anyhow!("head fit: no tensor `{n}`"));
        let (wid, dims) = get(&format!("{layer}.weight"))?;
        let (bid, _) = get(&format!("{layer}.bias"))?;
        let (_, cols, _) = layout(dims);
        let w = t.0.get_mut(wid).ok_or_else(|| anyhow!("head fit: missing `{layer}.weight`"))?;
        for (row, &(a, _)) in w.chunks_mut(cols.max(1)).zip(ab) {
            for x in row {
                *x = (*x as f64 * a) as f32;
            }
        }
        let b = t.0.get_mut(bid).ok_or_else(|| anyhow!("head fit: missing `{layer}.bias`"))?;
        for (x, &(a, c)) in b.iter_mut().zip(ab) {
            *x = (*x as f64 * a + c) as f32;
        }
    }
    Ok(())
}

/// Subtracts `gain` times each measured mean error from its bias in `t`.
pub fn correct_biases(cfg: &Config, t: &mut Tensors, errors: &BTreeMap<String, Vec<f64>>, gain: f64) -> Result<()> {
    let names = ids(cfg);
    for (name, e) in errors {
        let (id, _) = names.get(name).ok_or_else(|| anyhow!("bias correction: no tensor `{name}`"))?;
        let b = t.0.get_mut(id).ok_or_else(|| anyhow!("bias correction: missing tensor `{name}`"))?;
        for (x, d) in b.iter_mut().zip(e) {
            *x = (*x as f64 - gain * d) as f32;
        }
    }
    Ok(())
}
