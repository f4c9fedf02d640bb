//! The seam between the engine's pipeline (`engine.rs`, written once) and the arithmetic of one precision: an
//! [`Arith`] owns the activation buffers of its number format and computes the layers on the shared geometry
//! (`geometry.rs`). Two implement it: `Float` (f32 and f16 models, the reference) and `Int8` (int8 models, tiled
//! integer kernels). An engine's [`Backend`] is one of them (every [`Arith`] is a [`Backend`]) or `AnyPrecision`,
//! which holds both and picks one per model.
//!
//! The traits are public but unnameable outside the crate (a private module), so no other crate implements them.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::Model;
use crate::config::IN_FEATURES;
use crate::error::Error;
use crate::geometry::{Block, Geometry};
use crate::head::Agents;
use crate::kernels::Kernel;
use crate::observer::Observer;
use crate::output::{AgentForecast, Counters};
use crate::preprocess::Frame;
use crate::scene::Scene;

/// One forecast's inputs: the kernel, the model, the scene and the observer.
pub struct Job<'a, 'o, K, O, const SP: usize, const SI: usize> {
    /// The products' implementation.
    pub kernel: &'a K,
    /// The model (its capacities already checked).
    pub model: &'a Model<'a>,
    /// The scene (not yet validated).
    pub scene: &'a Scene<SP, SI>,
    /// Receives every activation.
    pub obs: &'o mut O,
}

/// What an engine runs a forecast with, for `P` points, `V` voxels, row width `W` and head width `H`.
pub trait Backend<const P: usize, const V: usize, const W: usize, const H: usize>: Sized {
    /// Every buffer zeroed (`const`, so that an engine can initialise a `static`).
    const ZERO: Self;

    /// The most int8 activation bits (`act_bits`) it runs: 12 or 8 (its activation word), 0 for float only.
    const MAX_ACT_BITS: u32;

    /// Refuses a model this backend cannot run (before any work).
    fn accepts(model: &Model<'_>) -> Result<(), Error>;

    /// Runs the forecast pipeline on `geo` (the engine's geometry) into the forecast slots `out`.
    fn run<K: Kernel, O: Observer, const I: usize, const NS: usize, const SP: usize, const SI: usize>(
        &mut self,
        geo: &mut Geometry<P, I, V>,
        out: &mut [AgentForecast],
        job: Job<'_, '_, K, O, SP, SI>,
    ) -> Result<(Counters, Frame), Error>;
}

/// The arithmetic of one number format (the steps of the pipeline that depend on it).
pub trait Arith<const P: usize, const V: usize, const W: usize, const H: usize>: Sized {
    /// Every buffer zeroed.
    const ZERO: Self;

    /// As [`Backend::MAX_ACT_BITS`].
    const MAX_ACT_BITS: u32;

    /// Refuses a model of another number format.
    fn accepts(model: &Model<'_>) -> Result<(), Error>;

    /// Stores the input features of point `i` (MODEL.md 2.7), as preprocessing computes them.
    fn input(&mut self, model: &Model<'_>, i: usize, f: &[f32; IN_FEATURES]);

    /// Reports the stored input features of the first `n` points to `obs` (as f32 values).
    fn observe_input<O: Observer>(&self, model: &Model<'_>, n: usize, obs: &mut O);

    /// Runs block `geo.b` (spatial and temporal modules) on its plan; returns the ball-query neighbours kept.
    fn block<K: Kernel, O: Observer, const NS: usize>(
        &mut self,
        k: &K,
        m: &Model<'_>,
        geo: Block<'_, P, V>,
        obs: &mut O,
    ) -> usize;

    /// Runs the head on the last block's output; returns the number of forecast agents.
    fn head<K: Kernel, O: Observer>(
        &mut self,
        k: &K,
        m: &Model<'_>,
        ag: Agents<'_, '_>,
        obs: &mut O,
    ) -> Result<usize, Error>;
}
