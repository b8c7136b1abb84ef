//! `dtqn reproduce ID`: every figure and table of the paper from runs, end to end.
//!
//! A figure id expands to a plan of runs (domain × network/variant × seed) at a scale; each run
//! is an independent `dtqn train` process with its resolved config, in a directory keyed by
//! scale, domain, series and seed, so figures share runs and a re-run skips finished runs and
//! resumes interrupted ones from their checkpoints. Then the figure is drawn from what the runs
//! wrote.

use crate::config::{ModelKind, RunConfig};
use crate::device::DeviceChoice;
pub use crate::scale::Scale;
use anyhow::{Context, bail};
use dtqn_analysis::plot::{self, LineFigure, Panel, Series, XAxis, colors};
use dtqn_analysis::table::{Table, write_aggregated_csv};
use dtqn_analysis::{EvalRecord, Metric, aggregate, final_success, mean_stderr};
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use plotters::style::RGBColor;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One curve of a figure: a network, or a DTQN variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeriesKind {
    /// A network at its defaults.
    Model(ModelKind),
    /// DTQN with GRU gates and identity-map reordering.
    GateIdentity,
    /// DTQN with GRU gates.
    Gate,
    /// DTQN with identity-map reordering.
    Identity,
    /// DTQN with sinusoidal positions.
    Sinusoidal,
    /// DTQN without positions.
    NoPositions,
    /// DTQN trained on the last position only.
    LastOnly,
}

impl SeriesKind {
    /// Directory name.
    pub fn key(self) -> String {
        match self {
            Self::Model(m) => m.name().into(),
            Self::GateIdentity => "dtqn-gate-identity".into(),
            Self::Gate => "dtqn-gate".into(),
            Self::Identity => "dtqn-identity".into(),
            Self::Sinusoidal => "dtqn-pos-sin".into(),
            Self::NoPositions => "dtqn-pos-none".into(),
            Self::LastOnly => "dtqn-last-only".into(),
        }
    }

    /// Legend label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Model(ModelKind::Dtqn) => "DTQN",
            Self::Model(ModelKind::Dqn) => "DQN",
            Self::Model(ModelKind::Drqn) => "DRQN",
            Self::Model(ModelKind::Adrqn) => "ADRQN",
            Self::Model(ModelKind::Darqn) => "DARQN",
            Self::Model(ModelKind::Attn) => "ATTN",
            Self::GateIdentity => "Gate and identity",
            Self::Gate => "Gate only",
            Self::Identity => "Identity only",
            Self::Sinusoidal => "Sinusoidal",
            Self::NoPositions => "None",
            Self::LastOnly => "No intermediate Q",
        }
    }

    /// The paper's colour for it.
    pub fn color(self) -> RGBColor {
        match self {
            Self::Model(ModelKind::Dtqn) => colors::DTQN,
            Self::Model(ModelKind::Dqn) => colors::DQN,
            Self::Model(ModelKind::Drqn) => colors::DRQN,
            Self::Model(ModelKind::Adrqn) => colors::ADRQN,
            Self::Model(ModelKind::Darqn) => colors::DARQN,
            Self::Model(ModelKind::Attn) => colors::ATTN,
            Self::GateIdentity => colors::GATE_IDENTITY,
            Self::Gate => colors::GATE,
            Self::Identity => colors::IDENTITY,
            Self::Sinusoidal => colors::SINUSOIDAL,
            Self::NoPositions => colors::NO_POSITIONS,
            Self::LastOnly => colors::LAST_ONLY,
        }
    }

    pub(crate) fn apply(self, c: &mut RunConfig) {
        c.model = match self {
            Self::Model(m) => m,
            _ => ModelKind::Dtqn,
        };
        let n = &mut c.network;
        match self {
            Self::GateIdentity => {
                n.gate = GateKind::Gru;
                n.layer_order = LayerOrder::IdentityMap;
            }
            Self::Gate => n.gate = GateKind::Gru,
            Self::Identity => n.layer_order = LayerOrder::IdentityMap,
            Self::Sinusoidal => n.position = PositionKind::Sinusoidal,
            Self::NoPositions => n.position = PositionKind::None,
            Self::LastOnly => c.train.intermediate_q = false,
            Self::Model(_) => {}
        }
    }
}

