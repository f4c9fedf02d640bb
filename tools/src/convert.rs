//! `tpcn-tools convert`: exported safetensors weights (docs/MODEL.md section 6, metadata `tpcn.config`) -> model
//! blob (docs/FORMAT.md).
//!
//! Every tensor is checked by name: a missing, extra or misshapen tensor, or one that is not F32, is an error naming
//! it. The blob is written by the core's allocation-free writer ([`tpcn::blob::write`]) and read back with
//! [`tpcn::Model::from_bytes`] before it is saved, so a blob that this command writes is one the core accepts.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use safetensors::tensor::Dtype;
use safetensors::SafeTensors;
use tpcn::blob::Precision;
use tpcn::config::{BLOCKS, MAX_INTERVALS};
use tpcn::{Config, Model, TensorId};

use crate::calib::{self, Method};
pub use crate::weights::{to_blob, Tensors};

/// Weight precision of the blob.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrecisionArg {
    /// f32 weights.
    F32,
    /// f16 weights (biases stay f32).
    F16,
    /// int8 weights and activations, calibrated on `--calib` (docs/QUANTIZATION.md).
    Int8,
}

/// Arguments of `tpcn-tools convert`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Exported weights (.safetensors with `tpcn.config` metadata).
    #[arg(long)]
    pub weights: PathBuf,
    /// Output model blob (.tpcn).
    #[arg(long)]
    pub out: PathBuf,
    /// Weight precision.
    #[arg(long, value_enum, default_value_t = PrecisionArg::F32)]
    pub precision: PrecisionArg,
    /// int8: calibration dataset (.tpcnd; a train split, never the test split).
    #[arg(long, required_if_eq("precision", "int8"))]
    pub calib: Option<PathBuf>,
    /// int8: scenes of `--calib` that choose the scales (the first N); the next N / 2 (at most 128) measure the
    /// candidates against f32.
    #[arg(long, default_value_t = 256)]
    pub calib_scenes: usize,
    /// int8: activation bits, 8 or 12 (docs/QUANTIZATION.md "Activation bits"): 12 is as stable as f32 under
    /// tiny input changes and runs on every engine except the small int8 kind (`TPCN_ENGINE_INT8_SMALL`, `u8`
    /// words), which takes 8.
    #[arg(long, default_value_t = 12)]
    pub act_bits: u32,
    /// int8: how scales are chosen (`auto` builds max, percentile and mse and keeps the closest to f32).
    #[arg(long, value_enum, default_value_t = Method::Auto)]
    pub calib_method: Method,
    /// int8: cross-layer equalization strength `alpha` in `0..=1` (docs/QUANTIZATION.md); 0 turns it off.
    #[arg(long, default_value_t = 0.0)]
    pub equalize: f64,
    /// int8: smallest equalization factor (a channel is amplified at most `1 / F` times).
    #[arg(long, default_value_t = 1.0 / 64.0)]
    pub equalize_min: f64,
    /// int8: rounds of empirical bias correction on the calibration scenes; 0 turns it off.
    #[arg(long, default_value_t = 0)]
    pub bias_correct: usize,
    /// int8: fraction of the measured mean error corrected per bias-correction round.
    #[arg(long, default_value_t = 1.0)]
    pub bias_gain: f64,
    /// int8: calibration scenes (the first ones) that measure the mean errors of bias correction.
    #[arg(long, default_value_t = 64)]
    pub bias_scenes: usize,
    /// int8: bias correction averages every row of a ReLU output (default: the rows where f32 is positive).
    #[arg(long)]
    pub bias_all_rows: bool,
    /// int8: bias correction fits a gain and an offset per head output (`traj`, `disp`) instead of an offset.
    #[arg(long)]
    pub head_fit: bool,
    /// int8: also print the per-activation SQNR (dB) of the chosen model against f32 on the held-out scenes.
    #[arg(long)]
    pub calib_report: bool,
}

