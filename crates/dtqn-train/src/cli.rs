//! The `dtqn` command line (clap). Every error is one `error: …` line and exit status 1.

use crate::config::{ModelKind, ResolvedConfig, RunConfig, paper_config};
use crate::device::DeviceChoice;
use crate::networks::CatalogueNetwork;
use crate::networks::{NetworkChoice, WithNetwork, with_network};
use crate::presets::{PRESETS, preset};
use crate::progress::Progress;
use crate::trainer::{self, EvalOutcome, TrainOptions, evaluate, files, input_spec};
use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use dtqn_baselines::DarqnInput;
use dtqn_envs::{list_envs, make_env};
use dtqn_model::QNetworkConfig;
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::torch::FromTorch;
use dtqn_model::transformer::LayerOrder;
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
    /// List the networks.
    Models,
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
    /// Compare with the reference: forward-pass cases (`CASE.json` + `CASE.pt`, recorded
    /// inputs and outputs of its networks) and update cases (three steps of its agents' own
    /// `train()`, replayed with the trainer's update); prints one line per compared output.
    Parity {
        /// Case files (`.json` or `.json.gz`), or a directory / its `INDEX.json` (every case
        /// listed there).
        #[arg(required = true)]
        cases: Vec<PathBuf>,
        /// Backend.
        #[arg(long, value_enum, default_value_t = DeviceChoice::Flex)]
        device: DeviceChoice,
        /// Update cases: check only this update path (default: both, fused and autodiff).
        #[arg(long, value_enum)]
        update_path: Option<crate::parity_update::UpdatePath>,
    },
    /// Reproduce a figure or table of the paper (or `all`): runs, aggregation, the figure.
    Reproduce(ReproduceArgs),
    /// Aggregate and draw any run directories: one panel per domain, one curve per network
    /// (mean and standard error over the seeds found).
    Plot {
        /// Run directories (each with config.toml and results.csv).
        #[arg(required_unless_present = "reference")]
        runs: Vec<PathBuf>,
        /// A `results.csv` of the reference implementation (columns `Step,Success Rate,…`),
        /// drawn beside the runs as one more series, its files aggregated as seeds (repeatable).
        #[arg(long)]
        reference: Vec<PathBuf>,
        /// Output stem: writes STEM.png, STEM.svg and STEM.csv.
        #[arg(long)]
        out: PathBuf,
        /// Plot the raw evaluations instead of the 10-evaluation running means.
        #[arg(long)]
        raw: bool,
    },
    /// Time the real training loop (after a short prefill), then one evaluation: prints `key:
    /// value` lines on stdout (steps_per_s, update_ms_median, sample_ms_median, act_ms_median,
    /// env_ms_median, eval_s, peak_rss_mb).
    Bench {
        #[command(flatten)]
        network: NetworkArgs,
        /// Training steps to time.
        #[arg(long, default_value_t = 200)]
        steps: u64,
        /// Random steps stored before timing.
        #[arg(long, default_value_t = 2_000)]
        prefill: u64,
    },
    /// Time the training update alone on a synthetic batch of full windows (and the acting
    /// forward on a full history): prints `update_ms_median` and `act_ms_median`. With
    /// `--env gv-memory-5x5` this is the update `bench/pytorch/bench_update.py` times.
    BenchUpdate {
        #[command(flatten)]
        network: NetworkArgs,
        /// Timed updates.
        #[arg(long, default_value_t = 30)]
        reps: usize,
        /// Untimed updates first.
        #[arg(long, default_value_t = 5)]
        warmup: usize,
    },
    /// Print a network's parameter counts (`total` as the reference prints it, `trainable`).
    Params(NetworkArgs),
    /// Convert a policy trained with the reference (`torch.save(state_dict)`) into a policy file
    /// that `dtqn eval --checkpoint` runs.
    ImportTorch {
        /// The reference's `.pt` file.
        file: PathBuf,
        #[command(flatten)]
        network: NetworkArgs,
        /// Where to write the policy.
        #[arg(long)]
        out: PathBuf,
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
    /// Network (see `dtqn models`; case-insensitive).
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
    #[command(flatten)]
    variant: VariantArgs,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    resume: bool,
    /// Move the files of a run already in --out into an `archive-N` folder there and start
    /// afresh (nothing is deleted).
    #[arg(long, conflicts_with = "resume")]
    start_over: bool,
    /// No progress output.
    #[arg(long, short)]
    quiet: bool,
}

