//! `tpcn-tools`: the std side of tpcn: dataset format, importers, synthetic scenes, converter, evaluation.
#![forbid(unsafe_code)]

pub mod bench;
pub mod calib;
pub mod convert;
pub mod dataset;
mod error;
pub mod eval;
pub mod forecast;
pub mod import;
pub mod inspect;
pub mod jitter;
pub mod metrics;
pub mod plot;
pub mod predict;
pub mod progress;
pub mod reliability;
pub mod synth;
pub mod weights;
