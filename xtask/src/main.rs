//! Project automation: `cargo xtask <command>`. Does not link burn; runs cargo.
//!
//! Commands:
//! * `ci` — the checks of `.ci/run` (fmt, clippy, tests), for running before a push.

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
        _ => {
            eprintln!("usage: cargo xtask ci");
            ExitCode::FAILURE
        }
    }
}
