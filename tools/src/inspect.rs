//! `tpcn-tools inspect M.tpcn`: everything about a model blob (docs/FORMAT.md): format version, precision, every
//! config key, the tensor table (with the per-channel scales of int8 weights), the checksum, whether the core
//! accepts it, the engine memory that runs it and its MACs per point.
//!
//! The header, config and table are read through the core's lenient view ([`tpcn::blob::View::new_unchecked`],
//! the same field map the reader and the writers use) rather than [`tpcn::Model::from_bytes`], so a blob the core
//! rejects (a flipped byte, a truncated file) still shows what it holds; the core's verdict is reported next to it
//! and makes the command fail.

use std::path::{Path, PathBuf};

use tpcn::blob::field::record;
use tpcn::blob::{field, View, HEADER_LEN, MAX_TENSORS};
use tpcn::config::{BLOCKS, MAX_INTERVALS};
use tpcn::quant::Quant;
use tpcn::{Config, Counters, TensorId};

/// Arguments of `tpcn-tools inspect`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Model file (`.tpcn`, from `tpcn-tools convert`).
    pub model: PathBuf,
    /// Print exactly one JSON object instead of the text report.
    #[arg(long)]
    pub json: bool,
}

/// The config keys of MODEL.md section 5 as stored in the header (docs/FORMAT.md, "Config").
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct RawConfig {
    /// `version`.
    pub version: u32,
    /// `in_features`.
    pub in_features: u32,
    /// `width` C.
    pub width: u32,
    /// `bottleneck` Cb.
    pub bottleneck: u32,
    /// `temporal` Cm.
    pub temporal: u32,
    /// `head` H.
    pub head: u32,
    /// `nsample`.
    pub nsample: u32,
    /// `modes` K.
    pub modes: u32,
    /// `horizon` T.
    pub horizon: u32,
    /// `history`.
    pub history: u32,
    /// `crop`, m.
    pub crop: f32,
    /// `head_history` (the stored word).
    pub head_history: u32,
    /// `mode_scores` (the stored word).
    pub mode_scores: u32,
    /// Number of blocks (4).
    pub blocks: u32,
    /// `radii`, m.
    pub radii: [f32; BLOCKS],
    /// `voxel_sizes`, m.
    pub voxel_sizes: [f32; BLOCKS],
    /// The used MIL intervals (`n_intervals` of them; all 8 stored words if that count is out of range).
    pub intervals: Vec<u32>,
}

impl RawConfig {
    /// The core's [`Config`] with these values (not validated).
    pub fn to_config(&self) -> Config {
        let mut intervals = [0; MAX_INTERVALS];
        for (o, v) in intervals.iter_mut().zip(&self.intervals) {
            *o = *v;
        }
        Config {
            version: self.version,
            in_features: self.in_features as usize,
            width: self.width as usize,
            bottleneck: self.bottleneck as usize,
            temporal: self.temporal as usize,
            head: self.head as usize,
            radii: self.radii,
            voxel_sizes: self.voxel_sizes,
            nsample: self.nsample as usize,
            intervals,
            n_intervals: self.intervals.len(),
            modes: self.modes as usize,
            horizon: self.horizon as usize,
            history: self.history as usize,
            crop: self.crop,
            head_history: self.head_history != 0,
            mode_scores: self.mode_scores != 0,
        }
    }
}

/// Summary of an int8 weight's quantization record.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Scales {
    /// Output channels (one weight scale each).
    pub channels: usize,
    /// Input activation scale.
    pub s_in: f32,
    /// Output activation scale (0: dequantized output).
    pub s_out: f32,
    /// Smallest per-channel weight scale.
    pub w_min: f32,
    /// Largest per-channel weight scale.
    pub w_max: f32,
    /// Mean per-channel weight scale.
    pub w_mean: f32,
}

