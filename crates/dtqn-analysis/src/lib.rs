//! Records that training runs write, and the functions that read and summarise them.
//!
//! Invariant: no burn. The trainer writes [`EvalRecord`]s to `results.csv` and [`LossRecord`]s
//! to `losses.csv` through this crate, so the writer and every reader share one schema.

pub mod schema;

pub use schema::{EvalRecord, LossRecord, RunningMean, read_csv, truncate_csv_after_step};
