//! MODEL.md 3.1 ball query: every point's neighbours within `r`, nearest first by the key `(d2, x, y, j)`, at most
//! `nsample`. Candidates come from a grid of square cells slightly larger than `r` (hashed, [`CellTable`]): a pair
//! within `r` is never more than one cell apart, so the 3x3 cells around a point hold all its candidates; the exact
//! f32 test `d2 <= r*r` decides. No quadratic search.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::voxel_hash::{floor, CellTable, TableFull};

/// Grid cells are `r * CELL_MARGIN` wide, so that f32 rounding never puts a pair within `r` two cells apart.
pub const CELL_MARGIN: f32 = 1.01;

/// One kept neighbour.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neighbour {
    /// Squared distance (f32, `ex*ex + ey*ey`).
    pub d2: f32,
    /// Offset `P[j] - P[i]`.
    pub e: [f32; 2],
    /// Index of the neighbour point.
    pub j: u32,
    /// Neighbour position (tie keys).
    p: [f32; 2],
}

/// The nearest `ns <= NS` neighbours of a point, sorted by `(d2, x, y, j)`.
#[derive(Clone, Debug)]
pub struct Neighbours<const NS: usize> {
    items: [Neighbour; NS],
    len: usize,
}

impl<const NS: usize> Default for Neighbours<NS> {
    fn default() -> Self {
        Self::new()
    }
}

#[inline]
fn less(a: &Neighbour, b: &Neighbour) -> bool {
    if a.d2 != b.d2 {
        return a.d2 < b.d2;
    }
    if a.p[0] != b.p[0] {
        return a.p[0] < b.p[0];
    }
    if a.p[1] != b.p[1] {
        return a.p[1] < b.p[1];
    }
    a.j < b.j
}

impl<const NS: usize> Neighbours<NS> {
    /// Empty list.
    pub const fn new() -> Self {
        Neighbours { items: [Neighbour { d2: 0.0, e: [0.0; 2], j: 0, p: [0.0; 2] }; NS], len: 0 }
    }
    /// The kept neighbours, nearest first.
    pub fn as_slice(&self) -> &[Neighbour] {
        self.items.get(..self.len).unwrap_or(&[])
    }
    fn clear(&mut self) {
        self.len = 0;
    }
    /// Inserts `c` keeping the `ns` smallest.
    #[inline]
    fn offer(&mut self, c: Neighbour, ns: usize) {
        let ns = ns.min(NS);
        if self.len == ns {
            match self.items.get(ns.wrapping_sub(1)) {
                Some(last) if less(&c, last) => self.len -= 1,
                _ => return,
            }
        }
        // shift larger items right by one
        let mut k = self.len;
        while k > 0 {
            let Some(prev) = self.items.get(k - 1).copied() else { break };
            if !less(&c, &prev) {
                break;
            }
            if let Some(s) = self.items.get_mut(k) {
                *s = prev;
            }
            k -= 1;
        }
        if let Some(s) = self.items.get_mut(k) {
            *s = c;
            self.len += 1;
        }
    }
}

/// The grid over the points of one block.
#[derive(Clone, Debug)]
pub struct Grid<const P: usize> {
    table: CellTable<P>,
    cell_of: [u32; P],
    start: [u32; P],
    fill: [u32; P],
    sorted: [u32; P],
    inv_cell: f32,
    r: f32,
    r2: f32,
}

impl<const P: usize> Default for Grid<P> {
    fn default() -> Self {
        Self::new()
    }
}

#[inline]
fn cell(p: [f32; 2], inv: f32) -> [i32; 2] {
    [floor(p[0] * inv) as i32, floor(p[1] * inv) as i32]
}

impl<const P: usize> Grid<P> {
    /// An empty grid (`const`).
    pub const fn new() -> Self {
        Grid {
            table: CellTable::new(),
            cell_of: [0; P],
            start: [0; P],
            fill: [0; P],
            sorted: [0; P],
            inv_cell: 0.0,
            r: 0.0,
            r2: 0.0,
        }
    }

    /// Bins `pos` (at most `P` points) into cells for radius `r` (> 0, finite).
    pub fn build(&mut self, pos: &[[f32; 2]], r: f32) -> Result<(), TableFull> {
        self.r = r;
        self.r2 = r * r;
        self.inv_cell = 1.0 / (r * CELL_MARGIN);
        self.table.clear();
        let pos = pos.get(..P).unwrap_or(pos);
        for (c, p) in self.cell_of.iter_mut().zip(pos) {
            *c = self.table.insert(cell(*p, self.inv_cell))?;
        }
        let cells = self.table.len();
        for v in self.fill.iter_mut().take(cells) {
            *v = 0;
        }
        for &c in self.cell_of.iter().take(pos.len()) {
            if let Some(v) = self.fill.get_mut(c as usize) {
                *v += 1;
            }
        }
        let mut acc = 0u32;
        for (s, f) in self.start.iter_mut().zip(self.fill.iter_mut()).take(cells) {
            *s = acc;
            acc += *f;
            *f = *s;
        }
        for (i, &c) in self.cell_of.iter().enumerate().take(pos.len()) {
            if let Some(f) = self.fill.get_mut(c as usize) {
                if let Some(d) = self.sorted.get_mut(*f as usize) {
                    *d = i as u32;
                }
                *f += 1;
            }
        }
        self.group_by_row(pos.len());
        Ok(())
    }

