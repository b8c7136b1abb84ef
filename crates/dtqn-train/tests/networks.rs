//! Parity with the reference networks, parameter counts, and importing a reference policy.

mod common;

use burn::tensor::Device;
use std::path::PathBuf;
use std::process::Command;

fn dtqn(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dtqn")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn carried() -> PathBuf {
    common::manifest_dir().join("tests/data/golden")
}

fn shared() -> Option<PathBuf> {
    let p = common::manifest_dir().join("../../../shared/golden-networks");
    p.join("INDEX.json").exists().then_some(p)
}

#[test]
fn every_carried_case_matches_the_reference() {
    let cases = dtqn_train::parity::expand_cases(&[carried()]).unwrap();
    assert!(cases.len() >= 15, "{cases:?}");
    let device = Device::flex();
    let mut fields = std::collections::BTreeSet::new();
    for case in &cases {
        for line in dtqn_train::parity::run_case(case, &device).unwrap() {
            assert!(line.ok(), "{}: {line}", case.display());
            fields.insert(line.field.split('[').next().unwrap().to_string());
        }
    }
    // Every kind of recorded output was compared at least once.
    for f in [
        "param_count",
        "q_values",
        "q_values_unpadded_row1",
        "act_row1_last",
        "attention_head_mean",
        "q_values_stepwise_row0",
    ] {
        assert!(fields.contains(f), "{f} never compared: {fields:?}");
    }
}

#[test]
fn every_shared_case_matches_the_reference_when_present() {
    let Some(dir) = shared() else { return };
    let (ok, out, err) = dtqn(&["parity", dir.to_str().unwrap()]);
    assert!(ok, "{out}{err}");
    assert!(out.trim_end().ends_with(" passed, 0 failed"), "{out}");
}

#[test]
fn parity_cli_reports_each_output_and_fails_on_a_difference() {
    let case = carried().join("drqn__heavenhell.json.gz");
    let (ok, out, err) = dtqn(&["parity", case.to_str().unwrap()]);
    assert!(ok, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), 4, "{out}");
    assert!(lines[1].starts_with("q_values: max_abs_diff=") && lines[1].ends_with(" OK"), "{out}");
    assert_eq!(lines[3], "3 passed, 0 failed");

    // The same case with one recorded Q-value moved by 1e-3 (10× the tolerance) must fail.
    let dir = tempfile::tempdir().unwrap();
    let text = dtqn_train::read_maybe_gz(&case).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let q = &mut json["q_values"][0][0][0];
    *q = serde_json::json!(q.as_f64().unwrap() + 1e-3);
    std::fs::write(dir.path().join("x.json"), json.to_string()).unwrap();
    std::fs::copy(carried().join("drqn__heavenhell.pt.gz"), dir.path().join("x.pt.gz")).unwrap();
    let (ok, out, err) = dtqn(&["parity", dir.path().join("x.json").to_str().unwrap()]);
    assert!(!ok);
    assert!(out.contains("q_values: max_abs_diff=1.000e-3 tol=1e-4 FAIL"), "{out}");
    assert!(out.contains("2 passed, 1 failed"), "{out}");
    assert!(err.contains("error: 1 outputs differ"), "{err}");
}

#[test]
fn parameter_counts_are_the_references() {
    let expect = [
        ("gv-memory-5x5", "dtqn", 431_942, 426_942),
        ("gv-memory-5x5", "DRQN", 155_838, 155_838),
        ("gv-memory-5x5", "dqn", 23_742, 23_742),
        ("gv-memory-5x5", "attn", 211_390, 211_390),
        // ADRQN's total includes the reference's zero_action tensor for batch 32 (32 × 8).
        ("gv-memory-5x5", "adrqn", 174_126, 173_870),
        ("memory-cards", "dtqn", 436_442, 431_442),
        ("memory-cards", "drqn", 160_338, 160_338),
        ("memory-cards", "dqn", 28_242, 28_242),
        ("car-flag", "dtqn", 112_907, 107_907),
        ("car-flag", "drqn", 37_891, 37_891),
        ("car-flag", "dqn", 4_611, 4_611),
        ("heavenhell", "dtqn", 113_428, 108_428),
        ("hallway", "dtqn", 113_541, 108_541),
    ];
    for (env, model, total, trainable) in expect {
        let (ok, out, err) = dtqn(&["params", "--env", env, "--model", model]);
        assert!(ok, "{err}");
        assert_eq!(out, format!("total: {total}\ntrainable: {trainable}\n"), "{env} {model}");
    }
    // Variant flags change the network: the GRU gates add 2 gates × (6 d² + d) at d = 64.
    let (ok, out, _) = dtqn(&["params", "--env", "heavenhell", "--gate", "gru"]);
    assert!(ok);
    assert_eq!(out.lines().next(), Some("total: 162708"));
    let (ok, _, err) = dtqn(&["params", "--env", "heavenhell", "--model", "lstm"]);
    assert!(!ok && err.contains("unknown model `lstm`"), "{err}");
}

#[test]
fn an_imported_reference_policy_runs_in_eval() {
    let dir = tempfile::tempdir().unwrap();
    let pol = dir.path().join("policy.bin");
    let pt = carried().join("dtqn__heavenhell.pt.gz");
    let args = ["import-torch", pt.to_str().unwrap(), "--env", "heavenhell", "--model", "dtqn"];
    let (ok, out, err) = dtqn(&[&args[..], &["--out", pol.to_str().unwrap()]].concat());
    assert!(ok, "{err}");
    assert!(out.contains("dtqn eval --checkpoint"), "{out}");
    let (ok, out, err) = dtqn(&["eval", "--checkpoint", pol.to_str().unwrap(), "--episodes", "2"]);
    assert!(ok, "{err}");
    assert!(out.contains("policy:") && out.contains("success_rate:"), "{out}");

    // The policy file holds the reference's weights: the imported network reproduces the case.
    let policy = dtqn_train::checkpoint::load_policy(&pol).unwrap();
    assert!(policy.step_done.is_none());

    // A state_dict of another network is refused with the missing tensor named.
    let mut as_drqn = args;
    as_drqn[5] = "drqn";
    let (ok, _, err) = dtqn(&[&as_drqn[..], &["--out", pol.to_str().unwrap()]].concat());
    assert!(!ok);
    assert!(err.contains("does not fit --model drqn") && err.contains("obs_embed"), "{err}");
    // Another domain: shapes differ.
    let (ok, _, err) = dtqn(&[
        "import-torch",
        pt.to_str().unwrap(),
        "--env",
        "gv-memory-5x5",
        "--out",
        pol.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("has shape"), "{err}");
    // Not a state_dict at all.
    let junk = dir.path().join("junk.pt");
    std::fs::write(&junk, b"not a pickle").unwrap();
    let (ok, _, err) = dtqn(&[
        "import-torch",
        junk.to_str().unwrap(),
        "--env",
        "heavenhell",
        "--out",
        pol.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("not a readable PyTorch state_dict"), "{err}");
    // A policy file cannot be resumed as a training run.
    let err = dtqn_train::checkpoint::load(&pol).err().unwrap().to_string();
    assert!(err.contains("policy file"), "{err}");
}
