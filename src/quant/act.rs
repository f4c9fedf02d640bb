//! The integer format of the int8 path's activations (docs/QUANTIZATION.md, "Activation bits"): every activation
//! lives in a 16-bit word, and a model's blob says how many of its bits the calibration used: 8 (ReLU outputs
//! `0..=255`, the input features `-128..=127`) or 12 (`0..=4095`, `-2048..=2047`). The weights are int8 in both;
//! the kernels multiply 16-bit inputs by widened int8 weights, so both run the same kernels. 12 bits cost no
//! MACs: their point is stability (an input change far below one 8-bit step no longer re-draws a whole step of
//! rounding noise in each of the ~50 requantized tensors in series, docs/ACCURACY.md "Stability").
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

/// How many bits of their 16-bit word a model's activations use (8 or 12; the blob's `act_bits`).
///
/// Why at most 12: with int8 weights every int32 sum of the network stays far from overflow (a 714-wide dot
/// product of 12-bit inputs is below `714 * 4095 * 128 < 2^29`; the point branch's sums with bias and geometry
/// below `2^30`), and the reference simulation shows 12 bits already as stable as float (docs/ACCURACY.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActFormat {
    bits: u8,
}

impl ActFormat {
    /// 8-bit activations.
    pub const A8: ActFormat = ActFormat { bits: 8 };
    /// 12-bit activations.
    pub const A12: ActFormat = ActFormat { bits: 12 };

    /// The format of `bits` (8 or 12), `None` otherwise.
    pub const fn new(bits: u32) -> Option<ActFormat> {
        match bits {
            8 => Some(Self::A8),
            12 => Some(Self::A12),
            _ => None,
        }
    }

    /// Bits used: 8 or 12.
    pub const fn bits(self) -> u32 {
        self.bits as u32
    }

    /// The largest ReLU output (`2^bits - 1`: 255 or 4095); the calibration's scale is `amax / relu_max`.
    pub const fn relu_max(self) -> i32 {
        (1 << self.bits) - 1
    }

    /// The largest signed value (`2^(bits - 1) - 1`: 127 or 2047; the smallest is `-signed_max - 1`): the input
    /// features' format.
    pub const fn signed_max(self) -> i32 {
        (1 << (self.bits - 1)) - 1
    }

    /// ReLU and saturation in one: `clamp(x, 0, relu_max)` (zero point 0, so ReLU is a clamp at 0). Written as
    /// `max` then `min`: `Ord::clamp` asserts its bounds, a panic path the optimiser cannot remove for bounds it
    /// does not see as constants (the no-panic link check, docs/RELIABILITY.md).
    #[inline(always)]
    pub fn relu(self, x: i32) -> i32 {
        x.max(0).min(self.relu_max())
    }

    /// `x` saturated to `-signed_max - 1 ..= signed_max` (`max` then `min`, as [`ActFormat::relu`]).
    #[inline(always)]
    pub fn sat(self, x: i32) -> i32 {
        x.max(-self.signed_max() - 1).min(self.signed_max())
    }

    /// `round(v * inv_scale)` (ties away from zero) saturated as [`ActFormat::sat`]: the quantization of a float
    /// value at the network's input. NaN gives 0, infinities saturate.
    #[inline]
    pub fn quantize(self, v: f32, inv_scale: f32) -> i32 {
        let r = libm::roundf(v * inv_scale);
        if r.is_nan() {
            0
        } else {
            let m = self.signed_max() as f32;
            r.max(-m - 1.0).min(m) as i32
        }
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u8 {}
    impl Sealed for u16 {}
}

/// The word an int8 engine stores each activation in (its type parameter, docs/ENGINE.md "Memory"): `u8` holds
/// 8-bit activations only and halves the activation buffers (the small firmware engine); `u16` holds 8 or 12 bits.
/// An engine refuses a model whose `act_bits` exceed [`ActWord::MAX_BITS`] (`Error::Capacity`, resource
/// `ActivationBits`). Sealed: implemented for `u8` and `u16` only.
pub trait ActWord: Copy + Ord + core::fmt::Debug + sealed::Sealed + 'static {
    /// The most activation bits a word holds.
    const MAX_BITS: u32;
    /// Zero.
    const ZERO: Self;
    /// Words per i32 (the point branch's ring of parts laid over a free row buffer).
    const PER_I32: usize;
    /// The stored activation's value, read as two's complement where `signed`.
    fn widen(self, signed: bool) -> i16;
    /// The word of `v`, a value already saturated to the format ([`ActFormat::relu`], [`ActFormat::sat`]).
    fn of(v: i32) -> Self;
    /// Stores `v` in the first [`ActWord::PER_I32`] words of `d` (low word first).
    fn put_i32(d: &mut [Self], v: i32);
    /// The i32 [`ActWord::put_i32`] stored (0 if `c` is short).
    fn get_i32(c: &[Self]) -> i32;
}

