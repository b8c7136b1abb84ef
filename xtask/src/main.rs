//! Project automation: `cargo xtask <command>`. Does not link burn; runs cargo.
//!
//! Commands:
//! * `ci` — the checks of `.ci/run` (fmt, clippy, tests), for running before a push;
//! * `reproduce ID [OPTIONS]` — builds the `dtqn` binary (release) and runs
//!   `dtqn reproduce ID [OPTIONS]`: the runs, the aggregation and the figure or table;
//! * `bench-vs-torch [--rounds N] [--reps N] [--models dtqn,drqn]` — the training update in burn
//!   and in PyTorch (`bench/pytorch/`), alternately, one thread each; installs PyTorch from PyPI
//!   into a virtual environment when missing;
//! * `gpu-check [--steps N]` — for a machine with a GPU: builds with wgpu, runs the parity cases
//!   on it and times the real training loop there;
//! * `slurm-check` — proves `--emit slurm` against a real single-node Slurm: installs Debian's
//!   `slurm-wlm` and `munge` when missing, starts them on localhost, submits a two-run array and
//!   checks that both runs finished.

mod bench;

use std::process::{Command, ExitCode};

fn cargo(args: &[&str]) -> bool {
    eprintln!("$ cargo {}", args.join(" "));
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(args)
        .status()
        .is_ok_and(|s| s.success())
}