const DTQN: SeriesKind = SeriesKind::Model(ModelKind::Dtqn);
const ALL_DOMAINS: [&str; 8] = [
    "hallway",
    "heavenhell",
    "gv-memory-5x5",
    "gv-memory-7x7",
    "gv-memory-9x9",
    "gv-memory-four-rooms-7x7",
    "car-flag",
    "memory-cards",
];
const ABLATION_DOMAINS: [&str; 4] = ["gv-memory-7x7", "memory-cards", "hallway", "heavenhell"];
const TABLE1_DOMAINS: [&str; 3] = ["gv-memory-7x7", "memory-cards", "hallway"];

/// What a figure id draws.
#[derive(Clone, Debug, PartialEq)]
pub enum FigureKind {
    /// Learning curves, one panel per domain, against these horizontal axes.
    Curves(Vec<XAxis>),
    /// Gridverse states and observations (no runs).
    Gridverse,
    /// Attention bars of a trained DTQN on the (single) domain.
    Attention,
    /// Cosine similarity of learned positions, beside the sinusoidal table.
    Positions,
    /// The ablation table.
    Ablations,
    /// The hyperparameters (no runs).
    Hyperparameters,
    /// Parameter counts and time to 1M steps.
    ModelComparison,
}

/// A figure or table id: its domains, series and kind.
#[derive(Clone, Debug, PartialEq)]
pub struct FigureSpec {
    /// The paper's id (`fig2`, `table1`, …).
    pub id: &'static str,
    /// Domains (panels).
    pub domains: Vec<&'static str>,
    /// Series.
    pub series: Vec<SeriesKind>,
    /// What is drawn.
    pub kind: FigureKind,
}

/// Every id `reproduce` accepts.
pub const IDS: [&str; 15] = [
    "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "fig12",
    "table1", "table2", "table3", "all",
];

/// The spec of `id`.
pub fn figure(id: &str) -> anyhow::Result<FigureSpec> {
    use ModelKind::*;
    use SeriesKind::*;
    let m = SeriesKind::Model;
    let spec = |id, domains: &[&'static str], series: Vec<SeriesKind>, kind| FigureSpec {
        id,
        domains: domains.to_vec(),
        series,
        kind,
    };
    let curves = || FigureKind::Curves(vec![XAxis::Steps]);
    Ok(match id.to_ascii_lowercase().as_str() {
        "fig2" => spec("fig2", &ALL_DOMAINS, vec![DTQN, m(Attn), m(Drqn), m(Dqn)], curves()),
        "fig3" => spec("fig3", &[], vec![], FigureKind::Gridverse),
        "fig4" => spec("fig4", &["gv-memory-7x7"], vec![DTQN], FigureKind::Attention),
        "fig10" => spec("fig10", &["gv-memory-5x5"], vec![DTQN], FigureKind::Attention),
        "fig11" => spec("fig11", &["gv-memory-7x7"], vec![DTQN], FigureKind::Attention),
        "fig5" => {
            spec("fig5", &TABLE1_DOMAINS, vec![DTQN, m(Drqn), m(Darqn), m(Adrqn), m(Dqn)], curves())
        }
        "fig6" => {
            spec("fig6", &ABLATION_DOMAINS, vec![DTQN, GateIdentity, Gate, Identity], curves())
        }
        "fig7" => spec("fig7", &ABLATION_DOMAINS, vec![DTQN, Sinusoidal, NoPositions], curves()),
        "fig8" => spec("fig8", &ABLATION_DOMAINS, vec![DTQN, LastOnly], curves()),
        "fig9" => spec(
            "fig9",
            &["gv-memory-5x5"],
            vec![DTQN, m(Drqn), m(Dqn)],
            FigureKind::Curves(vec![XAxis::Steps, XAxis::Hours]),
        ),
        "fig12" => spec("fig12", &TABLE1_DOMAINS, vec![DTQN], FigureKind::Positions),
        "table1" => spec(
            "table1",
            &TABLE1_DOMAINS,
            vec![DTQN, GateIdentity, Gate, Identity, Sinusoidal, NoPositions, LastOnly],
            FigureKind::Ablations,
        ),
        "table2" => spec("table2", &ALL_DOMAINS, vec![DTQN], FigureKind::Hyperparameters),
        "table3" => spec(
            "table3",
            &["gv-memory-5x5"],
            vec![DTQN, m(Drqn), m(Dqn)],
            FigureKind::ModelComparison,
        ),
        other => bail!("unknown figure id `{other}`; available: {}", IDS.join(", ")),
    })
}