/// The `tpcn.config` JSON object (MODEL.md section 5); every key required, no other key accepted.
#[derive(serde::Deserialize, serde::Serialize, Debug, Clone, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ConfigJson {
    /// Schema version.
    pub version: u32,
    /// Input features.
    pub in_features: usize,
    /// C.
    pub width: usize,
    /// Cb.
    pub bottleneck: usize,
    /// Cm.
    pub temporal: usize,
    /// H.
    pub head: usize,
    /// Ball radii per block.
    pub radii: Vec<f64>,
    /// Voxel sizes per block.
    pub voxel_sizes: Vec<f64>,
    /// nsample.
    pub nsample: usize,
    /// MIL intervals.
    pub intervals: Vec<u32>,
    /// K.
    pub modes: usize,
    /// T.
    pub horizon: usize,
    /// Observed frames.
    pub history: usize,
    /// Crop half side.
    pub crop: f64,
    /// `head_history` (0 or 1; schema version 2 only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub head_history: Option<u32>,
    /// `mode_scores` (0 or 1; schema version 2 only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mode_scores: Option<u32>,
}

impl ConfigJson {
    /// The core config (f64 values rounded to f32), validated.
    pub fn to_config(&self) -> Result<Config> {
        let four = |key: &str, v: &[f64]| -> Result<[f32; BLOCKS]> {
            let a: [f64; BLOCKS] =
                v.try_into().map_err(|_| anyhow!("config `{key}` needs {BLOCKS} entries, has {}", v.len()))?;
            Ok(a.map(|x| x as f32))
        };
        if self.intervals.len() > MAX_INTERVALS {
            bail!("config `intervals` has {} entries, at most {MAX_INTERVALS} supported", self.intervals.len());
        }
        let mut intervals = [0u32; MAX_INTERVALS];
        intervals[..self.intervals.len()].copy_from_slice(&self.intervals);
        let switch = |key: &str, v: Option<u32>| -> Result<bool> {
            match (self.version, v) {
                (1, None) => Ok(false),
                (1, Some(_)) => bail!("config `{key}` needs `version` 2 (version 1 has no head switches)"),
                (_, None) => bail!("config `{key}` missing (version {} requires it)", self.version),
                (_, Some(v @ (0 | 1))) => Ok(v == 1),
                (_, Some(v)) => bail!("config `{key}` is {v}, must be 0 or 1"),
            }
        };
        let c = Config {
            version: self.version,
            in_features: self.in_features,
            width: self.width,
            bottleneck: self.bottleneck,
            temporal: self.temporal,
            head: self.head,
            radii: four("radii", &self.radii)?,
            voxel_sizes: four("voxel_sizes", &self.voxel_sizes)?,
            nsample: self.nsample,
            intervals,
            n_intervals: self.intervals.len(),
            modes: self.modes,
            horizon: self.horizon,
            history: self.history,
            crop: self.crop as f32,
            head_history: switch("head_history", self.head_history)?,
            mode_scores: switch("mode_scores", self.mode_scores)?,
        };
        c.validate().map_err(|e| anyhow!("{e}"))?;
        Ok(c)
    }

    /// From a core config.
    pub fn from_config(c: &Config) -> ConfigJson {
        ConfigJson {
            version: c.version,
            in_features: c.in_features,
            width: c.width,
            bottleneck: c.bottleneck,
            temporal: c.temporal,
            head: c.head,
            radii: c.radii.iter().map(|&v| v as f64).collect(),
            voxel_sizes: c.voxel_sizes.iter().map(|&v| v as f64).collect(),
            nsample: c.nsample,
            intervals: c.intervals().to_vec(),
            modes: c.modes,
            horizon: c.horizon,
            history: c.history,
            crop: c.crop as f64,
            head_history: (c.version >= 2).then_some(c.head_history as u32),
            mode_scores: (c.version >= 2).then_some(c.mode_scores as u32),
        }
    }
}

