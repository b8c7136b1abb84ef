//! The `dtqn` command line's definitions (clap): the subcommands, their flags and defaults, and
//! how the shared flag groups (`VariantArgs`, `NetworkArgs`) turn into a config. What each
//! command does is in `run.rs` and `tools.rs`.

use crate::config::{ModelKind, ResolvedConfig, RunConfig, paper_config};
use crate::device::DeviceChoice;
use anyhow::Context;
use clap::{Parser, Subcommand};
use dtqn_baselines::DarqnInput;
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use std::path::PathBuf;

/// Deep Transformer Q-Networks for partially observable RL.
#[derive(Parser, Debug)]
#[command(name = "dtqn", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub(super) command: Command,
}

#[derive(Subcommand, Debug)]
pub(super) enum Command {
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
    /// Whether this machine repeats a recorded run: trains its config.toml for its first
    /// evaluations and compares every row (all columns but `hours`) with its CSVs. Exit status 1
    /// where a cell differs (results repeat per CPU kind).
    CheckRepeat {
        /// The run directory (config.toml, results.csv, losses.csv).
        run: PathBuf,
        /// Evaluations to train for and compare (the rows at steps 0, period, …).
        #[arg(long, default_value_t = 2)]
        evals: u64,
        /// Keep the short run here [default: a temporary directory, kept only when it differs].
        #[arg(long)]
        out: Option<PathBuf>,
        /// No progress lines.
        #[arg(short, long)]
        quiet: bool,
    },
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
        /// Output stem: writes STEM.png, STEM.svg, STEM.csv and STEM.md (a dot in STEM is kept;
        /// one of those extensions typed at the end is taken off).
        #[arg(long)]
        out: PathBuf,
        /// Plot the raw evaluations instead of the 10-evaluation running means.
        #[arg(long)]
        raw: bool,
        /// One curve per run (labelled with its seed) instead of each series' mean over seeds.
        #[arg(long)]
        per_seed: bool,
    },
    /// Time the real training loop (after a short prefill), then one evaluation: prints `key:
    /// value` lines on stdout (steps_per_s, update_ms_median, sample_ms_median, act_ms_median,
    /// env_ms_median, eval_s, eval_steps, eval_episode_cap, peak_rss_mb).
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
pub(super) struct TrainArgs {
    /// Environment name or reference alias (see `dtqn envs`).
    #[arg(long)]
    pub(super) env: Option<String>,
    /// Network (see `dtqn models`; case-insensitive).
    #[arg(long)]
    pub(super) model: Option<String>,
    /// Seed [default: 1, or the preset's].
    #[arg(long)]
    pub(super) seed: Option<u64>,
    /// Training steps after prefill [default: 2,000,000, or the preset's].
    #[arg(long)]
    pub(super) steps: Option<u64>,
    /// Run directory [default: runs/<env>-<seed>].
    #[arg(long)]
    pub(super) out: Option<PathBuf>,
    /// A TOML file overlaid on the preset (or on the paper's settings for --env).
    #[arg(long)]
    pub(super) config: Option<PathBuf>,
    /// A named preset (see `dtqn presets`).
    #[arg(long)]
    pub(super) preset: Option<String>,
    /// Backend.
    #[arg(long, value_enum)]
    pub(super) device: Option<DeviceChoice>,
    #[command(flatten)]
    pub(super) variant: VariantArgs,
    /// Continue the run in --out from its last checkpoint.
    #[arg(long)]
    pub(super) resume: bool,
    /// Move the files of a run already in --out into an `archive-N` folder there and start
    /// afresh (nothing is deleted).
    #[arg(long, conflicts_with = "resume")]
    pub(super) start_over: bool,
    /// No progress output.
    #[arg(long, short)]
    pub(super) quiet: bool,
}

/// DTQN variant flags (also config fields), shared by `train`, `params` and `import-torch`.
#[derive(clap::Args, Debug, Default)]
pub(super) struct VariantArgs {
    /// DTQN combine step: residual (the paper) or gru (GTrXL gate, shared by all layers as the
    /// reference does).
    #[arg(long, value_parser = ["residual", "gru"])]
    pub(super) gate: Option<String>,
    /// DTQN identity-map reordering (pre-LayerNorm).
    #[arg(long)]
    pub(super) identity: bool,
    /// Positional encoding (DTQN, ATTN).
    #[arg(long, value_parser = ["learned", "sin", "none"])]
    pub(super) pos: Option<String>,
    /// Train on the last position of each window only (the paper's ablation).
    #[arg(long)]
    pub(super) last_only: bool,
    /// DARQN: feed the LSTM the attention-weighted features (Sorokin et al.) instead of the
    /// weights themselves (the reference).
    #[arg(long)]
    pub(super) darqn_weighted: bool,
}

