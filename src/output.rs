//! What a forecast returns: per forecast agent (target first) its track id, K trajectories of T points in world
//! coordinates sorted by predicted displacement, and counters.

use crate::config::{Config, BLOCKS, HORIZON, MAX_MODES};
use crate::preprocess::Frame;

/// The forecast of one agent. Modes are sorted by `disp` ascending (stable: ties keep the lower mode index), each
/// with its probability.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentForecast {
    /// Track id.
    pub track: i64,
    /// Index of the instance in the scene.
    pub instance: u32,
    /// Index of the instance among the instances that survived the crop (MODEL.md 2.6).
    pub index: u32,
    /// Anchor: the local position of the instance's last surviving point.
    pub anchor: [f32; 2],
    /// Number of modes K (the first K entries of the arrays are used).
    pub modes: usize,
    /// Each mode's **expected endpoint error** in metres, sorted ascending (best mode first): the head's `disp`
    /// output, trained to predict the distance between the mode's endpoint (t = 3 s) and the true one (MODEL.md
    /// section 3). A raw regression output: it may be slightly negative; how well it predicts the real error is
    /// measured in docs/ACCURACY.md.
    pub disp: [f32; MAX_MODES],
    /// Each mode's **probability** (sorted like `disp`): the softmax of the head's `score` logits, the
    /// probability that this mode is the best of the K (MODEL.md 3.4); the K sum to 1. All 0 for a model without
    /// `mode_scores` ([`crate::Config::mode_scores`]). Calibration: docs/ACCURACY.md.
    pub prob: [f32; MAX_MODES],
    /// Mode index in the head's output of each sorted entry.
    pub order: [u8; MAX_MODES],
    /// Trajectories in the scene's local frame (f32: anchor + offset), `[mode][t][xy]`.
    pub local: [[[f32; 2]; HORIZON]; MAX_MODES],
    /// Trajectories in world coordinates (f64), `[mode][t][xy]`.
    pub world: [[[f64; 2]; HORIZON]; MAX_MODES],
}

impl AgentForecast {
    /// All zeros.
    pub const ZERO: AgentForecast = AgentForecast {
        track: 0,
        instance: 0,
        index: 0,
        anchor: [0.0; 2],
        modes: 0,
        disp: [0.0; MAX_MODES],
        prob: [0.0; MAX_MODES],
        order: [0; MAX_MODES],
        local: [[[0.0; 2]; HORIZON]; MAX_MODES],
        world: [[[0.0; 2]; HORIZON]; MAX_MODES],
    };

    /// The used modes' expected endpoint errors in metres, ascending (see [`AgentForecast::disp`]).
    pub fn disp(&self) -> &[f32] {
        self.disp.get(..self.modes).unwrap_or(&[])
    }
    /// The used modes' probabilities, in the order of [`AgentForecast::disp`] (all 0 without `mode_scores`).
    pub fn prob(&self) -> &[f32] {
        self.prob.get(..self.modes).unwrap_or(&[])
    }
    /// The used world trajectories.
    pub fn world(&self) -> &[[[f64; 2]; HORIZON]] {
        self.world.get(..self.modes).unwrap_or(&[])
    }
    /// The used local trajectories.
    pub fn local(&self) -> &[[[f32; 2]; HORIZON]] {
        self.local.get(..self.modes).unwrap_or(&[])
    }
}

/// Counters of one forecast.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Counters {
    /// Points that entered the network.
    pub points_used: usize,
    /// Points removed by the crop.
    pub points_cropped: usize,
    /// Instances that survived the crop.
    pub instances: usize,
    /// Forecast agents (target included).
    pub agents: usize,
    /// Agents of the scene (kind agent) not forecast: every point of theirs was cropped (MODEL.md 2.5). With
    /// `agents`, the scene's agent count, target included.
    pub agents_not_forecast: usize,
    /// Distinct voxels per block.
    pub voxels: [usize; BLOCKS],
    /// Ball-query neighbours kept, summed over points, per block.
    pub neighbours: [usize; BLOCKS],
}

/// Multiply-accumulates of one forecast by stage (docs/PERFORMANCE.md, "MAC count"), from [`Counters::macs`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Macs {
    /// Point branch: the feature part `Wp[:, 2:] F_j` once per point (`C Cin`) and the offset part per kept
    /// neighbour (`2 C`).
    pub point: u64,
    /// Voxel branch 1x1 layers: projection, down and up per voxel (`C Cin + Cb C + C Cb`).
    pub voxel: u64,
    /// Submanifold 3x3 conv: `Cb Cb` per active (voxel, neighbour voxel) pair.
    pub conv: u64,
    /// Voxel -> point (`C (C + 2)`) and fusion (`2 C C`) per point.
    pub to_point: u64,
    /// Multi-interval learning per point: `Cm C + (L - 1) 2 Cm Cm`.
    pub mil: u64,
    /// Temporal output layer per point: `4 Cm C`.
    pub out: u64,
    /// Head per forecast agent: `C H + H H + K T 2 H + K H`.
    pub head: u64,
}

