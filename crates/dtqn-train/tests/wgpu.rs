//! The GPU code path (`--features wgpu`), on whatever adapter wgpu finds: Mesa's software Vulkan
//! driver in CI, a real GPU in `cargo xtask gpu-check`. Run:
//! `cargo test -p dtqn-train --features wgpu --test wgpu`.
#![cfg(feature = "wgpu")]

mod common;

use dtqn_train::config::ExplorationConfig;
use dtqn_train::device::DeviceChoice;
use dtqn_train::progress::Progress;
use dtqn_train::{TrainOptions, train};
use std::path::Path;

#[test]
fn carried_parity_cases_pass_on_wgpu() {
    let dir = common::manifest_dir().join("tests/data/golden");
    let cases = dtqn_train::parity::expand_cases(&[dir]).unwrap();
    assert!(cases.len() >= 15);
    let device = DeviceChoice::Wgpu.device().unwrap();
    let mut compared = 0;
    for case in &cases {
        for line in dtqn_train::parity::run_case(case, &device).unwrap() {
            assert!(line.ok(), "{} on wgpu: {line}", case.display());
            compared += 1;
        }
    }
    assert!(compared >= 60, "{compared} outputs compared");
}

/// The reference agents' update steps (the carried update cases) on the GPU path: autodiff on
/// wgpu (the fused update is CPU-only), against the same tolerances as on flex.
#[test]
fn carried_update_cases_pass_on_wgpu() {
    use dtqn_train::parity_update::{Sabotage, UpdatePath, run_update_case};
    let device = DeviceChoice::Wgpu.device().unwrap();
    let dir = common::manifest_dir().join("tests/data/golden-updates");
    for case in ["dtqn__heavenhell", "drqn__heavenhell", "dqn__car_flag"] {
        let path = dir.join(format!("{case}.json.gz"));
        let (lines, _) =
            run_update_case(&path, &device, &[UpdatePath::Autodiff], Sabotage::None).unwrap();
        assert_eq!(lines.len(), 30, "{case}");
        for line in &lines {
            assert!(line.ok(), "{case} on wgpu: {line}");
        }
    }
}

/// One column of losses.csv as numbers.
fn column(dir: &Path, name: &str) -> Vec<f64> {
    let text = std::fs::read_to_string(dir.join("losses.csv")).unwrap();
    let mut lines = text.lines();
    let i = lines.next().unwrap().split(',').position(|h| h == name).unwrap();
    lines.map(|l| l.split(',').nth(i).unwrap().parse().unwrap()).collect()
}

/// With ε held at 1 the network never chooses an action, so both backends see the same
/// episodes and the same sampled batches: their TD errors, gradient norms and Q statistics must
/// then agree to float tolerance over every evaluation period.
#[test]
fn short_training_run_on_wgpu_agrees_with_flex() {
    let (flex, wgpu) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut cfg = common::tiny(300);
    cfg.exploration = ExplorationConfig::linear(1.0, 1.0, 1);
    cfg.eval.period = 100;
    cfg.eval.episodes = 2;
    let quiet = TrainOptions { progress: Progress::Quiet, ..TrainOptions::default() };
    train(&cfg, flex.path(), &quiet).unwrap();
    cfg.device = DeviceChoice::Wgpu;
    train(&cfg, wgpu.path(), &quiet).unwrap();
    assert!(wgpu.path().join("finished.json").exists());
    for name in ["td_error", "grad_norm", "q_max", "q_mean", "q_min", "target_mean"] {
        let (a, b) = (column(flex.path(), name), column(wgpu.path(), name));
        assert_eq!(a.len(), 3, "{name}: {a:?}");
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert!(x.is_finite() && y.is_finite(), "{name}: {x} vs {y}");
            let tol = 1e-3 * x.abs().max(y.abs()).max(1e-2);
            assert!((x - y).abs() <= tol, "{name}: flex {x} vs wgpu {y} ({a:?} / {b:?})");
        }
    }
}
