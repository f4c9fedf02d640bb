//! int8 calibration for `tpcn-tools convert --precision int8` (docs/QUANTIZATION.md).
//!
//! Runs the core's f32 path over calibration scenes with an [`Observer`] on every activation, builds a histogram
//! of `|x|` per scale group (the activations that share one scale), chooses each scale by one of three rules
//! ([`Method`]), writes the int8 blob with [`tpcn::quant::write_int8`], and measures each candidate blob against the
//! f32 model on held-out scenes of the same (train) split. `auto` keeps the candidate with the smallest error.

use std::collections::BTreeMap;
use std::sync::Mutex;

use anyhow::{anyhow, Result};
use tpcn::blob::TensorSource;
use tpcn::config::{BLOCKS, MAX_INTERVALS};
use tpcn::quant::{ActFormat, ActScales};
use tpcn::{Config, Model, Observer, Tap};

use crate::dataset::Scene;
use crate::weights::{to_blob, Tensors};

pub mod equalize;

pub use equalize::EqOptions;

/// How a scale is chosen from the histogram of `|x|` of its group.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Method {
    /// Clip at the largest `|x|` seen (min/max calibration, symmetric).
    Max,
    /// Clip at the 99.99th percentile of `|x|`.
    Percentile,
    /// Clip where the expected squared quantization error (clipping plus rounding) is smallest.
    Mse,
    /// Build all three, keep the one whose forecasts deviate least from f32 on held-out train scenes.
    Auto,
}

/// The percentile of [`Method::Percentile`].
pub const PERCENTILE: f64 = 0.9999;
/// Histogram bins per group.
const BINS: usize = 2048;

/// Which shared scale an activation belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Group {
    /// `F_0`.
    Input,
    /// `V1` of block b.
    Proj(u8),
    /// `U`.
    Down(u8),
    /// `W2`.
    Conv(u8),
    /// `V2`.
    VoxelOut(u8),
    /// `pt` and `vx` (one shared scale: the fusion's input).
    Pv(u8),
    /// `S_b`.
    Spatial(u8),
    /// `O` after interval j (`Ft`; `G` and `Q` are means and maxima of it).
    Mil(u8, u8),
    /// `F_{b+1}`.
    Out(u8),
    /// Head `h1`.
    H1,
    /// Head `h2`.
    H2,
}

impl Group {
    /// The positive levels of the group's integer format `a`: `signed_max` (127, 2047) for the signed input
    /// features, `relu_max` (255, 4095) for every other group (ReLU outputs, unsigned in the core): the scale of a
    /// clip value `c` is `c / levels`.
    pub fn levels(self, a: ActFormat) -> f64 {
        if self == Group::Input {
            a.signed_max() as f64
        } else {
            a.relu_max() as f64
        }
    }

    /// The group of a tap, or `None` for taps that inherit a scale (means, pools, head outputs).
    pub fn of(t: Tap) -> Option<Group> {
        Some(match t {
            Tap::Input => Group::Input,
            Tap::VoxelProj(b) => Group::Proj(b),
            Tap::VoxelDown(b) => Group::Down(b),
            Tap::VoxelConv(b) => Group::Conv(b),
            Tap::VoxelOut(b) => Group::VoxelOut(b),
            Tap::PointBranch(b) | Tap::VoxelToPoint(b) => Group::Pv(b),
            Tap::Spatial(b) => Group::Spatial(b),
            Tap::Mil(b, j) => Group::Mil(b, j),
            Tap::Temporal(b) => Group::Out(b),
            Tap::HeadHidden1 => Group::H1,
            Tap::HeadHidden2 => Group::H2,
            Tap::VoxelMean(_)
            | Tap::Pool(_)
            | Tap::HeadMean
            | Tap::HeadHistory
            | Tap::HeadDisp
            | Tap::HeadTraj
            | Tap::HeadScore => return None,
        })
    }
}

