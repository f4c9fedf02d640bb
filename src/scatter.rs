//! Group reductions of MODEL.md 3.2-3.4: mean over voxels (scatter by slot), mean and max over contiguous runs
//! (instance-time keys and instances are contiguous in canonical point order: frames strictly increase within an
//! instance, so `floor(kt / t)` never decreases along it). Sums run in point order; a mean is the sum divided by
//! the count.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

/// `out[g][..c] = mean of rows[i][..c]` over the points with `slot[i] == g`, for `g < groups`; `count[g]` receives
/// the group sizes. Every group must be non-empty (true for voxels built from the same points).
pub fn scatter_mean<const W: usize>(
    rows: &[[f32; W]],
    slot: &[u32],
    c: usize,
    groups: usize,
    out: &mut [[f32; W]],
    count: &mut [u32],
) {
    for (o, n) in out.iter_mut().zip(count.iter_mut()).take(groups) {
        for v in o.iter_mut().take(c) {
            *v = 0.0;
        }
        *n = 0;
    }
    for (row, &g) in rows.iter().zip(slot) {
        if let (Some(o), Some(n)) = (out.get_mut(g as usize), count.get_mut(g as usize)) {
            for (d, s) in o.iter_mut().zip(row).take(c) {
                *d += *s;
            }
            *n += 1;
        }
    }
    for (o, &n) in out.iter_mut().zip(count.iter()).take(groups) {
        let d = n.max(1) as f32;
        for v in o.iter_mut().take(c) {
            *v /= d;
        }
    }
}

/// `out[..c] = mean of rows[k][off..off + c]` over all rows given.
pub fn run_mean<const W: usize>(rows: &[[f32; W]], off: usize, c: usize, out: &mut [f32]) {
    for v in out.iter_mut().take(c) {
        *v = 0.0;
    }
    for row in rows {
        for (d, s) in out.iter_mut().zip(row.iter().skip(off)).take(c) {
            *d += *s;
        }
    }
    let d = rows.len().max(1) as f32;
    for v in out.iter_mut().take(c) {
        *v /= d;
    }
}

/// `out[..c] = elementwise max of rows[k][..c]` over all rows given (at least one).
pub fn run_max<const W: usize>(rows: &[[f32; W]], c: usize, out: &mut [f32]) {
    let Some((first, rest)) = rows.split_first() else { return };
    for (d, s) in out.iter_mut().zip(first).take(c) {
        *d = *s;
    }
    for row in rest {
        for (d, s) in out.iter_mut().zip(row).take(c) {
            *d = d.max(*s);
        }
    }
}

/// `dst[k] = src[k]` for the common length.
#[inline]
pub fn copy(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
    }
}

/// Calls `f(start, end)` for each maximal run of equal `key(i)` over `0..n`.
#[cfg_attr(target_arch = "x86_64", inline(always))]
pub fn for_each_run(n: usize, key: impl Fn(usize) -> u64, mut f: impl FnMut(usize, usize)) {
    let mut a = 0;
    while a < n {
        let k = key(a);
        let mut b = a + 1;
        while b < n && key(b) == k {
            b += 1;
        }
        f(a, b);
        a = b;
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn scatter_mean_by_slot() {
        let rows = [[1.0, 10.0, 99.0], [3.0, 20.0, 99.0], [5.0, -4.0, 99.0]];
        let mut out = [[7.0; 3]; 2];
        let mut count = [0; 2];
        scatter_mean(&rows, &[1, 0, 1], 2, 2, &mut out, &mut count);
        assert_eq!(out, [[3.0, 20.0, 7.0], [3.0, 3.0, 7.0]]);
        assert_eq!(count, [1, 2]);
    }

    #[test]
    fn runs_mean_max() {
        let rows = [[1.0, -2.0, 0.5], [3.0, -6.0, 0.25]];
        let mut out = [0.0; 2];
        run_mean(&rows, 1, 2, &mut out);
        assert_eq!(out, [-4.0, 0.375]);
        run_max(&rows, 2, &mut out);
        assert_eq!(out, [3.0, -2.0]);
        let keys = [4u64, 4, 1, 1, 1, 4];
        let mut runs = std::vec::Vec::new();
        for_each_run(keys.len(), |i| keys[i], |a, b| runs.push((a, b)));
        assert_eq!(runs, [(0, 2), (2, 5), (5, 6)]);
    }
}
