//! Integer arithmetic of the int8 path (docs/QUANTIZATION.md): requantization by a fixed-point multiplier and
//! shift with TFLite Micro's rounding (gemmlowp `SaturatingRoundingDoublingHighMul` then `RoundingDivideByPOT`;
//! [`requantize`] is the definition, [`requantize_right`] its branch-free form, `Requant` a layer's channels
//! decoded once), saturation, the rounding division of scatter-means, and the quantization of geometry values.
//!
//! Every function here is total: no input panics, overflows wrap nowhere (all intermediate products are i64 or
//! saturated explicitly).
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

pub mod act;
pub mod engine;
pub(crate) mod net;
pub mod plan;
pub mod record;
mod write;

pub use act::{ActFormat, ActWord};
pub use plan::{input_feature_scale, ActScales, BlockScales};
pub use record::{Channel, Quant};
pub use write::{encoded_len_int8, write_int8, BAD_SCALES, MAX_CHANNELS};

use crate::kernels::{Kernel, Layer};

/// Scale of the geometry inputs (ball-query offsets `e / r` and in-voxel offsets, both in `[-1, 1]`): a value `v`
/// is stored as `round(v * GEO_ONE)`, saturated to `-GEO_ONE..=GEO_ONE`.
pub const GEO_ONE: i32 = 127;

/// `SaturatingRoundingDoublingHighMul(a, b)`: `2 a b / 2^32` rounded to nearest (gemmlowp, bit-exact: the nudge
/// `2^30` or `1 - 2^30` then a division truncating toward zero), so ties round toward `+inf` (`0.5 -> 1`,
/// `-0.5 -> 0`, `-1.5 -> -1`). The one overflowing case, `a = b = i32::MIN`, saturates to `i32::MAX`.
#[inline]
pub fn srdhm(a: i32, b: i32) -> i32 {
    if a == i32::MIN && b == i32::MIN {
        return i32::MAX;
    }
    let ab = a as i64 * b as i64;
    let nudge: i64 = if ab >= 0 { 1 << 30 } else { 1 - (1 << 30) };
    // |ab + nudge| < 2^62, and (ab + nudge) / 2^31 fits i32 for every pair except the one above
    ((ab + nudge) / (1i64 << 31)) as i32
}

/// `RoundingDivideByPOT(x, exponent)`: `x / 2^exponent` rounded to nearest, ties away from zero (gemmlowp).
/// `exponent` is clamped to `0..=31`.
#[inline]
pub fn rdbpot(x: i32, exponent: i32) -> i32 {
    let e = exponent.clamp(0, 31) as u32;
    let mask: i64 = (1i64 << e) - 1;
    let remainder = x as i64 & mask;
    let threshold = (mask >> 1) + i64::from(x < 0);
    let q = (x as i64) >> e;
    (q + i64::from(remainder > threshold)) as i32
}

/// `x * 2^left` saturated to i32 (`left` clamped to `0..=31`).
#[inline]
fn shl_sat(x: i32, left: i32) -> i32 {
    let v = (x as i64) << left.clamp(0, 31);
    v.clamp(i32::MIN as i64, i32::MAX as i64) as i32
}

/// TFLite's `MultiplyByQuantizedMultiplier(x, mult, shift)`: `x * mult * 2^(shift - 31)` rounded as
/// [`srdhm`] then [`rdbpot`]. `shift > 0` is a (saturating) left shift of `x` before the multiplication, `shift < 0`
/// a rounding right shift after it. `shift` is clamped to `-31..=31`.
#[inline]
pub fn requantize(x: i32, mult: i32, shift: i32) -> i32 {
    let shift = shift.clamp(-31, 31);
    let (left, right) = if shift > 0 { (shift, 0) } else { (0, -shift) };
    rdbpot(srdhm(shl_sat(x, left), mult), right)
}

