//! The model blob (docs/FORMAT.md), a wire format in the manner of smoltcp's `wire` modules:
//!
//! - [`field`]: the byte range of every field, the only place an offset of the format is written;
//! - [`View`]: the bytes seen through that map; [`View::new_unchecked`] is the lenient view that
//!   `tpcn-tools inspect` uses to show even a broken blob, [`View::new_checked`] checks the header
//!   (length, magic, version, checksum) first;
//! - `read`: [`Model::from_bytes`], which validates everything once, then reads the weights in place;
//! - `write`, `write_int8`: [`write()`] (f32 and f16) and [`write_int8`], the allocation-free writers of
//!   `tpcn-tools convert`;
//! - `naming`: tensor ids, their names and shapes.
//!
//! The int8 writer's per-layer scales are planned in [`crate::quant::plan`].
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

pub mod field;
pub(crate) mod naming;
mod read;
mod view;
mod write;
mod write_int8;

pub use crate::quant::plan::{input_feature_scale, ActScales, BlockScales};
pub use naming::{Shape, TensorId};
pub use read::{BlockWeights, HeadWeights, Model, ModelError, TensorFault};
pub use view::{Entry, View};
pub use write::{encoded_len, write, Precision, TensorSource, WriteError};
pub use write_int8::{encoded_len_int8, write_int8, BAD_SCALES, MAX_CHANNELS};

use crate::kernels::DType;

/// First 8 bytes of every blob.
pub const MAGIC: [u8; 8] = *b"TPCNBLOB";
/// The format version this build reads and writes. Version 2 (this one): an int8 model's ReLU activations are
/// unsigned 8-bit (`0..=255`, docs/QUANTIZATION.md), so its activation scales mean something else than in
/// version 1 (signed, `0..=127`); float blobs are laid out as in version 1. Version 1 blobs are refused
/// (`ModelError::Version`): reconvert them from their safetensors.
pub const FORMAT_VERSION: u32 = 2;
/// Bytes of the fixed header (magic .. config); the tensor table starts here.
pub const HEADER_LEN: usize = field::HEADER_LEN;
/// Bytes per tensor table entry.
pub const ENTRY_LEN: usize = field::entry::SIZE;
/// Alignment of the data section and of every tensor's offset, bytes.
pub const ALIGN: usize = 64;
/// The most tensors a blob may list.
pub const MAX_TENSORS: usize = 256;
/// Byte offset of the CRC-32 field; the checksum covers bytes `CRC_START..`.
pub const CRC_OFFSET: usize = field::CRC.start;
/// First byte covered by the checksum.
pub const CRC_START: usize = field::CRC.end;

const _: () = assert!(MAGIC.len() == field::MAGIC.end - field::MAGIC.start);

const fn align_up(v: usize) -> usize {
    v.div_ceil(ALIGN) * ALIGN
}

/// The data section's offset for `count` tensors: the table's end, aligned.
const fn data_offset(count: usize) -> usize {
    align_up(HEADER_LEN + count * ENTRY_LEN)
}

fn tensor_bytes(d: DType, numel: usize) -> usize {
    numel * d.size()
}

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