/// DTQN variant flags (also config fields), shared by `train`, `params` and `import-torch`.
#[derive(clap::Args, Debug, Default)]
struct VariantArgs {
    /// DTQN combine step: residual (the paper) or gru (GTrXL gate, shared by all layers as the
    /// reference does).
    #[arg(long, value_parser = ["residual", "gru"])]
    gate: Option<String>,
    /// DTQN identity-map reordering (pre-LayerNorm).
    #[arg(long)]
    identity: bool,
    /// Positional encoding (DTQN, ATTN).
    #[arg(long, value_parser = ["learned", "sin", "none"])]
    pos: Option<String>,
    /// Train on the last position of each window only (the paper's ablation).
    #[arg(long)]
    last_only: bool,
    /// DARQN: feed the LSTM the attention-weighted features (Sorokin et al.) instead of the
    /// weights themselves (the reference).
    #[arg(long)]
    darqn_weighted: bool,
}

impl VariantArgs {
    fn apply(&self, cfg: &mut RunConfig) {
        if let Some(g) = &self.gate {
            cfg.network.gate = if g == "gru" { GateKind::Gru } else { GateKind::Residual };
        }
        if self.identity {
            cfg.network.layer_order = LayerOrder::IdentityMap;
        }
        if let Some(p) = &self.pos {
            cfg.network.position = match p.as_str() {
                "sin" => PositionKind::Sinusoidal,
                "none" => PositionKind::None,
                _ => PositionKind::Learned,
            };
        }
        if self.last_only {
            cfg.train.intermediate_q = false;
        }
        if self.darqn_weighted {
            cfg.baselines.darqn_input = DarqnInput::Weighted;
        }
    }
}

/// A network for a domain at the paper's settings: `--env`, `--model` and variant flags.
#[derive(clap::Args, Debug)]
struct NetworkArgs {
    /// Environment name or reference alias (see `dtqn envs`).
    #[arg(long)]
    env: String,
    /// Network (see `dtqn models`; case-insensitive).
    #[arg(long, default_value = "dtqn")]
    model: String,
    /// A TOML file overlaid on the paper's settings (e.g. another d_model).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Backend [default: flex, or the config file's].
    #[arg(long, value_enum)]
    device: Option<DeviceChoice>,
    #[command(flatten)]
    variant: VariantArgs,
}

impl NetworkArgs {
    fn resolve(&self) -> anyhow::Result<ResolvedConfig> {
        let mut cfg = paper_config(&self.env)?;
        if let Some(path) = &self.config {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            cfg = cfg.overlay_toml(&text, &path.display().to_string())?;
        }
        cfg.model = ModelKind::parse(&self.model)?;
        if let Some(d) = self.device {
            cfg.device = d;
        }
        self.variant.apply(&mut cfg);
        cfg.resolve()
    }
}