    /// Reorders `sorted` by cell row (the cell's `y`, ascending), stably: a least-significant-digit radix sort on
    /// the row's 4 bytes (`fill` is the scratch, `start` holds the keys; a pass whose byte is the same for every
    /// point is skipped), so the points of a cell stay contiguous and in index order, and the cells of a row in
    /// the order of their first point. Then each cell's range (`start`, `fill`) is read off again. `O(points)`,
    /// no comparison sort.
    fn group_by_row(&mut self, n: usize) {
        let n = n.min(P);
        // each point's radix key (its row, sign bit flipped so that the unsigned order is the signed one), once; in
        // `start`, which is read off again below
        for j in 0..n {
            let key = self.row(j) as u32 ^ 0x8000_0000;
            if let Some(s) = self.start.get_mut(j) {
                *s = key;
            }
        }
        let mut in_sorted = true;
        for byte in 0..4 {
            let shift = 8 * byte;
            let (src, dst) = if in_sorted { (&self.sorted, &mut self.fill) } else { (&self.fill, &mut self.sorted) };
            let digit = |j: u32| self.start.get(j as usize).map_or(0, |&k| (k >> shift) as usize & 0xff);
            let mut count = [0u32; 256];
            for &j in src.iter().take(n) {
                if let Some(c) = count.get_mut(digit(j)) {
                    *c += 1;
                }
            }
            if count.iter().any(|&c| c as usize == n) {
                continue; // every point has this byte: the pass would not move anything
            }
            let mut acc = 0u32;
            for c in count.iter_mut() {
                let k = *c;
                *c = acc;
                acc += k;
            }
            for &j in src.iter().take(n) {
                if let Some(c) = count.get_mut(digit(j)) {
                    if let Some(d) = dst.get_mut(*c as usize) {
                        *d = j;
                    }
                    *c += 1;
                }
            }
            in_sorted = !in_sorted;
        }
        if !in_sorted {
            let (s, f) = (&mut self.sorted, &self.fill);
            for (d, &v) in s.iter_mut().zip(f.iter()).take(n) {
                *d = v;
            }
        }
        let mut prev = usize::MAX;
        for (q, &j) in self.sorted.iter().enumerate().take(n) {
            let c = self.cell_of.get(j as usize).copied().unwrap_or(0) as usize;
            if c != prev {
                prev = c;
                if let Some(s) = self.start.get_mut(c) {
                    *s = q as u32;
                }
            }
            if let Some(f) = self.fill.get_mut(c) {
                *f = q as u32 + 1;
            }
        }
    }

    /// Every point of the last successful [`Grid::build`] of `n` points (`n` = the length of the `pos` it was
    /// given, at most `P`) once, grouped by cell row (rows by ascending `y`; within a row the cells in the order of
    /// their first point, the points of a cell in index order): a traversal in this order sweeps the plane row by
    /// row, so that the neighbours of the points of row `y` all lie in rows `y - 1 ..= y + 1`, whatever their
    /// indices. (The grid does not store `n`, so that its size stays that of its arrays.)
    pub fn order(&self, n: usize) -> &[u32] {
        self.sorted.get(..n.min(P)).unwrap_or(&[])
    }

    /// The cell row (`y` of its cell) of point `i` of the last build (0 for an unknown point).
    pub fn row(&self, i: usize) -> i32 {
        self.cell_of.get(i).and_then(|&c| self.table.key(c)).map_or(0, |k| k[1])
    }