/// [`requantize`]`(x, mult, -(e as i32))` for `mult >= 0` and `e <= 31`, bit for bit, written without branches so
/// that a per-channel loop vectorises: the high multiply with its nudge, the division by `2^31` toward zero,
/// then the rounding right shift by `e` (ties away from zero). `mult >= 0` rules out `srdhm`'s one saturating
/// case (`i32::MIN * i32::MIN`). Tested against [`requantize`].
#[inline(always)]
pub fn requantize_right(x: i32, mult: i32, e: u32) -> i32 {
    let e = e.min(31);
    let ab = x as i64 * mult as i64;
    let neg = ab >> 63; // 0 or -1
    let t = ab + ((1i64 << 30) + (neg & (1 - (1i64 << 31))));
    let hi = ((t + ((t >> 63) & ((1i64 << 31) - 1))) >> 31) as i32;
    let mask = ((1i64 << e) - 1) as i32;
    let rem = hi & mask;
    let thr = (mask >> 1) + ((hi >> 31) & 1);
    (hi >> e) + i32::from(rem > thr)
}

/// One fixed-point multiplier and shift, decoded once: applies [`requantize`], through [`requantize_right`] where
/// the multiplier is `>= 0` and the shift a right shift.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Multiplier {
    mult: i32,
    /// Clamped to `-31..=31`.
    shift: i32,
    right: bool,
}

impl Multiplier {
    /// `(mult, shift)` as stored.
    #[inline]
    pub(crate) fn new((mult, shift): (i32, i32)) -> Self {
        let shift = shift.clamp(-31, 31);
        Multiplier { mult, shift, right: mult >= 0 && shift <= 0 }
    }

    /// `requantize(x, mult, shift)`.
    #[inline(always)]
    pub(crate) fn apply(self, x: i32) -> i32 {
        if self.right {
            requantize_right(x, self.mult, self.shift.unsigned_abs())
        } else {
            requantize(x, self.mult, self.shift)
        }
    }
}

/// A layer's per-output-channel integers (the first `N` channels), decoded from the blob once per block: bias,
/// multiplier, shift, and whether every channel takes [`requantize_right`] (multiplier `>= 0`, shift `<= 0`: the
/// blob's validation allows only multipliers `>= 0`, and the converter's shifts are right shifts for every layer
/// of a trained model). The one requantization of the int8 network's layers.
pub(crate) struct Requant<const N: usize> {
    /// Bias in accumulator units.
    pub(crate) bias: [i32; N],
    mult: [i32; N],
    shift: [i32; N],
    /// `-shift` where `right`.
    e: [u32; N],
    right: bool,
    /// The largest `|bias|` of the `N` channels.
    bias_max: u32,
}

impl<const N: usize> Requant<N> {
    /// Decodes `l`'s record and bias.
    pub(crate) fn of(l: &Layer<'_>) -> Self {
        let mut p = Requant { bias: [0; N], mult: [0; N], shift: [0; N], e: [0; N], right: true, bias_max: 0 };
        for (o, (((b, m), s), e)) in
            p.bias.iter_mut().zip(p.mult.iter_mut()).zip(p.shift.iter_mut()).zip(p.e.iter_mut()).enumerate()
        {
            let ch = l.q.channel(o);
            (*b, *m, *s) = (l.bias.get_i32(o), ch.mult, ch.shift.clamp(-31, 31));
            *e = (*s).min(0).unsigned_abs();
            p.right &= *m >= 0 && *s <= 0;
            p.bias_max = p.bias_max.max(b.unsigned_abs());
        }
        p
    }

    /// Whether the accumulators may start at the bias instead of zero, for a product over `fan_in` weights per
    /// output: `|bias| + fan_in * 2^22 <= i32::MAX` (each product `|w x| <= 2^7 * 2^15`), so that no sum with
    /// the bias can leave i32, and the kernel's exact (wrapping, never wrapping here) additions give what the
    /// saturating bias add after the product gives. True for every layer of a trained model (biases are far
    /// below `2^30`); where it is false the bias is added after the product, saturating.
    #[inline]
    pub(crate) fn bias_first(&self, fan_in: usize) -> bool {
        (self.bias_max as u64).saturating_add((fan_in as u64).saturating_mul(1 << 22)) <= i32::MAX as u64
    }

