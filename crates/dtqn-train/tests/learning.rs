//! DTQN learns the tiny memory task; a memoryless agent cannot beat chance on it.
//!
//! The cue corridor shows a cue (1 or 2), three blank observations, then a query; answering the
//! cue is +1 and success. Without memory the query looks the same whatever the cue, so any
//! policy succeeds on the episodes whose cue happens to match its fixed answer: chance level 0.5.

mod common;

use dtqn_train::config::ModelKind;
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
    // The summary names the route and the kernels the run's bits depend on.
    let finished = std::fs::read_to_string(dir.path().join("finished.json")).unwrap();
    let finished: serde_json::Value = serde_json::from_str(&finished).unwrap();
    let path = finished["update_path"].as_str().expect("finished.json names its update path");
    let isa = dtqn_fused::kernel_isa();
    assert!(path == format!("fused CPU passes (dtqn-fused, {isa} kernels)"), "{path}");
}

#[test]
fn memoryless_agent_stays_at_chance_level() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common::tiny(2_000);
    cfg.model = ModelKind::Dqn; // one observation, no memory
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

#[test]
fn every_dtqn_variant_trains_without_nan_and_reduces_the_loss() {
    use dtqn_model::gate::GateKind;
    use dtqn_model::position::PositionKind;
    use dtqn_model::transformer::LayerOrder;
    type Variant = (&'static str, fn(&mut dtqn_train::RunConfig));
    let variants: [Variant; 6] = [
        ("gru", |c| c.network.gate = GateKind::Gru),
        ("gru-gtrxl", |c| {
            c.network.gate = GateKind::Gru;
            c.network.gate_sharing = dtqn_model::dtqn::GateSharing::PerLayerGtrxl;
            c.network.n_layers = 2;
        }),
        ("identity", |c| c.network.layer_order = LayerOrder::IdentityMap),
        ("sin", |c| c.network.position = PositionKind::Sinusoidal),
        ("none", |c| c.network.position = PositionKind::None),
        ("last-only", |c| c.train.intermediate_q = false),
    ];
    for (name, apply) in variants {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = common::tiny(1_200);
        // The corridor's episodes (5 steps) are all shorter than k (6), so every window of the
        // reference's DTQN prefill is in its shifted layout (a padding observation beside each
        // episode's last, rewarding transition): 500 conflicting windows in this 1,700-window
        // buffer. This test is about each variant's update, so it uses aligned prefill windows.
        cfg.train.prefill = dtqn_train::config::PrefillMode::Aligned;
        apply(&mut cfg);
        train(
            &cfg,
            dir.path(),
            &TrainOptions { progress: Progress::Quiet, ..TrainOptions::default() },
        )
        .unwrap();
        let losses: Vec<dtqn_analysis::LossRecord> =
            dtqn_analysis::read_csv(&dir.path().join("losses.csv")).unwrap();
        assert!(
            losses.iter().all(|l| l.td_error.is_finite() && l.q_mean.is_finite()),
            "{name}: {losses:?}"
        );
        // Row 0 is the first update's loss; the later rows are means of the last 100 updates.
        assert!(losses.last().unwrap().td_error < losses[0].td_error, "{name}: {losses:?}");
    }
}

/// Trains `cfg` quietly in a fresh directory and returns its loss rows.
fn losses_of(
    cfg: &dtqn_train::RunConfig,
) -> (Vec<dtqn_analysis::LossRecord>, Vec<dtqn_analysis::EvalRecord>) {
    let dir = tempfile::tempdir().unwrap();
    let s = train(
        cfg,
        dir.path(),
        &TrainOptions { progress: Progress::Quiet, ..TrainOptions::default() },
    )
    .unwrap();
    (dtqn_analysis::read_csv(&dir.path().join("losses.csv")).unwrap(), s.evaluations)
}

#[test]
fn every_baseline_trains_through_the_same_trainer() {
    use dtqn_baselines::DarqnInput;
    let runs: [(&str, ModelKind, DarqnInput); 6] = [
        ("dqn", ModelKind::Dqn, DarqnInput::Weights),
        ("drqn", ModelKind::Drqn, DarqnInput::Weights),
        ("adrqn", ModelKind::Adrqn, DarqnInput::Weights),
        ("darqn", ModelKind::Darqn, DarqnInput::Weights),
        ("darqn-weighted", ModelKind::Darqn, DarqnInput::Weighted),
        ("attn", ModelKind::Attn, DarqnInput::Weights),
    ];
    for (name, model, input) in runs {
        let mut cfg = common::tiny(1_200);
        cfg.model = model;
        cfg.baselines.darqn_input = input;
        let (losses, _) = losses_of(&cfg);
        assert!(
            losses.iter().all(|l| l.td_error.is_finite() && l.q_mean.is_finite()),
            "{name}: {losses:?}"
        );
        // The TD error is not monotone (it rises while the Q-values grow towards the rewards,
        // and DQN keeps the irreducible error of a cue it cannot see): its lowest value over the
        // second half of the run must be below both of the first two periods'.
        let late = losses[losses.len() / 2..].iter().map(|l| l.td_error).fold(f64::MAX, f64::min);
        let early = losses[0].td_error.min(losses[1].td_error);
        assert!(late < early, "{name}: {losses:?}");
    }
}

/// DRQN's memory is its LSTM state, carried through the episode while acting: it solves the task
/// too (ATTN, without LayerNorm, stays near chance at this budget; only its smoke run is tested).
#[test]
fn drqn_solves_the_cue_corridor() {
    let mut cfg = common::tiny(2_000);
    cfg.model = ModelKind::Drqn;
    cfg.eval.episodes = 50;
    let (_, evals) = losses_of(&cfg);
    let last = evals.last().unwrap();
    assert!(last.success_rate >= 0.9, "{evals:?}");
}