/// Parses safetensors bytes: the config and every tensor, checked against MODEL.md section 6.
pub fn read_weights(bytes: &[u8]) -> Result<(Config, Tensors)> {
    let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| anyhow!("not a safetensors file: {e:?}"))?;
    let cfg_json = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("tpcn.config"))
        .ok_or_else(|| anyhow!("metadata lacks `tpcn.config`"))?;
    let cj: ConfigJson = serde_json::from_str(cfg_json).context("metadata `tpcn.config`")?;
    let cfg = cj.to_config()?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| anyhow!("not a safetensors file: {e:?}"))?;
    let expected: BTreeMap<String, (TensorId, Vec<usize>)> =
        TensorId::all(&cfg).map(|(id, s)| (id.to_string(), (id, s.dims().to_vec()))).collect();
    let mut extra: Vec<String> = st.names().into_iter().filter(|n| !expected.contains_key(*n)).cloned().collect();
    extra.sort();
    if let Some(n) = extra.first() {
        bail!("unexpected tensor `{n}` ({} unexpected in all: {})", extra.len(), extra.join(", "));
    }
    let mut out = BTreeMap::new();
    for (name, (id, shape)) in &expected {
        let t = st.tensor(name).map_err(|_| anyhow!("missing tensor `{name}` (shape {shape:?})"))?;
        if t.shape() != shape.as_slice() {
            bail!("tensor `{name}` has shape {:?}, expected {shape:?}", t.shape());
        }
        if t.dtype() != Dtype::F32 {
            bail!("tensor `{name}` has dtype {:?}, expected F32", t.dtype());
        }
        let vals: Vec<f32> = t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        if let Some(k) = vals.iter().position(|v| !v.is_finite()) {
            bail!("tensor `{name}` element {k} is not finite");
        }
        out.insert(*id, vals);
    }
    Ok((cfg, Tensors(out)))
}

/// Converts safetensors bytes to blob bytes.
pub fn convert_bytes(weights: &[u8], precision: Precision) -> Result<Vec<u8>> {
    let (cfg, tensors) = read_weights(weights)?;
    to_blob(&cfg, &tensors, precision)
}

/// Converts a file.
pub fn convert_file(weights: &Path, out: &Path, precision: Precision) -> Result<usize> {
    let bytes = std::fs::read(weights).with_context(|| format!("{}", weights.display()))?;
    let blob = convert_bytes(&bytes, precision).with_context(|| format!("{}", weights.display()))?;
    std::fs::write(out, &blob).with_context(|| format!("{}", out.display()))?;
    Ok(blob.len())
}

/// Entry point of `tpcn-tools convert`.
pub fn run(a: Args) -> Result<()> {
    let precision = match a.precision {
        PrecisionArg::F32 => Precision::F32,
        PrecisionArg::F16 => Precision::F16,
        PrecisionArg::Int8 => return run_int8(&a),
    };
    let n = convert_file(&a.weights, &a.out, precision)?;
    println!("{}: {} bytes ({:?} weights)", a.out.display(), n, a.precision);
    Ok(())
}

