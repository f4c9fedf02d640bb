//! `tpcn-tools`: the std side of tpcn: dataset format, importers, synthetic scenes, converter, evaluation.
#![forbid(unsafe_code)]

pub mod dataset;
pub mod import;
pub mod metrics;
pub mod synth;
