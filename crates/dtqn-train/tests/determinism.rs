//! Same config and seed on the CPU backend give identical logs (except wall-clock hours);
//! a killed run resumed from its checkpoint gives the logs of an uninterrupted run.

mod common;

use dtqn_train::progress::Progress;
use dtqn_train::{TrainOptions, train};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn quiet() -> TrainOptions {
    TrainOptions { progress: Progress::Quiet, ..TrainOptions::default() }
}

#[test]
fn same_seed_same_results_other_seed_other_results() {
    let (a, b, c) =
        (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let cfg = common::tiny(600);
    train(&cfg, a.path(), &quiet()).unwrap();
    train(&cfg, b.path(), &quiet()).unwrap();
    let mut other = cfg.clone();
    other.seed = 2;
    train(&other, c.path(), &quiet()).unwrap();
    assert_eq!(common::results_without_hours(a.path()), common::results_without_hours(b.path()));
    let la = std::fs::read_to_string(a.path().join("losses.csv")).unwrap();
    assert_eq!(la, std::fs::read_to_string(b.path().join("losses.csv")).unwrap());
    assert_ne!(la, std::fs::read_to_string(c.path().join("losses.csv")).unwrap());
}

/// Also for the recurrent networks, whose acting state (LSTM state, previous action) is part of
/// the checkpoint, with tail windows, whose list of episode ends is part of the buffer, and with
/// action repeat, whose previous action the resumed run reads back from the buffer.
#[test]
fn resumed_run_equals_uninterrupted_run_in_process() {
    use dtqn_train::config::ModelKind;
    let mut plain = String::new();
    for model in [ModelKind::Dtqn, ModelKind::Drqn, ModelKind::Adrqn] {
        let losses = resume_equals_uninterrupted(model, false, 0.0);
        if model == ModelKind::Dtqn {
            plain = losses;
        }
    }
    resume_equals_uninterrupted(ModelKind::Dtqn, true, 0.0);
    let repeating = resume_equals_uninterrupted(ModelKind::Dtqn, false, 0.5);
    assert_ne!(repeating, plain, "exploration.repeat changed nothing");
}

/// Checks that a run stopped after step 500 and resumed writes what the uninterrupted run
/// writes; returns the uninterrupted run's `losses.csv`.
fn resume_equals_uninterrupted(
    model: dtqn_train::config::ModelKind,
    tail_windows: bool,
    repeat: f64,
) -> String {
    let (full, part) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut cfg = common::tiny(1_000);
    cfg.model = model;
    cfg.train.tail_windows = tail_windows;
    cfg.exploration.repeat = repeat;
    // Evaluations at steps 0, 203, 406, …; checkpoints after every second one (203, 609). The
    // corridor's episodes last 5 steps and prefill is 500, so step 203 ends mid-episode: the
    // checkpoint must carry the open episode's acting state.
    cfg.eval.period = 203;
    cfg.checkpoint.every_evals = 2;
    train(&cfg, full.path(), &quiet()).unwrap();
    // Stop after step 500: the row of step 406 was written after the last checkpoint (203).
    let stop = TrainOptions { stop_after_step: Some(500), ..quiet() };
    train(&cfg, part.path(), &stop).unwrap();
    assert!(!part.path().join("finished.json").exists());
    let rows = std::fs::read_to_string(part.path().join("results.csv")).unwrap();
    assert_eq!(rows.lines().count(), 4, "header + steps 0, 203, 406");
    let snap = dtqn_train::checkpoint::load(&part.path().join("checkpoint.bin")).unwrap();
    assert_eq!(snap.step_done, 203);
    assert_eq!(snap.replay.tail_windows(), tail_windows);
    assert!(snap.episode.t > 0, "the checkpoint falls inside an episode");
    if model != dtqn_train::config::ModelKind::Dtqn {
        let state: dtqn_baselines::RecurrentState =
            serde_json::from_str(&snap.episode.act_state).unwrap();
        assert!(state.h.iter().any(|&x| x != 0.0), "{state:?}");
    }
    let resume = TrainOptions { resume: true, ..quiet() };
    train(&cfg, part.path(), &resume).unwrap();
    assert_eq!(
        common::results_without_hours(full.path()),
        common::results_without_hours(part.path())
    );
    let losses = std::fs::read_to_string(full.path().join("losses.csv")).unwrap();
    assert_eq!(losses, std::fs::read_to_string(part.path().join("losses.csv")).unwrap());
    losses
}

#[test]
fn sigkill_then_resume_equals_uninterrupted() {
    let bin = env!("CARGO_BIN_EXE_dtqn");
    let (full, killed) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let cfg = common::tiny(1_400);
    let cfg_path = full.path().join("cfg.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let run = |out: &std::path::Path, resume: bool| {
        let mut cmd = Command::new(bin);
        cmd.args(["train", "--preset", "demo", "--config"])
            .arg(&cfg_path)
            .arg("--out")
            .arg(out)
            .arg("-q");
        if resume {
            cmd.arg("--resume");
        }
        cmd.stdout(Stdio::null()).stderr(Stdio::piped());
        cmd
    };
    let out_full = full.path().join("run");
    let st = run(&out_full, false).output().unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));

    let out_killed = killed.path().join("run");
    let mut child = run(&out_killed, false).spawn().unwrap();
    // Kill it once a checkpoint exists and a few more evaluations have been written.
    let t0 = Instant::now();
    loop {
        let rows = std::fs::read_to_string(out_killed.join("results.csv"))
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if rows >= 4 || t0.elapsed() > Duration::from_secs(120) {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(150));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(!out_killed.join("finished.json").exists(), "the run finished before it was killed");

    let st = run(&out_killed, true).output().unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    assert_eq!(
        common::results_without_hours(&out_full),
        common::results_without_hours(&out_killed)
    );
    assert_eq!(
        std::fs::read_to_string(out_full.join("losses.csv")).unwrap(),
        std::fs::read_to_string(out_killed.join("losses.csv")).unwrap()
    );
    // Resuming a finished run does nothing and succeeds.
    let before = std::fs::read_to_string(out_killed.join("results.csv")).unwrap();
    let st = run(&out_killed, true).output().unwrap();
    assert!(st.status.success());
    assert_eq!(before, std::fs::read_to_string(out_killed.join("results.csv")).unwrap());
}

