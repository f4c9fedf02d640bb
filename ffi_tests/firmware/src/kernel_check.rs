//! The firmware's self-test of the int8 tile kernel: [`tpcn::kernels::Native`] (on this target: `Dsp` on
//! Cortex-M with the DSP extension, `Avx2`/`Sse2` on the x86-64 host, else `Portable`) against
//! [`tpcn::kernels::Portable`] on pseudo-random tiles, so that the kernel the target runs is checked on the target
//! itself (the core's unit test `int8_tile_kernels_are_exact` cannot run on bare metal). Shapes around the kernel's
//! chunk sizes: one row and several, odd and padded lengths, an offset first column, int8 and uint8 inputs, tiles
//! of [`TILE`] rows and of one row. Static buffers of a few KiB on the stack, no heap.

use tpcn::kernels::{padded, DType, Kernel, Matrix, Native, Portable, TileSpec, TILE};

/// `(rows, cols, k0)`: the weight shapes and first columns tested; the input lengths `cols - k0` are 8, 64, 64, 34,
/// 293 (three passes of the tile path) and 35: 0 to 3 columns past a multiple of 4.
const SHAPES: [(usize, usize, usize); 6] = [(1, 8, 0), (9, 64, 0), (5, 66, 2), (3, 39, 5), (2, 300, 7), (16, 35, 0)];
/// Room for the largest `rows * cols` of [`SHAPES`].
const WMAX: usize = 640;
/// Room for the largest padded input row of [`SHAPES`] plus the stride's slack.
const XROW: usize = 304 + 3;
/// Room for the most output rows of [`SHAPES`].
const RMAX: usize = 16;

/// A tile on which `Native` and `Portable` differ: the shape, `kp`, input kind, rows per tile.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelMismatch {
    /// Output rows of the weight matrix.
    pub rows: usize,
    /// Columns of the weight matrix.
    pub cols: usize,
    /// Columns multiplied.
    pub kp: usize,
    /// uint8 inputs (else int8).
    pub unsigned: bool,
    /// Input rows per tile product (`TILE` or 1).
    pub n: usize,
}

/// xorshift64: the test's pseudo-random bytes (the unit test's generator).
struct Rng(u64);

impl Rng {
    fn byte(&mut self) -> u8 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0 as u8
    }
}

/// Runs every tile of the test; the number of tile products compared (each kernel's `TILE`-row product and its
/// `TILE` one-row products), or the first mismatch.
pub fn kernel_check() -> Result<usize, KernelMismatch> {
    let mut rng = Rng(0x2545_f491_4f6c_dd1d);
    let mut tiles = 0;
    for (rows, cols, k0) in SHAPES {
        let mut wbuf = [0u8; WMAX];
        let w = wbuf.get_mut(..rows * cols).unwrap_or(&mut []);
        w.iter_mut().for_each(|b| *b = rng.byte());
        let Some(m) = Matrix::new(DType::I8, rows, cols, w) else { continue };
        let k = cols - k0;
        for (kp, unsigned) in [(k, false), (padded(k), false), (k, true), (padded(k), true)] {
            let stride = kp + 3;
            let mut x = [0i16; TILE * XROW];
            for p in 0..TILE {
                if let Some(row) = x.get_mut(p * stride..p * stride + k) {
                    for v in row {
                        let b = rng.byte();
                        *v = if unsigned { i16::from(b) } else { i16::from(b as i8) };
                    }
                }
            }
            let spec = TileSpec { w: &m, k0, kp, rows, xstride: stride, astride: rows };
            let mismatch = |n| KernelMismatch { rows, cols, kp, unsigned, n };
            let (mut a, mut b) = ([7i32; TILE * RMAX], [7i32; TILE * RMAX]);
            Native.tile_i8::<TILE>(&spec, &x, &mut a);
            Portable.tile_i8::<TILE>(&spec, &x, &mut b);
            if a != b {
                return Err(mismatch(TILE));
            }
            let (mut a, mut b) = ([7i32; TILE * RMAX], [7i32; TILE * RMAX]);
            for p in 0..TILE {
                let (Some(xp), Some(ap), Some(bp)) =
                    (x.get(p * stride..), a.get_mut(p * rows..), b.get_mut(p * rows..))
                else {
                    continue;
                };
                Native.tile_i8::<1>(&spec, xp, ap);
                Portable.tile_i8::<1>(&spec, xp, bp);
            }
            if a != b {
                return Err(mismatch(1));
            }
            tiles += 1 + TILE;
        }
    }
    Ok(2 * tiles)
}

#[cfg(test)]
mod tests {
    #[test]
    fn kernel_check_passes_on_the_host() {
        assert_eq!(super::kernel_check(), Ok(2 * 6 * 4 * (1 + super::TILE)));
    }
}
