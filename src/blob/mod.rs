//! The model blob (docs/FORMAT.md), a wire format in the manner of smoltcp's `wire` modules:
//!
//! - [`field`]: the byte range of every field, the only place an offset of the format is written;
//! - [`View`]: the bytes seen through that map; [`View::new_unchecked`] is the lenient view that
//!   `tpcn-tools inspect` uses to show even a broken blob, [`View::new_checked`] checks the header
//!   (length, magic, version, checksum) first;
//! - `read`: [`Model::from_bytes`], which validates everything once, then reads the weights in place;
//! - `write`: [`write()`] (f32 and f16), the allocation-free float writer of `tpcn-tools convert`;
//! - `naming`: tensor ids, their names and shapes.
//!
//! The int8 writer, [`crate::quant::write_int8`], lives with the rest of the quantization in [`crate::quant`]; it
//! emits through the same field map and [`View`].
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

pub mod field;
pub(crate) mod naming;
mod read;
pub(crate) mod view;
pub(crate) mod write;

pub use naming::{Shape, TensorId};
pub use read::{BlockWeights, HeadWeights, Model, ModelError, TensorFault};
pub use view::{Entry, View};
pub use write::{encoded_len, write, Precision, TensorSource, WriteError};

use crate::kernels::DType;

/// First 8 bytes of every blob.
pub const MAGIC: [u8; 8] = *b"TPCNBLOB";
/// The format version this build reads and writes. Version 4 (this one) records an int8 blob's activation bits
/// (`act_bits`, 8 or 12) in the header (docs/FORMAT.md); version 3 had 8-bit activations only and no such field,
/// version 2 no head switches (`head_history`, `mode_scores`) and no `head.score`, version 1 signed int8
/// activations. Older blobs are refused (`ModelError::Version`, naming what changed): reconvert them from their
/// safetensors.
pub const FORMAT_VERSION: u32 = 4;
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

pub(crate) const fn align_up(v: usize) -> usize {
    v.div_ceil(ALIGN) * ALIGN
}

/// The data section's offset for `count` tensors: the table's end, aligned.
pub(crate) const fn data_offset(count: usize) -> usize {
    align_up(HEADER_LEN + count * ENTRY_LEN)
}

pub(crate) fn tensor_bytes(d: DType, numel: usize) -> usize {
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