    /// Requantizes `acc` channel by channel into `out` (as [`requantize`]).
    #[inline]
    pub(crate) fn rq<K: Kernel>(&self, kernel: &K, acc: &[i32], out: &mut [i32]) {
        if self.right {
            kernel.requant_right(acc, &self.mult, &self.e, out);
        } else {
            for (((d, &a), &m), &s) in out.iter_mut().zip(acc).zip(self.mult.iter()).zip(self.shift.iter()) {
                *d = requantize(a, m, s);
            }
        }
    }

    /// `out = ReLU(requant(acc))` in the activation format `a` ([`ActFormat::relu`]).
    #[inline]
    pub(crate) fn relu_out<K: Kernel, T: ActWord>(&self, kernel: &K, a: ActFormat, acc: &[i32], out: &mut [T]) {
        let mut r = [0i32; N];
        self.rq(kernel, acc, &mut r);
        for (d, &v) in out.iter_mut().zip(r.iter()).take(acc.len()) {
            *d = T::of(a.relu(v));
        }
    }
}

/// The quantized multiplier of a positive real factor `m`: `(mult, shift)` with `mult` in `[2^30, 2^31)` and
/// `m ~= mult * 2^(shift - 31)` (TFLite's `QuantizeMultiplier`). Factors below `2^-32` (and non-positive or
/// non-finite ones) give `(0, 0)`, which requantizes everything to 0; factors of `2^31` or more saturate to the
/// largest representable one. Only the converter calls this (f64 is never used at inference).
pub fn quantize_multiplier(m: f64) -> (i32, i32) {
    if !(m.is_finite() && m > 0.0) {
        return (0, 0);
    }
    let (frac, mut exp) = libm::frexp(m); // m = frac * 2^exp, frac in [0.5, 1)
    let mut q = libm::round(frac * (1u64 << 31) as f64) as i64;
    if q == 1i64 << 31 {
        q /= 2;
        exp += 1;
    }
    if exp < -31 {
        return (0, 0);
    }
    if exp > 31 {
        return (i32::MAX, 31);
    }
    (q as i32, exp)
}

/// `sum / n` rounded to nearest, ties away from zero (`n = 0` gives 0). The mean of a scatter group.
#[inline]
pub fn div_round(sum: i32, n: u32) -> i32 {
    if n == 0 {
        return 0;
    }
    let (s, n) = (sum as i64, n as i64);
    let q = (s.abs() + n / 2) / n;
    (if s < 0 { -q } else { q }) as i32
}

/// [`div_round`]`(sum, n)` for one `n` and many sums, without a division per sum: `n` decoded once into a
/// multiplier and shift, then each sum costs a 32 x 32 -> 64-bit multiply, an add and a shift (vectorises).
///
/// Bit for bit [`div_round`] for every `sum: i32` and `n: u32` (tested against it, `round_div_is_div_round`): with
/// `u = |sum| + n / 2` (`< 2^32`), `div_round` is `+-floor(u / n)`, and `floor(u / n)` for every `u < 2^32` is
/// Robison's N-bit division by multiply-add (N = 32, "N-Bit Unsigned Division Via N-Bit Multiply-Add", 2005):
/// `n = 2^l` is the shift `u >> l`; otherwise, `l = floor(log2 n)`, `F = 32 + l`, `m = floor(2^F / n) < 2^32`,
/// either `e = (m + 1) n - 2^F <= 2^l` and `floor(u / n) = floor(u (m + 1) / 2^F)` (the error term
/// `u e / (n 2^F) < 1 / n` cannot reach the next integer), or `2^F - m n = n - e < 2^l` and
/// `floor(u / n) = floor((u + 1) m / 2^F)` (the deficit `(u + 1)(n - e) / (n 2^F) <= 1 / n` cannot fall below
/// `floor(u / n)`). Both fit u64: `u (m + 1) < 2^64` and `u m + m < 2^64`.
#[derive(Clone, Copy, Debug)]
pub struct RoundDiv {
    /// `n / 2`, the rounding offset.
    half: u32,
    /// The multiplier (`m + 1`, `m`, or 1 for a power of two; 0 for `n = 0`).
    mult: u32,
    /// Added to the product: `m` in the `(u + 1) m` case, else 0.
    add: u32,
    /// `F` (or `l` for a power of two).
    shift: u32,
}

