//! The training loop does what the reference's does around prefill and divergence: the prefill
//! windows have the reference layout of the network's family, training starts with a fresh
//! episode, and a non-finite gradient norm stops the run with its files intact.

mod common;

use dtqn_replay::{SequenceBatch, WindowLayout};
use dtqn_train::config::{ModelKind, PrefillMode};
use dtqn_train::progress::Progress;
use dtqn_train::{TrainOptions, train};
use std::process::Command;

/// Trains `model` on the corridor (5-step episodes) with 503 prefill steps, so prefill ends
/// three steps into an episode, and stops after training step 0 (checkpointed).
fn after_first_step(model: ModelKind, prefill: PrefillMode) -> dtqn_train::checkpoint::Snapshot {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common::tiny(10);
    cfg.model = model;
    cfg.train.prefill_steps = 503;
    cfg.train.prefill = prefill;
    let opts = TrainOptions {
        progress: Progress::Quiet,
        stop_after_step: Some(0),
        ..TrainOptions::default()
    };
    train(&cfg, dir.path(), &opts).unwrap();
    dtqn_train::checkpoint::load(&dir.path().join("checkpoint.bin")).unwrap()
}

fn window(snap: &dtqn_train::checkpoint::Snapshot, i: usize) -> SequenceBatch {
    let mut b = SequenceBatch::default();
    snap.replay.gather_into(&[i], &mut b);
    b
}

#[test]
fn reference_prefill_then_a_fresh_episode() {
    for model in [ModelKind::Dtqn, ModelKind::Drqn] {
        let snap = after_first_step(model, PrefillMode::Reference);
        // One training step taken, in a new episode (not the fourth step of the open one).
        assert_eq!(snap.episode.t, 1, "{model:?}");
        let newest = window(&snap, snap.replay.len() - 1);
        assert_eq!(newest.episode_lengths, vec![1], "{model:?}");
        assert_eq!(newest.dones[0], 0.0, "training windows are aligned: {newest:?}");
        // The second step of the first prefill episode, in the family's reference layout.
        let w = window(&snap, 1);
        assert_eq!(w.episode_lengths, vec![2]);
        match model.reference_prefill_layout() {
            WindowLayout::ShiftedByOne => {
                // Position 0: o_0 beside the padding transition; position 2: PAD beside step 1.
                assert_eq!((w.dones[0], w.rewards[0]), (1.0, 0.0), "{w:?}");
                assert_eq!(w.obs[2..], vec![w.obs[5]; 4][..], "{w:?}");
                assert_eq!((w.next_obs[0], w.next_obs[1]), (w.obs[5], w.obs[1]), "{w:?}");
            }
            WindowLayout::NewestFirst => {
                // Position 0 holds step 1's transition, the rest is padding.
                assert_eq!(w.dones[1..], [1.0; 5], "{w:?}");
                assert_ne!(w.next_obs[0], w.next_obs[1], "{w:?}");
            }
            WindowLayout::Aligned => unreachable!(),
        }
    }
    // The aligned form: the open prefill episode goes on, windows aligned.
    let snap = after_first_step(ModelKind::Dtqn, PrefillMode::Aligned);
    assert_eq!(snap.episode.t, 4);
    let w = window(&snap, 1);
    assert_eq!(w.dones[0], 0.0, "{w:?}");
}

#[test]
fn a_diverging_run_stops_with_its_files_intact() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = common::tiny(200);
    // An absurd learning rate: after the first update the parameters are ~1e30 and the next
    // forward overflows.
    cfg.train.lr = 1e30;
    cfg.eval.period = 1;
    let cfg_path = dir.path().join("cfg.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let out = dir.path().join("run");
    let run = |resume: bool| {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_dtqn"));
        cmd.args(["train", "--preset", "demo", "-q", "--config"])
            .arg(&cfg_path)
            .arg("--out")
            .arg(&out);
        if resume {
            cmd.arg("--resume");
        }
        cmd.output().unwrap()
    };
    let first = run(false);
    let err = String::from_utf8_lossy(&first.stderr).into_owned();
    assert!(!first.status.success(), "{err}");
    let line = err.lines().find(|l| l.contains("gradient norm")).unwrap_or_else(|| panic!("{err}"));
    assert!(line.starts_with("error: step ") && !err.contains("panicked"), "{err}");
    let step: u64 = line["error: step ".len()..].split(':').next().unwrap().parse().unwrap();
    assert!(step >= 1, "{line}");
    // Every evaluation before the failing step was written and checkpointed.
    let rows = std::fs::read_to_string(out.join("results.csv")).unwrap();
    assert_eq!(rows.lines().count() as u64, 1 + step, "{rows}");
    let snap = dtqn_train::checkpoint::load(&out.join("checkpoint.bin")).unwrap();
    assert_eq!(snap.step_done, step - 1);
    assert!(!out.join("finished.json").exists());
    // --resume continues from that checkpoint (and diverges again at the same step).
    let again = run(true);
    let err2 = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success());
    assert!(err2.contains(&format!("error: step {step}: the gradient norm")), "{err2}");
    assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap(), rows);
}