/// One row of the tensor table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Tensor {
    /// Tensor id (docs/FORMAT.md, "Tensor ids").
    pub id: u16,
    /// Its MODEL.md section 6 name (`tensor#N` for an id no config uses).
    pub name: String,
    /// `f32`, `f16`, `int8`, `int32` or `code N` for an unknown code.
    pub dtype: String,
    /// Shape, `rank` dims.
    pub shape: Vec<u32>,
    /// Offset of the data in the blob.
    pub offset: u32,
    /// Bytes of the data.
    pub bytes: u32,
    /// Bytes of the quantization record (int8 weights; 0 otherwise).
    pub record_bytes: u32,
    /// The quantization record, for an int8 weight whose record lies inside the blob.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scales: Option<Scales>,
}

/// One engine type that could run the model.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EngineFit {
    /// The type, with its default capacities.
    pub engine: String,
    /// `size_of` the engine: all the memory a forecast uses besides a few KiB of stack (docs/ENGINE.md).
    pub memory_bytes: usize,
    /// `null` if it runs this model, else why not (`Engine::check`); `not checked` for a blob the core rejects.
    pub refuses: Option<String>,
}

/// One engine kind of the C ABI (`tpcn_engine_init_kind`, docs/C_API.md "Which engine") and whether it runs
/// the model.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CEngineFit {
    /// The C name, `TPCN_ENGINE_ANY`, `TPCN_ENGINE_INT8` or `TPCN_ENGINE_INT8_SMALL`.
    pub kind: String,
    /// Its value.
    pub value: u32,
    /// `tpcn_engine_size_of(kind)` on this host: the engine memory a C program provides (engine, scene, model views).
    pub memory_bytes: usize,
    /// The precisions it runs: `f32, f16, int8` or `int8`.
    pub runs: String,
    /// The most points of a scene.
    pub scene_max_points: usize,
    /// The most instances of a scene.
    pub scene_max_instances: usize,
    /// The most forecast agents.
    pub max_agents: usize,
    /// `null` if it runs this model, else `tpcn_model_check_kind`'s message.
    pub refuses: Option<String>,
}

/// The C ABI's engine kinds for `bytes`.
pub fn c_engines(bytes: &[u8]) -> Vec<CEngineFit> {
    use tpcn::ffi;
    [ffi::TPCN_ENGINE_ANY, ffi::TPCN_ENGINE_INT8, ffi::TPCN_ENGINE_INT8_SMALL]
        .into_iter()
        .filter_map(|k| {
            let info = ffi::engine_kind_info(k)?;
            Some(CEngineFit {
                kind: ffi::engine_kind_name(k)?.to_string(),
                value: k,
                memory_bytes: info.size,
                runs: if info.runs_float == 1 { "f32, f16, int8" } else { "int8" }.to_string(),
                scene_max_points: info.scene_max_points,
                scene_max_instances: info.scene_max_instances,
                max_agents: info.max_agents,
                refuses: {
                    let check = ffi::model_check_kind(k, bytes);
                    (check.status != ffi::TpcnStatus::Ok).then(|| check.message_text().to_string())
                },
            })
        })
        .collect()
}

/// Multiply-accumulates by unit of work, from [`Counters::macs`] (docs/PERFORMANCE.md, "MAC count").
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct MacsPerUnit {
    /// Every point pays this, over the 4 blocks: the point layer's feature part, voxel -> point, fusion, MIL and
    /// the temporal output.
    pub per_point: u64,
    /// Per kept ball-query neighbour of a point, over the 4 blocks (the point layer's offset part, `2 C`).
    pub per_neighbour: u64,
    /// Per distinct voxel, over the 4 blocks (projection, down, up).
    pub per_voxel: u64,
    /// Per (active voxel, active neighbour voxel) pair of the 3x3 conv, over the 4 blocks (`Cb Cb`).
    pub per_conv_pair: u64,
    /// Per forecast agent (the head).
    pub per_agent: u64,
    /// Upper bound per point as in MODEL.md section 7: `nsample` neighbours in every block, every point its own
    /// voxel with all 9 conv neighbours active.
    pub per_point_bound: u64,
}

