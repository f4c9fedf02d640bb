//! The field map of the blob (docs/FORMAT.md): the byte range of every field, the only place an offset of the
//! format is written. The reader ([`super::View`], [`super::Model::from_bytes`]), both writers and
//! `tpcn-tools inspect` all address the bytes through these ranges.
//!
//! Every field is a little-endian `u32`, `i32` or `f32` of 4 bytes unless its range says otherwise; an array
//! field (`RADII`, `SHAPE`, ...) covers its elements, [`item`] gives the range of element `k`.

use core::ops::Range;

/// A byte range of the blob, of the tensor table entry or of the quantization record.
pub type Field = Range<usize>;

/// Element `k` of the array of 4-byte words `array` (an empty range past its end).
pub const fn item(array: Field, k: usize) -> Field {
    let start = array.start + 4 * k;
    if start + 4 > array.end {
        return array.end..array.end;
    }
    start..start + 4
}

/// Magic bytes `TPCNBLOB`.
pub const MAGIC: Field = 0..8;
/// Format version.
pub const VERSION: Field = 8..12;
/// Total length of the blob in bytes.
pub const LENGTH: Field = 12..16;
/// CRC-32 of bytes `CRC.end ..`.
pub const CRC: Field = 16..20;
/// Offset of the tensor table.
pub const TABLE: Field = 20..24;
/// Number of tensors.
pub const COUNT: Field = 24..28;
/// Offset of the data section.
pub const DATA: Field = 28..32;

/// The config (MODEL.md section 5) in the header.
pub mod config {
    use super::Field;

    /// `version`.
    pub const VERSION: Field = 32..36;
    /// `in_features`.
    pub const IN_FEATURES: Field = 36..40;
    /// `width` C.
    pub const WIDTH: Field = 40..44;
    /// `bottleneck` Cb.
    pub const BOTTLENECK: Field = 44..48;
    /// `temporal` Cm.
    pub const TEMPORAL: Field = 48..52;
    /// `head` H.
    pub const HEAD: Field = 52..56;
    /// `nsample`.
    pub const NSAMPLE: Field = 56..60;
    /// `modes` K.
    pub const MODES: Field = 60..64;
    /// `horizon` T.
    pub const HORIZON: Field = 64..68;
    /// `history`.
    pub const HISTORY: Field = 68..72;
    /// `crop`, m (f32).
    pub const CROP: Field = 72..76;
    /// Number of blocks (4).
    pub const N_BLOCKS: Field = 76..80;
    /// `radii`, 4 x f32.
    pub const RADII: Field = 80..96;
    /// `voxel_sizes`, 4 x f32.
    pub const VOXEL_SIZES: Field = 96..112;
    /// Number of MIL intervals L.
    pub const N_INTERVALS: Field = 112..116;
    /// `intervals`, 8 x u32 (the first L used).
    pub const INTERVALS: Field = 116..148;
    /// `head_history`, 0 or 1.
    pub const HEAD_HISTORY: Field = 148..152;
    /// `mode_scores`, 0 or 1.
    pub const MODE_SCORES: Field = 152..156;
    /// `act_bits`: an int8 blob's activation bits, 8 or 12 (`quant::ActFormat`); 0 in a float blob.
    pub const ACT_BITS: Field = 156..160;
}

/// Bytes of the fixed header; the tensor table starts here.
pub const HEADER_LEN: usize = config::ACT_BITS.end;

/// One entry of the tensor table (offsets from the entry's start).
pub mod entry {
    use super::Field;

    /// Tensor id, u16.
    pub const ID: Field = 0..2;
    /// Dtype code, u8 ([`super::dtype`]).
    pub const DTYPE: usize = 2;
    /// Rank, u8.
    pub const RANK: usize = 3;
    /// Shape, 3 x u32 (unused dims 0).
    pub const SHAPE: Field = 4..16;
    /// Offset of the data from the start of the blob.
    pub const OFFSET: Field = 16..20;
    /// Length of the data in bytes.
    pub const LENGTH: Field = 20..24;
    /// int8 weights: offset of the quantization record; otherwise 0.
    pub const Q_OFFSET: Field = 24..28;
    /// int8 weights: length of the quantization record; otherwise 0.
    pub const Q_LENGTH: Field = 28..32;
    /// Bytes per entry.
    pub const SIZE: usize = Q_LENGTH.end;
}

/// The dtype codes of [`entry::DTYPE`].
pub mod dtype {
    /// f32.
    pub const F32: u8 = 0;
    /// f16.
    pub const F16: u8 = 1;
    /// int8 (weights of an int8 model).
    pub const I8: u8 = 2;
    /// int32 (biases of an int8 model).
    pub const I32: u8 = 3;

