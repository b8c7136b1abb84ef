//! Project automation: `cargo xtask <command>`. Does not link burn; runs cargo.
//!
//! Commands:
//! * `ci` — the checks of `.ci/run` (fmt, clippy, tests), for running before a push;
//! * `reproduce ID [OPTIONS]` — builds the `dtqn` binary (release) and runs
//!   `dtqn reproduce ID [OPTIONS]`: the runs, the aggregation and the figure or table.

use std::process::{Command, ExitCode};

fn cargo(args: &[&str]) -> bool {
    eprintln!("$ cargo {}", args.join(" "));
    Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(args)
        .status()
        .is_ok_and(|s| s.success())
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
        Some("reproduce") => {
            if !cargo(&["build", "--release", "-p", "dtqn-train", "--bin", "dtqn"]) {
                return ExitCode::FAILURE;
            }
            let target = std::env::var("CARGO_TARGET_DIR")
                .unwrap_or_else(|_| concat!(env!("CARGO_MANIFEST_DIR"), "/../target").to_string());
            let bin = std::path::Path::new(&target).join("release").join("dtqn");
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
                "usage: cargo xtask ci | cargo xtask reproduce ID [--scale smoke|small|paper] [--seeds N] [--jobs N] [--device D] [--out DIR] [--plot-only] [--dry-run] [--emit slurm DIR]"
            );
            ExitCode::FAILURE
        }
    }
}
