//! Run directories against concurrent and careless use: one process per directory, resume never
//! deletes results, a finished run is not silently reused with other settings, and files that
//! are rewritten are rewritten atomically.

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_dtqn")
}

/// `dtqn train` of the tiny corridor run with `steps` steps into `out`, plus `extra` arguments.
fn train_cmd(dir: &Path, out: &Path, steps: u64, extra: &[&str]) -> Command {
    let cfg = dir.join(format!("cfg-{steps}.toml"));
    if !cfg.exists() {
        std::fs::write(&cfg, common::tiny(steps).to_toml()).unwrap();
    }
    let mut cmd = Command::new(bin());
    cmd.args(["train", "--preset", "demo", "-q", "--config"]).arg(&cfg).arg("--out").arg(out);
    cmd.args(extra);
    cmd
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The `step` column of results.csv.
fn steps(out: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(out.join("results.csv")).unwrap();
    text.lines().skip(1).map(|l| l.split(',').next().unwrap().parse().unwrap()).collect()
}

fn strictly_increasing(v: &[u64]) -> bool {
    v.windows(2).all(|w| w[0] < w[1])
}

#[test]
fn two_trains_started_together_on_one_directory_one_wins() {
    let dir = tempfile::tempdir().unwrap();
    for attempt in 0..4 {
        let out = dir.path().join(format!("run-{attempt}"));
        let spawn = || {
            train_cmd(dir.path(), &out, 400, &[])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn(), spawn());
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let wins = [&a, &b].iter().filter(|o| o.status.success()).count();
        assert_eq!(wins, 1, "attempt {attempt}: {} / {}", stderr(&a), stderr(&b));
        let loser = if a.status.success() { &b } else { &a };
        let msg = stderr(loser);
        assert!(
            // "by process N", or "by another process" if the holder has not written its PID yet.
            msg.contains("is in use by") || msg.contains("already holds a run"),
            "{msg}"
        );
        assert_eq!(steps(&out), vec![0, 200], "attempt {attempt}");
    }
}

#[test]
fn a_resume_while_the_run_is_going_fails_at_once_and_touches_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut first = train_cmd(dir.path(), &out, 3_000, &[]).stdout(Stdio::null()).spawn().unwrap();
    // Wait until the first process has written its first row.
    let t0 = std::time::Instant::now();
    while !out.join("results.csv").exists() && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let second = train_cmd(dir.path(), &out, 3_000, &["--resume"]).output().unwrap();
    let msg = stderr(&second);
    assert!(!second.status.success() && msg.contains("is in use by process"), "{msg}");
    // The holder's PID is named.
    assert!(msg.contains(&first.id().to_string()), "{msg}");
    assert!(first.wait().unwrap().success());
    let s = steps(&out);
    assert_eq!(s.len(), 15, "{s:?}");
    assert!(strictly_increasing(&s), "{s:?}");
}

#[test]
fn resume_without_a_checkpoint_keeps_the_results_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    assert!(train_cmd(dir.path(), &out, 400, &[]).status().unwrap().success());
    std::fs::remove_file(out.join("finished.json")).unwrap();
    std::fs::remove_file(out.join("checkpoint.bin")).unwrap();
    let before = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let o = train_cmd(dir.path(), &out, 400, &["--resume"]).output().unwrap();
    let msg = stderr(&o);
    assert!(!o.status.success() && msg.contains("no checkpoint to resume from"), "{msg}");
    assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap(), before);
    assert!(out.join("losses.csv").exists());
}

#[test]
fn a_finished_run_is_not_reused_with_other_settings_or_a_torn_marker() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    assert!(train_cmd(dir.path(), &out, 400, &[]).status().unwrap().success());
    // Same settings: nothing to do.
    assert!(train_cmd(dir.path(), &out, 400, &["--resume"]).status().unwrap().success());
    // Other settings, or fewer steps: refused, files unchanged.
    let before = std::fs::read_to_string(out.join("results.csv")).unwrap();
    for other in [&["--seed", "5"][..], &["--steps", "300"], &["--steps", "600", "--seed", "5"]] {
        let args: Vec<&str> = ["--resume"].iter().chain(other).copied().collect();
        let o = train_cmd(dir.path(), &out, 400, &args).output().unwrap();
        let msg = stderr(&o);
        assert!(
            !o.status.success() && msg.contains("finished with a different configuration"),
            "{other:?}: {msg}"
        );
        assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap(), before);
    }
    // A 0-byte finished marker (a full disk at the end) is not taken for a finished run.
    std::fs::write(out.join("finished.json"), b"").unwrap();
    let o = train_cmd(dir.path(), &out, 400, &["--resume"]).output().unwrap();
    let msg = stderr(&o);
    assert!(!o.status.success() && msg.contains("empty or corrupt"), "{msg}");
}