/// Histogram of `|x|` of one group: pass 1 finds the maximum, pass 2 fills `BINS` bins on `[0, max]`.
#[derive(Clone, Debug, Default)]
struct Hist {
    max: f32,
    bins: Vec<u64>,
}

/// The observer of both calibration passes.
#[derive(Default)]
struct Collector {
    pass2: bool,
    hist: BTreeMap<Group, Hist>,
}

impl Observer for Collector {
    fn row(&mut self, tap: Tap, _index: usize, values: &[f32]) {
        let Some(g) = Group::of(tap) else { return };
        // the input's calibrated scale is that of features 2 and 3 (dx, dy); the others have a fixed scale
        let values = if g == Group::Input { values.get(2..4).unwrap_or(&[]) } else { values };
        let h = self.hist.entry(g).or_default();
        if !self.pass2 {
            for v in values {
                h.max = h.max.max(v.abs());
            }
            return;
        }
        if h.bins.is_empty() {
            h.bins = vec![0; BINS];
        }
        let k = if h.max > 0.0 { BINS as f32 / h.max } else { 0.0 };
        for v in values {
            let b = ((v.abs() * k) as usize).min(BINS - 1);
            h.bins[b] += 1;
        }
    }
}

impl Hist {
    fn centre(&self, b: usize) -> f64 {
        (b as f64 + 0.5) * self.max as f64 / BINS as f64
    }

    /// The clipping value of `method` (not `Auto`).
    fn clip(&self, method: Method, levels: f64) -> f64 {
        let max = self.max as f64;
        if max <= 0.0 || self.bins.is_empty() {
            return 1.0;
        }
        match method {
            Method::Max | Method::Auto => max,
            Method::Percentile => {
                let total: u64 = self.bins.iter().sum();
                let want = (total as f64 * PERCENTILE).ceil() as u64;
                let mut acc = 0;
                for (b, &n) in self.bins.iter().enumerate() {
                    acc += n;
                    if acc >= want {
                        return (b + 1) as f64 * max / BINS as f64;
                    }
                }
                max
            }
            Method::Mse => {
                let mut best = (f64::INFINITY, max);
                for k in 1..=128 {
                    let c = max * k as f64 / 128.0;
                    let s = c / levels;
                    let mut err = 0.0;
                    for (b, &n) in self.bins.iter().enumerate() {
                        if n == 0 {
                            continue;
                        }
                        let x = self.centre(b);
                        let e = if x > c { (x - c) * (x - c) } else { s * s / 12.0 };
                        err += n as f64 * e;
                    }
                    if err < best.0 {
                        best = (err, c);
                    }
                }
                best.1
            }
        }
    }
}

static F32_ENGINE: Mutex<tpcn::Engine> = Mutex::new(tpcn::Engine::new());
static SCENE: Mutex<tpcn::Scene> = Mutex::new(tpcn::Scene::new());

/// Loads a dataset scene into the core's scene ([`Scene::load_into`]); the error names the scene.
pub fn load_core(scene: &Scene, core: &mut tpcn::Scene) -> Result<()> {
    scene.load_into(core).map_err(|e| anyhow!("scene {}: {e}", scene.id))
}

/// Activation scales from the f32 `model` over `scenes`, for each of `methods` (in that order).
pub fn scales(model: &Model<'_>, scenes: &[Scene], methods: &[Method], a: ActFormat) -> Result<Vec<ActScales>> {
    let mut engine = F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut col = Collector::default();
    for pass2 in [false, true] {
        col.pass2 = pass2;
        let label = if pass2 { "calibration, pass 2/2" } else { "calibration, pass 1/2" };
        for s in crate::progress::iter(scenes, label, "scenes") {
            load_core(s, &mut core)?;
            engine.predict_observed(model, &core, &mut col).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        }
    }
    let cfg = *model.config();
    Ok(methods.iter().map(|&m| act_scales(&cfg, &col.hist, m, a)).collect())
}

