//! Errors of [`crate::Engine::predict`].

use core::fmt;

use crate::scene::SceneError;

/// A fixed capacity of the engine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Resource {
    /// Points surviving the crop (`P`).
    Points,
    /// Instances surviving the crop (`I`).
    Instances,
    /// Distinct voxels of one block (`V`).
    Voxels,
    /// Forecast agents, target included (`A`).
    Agents,
    /// The model's `nsample` (`NS`).
    Nsample,
    /// The widest per-point row of the model, max(8, C, Cb, 2Cm) (`W`).
    Width,
    /// The model's head width (`H`).
    HeadWidth,
    /// The model's precision: [`crate::Int8Engine`] runs int8 models only (capacity 0 = float models unsupported).
    Precision,
}

/// Why a forecast failed. Nothing is left half-done: the next call starts afresh.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Error {
    /// The scene is invalid.
    Scene(SceneError),
    /// The scene or model needs more than a fixed capacity of this engine.
    Capacity {
        /// Which capacity.
        resource: Resource,
        /// Its value.
        capacity: usize,
        /// What was needed (for tables: `capacity + 1`, the first entry that did not fit).
        needed: usize,
    },
}

impl From<SceneError> for Error {
    fn from(e: SceneError) -> Self {
        Error::Scene(e)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Scene(e) => write!(f, "scene: {e}"),
            Error::Capacity { resource, capacity, needed } => {
                write!(f, "{resource:?}: {needed} needed, the engine's capacity is {capacity}")
            }
        }
    }
}
