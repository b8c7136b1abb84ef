//! DTQN learns the tiny memory task; a memoryless agent cannot beat chance on it.
//!
//! The cue corridor shows a cue (1 or 2), three blank observations, then a query; answering the
//! cue is +1 and success. Without memory the query looks the same whatever the cue, so any
//! policy succeeds on the episodes whose cue happens to match its fixed answer: chance level 0.5.

mod common;

use dtqn_train::progress::Progress;
use dtqn_train::{TrainOptions, train};

#[test]
fn dtqn_solves_the_cue_corridor() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common::tiny(2_000);
    cfg.eval.episodes = 50;
    let s = train(
        &cfg,
        dir.path(),
        &TrainOptions { progress: Progress::Quiet, ..TrainOptions::default() },
    )
    .unwrap();
    let last = s.evaluations.last().unwrap();
    assert!(last.success_rate >= 0.9, "final success {} ({:?})", last.success_rate, s.evaluations);
    assert!(dir.path().join("finished.json").exists());
}

#[test]
fn memoryless_agent_stays_at_chance_level() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common::tiny(2_000);
    cfg.train.context_len = 1; // DQN-style: one observation, no memory
    cfg.eval.episodes = 50;
    let s = train(
        &cfg,
        dir.path(),
        &TrainOptions { progress: Progress::Quiet, ..TrainOptions::default() },
    )
    .unwrap();
    for r in &s.evaluations {
        // 50 episodes at p = 0.5: 0.72 is more than 3 standard deviations above chance.
        assert!(r.success_rate <= 0.72, "step {}: {}", r.step, r.success_rate);
    }
    let late: Vec<f64> = s.evaluations.iter().rev().take(5).map(|r| r.success_rate).collect();
    let mean = late.iter().sum::<f64>() / late.len() as f64;
    assert!(mean < 0.65, "{late:?}");
}