fn act_scales(cfg: &Config, hist: &BTreeMap<Group, Hist>, m: Method, format: ActFormat) -> ActScales {
    let lv = |g: Group| g.levels(format);
    let s = |g: Group| hist.get(&g).map_or(1.0, |h| (h.clip(m, lv(g)) / lv(g)) as f32).max(1e-8);
    let mut a =
        ActScales { format, input: s(Group::Input), h1: s(Group::H1), h2: s(Group::H2), ..ActScales::default() };
    for (b, bs) in a.blocks.iter_mut().enumerate().take(BLOCKS) {
        let b = b as u8;
        bs.proj = s(Group::Proj(b));
        bs.down = s(Group::Down(b));
        bs.conv = s(Group::Conv(b));
        bs.vout = s(Group::VoxelOut(b));
        bs.pv = s(Group::Pv(b));
        bs.spatial = s(Group::Spatial(b));
        for j in 0..cfg.n_intervals.min(MAX_INTERVALS) {
            bs.mil[j] = s(Group::Mil(b, j as u8));
        }
        bs.out = s(Group::Out(b));
    }
    a
}

/// Int8 blob bytes for `cfg`, `tensors` and `scales`, read back by the core before they are returned.
pub fn int8_blob(cfg: &Config, tensors: &dyn TensorSource, scales: &ActScales) -> Result<Vec<u8>> {
    let mut buf = vec![0u8; tpcn::quant::encoded_len_int8(cfg)];
    let n = tpcn::quant::write_int8(cfg, tensors, scales, &mut buf).map_err(|e| anyhow!("{e}"))?;
    buf.truncate(n);
    Model::from_bytes(&buf).map_err(|e| anyhow!("the written int8 blob does not read back: {e}"))?;
    Ok(buf)
}

/// Deviation of `b` from `a` over `scenes`: the mean over scenes of the mean distance, over every mode (matched by
/// head mode index) and future frame of the target, between the two models' local predictions, m.
pub fn deviation(a: &Model<'_>, b: &Model<'_>, scenes: &[Scene]) -> Result<f64> {
    let mut engine = F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut total = 0.0;
    for s in crate::progress::iter(scenes, "held-out deviation", "scenes") {
        load_core(s, &mut core)?;
        let pa = *engine
            .predict(a, &core)
            .map_err(|e| anyhow!("scene {}: {e}", s.id))?
            .target()
            .ok_or(anyhow!("no target"))?;
        let pb = *engine
            .predict(b, &core)
            .map_err(|e| anyhow!("scene {}: {e}", s.id))?
            .target()
            .ok_or(anyhow!("no target"))?;
        let mut d = 0.0;
        let mut n = 0;
        for (ra, &ma) in pa.order.iter().enumerate().take(pa.modes) {
            let Some(rb) = pb.order.iter().take(pb.modes).position(|&m| m == ma) else { continue };
            for (x, y) in pa.local[ra].iter().zip(&pb.local[rb]) {
                d += ((x[0] - y[0]) as f64).hypot((x[1] - y[1]) as f64);
                n += 1;
            }
        }
        total += d / n.max(1) as f64;
    }
    Ok(total / scenes.len().max(1) as f64)
}

/// One calibration candidate.
pub struct Candidate {
    /// Its method.
    pub method: Method,
    /// The blob.
    pub blob: Vec<u8>,
    /// [`deviation`] from the f32 model on the held-out scenes, m.
    pub deviation: f64,
    /// Its activation scales.
    pub scales: ActScales,
}

