//! The `dtqn` command line (clap). Every error is one `error: …` line and exit status 1.
//!
//! `args.rs` defines the commands and flags, `run.rs` runs `train`, `eval` and `reproduce`,
//! `tools.rs` the checks and measurements; the listings (`envs`, `models`, `presets`) are here.

mod args;
mod run;
mod tools;

pub use args::Cli;
use args::Command;
use clap::Parser;
use dtqn_envs::list_envs;
use run::{cmd_check_repeat, cmd_eval, cmd_reproduce, cmd_train};
use std::process::ExitCode;
use tools::{
    cmd_bench, cmd_bench_update, cmd_conformance, cmd_import_torch, cmd_params, cmd_parity,
};

/// Parses the command line and runs it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => cmd_train(a),
        Command::Envs => {
            cmd_envs();
            Ok(())
        }
        Command::Models => {
            cmd_models();
            Ok(())
        }
        Command::Presets => {
            cmd_presets();
            Ok(())
        }
        Command::Eval(a) => cmd_eval(a),
        Command::CheckRepeat { run, evals, out, quiet } => {
            cmd_check_repeat(&run, evals, out, quiet)
        }
        Command::Conformance { files } => cmd_conformance(&files),
        Command::Parity { cases, device, update_path } => cmd_parity(&cases, device, update_path),
        Command::Params(a) => cmd_params(&a),
        Command::Bench { network, steps, prefill } => cmd_bench(&network, steps, prefill),
        Command::BenchUpdate { network, reps, warmup } => cmd_bench_update(&network, reps, warmup),
        Command::Reproduce(a) => cmd_reproduce(a),
        Command::Plot { runs, reference, out, raw, per_seed } => crate::runplot::plot_runs(
            &runs,
            &reference,
            &dtqn_analysis::stem::from_user(&out),
            raw,
            per_seed,
        ),
        Command::ImportTorch { file, network, out } => cmd_import_torch(&file, &network, &out),
        Command::Render { env, seed, typed, max_steps, png } => match png {
            Some(path) => crate::render::gridverse_png(&env, seed, &path)
                .map(|()| println!("wrote {}", path.display())),
            None => crate::render::play(&env, seed, typed, max_steps),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn cmd_envs() {
    println!(
        "{:<24} {:<22} {:>7} {:>10} {:>10}  {:<29} aliases",
        "name", "observation", "actions", "time limit", "max return", "Python (gymnasium.make)"
    );
    for e in list_envs() {
        let limit = e.spec.max_episode_steps.map_or("none".to_string(), |l| l.to_string());
        let bound = e.return_bound.map_or("-".to_string(), |b| b.to_string());
        println!(
            "{:<24} {:<22} {:>7} {:>10} {:>10}  {:<29} {}",
            e.name,
            e.spec.observation.describe(),
            e.spec.n_actions,
            limit,
            bound,
            format!("dtqn/{}", e.gymnasium_id),
            e.aliases.join(", ")
        );
    }
    println!("(also memory-cards-N for N pairs, cue-corridor-N for N blank steps;");
    println!(" in Python, `import dtqn_envs` registers the ids: see crates/dtqn-py)");
}

fn cmd_models() {
    for n in crate::networks::NETWORKS {
        println!("{:<8} {}", n.name, n.summary);
    }
}

fn cmd_presets() {
    for p in crate::presets::PRESETS {
        println!("{:<20} {}", p.name, p.description);
    }
}
