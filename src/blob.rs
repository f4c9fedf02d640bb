//! The model blob (docs/FORMAT.md): parse and validate once in [`Model::from_bytes`], then read weights in place.
//!
//! Also the allocation-free writer ([`write()`]) that `tpcn-tools convert` and the tests use, and CRC-32.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use core::fmt;

use crate::config::{Config, ConfigError, BLOCKS, MAX_INTERVALS};
use crate::kernels::{DType, Layer, Matrix, Quant, Vector, QUANT_CHANNEL, QUANT_HEAD};
use crate::quant::{quantize_multiplier, GEO_ONE};

/// First 8 bytes of every blob.
pub const MAGIC: [u8; 8] = *b"TPCNBLOB";
/// The format version this build reads and writes. Version 2 (this one): an int8 model's ReLU activations are
/// unsigned 8-bit (`0..=255`, docs/QUANTIZATION.md), so its activation scales mean something else than in
/// version 1 (signed, `0..=127`); float blobs are laid out as in version 1. Version 1 blobs are refused
/// (`ModelError::Version`): reconvert them from their safetensors.
pub const FORMAT_VERSION: u32 = 2;
/// Bytes of the fixed header (magic .. config); the tensor table starts here.
pub const HEADER_LEN: usize = 160;
/// Bytes per tensor table entry.
pub const ENTRY_LEN: usize = 32;
/// Alignment of the data section and of every tensor's offset, bytes.
pub const ALIGN: usize = 64;
/// The most tensors a blob may list.
pub const MAX_TENSORS: usize = 256;
/// Byte offset of the CRC-32 field; the checksum covers bytes `CRC_START..`.
pub const CRC_OFFSET: usize = 16;
/// First byte covered by the checksum.
pub const CRC_START: usize = 20;

/// Dtype codes of the tensor table (docs/FORMAT.md).
const DT_F32: u8 = 0;
const DT_F16: u8 = 1;
const DT_I8: u8 = 2;
const DT_I32: u8 = 3;

// ---------------------------------------------------------------------------------------------------------------
// Tensor ids and names
// ---------------------------------------------------------------------------------------------------------------

/// Per-block tensor slots (id = block * 32 + slot); MIL interval `j` uses slots `16 + 2j` (weight), `17 + 2j` (bias).
const BLOCK_LAYERS: [&str; 8] =
    ["point", "voxel.proj", "voxel.down", "voxel.conv", "voxel.up", "voxel.to_point", "fuse", "temporal.out"];
const HEAD_LAYERS: [&str; 4] = ["fc1", "fc2", "traj", "disp"];
const HEAD_BASE: u16 = 128;

/// Identifies one tensor of MODEL.md section 6; [`fmt::Display`] writes its name there.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct TensorId(pub u16);

/// Which layer a tensor belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Slot {
    /// Block `b`, layer index into `BLOCK_LAYERS`.
    Block(usize, usize),
    /// Block `b`, MIL interval `j`.
    Mil(usize, usize),
    /// Head layer index into `HEAD_LAYERS`.
    Head(usize),
}

impl TensorId {
    fn decode(self) -> Option<(Slot, bool)> {
        let v = self.0 as usize;
        if v < HEAD_BASE as usize {
            let (b, s) = (v / 32, v % 32);
            let bias = s % 2 == 1;
            if s < 16 {
                Some((Slot::Block(b, s / 2), bias))
            } else {
                Some((Slot::Mil(b, (s - 16) / 2), bias))
            }
        } else {
            let s = v - HEAD_BASE as usize;
            (s < 8).then_some((Slot::Head(s / 2), s % 2 == 1))
        }
    }

    /// True for a bias vector.
    pub fn is_bias(self) -> bool {
        self.decode().is_some_and(|(_, b)| b)
    }

