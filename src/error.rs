//! Errors of [`crate::Engine::predict`], and [`Error`], the one error type of the whole API: every other error
//! of the core converts into it with `?`.

use core::fmt;

use crate::blob::{ModelError, WriteError};
use crate::config::ConfigError;
use crate::scene::SceneError;
use crate::voxel_hash::TableFull;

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
    /// The model's activation bits (`act_bits`, 8 or 12): an int8 engine whose activation word is `u8` runs
    /// 8-bit models only (capacity 8; docs/QUANTIZATION.md "Activation bits").
    ActivationBits,
}

/// Why a forecast failed (nothing is left half-done: the next call starts afresh), or, through `?`, why loading
/// the model did ([`Error::Model`]). Implements `core::error::Error`; [`core::error::Error::source`] is the
/// wrapped [`SceneError`] or [`ModelError`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Error {
    /// The scene is invalid.
    Scene(SceneError),
    /// The model blob is invalid: never returned by `predict`, which takes a validated [`crate::Model`]; this
    /// is [`crate::Model::from_bytes`]'s error converted by `?` (`From<ModelError>`), so one function can load a
    /// model, build a scene and forecast with a single error type.
    Model(ModelError),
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

impl From<ModelError> for Error {
    fn from(e: ModelError) -> Self {
        Error::Model(e)
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::Scene(e) => write!(f, "scene: {e}"),
            Error::Model(e) => write!(f, "model: {e}"),
            Error::Capacity { resource, capacity, needed } => {
                write!(f, "{resource:?}: {needed} needed, the engine's capacity is {capacity}")
            }
        }
    }
}

impl core::error::Error for Error {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            Error::Scene(e) => Some(e),
            Error::Model(e) => Some(e),
            Error::Capacity { .. } => None,
        }
    }
}

impl core::error::Error for SceneError {}

impl core::error::Error for ConfigError {}

impl core::error::Error for TableFull {}

impl From<ConfigError> for ModelError {
    fn from(e: ConfigError) -> Self {
        ModelError::Config(e)
    }
}

impl core::error::Error for ModelError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            ModelError::Config(e) => Some(e),
            _ => None,
        }
    }
}

impl From<ConfigError> for WriteError {
    fn from(e: ConfigError) -> Self {
        WriteError::Config(e)
    }
}

impl core::error::Error for WriteError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match self {
            WriteError::Config(e) => Some(e),
            _ => None,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]
mod tests {
    use super::*;
    use core::error::Error as _;
    use std::string::ToString;

    fn model_then_scene(blob: &[u8], bad_scene: bool) -> Result<(), Error> {
        if bad_scene {
            Err(SceneError::NoTarget)?;
        }
        crate::Model::from_bytes(blob)?;
        Ok(())
    }

    #[test]
    fn every_error_converts_with_question_mark_and_has_its_source() {
        // `?` turns a ModelError and a SceneError into Error
        let e = model_then_scene(&[0u8; 3], false).unwrap_err();
        assert_eq!(e, Error::Model(ModelError::TooShort { len: 3 }));
        assert_eq!(e.to_string(), "model: blob of 3 bytes is shorter than its header");
        assert_eq!(e.source().unwrap().to_string(), "blob of 3 bytes is shorter than its header");
        let e = model_then_scene(&[], true).unwrap_err();
        assert_eq!(e, Error::Scene(SceneError::NoTarget));
        assert_eq!(e.source().unwrap().to_string(), "scene has no target");
        let cap = Error::Capacity { resource: Resource::Agents, capacity: 2, needed: 3 };
        assert!(cap.source().is_none());
        // a ConfigError is the source of the ModelError and WriteError that wrap it
        let c = ConfigError { key: "width", reason: "must be 1..=64" };
        let m: ModelError = c.into();
        assert_eq!(m.source().unwrap().to_string(), "config `width`: must be 1..=64");
        let w: WriteError = c.into();
        assert_eq!(w.source().unwrap().to_string(), "config `width`: must be 1..=64");
        // Error's source chain: Error -> ModelError -> ConfigError
        let e: Error = m.into();
        assert_eq!(e.source().unwrap().source().unwrap().to_string(), "config `width`: must be 1..=64");
        // the leaf errors are `core::error::Error` too (a `dyn Error` of each)
        let leaves: [&dyn core::error::Error; 3] = [&SceneError::NoTarget, &c, &TableFull { capacity: 4 }];
        assert!(leaves.iter().all(|l| l.source().is_none()));
        assert_eq!(leaves[2].to_string(), "hash table full (4 entries)");
    }
}