/// `convert --precision int8`: calibrate on `--calib`, write the chosen candidate.
fn run_int8(a: &Args) -> Result<()> {
    let calib_path = a.calib.as_deref().ok_or_else(|| anyhow!("--precision int8 needs --calib DATASET"))?;
    let bytes = std::fs::read(&a.weights).with_context(|| format!("{}", a.weights.display()))?;
    let (cfg, tensors) = read_weights(&bytes).with_context(|| format!("{}", a.weights.display()))?;
    let f32_blob = to_blob(&cfg, &tensors, Precision::F32)?;
    let ds = crate::dataset::read(calib_path).map_err(|e| anyhow!("{e}"))?;
    let n = a.calib_scenes.min(ds.scenes.len());
    if n == 0 {
        bail!("{}: no calibration scene", calib_path.display());
    }
    let calib_scenes = &ds.scenes[..n];
    let held = &ds.scenes[n..(n + (n / 2).clamp(1, 128)).min(ds.scenes.len())];
    let held = if held.is_empty() { calib_scenes } else { held };
    if !((0.0..=1.0).contains(&a.equalize) && a.equalize_min > 0.0 && a.equalize_min <= 1.0) {
        bail!("--equalize must be in 0..=1 and --equalize-min in (0, 1]");
    }
    let opt = calib::Options {
        method: a.calib_method,
        equalize: (a.equalize > 0.0).then_some(calib::EqOptions { alpha: a.equalize, min_factor: a.equalize_min }),
        bias_rounds: a.bias_correct,
        bias: calib::equalize::BcOptions { gain: a.bias_gain, all_rows: a.bias_all_rows, head_fit: a.head_fit },
        bias_scenes: a.bias_scenes,
        act: tpcn::quant::ActFormat::new(a.act_bits).ok_or_else(|| anyhow!("--act-bits must be 8 or 12"))?,
    };
    let (cands, best, reference) = calib::calibrate(&cfg, &tensors, &f32_blob, calib_scenes, held, &opt)?;
    eprintln!(
        "calibration: {} scenes of {}, candidates measured on {} held-out scenes (mean target deviation from f32)",
        n,
        calib_path.display(),
        held.len()
    );
    for (i, c) in cands.iter().enumerate() {
        eprintln!(
            "  {:<10} {:.4} m{}",
            format!("{:?}", c.method).to_lowercase(),
            c.deviation,
            if i == best { "  <- kept" } else { "" }
        );
    }
    let chosen = &cands[best];
    if a.calib_report {
        let f = Model::from_bytes(&reference).map_err(|e| anyhow!("{e}"))?;
        let q = Model::from_bytes(&chosen.blob).map_err(|e| anyhow!("{e}"))?;
        let own: BTreeMap<String, (f64, f64)> =
            calib::intrinsic_sqnr(&f, &chosen.scales, held)?.into_iter().map(|(t, a, b)| (t, (a, b))).collect();
        eprintln!("  sqnr (dB) activation      int8 vs f32  own (core)  own (v1 signed, simulated)");
        for (tap, db) in calib::sqnr(&f, &q, held)? {
            let o = own.get(&tap).map_or(String::new(), |v| format!("{:8.2}  {:8.2}", v.0, v.1));
            eprintln!("  sqnr {tap:<18} {db:8.2}  {o}");
        }
    }
    std::fs::write(&a.out, &chosen.blob).with_context(|| format!("{}", a.out.display()))?;
    println!("{}: {} bytes (int8, {:?} calibration)", a.out.display(), chosen.blob.len(), chosen.method);
    Ok(())
}

/// Safetensors bytes of `tensors` with `tpcn.config` metadata for `cfg` (what the reference exports; for tests and
/// random models).
pub fn to_safetensors(cfg: &Config, tensors: &Tensors) -> Result<Vec<u8>> {
    use safetensors::tensor::TensorView;
    let shapes: BTreeMap<TensorId, Vec<usize>> = TensorId::all(cfg).map(|(id, s)| (id, s.dims().to_vec())).collect();
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .0
        .iter()
        .map(|(id, v)| {
            let shape = shapes.get(id).cloned().unwrap_or_else(|| vec![v.len()]);
            (id.to_string(), shape, v.iter().flat_map(|x| x.to_le_bytes()).collect())
        })
        .collect();
    let views: Vec<(String, TensorView<'_>)> = bytes
        .iter()
        .map(|(n, s, b)| Ok((n.clone(), TensorView::new(Dtype::F32, s.clone(), b)?)))
        .collect::<Result<_, safetensors::SafeTensorError>>()
        .map_err(|e| anyhow!("{e:?}"))?;
    let meta = std::collections::HashMap::from([(
        "tpcn.config".to_string(),
        serde_json::to_string(&ConfigJson::from_config(cfg))?,
    )]);
    safetensors::serialize(views, &Some(meta)).map_err(|e| anyhow!("{e:?}"))
}

/// Deterministic random weights for `cfg` (uniform in +-1/sqrt(fan_in), as PyTorch's default init; biases too).
pub fn random_weights(cfg: &Config, seed: u64) -> Tensors {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut out = BTreeMap::new();
    let fan_in: BTreeMap<TensorId, usize> = TensorId::all(cfg)
        .filter(|(id, _)| !id.is_bias())
        .map(|(id, s)| (id, if s.rank == 3 { s.dims[0] * s.dims[2] } else { s.dims[1] }))
        .collect();
    for (id, s) in TensorId::all(cfg) {
        let fan = if id.is_bias() { fan_in.get(&TensorId(id.0 - 1)).copied().unwrap_or(1) } else { fan_in[&id] };
        let bound = 1.0 / (fan.max(1) as f64).sqrt();
        out.insert(id, (0..s.numel()).map(|_| ((next() * 2.0 - 1.0) * bound) as f32).collect());
    }
    Tensors(out)
}