/// MACs of `cfg` per unit of work ([`MacsPerUnit`]), computed by the core's own counter ([`Counters::macs`]) on
/// unit counters.
pub fn macs_per_unit(cfg: &Config) -> MacsPerUnit {
    let count = |points: usize, voxels: usize, neighbours: usize, pairs: usize, agents: usize| {
        let c = Counters {
            points_used: points,
            voxels: [voxels; BLOCKS],
            neighbours: [neighbours; BLOCKS],
            agents,
            ..Counters::default()
        };
        c.macs(cfg, &[pairs; BLOCKS]).total()
    };
    let per_point = count(1, 0, 0, 0, 0);
    let per_neighbour = count(0, 0, 1, 0, 0);
    let per_voxel = count(0, 1, 0, 0, 0);
    let per_conv_pair = count(0, 0, 0, 1, 0);
    let per_agent = count(0, 0, 0, 0, 1);
    MacsPerUnit {
        per_point,
        per_neighbour,
        per_voxel,
        per_conv_pair,
        per_agent,
        per_point_bound: per_point + cfg.nsample as u64 * per_neighbour + per_voxel + 9 * per_conv_pair,
    }
}

/// Everything `inspect` reports.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Report {
    /// The file.
    pub file: String,
    /// Its size.
    pub file_bytes: usize,
    /// Format version in the header.
    pub format_version: u32,
    /// Total length the header records.
    pub header_length: u32,
    /// `f32`, `f16`, `int8`, `mixed` (a blob the core rejects) or `none` (no tensor).
    pub precision: String,
    /// The header's `act_bits` as stored: an int8 blob's activation bits (8 or 12), 0 in a float blob.
    pub act_bits: u32,
    /// `OK` or the mismatch (stored and computed CRC-32).
    pub checksum: String,
    /// Stored CRC-32.
    pub crc_stored: u32,
    /// CRC-32 of bytes 20.. as read.
    pub crc_computed: u32,
    /// `OK` or the core's reason for rejecting the blob ([`tpcn::Model::from_bytes`]).
    pub validation: String,
    /// The config.
    pub config: RawConfig,
    /// Tensors listed in the table.
    pub tensor_count: usize,
    /// The table, in stored order.
    pub tensors: Vec<Tensor>,
    /// Engine capacities this model needs: `max(8, C, Cb, 2Cm)`, the head width and `nsample`.
    pub needs: Needs,
    /// The engines that can run it, with their memory.
    pub engines: Vec<EngineFit>,
    /// The engine kinds of the C ABI, with their memory, and whether each runs it.
    pub c_engines: Vec<CEngineFit>,
    /// MACs per unit of work (absent if the config is invalid).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub macs: Option<MacsPerUnit>,
}

/// The engine capacities a model needs (docs/ENGINE.md; `Engine::check`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Needs {
    /// Row width `W` >= max(8, C, Cb, 2Cm).
    pub row_width: usize,
    /// Head width `H`.
    pub head_width: usize,
    /// `NS` >= nsample.
    pub nsample: usize,
}

fn dtype_name(code: u8) -> String {
    field::dtype::name(code).map_or_else(|| format!("code {code}"), str::to_string)
}

/// Why a file cannot be inspected at all (too short, not a blob). Anything past the magic is reported instead.
fn not_a_blob(path: &Path, bytes: &[u8]) -> Option<anyhow::Error> {
    let p = path.display();
    if View::new_unchecked(bytes).magic_ok() {
        return (bytes.len() < HEADER_LEN).then(|| {
            anyhow::anyhow!("{p}: truncated: {} bytes, a model blob's header alone is {HEADER_LEN}", bytes.len())
        });
    }
    if bytes.get(8..10) == Some(b"{\"") {
        return Some(anyhow::anyhow!(
            "{p}: not a model blob but a safetensors-style file (a dataset: see `tpcn-tools info`; exported \
             weights: see `tpcn-tools convert`)"
        ));
    }
    Some(anyhow::anyhow!("{p}: not a tpcn model blob (the file does not start with TPCNBLOB)"))
}

