//! Project automation: `cargo xtask <command>`. Does not link burn; runs cargo.
//!
//! Commands:
//! * `ci` — the checks of `.ci/run` (fmt, clippy, tests), for running before a push;
//! * `reproduce ID [OPTIONS]` — builds the `dtqn` binary (release) and runs
//!   `dtqn reproduce ID [OPTIONS]`: the runs, the aggregation and the figure or table;
//! * `slurm-check` — proves `--emit slurm` against a real single-node Slurm: installs Debian's
//!   `slurm-wlm` and `munge` when missing, starts them on localhost, submits a two-run array and
//!   checks that both runs finished.

use std::process::{Command, ExitCode};

fn cargo(args: &[&str]) -> bool {
    eprintln!("$ cargo {}", args.join(" "));
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(args)
        .status()
        .is_ok_and(|s| s.success())
}

fn dtqn_binary() -> Option<std::path::PathBuf> {
    if !cargo(&["build", "--release", "-p", "dtqn-train", "--bin", "dtqn"]) {
        return None;
    }
    let target = std::env::var("CARGO_TARGET_DIR")
        .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../target").to_string());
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
                "usage: cargo xtask ci | cargo xtask slurm-check | cargo xtask reproduce ID [--scale smoke|small|paper] [--seeds N] [--jobs N] [--device D] [--out DIR] [--plot-only] [--dry-run] [--emit slurm DIR]"
            );
            ExitCode::FAILURE
        }
    }
}