/// `dtqn check-repeat` says a run made here repeats, and names the first cell that does not
/// once one is changed (what a run made on another CPU kind shows).
#[test]
fn check_repeat_repeats_a_run_made_here_and_names_a_changed_cell() {
    let bin = env!("CARGO_BIN_EXE_dtqn");
    let dir = tempfile::tempdir().unwrap();
    let cfg_path = dir.path().join("cfg.toml");
    std::fs::write(&cfg_path, common::tiny(1_400).to_toml()).unwrap();
    let run = dir.path().join("run");
    let st = Command::new(bin)
        .args(["train", "--preset", "demo", "-q", "--config"])
        .arg(&cfg_path)
        .arg("--out")
        .arg(&run)
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let check = |out: &str| {
        let o = Command::new(bin)
            .args(["check-repeat", "-q", "--evals", "3", "--out"])
            .arg(dir.path().join(out))
            .arg(&run)
            .output()
            .unwrap();
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (o.status.success(), text(&o.stdout), text(&o.stderr))
    };
    let (ok, out, err) = check("short-1");
    assert!(ok, "{out}{err}");
    assert!(out.contains("this machine repeats"), "{out}");
    assert!(out.contains("first 3 rows of results.csv"), "{out}");
    assert!(out.contains("update path of the run: fused CPU passes"), "{out}");

    // One digit of the second evaluation's q_max, as another CPU kind's rounding would leave it.
    let losses = run.join("losses.csv");
    let text = std::fs::read_to_string(&losses).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    let q_max = header.iter().position(|&c| c == "q_max").unwrap();
    let mut cells: Vec<String> = lines[2].split(',').map(str::to_string).collect();
    let last = cells[q_max].pop().unwrap();
    cells[q_max].push(if last == '1' { '2' } else { '1' });
    let step = cells[0].clone();
    lines[2] = cells.join(",");
    std::fs::write(&losses, lines.join("\n") + "\n").unwrap();
    let (ok, out, err) = check("short-2");
    assert!(!ok, "a changed cell must fail the check: {out}");
    assert!(out.contains(&format!("losses.csv at step {step} differs in `q_max`")), "{out}");
    assert!(err.contains("is not repeated on this machine"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    // The same run as if resumed on another update path at the changed row's step: the rows from
    // there on were made elsewhere, so only those before it are compared, and they repeat.
    let starts_path = run.join("starts.json");
    let mut starts: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(&starts_path).unwrap()).unwrap();
    assert_eq!(starts.len(), 1, "{starts:?}");
    let here_path = starts[0]["update_path"].as_str().unwrap().to_string();
    starts.push(
        serde_json::json!({"step": step.parse::<u64>().unwrap(), "update_path": "elsewhere"}),
    );
    std::fs::write(&starts_path, serde_json::to_string(&starts).unwrap()).unwrap();
    let (ok, out, err) = check("short-3");
    assert!(ok, "rows before the change repeat: {out}{err}");
    assert!(out.contains("first 1 rows of results.csv"), "{out}");
    assert!(
        out.contains(&format!(
            "resumed on another update path at step {step}: only its rows before step {step} \
             (made on `{here_path}`)"
        )),
        "{out}"
    );
}

/// Each start of a run is recorded with its update path, and a run resumed on another one (as
/// on another kind of CPU) says so in its `finished.json`.
#[test]
fn a_run_resumed_on_another_update_path_lists_both() {
    let (one, two) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut cfg = common::tiny(1_000);
    cfg.eval.period = 200;
    cfg.checkpoint.every_evals = 1;
    let finished = |dir: &std::path::Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("finished.json")).unwrap()).unwrap()
    };
    for (dir, other) in [(one.path(), false), (two.path(), true)] {
        train(&cfg, dir, &TrainOptions { stop_after_step: Some(500), ..quiet() }).unwrap();
        if other {
            // What the first start would have written on a machine with other kernels.
            let starts = dir.join("starts.json");
            let text = std::fs::read_to_string(&starts).unwrap();
            assert!(text.contains("\"step\": 0"), "{text}");
            std::fs::write(&starts, text.replace("fused CPU passes", "elsewhere")).unwrap();
        }
        train(&cfg, dir, &TrainOptions { resume: true, ..quiet() }).unwrap();
    }
    let starts: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(one.path().join("starts.json")).unwrap())
            .unwrap();
    assert_eq!(starts.len(), 2, "the first start and the resume: {starts:?}");
    assert_eq!(starts[1]["step"], 401, "resumed after the checkpoint of step 400");
    let (same, mixed) = (finished(one.path()), finished(two.path()));
    assert_eq!(same["update_paths"].as_array().unwrap().len(), 1, "{same}");
    assert_eq!(same["update_paths"][0], same["update_path"]);
    let paths = mixed["update_paths"].as_array().unwrap();
    assert_eq!(paths.len(), 2, "{mixed}");
    assert!(paths[0].as_str().unwrap().starts_with("elsewhere"), "{mixed}");
    assert_eq!(paths[1], mixed["update_path"]);
}
