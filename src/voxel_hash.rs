//! Fixed-capacity open-addressing hash table from a 2-D integer cell `(x, y)` to a dense slot `0..len`.
//!
//! Used for voxels (MODEL.md 3.2) and for the ball-query grid. `N` entries at most, `2N` probe slots (load factor
//! at most 1/2), linear probing. Slots are numbered in order of first insertion.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use core::fmt;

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
