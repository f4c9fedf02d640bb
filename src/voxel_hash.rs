//! Fixed-capacity open-addressing hash table from a 2-D integer cell `(x, y)` to a dense slot `0..len`.
//!
//! Used for voxels (MODEL.md 3.2; [`voxel_of`] gives a position's voxel, [`CONV_OFFSETS`] its conv neighbours)
//! and for the ball-query grid. `N` entries at most, `2N` probe slots (load factor at most 1/2), linear probing.
//! Slots are numbered in order of first insertion.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use core::fmt;

/// The voxel of a position and its in-voxel offset embedding `e` (MODEL.md 3.2).
#[inline]
pub fn voxel_of(p: [f32; 2], s: f32) -> ([i32; 2], [f32; 2]) {
    let q = [p[0] / s, p[1] / s];
    let fl = [floor(q[0]), floor(q[1])];
    ([fl[0] as i32, fl[1] as i32], [2.0 * (q[0] - fl[0]) - 1.0, 2.0 * (q[1] - fl[1]) - 1.0])
}

/// `floor(x)`, bit for bit `libm::floorf(x)` (signed zeros, infinities and NaN included), without its
/// software path: the truncating conversion to `i32` and back where `|x| < 2^31` (where every float is an
/// integer from `2^23` on, and `t - 1` is exact below it), `x` itself elsewhere (integers, infinities, NaN).
/// Every point's voxel and ball-query cell goes through it (a few instructions instead of `floorf`'s
/// exponent-dependent masking, which was 3.5 % of the int8 forecast's time on x86-64).
#[inline(always)]
pub fn floor(x: f32) -> f32 {
    if libm::fabsf(x) < 2_147_483_648.0 {
        let t = x as i32 as f32;
        if t > x {
            t - 1.0
        } else {
            // `t` is `x` (an integer) or the integer part of a positive `x`: `x`'s sign is `t`'s, except for `-0.0`
            libm::copysignf(t, x)
        }
    } else {
        x
    }
}

/// Offsets `o_k = (dx, dy)` of the submanifold conv, `k = (dy + 1) * 3 + (dx + 1)`.
pub const CONV_OFFSETS: [[i32; 2]; 9] = [[-1, -1], [0, -1], [1, -1], [-1, 0], [0, 0], [1, 0], [-1, 1], [0, 1], [1, 1]];

/// Probe slot value of an empty slot; an occupied slot holds entry index + 1 (so that a new table is all zeros
/// and a `static` of it lives in `.bss`).
const EMPTY: u32 = 0;

/// The table holds `capacity` entries already and a new key arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TableFull {
    /// The table's capacity (entries).
    pub capacity: usize,
}

impl fmt::Display for TableFull {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "hash table full ({} entries)", self.capacity)
    }
}

/// Cell -> slot table of capacity `N` entries.
#[derive(Clone, Debug)]
pub struct CellTable<const N: usize> {
    /// Probe slots, two per bucket: entry index + 1, or `EMPTY`.
    slots: [[u32; 2]; N],
    /// Key of each entry.
    keys: [[i32; 2]; N],
    len: usize,
}

impl<const N: usize> Default for CellTable<N> {
    fn default() -> Self {
        Self::new()
    }
}

#[inline]
fn hash(k: [i32; 2]) -> u32 {
    let a = (k[0] as u32).wrapping_mul(0x9E37_79B1);
    let b = (k[1] as u32).wrapping_mul(0x85EB_CA77);
    let mut h = a ^ b.rotate_left(16);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^ (h >> 13)
}

impl<const N: usize> CellTable<N> {
    /// Capacity in entries.
    pub const CAPACITY: usize = N;

    /// An empty table (`const`: usable for a `static`).
    pub const fn new() -> Self {
        CellTable { slots: [[EMPTY; 2]; N], keys: [[0; 2]; N], len: 0 }
    }