/// One planned run.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Domain.
    pub domain: &'static str,
    /// Series.
    pub series: SeriesKind,
    /// Seed.
    pub seed: u64,
    /// Its resolved configuration.
    pub config: RunConfig,
    /// Its directory.
    pub dir: PathBuf,
}

/// The runs `spec` needs at `scale` with `seeds` seeds (1..=seeds), under `out`.
pub fn plan(
    spec: &FigureSpec,
    scale: Scale,
    seeds: u64,
    device: DeviceChoice,
    out: &Path,
) -> anyhow::Result<Vec<PlannedRun>> {
    let mut runs = Vec::new();
    if matches!(spec.kind, FigureKind::Gridverse | FigureKind::Hyperparameters) {
        return Ok(runs);
    }
    // Attention and position figures read one trained agent per domain (seed 1).
    let seeds =
        if matches!(spec.kind, FigureKind::Attention | FigureKind::Positions) { 1 } else { seeds };
    for &domain in &spec.domains {
        for &series in &spec.series {
            for seed in 1..=seeds {
                let mut config = scale.config(domain, series, seed)?;
                config.device = device;
                let dir = out
                    .join("runs")
                    .join(scale.name())
                    .join(domain)
                    .join(series.key())
                    .join(format!("seed-{seed}"));
                runs.push(PlannedRun { domain, series, seed, config, dir });
            }
        }
    }
    Ok(runs)
}

/// Whether a `dtqn train` holds `dir` (its run-directory lock).
fn held_by_live_process(dir: &Path) -> bool {
    crate::lock::RunLock::is_held(dir)
}

fn is_finished(dir: &Path) -> bool {
    dir.join(crate::trainer::files::FINISHED).exists()
}