impl RoundDiv {
    /// The division by `n` (`n = 0` divides everything to 0, as [`div_round`]).
    pub const fn new(n: u32) -> Self {
        if n == 0 {
            return RoundDiv { half: 0, mult: 0, add: 0, shift: 0 };
        }
        let l = 31 - n.leading_zeros();
        if n.is_power_of_two() {
            return RoundDiv { half: n / 2, mult: 1, add: 0, shift: l };
        }
        let f = 32 + l; // <= 63
        let p = 1u64 << f;
        let m = p / n as u64; // < 2^32: n > 2^l
        let e = (m + 1) * n as u64 - p; // 0 < e < n: n does not divide 2^F
        if e <= 1 << l {
            RoundDiv { half: n / 2, mult: (m + 1) as u32, add: 0, shift: f }
        } else {
            RoundDiv { half: n / 2, mult: m as u32, add: m as u32, shift: f }
        }
    }

    /// `div_round(sum, n)`.
    #[inline(always)]
    pub fn apply(self, sum: i32) -> i32 {
        // |sum| <= 2^31 and n / 2 < 2^31: no overflow
        let u = sum.unsigned_abs().wrapping_add(self.half);
        let q = ((u as u64 * self.mult as u64 + self.add as u64) >> self.shift) as u32 as i32;
        // q <= 2^31, and q = 2^31 (read as i32::MIN) only for sum = i32::MIN, n = 1: negated it stays i32::MIN
        let neg = sum >> 31;
        (q ^ neg).wrapping_sub(neg)
    }
}