    /// The neighbours of point `i` (at most `ns`), into `out`.
    pub fn query<const NS: usize>(&self, pos: &[[f32; 2]], i: usize, ns: usize, out: &mut Neighbours<NS>) {
        out.clear();
        let Some(&pi) = pos.get(i) else { return };
        let c = self.cell_of.get(i).and_then(|&e| self.table.key(e)).unwrap_or(cell(pi, self.inv_cell));
        for dy in -1..=1 {
            for dx in -1..=1 {
                let Some(e) = self.table.get([c[0].wrapping_add(dx), c[1].wrapping_add(dy)]) else { continue };
                let (a, b) = match (self.start.get(e as usize), self.fill.get(e as usize)) {
                    (Some(&a), Some(&b)) => (a as usize, b as usize),
                    _ => continue,
                };
                for &j in self.sorted.get(a..b).unwrap_or(&[]) {
                    let Some(&pj) = pos.get(j as usize) else { continue };
                    let ex = pj[0] - pi[0];
                    let ey = pj[1] - pi[1];
                    let d2 = ex * ex + ey * ey;
                    if d2 <= self.r2 {
                        out.offer(Neighbour { d2, e: [ex, ey], j, p: pj }, ns);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    fn brute(pos: &[[f32; 2]], i: usize, r: f32, ns: usize) -> std::vec::Vec<u32> {
        let r2 = r * r;
        let mut c: std::vec::Vec<(f32, f32, f32, u32)> = std::vec::Vec::new();
        for (j, p) in pos.iter().enumerate() {
            let ex = p[0] - pos[i][0];
            let ey = p[1] - pos[i][1];
            let d2 = ex * ex + ey * ey;
            if d2 <= r2 {
                c.push((d2, p[0], p[1], j as u32));
            }
        }
        c.sort_by(|a, b| a.partial_cmp(b).unwrap());
        c.iter().take(ns).map(|x| x.3).collect()
    }

    #[test]
    fn selection_ties_and_cut() {
        // around point 0 at the origin: two points at distance 1 (tie broken by x: (-1,0) before (1,0)),
        // two coincident points at (0, 0.5) (tie broken by index), one at exactly r = 1.5 (inclusive), one beyond
        let pos = [[0.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 0.5], [0.0, 0.5], [0.0, 1.5], [0.0, 1.5001], [0.0, -1.0]];
        let mut g: Grid<8> = Grid::new();
        g.build(&pos, 1.5).unwrap();
        let mut nb: Neighbours<16> = Neighbours::new();
        g.query(&pos, 0, 16, &mut nb);
        let js: std::vec::Vec<u32> = nb.as_slice().iter().map(|n| n.j).collect();
        // d2: 0 (self), 0.25 (3, 4), 1 ((-1,0)=2, (0,-1)=7, (1,0)=1: x -1 < 0 < 1), 2.25 (5)
        assert_eq!(js, [0, 3, 4, 2, 7, 1, 5]);
        g.query(&pos, 0, 4, &mut nb);
        let js: std::vec::Vec<u32> = nb.as_slice().iter().map(|n| n.j).collect();
        assert_eq!(js, [0, 3, 4, 2]);
        assert_eq!(nb.as_slice()[1].e, [0.0, 0.5]);
    }

    #[test]
    fn order_is_a_permutation_grouped_by_cell() {
        // cells of side r * CELL_MARGIN: points 0, 2, 4 share a cell far from 1 and 3's
        let far = 10.0 * CELL_MARGIN;
        let pos = [[0.1, 0.1], [far, far], [0.2, 0.1], [far + 0.1, far], [0.1, 0.2], [-far, 0.0]];
        let mut g: Grid<8> = Grid::new();
        g.build(&pos, 1.0).unwrap();
        // rows ascending (5 and 0, 2, 4 in row 0; 1, 3 in row 10); within a row the cells in the order of their first
        // point, the points of a cell in index order
        assert_eq!(g.order(6), [0, 2, 4, 5, 1, 3]);
        assert_eq!((g.row(0), g.row(1), g.row(5), g.row(99)), (0, 10, 0, 0));
        g.build(&pos[..2], 1.0).unwrap();
        assert_eq!(g.order(2), [0, 1]);
        // a grid bins at most P points: the rest are not in its order either
        let mut small: Grid<2> = Grid::new();
        small.build(&pos, 1.0).unwrap();
        assert_eq!(small.order(6), [0, 1]);
    }

    #[test]
    #[cfg_attr(miri, ignore)] // thousands of brute-force queries: over 150 s under Miri (docs/RELIABILITY.md)
    fn matches_brute_force() {
        // deterministic pseudo-random cloud with duplicates and negative coordinates
        let mut s = 12345u32;
        let mut pos = [[0.0f32; 2]; 300];
        for (k, p) in pos.iter_mut().enumerate() {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let x = (s >> 8) as f32 / (1u32 << 24) as f32 * 6.0 - 3.0;
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let y = (s >> 8) as f32 / (1u32 << 24) as f32 * 6.0 - 3.0;
            *p = if k % 17 == 5 { [0.4, -0.4] } else { [(x * 10.0).round() / 10.0, y] };
        }
        let mut g: Grid<300> = Grid::new();
        for (r, ns) in [(0.2f32, 16usize), (0.5, 5), (1.6, 32)] {
            g.build(&pos, r).unwrap();
            let mut nb: Neighbours<32> = Neighbours::new();
            for i in 0..pos.len() {
                g.query(&pos, i, ns, &mut nb);
                let js: std::vec::Vec<u32> = nb.as_slice().iter().map(|n| n.j).collect();
                assert_eq!(js, brute(&pos, i, r, ns), "point {i} r {r}");
            }
        }
    }
}