/// Decode the blob `bytes` read from `path` (header, config, table, records; checksum; the core's verdict).
/// Fails only for a file that is not a blob at all or is shorter than the header.
pub fn inspect(path: &Path, bytes: &[u8]) -> anyhow::Result<Report> {
    if let Some(e) = not_a_blob(path, bytes) {
        return Err(e);
    }
    let blob = View::new_unchecked(bytes);
    // `not_a_blob` refused a file shorter than the header, so every config field is there
    let stored = blob.config().unwrap_or_default();
    let n_intervals = stored.n_intervals;
    let used = if (1..=MAX_INTERVALS).contains(&n_intervals) { n_intervals } else { MAX_INTERVALS };
    let word = |v: usize| v as u32;
    let config = RawConfig {
        version: stored.version,
        in_features: word(stored.in_features),
        width: word(stored.width),
        bottleneck: word(stored.bottleneck),
        temporal: word(stored.temporal),
        head: word(stored.head),
        nsample: word(stored.nsample),
        modes: word(stored.modes),
        horizon: word(stored.horizon),
        history: word(stored.history),
        crop: stored.crop,
        head_history: blob.u32(field::config::HEAD_HISTORY).unwrap_or(0),
        mode_scores: blob.u32(field::config::MODE_SCORES).unwrap_or(0),
        blocks: blob.n_blocks(),
        radii: stored.radii,
        voxel_sizes: stored.voxel_sizes,
        intervals: stored.intervals.iter().take(used).copied().collect(),
    };
    let (crc_stored, crc_computed) = (blob.crc_stored(), blob.crc_computed());
    let checksum = if crc_stored == crc_computed {
        "OK".to_string()
    } else {
        format!("MISMATCH: stored {crc_stored:#010x}, computed {crc_computed:#010x}")
    };

    let count = blob.count();
    let mut tensors = Vec::new();
    for e in 0..count.min(MAX_TENSORS) {
        let Some(ent) = blob.entry(e) else { break };
        let id = ent.id().0;
        let code = ent.dtype_code();
        let rank = ent.rank().min(3);
        let (q_off, q_len) = (ent.q_offset(), ent.q_length());
        let scales = (code == field::dtype::I8 && q_len >= record::HEAD_LEN)
            .then(|| bytes.get(q_off..q_off.saturating_add(q_len)))
            .flatten()
            .and_then(|rec| Quant::new(rec, (q_len - record::HEAD_LEN) / record::CHANNEL_LEN))
            .map(|q| {
                let ws: Vec<f32> = (0..q.channels()).map(|c| q.w_scale(c)).collect();
                Scales {
                    channels: ws.len(),
                    s_in: q.s_in(),
                    s_out: q.s_out(),
                    w_min: ws.iter().copied().fold(f32::INFINITY, f32::min),
                    w_max: ws.iter().copied().fold(f32::NEG_INFINITY, f32::max),
                    w_mean: (ws.iter().map(|&v| f64::from(v)).sum::<f64>() / ws.len().max(1) as f64) as f32,
                }
            });
        tensors.push(Tensor {
            id,
            name: TensorId(id).to_string(),
            dtype: dtype_name(code),
            shape: ent.dims().iter().take(rank).map(|&d| word(d)).collect(),
            offset: word(ent.offset()),
            bytes: word(ent.length()),
            record_bytes: word(q_len),
            scales,
        });
    }
    let precision = {
        let weights = || tensors.iter().filter(|t| !TensorId(t.id).is_bias()).map(|t| t.dtype.as_str());
        let all = |d: &str| weights().all(|w| w == d);
        if tensors.is_empty() {
            "none"
        } else if all("int8") && tensors.iter().filter(|t| TensorId(t.id).is_bias()).all(|t| t.dtype == "int32") {
            "int8"
        } else if tensors.iter().all(|t| t.dtype == "f32") {
            "f32"
        } else if all("f16") && tensors.iter().all(|t| t.dtype == "f32" || t.dtype == "f16") {
            "f16"
        } else {
            "mixed"
        }
    }
    .to_string();

    let cfg = config.to_config();
    let needs = Needs { row_width: cfg.max_row_width(), head_width: cfg.head, nsample: cfg.nsample };
    let model = tpcn::Model::from_bytes(bytes);
    let validation = match &model {
        Ok(_) => "OK".to_string(),
        Err(e) => e.to_string(),
    };
    let fit = |r: Result<(), tpcn::Error>| r.err().map(|e| e.to_string());
    let not_checked = || Some("not checked: the core rejects the blob".to_string());
    let mut engines = vec![EngineFit {
        engine: "tpcn::Engine (default capacities)".into(),
        memory_bytes: <tpcn::Engine>::MEMORY_BYTES,
        refuses: match &model {
            Ok(m) => fit(crate::predict::ENGINE.lock().unwrap_or_else(|e| e.into_inner()).check(m)),
            Err(_) => not_checked(),
        },
    }];
    if precision == "int8" {
        engines.push(EngineFit {
            engine: "tpcn::Int8Engine (default capacities)".into(),
            memory_bytes: <tpcn::Int8Engine>::MEMORY_BYTES,
            refuses: match &model {
                Ok(m) => fit(INT8_ENGINE.lock().unwrap_or_else(|e| e.into_inner()).check(m)),
                Err(_) => not_checked(),
            },
        });
    }
    Ok(Report {
        file: path.display().to_string(),
        file_bytes: bytes.len(),
        format_version: blob.version(),
        header_length: blob.length(),
        precision,
        act_bits: blob.u32(field::config::ACT_BITS).unwrap_or(0),
        checksum,
        crc_stored,
        crc_computed,
        validation,
        tensor_count: count,
        tensors,
        needs,
        engines,
        c_engines: c_engines(bytes),
        macs: cfg.validate().is_ok().then(|| macs_per_unit(&cfg)),
        config,
    })
}

