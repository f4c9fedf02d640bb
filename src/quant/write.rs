//! The int8 writer ([`write_int8`]): int8 weights with their quantization records, int32 biases
//! (docs/QUANTIZATION.md), in the wire format of [`crate::blob`]. The per-layer scales come from [`super::plan`].

use super::plan::{act_scales_ok, input_feature_scale, plan, ActScales};
use super::{quantize_multiplier, GEO_ONE};
use crate::blob::field::{self, record, record::channel};
use crate::blob::naming::Shape;
use crate::blob::view::{EntryRepr, View};
use crate::blob::write::{source_tensor, TensorSource, WriteError};
use crate::blob::{align_up, data_offset, tensor_bytes};
use crate::config::{Config, ConfigError};
use crate::kernels::DType;
use crate::TensorId;

fn int8_dtype(id: TensorId) -> DType {
    if id.is_bias() {
        DType::I32
    } else {
        DType::I8
    }
}

/// Output channels of a weight (the conv's are its middle dimension).
fn channels(shape: &Shape) -> usize {
    if shape.rank == 3 {
        shape.dims[1]
    } else {
        shape.dims[0]
    }
}

/// Bytes of the int8 blob [`write_int8`] produces for `cfg` (0 for an invalid config).
pub fn encoded_len_int8(cfg: &Config) -> usize {
    if cfg.validate().is_err() {
        return 0;
    }
    let mut end = data_offset(TensorId::all(cfg).count());
    for (id, s) in TensorId::all(cfg) {
        end = align_up(end + tensor_bytes(int8_dtype(id), s.numel()));
        if !id.is_bias() {
            end = align_up(end + record::HEAD_LEN + record::CHANNEL_LEN * channels(&s));
        }
    }
    end
}

/// Why [`write_int8`] failed beyond [`WriteError`]'s cases: the activation scales are not all positive and finite.
pub const BAD_SCALES: WriteError = WriteError::Config(ConfigError { key: "scales", reason: "must be finite and > 0" });

