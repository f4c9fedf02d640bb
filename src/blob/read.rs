//! The reader: [`Model::from_bytes`] validates a blob once, then the weights are read in place.

use core::fmt;

use super::field::{self, dtype};
use super::naming::{Shape, Slot, ID_LIMIT};
use super::{tensor_bytes, View, ALIGN, ENTRY_LEN, FORMAT_VERSION, HEADER_LEN, MAX_TENSORS};
use crate::config::{Config, ConfigError, BLOCKS, MAX_INTERVALS};
use crate::kernels::{DType, Layer, Matrix, Vector};
use crate::quant::{ActFormat, Quant};
use crate::TensorId;

// ---------------------------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------------------------

/// What is wrong with one tensor of a blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TensorFault {
    /// The id names no tensor of this config.
    Unknown,
    /// Listed twice.
    Duplicate,
    /// Not listed.
    Missing,
    /// Dtype code not known, not allowed for this tensor (int8 only for weights, int32 only for biases), or
    /// mixing integer and float tensors in one blob.
    DType(u8),
    /// Shape differs from MODEL.md section 6 for this config.
    Shape,
    /// Offset not a multiple of [`ALIGN`].
    Misaligned,
    /// Data outside the data section.
    OutOfBounds,
    /// Byte length does not match shape and dtype.
    Length,
    /// The quantization record words: not zero for a float tensor, or an int8 weight without a record or with
    /// one of the wrong length.
    Reserved,
    /// A value is NaN or infinite.
    NonFinite,
    /// An int8 weight's quantization record has values out of range: a scale not finite or not positive (the
    /// output scale: negative), a multiplier negative or a shift outside `-31..=31` (docs/QUANTIZATION.md).
    QuantRecord,
}

/// Why [`Model::from_bytes`] rejected a blob.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModelError {
    /// Shorter than the fixed header.
    TooShort {
        /// Bytes given.
        len: usize,
    },
    /// The magic bytes are wrong.
    BadMagic,
    /// Format version not supported.
    Version {
        /// Version found.
        found: u32,
    },
    /// The length recorded in the header differs from the bytes given (truncated or trailing data).
    Length {
        /// Length in the header.
        header: usize,
        /// Bytes given.
        actual: usize,
    },
    /// The checksum does not match.
    Checksum {
        /// Stored CRC-32.
        stored: u32,
        /// Computed CRC-32.
        computed: u32,
    },
    /// A config value is invalid.
    Config(ConfigError),
    /// The tensor table is malformed (offset, count or data offset).
    Table,
    /// One tensor is wrong.
    Tensor {
        /// The tensor.
        id: TensorId,
        /// What is wrong.
        fault: TensorFault,
    },
    /// A byte that the format reserves or leaves as padding is not zero: the gap
    /// between the table and the data section, or a byte of the data section outside every tensor and
    /// quantization record. The core never reads these bytes, but a valid writer zeroes them, so a non-zero one
    /// means corruption the checksum did not catch (or a foreign writer).
    Padding {
        /// Offset of the first non-zero such byte in the blob.
        offset: usize,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::TooShort { len } => write!(f, "blob of {len} bytes is shorter than its header"),
            ModelError::BadMagic => write!(f, "not a tpcn model blob (bad magic)"),
            // the hints fit `tpcn_error_info.message` (159 bytes) whole (a test in src/ffi/tests.rs)
            ModelError::Version { found: 1 } => write!(
                f,
                "blob format version 1 (signed int8 activations), this build reads {FORMAT_VERSION}: reconvert the \
                 model from its safetensors with this build's tpcn-tools convert"
            ),
            ModelError::Version { found: 2 } => write!(
                f,
                "blob format version 2 (no head switches), this build reads {FORMAT_VERSION}: reconvert the model \
                 from its safetensors with this build's tpcn-tools convert"
            ),
            ModelError::Version { found: 3 } => write!(
                f,
                "blob format version 3 (no activation bits), this build reads {FORMAT_VERSION}: reconvert the \
                 model from its safetensors with this build's tpcn-tools convert"
            ),
            ModelError::Version { found } => {
                write!(f, "blob format version {found}, this build reads {FORMAT_VERSION}")
            }
            ModelError::Length { header, actual } => {
                write!(f, "blob header says {header} bytes, {actual} given (truncated or trailing data)")
            }
            ModelError::Checksum { stored, computed } => {
                write!(f, "blob checksum mismatch: stored {stored:#010x}, computed {computed:#010x}")
            }
            ModelError::Config(e) => write!(f, "blob {e}"),
            ModelError::Table => write!(f, "blob tensor table malformed"),
            ModelError::Tensor { id, fault: TensorFault::QuantRecord } => write!(
                f,
                "blob tensor {id}: quantization record values out of range (scale <= 0 or not finite, multiplier \
                 < 0 or shift outside -31..=31)"
            ),
            ModelError::Tensor { id, fault } => write!(f, "blob tensor {id}: {fault:?}"),
            ModelError::Padding { offset } => write!(f, "blob byte {offset} is reserved or padding and is not 0"),
        }
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Model
// ---------------------------------------------------------------------------------------------------------------