/// The repository root, from the run-time `CARGO_MANIFEST_DIR` that `cargo run` sets (a binary
/// reused from another checkout sharing the target directory would carry that checkout's path).
fn repo_root() -> std::path::PathBuf {
    let xtask = std::env::var_os("CARGO_MANIFEST_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    xtask.join("..")
}

fn dtqn_binary() -> Option<std::path::PathBuf> {
    dtqn_binary_with(&[])
}

/// Builds `dtqn` (release) with `extra` cargo arguments (e.g. features) and returns its path.
fn dtqn_binary_with(extra: &[&str]) -> Option<std::path::PathBuf> {
    let mut args = vec!["build", "--release", "-p", "dtqn-train", "--bin", "dtqn"];
    args.extend_from_slice(extra);
    if !cargo(&args) {
        return None;
    }
    let target = std::env::var("CARGO_TARGET_DIR")
        .unwrap_or_else(|_| repo_root().join("target").to_string_lossy().into_owned());
    Some(std::path::Path::new(&target).join("release").join("dtqn"))
}

fn run(cmd: &mut Command) -> Result<(), String> {
    eprintln!("$ {cmd:?}");
    match cmd.status() {
        Ok(s) if s.success() => Ok(()),
        Ok(s) => Err(format!("{cmd:?} failed ({s})")),
        Err(e) => Err(format!("{cmd:?}: {e}")),
    }
}

fn slurm_check() -> Result<(), String> {
    let bin = dtqn_binary().ok_or("building dtqn failed")?;
    let script = std::env::temp_dir().join("dtqn-slurm-up.sh");
    std::fs::write(&script, include_str!("slurm-check.sh")).map_err(|e| e.to_string())?;
    run(Command::new("bash").arg(&script))?;
    let work = std::env::temp_dir().join(format!("dtqn-slurm-check-{}", std::process::id()));
    let slurm = work.join("slurm");
    let (w, s) = (work.to_string_lossy().into_owned(), slurm.to_string_lossy().into_owned());
    run(Command::new(&bin).args([
        "reproduce",
        "fig2",
        "--scale",
        "smoke",
        "--seeds",
        "1",
        "--limit",
        "2",
        "--out",
        &w,
        "--emit",
        "slurm",
        &s,
    ]))?;
    run(Command::new("sbatch").arg("--wait").arg(slurm.join("job.sh")))?;
    let manifest =
        std::fs::read_to_string(slurm.join("manifest.tsv")).map_err(|e| e.to_string())?;
    let mut finished = 0;
    for line in manifest.lines() {
        let out = line.split('\t').nth(3).ok_or("malformed manifest line")?;
        let out = std::path::Path::new(out);
        let rows = std::fs::read_to_string(out.join("results.csv")).unwrap_or_default();
        if !out.join("finished.json").exists() || rows.lines().count() < 3 {
            return Err(format!(
                "{} did not finish under Slurm (see {})",
                out.display(),
                slurm.join("logs").display()
            ));
        }
        finished += 1;
    }
    if finished != 2 {
        return Err(format!("expected 2 runs in the array, found {finished}"));
    }
    println!("slurm-check: 2 array tasks finished their runs under Slurm ({})", work.display());
    let _ = std::fs::remove_dir_all(&work);
    Ok(())
}

/// What `gpu-check` runs after building: the parity cases on wgpu, then the real loop timed.
fn gpu_check_commands(steps: u64, cases: &[String]) -> Vec<Vec<String>> {
    let mut parity = vec!["parity".to_string()];
    parity.extend(cases.iter().cloned());
    parity.extend(["--device".into(), "wgpu".into()]);
    let s = steps.to_string();
    let bench = |env: &str| -> Vec<String> {
        ["bench", "--env", env, "--device", "wgpu", "--steps", &s, "--prefill", "2000"]
            .map(String::from)
            .to_vec()
    };
    vec![parity, bench("gv-memory-5x5"), bench("heavenhell")]
}

fn gpu_check(args: &[String]) -> Result<(), String> {
    let steps = match args {
        [] => 2_000,
        [flag, n] if flag == "--steps" => n
            .parse::<u64>()
            .ok()
            .filter(|n| *n > 0)
            .ok_or_else(|| format!("--steps wants a positive integer, not `{n}`"))?,
        _ => return Err("usage: cargo xtask gpu-check [--steps N]".into()),
    };
    // What the machine has, for the record (either tool may be missing).
    for (tool, arg) in [("nvidia-smi", "-L"), ("vulkaninfo", "--summary")] {
        if let Ok(out) = Command::new(tool).arg(arg).output() {
            let text = String::from_utf8_lossy(&out.stdout);
            for line in text.lines().filter(|l| l.contains("GPU") || l.contains("deviceName")) {
                println!("adapter: {}", line.trim());
            }
        }
    }
    let bin = dtqn_binary_with(&["--features", "wgpu"]).ok_or("building dtqn with wgpu failed")?;
    let root = repo_root();
    let mut cases = vec![root.join("crates/dtqn-train/tests/data/golden")];
    let shared = root.join("../shared/golden-networks");
    if shared.join("INDEX.json").exists() {
        cases.push(shared);
    }
    let cases: Vec<String> = cases.iter().map(|p| p.to_string_lossy().into_owned()).collect();
    for cmd in gpu_check_commands(steps, &cases) {
        run(Command::new(&bin).args(&cmd))?;
    }
    println!("gpu-check: parity passed on wgpu; steps_per_s above (aim: >= 1050 on one H100)");
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("ci") => {
            let steps: [&[&str]; 3] = [
                &["fmt", "--all", "--", "--check"],
                &["clippy", "--workspace", "--all-targets", "--", "-D", "warnings"],
                &["test", "--workspace"],
            ];
            if steps.iter().all(|s| cargo(s)) { ExitCode::SUCCESS } else { ExitCode::FAILURE }
        }
        Some("bench-vs-torch") => match bench::bench_vs_torch(&args[1..]) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: bench-vs-torch: {e}");
                ExitCode::FAILURE
            }
        },
        Some("gpu-check") => match gpu_check(&args[1..]) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: gpu-check: {e}");
                ExitCode::FAILURE
            }
        },
        Some("slurm-check") => match slurm_check() {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: slurm-check: {e}");
                ExitCode::FAILURE
            }
        },
        Some("reproduce") => {
            let Some(bin) = dtqn_binary() else { return ExitCode::FAILURE };
            eprintln!("$ {} {}", bin.display(), args.join(" "));
            match Command::new(&bin).args(&args).status() {
                Ok(s) if s.success() => ExitCode::SUCCESS,
                Ok(_) => ExitCode::FAILURE,
                Err(e) => {
                    eprintln!("error: running {}: {e}", bin.display());
                    ExitCode::FAILURE
                }
            }
        }
        _ => {
            eprintln!(
                "usage: cargo xtask ci | cargo xtask slurm-check | cargo xtask bench-vs-torch [--rounds N] [--reps N] [--models dtqn,drqn] | cargo xtask gpu-check [--steps N] | cargo xtask reproduce ID [--scale smoke|laptop|paper] [--seeds N] [--jobs N] [--device D] [--out DIR] [--plot-only] [--dry-run] [--emit slurm DIR]"
            );
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gpu_check_runs_parity_then_the_loop_on_wgpu() {
        let cmds = gpu_check_commands(2_000, &["cases".to_string()]);
        assert_eq!(cmds[0], ["parity", "cases", "--device", "wgpu"]);
        for (cmd, env) in cmds[1..].iter().zip(["gv-memory-5x5", "heavenhell"]) {
            let s = cmd.join(" ");
            assert!(s.starts_with(&format!("bench --env {env} --device wgpu --steps 2000")), "{s}");
        }
    }
}
