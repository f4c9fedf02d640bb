//! `eval --jitter MM`: how far a forecast moves when every observed input coordinate moves by a tiny amount
//! (issue 19, docs/EVAL.md "Stability").
//!
//! Each draw moves the x and the y of every observed point of every instance (target, agents, lanes; world metres)
//! by independent uniform noise in `[-MM, +MM]` millimetres, forecasts the scene again with the same forecaster and
//! compares the target's ranked mode endpoints with the unperturbed forecast:
//! - top move: the distance between the old and the new top-ranked mode's endpoint;
//! - set move: the symmetric Hausdorff distance between the old and the new set of mode endpoints;
//! - top change: the new top mode's endpoint lies nearer another old mode's endpoint than the old top mode's.
//!
//! The draws are seeded per (seed, scene index, draw) with ChaCha8, so a run is reproducible and independent of the
//! order scenes are processed in. `tools/reference/stability.py` measures the same three numbers on the PyTorch
//! reference.

use rand::{Rng, SeedableRng};

use crate::dataset::Scene;
use crate::predict::Forecaster;

/// The three numbers of one draw, see the module docs: (top move m, set move m, top changed).
pub fn compare(old: &[[f64; 2]], new: &[[f64; 2]]) -> (f64, f64, bool) {
    let d = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let (Some(&o0), Some(&n0)) = (old.first(), new.first()) else { return (0.0, 0.0, false) };
    let top = d(o0, n0);
    let directed = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        a.iter().map(|&p| b.iter().map(|&q| d(p, q)).fold(f64::INFINITY, f64::min)).fold(0.0, f64::max)
    };
    let haus = directed(old, new).max(directed(new, old));
    // the old mode nearest to the new top mode (the first on a tie)
    let mut nearest = 0;
    for (k, &p) in old.iter().enumerate() {
        if d(p, n0) < d(old[nearest], n0) {
            nearest = k;
        }
    }
    (top, haus, nearest != 0)
}

/// The `q` quantile of `v` with linear interpolation between order statistics (numpy's default), 0 for no values.
pub fn quantile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, frac) = (pos.floor() as usize, pos - pos.floor());
    let hi = (lo + 1).min(s.len() - 1);
    s[lo] + frac * (s[hi] - s[lo])
}

/// The result of [`measure`].
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Stability {
    /// Half width of the uniform noise, mm.
    pub mm: f64,
    /// Draws per scene.
    pub draws: usize,
    /// Scenes measured.
    pub scenes: usize,
    /// Mean distance the top-ranked mode's endpoint moved, m.
    pub top_move_mean: f64,
    /// 99th percentile of the same, m.
    pub top_move_p99: f64,
    /// Mean Hausdorff distance between the old and new sets of mode endpoints, m.
    pub set_move_mean: f64,
    /// 99th percentile of the same, m.
    pub set_move_p99: f64,
    /// Fraction of draws whose top mode changed.
    pub top_change: f64,
}

/// `scene` with every observed coordinate moved by uniform noise in `[-mm, mm]` millimetres (futures unchanged).
pub fn perturb(scene: &Scene, mm: f64, rng: &mut impl Rng) -> Scene {
    let mut s = scene.clone();
    let h = mm * 1e-3;
    for inst in &mut s.instances {
        for p in &mut inst.points {
            if h > 0.0 {
                p.x += rng.gen_range(-h..=h);
                p.y += rng.gen_range(-h..=h);
            }
        }
    }
    s
}

fn endpoints(fc: &mut Forecaster, scene: &Scene) -> Result<Vec<[f64; 2]>, String> {
    let f = fc.forecast(scene)?;
    let t = f.target().ok_or("the forecast has no target")?;
    Ok(t.modes.iter().filter_map(|m| m.trajectory.last().copied()).collect())
}

/// Forecast each scene unperturbed and `draws` times perturbed ([`perturb`]) and summarise the three measures.
/// Errors name the scene. `progress` is called after each scene.
pub fn measure(
    fc: &mut Forecaster,
    scenes: &[Scene],
    mm: f64,
    draws: usize,
    seed: u64,
    mut progress: impl FnMut(),
) -> anyhow::Result<Stability> {
    let (mut tops, mut sets, mut changes) = (Vec::new(), Vec::new(), 0usize);
    for (si, scene) in scenes.iter().enumerate() {
        let at = |e: String| anyhow::anyhow!("scene {si} (id {}): {e}", scene.id);
        let old = endpoints(fc, scene).map_err(at)?;
        for d in 0..draws {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ ((si as u64) << 20) ^ d as u64);
            let new = endpoints(fc, &perturb(scene, mm, &mut rng)).map_err(at)?;
            let (t, h, c) = compare(&old, &new);
            tops.push(t);
            sets.push(h);
            changes += usize::from(c);
        }
        progress();
    }
    let n = tops.len().max(1) as f64;
    Ok(Stability {
        mm,
        draws,
        scenes: scenes.len(),
        top_move_mean: tops.iter().sum::<f64>() / n,
        top_move_p99: quantile(&tops, 0.99),
        set_move_mean: sets.iter().sum::<f64>() / n,
        set_move_p99: quantile(&sets, 0.99),
        top_change: changes as f64 / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compare_by_hand() {
        let old = [[0.0, 0.0], [10.0, 0.0], [0.0, 5.0]];
        // the top mode moves 3-4-5; the second 1 m; the third stays: Hausdorff = max over both directions = 5 m?
        // old -> new: [0,0] nearest new is [0,5] (5) or [3,4] (5) -> 5; [10,0] -> [11,0] 1; [0,5] -> [0,5] 0: 5
        // new -> old: [3,4] -> [0,5] sqrt(10) = 3.162; [11,0] -> 1; [0,5] -> 0: 3.162. Hausdorff 5.
        let new = [[3.0, 4.0], [11.0, 0.0], [0.0, 5.0]];
        let (top, haus, changed) = compare(&old, &new);
        assert_eq!(top, 5.0);
        assert_eq!(haus, 5.0);
        // the new top [3, 4] is nearer old [0, 5] (3.162) than old top [0, 0] (5): a change
        assert!(changed);
        let (top, haus, changed) = compare(&old, &old);
        assert_eq!((top, haus, changed), (0.0, 0.0, false));
        // a small move of the top mode keeps it nearest its old self
        let (_, _, changed) = compare(&old, &[[0.5, 0.0], [10.0, 0.0], [0.0, 5.0]]);
        assert!(!changed);
    }

    #[test]
    fn quantile_interpolates_like_numpy() {
        // numpy.quantile([1, 2, 3, 4], 0.99) = 3 + 0.97 = 3.97; 0.5 -> 2.5
        assert!((quantile(&[4.0, 1.0, 3.0, 2.0], 0.99) - 3.97).abs() < 1e-12);
        assert!((quantile(&[4.0, 1.0, 3.0, 2.0], 0.5) - 2.5).abs() < 1e-12);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }
}
