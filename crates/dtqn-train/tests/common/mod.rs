//! Shared helpers for the trainer tests.
#![allow(dead_code)]

use dtqn_model::DtqnConfig;
use dtqn_train::config::ExplorationConfig;
use dtqn_train::schedule::ScheduleKind;
use dtqn_train::{RunConfig, paper_config};

/// A small, fast DTQN run on the cue corridor (delay 3): a few seconds in the test profile; lr 3e-3 solves it
/// by step 1,000 on seeds 1-3 (1e-3 needed 1,600 to over 5,000 steps).
pub fn tiny(steps: u64) -> RunConfig {
    let mut c = paper_config("cue-corridor").unwrap();
    c.steps = steps;
    c.network = DtqnConfig { d_model: 16, n_heads: 2, n_layers: 1, ..DtqnConfig::default() };
    c.train.prefill_steps = 500;
    c.train.context_len = 6;
    c.train.buffer_capacity = 10_000;
    c.train.lr = 3e-3;
    c.train.target_update_period = 100;
    c.exploration = ExplorationConfig {
        schedule: ScheduleKind::Linear,
        start: 1.0,
        end: 0.05,
        duration: Some(800),
        repeat: 0.0,
    };
    c.eval.period = 200;
    c.eval.episodes = 20;
    c
}

/// results.csv without the `hours` column (the only one allowed to differ between runs).
pub fn results_without_hours(dir: &std::path::Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let hours = header.iter().position(|h| *h == "hours").unwrap();
    text.lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != hours)
                .map(|(_, v)| v.to_string())
                .collect()
        })
        .collect()
}

/// This package's directory, read at run time (cargo sets `CARGO_MANIFEST_DIR` for the tests it
/// runs) so that a test binary reused from another checkout sharing the target directory reads
/// this checkout's data; the compile-time value is the fallback.
pub fn manifest_dir() -> std::path::PathBuf {
    std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")))
}
