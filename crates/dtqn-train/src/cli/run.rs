//! The commands that train and evaluate: `train` (and `--resume`), `eval` (a checkpoint or an
//! imported policy, greedily, with `--trace`), `check-repeat` (handed to `crate::repeat`) and
//! `reproduce` (handed to `crate::reproduce`).

use super::args::{EvalArgs, ReproduceArgs, TrainArgs};
use crate::config::{ModelKind, ResolvedConfig, RunConfig, paper_config};
use crate::networks::CatalogueNetwork;
use crate::networks::{NetworkChoice, WithNetwork, with_network};
use crate::overestimate::Overestimates;
use crate::presets::preset;
use crate::progress::Progress;
use crate::repeat::RepeatOptions;
use crate::trainer::{self, EvalOutcome, TrainOptions, evaluate, files, input_spec};
use anyhow::{Context, bail};
use dtqn_envs::make_env;
use dtqn_model::QNetworkConfig;
use std::path::PathBuf;

pub(super) fn cmd_reproduce(a: ReproduceArgs) -> anyhow::Result<()> {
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

/// Resolves `dtqn train` flags into a config and a run directory.
pub(super) fn resolve_train(args: &TrainArgs) -> anyhow::Result<(ResolvedConfig, PathBuf)> {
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

pub(super) fn cmd_train(args: TrainArgs) -> anyhow::Result<()> {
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
    let losses = out.join(files::LOSSES);
    if let (Some(bound), true) = (dtqn_envs::registry::return_bound(&cfg.env.name), losses.exists())
    {
        let rows: Vec<dtqn_analysis::LossRecord> = dtqn_analysis::read_csv(&losses)?;
        if let Some(o) = Overestimates::of(&rows, bound) {
            eprintln!("{}", o.summary(&cfg.env.name));
        }
    }
    Ok(())
}

pub(super) fn cmd_check_repeat(
    run: &std::path::Path,
    evals: u64,
    out: Option<PathBuf>,
    quiet: bool,
) -> anyhow::Result<()> {
    let progress = if quiet { Progress::Quiet } else { Progress::Auto };
    let report = crate::repeat::check(run, &RepeatOptions { evals, out, progress })?;
    for line in report.lines() {
        println!("{line}");
    }
    if !report.repeats() {
        bail!("{} is not repeated on this machine", run.display());
    }
    Ok(())
}

pub(super) fn cmd_eval(args: EvalArgs) -> anyhow::Result<()> {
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
    println!("unfinished: {} (episodes ended by the step limit, not by the task)", o.unfinished);
    Ok(())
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
