//! Records that training runs write, and the functions that read, aggregate and draw them.
//!
//! Invariant: no burn. The trainer writes [`EvalRecord`]s to `results.csv` and [`LossRecord`]s
//! to `losses.csv` through this crate, so the writer and every reader share one schema.
//!
//! * [`aggregate`] — align evaluation steps across seeds, mean and standard error, final
//!   success rates;
//! * [`plot`] — learning curves with error bands, heatmaps, attention bars (PNG and SVG);
//! * [`table`] — Markdown and LaTeX tables, the aggregated CSV behind a figure;
//! * [`stem`] — the file names written under an output stem.

pub mod aggregate;
pub mod plot;
pub mod schema;
pub mod stem;
pub mod table;

pub use aggregate::{
    AggPoint, Metric, Milestones, aggregate, final_success, mean_stderr, milestones,
};
pub use schema::{
    EvalRecord, LossRecord, RunningMean, SchemaError, read_csv, read_eval_log,
    read_reference_results, truncate_csv_after_step,
};