    /// The shape this tensor has under `cfg` (`rank` dims, the rest 0), or `None` if `cfg` has no such tensor.
    pub fn shape(self, cfg: &Config) -> Option<Shape> {
        let (slot, bias) = self.decode()?;
        let (c, cb, cm, h) = (cfg.width, cfg.bottleneck, cfg.temporal, cfg.head);
        let (out, inp) = match slot {
            Slot::Block(b, l) => {
                if b >= BLOCKS {
                    return None;
                }
                let cin = if b == 0 { cfg.in_features } else { c };
                match l {
                    0 => (c, 2 + cin),
                    1 => (c, cin),
                    2 => (cb, c),
                    3 => {
                        return Some(if bias { Shape::new(&[cb]) } else { Shape::new(&[9, cb, cb]) });
                    }
                    4 => (c, cb),
                    5 => (c, c + 2),
                    6 => (c, 2 * c),
                    _ => (c, 4 * cm),
                }
            }
            Slot::Mil(b, j) => {
                if b >= BLOCKS || j >= cfg.n_intervals {
                    return None;
                }
                (cm, if j == 0 { c } else { 2 * cm })
            }
            Slot::Head(l) => match l {
                0 => (h, c),
                1 => (h, h),
                2 => (cfg.modes * cfg.horizon * 2, h),
                _ => (cfg.modes, h),
            },
        };
        Some(if bias { Shape::new(&[out]) } else { Shape::new(&[out, inp]) })
    }

    /// Every tensor of `cfg`, in id order.
    pub fn all(cfg: &Config) -> impl Iterator<Item = (TensorId, Shape)> + '_ {
        (0..HEAD_BASE + 8).filter_map(move |v| TensorId(v).shape(cfg).map(|s| (TensorId(v), s)))
    }
}

impl fmt::Display for TensorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some((slot, bias)) = self.decode() else {
            return write!(f, "tensor#{}", self.0);
        };
        let suffix = if bias { "bias" } else { "weight" };
        match slot {
            Slot::Block(b, l) => {
                write!(f, "blocks.{b}.{}.{suffix}", BLOCK_LAYERS.get(l).copied().unwrap_or("?"))
            }
            Slot::Mil(b, j) => write!(f, "blocks.{b}.temporal.mil.{j}.{suffix}"),
            Slot::Head(l) => write!(f, "head.{}.{suffix}", HEAD_LAYERS.get(l).copied().unwrap_or("?")),
        }
    }
}

/// A tensor shape (rank 1..=3).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Number of dimensions.
    pub rank: usize,
    /// Dimensions (`rank` used, the rest 0).
    pub dims: [usize; 3],
}

impl Shape {
    fn new(d: &[usize]) -> Shape {
        let mut dims = [0; 3];
        for (o, v) in dims.iter_mut().zip(d) {
            *o = *v;
        }
        Shape { rank: d.len().min(3), dims }
    }
    /// The used dimensions.
    pub fn dims(&self) -> &[usize] {
        self.dims.get(..self.rank).unwrap_or(&[])
    }
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }
}

// ---------------------------------------------------------------------------------------------------------------
// CRC-32
// ---------------------------------------------------------------------------------------------------------------

const fn crc_table() -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        #[allow(clippy::indexing_slicing)] // const fn, i < 256
        {
            t[i] = c;
        }
        i += 1;
    }
    t
}
static CRC_TABLE: [u32; 256] = crc_table();

