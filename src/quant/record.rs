//! The quantization record of an int8 weight (docs/FORMAT.md, "Quantization records"): decoded in place from the
//! blob through the field map [`crate::blob::field::record`], the only place its offsets are written.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::field::{record, record::channel, Field};

/// Requantization parameters of one output channel of an int8 layer (docs/QUANTIZATION.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Channel {
    /// Fixed-point multiplier (`[2^30, 2^31)`, or 0).
    pub mult: i32,
    /// Shift: `> 0` left, `< 0` right (`-31..=31`).
    pub shift: i32,
    /// Geometry weights in accumulator units (the layer's two geometry columns; 0 for layers without any).
    pub geo: [i32; 2],
}

/// The quantization record of an int8 weight: the input and output activation scales, an auxiliary multiplier
/// (the residual rescale of `voxel.up`) and per output channel the weight scale, multiplier, shift and geometry
/// weights. Read in place from the blob (validated by [`crate::Model::from_bytes`]).
#[derive(Clone, Copy, Debug)]
pub struct Quant<'a> {
    head: &'a [u8],
    ch: &'a [u8],
}

/// The i32 at `f` of `b` (0 if `b` is too short).
#[inline]
fn le_i32(b: &[u8], f: Field) -> i32 {
    b.get(f).and_then(|b| b.first_chunk::<4>()).map_or(0, |c| i32::from_le_bytes(*c))
}

/// Field `f` of channel `c`'s bytes.
#[inline]
fn in_channel(c: usize, f: Field) -> Field {
    let o = c * record::CHANNEL_LEN;
    o + f.start..o + f.end
}

impl<'a> Quant<'a> {
    /// No record (float layers).
    pub const EMPTY: Quant<'static> = Quant { head: &[], ch: &[] };

    /// A record over `bytes` for `channels` output channels, or `None` unless the length matches.
    pub fn new(bytes: &'a [u8], channels: usize) -> Option<Self> {
        let n = channels.checked_mul(record::CHANNEL_LEN)?.checked_add(record::HEAD_LEN)?;
        if bytes.len() != n {
            return None;
        }
        let (head, ch) = bytes.split_at_checked(record::HEAD_LEN)?;
        Some(Quant { head, ch })
    }
    /// Output channels described.
    pub fn channels(&self) -> usize {
        self.ch.len() / record::CHANNEL_LEN
    }
    /// Scale of the layer's input activation (real = scale * int8).
    pub fn s_in(&self) -> f32 {
        f32::from_bits(le_i32(self.head, record::S_IN) as u32)
    }
    /// Scale of the layer's output activation (0 for the head's output layers, whose int32 results are
    /// dequantized).
    pub fn s_out(&self) -> f32 {
        f32::from_bits(le_i32(self.head, record::S_OUT) as u32)
    }
    /// The auxiliary multiplier and shift (`voxel.up`: `V1` scale over `V2` scale; otherwise 0).
    pub fn aux(&self) -> (i32, i32) {
        (le_i32(self.head, record::AUX_MULT), le_i32(self.head, record::AUX_SHIFT))
    }
    /// Weight scale of output channel `c` (0 if out of range).
    #[inline]
    pub fn w_scale(&self, c: usize) -> f32 {
        f32::from_bits(le_i32(self.ch, in_channel(c, channel::W_SCALE)) as u32)
    }
    /// Requantization parameters of output channel `c` (zeros if out of range).
    #[inline]
    pub fn channel(&self, c: usize) -> Channel {
        let geo = in_channel(c, channel::GEO);
        Channel {
            mult: le_i32(self.ch, in_channel(c, channel::MULT)),
            shift: le_i32(self.ch, in_channel(c, channel::SHIFT)),
            geo: [le_i32(self.ch, geo.start..geo.start + 4), le_i32(self.ch, geo.start + 4..geo.end)],
        }
    }
    /// Channels `start .. start + n` (same header; empty channels if out of range).
    pub fn slice(&self, start: usize, n: usize) -> Quant<'a> {
        let ch = self.ch.get(start * record::CHANNEL_LEN..(start + n) * record::CHANNEL_LEN).unwrap_or(&[]);
        Quant { head: self.head, ch }
    }
    /// Whether the engine can use these values: positive finite scales (output scale 0 allowed: dequantized
    /// outputs), multipliers in `0..2^31`, shifts in `-31..=31`.
    pub fn is_usable(&self) -> bool {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let (am, ash) = self.aux();
        let s_out = self.s_out();
        pos(self.s_in())
            && s_out.is_finite()
            && s_out >= 0.0
            && am >= 0
            && (-31..=31).contains(&ash)
            && (0..self.channels()).all(|c| {
                let ch = self.channel(c);
                pos(self.w_scale(c)) && ch.mult >= 0 && (-31..=31).contains(&ch.shift)
            })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::indexing_slicing)]
mod tests {
    use super::*;

    /// A record written by hand at the documented offsets (docs/FORMAT.md) decodes to the same values.
    #[test]
    fn decodes_the_documented_layout() {
        let mut b = [0u8; 16 + 2 * 20];
        b[0..4].copy_from_slice(&0.5f32.to_le_bytes());
        b[4..8].copy_from_slice(&0.25f32.to_le_bytes());
        b[8..12].copy_from_slice(&(1i32 << 30).to_le_bytes());
        b[12..16].copy_from_slice(&(-3i32).to_le_bytes());
        let c1 = 16 + 20;
        b[c1..c1 + 4].copy_from_slice(&0.125f32.to_le_bytes());
        b[c1 + 4..c1 + 8].copy_from_slice(&1_500_000_000i32.to_le_bytes());
        b[c1 + 8..c1 + 12].copy_from_slice(&(-7i32).to_le_bytes());
        b[c1 + 12..c1 + 16].copy_from_slice(&11i32.to_le_bytes());
        b[c1 + 16..c1 + 20].copy_from_slice(&(-13i32).to_le_bytes());
        let q = Quant::new(&b, 2).unwrap();
        assert!(Quant::new(&b, 3).is_none());
        assert_eq!((q.channels(), q.s_in(), q.s_out(), q.aux()), (2, 0.5, 0.25, (1 << 30, -3)));
        assert_eq!(q.w_scale(1), 0.125);
        assert_eq!(q.channel(1), Channel { mult: 1_500_000_000, shift: -7, geo: [11, -13] });
        assert_eq!(q.slice(1, 1).channel(0), q.channel(1));
        assert_eq!(q.channel(2), Channel::default());
        // channel 0's weight scale is 0: not usable
        assert!(!q.is_usable());
        assert!(q.slice(1, 1).is_usable());
    }
}