impl VariantArgs {
    pub(super) fn apply(&self, cfg: &mut RunConfig) {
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
pub(super) struct NetworkArgs {
    /// Environment name or reference alias (see `dtqn envs`).
    #[arg(long)]
    pub(super) env: String,
    /// Network (see `dtqn models`; case-insensitive).
    #[arg(long, default_value = "dtqn")]
    pub(super) model: String,
    /// A TOML file overlaid on the paper's settings (e.g. another d_model).
    #[arg(long)]
    pub(super) config: Option<PathBuf>,
    /// Backend [default: flex, or the config file's].
    #[arg(long, value_enum)]
    pub(super) device: Option<DeviceChoice>,
    #[command(flatten)]
    pub(super) variant: VariantArgs,
}

impl NetworkArgs {
    pub(super) fn resolve(&self) -> anyhow::Result<ResolvedConfig> {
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
pub(super) struct ReproduceArgs {
    /// Figure or table id (fig2 … fig12, table1 … table3) or `all`.
    pub(super) id: String,
    /// Compute scale.
    #[arg(long, value_enum, default_value_t = crate::reproduce::Scale::Smoke)]
    pub(super) scale: crate::reproduce::Scale,
    /// Seeds 1..=N [default: 2 smoke, 3 laptop, 5 paper].
    #[arg(long)]
    pub(super) seeds: Option<u64>,
    /// Runs at a time.
    #[arg(long, default_value_t = 2)]
    pub(super) jobs: usize,
    /// Backend of the runs.
    #[arg(long, value_enum, default_value_t = DeviceChoice::Flex)]
    pub(super) device: DeviceChoice,
    /// Output directory: figures in OUT/ID/, runs in OUT/runs/.
    #[arg(long, default_value = "results")]
    pub(super) out: PathBuf,
    /// Only aggregate and draw what the runs wrote.
    #[arg(long)]
    pub(super) plot_only: bool,
    /// Print the runs and an estimated time; run nothing.
    #[arg(long)]
    pub(super) dry_run: bool,
    /// `--emit slurm DIR`: write a Slurm job array for the runs instead of running them.
    #[arg(long, num_args = 2, value_names = ["KIND", "DIR"])]
    pub(super) emit: Option<Vec<String>>,
    /// Plot raw evaluations instead of the running means.
    #[arg(long)]
    pub(super) raw: bool,
    /// Keep only the first N runs of the plan (trials such as `cargo xtask slurm-check`; the
    /// figure then needs the remaining runs before it can be drawn).
    #[arg(long)]
    pub(super) limit: Option<usize>,
    /// Only this domain's panel (repeatable; registry names or aliases): to run or redraw a
    /// figure a panel at a time. What is drawn then has only those panels, under a name of its
    /// own (`OUT/fig6/fig6.heavenhell.png`; `--series`, a non-default `--seeds` and `--raw`
    /// add to the name), so the whole figure is never replaced by a part of it.
    #[arg(long = "domain", value_name = "DOMAIN")]
    pub(super) domains: Vec<String>,
    /// Only this series (repeatable): a network (`dtqn`, `drqn`, `attn`, `dqn`, …) or a DTQN
    /// variant's directory name (`dtqn-gate`, `dtqn-pos-sin`, …). E.g. `fig2 --series dtqn
    /// --seeds 5` trains DTQN's five seeds in the tree the figure reads.
    #[arg(long = "series", value_name = "SERIES")]
    pub(super) series: Vec<String>,
    /// Also copy each run's small files (config.toml, results.csv, losses.csv, finished.json;
    /// never checkpoints) and the figure into DIR, laid out as under --out, so that
    /// `reproduce ID --plot-only --out DIR` redraws it elsewhere (e.g. from a commit).
    #[arg(long, value_name = "DIR")]
    pub(super) export: Option<PathBuf>,
    /// No progress lines.
    #[arg(long, short)]
    pub(super) quiet: bool,
}

#[derive(clap::Args, Debug)]
pub(super) struct EvalArgs {
    /// A run directory or its checkpoint.bin: the run's last checkpoint, saved every
    /// `checkpoint.every_evals` evaluations, so not the final weights when the number of
    /// evaluations is not a multiple of it (the step it was saved after is printed).
    #[arg(long)]
    pub(super) checkpoint: PathBuf,
    /// Episodes [default: the run's eval.episodes].
    #[arg(long)]
    pub(super) episodes: Option<usize>,
    /// Seed of the evaluation environment [default: the run's seed].
    #[arg(long)]
    pub(super) seed: Option<u64>,
    /// Backend [default: the run's].
    #[arg(long, value_enum)]
    pub(super) device: Option<DeviceChoice>,
    /// Print every step first: episode, step, the observation acted on, the Q-values, the
    /// greedy action and the reward (to see where a policy loops).
    #[arg(long)]
    pub(super) trace: bool,
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// clap checks a command's definition only when it is parsed; this parses none, so check
    /// every subcommand's flags here (duplicate names, a `required_unless_present` or
    /// `conflicts_with` naming no flag, a default its parser rejects).
    #[test]
    fn the_command_line_definition_is_consistent() {
        Cli::command().debug_assert();
    }
}