/// Weights of one block.
#[derive(Clone, Copy, Debug)]
pub struct BlockWeights<'a> {
    /// Point branch `Wp [C, 2 + Cin]`.
    pub point: Layer<'a>,
    /// Voxel projection `[C, Cin]`.
    pub proj: Layer<'a>,
    /// Bottleneck down `[Cb, C]`.
    pub down: Layer<'a>,
    /// Submanifold conv, weight viewed as `[9 * Cb, Cb]` (`k`-major), bias `[Cb]`.
    pub conv: Layer<'a>,
    /// Bottleneck up `[C, Cb]`.
    pub up: Layer<'a>,
    /// Voxel -> point `[C, C + 2]`.
    pub to_point: Layer<'a>,
    /// Fusion `[C, 2C]`.
    pub fuse: Layer<'a>,
    /// MIL layers (the first `n_intervals` used).
    pub mil: [Layer<'a>; MAX_INTERVALS],
    /// Temporal output `[C, 4Cm]`.
    pub out: Layer<'a>,
}

/// Weights of the head.
#[derive(Clone, Copy, Debug)]
pub struct HeadWeights<'a> {
    /// `[H, C_h]` (`C_h` = [`Config::head_input`]).
    pub fc1: Layer<'a>,
    /// `[H, H]`.
    pub fc2: Layer<'a>,
    /// `[K*T*2, H]`.
    pub traj: Layer<'a>,
    /// `[K, H]`.
    pub disp: Layer<'a>,
    /// `[K, H]` with `mode_scores`; empty otherwise.
    pub score: Layer<'a>,
}

impl BlockWeights<'_> {
    /// No weights (every layer empty).
    pub const EMPTY: BlockWeights<'static> = EMPTY_BLOCK;
}

const EMPTY_BLOCK: BlockWeights<'static> = BlockWeights {
    point: Layer::EMPTY,
    proj: Layer::EMPTY,
    down: Layer::EMPTY,
    conv: Layer::EMPTY,
    up: Layer::EMPTY,
    to_point: Layer::EMPTY,
    fuse: Layer::EMPTY,
    mil: [Layer::EMPTY; MAX_INTERVALS],
    out: Layer::EMPTY,
};

/// A validated model: config and weight views into the blob bytes (zero copy).
#[derive(Clone, Copy, Debug)]
pub struct Model<'a> {
    config: Config,
    int8: bool,
    act: ActFormat,
    /// Per-block weights.
    pub blocks: [BlockWeights<'a>; BLOCKS],
    /// Head weights.
    pub head: HeadWeights<'a>,
}

impl<'a> Model<'a> {
    /// The model's config.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// True for an int8 model (int8 weights, int32 biases, calibrated scales): [`crate::Engine::predict`] runs it
    /// on the integer path (docs/QUANTIZATION.md).
    pub fn is_int8(&self) -> bool {
        self.int8
    }

    /// The int8 activation format (`act_bits`, docs/QUANTIZATION.md "Activation bits"); [`ActFormat::A8`] for a
    /// float model, which has none.
    pub fn act_format(&self) -> ActFormat {
        self.act
    }

    /// Parses and validates a blob: magic, version, length, checksum, config, and every tensor's id, dtype, shape,
    /// alignment, bounds and values. The weights are then read in place from `bytes`.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Model<'a>, ModelError> {
        let blob = View::new_checked(bytes)?;
        let config = blob.config().ok_or(ModelError::Table)?;
        if blob.n_blocks() != BLOCKS as u32 {
            return Err(ModelError::Config(ConfigError { key: "radii", reason: "the model must have 4 blocks" }));
        }
        for (key, f) in [("head_history", field::config::HEAD_HISTORY), ("mode_scores", field::config::MODE_SCORES)] {
            if blob.u32(f).is_some_and(|v| v > 1) {
                return Err(ModelError::Config(ConfigError { key, reason: "must be 0 or 1" }));
            }
        }
        config.validate().map_err(ModelError::Config)?;