#[derive(clap::Args, Debug)]
struct ReproduceArgs {
    /// Figure or table id (fig2 … fig12, table1 … table3) or `all`.
    id: String,
    /// Compute scale.
    #[arg(long, value_enum, default_value_t = crate::reproduce::Scale::Smoke)]
    scale: crate::reproduce::Scale,
    /// Seeds 1..=N [default: 2 smoke, 3 laptop, 5 paper].
    #[arg(long)]
    seeds: Option<u64>,
    /// Runs at a time.
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Backend of the runs.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Flex)]
    device: DeviceChoice,
    /// Output directory: figures in OUT/ID/, runs in OUT/runs/.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Only aggregate and draw what the runs wrote.
    #[arg(long)]
    plot_only: bool,
    /// Print the runs and an estimated time; run nothing.
    #[arg(long)]
    dry_run: bool,
    /// `--emit slurm DIR`: write a Slurm job array for the runs instead of running them.
    #[arg(long, num_args = 2, value_names = ["KIND", "DIR"])]
    emit: Option<Vec<String>>,
    /// Plot raw evaluations instead of the running means.
    #[arg(long)]
    raw: bool,
    /// Keep only the first N runs of the plan (trials such as `cargo xtask slurm-check`; the
    /// figure then needs the remaining runs before it can be drawn).
    #[arg(long)]
    limit: Option<usize>,
    /// Only this domain's panel (repeatable; registry names or aliases): to run or redraw a
    /// figure a panel at a time. The figure drawn then has only those panels.
    #[arg(long = "domain", value_name = "DOMAIN")]
    domains: Vec<String>,
    /// Only this series (repeatable): a network (`dtqn`, `drqn`, `attn`, `dqn`, …) or a DTQN
    /// variant's directory name (`dtqn-gate`, `dtqn-pos-sin`, …). E.g. `fig2 --series dtqn
    /// --seeds 5` trains DTQN's five seeds in the tree the figure reads.
    #[arg(long = "series", value_name = "SERIES")]
    series: Vec<String>,
    /// Also copy each run's small files (config.toml, results.csv, losses.csv, finished.json;
    /// never checkpoints) and the figure into DIR, laid out as under --out, so that
    /// `reproduce ID --plot-only --out DIR` redraws it elsewhere (e.g. from a commit).
    #[arg(long, value_name = "DIR")]
    export: Option<PathBuf>,
    /// No progress lines.
    #[arg(long, short)]
    quiet: bool,
}

fn cmd_reproduce(a: ReproduceArgs) -> anyhow::Result<()> {
    let emit_slurm = match a.emit.as_deref() {
        None => None,
        Some([kind, dir]) if kind == "slurm" => Some(PathBuf::from(dir)),
        Some([kind, _]) => bail!("--emit {kind}: only `slurm` is supported"),
        Some(_) => bail!("--emit takes KIND DIR"),
    };
    if a.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    crate::reproduce::reproduce(
        &a.id,
        &crate::reproduce::ReproduceOptions {
            scale: a.scale,
            seeds: a.seeds,
            jobs: a.jobs,
            device: a.device,
            out: a.out,
            plot_only: a.plot_only,
            dry_run: a.dry_run,
            emit_slurm,
            raw: a.raw,
            limit: a.limit,
            domains: a.domains,
            series: a.series,
            export: a.export,
            quiet: a.quiet,
        },
    )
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
    /// Print every step first: episode, step, the observation acted on, the Q-values, the
    /// greedy action and the reward (to see where a policy loops).
    #[arg(long)]
    trace: bool,
}