    /// Removes every entry.
    pub fn clear(&mut self) {
        for s in self.slots.iter_mut() {
            *s = [EMPTY; 2];
        }
        self.len = 0;
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True if empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    #[inline]
    fn start(k: [i32; 2]) -> usize {
        ((hash(k) as u64 * (2 * N) as u64) >> 32) as usize
    }

    #[inline]
    fn slot(&self, s: usize) -> u32 {
        self.slots.get(s / 2).and_then(|b| b.get(s % 2)).copied().unwrap_or(EMPTY)
    }

    /// The slot of `key`, inserting it if new.
    pub fn insert(&mut self, key: [i32; 2]) -> Result<u32, TableFull> {
        let n2 = 2 * N;
        let mut s = Self::start(key);
        for _ in 0..n2 {
            let e = self.slot(s);
            if e == EMPTY {
                if self.len >= N {
                    return Err(TableFull { capacity: N });
                }
                let idx = self.len as u32;
                if let Some(k) = self.keys.get_mut(self.len) {
                    *k = key;
                }
                if let Some(v) = self.slots.get_mut(s / 2).and_then(|b| b.get_mut(s % 2)) {
                    *v = idx + 1;
                }
                self.len += 1;
                return Ok(idx);
            }
            if self.keys.get((e as usize).wrapping_sub(1)) == Some(&key) {
                return Ok(e.wrapping_sub(1));
            }
            s += 1;
            if s == n2 {
                s = 0;
            }
        }
        Err(TableFull { capacity: N })
    }

    /// The slot of `key`, if present.
    #[inline]
    pub fn get(&self, key: [i32; 2]) -> Option<u32> {
        let n2 = 2 * N;
        let mut s = Self::start(key);
        for _ in 0..n2 {
            let e = self.slot(s);
            if e == EMPTY {
                return None;
            }
            if self.keys.get((e as usize).wrapping_sub(1)) == Some(&key) {
                return Some(e.wrapping_sub(1));
            }
            s += 1;
            if s == n2 {
                s = 0;
            }
        }
        None
    }

    /// The key of slot `e`.
    pub fn key(&self, e: u32) -> Option<[i32; 2]> {
        if (e as usize) < self.len {
            self.keys.get(e as usize).copied()
        } else {
            None
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn floor_is_libm_floorf_bit_for_bit() {
        let special = [
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1.5,
            -1.5,
            2.5,
            -2.5,
            1e-30,
            -1e-30,
            f32::MIN_POSITIVE,
            -f32::MIN_POSITIVE,
            8_388_607.5,
            -8_388_607.5,
            8_388_608.0,
            16_777_217.0,
            -16_777_217.0,
            2_147_483_520.0,
            -2_147_483_520.0,
            2_147_483_648.0,
            -2_147_483_648.0,
            4e9,
            -4e9,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        // and a sweep over the bit patterns (every exponent, both signs, a prime stride through the mantissas;
        // a longer stride under Miri, which interprets each one)
        let stride: u32 = if cfg!(miri) { 4_194_301 } else { 4093 };
        let sweep = (0..=u32::MAX / stride).map(|k| f32::from_bits(k.wrapping_mul(stride)));
        for x in special.into_iter().chain(sweep) {
            let (a, b) = (floor(x), libm::floorf(x));
            assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()), "floor({x:e}) = {a:e}, floorf {b:e}");
        }
    }

    #[test]
    fn voxel_floor_for_negatives() {
        // x / s = -0.5 -> voxel -1, offset 2 * 0.5 - 1 = 0; y / s = 1.5 -> voxel 1, offset 0
        assert_eq!(voxel_of([-0.1, 0.3], 0.2), ([-1, 1], [0.0, 0.0]));
        // exactly on a boundary: -1 -> voxel -1 offset -1; 0 -> voxel 0 offset -1 (offsets are in [-1, 1))
        assert_eq!(voxel_of([-0.25, 0.0], 0.25), ([-1, 0], [-1.0, -1.0]));
        // -0.01 / 0.2 = -0.05 -> voxel -1, offset 2 * 0.95 - 1 = 0.9 (f32)
        let (v, e) = voxel_of([-0.01, 47.99], 0.2);
        assert_eq!(v, [-1, 239]);
        let q = -0.01f32 / 0.2;
        assert_eq!(e[0], 2.0 * (q - (-1.0)) - 1.0);
        assert!((e[0] - 0.9).abs() < 1e-6 && (e[1] - 0.9).abs() < 1e-3);
    }

    #[test]
    fn conv_offset_order() {
        for (k, o) in CONV_OFFSETS.iter().enumerate() {
            assert_eq!(k as i32, (o[1] + 1) * 3 + (o[0] + 1), "k = {k}");
        }
        assert_eq!(CONV_OFFSETS[4], [0, 0]);
        assert_eq!(CONV_OFFSETS[1], [0, -1]);
        assert_eq!(CONV_OFFSETS[3], [-1, 0]);
    }

    #[test]
    fn insert_get_full() {
        let mut t: CellTable<4> = CellTable::new();
        assert_eq!(t.insert([0, 0]), Ok(0));
        assert_eq!(t.insert([-1, 5]), Ok(1));
        assert_eq!(t.insert([0, 0]), Ok(0));
        assert_eq!(t.insert([i32::MIN, i32::MAX]), Ok(2));
        assert_eq!(t.insert([3, -3]), Ok(3));
        assert_eq!(t.insert([9, 9]), Err(TableFull { capacity: 4 }));
        // existing keys still found when full
        assert_eq!(t.insert([-1, 5]), Ok(1));
        assert_eq!(t.get([i32::MIN, i32::MAX]), Some(2));
        assert_eq!(t.get([9, 9]), None);
        assert_eq!(t.key(1), Some([-1, 5]));
        assert_eq!(t.key(4), None);
        t.clear();
        assert_eq!(t.get([0, 0]), None);
        assert_eq!(t.insert([3, -3]), Ok(0));
    }

    #[test]
    fn many_keys_distinct_slots() {
        let mut t: CellTable<1000> = CellTable::new();
        let mut n = 0;
        for x in -10..10 {
            for y in -25..25 {
                assert_eq!(t.insert([x, y]), Ok(n));
                n += 1;
            }
        }
        for x in -10..10 {
            for y in -25..25 {
                assert_eq!(t.get([x, y]), Some(((x + 10) * 50 + y + 25) as u32));
            }
        }
        assert_eq!(t.insert([100, 100]), Err(TableFull { capacity: 1000 }));
    }
}
