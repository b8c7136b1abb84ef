//! The DTQN trainer: configuration, the training loop, evaluation, logging, checkpoints, and the
//! `dtqn` command line.
//!
//! The only crate that touches devices, files and the command line. The loop in [`trainer`] is
//! generic over [`dtqn_model::QNetwork`]; [`config::RunConfig`] says which network to build.

pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod device;
pub mod progress;
pub mod render;
pub mod schedule;
pub mod trainer;

pub use config::{RunConfig, paper_config, preset};
pub use trainer::{TrainOptions, TrainSummary, train};
