//! Figures and tables drawn from what a plan's runs wrote.

use super::catalogue::{DTQN, FigureKind, FigureSpec, LEARNED_POSITIONS, SeriesKind};
use super::runner::PlannedRun;
use crate::config::RunConfig;
use crate::runplot::panel_title;
use crate::scale::Scale;
use anyhow::{Context, bail};
use dtqn_analysis::plot::{self, LineFigure, Panel, Series, XAxis};
use dtqn_analysis::table::{Table, write_aggregated_csv};
use dtqn_analysis::{EvalRecord, Metric, aggregate, final_success, mean_stderr};
use dtqn_envs::registry::title;
use std::path::{Path, PathBuf};

/// A run's evaluation log (present once the run has started).
fn results_path(run: &PlannedRun) -> PathBuf {
    run.dir.join(crate::trainer::files::RESULTS)
}

fn load_runs(runs: &[&PlannedRun]) -> anyhow::Result<Vec<Vec<EvalRecord>>> {
    runs.iter()
        .map(|r| {
            let path = results_path(r);
            if !path.exists() {
                bail!("{}: no results (run it first, or drop --plot-only)", path.display());
            }
            Ok(dtqn_analysis::read_eval_log(&path, false)?)
        })
        .collect()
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
            let color = if spec.id == "fig7" && s == DTQN { LEARNED_POSITIONS } else { s.color() };
            series.push(Series { label, color, points: aggregate(&logs, metric) });
        }
        let configs = runs.iter().filter(|r| r.domain == domain).map(|r| &r.config);
        panels.push(Panel { title: panel_title(domain, configs), series, x: XAxis::Steps });
    }
    Ok(panels)
}

/// Draws `spec` from its runs into `out/ID/NAME.*` (`name` is the id for a whole figure).
pub fn draw(
    spec: &FigureSpec,
    scale: Scale,
    runs: &[PlannedRun],
    metric: Metric,
    out: &Path,
    name: &str,
) -> anyhow::Result<Vec<PathBuf>> {
    let dir = out.join(spec.id);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let stem = dir.join(name);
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
            write_aggregated_csv(
                &LineFigure { panels, ..fig },
                &dtqn_analysis::stem::file(&stem, "csv"),
            )?;
            written.extend(dtqn_analysis::stem::files(&stem, &["png", "svg", "csv"]));
        }
        FigureKind::Gridverse => {
            crate::render::figure3(1, &stem)?;
            written.extend(dtqn_analysis::stem::files(&stem, &["png", "svg"]));
        }
        FigureKind::Attention => {
            let run = runs.first().context("an attention figure needs its run")?;
            crate::figures::attention_figure(
                run,
                &format!("{} — {}", spec.id, title(run.domain)),
                &stem,
            )?;
            written.extend(dtqn_analysis::stem::files(&stem, &["png", "svg", "csv"]));
        }
        FigureKind::Positions => {
            crate::figures::position_figure(runs, &stem)?;
            written.extend(dtqn_analysis::stem::files(&stem, &["png", "svg", "csv"]));
        }
        FigureKind::Ablations => {
            ablation_table(spec, runs)?.write(&stem)?;
            written.extend(dtqn_analysis::stem::files(&stem, &["md", "tex"]));
        }
        FigureKind::Hyperparameters => {
            hyperparameter_table(spec, scale)?.write(&stem)?;
            written.extend(dtqn_analysis::stem::files(&stem, &["md", "tex"]));
        }
        FigureKind::ModelComparison => {
            model_table(runs)?.write(&stem)?;
            written.extend(dtqn_analysis::stem::files(&stem, &["md", "tex"]));
        }
    }
    Ok(written)
}

fn pct(mean: f64, se: f64) -> String {
    format!("{:.1} ± {:.1}", 100.0 * mean, 100.0 * se)
}

/// What an ablation-table cell without runs says.
const NOT_RUN: &str = "not run";

fn ablation_table(spec: &FigureSpec, runs: &[PlannedRun]) -> anyhow::Result<Table> {
    let mut columns = vec!["variant".to_string()];
    columns.extend(spec.domains.iter().map(|d| title(d)));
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
            // A cell none of whose runs has started says so (a table of what has been run so
            // far); a cell with some of its runs missing is an error, as for the figures.
            if of.iter().all(|r| !results_path(r).exists()) {
                cells.push(NOT_RUN.into());
                continue;
            }
            let finals: Vec<f64> = load_runs(&of)?.iter().map(|r| final_success(r)).collect();
            let (m, se) = mean_stderr(&finals);
            means.push(m);
            cells.push(pct(m, se));
        }
        // The paper's average is over every domain: a row with a cell not run has none.
        cells.push(if means.len() == spec.domains.len() {
            format!("{:.2}", 100.0 * means.iter().sum::<f64>() / means.len().max(1) as f64)
        } else {
            "—".into()
        });
        rows.push((sec.to_string(), cells));
        Ok(())
    };
    // DTQN appears in every section, as in the paper. A series left out by `--series` has no
    // row (a table of the variants run so far), and a section with none of its variants has
    // none.
    let kept = |s: &SeriesKind| spec.series.contains(s);
    for (sec, members) in [
        (
            "Transformer structure",
            vec![SeriesKind::GateIdentity, SeriesKind::Gate, SeriesKind::Identity],
        ),
        ("Positional encodings", vec![SeriesKind::Sinusoidal, SeriesKind::NoPositions]),
        ("Intermediate Q-value prediction", vec![SeriesKind::LastOnly]),
    ] {
        let members: Vec<SeriesKind> = members.into_iter().filter(kept).collect();
        if members.is_empty() {
            continue;
        }
        let base = if sec == "Positional encodings" { "Learned (ours)" } else { "DTQN (ours)" };
        if kept(&DTQN) {
            row_of(DTQN, sec, base)?;
        }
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
    columns.extend(spec.domains.iter().map(|d| title(d)));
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
