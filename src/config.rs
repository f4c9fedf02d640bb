//! The model configuration of docs/MODEL.md section 5, and the limits every build shares.

use core::fmt;

/// Number of blocks (MODEL.md section 5: `radii` and `voxel_sizes` have 4 entries each).
pub const BLOCKS: usize = 4;
/// The most MIL intervals a model may have.
pub const MAX_INTERVALS: usize = 8;
/// The most modes (K) a model may predict.
pub const MAX_MODES: usize = 6;
/// Future frames (T); a config must say exactly this.
pub const HORIZON: usize = 30;
/// Observed frames; a config must say exactly this. Frame `HISTORY - 1` is "now".
pub const HISTORY: usize = 20;
/// Values of the head's history input (`head_history`, MODEL.md 3.4): 3 per observed frame.
pub const HISTORY_INPUTS: usize = 3 * HISTORY;
/// The frame of "now" (`t = 19`).
pub const NOW: u8 = 19;
/// Input features per point (MODEL.md section 2.7).
pub const IN_FEATURES: usize = 8;
/// Smallest accepted ball radius / voxel size, m (keeps grid cell indices far inside `i32`).
pub const MIN_CELL: f32 = 0.01;
/// Largest accepted crop half side, m.
pub const MAX_CROP: f32 = 1000.0;
/// Largest accepted MIL interval, frames.
pub const MAX_INTERVAL: u32 = 1024;

/// The values stored with the weights (MODEL.md section 5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Config {
    /// Config schema version: 1 (no head switches: both `false`) or 2.
    pub version: u32,
    /// Input features (8).
    pub in_features: usize,
    /// Block width C.
    pub width: usize,
    /// Sparse bottleneck width Cb.
    pub bottleneck: usize,
    /// MIL width Cm.
    pub temporal: usize,
    /// Head hidden width H.
    pub head: usize,
    /// Ball radius per block, m.
    pub radii: [f32; BLOCKS],
    /// Voxel size per block, m.
    pub voxel_sizes: [f32; BLOCKS],
    /// Max neighbours per point.
    pub nsample: usize,
    /// MIL intervals (the first `n_intervals` entries are used, the rest are 0).
    pub intervals: [u32; MAX_INTERVALS],
    /// Number of MIL intervals.
    pub n_intervals: usize,
    /// Modes K.
    pub modes: usize,
    /// Future frames T.
    pub horizon: usize,
    /// Observed frames.
    pub history: usize,
    /// Half side of the crop square, m.
    pub crop: f32,
    /// `head_history`: the head also reads each agent's ordered history in its own frame (MODEL.md 3.4).
    pub head_history: bool,
    /// `mode_scores`: a `head.score` layer gives each mode's probability (MODEL.md 3.4).
    pub mode_scores: bool,
}

impl Default for Config {
    /// The defaults of MODEL.md section 5.
    fn default() -> Self {
        let mut intervals = [0; MAX_INTERVALS];
        intervals[..5].copy_from_slice(&[2, 4, 6, 8, 16]);
        Config {
            version: 1,
            in_features: IN_FEATURES,
            width: 64,
            bottleneck: 32,
            temporal: 32,
            head: 128,
            radii: [0.2, 0.4, 0.8, 1.6],
            voxel_sizes: [0.2, 0.2, 0.2, 0.2],
            nsample: 16,
            intervals,
            n_intervals: 5,
            modes: 6,
            horizon: HORIZON,
            history: HISTORY,
            crop: 48.0,
            head_history: false,
            mode_scores: false,
        }
    }
}

/// A config value this build cannot use; `key` is the MODEL.md section 5 key.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConfigError {
    /// The config key.
    pub key: &'static str,
    /// What is wrong with it.
    pub reason: &'static str,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "config `{}`: {}", self.key, self.reason)
    }
}

const fn bad(key: &'static str, reason: &'static str) -> ConfigError {
    ConfigError { key, reason }
}

impl Config {
    /// The MIL intervals in use.
    pub fn intervals(&self) -> &[u32] {
        self.intervals.get(..self.n_intervals).unwrap_or(&[])
    }

    /// Checks every value against MODEL.md and the limits shared by every build (widths against an engine's
    /// capacities are checked by the engine).
    pub fn validate(&self) -> Result<(), ConfigError> {
        match self.version {
            1 if self.head_history || self.mode_scores => {
                return Err(bad("version", "1 has no head switches (head_history, mode_scores): must be 2"))
            }
            1 | 2 => {}
            _ => return Err(bad("version", "must be 1 or 2")),
        }
        if self.in_features != IN_FEATURES {
            return Err(bad("in_features", "must be 8"));
        }
        for (key, v) in [
            ("width", self.width),
            ("bottleneck", self.bottleneck),
            ("temporal", self.temporal),
            ("head", self.head),
            ("nsample", self.nsample),
        ] {
            if v == 0 || v > 1 << 16 {
                return Err(bad(key, "must be in 1..=65536"));
            }
        }
        if self.modes == 0 || self.modes > MAX_MODES {
            return Err(bad("modes", "must be in 1..=6"));
        }
        if self.horizon != HORIZON {
            return Err(bad("horizon", "must be 30"));
        }
        if self.history != HISTORY {
            return Err(bad("history", "must be 20"));
        }
        if !(self.crop.is_finite() && self.crop > 0.0 && self.crop <= MAX_CROP) {
            return Err(bad("crop", "must be finite, > 0 and <= 1000"));
        }
        for r in self.radii {
            if !(r.is_finite() && (MIN_CELL..=MAX_CROP).contains(&r)) {
                return Err(bad("radii", "each must be finite and in 0.01..=1000"));
            }
        }
        for s in self.voxel_sizes {
            if !(s.is_finite() && (MIN_CELL..=MAX_CROP).contains(&s)) {
                return Err(bad("voxel_sizes", "each must be finite and in 0.01..=1000"));
            }
        }
        if self.n_intervals == 0 || self.n_intervals > MAX_INTERVALS {
            return Err(bad("intervals", "must have 1..=8 entries"));
        }
        for (j, &t) in self.intervals.iter().enumerate() {
            let used = j < self.n_intervals;
            if used && (t == 0 || t > MAX_INTERVAL) {
                return Err(bad("intervals", "each must be in 1..=1024"));
            }
            if !used && t != 0 {
                return Err(bad("intervals", "unused entries must be 0"));
            }
        }
        Ok(())
    }

    /// Inputs of the head's first layer: `C`, plus `3 * history` with `head_history` (MODEL.md 3.4).
    pub fn head_input(&self) -> usize {
        self.width + if self.head_history { HISTORY_INPUTS } else { 0 }
    }

    /// Widest per-point or per-voxel row the network stores: max(8, C, Cb, 2Cm).
    pub fn max_row_width(&self) -> usize {
        self.in_features.max(self.width).max(self.bottleneck).max(2 * self.temporal)
    }
}