/// Resolves `dtqn train` flags into a config and a run directory.
fn resolve_train(args: &TrainArgs) -> anyhow::Result<(ResolvedConfig, PathBuf)> {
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
    args.variant.apply(&mut cfg);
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
        &TrainOptions {
            resume: args.resume,
            progress,
            stop_after_step: None,
            start_over: args.start_over,
        },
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
    println!(
        "{:<24} {:<22} {:>7} {:>10}  {:<29} aliases",
        "name", "observation", "actions", "time limit", "Python (gymnasium.make)"
    );
    for e in list_envs() {
        let limit = e.spec.max_episode_steps.map_or("none".to_string(), |l| l.to_string());
        println!(
            "{:<24} {:<22} {:>7} {:>10}  {:<29} {}",
            e.name,
            e.spec.observation.describe(),
            e.spec.n_actions,
            limit,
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
    let policy = crate::checkpoint::load_policy(&path)?;
    let mut cfg = RunConfig::from_toml(&policy.config_toml, &path.display().to_string())?;
    if let Some(d) = args.device {
        cfg.device = d;
    }
    let episodes = args.episodes.unwrap_or(cfg.eval.episodes);
    if episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let seed = args.seed.unwrap_or(cfg.seed);
    let o = with_network(
        &NetworkChoice::of(&cfg),
        EvalJob { cfg: &cfg, weights: policy.weights, episodes, seed, trace: args.trace },
    )?;
    match policy.step_done {
        Some(step) => println!("checkpoint: {} (after step {step})", path.display()),
        None => println!("policy: {} (imported)", path.display()),
    }
    println!("episodes: {episodes}");
    println!("success_rate: {:.4}", o.success_rate);
    println!("return: {:.4}", o.mean_return);
    println!("episode_length: {:.2}", o.mean_length);
    Ok(())
}

fn cmd_conformance(files: &[PathBuf]) -> anyhow::Result<()> {
    let (mut passed, mut failed) = (0, 0);
    for path in files {
        let report = dtqn_envs::conformance::replay_jsonl(&crate::read_maybe_gz(path)?)
            .with_context(|| path.display().to_string())?;
        if report.episodes == 0 {
            bail!("{}: no recorded episodes in the file", path.display());
        }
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

fn cmd_parity(
    cases: &[PathBuf],
    device: DeviceChoice,
    update_path: Option<crate::parity_update::UpdatePath>,
) -> anyhow::Result<()> {
    use crate::parity_update::{Sabotage, UpdatePath, is_update_case, run_update_case};
    let device = device.device()?;
    let cases = crate::parity::expand_cases(cases)?;
    let paths = match update_path {
        Some(p) => vec![p],
        None => vec![UpdatePath::Fused, UpdatePath::Autodiff],
    };
    let (mut passed, mut failed) = (0, 0);
    for path in &cases {
        if cases.len() > 1 {
            println!("{}", path.display());
        }
        let lines = match is_update_case(path) {
            Ok(true) => run_update_case(path, &device, &paths, Sabotage::None).map(|(l, notes)| {
                for n in notes {
                    println!("note: {n}");
                }
                l
            }),
            Ok(false) => crate::parity::run_case(path, &device),
            Err(e) => Err(e),
        };
        // A case that cannot be run counts as a failure; the others still run.
        let lines = match lines {
            Ok(lines) => lines,
            Err(e) => {
                let (msg, shown) = (format!("{e:#}"), path.display().to_string());
                if msg.starts_with(&shown) {
                    println!("error: {msg}");
                } else {
                    println!("error: {shown}: {msg}");
                }
                failed += 1;
                continue;
            }
        };
        for line in lines {
            println!("{line}");
            if line.ok() { passed += 1 } else { failed += 1 }
        }
    }
    println!("{passed} passed, {failed} failed");
    if failed > 0 {
        bail!("{failed} outputs differ from the reference");
    }
    Ok(())
}

fn cmd_bench(args: &NetworkArgs, steps: u64, prefill: u64) -> anyhow::Result<()> {
    if steps == 0 {
        bail!("--steps must be at least 1");
    }
    let cfg = args.resolve()?;
    eprintln!(
        "bench: {} on {} (d_model {}, k {}), {prefill} prefill steps, then {steps} timed steps",
        cfg.model.name(),
        cfg.env.name,
        cfg.network.d_model,
        cfg.train.context_len
    );
    let r = trainer::bench(&cfg, steps, prefill, true)?;
    eprintln!("{}", r.update_route);
    println!("steps: {}", r.steps);
    println!("steps_per_s: {:.3}", r.steps_per_s);
    println!("update_ms_median: {:.3}", r.update_ms_median);
    println!("sample_ms_median: {:.4}", r.sample_ms_median);
    println!("act_ms_median: {:.4}", r.act_ms_median);
    println!("env_ms_median: {:.5}", r.env_ms_median);
    println!("eval_s: {:.3}", r.eval_s.unwrap_or(f64::NAN));
    println!("peak_rss_mb: {:.1}", r.peak_rss_mb);
    Ok(())
}

fn cmd_bench_update(args: &NetworkArgs, reps: usize, warmup: usize) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    eprintln!(
        "bench-update: {} on {} (batch {}, k {}, d_model {}), {warmup} + {reps} updates",
        cfg.model.name(),
        cfg.env.name,
        cfg.train.batch_size,
        cfg.train.context_len,
        cfg.network.d_model
    );
    let r = trainer::bench_update(&cfg, reps, warmup)?;
    eprintln!("{}", r.update_route);
    println!("update_ms_median: {:.3}", r.update_ms_median);
    println!("act_ms_median: {:.4}", r.act_ms_median);
    Ok(())
}

fn cmd_params(args: &NetworkArgs) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    let (total, trainable) = crate::networks::param_counts(&cfg)?;
    println!("total: {total}");
    println!("trainable: {trainable}");
    Ok(())
}

/// Loads a reference `state_dict` into the config's network and returns its weights.
struct ImportJob<'a> {
    cfg: &'a RunConfig,
    file: &'a std::path::Path,
}

impl WithNetwork for ImportJob<'_> {
    type Output = anyhow::Result<Vec<u8>>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        use burn::module::Module;
        let cfg = self.cfg;
        let device = burn::tensor::Device::flex();
        let spec = trainer::run_input_spec(cfg)?;
        let state = crate::load_state_dict(self.file)?;
        let net = net_cfg.init(&spec, cfg.seed, &device).load_torch(&state, &device).with_context(
            || {
                format!(
                    "{} does not fit --model {} --env {}",
                    self.file.display(),
                    cfg.model.name(),
                    cfg.env.name
                )
            },
        )?;
        net.into_record().into_bytes().map(|b| b.to_vec()).map_err(|e| anyhow::anyhow!("{e:?}"))
    }
}