/// The int8 engine `check`s models (in `.bss`, like [`crate::predict`]'s float engine; never run here).
static INT8_ENGINE: std::sync::Mutex<tpcn::Int8Engine> = std::sync::Mutex::new(tpcn::Int8Engine::new());

/// `1234567` as `1,234,567`.
pub fn thousands(v: u64) -> String {
    let s = v.to_string();
    let mut out = String::new();
    for (i, ch) in s.chars().enumerate() {
        if i > 0 && (s.len() - i) % 3 == 0 {
            out.push(',');
        }
        out.push(ch);
    }
    out
}

fn mib(v: usize) -> String {
    format!("{} bytes ({:.2} MiB)", thousands(v as u64), v as f64 / (1024.0 * 1024.0))
}

fn print_text(r: &Report) {
    let c = &r.config;
    println!("{}: tpcn model blob, {} bytes", r.file, thousands(r.file_bytes as u64));
    println!("format version  {}", r.format_version);
    println!("precision       {}", r.precision);
    if r.act_bits != 0 {
        println!("activation bits {} (int8 weights, activations in {}-bit steps)", r.act_bits, r.act_bits);
    }
    if r.checksum == "OK" {
        println!("checksum        OK (CRC-32 {:#010x})", r.crc_stored);
    } else {
        println!("checksum        {}", r.checksum);
    }
    println!("validation      {}", r.validation);
    println!("config");
    let f32s = |v: &[f32]| v.iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(", ");
    for (k, v) in [
        ("version", c.version.to_string()),
        ("in_features", c.in_features.to_string()),
        ("width (C)", c.width.to_string()),
        ("bottleneck (Cb)", c.bottleneck.to_string()),
        ("temporal (Cm)", c.temporal.to_string()),
        ("head (H)", c.head.to_string()),
        ("nsample", c.nsample.to_string()),
        ("modes (K)", c.modes.to_string()),
        ("horizon (T)", c.horizon.to_string()),
        ("history", c.history.to_string()),
        ("crop (m)", c.crop.to_string()),
        ("head_history", c.head_history.to_string()),
        ("mode_scores", c.mode_scores.to_string()),
        ("blocks", c.blocks.to_string()),
        ("radii (m)", f32s(&c.radii)),
        ("voxel_sizes (m)", f32s(&c.voxel_sizes)),
        ("intervals", c.intervals.iter().map(u32::to_string).collect::<Vec<_>>().join(", ")),
    ] {
        println!("  {k:<16} {v}");
    }
    let data: u64 = r.tensors.iter().map(|t| u64::from(t.bytes) + u64::from(t.record_bytes)).sum();
    println!("tensors         {} ({} bytes of data and scale records)", r.tensor_count, thousands(data));
    let int8 = r.tensors.iter().any(|t| t.scales.is_some());
    print!("  {:>3}  {:<30} {:<5} {:<12} {:>8}", "id", "name", "dtype", "shape", "bytes");
    if int8 {
        print!("  {:>10} {:>10}  {:<24}", "s_in", "s_out", "weight scales min..max (ch)");
    }
    println!();
    for t in &r.tensors {
        let shape = t.shape.iter().map(u32::to_string).collect::<Vec<_>>().join("x");
        print!("  {:>3}  {:<30} {:<5} {:<12} {:>8}", t.id, t.name, t.dtype, shape, thousands(u64::from(t.bytes)));
        if let Some(s) = &t.scales {
            let s_out = if s.s_out == 0.0 { "dequant.".to_string() } else { format!("{:.3e}", s.s_out) };
            print!("  {:>10.3e} {s_out:>10}  {:.2e}..{:.2e} ({})", s.s_in, s.w_min, s.w_max, s.channels);
        }
        println!();
    }
    println!(
        "engine memory   needs row width {} (max(8, C, Cb, 2Cm)), head width {}, nsample {}",
        r.needs.row_width, r.needs.head_width, r.needs.nsample
    );
    for e in &r.engines {
        let verdict = e.refuses.as_ref().map_or("runs this model".to_string(), |why| format!("refuses: {why}"));
        println!("  {:<40} {}  {verdict}", e.engine, mib(e.memory_bytes));
    }
    println!("C ABI engines   tpcn_engine_init_kind (docs/C_API.md, \"Which engine\"), this host's sizes");
    for e in &r.c_engines {
        let verdict = e.refuses.as_ref().map_or("runs this model".to_string(), |why| format!("refuses: {why}"));
        println!(
            "  {:<24} {}  {} models, scene {} points / {} instances, {} agents  {verdict}",
            e.kind,
            mib(e.memory_bytes),
            e.runs,
            e.scene_max_points,
            e.scene_max_instances,
            e.max_agents
        );
    }
    match &r.macs {
        Some(m) => {
            println!("MACs            (Counters::macs, docs/PERFORMANCE.md)");
            println!("  per point          {:>9}  (every point, 4 blocks)", thousands(m.per_point));
            println!("  per neighbour      {:>9}  (each kept ball-query neighbour)", thousands(m.per_neighbour));
            println!("  per voxel          {:>9}", thousands(m.per_voxel));
            println!("  per conv pair      {:>9}", thousands(m.per_conv_pair));
            println!("  per agent (head)   {:>9}", thousands(m.per_agent));
            println!(
                "  per point, bound   {:>9}  ({} neighbours, own voxel, 9 conv pairs per block)",
                thousands(m.per_point_bound),
                c.nsample
            );
        }
        None => println!("MACs            not computed: the config is invalid"),
    }
}