/// Runs every unfinished run, `jobs` at a time, as `dtqn train` child processes (the current
/// executable). Finished runs are skipped; interrupted ones resume from their checkpoints.
pub fn execute(runs: &[PlannedRun], jobs: usize, quiet: bool) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating the dtqn executable")?;
    let todo: Vec<&PlannedRun> = runs.iter().filter(|r| !is_finished(&r.dir)).collect();
    let skipped = runs.len() - todo.len();
    if !quiet {
        eprintln!(
            "{} runs: {} already finished, {} to run ({} at a time)",
            runs.len(),
            skipped,
            todo.len(),
            jobs
        );
    }
    let mut pending: std::collections::VecDeque<&PlannedRun> = todo.into_iter().collect();
    let mut active: Vec<(std::process::Child, &PlannedRun, Instant)> = Vec::new();
    let mut done = skipped;
    let mut failures = Vec::new();
    loop {
        let mut deferred = 0;
        while active.len() < jobs.max(1) && deferred < pending.len() {
            let Some(run) = pending.pop_front() else { break };
            // A run still trained by an earlier, killed `reproduce` (its orphaned child) is
            // waited for, not started twice.
            if held_by_live_process(&run.dir) {
                pending.push_back(run);
                deferred += 1;
                continue;
            }
            std::fs::create_dir_all(&run.dir)
                .with_context(|| format!("creating {}", run.dir.display()))?;
            let requested = run.dir.join("requested.toml");
            crate::fs::write(&requested, run.config.to_toml())?;
            let log = crate::fs::create(run.dir.join("train.log"))?;
            let child = std::process::Command::new(&exe)
                .args(["train", "--env", &run.config.env.name, "--config"])
                .arg(&requested)
                .arg("--out")
                .arg(&run.dir)
                .args(["--resume", "--quiet"])
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .context("starting dtqn train")?;
            active.push((child, run, Instant::now()));
        }
        if active.is_empty() && !pending.is_empty() {
            std::thread::sleep(Duration::from_millis(500));
            continue;
        }
        if active.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut i = 0;
        while i < active.len() {
            if let Some(status) = active[i].0.try_wait()? {
                let (_, run, started) = active.remove(i);
                done += 1;
                let what = format!("{} {} seed {}", run.domain, run.series.key(), run.seed);
                if status.success() {
                    if !quiet {
                        eprintln!(
                            "[{done}/{}] {what}: {:.0} s",
                            runs.len(),
                            started.elapsed().as_secs_f64()
                        );
                    }
                } else {
                    failures.push(format!("{what} (see {})", run.dir.join("train.log").display()));
                }
            } else {
                i += 1;
            }
        }
    }
    if !failures.is_empty() {
        bail!("{} runs failed: {}", failures.len(), failures.join("; "));
    }
    Ok(())
}

fn load_runs(runs: &[&PlannedRun]) -> anyhow::Result<Vec<Vec<EvalRecord>>> {
    runs.iter()
        .map(|r| {
            let path = r.dir.join(crate::trainer::files::RESULTS);
            if !path.exists() {
                bail!("{}: no results (run it first, or drop --plot-only)", path.display());
            }
            Ok(dtqn_analysis::read_eval_log(&path, false)?)
        })
        .collect()
}

pub(crate) fn domain_title(domain: &str) -> String {
    match domain {
        "hallway" => "Hallway".into(),
        "heavenhell" => "Heaven hell".into(),
        "gv-memory-5x5" => "Gridverse memory 5x5".into(),
        "gv-memory-7x7" => "Gridverse memory 7x7".into(),
        "gv-memory-9x9" => "Gridverse memory 9x9".into(),
        "gv-memory-four-rooms-7x7" => "Gridverse four rooms 7x7".into(),
        "car-flag" => "Car flag".into(),
        "memory-cards" => "Memory cards".into(),
        other => other.into(),
    }
}

/// Learning-curve panels of `spec` from its runs.
pub fn curve_panels(
    spec: &FigureSpec,
    runs: &[PlannedRun],
    metric: Metric,
) -> anyhow::Result<Vec<Panel>> {
    let mut panels = Vec::new();
    for &domain in &spec.domains {
        let mut series = Vec::new();
        for &s in &spec.series {
            let of: Vec<&PlannedRun> =
                runs.iter().filter(|r| r.domain == domain && r.series == s).collect();
            let logs = load_runs(&of)?;
            let mut label = s.label().to_string();
            if spec.id == "fig7" && s == DTQN {
                label = "Learned".into();
            }
            let color = if spec.id == "fig7" && s == DTQN { colors::LEARNED } else { s.color() };
            series.push(Series { label, color, points: aggregate(&logs, metric) });
        }
        panels.push(Panel { title: domain_title(domain), series, x: XAxis::Steps });
    }
    Ok(panels)
}

