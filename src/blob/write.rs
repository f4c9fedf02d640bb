//! The float writer ([`write()`]): f32 or f16 weights, f32 biases.

use core::fmt;

use super::field::dtype;
use super::naming::Shape;
use super::view::{EntryRepr, View};
use super::{align_up, data_offset, tensor_bytes};
use crate::config::{Config, ConfigError};
use crate::kernels::DType;
use crate::TensorId;

/// Storage precision of the weight matrices (biases are always f32).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// f32 weights.
    F32,
    /// f16 weights.
    F16,
}

/// Where [`write()`] gets each tensor's f32 values (row-major, MODEL.md section 6 shapes).
pub trait TensorSource {
    /// The values of `id`, or `None` if missing.
    fn tensor(&self, id: TensorId) -> Option<&[f32]>;
}

/// Why [`write()`] failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WriteError {
    /// The config is invalid.
    Config(ConfigError),
    /// The output buffer is too small; `needed` bytes are required ([`encoded_len`]).
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
    },
    /// The source lacks a tensor.
    Missing(TensorId),
    /// The source's tensor has the wrong number of values.
    Length {
        /// The tensor.
        id: TensorId,
        /// Values expected.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A value is NaN or infinite (or overflows f16).
    NonFinite(TensorId),
}

impl fmt::Display for WriteError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            WriteError::Config(e) => write!(f, "{e}"),
            WriteError::BufferTooSmall { needed } => write!(f, "output buffer too small, {needed} bytes needed"),
            WriteError::Missing(id) => write!(f, "tensor {id} missing"),
            WriteError::Length { id, expected, found } => {
                write!(f, "tensor {id}: {found} values, expected {expected}")
            }
            WriteError::NonFinite(id) => write!(f, "tensor {id}: a value is not finite in the chosen precision"),
        }
    }
}

fn dtype_of(id: TensorId, p: Precision) -> DType {
    match (id.is_bias(), p) {
        (false, Precision::F16) => DType::F16,
        _ => DType::F32,
    }
}

/// Bytes of the blob [`write()`] produces for `cfg` (0 for an invalid config).
pub fn encoded_len(cfg: &Config, precision: Precision) -> usize {
    if cfg.validate().is_err() {
        return 0;
    }
    let mut end = data_offset(TensorId::all(cfg).count());
    for (id, s) in TensorId::all(cfg) {
        end = align_up(end + tensor_bytes(dtype_of(id, precision), s.numel()));
    }
    end
}

/// Writes a blob for `cfg` with the tensors of `src` into `out`; returns the bytes written ([`encoded_len`]).
pub fn write(cfg: &Config, precision: Precision, src: &dyn TensorSource, out: &mut [u8]) -> Result<usize, WriteError> {
    cfg.validate().map_err(WriteError::Config)?;
    let total = encoded_len(cfg, precision);
    let out = out.get_mut(..total).ok_or(WriteError::BufferTooSmall { needed: total })?;
    let count = TensorId::all(cfg).count();
    let mut blob = View::new_unchecked(out);
    blob.emit_header(cfg, count, total, 0);
    let mut at = data_offset(count);
    for (e, (id, shape)) in TensorId::all(cfg).enumerate() {
        let vals = source_tensor(src, id, &shape)?;
        let dtype = dtype_of(id, precision);
        let len = tensor_bytes(dtype, shape.numel());
        let code = if dtype == DType::F16 { dtype::F16 } else { dtype::F32 };
        blob.emit_entry(
            e,
            &EntryRepr { id, dtype: code, rank: shape.rank, dims: shape.dims, offset: at, length: len, record: None },
        );
        let dst = blob.bytes_mut().get_mut(at..at + len).ok_or(WriteError::BufferTooSmall { needed: total })?;
        match dtype {
            DType::F32 => {
                for (c, v) in dst.chunks_exact_mut(4).zip(vals) {
                    if !v.is_finite() {
                        return Err(WriteError::NonFinite(id));
                    }
                    c.copy_from_slice(&v.to_le_bytes());
                }
            }
            DType::F16 => {
                for (c, v) in dst.chunks_exact_mut(2).zip(vals) {
                    let h = half::f16::from_f32(*v);
                    if !h.is_finite() {
                        return Err(WriteError::NonFinite(id));
                    }
                    c.copy_from_slice(&h.to_le_bytes());
                }
            }
            // `dtype_of` gives float types only; integer blobs come from `write_int8`
            DType::I8 | DType::I32 => {}
        }
        at = align_up(at + len);
    }
    blob.emit_crc();
    Ok(total)
}

/// The values of `id` from `src`, checked for their number.
pub(crate) fn source_tensor<'s>(
    src: &'s dyn TensorSource,
    id: TensorId,
    shape: &Shape,
) -> Result<&'s [f32], WriteError> {
    let vals = src.tensor(id).ok_or(WriteError::Missing(id))?;
    if vals.len() != shape.numel() {
        return Err(WriteError::Length { id, expected: shape.numel(), found: vals.len() });
    }
    Ok(vals)
}
