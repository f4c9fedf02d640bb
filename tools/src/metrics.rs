//! Argoverse forecasting metrics for the target agent, and the constant-velocity baseline (`docs/EVAL.md`).
//!
//! Definitions (Argoverse 1 evaluation, `K` in {1, 6}):
//! - a forecast is a list of modes ranked best first (the model sorts them by predicted displacement, ascending);
//! - the ground truth is compared **by frame**: mode point `t` is the prediction for frame `20 + t`, and the target
//!   must have all 30 future frames 20..49;
//! - `FDE` of a mode is the Euclidean error at frame 49, `ADE` the mean Euclidean error over the 30 frames;
//! - `minFDE_K` is the smallest FDE among the first `K` modes (fewer if the forecast has fewer); on ties the better
//!   ranked mode wins; `minADE_K` is the ADE **of that mode** (not the smallest ADE);
//! - `MR_K` is the fraction of scenes with `minFDE_K > 2.0 m` (a miss needs strictly more than 2 m).
//!
//! All arithmetic is f64, errors summed in scene order.

use crate::dataset::{Instance, Point, HISTORY, HORIZON};

/// A scene counts as a miss at K when its minFDE_K is strictly greater than this, in metres.
pub const MISS_THRESHOLD: f64 = 2.0;

/// The K values reported.
pub const KS: [usize; 2] = [1, 6];

/// Observed frames the constant-velocity baseline looks back over (the velocity is the mean over the last 5 steps).
pub const CV_WINDOW: i32 = 5;

/// A metric could not be computed: the inputs do not fit the definitions.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricsError {
    /// The ground truth lacks a future frame (the target must have all 30).
    #[error("target has {have} of {HORIZON} future frames (frame {missing} missing)")]
    MissingFuture {
        /// Future points present.
        have: usize,
        /// First missing frame.
        missing: i32,
    },
    /// A mode does not have one point per future frame.
    #[error("mode {mode} has {len} points, expected {HORIZON}")]
    ModeLength {
        /// Mode rank (0 = best).
        mode: usize,
        /// Points in the mode.
        len: usize,
    },
    /// A predicted coordinate is NaN or infinite.
    #[error("mode {mode}, future frame {frame}: non-finite prediction ({x}, {y})")]
    NonFinite {
        /// Mode rank.
        mode: usize,
        /// Frame (20..49).
        frame: i32,
        /// Predicted x.
        x: f64,
        /// Predicted y.
        y: f64,
    },
    /// The forecast has no mode.
    #[error("forecast has no mode")]
    NoMode,
    /// The instance has no observed point to extrapolate from.
    #[error("instance has no observed point")]
    NoHistory,
}

/// The target's ground truth as one world point per future frame 20..49.
///
/// Errors if a frame is missing (frames are matched by value, not by position in the list).
pub fn ground_truth(target: &Instance) -> Result<Vec<[f64; 2]>, MetricsError> {
    let mut gt = vec![None; HORIZON as usize];
    for p in &target.future {
        if let Some(slot) = usize::try_from(p.frame - HISTORY).ok().and_then(|k| gt.get_mut(k)) {
            *slot = Some([p.x, p.y]);
        }
    }
    let have = gt.iter().filter(|g| g.is_some()).count();
    gt.iter()
        .enumerate()
        .map(|(k, g)| g.ok_or(MetricsError::MissingFuture { have, missing: HISTORY + k as i32 }))
        .collect()
}

/// Displacement errors of one mode against the ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModeError {
    /// Average displacement error over the 30 future frames, m.
    pub ade: f64,
    /// Final displacement error (frame 49), m.
    pub fde: f64,
}

/// ADE and FDE of mode `mode` (its rank, only for error messages) against `gt` (one point per future frame).
pub fn mode_error(mode: usize, traj: &[[f64; 2]], gt: &[[f64; 2]]) -> Result<ModeError, MetricsError> {
    if traj.len() != HORIZON as usize || gt.len() != HORIZON as usize {
        return Err(MetricsError::ModeLength { mode, len: traj.len() });
    }
    let mut sum = 0.0;
    let mut last = 0.0;
    for (k, (p, g)) in traj.iter().zip(gt).enumerate() {
        if !p[0].is_finite() || !p[1].is_finite() {
            return Err(MetricsError::NonFinite { mode, frame: HISTORY + k as i32, x: p[0], y: p[1] });
        }
        last = (p[0] - g[0]).hypot(p[1] - g[1]);
        sum += last;
    }
    Ok(ModeError { ade: sum / f64::from(HORIZON), fde: last })
}

/// The result at one K for one scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AtK {
    /// Rank of the mode with the smallest FDE among the first K (the better rank on ties).
    pub mode: usize,
    /// minFDE_K, m.
    pub min_fde: f64,
    /// minADE_K: the ADE of mode `mode`, m.
    pub min_ade: f64,
    /// `min_fde > MISS_THRESHOLD`.
    pub miss: bool,
}