/// Draws `spec` from its runs into `out/ID/`.
pub fn draw(
    spec: &FigureSpec,
    scale: Scale,
    runs: &[PlannedRun],
    metric: Metric,
    out: &Path,
) -> anyhow::Result<Vec<PathBuf>> {
    let dir = out.join(spec.id);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let stem = dir.join(spec.id);
    let mut written = Vec::new();
    match &spec.kind {
        FigureKind::Curves(axes) => {
            let panels = curve_panels(spec, runs, metric)?;
            // A second axis (fig9: wall-clock time) adds a copy of every panel against it.
            let mut drawn = Vec::new();
            for &x in axes {
                for p in &panels {
                    let mut p = Panel { x, ..p.clone() };
                    if axes.len() > 1 {
                        let axis =
                            if x == XAxis::Steps { "environment steps" } else { "wall-clock time" };
                        p.title = format!("{} ({axis})", p.title);
                    }
                    drawn.push(p);
                }
            }
            let y_range = if metric == Metric::MeanReturn { (-30.0, 5.0) } else { (0.0, 1.0) };
            let fig = LineFigure { panels: drawn, y_label: metric.label().into(), y_range };
            plot::write_line_figure(&fig, &stem)?;
            write_aggregated_csv(&LineFigure { panels, ..fig }, &stem.with_extension("csv"))?;
            written.extend(["png", "svg", "csv"].map(|e| stem.with_extension(e)));
        }
        FigureKind::Gridverse => {
            crate::render::figure3(1, &stem)?;
            written.extend(["png", "svg"].map(|e| stem.with_extension(e)));
        }
        FigureKind::Attention => {
            let run = runs.first().context("an attention figure needs its run")?;
            crate::figures::attention_figure(
                run,
                &format!("{} — {}", spec.id, domain_title(run.domain)),
                &stem,
            )?;
            written.extend(["png", "svg", "csv"].map(|e| stem.with_extension(e)));
        }
        FigureKind::Positions => {
            crate::figures::position_figure(runs, &stem)?;
            written.extend(["png", "svg", "csv"].map(|e| stem.with_extension(e)));
        }
        FigureKind::Ablations => {
            ablation_table(spec, runs)?.write(&stem)?;
            written.extend(["md", "tex"].map(|e| stem.with_extension(e)));
        }
        FigureKind::Hyperparameters => {
            hyperparameter_table(spec, scale)?.write(&stem)?;
            written.extend(["md", "tex"].map(|e| stem.with_extension(e)));
        }
        FigureKind::ModelComparison => {
            model_table(runs)?.write(&stem)?;
            written.extend(["md", "tex"].map(|e| stem.with_extension(e)));
        }
    }
    Ok(written)
}

fn pct(mean: f64, se: f64) -> String {
    format!("{:.1} ± {:.1}", 100.0 * mean, 100.0 * se)
}

fn ablation_table(spec: &FigureSpec, runs: &[PlannedRun]) -> anyhow::Result<Table> {
    let mut columns = vec!["variant".to_string()];
    columns.extend(spec.domains.iter().map(|d| domain_title(d)));
    columns.push("Average".into());
    let section = |s: SeriesKind| match s {
        SeriesKind::GateIdentity | SeriesKind::Gate | SeriesKind::Identity => {
            "Transformer structure"
        }
        SeriesKind::Sinusoidal | SeriesKind::NoPositions => "Positional encodings",
        SeriesKind::LastOnly => "Intermediate Q-value prediction",
        _ => "",
    };
    let mut rows = Vec::new();
    let mut row_of = |s: SeriesKind, sec: &str, label: &str| -> anyhow::Result<()> {
        let mut cells = vec![label.to_string()];
        let mut means = Vec::new();
        for &d in &spec.domains {
            let of: Vec<&PlannedRun> =
                runs.iter().filter(|r| r.domain == d && r.series == s).collect();
            let finals: Vec<f64> = load_runs(&of)?.iter().map(|r| final_success(r)).collect();
            let (m, se) = mean_stderr(&finals);
            means.push(m);
            cells.push(pct(m, se));
        }
        cells.push(format!("{:.2}", 100.0 * means.iter().sum::<f64>() / means.len().max(1) as f64));
        rows.push((sec.to_string(), cells));
        Ok(())
    };
    // DTQN appears in every section, as in the paper.
    for (sec, members) in [
        (
            "Transformer structure",
            vec![SeriesKind::GateIdentity, SeriesKind::Gate, SeriesKind::Identity],
        ),
        ("Positional encodings", vec![SeriesKind::Sinusoidal, SeriesKind::NoPositions]),
        ("Intermediate Q-value prediction", vec![SeriesKind::LastOnly]),
    ] {
        let base = if sec == "Positional encodings" { "Learned (ours)" } else { "DTQN (ours)" };
        row_of(DTQN, sec, base)?;
        for s in members {
            debug_assert_eq!(section(s), sec);
            let label = if s == SeriesKind::LastOnly { "None" } else { s.label() };
            row_of(s, sec, label)?;
        }
    }
    Ok(Table {
        caption: "Ablations: final success rate (%, mean of the last 10 evaluations per seed), mean ± standard error over seeds".into(),
        columns,
        rows,
    })
}