        let total = bytes.len();
        let (table, count, data) = (blob.table(), blob.count(), blob.data());
        if table != HEADER_LEN || count > MAX_TENSORS || data < table + count * ENTRY_LEN || data > total {
            return Err(ModelError::Table);
        }
        let mut model = Model {
            config,
            int8: false,
            act: ActFormat::A8,
            blocks: [EMPTY_BLOCK; BLOCKS],
            head: HeadWeights {
                fc1: Layer::EMPTY,
                fc2: Layer::EMPTY,
                traj: Layer::EMPTY,
                disp: Layer::EMPTY,
                score: Layer::EMPTY,
            },
        };
        let mut seen = [false; ID_LIMIT];
        // int8-ness of the first tensor: every other must agree (int8 weights with int32 biases, or floats)
        let mut int8: Option<bool> = None;
        for e in 0..count {
            let ent = blob.entry(e).ok_or(ModelError::Table)?;
            let id = ent.id();
            let err = |fault| ModelError::Tensor { id, fault };
            let code = ent.dtype_code();
            let rank = ent.rank();
            let expect = id.shape(&config).ok_or(err(TensorFault::Unknown))?;
            let s = seen.get_mut(id.0 as usize).ok_or(err(TensorFault::Unknown))?;
            if *s {
                return Err(err(TensorFault::Duplicate));
            }
            *s = true;
            let dtype = match (code, id.is_bias()) {
                (dtype::F32, _) => DType::F32,
                (dtype::F16, _) => DType::F16,
                (dtype::I8, false) => DType::I8,
                (dtype::I32, true) => DType::I32,
                (other, _) => return Err(err(TensorFault::DType(other))),
            };
            let is_int = matches!(dtype, DType::I8 | DType::I32);
            if *int8.get_or_insert(is_int) != is_int {
                return Err(err(TensorFault::DType(code)));
            }
            if rank != expect.rank || ent.dims() != expect.dims {
                return Err(err(TensorFault::Shape));
            }
            let (offset, length) = (ent.offset(), ent.length());
            let (q_off, q_len) = (ent.q_offset(), ent.q_length());
            let qrec = if dtype == DType::I8 {
                let channels = if expect.rank == 3 { expect.dims[1] } else { expect.dims[0] };
                if q_len == 0 {
                    return Err(err(TensorFault::Reserved)); // no quantization record
                }
                if q_off % ALIGN != 0 {
                    return Err(err(TensorFault::Misaligned));
                }
                if q_off < data || q_off.checked_add(q_len).map_or(true, |end| end > total) {
                    return Err(err(TensorFault::OutOfBounds));
                }
                let q = bytes
                    .get(q_off..q_off + q_len)
                    .and_then(|b| Quant::new(b, channels))
                    .ok_or(err(TensorFault::Reserved))?;
                if !q.is_usable() {
                    return Err(err(TensorFault::QuantRecord));
                }
                q
            } else {
                if q_off != 0 || q_len != 0 {
                    return Err(err(TensorFault::Reserved));
                }
                Quant::EMPTY
            };
            if offset % ALIGN != 0 {
                return Err(err(TensorFault::Misaligned));
            }
            if offset < data || offset.checked_add(length).map_or(true, |end| end > total) {
                return Err(err(TensorFault::OutOfBounds));
            }
            if length != tensor_bytes(dtype, expect.numel()) {
                return Err(err(TensorFault::Length));
            }
            let raw = bytes.get(offset..offset + length).ok_or(err(TensorFault::OutOfBounds))?;
            let finite = match dtype {
                DType::F32 => raw
                    .chunks_exact(4)
                    .all(|c| c.first_chunk::<4>().is_some_and(|b| f32::from_le_bytes(*b).is_finite())),
                DType::F16 => raw
                    .chunks_exact(2)
                    .all(|c| c.first_chunk::<2>().is_some_and(|b| half::f16::from_le_bytes(*b).is_finite())),
                DType::I8 | DType::I32 => true,
            };
            if !finite {
                return Err(err(TensorFault::NonFinite));
            }
            model.place(id, dtype, &expect, raw, qrec).ok_or(err(TensorFault::Shape))?;
        }
        model.int8 = int8.unwrap_or(false);
        model.act = act_format(&blob, &config, model.int8)?;
        for (id, _) in TensorId::all(&config) {
            if !seen.get(id.0 as usize).copied().unwrap_or(false) {
                return Err(ModelError::Tensor { id, fault: TensorFault::Missing });
            }
        }
        if let Some(offset) = first_nonzero_padding(&blob, count, data) {
            return Err(ModelError::Padding { offset });
        }
        Ok(model)
    }

    fn place(&mut self, id: TensorId, dtype: DType, shape: &Shape, raw: &'a [u8], q: Quant<'a>) -> Option<()> {
        let (slot, bias) = id.decode()?;
        let layer: &mut Layer<'a> = match slot {
            Slot::Block(b, l) => {
                let bw = self.blocks.get_mut(b)?;
                match l {
                    0 => &mut bw.point,
                    1 => &mut bw.proj,
                    2 => &mut bw.down,
                    3 => &mut bw.conv,
                    4 => &mut bw.up,
                    5 => &mut bw.to_point,
                    6 => &mut bw.fuse,
                    _ => &mut bw.out,
                }
            }
            Slot::Mil(b, j) => self.blocks.get_mut(b)?.mil.get_mut(j)?,
            Slot::Head(l) => match l {
                0 => &mut self.head.fc1,
                1 => &mut self.head.fc2,
                2 => &mut self.head.traj,
                3 => &mut self.head.disp,
                _ => &mut self.head.score,
            },
        };
        if bias {
            layer.bias = Vector::new(dtype, shape.numel(), raw)?;
        } else {
            // [9, Cb, Cb] is viewed as [9 * Cb, Cb]
            let cols = *shape.dims().last()?;
            layer.weight = Matrix::new(dtype, shape.numel() / cols.max(1), cols, raw)?;
            layer.q = q;
        }
        Some(())
    }
}

