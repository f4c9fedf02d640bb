//! How far the mode ranking and the mode probabilities can be trusted (docs/ACCURACY.md, docs/EVAL.md): over the
//! target forecasts of a dataset, how often the top-ranked mode is the best one (lowest endpoint error of the K),
//! and the calibration of "this mode is the best of the K". Every mode of every scene is one forecast with its
//! probability; reliability bins of equal width on `[0, 1]` (`BINS`, a probability of exactly 1 falls in the last);
//! the expected calibration error is `ECE = sum over bins of (bin share) * |mean probability - frequency of best|`.
//! The same definitions as `calibration()` in `tools/reference/evaluate.py`.

/// Reliability bins on `[0, 1]`.
pub const BINS: usize = 10;

/// One reliability bin.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Bin {
    /// Lower edge (inclusive).
    pub lo: f64,
    /// Upper edge (exclusive, but 1 for the last bin).
    pub hi: f64,
    /// Forecasts (scene x mode) in the bin.
    pub n: usize,
    /// Their mean probability.
    pub mean_prob: f64,
    /// The fraction of them that were the best mode of their scene.
    pub freq_best: f64,
}

/// What [`Reliability::finish`] reports.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Calibration {
    /// Scenes.
    pub scenes: usize,
    /// How often the top-ranked mode is the best of the K (ties: the higher-ranked one).
    pub top_is_best: f64,
    /// Expected calibration error of the probabilities; `None` when the model gives none (all 0).
    pub ece: Option<f64>,
    /// The non-empty bins (empty without probabilities).
    pub bins: Vec<Bin>,
}

/// Running sums over scenes.
#[derive(Debug, Clone, Default)]
pub struct Reliability {
    scenes: usize,
    top_best: usize,
    with_prob: bool,
    n: [usize; BINS],
    prob: [f64; BINS],
    best: [usize; BINS],
}

impl Reliability {
    /// One scene: each ranked mode's probability and its endpoint error (same length; the first `min` of both).
    pub fn add(&mut self, prob: &[f32], fde: &[f64]) {
        let k = prob.len().min(fde.len());
        if k == 0 {
            return;
        }
        self.scenes += 1;
        let best = (0..k).fold(0, |b, m| if fde[m] < fde[b] { m } else { b });
        self.top_best += usize::from(best == 0);
        if prob[..k].iter().all(|&p| p == 0.0) {
            return;
        }
        self.with_prob = true;
        for (m, &p) in prob[..k].iter().enumerate() {
            let b = ((p as f64 * BINS as f64).floor().max(0.0) as usize).min(BINS - 1);
            self.n[b] += 1;
            self.prob[b] += p as f64;
            self.best[b] += usize::from(m == best);
        }
    }

    /// The report; `None` before the first scene.
    pub fn finish(&self) -> Option<Calibration> {
        if self.scenes == 0 {
            return None;
        }
        let total: usize = self.n.iter().sum();
        let mut bins = Vec::new();
        let mut ece = 0.0;
        for b in 0..BINS {
            if self.n[b] == 0 {
                continue;
            }
            let n = self.n[b] as f64;
            let (mean_prob, freq_best) = (self.prob[b] / n, self.best[b] as f64 / n);
            ece += n / total as f64 * (mean_prob - freq_best).abs();
            bins.push(Bin {
                lo: b as f64 / BINS as f64,
                hi: (b + 1) as f64 / BINS as f64,
                n: self.n[b],
                mean_prob,
                freq_best,
            });
        }
        Some(Calibration {
            scenes: self.scenes,
            top_is_best: self.top_best as f64 / self.scenes as f64,
            ece: self.with_prob.then_some(ece),
            bins,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two scenes of three modes, worked by hand.
    #[test]
    fn ece_and_top_is_best_by_hand() {
        let mut r = Reliability::default();
        // scene 1: best is rank 0 (fde 1.0); probs 0.55, 0.35, 0.10
        r.add(&[0.55, 0.35, 0.10], &[1.0, 2.0, 3.0]);
        // scene 2: best is rank 2 (fde 0.5); probs 0.52, 0.33, 0.15
        r.add(&[0.52, 0.33, 0.15], &[1.5, 0.9, 0.5]);
        let c = r.finish().unwrap();
        assert_eq!(c.scenes, 2);
        assert_eq!(c.top_is_best, 0.5);
        // bins: [0.1, 0.2): 0.10 (not best), 0.15 (best) -> mean 0.125, freq 0.5
        //       [0.3, 0.4): 0.35, 0.33 (neither best)     -> mean 0.34, freq 0
        //       [0.5, 0.6): 0.55 (best), 0.52 (not)       -> mean 0.535, freq 0.5
        // ECE = 2/6 * (0.375 + 0.34 + 0.035) = 0.25
        assert_eq!(c.bins.iter().map(|b| (b.lo, b.n)).collect::<Vec<_>>(), [(0.1, 2), (0.3, 2), (0.5, 2)]);
        assert!((c.ece.unwrap() - 0.25).abs() < 1e-6, "{:?}", c.ece);
    }

    /// Without probabilities only the ranking is measured; ties go to the higher-ranked mode.
    #[test]
    fn no_probabilities_and_ties() {
        let mut r = Reliability::default();
        r.add(&[0.0; 3], &[1.0, 1.0, 2.0]);
        r.add(&[0.0; 3], &[2.0, 1.0, 1.0]);
        let c = r.finish().unwrap();
        assert_eq!((c.top_is_best, c.ece, c.bins.len()), (0.5, None, 0));
        assert!(Reliability::default().finish().is_none());
    }

    /// A probability of exactly 1 is in the last bin.
    #[test]
    fn one_is_in_the_last_bin() {
        let mut r = Reliability::default();
        r.add(&[1.0, 0.0], &[0.0, 1.0]);
        let c = r.finish().unwrap();
        assert_eq!(c.bins.last().map(|b| (b.lo, b.n, b.freq_best)), Some((0.9, 1, 1.0)));
        assert_eq!(c.ece, Some(0.0));
    }
}