impl ActWord for u8 {
    const MAX_BITS: u32 = 8;
    const ZERO: u8 = 0;
    const PER_I32: usize = 4;
    #[inline(always)]
    fn widen(self, signed: bool) -> i16 {
        if signed {
            self as i8 as i16
        } else {
            self as i16
        }
    }
    #[inline(always)]
    fn of(v: i32) -> u8 {
        v as u8
    }
    #[inline]
    fn put_i32(d: &mut [u8], v: i32) {
        for (d, b) in d.iter_mut().zip(v.to_le_bytes()) {
            *d = b;
        }
    }
    #[inline]
    fn get_i32(c: &[u8]) -> i32 {
        match *c {
            [a, b, d, e, ..] => i32::from_le_bytes([a, b, d, e]),
            _ => 0,
        }
    }
}

impl ActWord for u16 {
    const MAX_BITS: u32 = 12;
    const ZERO: u16 = 0;
    const PER_I32: usize = 2;
    /// Signed values are stored as their i16 two's complement and unsigned ones stay below `2^15`: one read.
    #[inline(always)]
    fn widen(self, _signed: bool) -> i16 {
        self as i16
    }
    #[inline(always)]
    fn of(v: i32) -> u16 {
        v as u16
    }
    #[inline]
    fn put_i32(d: &mut [u16], v: i32) {
        if let [lo, hi, ..] = d {
            (*lo, *hi) = (v as u16, (v >> 16) as u16);
        }
    }
    #[inline]
    fn get_i32(c: &[u16]) -> i32 {
        match *c {
            [lo, hi, ..] => (((hi as u32) << 16) | lo as u32) as i32,
            _ => 0,
        }
    }
}

impl Default for ActFormat {
    /// [`ActFormat::A8`].
    fn default() -> Self {
        Self::A8
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn words_store_and_read_back_every_value_of_their_formats() {
        for v in -2048..=4095 {
            let w = <u16 as ActWord>::of(v);
            assert_eq!(w.widen(v < 0) as i32, v);
        }
        for v in -128..=255 {
            let w = <u8 as ActWord>::of(v);
            assert_eq!(w.widen(v < 0) as i32, v);
        }
        for v in [0, 1, -1, i32::MIN, i32::MAX, 0x1234_5678, -0x0765_4321] {
            let (mut a, mut b) = ([0u8; 4], [0u16; 2]);
            u8::put_i32(&mut a, v);
            u16::put_i32(&mut b, v);
            assert_eq!((u8::get_i32(&a), u16::get_i32(&b)), (v, v));
        }
        assert_eq!((u8::get_i32(&[1, 2, 3]), u16::get_i32(&[7])), (0, 0));
    }

    #[test]
    fn saturation_relu_and_quantization_per_format() {
        let (a8, a12) = (ActFormat::A8, ActFormat::A12);
        assert_eq!((a8.relu_max(), a8.signed_max(), a12.relu_max(), a12.signed_max()), (255, 127, 4095, 2047));
        for (x, r8, r12) in [(-1, 0, 0), (i32::MIN, 0, 0), (55, 55, 55), (255, 255, 255), (256, 255, 256)] {
            assert_eq!((a8.relu(x), a12.relu(x)), (r8, r12), "relu {x}");
        }
        assert_eq!((a8.relu(i32::MAX), a12.relu(4096), a12.relu(i32::MAX)), (255, 4095, 4095));
        for (x, s8, s12) in [(128, 127, 128), (-128, -128, -128), (-129, -128, -129), (2048, 127, 2047)] {
            assert_eq!((a8.sat(x), a12.sat(x)), (s8, s12), "sat {x}");
        }
        assert_eq!((a12.sat(-2049), a12.sat(i32::MIN), a8.sat(i32::MAX)), (-2048, -2048, 127));
        // ties away from zero, saturation, NaN
        assert_eq!(a8.quantize(0.5, 1.0), 1);
        assert_eq!(a8.quantize(-0.5, 1.0), -1);
        assert_eq!(a8.quantize(1.0e9, 1.0), 127);
        assert_eq!(a12.quantize(1.0e9, 1.0), 2047);
        assert_eq!(a12.quantize(-1.0e9, 1.0), -2048);
        assert_eq!(a12.quantize(f32::NAN, 1.0), 0);
        assert_eq!(a12.quantize(f32::NEG_INFINITY, 1.0), -2048);
        assert_eq!(a12.quantize(0.3, 2047.0), 614); // 614.1
        assert_eq!((ActFormat::new(8), ActFormat::new(12), ActFormat::new(16)), (Some(a8), Some(a12), None));
    }
}
