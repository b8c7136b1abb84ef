//! Update parity: the reference agents' own `train()` steps (`../shared/golden-updates`, five of
//! its cases carried in `tests/data/golden-updates`) replayed with the trainer's update on both
//! update paths, and proof that the comparison fails when the update is wrong.

mod common;

use burn::tensor::Device;
use dtqn_train::parity::ParityLine;
use dtqn_train::parity_update::{Sabotage, UpdatePath, run_update_case};
use std::path::PathBuf;

fn carried(case: &str) -> PathBuf {
    common::manifest_dir().join("tests/data/golden-updates").join(format!("{case}.json.gz"))
}

fn run(case: &str, paths: &[UpdatePath], sabotage: Sabotage) -> (Vec<ParityLine>, Vec<String>) {
    run_update_case(&carried(case), &Device::flex(), paths, sabotage).unwrap()
}

fn failed(lines: &[ParityLine]) -> Vec<String> {
    lines.iter().filter(|l| !l.ok()).map(|l| l.to_string()).collect()
}

#[test]
fn carried_update_cases_pass_on_both_paths() {
    let both = [UpdatePath::Fused, UpdatePath::Autodiff];
    for case in [
        "dtqn__heavenhell",
        "dtqn_gru_identity__heavenhell",
        "drqn__heavenhell",
        "attn__gridverse",
        "dqn__car_flag",
    ] {
        let (lines, notes) = run(case, &both, Sabotage::None);
        assert!(failed(&lines).is_empty(), "{case}: {:#?}", failed(&lines));
        // 8 statistics × 3 steps, 2 gradient lines, 2 lines per parameter snapshot × 2.
        let per_path = 8 * 3 + 2 + 4;
        let fused = lines.iter().filter(|l| l.field.starts_with("fused/")).count();
        let autodiff = lines.iter().filter(|l| l.field.starts_with("autodiff/")).count();
        assert_eq!(autodiff, per_path, "{case}");
        if case == "dqn__car_flag" {
            // DQN has no fused update: said in a note, not silently passed.
            assert_eq!((fused, notes.len()), (0, 1), "{case}: {notes:?}");
        } else {
            assert_eq!((fused, notes.len()), (per_path, 0), "{case}: {notes:?}");
        }
    }
}

/// The DTQN case clips (its step-1 gradient norm is 2.8), so each deliberate error changes
/// something the check compares; each must make it fail, on both paths.
#[test]
fn a_wrong_update_fails_the_check() {
    for path in [UpdatePath::Fused, UpdatePath::Autodiff] {
        let expect = |sabotage: Sabotage, needle: &str| {
            let (lines, _) = run("dtqn__heavenhell", &[path], sabotage);
            let bad = failed(&lines);
            assert!(
                bad.iter().any(|l| l.contains(needle)),
                "{path:?} {sabotage:?}: expected a failing `{needle}` line, got {bad:#?}"
            );
        };
        expect(Sabotage::PolicyAsTarget, "step1.target_mean");
        expect(Sabotage::NoClip, "grads_step1");
        expect(Sabotage::AdamEpsilon1e5, "param_change_step1");
    }
}

#[test]
fn every_shared_update_case_passes_when_present() {
    let dir = common::manifest_dir().join("../../../shared/golden-updates");
    if !dir.join("INDEX.json").exists() {
        eprintln!("note: {} not present; the carried cases above are the check", dir.display());
        return;
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dtqn"))
        .args(["parity", dir.to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.trim_end().ends_with(" passed, 0 failed"), "{text}");
    // Thirteen cases: every one reported.
    assert_eq!(text.lines().filter(|l| l.ends_with(".json")).count(), 13, "{text}");
}

#[test]
fn parity_cli_runs_update_cases_and_reports_one_line_per_output() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dtqn"))
        .args(["parity", carried("dqn__car_flag").to_str().unwrap()])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines[0].starts_with("note: fused:"), "{text}");
    assert!(
        lines[1].starts_with("autodiff/step1.td_error: max_abs_diff=") && lines[1].ends_with(" OK"),
        "{text}"
    );
    assert_eq!(*lines.last().unwrap(), "30 passed, 0 failed", "{text}");
}