/// A geometry value in `[-1, 1]` as an integer at scale `1 / GEO_ONE` (ties away from zero, saturated; NaN is 0):
/// `libm::roundf(v * GEO_ONE)` clamped, without `roundf`'s software path and without branches (tested bit for bit
/// against it). After the clamp `|x| <= GEO_ONE`, so `x as i32` truncates exactly (NaN gives 0) and the fraction
/// `x - trunc(x)` is exact (the integer part and `x` are within a factor two of each other, or the integer part is
/// zero); NaN's fraction is NaN, which adds nothing.
#[inline]
pub fn quantize_geo(v: f32) -> i32 {
    let x = (v * GEO_ONE as f32).clamp(-GEO_ONE as f32, GEO_ONE as f32);
    let i = x as i32;
    let f = x - i as f32;
    i + (f >= 0.5) as i32 - (f <= -0.5) as i32
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
pub(crate) mod tests {
    use super::*;

    /// The exact rational result of `x * mult * 2^(shift-31)` rounded half away from zero, by a second method
    /// (i128 arithmetic, one rounding), for cases where the two-step rounding cannot differ from it.
    fn exact(x: i32, mult: i32, shift: i32) -> i64 {
        let num = x as i128 * mult as i128;
        let den_exp = 31 - shift;
        if den_exp <= 0 {
            return (num << (-den_exp)) as i64;
        }
        let den = 1i128 << den_exp;
        let q = (num.abs() + den / 2) / den;
        (if num < 0 { -q } else { q }) as i64
    }

    /// A deterministic stream of pseudo-random 64-bit values (splitmix64).
    pub(crate) struct Rng(pub(crate) u64);
    impl Rng {
        pub(crate) fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
    }

    #[test]
    fn requantize_right_is_requantize() {
        let edges = [i32::MIN, i32::MIN + 1, -(1 << 30), -65_536, -3, -1, 0, 1, 2, 3, 1 << 20, i32::MAX - 1, i32::MAX];
        let mults = [0, 1, 3 << 29, 1 << 30, (1 << 30) + 12_345, i32::MAX - 1, i32::MAX];
        for &x in &edges {
            for &m in &mults {
                for e in 0..=31u32 {
                    assert_eq!(requantize_right(x, m, e), requantize(x, m, -(e as i32)), "x {x} m {m} e {e}");
                }
            }
        }
        let mut r = Rng(7);
        // fewer random cases under Miri, which interprets each one (the edge cases above all run)
        for _ in 0..if cfg!(miri) { 2_000 } else { 200_000 } {
            let x = r.next() as i32 >> (r.next() % 24);
            let m = (r.next() as u32 >> 1) as i32;
            let e = (r.next() % 32) as u32;
            assert_eq!(requantize_right(x, m, e), requantize(x, m, -(e as i32)), "x {x} m {m} e {e}");
        }
        // shifts past 31 clamp as `requantize` clamps them
        assert_eq!(requantize_right(1 << 30, 1 << 30, 40), requantize(1 << 30, 1 << 30, -40));
    }

    /// [`RoundDiv`] against [`div_round`] (the i64 division): every rounding boundary of every count a scatter mean
    /// can have (up to 8192 members, means of 8-bit values: sums in `-128 n ..= 255 n`), exhaustively for small
    /// counts, the edges of the whole i32 and u32 ranges, and random pairs.
    #[test]
    #[cfg_attr(miri, ignore)]
    fn round_div_is_div_round() {
        let check = |s: i32, n: u32| assert_eq!(RoundDiv::new(n).apply(s), div_round(s, n), "sum {s} n {n}");
        // exhaustive: every sum of up to 64 8-bit values (and a margin), every count up to 64
        for n in 0..=64u32 {
            let d = RoundDiv::new(n);
            for s in -(130 * n as i32 + 300)..=(260 * n as i32 + 300) {
                assert_eq!(d.apply(s), div_round(s, n), "sum {s} n {n}");
            }
        }
        // every rounding boundary (k n + n / 2 - 1 ..= k n + n / 2 + 1, both signs) of every count up to 8192
        for n in 1..=8192u32 {
            let d = RoundDiv::new(n);
            let (ni, h) = (n as i64, (n / 2) as i64);
            for k in -129..=256i64 {
                for r in -1..=1 {
                    let s = (k * ni + h + r).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
                    assert_eq!(d.apply(s), div_round(s, n), "sum {s} n {n}");
                    assert_eq!(d.apply(s.wrapping_neg()), div_round(s.wrapping_neg(), n), "sum -{s} n {n}");
                }
            }
        }
        // the edges of the ranges: sums near 0 and near +-2^31, counts near powers of two and near u32::MAX
        let sums =
            [i32::MIN, i32::MIN + 1, i32::MIN + 2, -(1 << 30) - 1, -3, -2, -1, 0, 1, 2, 3, 1 << 30, i32::MAX - 1];
        let mut counts = std::vec![1u32, 2, 3, 5, 6, 7, 641, 6_700_417, u32::MAX, u32::MAX - 1, u32::MAX / 2];
        for b in 1..32 {
            counts.extend([(1u32 << b) - 1, 1 << b, (1u32 << b).wrapping_add(1), (3u32 << (b - 1)).max(1)]);
        }
        for &n in &counts {
            for &s in sums.iter().chain([i32::MAX].iter()) {
                check(s, n);
            }
            // sums at the rounding boundaries near the top of the range
            let (ni, h) = (n as i64, (n / 2) as i64);
            let top = i32::MAX as i64 / ni;
            for k in [top - 1, top, -top - 1, -top] {
                for r in -1..=1 {
                    let s = (k * ni + h + r).clamp(i32::MIN as i64, i32::MAX as i64) as i32;
                    check(s, n);
                }
            }
        }
        // random pairs over the whole ranges, and small counts with any sum (the head divides accumulators by an
        // agent's point count)
        let mut r = Rng(3);
        for _ in 0..1_000_000 {
            let s = r.next() as i32;
            check(s, (r.next() as u32) >> (r.next() % 32));
            check(s, 1 + (r.next() % 64) as u32);
        }
    }

    /// [`RoundDiv`] by hand and on a few values under Miri too.
    #[test]
    fn round_div_hand_cases() {
        for (s, n, want) in [(7, 2, 4), (-7, 2, -4), (5, 3, 2), (4, 3, 1), (-5, 3, -2), (0, 0, 0), (9, 0, 0)] {
            assert_eq!(RoundDiv::new(n).apply(s), want, "{s} / {n}");
            assert_eq!(div_round(s, n), want, "{s} / {n}");
        }
        assert_eq!(RoundDiv::new(1).apply(i32::MIN), i32::MIN);
        assert_eq!(RoundDiv::new(u32::MAX).apply(i32::MIN), -1); // 2^31 / (2^32 - 1) = 0.50000000012
        assert_eq!(RoundDiv::new(7).apply(i32::MAX), 306_783_378);
    }

    #[test]
    fn srdhm_hand_cases() {
        // 2 * a * b / 2^31 = a * b / 2^30
        assert_eq!(srdhm(1 << 30, 1 << 30), 1 << 29);
        assert_eq!(srdhm(1 << 30, 3), 2); // 2ab / 2^32 = 1.5 -> 2
                                          // -1.5: (-3 * 2^30 + 1 - 2^30) / 2^31 = (-2^32 + 1) / 2^31 = -1.99.. truncated toward zero -> -1
        assert_eq!(srdhm(-(1 << 30), 3), -1);
    }

    #[test]
    fn srdhm_ties_both_signs() {
        // a * b = 3 * 2^29 -> (3 * 2^29 + 2^30) / 2^31 = 5 * 2^29 / 2^31 = 1.25 -> 1; value 2ab/2^32 = 0.75 -> 1
        assert_eq!(srdhm(3, 1 << 29), 1);
        // exact tie: 2ab / 2^32 = 0.5 -> 1; negative tie -0.5: (-2^30 + 1 - 2^30) / 2^31 = -0.99.. -> 0
        assert_eq!(srdhm(1, 1 << 30), 1);
        assert_eq!(srdhm(-1, 1 << 30), 0);
        // 1.5 -> 2, -1.5 -> -1, -2.5 -> -2 (ties toward +inf)
        assert_eq!(srdhm(3, 1 << 30), 2);
        assert_eq!(srdhm(-3, 1 << 30), -1);
        assert_eq!(srdhm(-5, 1 << 30), -2);
        assert_eq!(srdhm(-7, 1 << 30), -3); // -3.5 is a tie: (-7 * 2^30 + 1 - 2^30) / 2^31 = -3.99.. -> -3
                                            // non-ties round to nearest: -1.75 -> -2, -1.25 -> -1
        assert_eq!(srdhm(-7, 1 << 29), -2);
        assert_eq!(srdhm(-5, 1 << 29), -1);
        // just below a tie: 0.4999... -> 0 for both signs
        assert_eq!(srdhm(1, (1 << 30) - 1), 0);
        assert_eq!(srdhm(-1, (1 << 30) - 1), 0);
    }

    #[test]
    fn srdhm_int32_min() {
        assert_eq!(srdhm(i32::MIN, i32::MIN), i32::MAX);
        // MIN * MAX: 2ab / 2^32 = -(2^31 - 1) exactly... -2^31 * (2^31-1) / 2^31 = -(2^31 - 1)
        assert_eq!(srdhm(i32::MIN, i32::MAX), -i32::MAX);
        assert_eq!(srdhm(i32::MAX, i32::MAX), i32::MAX - 1); // (2^31-1)^2 / 2^31 = 2^31 - 2 + 2^-31
        assert_eq!(srdhm(i32::MIN, 1 << 30), -(1 << 30));
        assert_eq!(srdhm(i32::MIN, 1), -1); // -2^31 / 2^31 = -1 exactly
        assert_eq!(srdhm(i32::MIN, -1), 1);
    }

    #[test]
    fn rdbpot_ties_and_range() {
        assert_eq!(rdbpot(5, 1), 3); // 2.5 -> 3
        assert_eq!(rdbpot(-5, 1), -3); // -2.5 -> -3
        assert_eq!(rdbpot(7, 2), 2); // 1.75 -> 2
        assert_eq!(rdbpot(-7, 2), -2);
        assert_eq!(rdbpot(6, 2), 2); // 1.5 -> 2
        assert_eq!(rdbpot(-6, 2), -2); // -1.5 -> -2
        assert_eq!(rdbpot(5, 2), 1); // 1.25 -> 1
        assert_eq!(rdbpot(-5, 2), -1);
        assert_eq!(rdbpot(123, 0), 123);
        // the full exponent range against an independent i64 rounding
        for e in 0..=31 {
            for x in [i32::MIN, i32::MIN + 1, -(1 << 30) - 1, -3, -1, 0, 1, 2, 3, 1 << 30, i32::MAX - 1, i32::MAX] {
                let d = 1i64 << e;
                let q = ((x as i64).abs() + d / 2) / d;
                let want = if x < 0 { -q } else { q };
                assert_eq!(rdbpot(x, e) as i64, want, "x {x} e {e}");
            }
        }
        assert_eq!(rdbpot(i32::MIN, 31), -1); // -1 exactly
        assert_eq!(rdbpot(i32::MAX, 31), 1); // 0.99999 -> 1
        assert_eq!(rdbpot(1 << 30, 31), 1); // tie 0.5 -> 1
        assert_eq!(rdbpot(-(1 << 30), 31), -1); // tie -0.5 -> -1
        assert_eq!(rdbpot(9, 40), rdbpot(9, 31)); // clamped
    }

    #[test]
    fn requantize_matches_single_rounding_where_exact() {
        // mult = 2^30 (0.5): the high-mul is exact for even x, so one rounding happens
        let m = 1 << 30;
        for shift in -31..=0 {
            for x in [-1_000_000i32, -4096, -2, 0, 2, 64, 4096, 1_000_000, i32::MAX - 1] {
                if x % 2 == 0 {
                    assert_eq!(requantize(x, m, shift) as i64, exact(x, m, shift), "x {x} shift {shift}");
                }
            }
        }
        // left shifts: x * 2^s * 0.5
        assert_eq!(requantize(3, m, 4), 24);
        assert_eq!(requantize(-3, m, 4), -24);
        // saturation of the left shift
        assert_eq!(requantize(i32::MAX, m, 1), i32::MAX / 2 + 1); // (2^31-1)*2 saturates to 2^31-1, * 0.5 -> 2^30
        assert_eq!(requantize(i32::MIN, m, 1), i32::MIN / 2);
    }

    #[test]
    fn requantize_double_rounding_documented() {
        // 0.75 * 2^-1 = 0.375 of x = 1: high-mul gives round(0.75) = 1, then 1/2 = 0.5 -> 1 (the single-rounding
        // result would be 0). This is TFLite's documented behaviour and the reason the golden values are
        // reproducible only with this exact rule.
        let m = 3 << 29; // 0.75
        assert_eq!(srdhm(1, m), 1);
        assert_eq!(requantize(1, m, -1), 1);
        // -0.75 -> -1 (not a tie), then -1 / 2 = -0.5 -> -1 (RoundingDivideByPOT: ties away from zero)
        assert_eq!(requantize(-1, m, -1), -1);
        // typical layer: acc 1000, factor 0.01 = mult * 2^(shift - 31)
        let (mult, shift) = quantize_multiplier(0.01);
        assert_eq!(requantize(1000, mult, shift), 10);
        assert_eq!(requantize(-1000, mult, shift), -10);
        assert_eq!(requantize(1050, mult, shift), 11); // 10.5 -> 11
        assert_eq!(requantize(-1050, mult, shift), -11);
        assert_eq!(requantize(i32::MIN, mult, shift), -21_474_836); // -2^31 * 0.01 = -21474836.48
        assert_eq!(requantize(i32::MAX, mult, shift), 21_474_836);
    }

    #[test]
    fn quantize_multiplier_cases() {
        assert_eq!(quantize_multiplier(0.5), (1 << 30, 0));
        assert_eq!(quantize_multiplier(1.0), (1 << 30, 1));
        assert_eq!(quantize_multiplier(0.25), (1 << 30, -1));
        assert_eq!(quantize_multiplier(0.75), (3 << 29, 0));
        // rounds up to 2^31: renormalised
        assert_eq!(quantize_multiplier(1.0 - 1e-12), (1 << 30, 1));
        assert_eq!(quantize_multiplier(0.0), (0, 0));
        assert_eq!(quantize_multiplier(-1.0), (0, 0));
        assert_eq!(quantize_multiplier(f64::NAN), (0, 0));
        assert_eq!(quantize_multiplier(1e-12), (0, 0)); // < 2^-32
        assert_eq!(quantize_multiplier(1e12), (i32::MAX, 31));
        let (m, s) = quantize_multiplier(0.01);
        let back = m as f64 * 2f64.powi(s - 31);
        assert!((back - 0.01).abs() < 1e-11, "{back}");
        assert!((1 << 30..=i32::MAX).contains(&m));
    }

    #[test]
    fn rounding_division() {
        assert_eq!(div_round(7, 2), 4); // 3.5 -> 4
        assert_eq!(div_round(-7, 2), -4); // -3.5 -> -4
        assert_eq!(div_round(5, 3), 2); // 1.67
        assert_eq!(div_round(-5, 3), -2);
        assert_eq!(div_round(4, 3), 1); // 1.33
        assert_eq!(div_round(-4, 3), -1);
        assert_eq!(div_round(9, 0), 0);
        assert_eq!(div_round(i32::MIN, 1), i32::MIN);
        assert_eq!(div_round(i32::MIN, 2), -(1 << 30));
        assert_eq!(div_round(-127 * 5, 5), -127);
    }

    #[test]
    fn float_quantization() {
        assert_eq!(ActFormat::A8.quantize(0.5, 1.0), 1); // tie away from zero
        assert_eq!(ActFormat::A8.quantize(-0.5, 1.0), -1);
        assert_eq!(ActFormat::A8.quantize(1.49, 1.0), 1);
        assert_eq!(ActFormat::A8.quantize(1000.0, 1.0), 127);
        assert_eq!(ActFormat::A8.quantize(-1000.0, 1.0), -128);
        assert_eq!(ActFormat::A8.quantize(f32::NAN, 1.0), 0);
        assert_eq!(ActFormat::A8.quantize(f32::INFINITY, 1.0), 127);
        assert_eq!(quantize_geo(1.0), 127);
        assert_eq!(quantize_geo(-1.0), -127);
        assert_eq!(quantize_geo(-2.0), -127);
        assert_eq!(quantize_geo(0.5), 64); // 63.5 -> 64
        assert_eq!(quantize_geo(-0.5), -64);
        assert_eq!(quantize_geo(f32::NAN), 0);
    }

    #[test]
    fn quantize_geo_is_clamped_roundf() {
        // the definition, with libm's `roundf` (a second implementation), over the values around every tie and
        // every clamp edge, the specials, and a sweep over the bit patterns (a longer stride under Miri)
        let reference = |v: f32| {
            let r = libm::roundf(v * GEO_ONE as f32);
            if r.is_nan() {
                0
            } else {
                r.clamp(-GEO_ONE as f32, GEO_ONE as f32) as i32
            }
        };
        let mut values = std::vec![0.0f32, -0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN, f32::MAX, f32::MIN];
        for k in -260i32..=260 {
            // x = k / 2 (the ties and the integers) and its neighbours, divided back by GEO_ONE
            let t = k as f32 / 2.0 / GEO_ONE as f32;
            let mut up = t;
            let mut down = t;
            for _ in 0..4 {
                up = f32::from_bits(if up >= 0.0 { up.to_bits() + 1 } else { up.to_bits() - 1 });
                down = f32::from_bits(if down > 0.0 { down.to_bits() - 1 } else { down.to_bits() + 1 });
                values.extend([up, down]);
            }
            values.push(t);
        }
        let stride: u32 = if cfg!(miri) { 4_194_301 } else { 4093 };
        values.extend((0..=u32::MAX / stride).map(|k| f32::from_bits(k.wrapping_mul(stride))));
        for v in values {
            assert_eq!(quantize_geo(v), reference(v), "quantize_geo({v:e})");
        }
    }
}