fn cmd_import_torch(
    file: &std::path::Path,
    args: &NetworkArgs,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    let weights = with_network(&NetworkChoice::of(&cfg), ImportJob { cfg: &cfg, file })?;
    crate::checkpoint::save_policy(out, &cfg.to_toml(), weights)?;
    println!(
        "wrote {} ({} on {}); run it with `dtqn eval --checkpoint {}`",
        out.display(),
        cfg.model.name(),
        cfg.env.name,
        out.display()
    );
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
        Command::Models => {
            cmd_models();
            Ok(())
        }
        Command::Presets => {
            cmd_presets();
            Ok(())
        }
        Command::Eval(a) => cmd_eval(a),
        Command::Conformance { files } => cmd_conformance(&files),
        Command::Parity { cases, device, update_path } => cmd_parity(&cases, device, update_path),
        Command::Params(a) => cmd_params(&a),
        Command::Bench { network, steps, prefill } => cmd_bench(&network, steps, prefill),
        Command::BenchUpdate { network, reps, warmup } => cmd_bench_update(&network, reps, warmup),
        Command::Reproduce(a) => cmd_reproduce(a),
        Command::Plot { runs, reference, out, raw } => {
            crate::runplot::plot_runs(&runs, &reference, &out, raw)
        }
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

/// Loads a policy's weights into the run's network and evaluates it.
struct EvalJob<'a> {
    cfg: &'a RunConfig,
    weights: Vec<u8>,
    episodes: usize,
    seed: u64,
    trace: bool,
}

impl WithNetwork for EvalJob<'_> {
    type Output = anyhow::Result<EvalOutcome>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        let cfg = self.cfg;
        let device = cfg.device.device()?;
        let mut env = make_env(&cfg.env)?;
        let spec = input_spec(env.as_ref(), cfg.train.context_len);
        let net = trainer::load_module(net_cfg.init(&spec, cfg.seed, &device), self.weights)?;
        let cap = cfg.eval.max_steps_without_limit.unwrap_or(5_000);
        let mut stdout = std::io::stdout().lock();
        let trace = self.trace.then_some(&mut stdout as &mut dyn std::io::Write);
        evaluate(&net, env.as_mut(), self.episodes, cap, Some(self.seed), &device, trace)
    }
}