/// Select the min-FDE mode among the first `k` of `errors` (all of them if fewer). `None` if `errors` or `k` is 0.
pub fn at_k(errors: &[ModeError], k: usize) -> Option<AtK> {
    let mut best: Option<(usize, ModeError)> = None;
    for (m, e) in errors.iter().take(k).enumerate() {
        match best {
            Some((_, b)) if e.fde >= b.fde => {}
            _ => best = Some((m, *e)),
        }
    }
    best.map(|(mode, e)| AtK { mode, min_fde: e.fde, min_ade: e.ade, miss: e.fde > MISS_THRESHOLD })
}

/// The metrics of one scene: every mode's errors and the selection at K = 1 and K = 6.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneMetrics {
    /// Errors of each mode, in rank order.
    pub modes: Vec<ModeError>,
    /// Selection at K = 1 (`KS[0]`) and K = 6 (`KS[1]`).
    pub at: [AtK; 2],
}

/// Evaluate one target forecast (`modes` ranked best first, one world point per future frame each) against the
/// target's ground truth.
pub fn scene_metrics<M: AsRef<[[f64; 2]]>>(modes: &[M], target: &Instance) -> Result<SceneMetrics, MetricsError> {
    let gt = ground_truth(target)?;
    let errors =
        modes.iter().enumerate().map(|(m, t)| mode_error(m, t.as_ref(), &gt)).collect::<Result<Vec<_>, _>>()?;
    let pick = |k| at_k(&errors, k).ok_or(MetricsError::NoMode);
    Ok(SceneMetrics { at: [pick(KS[0])?, pick(KS[1])?], modes: errors })
}

/// Dataset-level metrics: means over scenes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Metrics {
    /// Scenes evaluated.
    pub scenes: usize,
    /// Mean minADE at K = 1, m.
    #[serde(rename = "minADE1")]
    pub min_ade1: f64,
    /// Mean minFDE at K = 1, m.
    #[serde(rename = "minFDE1")]
    pub min_fde1: f64,
    /// Miss rate at K = 1.
    #[serde(rename = "MR1")]
    pub mr1: f64,
    /// Mean minADE at K = 6, m.
    #[serde(rename = "minADE6")]
    pub min_ade6: f64,
    /// Mean minFDE at K = 6, m.
    #[serde(rename = "minFDE6")]
    pub min_fde6: f64,
    /// Miss rate at K = 6.
    #[serde(rename = "MR6")]
    pub mr6: f64,
}

/// Running sums over scenes; [`Accumulator::finish`] gives the means.
#[derive(Debug, Clone, Default)]
pub struct Accumulator {
    scenes: usize,
    ade: [f64; 2],
    fde: [f64; 2],
    misses: [usize; 2],
}

impl Accumulator {
    /// Add one scene.
    pub fn add(&mut self, m: &SceneMetrics) {
        self.scenes += 1;
        for (i, a) in m.at.iter().enumerate() {
            self.ade[i] += a.min_ade;
            self.fde[i] += a.min_fde;
            self.misses[i] += usize::from(a.miss);
        }
    }

    /// Scenes added so far.
    pub fn scenes(&self) -> usize {
        self.scenes
    }

    /// Means over the scenes added; `None` before the first scene.
    pub fn finish(&self) -> Option<Metrics> {
        if self.scenes == 0 {
            return None;
        }
        let n = self.scenes as f64;
        Some(Metrics {
            scenes: self.scenes,
            min_ade1: self.ade[0] / n,
            min_fde1: self.fde[0] / n,
            mr1: self.misses[0] as f64 / n,
            min_ade6: self.ade[1] / n,
            min_fde6: self.fde[1] / n,
            mr6: self.misses[1] as f64 / n,
        })
    }
}

/// Constant-velocity forecast of an agent from its observed points (frames strictly increasing), one world point
/// per future frame 20..49.
///
/// With `a` the last observed point (frame `ta`; 19 for the target), the velocity is the mean over the last
/// [`CV_WINDOW`] frames: `v = (a - q) / (ta - tq)`, where `q` is the earliest observed point with frame
/// `>= ta - 5` other than `a` itself (frame 14 for the target when it is observed, otherwise the first observed
/// one after it). If no such point exists, `v = 0`. The forecast for frame `t` is `a + v * (t - ta)`.
pub fn constant_velocity(points: &[Point]) -> Result<Vec<[f64; 2]>, MetricsError> {
    let a = points.last().ok_or(MetricsError::NoHistory)?;
    let v = points
        .iter()
        .find(|q| q.frame >= a.frame - CV_WINDOW && q.frame < a.frame)
        .map(|q| {
            let dt = f64::from(a.frame - q.frame);
            [(a.x - q.x) / dt, (a.y - q.y) / dt]
        })
        .unwrap_or([0.0, 0.0]);
    Ok((HISTORY..HISTORY + HORIZON)
        .map(|t| {
            let dt = f64::from(t - a.frame);
            [a.x + v[0] * dt, a.y + v[1] * dt]
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_k_takes_first_of_equal_fde() {
        let e = [ModeError { ade: 3.0, fde: 1.0 }, ModeError { ade: 1.0, fde: 1.0 }];
        let a = at_k(&e, 6).unwrap();
        assert_eq!((a.mode, a.min_ade), (0, 3.0));
        assert!(at_k(&e, 0).is_none());
        assert!(at_k(&[], 6).is_none());
    }
}
