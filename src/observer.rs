//! Observation of intermediate activations: parity tests read every block's per-point output, int8 calibration
//! (a later issue) records the range of every activation. The engine calls [`Observer::row`] once per row of each
//! activation listed in [`Tap`], right after computing it; [`NoObserver`] compiles to nothing.

/// An activation of the network (block index `b` in 0..4, MIL interval index `j`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Tap {
    /// Input features `F_0` (per point, width 8).
    Input,
    /// Point branch output `pt` (per point, width C).
    PointBranch(u8),
    /// Voxel mean `V0` (per voxel slot, width C_in).
    VoxelMean(u8),
    /// Projection `V1` (per voxel slot, width C).
    VoxelProj(u8),
    /// Bottleneck down `U` (per voxel slot, width Cb).
    VoxelDown(u8),
    /// Submanifold conv `W2` (per voxel slot, width Cb).
    VoxelConv(u8),
    /// Bottleneck output `V2` (per voxel slot, width C).
    VoxelOut(u8),
    /// Voxel -> point `vx` (per point, width C).
    VoxelToPoint(u8),
    /// Spatial module output `S_b` (per point, width C).
    Spatial(u8),
    /// MIL interval `j` output `Ft` (per point, width Cm).
    Mil(u8, u8),
    /// Instance pooling `Q` (per surviving instance, width 2Cm).
    Pool(u8),
    /// Temporal module output `F_{b+1}` (per point, width C).
    Temporal(u8),
    /// Head input `g` (per forecast agent, width C).
    HeadMean,
    /// Head history input `x_h` (per forecast agent, width `3 * history`; `head_history` only).
    HeadHistory,
    /// Head `h1` (per forecast agent, width H).
    HeadHidden1,
    /// Head `h2` (per forecast agent, width H).
    HeadHidden2,
    /// Head `disp` before sorting (per forecast agent, width K).
    HeadDisp,
    /// Head `traj` of one mode before sorting (row `agent * K + k`, width 2T; the agent's frame with
    /// `head_history`).
    HeadTraj,
    /// Head `score` logits before sorting (per forecast agent, width K; `mode_scores` only).
    HeadScore,
}

/// Receives activations; row `index` of activation `tap` has the values `values`.
///
/// Order: an observer should key rows by `(tap, index)`. The rows of a tap arrive in the order the engine computes
/// them, which for per-point taps follows its traversal (the ball query sweeps the points by grid row), not
/// ascending `index`. The head's taps (`Head*`) arrive in ascending `index` in every engine, the int8 one included
/// (its batches of agents report their rows agent by agent after each batch): `tools/tests/quant_equalize.rs`
/// pairs the f32 and int8 trajectory rows by arrival and checks their indices.
pub trait Observer {
    /// One row of an activation.
    fn row(&mut self, tap: Tap, index: usize, values: &[f32]);
}

/// Observes nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoObserver;

impl Observer for NoObserver {
    #[inline(always)]
    fn row(&mut self, _tap: Tap, _index: usize, _values: &[f32]) {}
}