/// What [`calibrate`] does besides choosing scales.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Options {
    /// The scale rule (`Auto` builds every rule and keeps the best).
    pub method: Method,
    /// Cross-layer equalization before the scales are chosen ([`equalize::equalize`]); `None` leaves the weights.
    pub equalize: Option<EqOptions>,
    /// Rounds of empirical bias correction ([`equalize::mean_errors`]) per candidate; 0 for none.
    pub bias_rounds: usize,
    /// How each round corrects.
    pub bias: equalize::BcOptions,
    /// Calibration scenes (the first ones) that measure the bias errors.
    pub bias_scenes: usize,
    /// The activation format the scales are for (`convert --act-bits`).
    pub act: ActFormat,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            method: Method::Auto,
            equalize: None,
            bias_rounds: 0,
            bias: equalize::BcOptions::default(),
            bias_scenes: 64,
            act: ActFormat::A12,
        }
    }
}

/// Calibrates and writes int8 candidates: scales from `calib` scenes, deviation on `held_out` scenes. Returns every
/// candidate built (one for a fixed method, three for `Auto`), the index of the chosen one, and the f32 blob of the
/// (equalized) weights the candidates quantize, whose activations are the ones the int8 activations approximate.
pub fn calibrate(
    cfg: &Config,
    tensors: &Tensors,
    f32_blob: &[u8],
    calib: &[Scene],
    held_out: &[Scene],
    opt: &Options,
) -> Result<(Vec<Candidate>, usize, Vec<u8>)> {
    let f32_model = Model::from_bytes(f32_blob).map_err(|e| anyhow!("{e}"))?;
    let eq_tensors = match opt.equalize {
        Some(eo) => {
            let ranges = equalize::channel_ranges(&f32_model, calib)?;
            Some(equalize::equalize(cfg, tensors, &ranges, eo)?)
        }
        None => None,
    };
    let base = eq_tensors.as_ref().unwrap_or(tensors);
    let base_blob = to_blob(cfg, base, tpcn::blob::Precision::F32)?;
    let base_model = Model::from_bytes(&base_blob).map_err(|e| anyhow!("{e}"))?;
    let methods: Vec<Method> =
        if opt.method == Method::Auto { vec![Method::Max, Method::Percentile, Method::Mse] } else { vec![opt.method] };
    let sc = scales(&base_model, calib, &methods, opt.act)?;
    let bias_scenes = &calib[..opt.bias_scenes.min(calib.len())];
    let mut out = Vec::new();
    for (m, s) in methods.iter().zip(&sc) {
        let mut t = Tensors(base.0.clone());
        let write = |t: &Tensors| int8_blob(cfg, t, s);
        let mut blob = write(&t)?;
        for _ in 0..opt.bias_rounds {
            blob = equalize::bias_correct(cfg, &base_model, &mut t, bias_scenes, opt.bias, &write)?;
        }
        let q = Model::from_bytes(&blob).map_err(|e| anyhow!("{e}"))?;
        let deviation = deviation(&f32_model, &q, held_out)?;
        out.push(Candidate { method: *m, blob, deviation, scales: *s });
    }
    // smallest deviation; ties keep the earlier (simpler) method
    let best = out
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.deviation.total_cmp(&b.1.deviation).then(a.0.cmp(&b.0)))
        .map_or(0, |(i, _)| i);
    Ok((out, best, base_blob))
}

/// The scale of group `g` in `a`.
pub fn scale_of(a: &ActScales, g: Group) -> f32 {
    let bs = |b: u8| a.blocks.get(b as usize).copied().unwrap_or_default();
    match g {
        Group::Input => a.input,
        Group::Proj(b) => bs(b).proj,
        Group::Down(b) => bs(b).down,
        Group::Conv(b) => bs(b).conv,
        Group::VoxelOut(b) => bs(b).vout,
        Group::Pv(b) => bs(b).pv,
        Group::Spatial(b) => bs(b).spatial,
        Group::Mil(b, j) => bs(b).mil.get(j as usize).copied().unwrap_or(1.0),
        Group::Out(b) => bs(b).out,
        Group::H1 => a.h1,
        Group::H2 => a.h2,
    }
}

