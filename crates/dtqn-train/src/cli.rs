//! The `dtqn` command line (clap). Every error is one `error: …` line and exit status 1.

use crate::config::{ModelKind, PRESETS, RunConfig, paper_config, preset};
use crate::device::DeviceChoice;
use crate::progress::Progress;
use crate::trainer::{self, TrainOptions, evaluate, files, input_spec};
use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use dtqn_envs::{list_envs, make_env};
use dtqn_model::QNetworkConfig;
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use dtqn_model::update::LossPositions;
use std::path::PathBuf;
use std::process::ExitCode;

/// Deep Transformer Q-Networks for partially observable RL.
#[derive(Parser, Debug)]
#[command(name = "dtqn", version, about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Train a network (or resume a run with --resume).
    Train(TrainArgs),
    /// List the environments with their spaces and time limits.
    Envs,
    /// List the presets.
    Presets,
    /// Evaluate a checkpoint greedily.
    Eval(EvalArgs),
    /// Play an episode in the terminal (random or typed actions), or draw a Gridverse state.
    Render {
        /// Environment name or alias.
        #[arg(long)]
        env: String,
        /// Seed of the episode.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Read actions from stdin instead of playing randomly.
        #[arg(long)]
        typed: bool,
        /// Stop after this many steps.
        #[arg(long, default_value_t = 50)]
        max_steps: u64,
        /// Write the state after reset as a PNG image (Gridverse only) instead of playing.
        #[arg(long)]
        png: Option<PathBuf>,
    },
    /// Replay episodes recorded from the original Python environments (`.jsonl`, or `.jsonl.gz`)
    /// and check every observation, reward, flag and success.
    Conformance {
        /// Recorded episode files.
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

#[derive(clap::Args, Debug)]
struct TrainArgs {
    /// Environment name or reference alias (see `dtqn envs`).
    #[arg(long)]
    env: Option<String>,
    /// Network: dtqn.
    #[arg(long)]
    model: Option<String>,
    /// Seed [default: 1, or the preset's].
    #[arg(long)]
    seed: Option<u64>,
    /// Training steps after prefill [default: 2,000,000, or the preset's].
    #[arg(long)]
    steps: Option<u64>,
    /// Run directory [default: runs/<env>-<seed>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// A TOML file overlaid on the preset (or on the paper's settings for --env).
    #[arg(long)]
    config: Option<PathBuf>,
    /// A named preset (see `dtqn presets`).
    #[arg(long)]
    preset: Option<String>,
    /// Backend.
    #[arg(long, value_enum)]
    device: Option<DeviceChoice>,
    /// DTQN combine step: residual (the paper) or gru (GTrXL gate, shared by all layers as the
    /// reference does).
    #[arg(long, value_parser = ["residual", "gru"])]
    gate: Option<String>,
    /// DTQN identity-map reordering (pre-LayerNorm).
    #[arg(long)]
    identity: bool,
    /// DTQN positional encoding.
    #[arg(long, value_parser = ["learned", "sin", "none"])]
    pos: Option<String>,
    /// Train on the last position of each window only (the paper's ablation).
    #[arg(long)]
    last_only: bool,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

#[derive(clap::Args, Debug)]
struct EvalArgs {
    /// A run directory or its checkpoint.bin.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Episodes [default: the run's eval.episodes].
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the evaluation environment [default: the run's seed].
    #[arg(long)]
    seed: Option<u64>,
    /// Backend [default: the run's].
    #[arg(long, value_enum)]
    device: Option<DeviceChoice>,
}

/// Resolves `dtqn train` flags into a config and a run directory.
fn resolve_train(args: &TrainArgs) -> anyhow::Result<(RunConfig, PathBuf)> {
    let mut cfg = match (&args.preset, &args.env) {
        (Some(p), _) => preset(p)?,
        (None, Some(env)) => paper_config(env)?,
        (None, None) => bail!("give --env NAME or --preset NAME (see `dtqn envs`, `dtqn presets`)"),
    };
    if let Some(path) = &args.config {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        cfg = cfg.overlay_toml(&text, &path.display().to_string())?;
    }
    if let Some(env) = &args.env {
        cfg.env.name = env.clone();
    }
    if let Some(m) = &args.model {
        cfg.model = ModelKind::parse(m)?;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(n) = args.steps {
        cfg.steps = n;
    }
    if let Some(d) = args.device {
        cfg.device = d;
    }
    if let Some(g) = &args.gate {
        cfg.dtqn.gate = if g == "gru" { GateKind::Gru } else { GateKind::Residual };
    }
    if args.identity {
        cfg.dtqn.layer_order = LayerOrder::IdentityMap;
    }
    if let Some(p) = &args.pos {
        cfg.dtqn.position = match p.as_str() {
            "sin" => PositionKind::Sinusoidal,
            "none" => PositionKind::None,
            _ => PositionKind::Learned,
        };
    }
    if args.last_only {
        cfg.train.loss_positions = LossPositions::Last;
    }
    let cfg = cfg.resolve()?;
    let out = args.out.clone().unwrap_or_else(|| {
        let name = args.preset.clone().unwrap_or_else(|| cfg.env.name.clone());
        PathBuf::from("runs").join(format!("{name}-{}", cfg.seed))
    });
    Ok((cfg, out))
}

fn cmd_train(args: TrainArgs) -> anyhow::Result<()> {
    let (cfg, out) = resolve_train(&args)?;
    let progress = if args.quiet { Progress::Quiet } else { Progress::Auto };
    progress.note(&format!(
        "training {:?} on {} (seed {}, {} steps, device {}) into {}",
        cfg.model,
        cfg.env.name,
        cfg.seed,
        cfg.steps,
        cfg.device,
        out.display()
    ));
    let summary = trainer::train(
        &cfg,
        &out,
        &TrainOptions { resume: args.resume, progress, stop_after_step: None },
    )?;
    if let Some(last) = summary.evaluations.last() {
        println!(
            "final: step {} mean_success_rate {:.3} mean_return {:.3} ({})",
            last.step,
            last.mean_success_rate,
            last.mean_return,
            out.join(files::RESULTS).display()
        );
    }
    Ok(())
}

fn cmd_envs() {
    println!("{:<16} {:<22} {:>7} {:>10}  aliases", "name", "observation", "actions", "time limit");
    for e in list_envs() {
        let limit = e.spec.max_episode_steps.map_or("none".to_string(), |l| l.to_string());
        println!(
            "{:<16} {:<22} {:>7} {:>10}  {}",
            e.name,
            e.spec.observation.describe(),
            e.spec.n_actions,
            limit,
            e.aliases.join(", ")
        );
    }
    println!("(also memory-cards-N for N pairs, cue-corridor-N for N blank steps)");
}

fn cmd_presets() {
    for p in PRESETS {
        println!("{:<20} {}", p.name, p.description);
    }
}

fn cmd_eval(args: EvalArgs) -> anyhow::Result<()> {
    let path = if args.checkpoint.is_dir() {
        args.checkpoint.join(files::CHECKPOINT)
    } else {
        args.checkpoint.clone()
    };
    let snap = crate::checkpoint::load(&path)?;
    let mut cfg = RunConfig::from_toml(&snap.config_toml, &path.display().to_string())?;
    if let Some(d) = args.device {
        cfg.device = d;
    }
    let device = cfg.device.device()?;
    let mut env = make_env(&cfg.env)?;
    let spec = input_spec(env.as_ref(), cfg.train.context_len);
    let net = match cfg.model {
        ModelKind::Dtqn => cfg.dtqn.init(&spec, cfg.seed, &device),
    };
    let net = trainer::load_module(net, snap.policy)?;
    let episodes = args.episodes.unwrap_or(cfg.eval.episodes);
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let cap = cfg.eval.max_steps_without_limit.unwrap_or(5_000);
    let o =
        evaluate(&net, env.as_mut(), episodes, cap, Some(args.seed.unwrap_or(cfg.seed)), &device)?;
    println!("checkpoint: {} (after step {})", path.display(), snap.step_done);
    println!("episodes: {episodes}");
    println!("success_rate: {:.4}", o.success_rate);
    println!("return: {:.4}", o.mean_return);
    println!("episode_length: {:.2}", o.mean_length);
    Ok(())
}

fn read_text(path: &std::path::Path) -> anyhow::Result<String> {
    use std::io::Read;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if path.extension().is_some_and(|e| e == "gz") {
        let mut text = String::new();
        flate2::read::GzDecoder::new(bytes.as_slice())
            .read_to_string(&mut text)
            .with_context(|| format!("decompressing {}", path.display()))?;
        Ok(text)
    } else {
        String::from_utf8(bytes).with_context(|| format!("{} is not UTF-8 text", path.display()))
    }
}

fn cmd_conformance(files: &[PathBuf]) -> anyhow::Result<()> {
    let (mut passed, mut failed) = (0, 0);
    for path in files {
        let report = dtqn_envs::conformance::replay_jsonl(&read_text(path)?)
            .with_context(|| path.display().to_string())?;
        println!(
            "{}: {} episodes, {} passed, {} failed",
            path.display(),
            report.episodes,
            report.passed,
            report.failed()
        );
        if let Some(first) = &report.first_failure {
            println!("  first difference: {first}");
        }
        passed += report.passed;
        failed += report.failed();
    }
    println!("{passed} passed, {failed} failed");
    if failed > 0 {
        bail!("{failed} recorded episodes differ");
    }
    Ok(())
}

/// Parses the command line and runs it.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(a) => cmd_train(a),
        Command::Envs => {
            cmd_envs();
            Ok(())
        }
        Command::Presets => {
            cmd_presets();
            Ok(())
        }
        Command::Eval(a) => cmd_eval(a),
        Command::Conformance { files } => cmd_conformance(&files),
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