/// CRC-32 (IEEE 802.3, reflected, as zlib's `crc32`).
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c = CRC_TABLE.get(((c ^ b as u32) & 0xFF) as usize).copied().unwrap_or(0) ^ (c >> 8);
    }
    !c
}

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
    /// The quantization record words: not zero for a float tensor, or an int8 weight's record of the wrong
    /// length or with unusable values.
    Reserved,
    /// A value is NaN or infinite.
    NonFinite,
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
    /// A byte that the format reserves or leaves as padding is not zero: the 12 reserved header bytes, the gap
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
            ModelError::Version { found: 1 } => write!(
                f,
                "blob format version 1 (int8 activations signed), this build reads {FORMAT_VERSION} (unsigned ReLU \
                 activations): reconvert the model from its safetensors with this build's tpcn-tools convert"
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
    /// `[H, C]`.
    pub fc1: Layer<'a>,
    /// `[H, H]`.
    pub fc2: Layer<'a>,
    /// `[K*T*2, H]`.
    pub traj: Layer<'a>,
    /// `[K, H]`.
    pub disp: Layer<'a>,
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
    /// Per-block weights.
    pub blocks: [BlockWeights<'a>; BLOCKS],
    /// Head weights.
    pub head: HeadWeights<'a>,
}

fn u32_at(b: &[u8], off: usize) -> Option<u32> {
    b.get(off..)?.first_chunk::<4>().map(|c| u32::from_le_bytes(*c))
}
fn f32_at(b: &[u8], off: usize) -> Option<f32> {
    u32_at(b, off).map(f32::from_bits)
}

/// Config field offsets in the header.
mod off {
    pub const CONFIG_VERSION: usize = 32;
    pub const IN_FEATURES: usize = 36;
    pub const WIDTH: usize = 40;
    pub const BOTTLENECK: usize = 44;
    pub const TEMPORAL: usize = 48;
    pub const HEAD: usize = 52;
    pub const NSAMPLE: usize = 56;
    pub const MODES: usize = 60;
    pub const HORIZON: usize = 64;
    pub const HISTORY: usize = 68;
    pub const CROP: usize = 72;
    pub const N_BLOCKS: usize = 76;
    pub const RADII: usize = 80;
    pub const VOXEL_SIZES: usize = 96;
    pub const N_INTERVALS: usize = 112;
    pub const INTERVALS: usize = 116;
}

fn read_config(b: &[u8]) -> Option<Config> {
    let u = |o| u32_at(b, o).map(|v| v as usize);
    let mut c = Config {
        version: u32_at(b, off::CONFIG_VERSION)?,
        in_features: u(off::IN_FEATURES)?,
        width: u(off::WIDTH)?,
        bottleneck: u(off::BOTTLENECK)?,
        temporal: u(off::TEMPORAL)?,
        head: u(off::HEAD)?,
        radii: [0.0; BLOCKS],
        voxel_sizes: [0.0; BLOCKS],
        nsample: u(off::NSAMPLE)?,
        intervals: [0; MAX_INTERVALS],
        n_intervals: u(off::N_INTERVALS)?,
        modes: u(off::MODES)?,
        horizon: u(off::HORIZON)?,
        history: u(off::HISTORY)?,
        crop: f32_at(b, off::CROP)?,
    };
    for (k, r) in c.radii.iter_mut().enumerate() {
        *r = f32_at(b, off::RADII + 4 * k)?;
    }
    for (k, s) in c.voxel_sizes.iter_mut().enumerate() {
        *s = f32_at(b, off::VOXEL_SIZES + 4 * k)?;
    }
    for (k, t) in c.intervals.iter_mut().enumerate() {
        *t = u32_at(b, off::INTERVALS + 4 * k)?;
    }
    Some(c)
}

fn tensor_bytes(d: DType, numel: usize) -> usize {
    numel * d.size()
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

    /// Parses and validates a blob: magic, version, length, checksum, config, and every tensor's id, dtype, shape,
    /// alignment, bounds and values. The weights are then read in place from `bytes`.
    pub fn from_bytes(bytes: &'a [u8]) -> Result<Model<'a>, ModelError> {
        if bytes.len() < HEADER_LEN {
            return Err(ModelError::TooShort { len: bytes.len() });
        }
        if bytes.get(..8) != Some(&MAGIC[..]) {
            return Err(ModelError::BadMagic);
        }
        let version = u32_at(bytes, 8).unwrap_or(0);
        if version != FORMAT_VERSION {
            return Err(ModelError::Version { found: version });
        }
        let total = u32_at(bytes, 12).unwrap_or(0) as usize;
        if total != bytes.len() {
            return Err(ModelError::Length { header: total, actual: bytes.len() });
        }
        let stored = u32_at(bytes, CRC_OFFSET).unwrap_or(0);
        let computed = crc32(bytes.get(CRC_START..).unwrap_or(&[]));
        if stored != computed {
            return Err(ModelError::Checksum { stored, computed });
        }
        let config = read_config(bytes).ok_or(ModelError::Table)?;
        if u32_at(bytes, off::N_BLOCKS) != Some(BLOCKS as u32) {
            return Err(ModelError::Config(ConfigError { key: "radii", reason: "the model must have 4 blocks" }));
        }
        config.validate().map_err(ModelError::Config)?;

        let table = u32_at(bytes, 20).unwrap_or(0) as usize;
        let count = u32_at(bytes, 24).unwrap_or(0) as usize;
        let data = u32_at(bytes, 28).unwrap_or(0) as usize;
        if table != HEADER_LEN || count > MAX_TENSORS || data < table + count * ENTRY_LEN || data > total {
            return Err(ModelError::Table);
        }
        let mut model = Model {
            config,
            int8: false,
            blocks: [EMPTY_BLOCK; BLOCKS],
            head: HeadWeights { fc1: Layer::EMPTY, fc2: Layer::EMPTY, traj: Layer::EMPTY, disp: Layer::EMPTY },
        };
        let mut seen = [false; (HEAD_BASE + 8) as usize];
        // int8-ness of the first tensor: every other must agree (int8 weights with int32 biases, or floats)
        let mut int8: Option<bool> = None;
        for e in 0..count {
            let eo = table + e * ENTRY_LEN;
            let ent = bytes.get(eo..eo + ENTRY_LEN).ok_or(ModelError::Table)?;
            let word = |o: usize| u32_at(ent, o).unwrap_or(0) as usize;
            let id = TensorId(ent.first_chunk::<2>().map_or(u16::MAX, |c| u16::from_le_bytes(*c)));
            let err = |fault| ModelError::Tensor { id, fault };
            let code = ent.get(2).copied().unwrap_or(u8::MAX);
            let rank = ent.get(3).copied().unwrap_or(0) as usize;
            let expect = id.shape(&config).ok_or(err(TensorFault::Unknown))?;
            let s = seen.get_mut(id.0 as usize).ok_or(err(TensorFault::Unknown))?;
            if *s {
                return Err(err(TensorFault::Duplicate));
            }
            *s = true;
            let dtype = match (code, id.is_bias()) {
                (DT_F32, _) => DType::F32,
                (DT_F16, _) => DType::F16,
                (DT_I8, false) => DType::I8,
                (DT_I32, true) => DType::I32,
                (other, _) => return Err(err(TensorFault::DType(other))),
            };
            let is_int = matches!(dtype, DType::I8 | DType::I32);
            if *int8.get_or_insert(is_int) != is_int {
                return Err(err(TensorFault::DType(code)));
            }
            let dims = [word(4), word(8), word(12)];
            if rank != expect.rank || dims != expect.dims {
                return Err(err(TensorFault::Shape));
            }
            let (offset, length) = (word(16), word(20));
            let (q_off, q_len) = (word(24), word(28));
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
                if !quant_record_ok(&q) {
                    return Err(err(TensorFault::Reserved));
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
        for (id, _) in TensorId::all(&config) {
            if !seen.get(id.0 as usize).copied().unwrap_or(false) {
                return Err(ModelError::Tensor { id, fault: TensorFault::Missing });
            }
        }
        if let Some(offset) = first_nonzero_padding(bytes, table, count, data) {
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
                _ => &mut self.head.disp,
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

/// Bytes `HEADER_RESERVED` of the header are reserved (0).
const HEADER_RESERVED: core::ops::Range<usize> = 148..HEADER_LEN;

/// The first non-zero byte among those no field covers (validation step 8): the reserved header bytes, the gap
/// from the table's end to `data`, and the bytes of `data..len` outside every tensor's data and quantization
/// record (spans may overlap: a blob may share data between tensors). Called after every entry was validated, so
/// each span lies inside the blob. No allocation: for each uncovered stretch the entries are scanned again
/// (at most 2 spans per entry, so O(count^2) span reads, about 50,000 for the default model).
fn first_nonzero_padding(bytes: &[u8], table: usize, count: usize, data: usize) -> Option<usize> {
    let nonzero =
        |from: usize, to: usize| bytes.get(from..to).and_then(|b| b.iter().position(|&v| v != 0)).map(|i| from + i);
    if let Some(o) = nonzero(HEADER_RESERVED.start, HEADER_RESERVED.end) {
        return Some(o);
    }
    if let Some(o) = nonzero(table + count * ENTRY_LEN, data) {
        return Some(o);
    }
    let word = |eo: usize, o: usize| u32_at(bytes, eo + o).unwrap_or(0) as usize;
    let spans = |e: usize| {
        let eo = table + e * ENTRY_LEN;
        let (o, l, qo, ql) = (word(eo, 16), word(eo, 20), word(eo, 24), word(eo, 28));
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

/// Values of an int8 record the engine can use: positive finite scales (output scale 0 allowed: dequantized
/// outputs), multipliers in `0..2^31`, shifts in `-31..=31`.
fn quant_record_ok(q: &Quant<'_>) -> bool {
    let pos = |v: f32| v.is_finite() && v > 0.0;
    let (am, ash) = q.aux();
    let s_out = q.s_out();
    pos(q.s_in())
        && s_out.is_finite()
        && s_out >= 0.0
        && am >= 0
        && (-31..=31).contains(&ash)
        && (0..q.channels()).all(|c| {
            let ch = q.channel(c);
            pos(q.w_scale(c)) && ch.mult >= 0 && (-31..=31).contains(&ch.shift)
        })
}

// ---------------------------------------------------------------------------------------------------------------
// Writer
// ---------------------------------------------------------------------------------------------------------------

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

const fn align_up(v: usize) -> usize {
    v.div_ceil(ALIGN) * ALIGN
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
    let count = TensorId::all(cfg).count();
    let mut end = align_up(HEADER_LEN + count * ENTRY_LEN);
    for (id, s) in TensorId::all(cfg) {
        end = align_up(end + tensor_bytes(dtype_of(id, precision), s.numel()));
    }
    end
}

fn put(out: &mut [u8], off: usize, v: &[u8]) {
    if let Some(d) = out.get_mut(off..off + v.len()) {
        d.copy_from_slice(v);
    }
}

/// Zeroes `out` and writes the fixed header and config (the tensor table and data follow).
fn write_header(cfg: &Config, out: &mut [u8], total: usize) {
    out.fill(0);
    let count = TensorId::all(cfg).count();
    put(out, 0, &MAGIC);
    put(out, 8, &FORMAT_VERSION.to_le_bytes());
    put(out, 12, &(total as u32).to_le_bytes());
    put(out, 20, &(HEADER_LEN as u32).to_le_bytes());
    put(out, 24, &(count as u32).to_le_bytes());
    let data = align_up(HEADER_LEN + count * ENTRY_LEN);
    put(out, 28, &(data as u32).to_le_bytes());
    let w = |out: &mut [u8], o: usize, v: usize| put(out, o, &(v as u32).to_le_bytes());
    put(out, off::CONFIG_VERSION, &cfg.version.to_le_bytes());
    w(out, off::IN_FEATURES, cfg.in_features);
    w(out, off::WIDTH, cfg.width);
    w(out, off::BOTTLENECK, cfg.bottleneck);
    w(out, off::TEMPORAL, cfg.temporal);
    w(out, off::HEAD, cfg.head);
    w(out, off::NSAMPLE, cfg.nsample);
    w(out, off::MODES, cfg.modes);
    w(out, off::HORIZON, cfg.horizon);
    w(out, off::HISTORY, cfg.history);
    put(out, off::CROP, &cfg.crop.to_le_bytes());
    w(out, off::N_BLOCKS, BLOCKS);
    for k in 0..BLOCKS {
        put(out, off::RADII + 4 * k, &cfg.radii.get(k).copied().unwrap_or(0.0).to_le_bytes());
        put(out, off::VOXEL_SIZES + 4 * k, &cfg.voxel_sizes.get(k).copied().unwrap_or(0.0).to_le_bytes());
    }
    w(out, off::N_INTERVALS, cfg.n_intervals);
    for (k, t) in cfg.intervals.iter().enumerate() {
        put(out, off::INTERVALS + 4 * k, &t.to_le_bytes());
    }
}

/// Writes a blob for `cfg` with the tensors of `src` into `out`; returns the bytes written ([`encoded_len`]).
pub fn write(cfg: &Config, precision: Precision, src: &dyn TensorSource, out: &mut [u8]) -> Result<usize, WriteError> {
    cfg.validate().map_err(WriteError::Config)?;
    let total = encoded_len(cfg, precision);
    let out = out.get_mut(..total).ok_or(WriteError::BufferTooSmall { needed: total })?;
    write_header(cfg, out, total);
    let count = TensorId::all(cfg).count();
    let data = align_up(HEADER_LEN + count * ENTRY_LEN);
    let w = |out: &mut [u8], o: usize, v: usize| put(out, o, &(v as u32).to_le_bytes());
    let mut at = data;
    for (e, (id, shape)) in TensorId::all(cfg).enumerate() {
        let vals = src.tensor(id).ok_or(WriteError::Missing(id))?;
        if vals.len() != shape.numel() {
            return Err(WriteError::Length { id, expected: shape.numel(), found: vals.len() });
        }
        let dtype = dtype_of(id, precision);
        let len = tensor_bytes(dtype, shape.numel());
        let eo = HEADER_LEN + e * ENTRY_LEN;
        put(out, eo, &id.0.to_le_bytes());
        put(out, eo + 2, &[if dtype == DType::F16 { DT_F16 } else { DT_F32 }, shape.rank as u8]);
        for (k, d) in shape.dims.iter().enumerate() {
            w(out, eo + 4 + 4 * k, *d);
        }
        w(out, eo + 16, at);
        w(out, eo + 20, len);
        let dst = out.get_mut(at..at + len).ok_or(WriteError::BufferTooSmall { needed: total })?;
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
    let crc = crc32(out.get(CRC_START..).unwrap_or(&[]));
    put(out, CRC_OFFSET, &crc.to_le_bytes());
    Ok(total)
}

// ---------------------------------------------------------------------------------------------------------------
// Int8 writer
// ---------------------------------------------------------------------------------------------------------------

/// Calibrated activation scales of one block (real value = scale * int8 value; docs/QUANTIZATION.md).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BlockScales {
    /// `V1` (projection output).
    pub proj: f32,
    /// `U` (bottleneck down).
    pub down: f32,
    /// `W2` (submanifold conv).
    pub conv: f32,
    /// `V2` (bottleneck output).
    pub vout: f32,
    /// The shared scale of `pt` and `vx`, the two halves of the fusion's input.
    pub pv: f32,
    /// `S_b` (spatial output).
    pub spatial: f32,
    /// `O` after MIL interval `j` (its `Ft` and the group means `G` share it); the first `n_intervals` used.
    pub mil: [f32; MAX_INTERVALS],
    /// `F_{b+1}` (temporal output).
    pub out: f32,
}

/// Every activation scale an int8 blob needs.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ActScales {
    /// The input features `F_0`.
    pub input: f32,
    /// Per block.
    pub blocks: [BlockScales; BLOCKS],
    /// Head `h1`.
    pub h1: f32,
    /// Head `h2`.
    pub h2: f32,
}

/// How the int8 writer quantizes one weight: its input and output scales, the optional residual rescale
/// (`voxel.up`), and the first of its two geometry columns.
struct LayerPlan {
    s_in: f64,
    s_out: f64,
    aux: Option<f64>,
    geo: Option<usize>,
    /// Block 0's layers on `F_0`: the first column of the 8 input features (their scales are folded into the
    /// weights, docs/QUANTIZATION.md).
    feat0: Option<usize>,
}

/// The scale of input feature `k` (MODEL.md 2.7): `dxdy` for the displacement / direction features 2 and 3, the fixed
/// `1/127` for the others, which are bounded by `[-1, 1]` by construction.
pub fn input_feature_scale(k: usize, dxdy: f32) -> f32 {
    if k == 2 || k == 3 {
        dxdy
    } else {
        1.0 / GEO_ONE as f32
    }
}

fn plan(id: TensorId, cfg: &Config, a: &ActScales) -> Option<LayerPlan> {
    let (slot, bias) = id.decode()?;
    if bias {
        return None;
    }
    let p =
        |s_in: f32, s_out: f32| LayerPlan { s_in: s_in as f64, s_out: s_out as f64, aux: None, geo: None, feat0: None };
    Some(match slot {
        Slot::Block(b, l) => {
            let bs = a.blocks.get(b)?;
            let s_f = if b == 0 { a.input } else { a.blocks.get(b - 1)?.out };
            match l {
                0 if b == 0 => LayerPlan { geo: Some(0), feat0: Some(2), ..p(s_f, bs.pv) },
                0 => LayerPlan { geo: Some(0), ..p(s_f, bs.pv) },
                1 if b == 0 => LayerPlan { feat0: Some(0), ..p(s_f, bs.proj) },
                1 => p(s_f, bs.proj),
                2 => p(bs.proj, bs.down),
                3 => p(bs.down, bs.conv),
                4 => LayerPlan { aux: Some(bs.proj as f64 / bs.vout as f64), ..p(bs.conv, bs.vout) },
                5 => LayerPlan { geo: Some(cfg.width), ..p(bs.vout, bs.pv) },
                6 => p(bs.pv, bs.spatial),
                _ => p(*bs.mil.get(cfg.n_intervals.checked_sub(1)?)?, bs.out),
            }
        }
        Slot::Mil(b, j) => {
            let bs = a.blocks.get(b)?;
            let s_in = if j == 0 { bs.spatial } else { *bs.mil.get(j - 1)? };
            p(s_in, *bs.mil.get(j)?)
        }
        Slot::Head(l) => {
            let s_f4 = a.blocks.get(BLOCKS - 1)?.out;
            match l {
                0 => p(s_f4, a.h1),
                1 => p(a.h1, a.h2),
                _ => p(a.h2, 0.0),
            }
        }
    })
}

fn act_scales_ok(cfg: &Config, a: &ActScales) -> bool {
    let ok = |v: f32| v.is_finite() && v > 0.0;
    ok(a.input)
        && ok(a.h1)
        && ok(a.h2)
        && a.blocks.iter().all(|b| {
            [b.proj, b.down, b.conv, b.vout, b.pv, b.spatial, b.out].into_iter().all(ok)
                && b.mil.iter().take(cfg.n_intervals).all(|&m| ok(m))
        })
}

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
    let count = TensorId::all(cfg).count();
    let mut end = align_up(HEADER_LEN + count * ENTRY_LEN);
    for (id, s) in TensorId::all(cfg) {
        end = align_up(end + tensor_bytes(int8_dtype(id), s.numel()));
        if !id.is_bias() {
            end = align_up(end + QUANT_HEAD + QUANT_CHANNEL * channels(&s));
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
    write_header(cfg, out, total);
    let count = TensorId::all(cfg).count();
    let mut at = align_up(HEADER_LEN + count * ENTRY_LEN);
    // the weight scales and input scale of the last weight, for its bias (ids list a weight right before its bias)
    let mut wscale = [0f64; MAX_CHANNELS];
    let mut last_s_in = 1f64;
    for (e, (id, shape)) in TensorId::all(cfg).enumerate() {
        let vals = src.tensor(id).ok_or(WriteError::Missing(id))?;
        if vals.len() != shape.numel() {
            return Err(WriteError::Length { id, expected: shape.numel(), found: vals.len() });
        }
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(WriteError::NonFinite(id));
        }
        let dtype = int8_dtype(id);
        let len = tensor_bytes(dtype, shape.numel());
        let eo = HEADER_LEN + e * ENTRY_LEN;
        let w = |out: &mut [u8], o: usize, v: usize| put(out, o, &(v as u32).to_le_bytes());
        put(out, eo, &id.0.to_le_bytes());
        put(out, eo + 2, &[if dtype == DType::I8 { DT_I8 } else { DT_I32 }, shape.rank as u8]);
        for (k, d) in shape.dims.iter().enumerate() {
            w(out, eo + 4 + 4 * k, *d);
        }
        w(out, eo + 16, at);
        w(out, eo + 20, len);
        if id.is_bias() {
            for (k, v) in vals.iter().enumerate() {
                let s = wscale.get(k).copied().unwrap_or(1.0) * last_s_in;
                let q = libm::round(*v as f64 / s).clamp(i32::MIN as f64, i32::MAX as f64) as i32;
                put(out, at + 4 * k, &q.to_le_bytes());
            }
            at = align_up(at + len);
            continue;
        }
        let mut lp = plan(id, cfg, act).ok_or(WriteError::Missing(id))?;
        let nch = channels(&shape);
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
                Some(f) if f < in_features => (v as f64 * input_feature_scale(f, dxdy) as f64) as f32,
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
            put(out, at + k, &q.to_le_bytes());
        }
        let qo = align_up(at + len);
        let qlen = QUANT_HEAD + QUANT_CHANNEL * nch;
        w(out, eo + 24, qo);
        w(out, eo + 28, qlen);
        put(out, qo, &(rec_s_in as f32).to_le_bytes());
        put(out, qo + 4, &(lp.s_out as f32).to_le_bytes());
        let (am, ash) = lp.aux.map_or((0, 0), quantize_multiplier);
        put(out, qo + 8, &am.to_le_bytes());
        put(out, qo + 12, &ash.to_le_bytes());
        for c in 0..nch {
            let ws = wscale.get(c).copied().unwrap_or(1.0);
            let co = qo + QUANT_HEAD + QUANT_CHANNEL * c;
            // the stored weight scale is the f32 the engine dequantizes with; ratios use the same f32 values
            let ws32 = ws as f32;
            let (m, sh) = if lp.s_out > 0.0 { quantize_multiplier(ws * lp.s_in / lp.s_out) } else { (0, 0) };
            put(out, co, &ws32.to_le_bytes());
            put(out, co + 4, &m.to_le_bytes());
            put(out, co + 8, &sh.to_le_bytes());
            if let Some(g) = lp.geo {
                for k in 0..2 {
                    let wv = vals.get(c * cols + g + k).copied().unwrap_or(0.0) as f64;
                    let q = libm::round(wv / (GEO_ONE as f64 * ws * lp.s_in)).clamp(i32::MIN as f64, i32::MAX as f64);
                    put(out, co + 12 + 4 * k, &(q as i32).to_le_bytes());
                }
            }
        }
        last_s_in = lp.s_in;
        at = align_up(qo + qlen);
    }
    let crc = crc32(out.get(CRC_START..).unwrap_or(&[]));
    put(out, CRC_OFFSET, &crc.to_le_bytes());
    Ok(total)
}

/// The most output channels of one int8 weight the writer handles (K * T * 2 = 360 for the head's trajectories;
/// widths up to 4096).
pub const MAX_CHANNELS: usize = 4096;