/// The blob's `act_bits` checked against its tensors: 8 or 12 in an int8 blob, 0 in a float one; with 12 bits every
/// layer's input count must keep the int32 sums of 12-bit activations and int8 weights from overflowing
/// (`K * 4095 * 128 < 2^31`: `K <= 4096`; the conv's `K` is `9 Cb`).
fn act_format(blob: &View<&[u8]>, cfg: &Config, int8: bool) -> Result<ActFormat, ModelError> {
    let bad = |reason| ModelError::Config(ConfigError { key: "act_bits", reason });
    let bits = blob.u32(field::config::ACT_BITS).unwrap_or(u32::MAX);
    if !int8 {
        return if bits == 0 { Ok(ActFormat::A8) } else { Err(bad("must be 0 in a float blob")) };
    }
    let a = ActFormat::new(bits).ok_or(bad("must be 8 or 12 in an int8 blob"))?;
    let widest = [2 * cfg.width, 9 * cfg.bottleneck, 4 * cfg.temporal, cfg.head, cfg.head_input()]
        .into_iter()
        .max()
        .unwrap_or(0);
    let limit = (i32::MAX as i64 / (a.relu_max() as i64 * 128)) as usize;
    if widest > limit {
        return Err(bad("12-bit activations need every layer input <= 4096 (2 width, 9 bottleneck, 4 temporal, head)"));
    }
    Ok(a)
}

/// The first non-zero byte among those no field covers (validation step 8): the gap
/// from the table's end to `data`, and the bytes of `data..len` outside every tensor's data and quantization
/// record (spans may overlap: a blob may share data between tensors). Called after every entry was validated, so
/// each span lies inside the blob. No allocation: for each uncovered stretch the entries are scanned again
/// (at most 2 spans per entry, so O(count^2) span reads, about 50,000 for the default model).
fn first_nonzero_padding(blob: &View<&[u8]>, count: usize, data: usize) -> Option<usize> {
    let bytes = blob.bytes();
    let nonzero =
        |from: usize, to: usize| bytes.get(from..to).and_then(|b| b.iter().position(|&v| v != 0)).map(|i| from + i);
    if let Some(o) = nonzero(blob.table() + count * ENTRY_LEN, data) {
        return Some(o);
    }
    let spans = |e: usize| {
        let t = blob.entry(e);
        let (o, l) = t.map_or((0, 0), |t| (t.offset(), t.length()));
        let (qo, ql) = t.map_or((0, 0), |t| (t.q_offset(), t.q_length()));
        [(o, o.saturating_add(l)), (qo, qo.saturating_add(ql))]
    };
    let total = bytes.len();
    let mut pos = data;
    while pos < total {
        // the farthest end of the spans covering `pos`, else the nearest start after it
        let (mut cover, mut next) = (pos, total);
        for e in 0..count {
            for (s, t) in spans(e) {
                if s < t && s <= pos && pos < t {
                    cover = cover.max(t);
                } else if s < t && s > pos {
                    next = next.min(s);
                }
            }
        }
        if cover > pos {
            pos = cover;
        } else {
            if let Some(o) = nonzero(pos, next) {
                return Some(o);
            }
            pos = next;
        }
    }
    None
}