/// Writes an int8 blob (docs/FORMAT.md, docs/QUANTIZATION.md): every weight matrix int8, symmetric per output
/// channel (scale `max |W[c, :]| / 127` over the non-geometry columns), every bias int32 in accumulator units
/// (`round(b / (s_w s_in))`), the requantization multiplier and shift of every channel from the activation
/// scales `act`, and the geometry columns (the point layer's offsets, `voxel.to_point`'s in-voxel offset) as int32
/// accumulator-unit weights for geometry quantized at `1 / 127`. Returns the bytes written
/// ([`encoded_len_int8`]). Deterministic: the same inputs give the same bytes.
pub fn write_int8(cfg: &Config, src: &dyn TensorSource, act: &ActScales, out: &mut [u8]) -> Result<usize, WriteError> {
    cfg.validate().map_err(WriteError::Config)?;
    if !act_scales_ok(cfg, act) {
        return Err(BAD_SCALES);
    }
    let total = encoded_len_int8(cfg);
    let out = out.get_mut(..total).ok_or(WriteError::BufferTooSmall { needed: total })?;
    let count = TensorId::all(cfg).count();
    let mut blob = View::new_unchecked(out);
    blob.emit_header(cfg, count, total, act.format.bits());
    let mut at = data_offset(count);
    // the weight scales and input scale of the last weight, for its bias (ids list a weight right before its bias)
    let mut wscale = [0f64; MAX_CHANNELS];
    let mut last_s_in = 1f64;
    for (e, (id, shape)) in TensorId::all(cfg).enumerate() {
        let vals = source_tensor(src, id, &shape)?;
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(WriteError::NonFinite(id));
        }
        let dtype = int8_dtype(id);
        let len = tensor_bytes(dtype, shape.numel());
        let entry = |record| EntryRepr {
            id,
            dtype: if dtype == DType::I8 { field::dtype::I8 } else { field::dtype::I32 },
            rank: shape.rank,
            dims: shape.dims,
            offset: at,
            length: len,
            record,
        };
        if id.is_bias() {
            blob.emit_entry(e, &entry(None));
            for (k, v) in vals.iter().enumerate() {
                let s = wscale.get(k).copied().unwrap_or(1.0) * last_s_in;
                let q = libm::round(*v as f64 / s).clamp(i32::MIN as f64, i32::MAX as f64) as i32;
                blob.put(field::item(at..at + len, k), &q.to_le_bytes());
            }
            at = align_up(at + len);
            continue;
        }
        let mut lp = plan(id, cfg, act).ok_or(WriteError::Missing(id))?;
        let nch = channels(&shape);
        let qo = align_up(at + len);
        let qlen = record::HEAD_LEN + record::CHANNEL_LEN * nch;
        blob.emit_entry(e, &entry(Some((qo, qlen))));
        // block 0 on F_0: per-feature input scales folded into the weights; the accumulator unit is then s_w alone
        let rec_s_in = lp.s_in;
        let feat0 = lp.feat0;
        if feat0.is_some() {
            lp.s_in = 1.0;
        }
        let in_features = cfg.in_features;
        let dxdy = act.input;
        let cols = *shape.dims().last().unwrap_or(&1);
        // element index -> (channel, column)
        let cc = |k: usize| -> (usize, usize) {
            let (row, col) = (k / cols.max(1), k % cols.max(1));
            (row % nch.max(1), col)
        };
        let is_geo = |col: usize| lp.geo.is_some_and(|g| col == g || col == g + 1);
        // the value quantized: block 0's input-feature columns carry their feature's scale
        let eff = |k: usize, v: f32| -> f32 {
            let col = k % cols.max(1);
            match feat0.and_then(|f0| col.checked_sub(f0)) {
                Some(f) if f < in_features => (v as f64 * input_feature_scale(f, dxdy, act.format) as f64) as f32,
                _ => v,
            }
        };
        wscale.iter_mut().for_each(|v| *v = 0.0);
        for (k, v) in vals.iter().enumerate() {
            let v = &eff(k, *v);
            let (c, col) = cc(k);
            if !is_geo(col) {
                if let Some(m) = wscale.get_mut(c) {
                    *m = m.max((*v as f64).abs());
                }
            }
        }
        for m in wscale.iter_mut().take(nch) {
            *m = if *m > 0.0 { *m / 127.0 } else { 1.0 };
        }
        for (k, v) in vals.iter().enumerate() {
            let v = &eff(k, *v);
            let (c, _) = cc(k);
            let s = wscale.get(c).copied().unwrap_or(1.0);
            let q = libm::round(*v as f64 / s).clamp(-127.0, 127.0) as i8;
            blob.put(at + k..at + k + 1, &q.to_le_bytes());
        }
        let rec = |f: core::ops::Range<usize>| field::at(qo, f);
        blob.put(rec(record::S_IN), &(rec_s_in as f32).to_le_bytes());
        blob.put(rec(record::S_OUT), &(lp.s_out as f32).to_le_bytes());
        let (am, ash) = lp.aux.map_or((0, 0), quantize_multiplier);
        blob.put(rec(record::AUX_MULT), &am.to_le_bytes());
        blob.put(rec(record::AUX_SHIFT), &ash.to_le_bytes());
        for c in 0..nch {
            let ws = wscale.get(c).copied().unwrap_or(1.0);
            let ch = |f: core::ops::Range<usize>| field::at(qo + record::HEAD_LEN + record::CHANNEL_LEN * c, f);
            // the stored weight scale is the f32 the engine dequantizes with; ratios use the same f32 values
            let ws32 = ws as f32;
            let (m, sh) = if lp.s_out > 0.0 { quantize_multiplier(ws * lp.s_in / lp.s_out) } else { (0, 0) };
            blob.put(ch(channel::W_SCALE), &ws32.to_le_bytes());
            blob.put(ch(channel::MULT), &m.to_le_bytes());
            blob.put(ch(channel::SHIFT), &sh.to_le_bytes());
            if let Some(g) = lp.geo {
                for k in 0..2 {
                    let wv = vals.get(c * cols + g + k).copied().unwrap_or(0.0) as f64;
                    let q = libm::round(wv / (GEO_ONE as f64 * ws * lp.s_in)).clamp(i32::MIN as f64, i32::MAX as f64);
                    blob.put(ch(field::item(channel::GEO, k)), &(q as i32).to_le_bytes());
                }
            }
        }
        last_s_in = lp.s_in;
        at = align_up(qo + qlen);
    }
    blob.emit_crc();
    Ok(total)
}

/// The most output channels of one int8 weight the writer handles (K * T * 2 = 360 for the head's trajectories;
/// widths up to 4096).
pub const MAX_CHANNELS: usize = 4096;