#[test]
fn a_learning_rate_beyond_f32_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("lr.toml");
    std::fs::write(&cfg, "[train]\nlr = 1e39\n").unwrap();
    let o = Command::new(bin())
        .args(["train", "--env", "heavenhell", "--config"])
        .arg(&cfg)
        .arg("--out")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    let msg = stderr(&o);
    assert!(!o.status.success() && msg.contains("train.lr must be positive and fit"), "{msg}");
}

/// A finished run resumed with a larger `--steps` goes on to the new length, says so, and ends
/// with the logs of a run started with that length (the corridor config fixes ε's duration).
#[test]
fn a_finished_run_is_extended_by_a_larger_steps() {
    let dir = tempfile::tempdir().unwrap();
    let (short, long) = (dir.path().join("short"), dir.path().join("long"));
    assert!(train_cmd(dir.path(), &short, 400, &[]).status().unwrap().success());
    let o = train_cmd(dir.path(), &short, 400, &["--resume", "--steps", "600"]).output().unwrap();
    let msg = stderr(&o);
    assert!(o.status.success(), "{msg}");
    assert!(msg.contains("extending") && msg.contains("from 400 to 600 steps"), "{msg}");
    assert!(train_cmd(dir.path(), &long, 600, &[]).status().unwrap().success());
    assert_eq!(common::results_without_hours(&short), common::results_without_hours(&long));
    assert_eq!(
        std::fs::read_to_string(short.join("losses.csv")).unwrap(),
        std::fs::read_to_string(long.join("losses.csv")).unwrap()
    );
    let stored = std::fs::read_to_string(short.join("config.toml")).unwrap();
    assert!(stored.contains("steps = 600"), "{stored}");
    // Now finished at 600: the same command does nothing.
    let again =
        train_cmd(dir.path(), &short, 400, &["--resume", "--steps", "600"]).output().unwrap();
    assert!(again.status.success() && !stderr(&again).contains("extending"), "{}", stderr(&again));
    assert_eq!(common::results_without_hours(&short), common::results_without_hours(&long));
}

/// `--start-over` moves an earlier run's files into `archive-N/` (nothing deleted) and trains
/// afresh; a second start-over picks the next free N.
#[test]
fn start_over_archives_the_old_run_and_trains_afresh() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    assert!(train_cmd(dir.path(), &out, 400, &[]).status().unwrap().success());
    std::fs::remove_file(out.join("checkpoint.bin")).unwrap();
    std::fs::remove_file(out.join("finished.json")).unwrap();
    let before = std::fs::read_to_string(out.join("results.csv")).unwrap();
    // Without the flag: refused, and the message names the way out.
    let o = train_cmd(dir.path(), &out, 400, &[]).output().unwrap();
    assert!(!o.status.success() && stderr(&o).contains("--start-over"), "{}", stderr(&o));
    for n in 1..=2 {
        let o = train_cmd(dir.path(), &out, 400, &["--start-over"]).output().unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let archive = out.join(format!("archive-{n}"));
        assert!(stderr(&o).contains(&archive.display().to_string()), "{}", stderr(&o));
        assert!(archive.join("config.toml").exists() && archive.join("losses.csv").exists());
        assert_eq!(steps(&out), vec![0, 200]);
        assert!(out.join("finished.json").exists());
    }
    // The first archive holds the first run's results exactly; no archive went inside another.
    assert_eq!(std::fs::read_to_string(out.join("archive-1/results.csv")).unwrap(), before);
    assert!(!out.join("archive-2/archive-1").exists());
    // It cannot be combined with --resume.
    assert!(
        !train_cmd(dir.path(), &out, 400, &["--resume", "--start-over"])
            .status()
            .unwrap()
            .success()
    );
}

