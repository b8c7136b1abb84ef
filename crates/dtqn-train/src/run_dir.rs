//! The layout of a run directory: every file name the trainer, `reproduce`, `slurm` and the
//! plots read or write, in one place.

/// The resolved configuration.
pub const CONFIG: &str = "config.toml";
/// One row per evaluation.
pub const RESULTS: &str = "results.csv";
/// One row per evaluation period.
pub const LOSSES: &str = "losses.csv";
/// The latest checkpoint.
pub const CHECKPOINT: &str = "checkpoint.bin";
/// Each start of the run (the first, every resume and extension): its first step and update
/// path (`trainer::starts`).
pub const STARTS: &str = "starts.json";
/// Written when the run completed.
pub const FINISHED: &str = "finished.json";
/// The configuration `reproduce` (or a Slurm array) asked for, before resolution.
pub const REQUESTED: &str = "requested.toml";
/// The output of a `dtqn train` that `reproduce` started.
pub const TRAIN_LOG: &str = "train.log";
/// The small files that describe a finished run completely for figures and tables: what may be
/// committed so that `reproduce --plot-only` redraws a figure elsewhere (never the checkpoint).
pub const SMALL_FILES: [&str; 5] = [CONFIG, RESULTS, LOSSES, STARTS, FINISHED];
