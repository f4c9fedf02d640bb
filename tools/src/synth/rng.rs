//! The generator's random source: ChaCha8 (platform independent) with the few distributions it needs, written out
//! so that they use only IEEE arithmetic and `libm` (no platform `ln`/`exp`, no version-dependent samplers).

use rand::{Rng as _, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random source of one scene.
pub struct Rng(ChaCha8Rng);

impl Rng {
    /// The stream of scene `index` under `seed`: key from the seed, ChaCha stream number = scene index, so scene `i`
    /// depends on `(seed, i)` only.
    pub fn for_scene(seed: u64, index: u64) -> Rng {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(index);
        Rng(r)
    }

    /// Uniform in `[0, 1)` (53 random bits).
    pub fn unit(&mut self) -> f64 {
        self.0.gen::<f64>()
    }

    /// Uniform in `[a, b)` (`a` when `b <= a`).
    pub fn uni(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Uniform integer in `lo..=hi` (`lo` when `hi <= lo`).
    pub fn int(&mut self, lo: usize, hi: usize) -> usize {
        if hi <= lo {
            lo
        } else {
            lo + (self.0.next_u64() % (hi - lo + 1) as u64) as usize
        }
    }

    /// Index drawn with probability proportional to `w` (non-negative weights; 0 for an all-zero list).
    pub fn weighted(&mut self, w: &[f64]) -> usize {
        let total: f64 = w.iter().sum();
        if w.is_empty() || total <= 0.0 {
            return 0;
        }
        let mut x = self.unit() * total;
        for (i, &wi) in w.iter().enumerate() {
            if x < wi {
                return i;
            }
            x -= wi;
        }
        w.len() - 1
    }

    /// Standard normal (Box-Muller with `libm`).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.unit(); // (0, 1]
        let u2 = self.unit();
        (-2.0 * libm::log(u1)).sqrt() * libm::cos(2.0 * core::f64::consts::PI * u2)
    }

    /// Exponential with the given mean.
    pub fn exp(&mut self, mean: f64) -> f64 {
        -mean * libm::log(1.0 - self.unit())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_of_the_draws() {
        let mut r = Rng::for_scene(9, 0);
        let n = 40_000;
        let (mut s1, mut s2, mut e1) = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let z = r.normal();
            s1 += z;
            s2 += z * z;
            e1 += r.exp(2.5);
        }
        let (mean, var) = (s1 / n as f64, s2 / n as f64 - (s1 / n as f64).powi(2));
        // Standard errors: 0.005 (mean), 0.007 (variance), 0.0125 (exponential mean).
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.04, "normal mean {mean} var {var}");
        assert!((e1 / n as f64 - 2.5).abs() < 0.06, "exp mean {}", e1 / n as f64);
        let mut hits = [0usize; 3];
        for _ in 0..30_000 {
            hits[r.weighted(&[1.0, 0.0, 3.0])] += 1;
            let k = r.int(2, 4);
            assert!((2..=4).contains(&k));
        }
        assert_eq!(hits[1], 0);
        assert!((hits[2] as f64 / 30_000.0 - 0.75).abs() < 0.02, "{hits:?}");
        assert_eq!(r.int(5, 5), 5);
        assert_eq!(r.weighted(&[]), 0);
    }

    #[test]
    fn streams_differ_by_scene_and_seed_and_repeat() {
        let draw = |seed, i| {
            let mut r = Rng::for_scene(seed, i);
            (0..4).map(|_| r.unit()).collect::<Vec<_>>()
        };
        assert_eq!(draw(1, 3), draw(1, 3));
        assert_ne!(draw(1, 3), draw(1, 4));
        assert_ne!(draw(1, 3), draw(2, 3));
    }
}
