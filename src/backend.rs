//! The seam between the engine's pipeline ([`crate::engine`], written once) and the arithmetic of one precision:
//! a backend owns the activation buffers of its number format and computes the layers; the geometry
//! ([`crate::geometry`]) and the pipeline around it are shared. Two backends implement it: [`crate::float::Float`]
//! (f32 and f16 models, the reference) and [`crate::quant::engine::Int8`] (int8 models, tiled integer kernels);
//! [`crate::engine::AnyPrecision`] picks one of the two per model.
//!
//! The trait is public but unnameable outside the crate (a private module), so no other crate implements it.
#![deny(clippy::unwrap_used, clippy::expect_used, clippy::panic, clippy::indexing_slicing)]

use crate::blob::Model;
use crate::config::IN_FEATURES;
use crate::error::Error;
use crate::geometry::Block;
use crate::head::Agents;
use crate::kernels::Kernel;
use crate::observer::Observer;

/// The arithmetic of one number format for an engine of `P` points, `V` voxels, row width `W` and head width `H`.
pub trait Backend<const P: usize, const V: usize, const W: usize, const H: usize>: Sized {
    /// The backend with every buffer zeroed (`const`, so that an engine can initialise a `static`).
    const ZERO: Self;

    /// Refuses a model this backend cannot run (before any work).
    fn accepts(model: &Model<'_>) -> Result<(), Error>;

    /// Stores the input features of point `i` (MODEL.md 2.7), as preprocessing computes them.
    fn input(&mut self, model: &Model<'_>, i: usize, f: &[f32; IN_FEATURES]);

    /// Reports the stored input features of the first `n` points to `obs` (as f32 values).
    fn observe_input<O: Observer>(&self, model: &Model<'_>, n: usize, obs: &mut O);

    /// Runs block `geo.b` (spatial and temporal modules) on its plan; returns the ball-query neighbours kept.
    fn block<K: Kernel, O: Observer, const NS: usize>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        geo: Block<'_, P, V>,
        obs: &mut O,
    ) -> usize;

    /// Runs the head on the last block's output; returns the number of forecast agents.
    fn head<K: Kernel, O: Observer>(
        &mut self,
        kernel: &K,
        model: &Model<'_>,
        agents: Agents<'_, '_>,
        obs: &mut O,
    ) -> Result<usize, Error>;
}