/// Run the subcommand. A blob the core rejects is reported as far as it can be read, then fails with the reason.
pub fn run(args: Args) -> anyhow::Result<()> {
    let path = &args.model;
    let bytes = std::fs::read(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let report = inspect(path, &bytes)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_text(&report);
    }
    if report.validation != "OK" {
        anyhow::bail!("{}: {}", path.display(), report.validation);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tpcn::blob;

    /// The default config (C 64, Cb 32, Cm 32, H 128, Cin 8 in block 0, L 5, nsample 16, K 6, T 30) by hand:
    /// - per point, block 0: C Cin 512 + voxel->point C (C + 2) 4224 + fusion 2 C C 8192 + MIL Cm C 2048 +
    ///   (L - 1) 2 Cm Cm 8192 + out 4 Cm C 8192 = 31,360; blocks 1..3 (Cin = C): 4096 + 4224 + 8192 + 2048 +
    ///   8192 + 8192 = 34,944 each; total 31,360 + 3 x 34,944 = 136,192.
    /// - per neighbour: 2 C = 128 per block, 512.
    /// - per voxel: block 0 C Cin + Cb C + C Cb = 512 + 2048 + 2048 = 4608; blocks 1..3 4096 + 4096 = 8192;
    ///   total 29,184.
    /// - per conv pair: Cb Cb = 1024 per block, 4096.
    /// - per agent: C H 8192 + H H 16,384 + K T 2 H 46,080 + K H 768 = 71,424.
    /// - bound: 136,192 + 16 x 512 + 29,184 + 9 x 4096 = 210,432.
    #[test]
    fn macs_of_the_default_config_by_hand() {
        let m = macs_per_unit(&Config::default());
        assert_eq!(
            m,
            MacsPerUnit {
                per_point: 136_192,
                per_neighbour: 512,
                per_voxel: 29_184,
                per_conv_pair: 4096,
                per_agent: 71_424,
                per_point_bound: 210_432,
            }
        );
    }

    /// Every byte of the shipped model's header and tensor table changed (checksum recomputed, so the core's
    /// deeper checks run), and truncations: `inspect` never panics, reports the core's verdict, and a change the
    /// core rejects is never called valid.
    #[test]
    fn damaged_headers_and_tables_never_panic() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default.tpcn");
        let good = std::fs::read(&path).unwrap();
        let table_end = HEADER_LEN + blob::ENTRY_LEN * View::new_unchecked(&good).count();
        let (mut rejected, mut tried) = (0, 0);
        for at in (8..table_end).step_by(5) {
            let mut b = good.clone();
            b[at] ^= 0xA5;
            let crc = View::new_unchecked(&b).crc_computed();
            b[field::CRC].copy_from_slice(&crc.to_le_bytes());
            let r = inspect(Path::new("m.tpcn"), &b).unwrap();
            let core = tpcn::Model::from_bytes(&b);
            assert_eq!(r.validation == "OK", core.is_ok(), "byte {at}: {}", r.validation);
            rejected += usize::from(core.is_err());
            tried += 1;
        }
        assert!(2 * rejected > tried, "{rejected} of {tried} damaged blobs rejected");
        for len in [HEADER_LEN, HEADER_LEN + 31, table_end, good.len() / 2, good.len() - 1] {
            let r = inspect(Path::new("m.tpcn"), &good[..len]).unwrap();
            assert!(r.validation.contains("truncated"), "{len}: {}", r.validation);
        }
    }

    #[test]
    fn thousands_groups_digits() {
        assert_eq!(thousands(0), "0");
        assert_eq!(thousands(999), "999");
        assert_eq!(thousands(1000), "1,000");
        assert_eq!(thousands(15_902_760), "15,902,760");
    }

    #[test]
    fn short_or_foreign_files_are_refused_by_name() {
        let p = Path::new("x.tpcn");
        let e = inspect(p, b"TPCNBLOB\x01\0\0\0").unwrap_err().to_string();
        assert!(e.starts_with("x.tpcn: truncated: 12 bytes"), "{e}");
        let e = inspect(p, b"\x10\0\0\0\0\0\0\0{\"__metadata__\":{}}").unwrap_err().to_string();
        assert!(e.contains("safetensors-style"), "{e}");
        let e = inspect(p, &[0u8; 200]).unwrap_err().to_string();
        assert!(e.contains("does not start with TPCNBLOB"), "{e}");
    }

    /// A float blob written by the core's writer, read back through the lenient view: the config, the tensor count
    /// and shapes agree with what was written; one flipped data byte is a checksum mismatch with both CRCs.
    #[test]
    fn decodes_a_written_blob_and_flags_a_flipped_byte() {
        struct Zeros;
        impl blob::TensorSource for Zeros {
            fn tensor(&self, id: TensorId) -> Option<&[f32]> {
                static Z: [f32; 1 << 16] = [0.0; 1 << 16];
                Z.get(..id.shape(&small())?.numel())
            }
        }
        fn small() -> Config {
            Config {
                width: 16,
                bottleneck: 8,
                temporal: 8,
                head: 16,
                n_intervals: 2,
                intervals: [3, 5, 0, 0, 0, 0, 0, 0],
                ..Config::default()
            }
        }
        let cfg = small();
        let mut buf = vec![0u8; blob::encoded_len(&cfg, blob::Precision::F16)];
        blob::write(&cfg, blob::Precision::F16, &Zeros, &mut buf).unwrap();
        let r = inspect(Path::new("m.tpcn"), &buf).unwrap();
        assert_eq!(r.config.to_config(), cfg);
        assert_eq!(r.config.intervals, vec![3, 5]);
        assert_eq!(r.tensor_count, 4 * (16 + 2 * 2) + 8);
        assert_eq!(r.tensors.len(), r.tensor_count);
        assert_eq!(r.precision, "f16");
        assert_eq!((r.checksum.as_str(), r.validation.as_str()), ("OK", "OK"));
        let fc1 = r.tensors.iter().find(|t| t.name == "head.fc1.weight").unwrap();
        assert_eq!((fc1.shape.clone(), fc1.bytes, fc1.dtype.as_str()), (vec![16, 16], 16 * 16 * 2, "f16"));
        assert!(r.engines.iter().all(|e| e.refuses.is_none()), "{:?}", r.engines);
        // an f16 model: only the all-precision C engine kind runs it
        let kinds: Vec<(&str, bool)> = r.c_engines.iter().map(|e| (e.kind.as_str(), e.refuses.is_none())).collect();
        assert_eq!(kinds, [("TPCN_ENGINE_ANY", true), ("TPCN_ENGINE_INT8", false), ("TPCN_ENGINE_INT8_SMALL", false)]);
        assert!(r.c_engines[1].refuses.as_deref().unwrap().contains("int8 models only"), "{:?}", r.c_engines);
        assert_eq!(r.c_engines[2].memory_bytes, tpcn::ffi::TPCN_INT8_SMALL_ENGINE_SIZE);
        assert_eq!((r.c_engines[2].scene_max_points, r.c_engines[2].max_agents), (2048, 16));
        let last = buf.len() - 1;
        buf[last] ^= 0x01;
        let r = inspect(Path::new("m.tpcn"), &buf).unwrap();
        assert!(r.checksum.starts_with("MISMATCH: stored"), "{}", r.checksum);
        assert_ne!(r.crc_stored, r.crc_computed);
        assert!(r.validation.contains("checksum"), "{}", r.validation);
        assert_eq!(r.tensor_count, 4 * (16 + 2 * 2) + 8, "the table is still shown");
    }
}