fn hyperparameter_table(spec: &FigureSpec, scale: Scale) -> anyhow::Result<Table> {
    let mut columns = vec!["hyperparameter".to_string()];
    let cfgs: Vec<RunConfig> =
        spec.domains.iter().map(|d| scale.config(d, DTQN, 1)).collect::<anyhow::Result<_>>()?;
    columns.extend(spec.domains.iter().map(|d| domain_title(d)));
    let row = |name: &str, f: &dyn Fn(&RunConfig) -> String| {
        let mut cells = vec![name.to_string()];
        cells.extend(cfgs.iter().map(f));
        (String::new(), cells)
    };
    let rows = vec![
        row("training steps", &|c| c.steps.to_string()),
        row("prefill steps", &|c| c.train.prefill_steps.to_string()),
        row("context length k", &|c| c.train.context_len.to_string()),
        row("d_model", &|c| c.network.d_model.to_string()),
        row("attention heads", &|c| c.network.n_heads.to_string()),
        row("transformer layers", &|c| c.network.n_layers.to_string()),
        row("embedding per feature", &|c| c.network.obs_embed_per_dim.to_string()),
        row("dropout", &|c| c.network.dropout.to_string()),
        row("batch size", &|c| c.train.batch_size.to_string()),
        row("replay capacity", &|c| c.train.buffer_capacity.to_string()),
        row("learning rate", &|c| c.train.lr.to_string()),
        row("Adam ε", &|c| format!("{:e}", c.train.adam_epsilon)),
        row("discount γ", &|c| c.train.gamma.to_string()),
        row("gradient-norm clip", &|c| c.train.max_grad_norm.to_string()),
        row("target update period", &|c| c.train.target_update_period.to_string()),
        row("ε schedule", &|c| {
            format!(
                "{:?} {} → {} over {}",
                c.exploration.schedule,
                c.exploration.start,
                c.exploration.end,
                c.exploration.duration.unwrap_or(0)
            )
        }),
        row("evaluation period", &|c| c.eval.period.to_string()),
        row("evaluation episodes", &|c| c.eval.episodes.to_string()),
        row("episode time limit", &|c| match c.env.time_limit {
            Some(0) | None => "none".into(),
            Some(t) => t.to_string(),
        }),
    ];
    Ok(Table {
        caption: format!(
            "Hyperparameters of the DTQN runs at scale `{}` (from the resolved configs)",
            scale.name()
        ),
        columns,
        rows,
    })
}

fn model_table(runs: &[PlannedRun]) -> anyhow::Result<Table> {
    let mut rows = Vec::new();
    let mut series: Vec<SeriesKind> = runs.iter().map(|r| r.series).collect();
    series.dedup();
    for s in series {
        let of: Vec<&PlannedRun> = runs.iter().filter(|r| r.series == s).collect();
        let cfg = &of[0].config;
        let (params, _) = crate::networks::param_counts(cfg)?;
        let logs = load_runs(&of)?;
        // Hours per step from each run's last evaluation (prefill and evaluations included).
        let per_step: Vec<f64> = logs
            .iter()
            .filter_map(|l| l.last())
            .filter(|r| r.step > 0)
            .map(|r| r.hours / r.step as f64)
            .collect();
        let (h, se) = mean_stderr(&per_step);
        let steps = cfg.steps;
        let label = if steps >= 1_000_000 { "measured" } else { "extrapolated from" };
        rows.push((
            String::new(),
            vec![
                s.label().into(),
                params.to_string(),
                format!("{:.2} ± {:.2} h ({label} {steps} steps)", h * 1e6, se * 1e6),
            ],
        ));
    }
    Ok(Table {
        caption: format!(
            "Gridverse memory 5x5: parameters (as the reference counts them) and wall-clock time to 1M steps on this machine ({}; one thread per run)",
            machine_description()
        ),
        columns: vec!["network".into(), "parameters".into(), "time to 1M steps".into()],
        rows,
    })
}

