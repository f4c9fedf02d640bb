//! What a forecast returns: per forecast agent (target first) its track id, K trajectories of T points in world
//! coordinates sorted by predicted displacement, and counters.

use crate::config::{BLOCKS, HORIZON, MAX_MODES};
use crate::preprocess::Frame;

/// The forecast of one agent. Modes are sorted by `disp` ascending (stable: ties keep the lower mode index).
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
    /// Predicted displacement per mode, sorted ascending.
    pub disp: [f32; MAX_MODES],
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
        order: [0; MAX_MODES],
        local: [[[0.0; 2]; HORIZON]; MAX_MODES],
        world: [[[0.0; 2]; HORIZON]; MAX_MODES],
    };

    /// The used displacements.
    pub fn disp(&self) -> &[f32] {
        self.disp.get(..self.modes).unwrap_or(&[])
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
    /// Distinct voxels per block.
    pub voxels: [usize; BLOCKS],
    /// Ball-query neighbours kept, summed over points, per block.
    pub neighbours: [usize; BLOCKS],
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