impl Macs {
    /// All stages.
    pub fn total(&self) -> u64 {
        self.point + self.voxel + self.conv + self.to_point + self.mil + self.out + self.head
    }
}

impl Counters {
    /// The multiply-accumulates the network performed in the forecast these counters describe, under `cfg` (the
    /// model's config). The conv cost depends on which voxels are neighbours, which the counters do not hold:
    /// `conv_pairs[b]` is the number of (active voxel, active neighbour voxel) pairs of block `b`, the voxel itself
    /// included (between `voxels[b]` and `9 voxels[b]`; `tpcn-tools bench` recounts them from [`crate::Engine::points`]).
    /// Counts the useful products: the f32/f16 kernels also multiply the two zero offset columns of the point
    /// layer's feature part (`2 C` per point and block, not counted).
    pub fn macs(&self, cfg: &Config, conv_pairs: &[usize; BLOCKS]) -> Macs {
        let w = |v: usize| v as u64;
        let (c, cb, cm, h) = (w(cfg.width), w(cfg.bottleneck), w(cfg.temporal), w(cfg.head));
        let n = w(self.points_used);
        let l = w(cfg.n_intervals);
        let mut m = Macs::default();
        for b in 0..BLOCKS {
            let cin = if b == 0 { w(cfg.in_features) } else { c };
            let nv = w(self.voxels.get(b).copied().unwrap_or(0));
            let nb = w(self.neighbours.get(b).copied().unwrap_or(0));
            let pairs = w(conv_pairs.get(b).copied().unwrap_or(0));
            m.point += n * c * cin + nb * 2 * c;
            m.voxel += nv * (c * cin + cb * c + c * cb);
            m.conv += pairs * cb * cb;
            m.to_point += n * (c * (c + 2) + 2 * c * c);
            m.mil += n * (cm * c + l.saturating_sub(1) * 2 * cm * cm);
            m.out += n * 4 * cm * c;
        }
        let (k, t) = (w(cfg.modes), w(cfg.horizon));
        m.head = w(self.agents) * (c * h + h * h + k * t * 2 * h + k * h);
        m
    }
}

/// The result of [`crate::Engine::predict`], borrowed from the engine until the next call.
#[derive(Clone, Copy, Debug)]
pub struct Prediction<'a> {
    /// Forecast agents: the target first, then the other agents in canonical order.
    pub agents: &'a [AgentForecast],
    /// Counters.
    pub counters: Counters,
    /// The scene's local frame.
    pub frame: Frame,
}

impl Prediction<'_> {
    /// The target's forecast.
    pub fn target(&self) -> Option<&AgentForecast> {
        self.agents.first()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn macs_by_hand() {
        // default config: C 64, Cb 32, Cm 32, H 128, L 5, K 6, T 30; 10 points, per block 4 voxels, 30 kept
        // neighbours, 6 conv pairs; 2 forecast agents
        let k = Counters { points_used: 10, agents: 2, voxels: [4; 4], neighbours: [30; 4], ..Counters::default() };
        let m = k.macs(&Config::default(), &[6; 4]);
        // block 0: 10 * 64 * 8 + 30 * 2 * 64 = 8960; blocks 1..3: 10 * 64 * 64 + 3840 = 44800
        assert_eq!(m.point, 8960 + 3 * 44800);
        // block 0: 4 * (64 * 8 + 32 * 64 + 64 * 32) = 18432; blocks 1..3: 4 * 8192 = 32768
        assert_eq!(m.voxel, 18432 + 3 * 32768);
        assert_eq!(m.conv, 4 * 6 * 32 * 32);
        // 10 * (64 * 66 + 2 * 64 * 64) = 124160 per block
        assert_eq!(m.to_point, 4 * 124_160);
        // 10 * (32 * 64 + 4 * 2 * 32 * 32) = 102400 per block
        assert_eq!(m.mil, 4 * 102_400);
        assert_eq!(m.out, 4 * 10 * 4 * 32 * 64);
        // 2 * (64 * 128 + 128 * 128 + 360 * 128 + 6 * 128) = 2 * 71424
        assert_eq!(m.head, 142_848);
        assert_eq!(m.total(), 143_360 + 116_736 + 24_576 + 496_640 + 409_600 + 327_680 + 142_848);
        assert_eq!(Counters::default().macs(&Config::default(), &[0; 4]).total(), 0);
    }
}