fn machine_description() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{cpu}, {cores} cores, CPU backend burn-flex")
}

/// Seconds one training step of `cfg` takes here (`dtqn bench`'s medians of acting, the
/// environment step, sampling and the update, over a few steps), for `--dry-run` estimates.
pub fn measure_step_secs(cfg: &RunConfig) -> anyhow::Result<f64> {
    let r = crate::trainer::bench(cfg, 5, cfg.train.batch_size as u64)?;
    Ok((r.update_ms_median + r.sample_ms_median + r.act_ms_median + r.env_ms_median) / 1e3)
}

/// Options of `dtqn reproduce`.
#[derive(Clone, Debug)]
pub struct ReproduceOptions {
    /// Compute scale.
    pub scale: Scale,
    /// Seeds (default: the scale's).
    pub seeds: Option<u64>,
    /// Runs at a time.
    pub jobs: usize,
    /// Backend of the runs.
    pub device: DeviceChoice,
    /// Output directory.
    pub out: PathBuf,
    /// Only aggregate and draw.
    pub plot_only: bool,
    /// Only print the plan.
    pub dry_run: bool,
    /// Write a Slurm job array for the runs into this directory instead of running them.
    pub emit_slurm: Option<PathBuf>,
    /// Plot raw evaluations instead of the running means.
    pub raw: bool,
    /// Keep only the first N runs of each plan.
    pub limit: Option<usize>,
    /// Only these domains (panels) of each figure; empty = all.
    pub domains: Vec<String>,
    /// Only these series (directory keys: `dtqn`, `drqn`, `dtqn-gate`, …); empty = all.
    pub series: Vec<String>,
    /// No progress lines.
    pub quiet: bool,
}

/// `dtqn reproduce ID`.
pub fn reproduce(id: &str, o: &ReproduceOptions) -> anyhow::Result<()> {
    let specs: Vec<FigureSpec> = if id.eq_ignore_ascii_case("all") {
        IDS.iter().filter(|i| **i != "all").map(|i| figure(i)).collect::<anyhow::Result<_>>()?
    } else {
        vec![figure(id)?]
    };
    let specs = only_series(only_domains(specs, &o.domains)?, &o.series)?;
    let seeds = o.seeds.unwrap_or(o.scale.default_seeds());
    if seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let mut plans = Vec::new();
    for spec in &specs {
        let mut runs = plan(spec, o.scale, seeds, o.device, &o.out)?;
        if let Some(n) = o.limit {
            runs.truncate(n);
        }
        plans.push(runs);
    }
    if o.dry_run {
        return dry_run(&specs, &plans, o);
    }
    if let Some(dir) = &o.emit_slurm {
        let all: Vec<&PlannedRun> = plans.iter().flatten().collect();
        return crate::slurm::emit(&all, dir);
    }
    for (spec, runs) in specs.iter().zip(&plans) {
        if !o.plot_only {
            execute(runs, o.jobs, o.quiet)?;
        }
        let metric = if o.raw { Metric::Success } else { Metric::MeanSuccess };
        let files = draw(spec, o.scale, runs, metric, &o.out)?;
        for f in files {
            println!("wrote {}", f.display());
        }
    }
    Ok(())
}