    /// The name `tpcn-tools inspect` shows for a code, `None` for an unknown one.
    pub const fn name(code: u8) -> Option<&'static str> {
        match code {
            F32 => Some("f32"),
            F16 => Some("f16"),
            I8 => Some("int8"),
            I32 => Some("int32"),
            _ => None,
        }
    }
}

/// The quantization record of an int8 weight (offsets from the record's start; read by
/// [`crate::quant::Quant`]).
pub mod record {
    use super::Field;

    /// `s_in` (f32).
    pub const S_IN: Field = 0..4;
    /// `s_out` (f32).
    pub const S_OUT: Field = 4..8;
    /// Auxiliary multiplier (i32).
    pub const AUX_MULT: Field = 8..12;
    /// Auxiliary shift (i32).
    pub const AUX_SHIFT: Field = 12..16;
    /// Bytes before the first channel.
    pub const HEAD_LEN: usize = AUX_SHIFT.end;

    /// One output channel (offsets from the channel's start, at `HEAD_LEN + CHANNEL_LEN * c`).
    pub mod channel {
        use super::super::Field;

        /// Weight scale (f32).
        pub const W_SCALE: Field = 0..4;
        /// Requantization multiplier (i32).
        pub const MULT: Field = 4..8;
        /// Shift (i32).
        pub const SHIFT: Field = 8..12;
        /// The two geometry weights, 2 x i32.
        pub const GEO: Field = 12..20;
    }
    /// Bytes per output channel.
    pub const CHANNEL_LEN: usize = channel::GEO.end;
}

const _: () = {
    assert!(config::INTERVALS.end == config::HEAD_HISTORY.start);
    assert!(config::MODE_SCORES.end == config::ACT_BITS.start);
    assert!(config::RADII.end - config::RADII.start == 4 * crate::config::BLOCKS);
    assert!(config::INTERVALS.end - config::INTERVALS.start == 4 * crate::config::MAX_INTERVALS);
};

/// `f` moved by `base` bytes: a field of the entry or record that starts at `base`.
pub const fn at(base: usize, f: Field) -> Field {
    base + f.start..base + f.end
}

#[cfg(test)]
#[allow(clippy::indexing_slicing)]
mod tests {
    use super::*;

    /// The fields cover `0..end` in order, each starting where the previous one ends.
    fn tiles(fields: &[Field], end: usize) {
        let mut at = 0;
        for f in fields {
            assert_eq!(f.start, at, "{f:?} should start at {at}");
            assert!(f.end > f.start, "{f:?} is empty");
            at = f.end;
        }
        assert_eq!(at, end);
    }

    #[test]
    fn the_header_entry_and_record_are_tiled_without_gaps() {
        use config as c;
        tiles(
            &[
                MAGIC,
                VERSION,
                LENGTH,
                CRC,
                TABLE,
                COUNT,
                DATA,
                c::VERSION,
                c::IN_FEATURES,
                c::WIDTH,
                c::BOTTLENECK,
                c::TEMPORAL,
                c::HEAD,
                c::NSAMPLE,
                c::MODES,
                c::HORIZON,
                c::HISTORY,
                c::CROP,
                c::N_BLOCKS,
                c::RADII,
                c::VOXEL_SIZES,
                c::N_INTERVALS,
                c::INTERVALS,
                c::HEAD_HISTORY,
                c::MODE_SCORES,
                c::ACT_BITS,
            ],
            HEADER_LEN,
        );
        use entry as e;
        let byte = |o: usize| o..o + 1;
        tiles(
            &[e::ID, byte(e::DTYPE), byte(e::RANK), e::SHAPE, e::OFFSET, e::LENGTH, e::Q_OFFSET, e::Q_LENGTH],
            e::SIZE,
        );
        tiles(&[record::S_IN, record::S_OUT, record::AUX_MULT, record::AUX_SHIFT], record::HEAD_LEN);
        use record::channel as ch;
        tiles(&[ch::W_SCALE, ch::MULT, ch::SHIFT, ch::GEO], record::CHANNEL_LEN);
        assert_eq!((HEADER_LEN, e::SIZE), (160, 32));
    }

    #[test]
    fn items_of_an_array() {
        assert_eq!(item(config::RADII, 0), 80..84);
        assert_eq!(item(config::RADII, 3), 92..96);
        assert!(item(config::RADII, 4).is_empty());
        assert_eq!(at(160, entry::OFFSET), 176..180);
    }
}