/// A full disk (simulated with a per-file size limit, so that the first checkpoint cannot be
/// written): the error names the file, nothing half-written is left, the rows written before it
/// are intact, and the run can then be started over without losing them.
#[test]
fn a_full_disk_at_the_checkpoint_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let mut cmd = train_cmd(dir.path(), &out, 400, &[]);
    let args: Vec<String> = std::iter::once(cmd.get_program())
        .chain(cmd.get_args())
        .map(|a| a.to_string_lossy().into_owned())
        .collect();
    // 64 KiB per file: the CSVs fit, the checkpoint (about 260 KB) does not. SIGXFSZ ignored, so
    // the write fails with EFBIG as a full disk fails with ENOSPC.
    let o = Command::new("bash")
        .args(["-c", "trap '' XFSZ; ulimit -f 64; exec \"$@\"", "bash"])
        .args(&args)
        .output()
        .unwrap();
    let msg = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{msg}");
    assert!(msg.contains(&out.join("checkpoint.bin").display().to_string()), "{msg}");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!names.iter().any(|n| n.ends_with(".tmp") || n == "finished.json"), "{names:?}");
    assert_eq!(steps(&out), vec![0]);
    cmd = train_cmd(dir.path(), &out, 400, &["--resume"]);
    let o = cmd.output().unwrap();
    assert!(!o.status.success() && stderr(&o).contains("no checkpoint to resume from"));
    assert!(train_cmd(dir.path(), &out, 400, &["--start-over"]).status().unwrap().success());
    assert_eq!(steps(&out.join("archive-1")), vec![0]);
    assert_eq!(steps(&out), vec![0, 200]);
}

/// A change to a `.pomdp` file's text.
type Edit = Box<dyn Fn(&str) -> String>;

fn pomdp_with(edit: impl Fn(&str) -> String) -> String {
    let path = common::manifest_dir().join("../dtqn-envs/data/heavenhell_3.pomdp");
    edit(&std::fs::read_to_string(path).unwrap())
}

/// Hostile `.pomdp` files (issue items 4 and 10) and sizes beyond the machine (item 5) are refused
/// by the command line with the file, line or estimate named, exit 1 (no panic, no abort), and no
/// run directory left behind; `dtqn params` refuses at once too.
#[test]
fn hostile_domains_and_sizes_are_refused_before_anything_is_allocated() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, Edit, &str); 4] = [
        (
            "huge",
            Box::new(|t: &str| t.replace("states: 28", "states: 18446744073709551615")),
            "more than 100000 states",
        ),
        (
            "big",
            Box::new(|t: &str| t.replace("states: 28", "states: 100000000")),
            "more than 100000 states",
        ),
        (
            "discount7",
            Box::new(|t: &str| t.replace("discount: 0.99", "discount: 7")),
            "must be in [0, 1]",
        ),
        (
            "nodiscount",
            Box::new(|t: &str| {
                t.lines().filter(|l| !l.starts_with("discount")).collect::<Vec<_>>().join("\n")
            }),
            "missing `discount`",
        ),
    ];
    for (name, edit, expect) in cases {
        let file = dir.path().join(format!("{name}.pomdp"));
        std::fs::write(&file, pomdp_with(edit)).unwrap();
        let out = dir.path().join(format!("run-{name}"));
        let o = Command::new(bin())
            .args(["train", "--steps", "10", "--env"])
            .arg(format!("pomdp:{}", file.display()))
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let msg = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {msg}");
        assert!(msg.contains(expect) && msg.contains(&file.display().to_string()), "{name}: {msg}");
        assert!(!out.exists(), "{name}: a run directory was left");
    }
    for (name, toml) in [
        ("d_model", "[network]\nd_model = 100000\n"),
        ("buffer", "[train]\nbuffer_capacity = 10000000000000\n"),
        ("context", "[train]\ncontext_len = 100000000\n"),
    ] {
        let cfg = dir.path().join(format!("{name}.toml"));
        std::fs::write(&cfg, toml).unwrap();
        for cmd in ["train", "params"] {
            let out = dir.path().join(format!("run-{name}"));
            let mut c = Command::new(bin());
            c.args([cmd, "--env", "gv-memory-5x5", "--config"]).arg(&cfg);
            if cmd == "train" {
                c.arg("--out").arg(&out);
            }
            let o = c.output().unwrap();
            let msg = stderr(&o);
            assert_eq!(o.status.code(), Some(1), "{name} {cmd}: {msg}");
            assert!(msg.contains("GB of memory"), "{name} {cmd}: {msg}");
            assert!(!out.exists(), "{name}: a run directory was left");
        }
    }
}