/// `specs` with their panels restricted to `domains` (registry names or aliases); every domain
/// must be a panel of some figure asked for, and a figure left without panels is dropped unless
/// it has none to begin with (fig3, table2).
fn only_domains(specs: Vec<FigureSpec>, domains: &[String]) -> anyhow::Result<Vec<FigureSpec>> {
    if domains.is_empty() {
        return Ok(specs);
    }
    let wanted: Vec<String> = domains
        .iter()
        .map(|d| dtqn_envs::registry::canonical_name(d).map_err(anyhow::Error::from))
        .collect::<anyhow::Result<_>>()?;
    for w in &wanted {
        if !specs.iter().any(|s| s.domains.contains(&w.as_str())) {
            let ids: Vec<&str> = specs.iter().map(|s| s.id).collect();
            bail!("--domain {w}: not a panel of {}", ids.join(", "));
        }
    }
    Ok(specs
        .into_iter()
        .filter_map(|mut s| {
            if s.domains.is_empty() {
                return Some(s);
            }
            s.domains.retain(|d| wanted.iter().any(|w| w == d));
            (!s.domains.is_empty()).then_some(s)
        })
        .collect())
}

/// `specs` with their series restricted to those whose key is in `keys` (as [`only_domains`]).
fn only_series(specs: Vec<FigureSpec>, keys: &[String]) -> anyhow::Result<Vec<FigureSpec>> {
    if keys.is_empty() {
        return Ok(specs);
    }
    for k in keys {
        if !specs.iter().any(|s| s.series.iter().any(|x| x.key() == k.to_ascii_lowercase())) {
            let ids: Vec<&str> = specs.iter().map(|s| s.id).collect();
            bail!("--series {k}: not a series of {}", ids.join(", "));
        }
    }
    Ok(specs
        .into_iter()
        .filter_map(|mut s| {
            if s.series.is_empty() {
                return Some(s);
            }
            s.series.retain(|x| keys.iter().any(|k| x.key() == k.to_ascii_lowercase()));
            (!s.series.is_empty()).then_some(s)
        })
        .collect())
}

fn dry_run(
    specs: &[FigureSpec],
    plans: &[Vec<PlannedRun>],
    o: &ReproduceOptions,
) -> anyhow::Result<()> {
    use std::collections::HashMap;
    let mut speed: HashMap<String, f64> = HashMap::new();
    let mut total_steps = 0u64;
    let mut total_secs = 0.0;
    let mut seen = std::collections::HashSet::new();
    for (spec, runs) in specs.iter().zip(plans) {
        if runs.is_empty() {
            println!("{}: no runs (drawn directly)", spec.id);
        }
        for r in runs {
            let c = &r.config;
            println!(
                "{} {} {} {} seed={} steps={}{}",
                spec.id,
                r.domain,
                c.model.name(),
                r.series.key(),
                r.seed,
                c.steps,
                if is_finished(&r.dir) { " (finished)" } else { "" }
            );
            if !seen.insert(r.dir.clone()) || is_finished(&r.dir) {
                continue;
            }
            // Update time depends on the network and the window, hardly on the domain.
            let key = format!(
                "{}/{:?}/{:?}/{}/{}",
                c.model.name(),
                c.network,
                c.baselines,
                c.train.context_len,
                c.train.batch_size
            );
            let secs = match speed.get(&key) {
                Some(s) => *s,
                None => {
                    let s = measure_step_secs(c)?;
                    speed.insert(key, s);
                    s
                }
            };
            total_steps += c.steps + c.train.prefill_steps;
            total_secs += secs * c.steps as f64;
        }
    }
    let hours = total_secs / 3600.0;
    println!(
        "total: {} distinct unfinished runs, {} environment steps, estimated {:.1} h of one core ({:.1} h with --jobs {}); estimate = one training step timed here (dtqn bench) × steps, evaluations not included",
        seen.len(),
        total_steps,
        hours,
        hours / o.jobs.max(1) as f64,
        o.jobs
    );
    Ok(())
}