/// Per activation with its own scale, the SQNR (dB) of the f32 model's values against their own quantization at
/// the scales `a` (clipping and rounding only, no error from upstream): the noise each activation adds by itself,
/// `(core, int8)`. The first value is the core's format (the ReLU outputs unsigned `0..=255`); the second
/// simulates the signed `0..=127` format of blob version 1 (twice the scale, the same clip), for comparison.
/// The input uses its per-feature scales in both (it is signed).
pub fn intrinsic_sqnr(model: &Model<'_>, a: &ActScales, scenes: &[Scene]) -> Result<Vec<(String, f64, f64)>> {
    struct Obs<'s>(&'s ActScales, BTreeMap<String, [f64; 3]>);
    impl Observer for Obs<'_> {
        fn row(&mut self, tap: Tap, _index: usize, values: &[f32]) {
            let Some(g) = Group::of(tap) else { return };
            let s = scale_of(self.0, g);
            let e = self.1.entry(format!("{tap:?}")).or_default();
            for (k, &x) in values.iter().enumerate() {
                let (f, lo, hi) = (self.0.format, -(self.0.format.signed_max() as f32) - 1.0, 0.0);
                let (q, u) = if g == Group::Input {
                    let s = tpcn::quant::input_feature_scale(k, s, f);
                    let q = (x / s).round().clamp(lo, -lo - 1.0) * s;
                    (q, q)
                } else {
                    let h = s * 2.0;
                    ((x / s).round().clamp(hi, f.relu_max() as f32) * s, (x / h).round().clamp(lo, -lo - 1.0) * h)
                };
                e[0] += (x as f64).powi(2);
                e[1] += (x as f64 - q as f64).powi(2);
                e[2] += (x as f64 - u as f64).powi(2);
            }
        }
    }
    let mut engine = F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut obs = Obs(a, BTreeMap::new());
    for s in scenes {
        load_core(s, &mut core)?;
        engine.predict_observed(model, &core, &mut obs).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
    }
    let db = |s: f64, n: f64| 10.0 * (s / n.max(1e-30)).log10();
    Ok(obs.1.into_iter().map(|(k, [s, n, u])| (k, db(s, n), db(s, u))).collect())
}

/// Per scale group, the signal-to-quantization-noise ratio (dB) of the int8 model's activations against the f32
/// model's on `scenes`: `10 log10(sum f^2 / sum (f - q)^2)` over every value of the group.
pub fn sqnr(f32_model: &Model<'_>, q: &Model<'_>, scenes: &[Scene]) -> Result<Vec<(String, f64)>> {
    #[derive(Default)]
    struct Rec(BTreeMap<(String, usize), Vec<f32>>);
    impl Observer for Rec {
        fn row(&mut self, tap: Tap, index: usize, values: &[f32]) {
            self.0.insert((format!("{tap:?}"), index), values.to_vec());
        }
    }
    let mut engine = F32_ENGINE.lock().unwrap_or_else(|e| e.into_inner());
    let mut core = SCENE.lock().unwrap_or_else(|e| e.into_inner());
    let mut acc: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    for s in scenes {
        load_core(s, &mut core)?;
        let (mut ra, mut rb) = (Rec::default(), Rec::default());
        engine.predict_observed(f32_model, &core, &mut ra).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        engine.predict_observed(q, &core, &mut rb).map_err(|e| anyhow!("scene {}: {e}", s.id))?;
        for ((tap, i), fa) in &ra.0 {
            let Some(fb) = rb.0.get(&(tap.clone(), *i)) else { continue };
            let e = acc.entry(tap.clone()).or_default();
            for (x, y) in fa.iter().zip(fb) {
                e.0 += (*x as f64).powi(2);
                e.1 += (*x as f64 - *y as f64).powi(2);
            }
        }
    }
    Ok(acc.into_iter().map(|(k, (s, n))| (k, 10.0 * (s / n.max(1e-30)).log10())).collect())
}
