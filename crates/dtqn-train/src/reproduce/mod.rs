//! `dtqn reproduce ID`: every figure and table of the paper from runs, end to end.
//!
//! A figure id expands to a plan of runs (domain × network/variant × seed) at a scale; each run
//! is an independent `dtqn train` process with its resolved config, in a directory keyed by
//! scale, domain, series and seed, so figures share runs and a re-run skips finished runs and
//! resumes interrupted ones from their checkpoints; a directory holding a run made with other
//! settings stops the plan before anything runs or is drawn. Then the figure is drawn from
//! what the runs wrote.
//!
//! Files: [`catalogue`] (what each id draws), [`runner`] (the plan, its settings check and the
//! processes), [`draw`] (figures and tables from the runs' files), [`dry_run`] (the plan's
//! estimated time); the scales are in [`crate::scale`].

pub mod catalogue;
pub mod draw;
pub mod dry_run;
pub mod runner;

pub use crate::scale::Scale;
pub use catalogue::{FigureKind, FigureSpec, IDS, SeriesKind, figure};
pub use draw::{curve_panels, draw};
pub use dry_run::{StepCost, measure_step_cost};
pub use runner::{PlannedRun, execute, plan};

use crate::device::DeviceChoice;
use anyhow::{Context, bail};
use dry_run::dry_run;
use dtqn_analysis::Metric;
use std::path::{Path, PathBuf};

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
    /// Also copy each run's small files and the figure into this directory.
    pub export: Option<PathBuf>,
}

/// `dtqn reproduce ID`.
pub fn reproduce(id: &str, o: &ReproduceOptions) -> anyhow::Result<()> {
    let specs: Vec<FigureSpec> = if id.eq_ignore_ascii_case("all") {
        IDS.iter().filter(|i| **i != "all").map(|i| figure(i)).collect::<anyhow::Result<_>>()?
    } else {
        vec![figure(id)?]
    };
    let domains = canonical_domains(&o.domains)?;
    let series: Vec<String> = o.series.iter().map(|k| k.to_ascii_lowercase()).collect();
    let specs = only_series(only_domains(specs, &domains)?, &series)?;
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
    for runs in &plans {
        runner::check_settings(runs)?;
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
        let name = figure_name(spec, &domains, &series, o);
        let files = draw(spec, o.scale, runs, metric, &o.out, &name)?;
        for f in &files {
            println!("wrote {}", f.display());
        }
        if let Some(dest) = &o.export {
            let n = export(runs, &files, &o.out, dest)?;
            let unfinished = runs.iter().filter(|r| !runner::is_finished(&r.dir)).count();
            println!("exported {n} files to {}", dest.display());
            if unfinished > 0 {
                println!(
                    "{unfinished} unfinished runs were not exported (a copy without their \
                     checkpoints could not be resumed)"
                );
            }
        }
    }
    Ok(())
}

/// Copies what the finished ones of `runs` wrote that a figure needs
/// ([`crate::run_dir::SMALL_FILES`]; never checkpoints) and the drawn `files` from under `out` to
/// the same places under `dest`, so that `reproduce ID --plot-only --out DEST` redraws the figure
/// from the copy and `reproduce ID --out DEST` skips those runs. Returns the number of files
/// copied.
fn export(
    runs: &[PlannedRun],
    files: &[PathBuf],
    out: &Path,
    dest: &Path,
) -> anyhow::Result<usize> {
    let mut copied = 0;
    let run_files = runs
        .iter()
        .filter(|r| runner::is_finished(&r.dir))
        .flat_map(|r| crate::run_dir::SMALL_FILES.iter().map(move |f| r.dir.join(f)))
        .filter(|p| p.exists());
    for from in run_files.chain(files.iter().cloned()) {
        let rel = from
            .strip_prefix(out)
            .with_context(|| format!("{} is not under --out {}", from.display(), out.display()))?;
        let to = dest.join(rel);
        if let Some(parent) = to.parent() {
            crate::fs::create_dir_all(parent)?;
        }
        std::fs::copy(&from, &to)
            .with_context(|| format!("copying {} to {}", from.display(), to.display()))?;
        copied += 1;
    }
    Ok(copied)
}

/// The registry names of `--domain`'s values (names or aliases).
fn canonical_domains(domains: &[String]) -> anyhow::Result<Vec<String>> {
    domains
        .iter()
        .map(|d| dtqn_envs::registry::canonical_name(d).map_err(anyhow::Error::from))
        .collect()
}

/// The file name (before its extensions) `spec` is drawn under in `OUT/ID/`: the id, and, where
/// the command narrowed or changed what the figure holds, that too — the panels kept, the
/// series kept, a seed count other than the scale's, raw evaluations — each sorted and joined
/// by `+`, e.g. `fig6.heavenhell.5-seeds` or `table1.dtqn+dtqn-last-only`. So a figure drawn a
/// piece at a time never replaces the whole one, and a file's name says what it holds.
fn figure_name(
    spec: &FigureSpec,
    domains: &[String],
    series: &[String],
    o: &ReproduceOptions,
) -> String {
    let joined = |names: &[String]| {
        let mut names = names.to_vec();
        names.sort();
        names.dedup();
        names.join("+")
    };
    let mut parts = vec![spec.id.to_string()];
    if !domains.is_empty() && !spec.domains.is_empty() {
        parts.push(joined(domains));
    }
    if !series.is_empty() && !spec.series.is_empty() {
        parts.push(joined(series));
    }
    // The kinds drawn from every seed (the attention and position figures use seed 1).
    let over_seeds = matches!(
        spec.kind,
        FigureKind::Curves(_) | FigureKind::Ablations | FigureKind::ModelComparison
    );
    match o.seeds {
        Some(n) if n != o.scale.default_seeds() && over_seeds => parts.push(format!("{n}-seeds")),
        _ => {}
    }
    if o.raw && matches!(spec.kind, FigureKind::Curves(_)) {
        parts.push("raw".into());
    }
    parts.join(".")
}

/// `specs` with their panels restricted to `wanted` (registry names).
fn only_domains(specs: Vec<FigureSpec>, wanted: &[String]) -> anyhow::Result<Vec<FigureSpec>> {
    keep_only(specs, wanted, "--domain", "a panel", |s| &mut s.domains, |d, w| *d == w)
}

/// `specs` with their series restricted to those whose key is in `wanted` (lower case).
fn only_series(specs: Vec<FigureSpec>, wanted: &[String]) -> anyhow::Result<Vec<FigureSpec>> {
    keep_only(specs, wanted, "--series", "a series", |s| &mut s.series, |x, w| x.key() == w)
}

/// Keeps, in each spec's list that `items` selects, the entries `matches` one of `wanted` (all
/// when `wanted` is empty). Every wanted name must match in some spec (else an error naming
/// `flag`); a spec left with nothing is dropped unless its list was empty to begin with (fig3,
/// table2 have no panels).
fn keep_only<T>(
    specs: Vec<FigureSpec>,
    wanted: &[String],
    flag: &str,
    what: &str,
    items: fn(&mut FigureSpec) -> &mut Vec<T>,
    matches: fn(&T, &str) -> bool,
) -> anyhow::Result<Vec<FigureSpec>> {
    if wanted.is_empty() {
        return Ok(specs);
    }
    let mut specs = specs;
    for w in wanted {
        if !specs.iter_mut().any(|s| items(s).iter().any(|x| matches(x, w))) {
            let ids: Vec<&str> = specs.iter().map(|s| s.id).collect();
            bail!("{flag} {w}: not {what} of {}", ids.join(", "));
        }
    }
    Ok(specs
        .into_iter()
        .filter_map(|mut s| {
            let list = items(&mut s);
            if list.is_empty() {
                return Some(s);
            }
            list.retain(|x| wanted.iter().any(|w| matches(x, w)));
            (!items(&mut s).is_empty()).then_some(s)
        })
        .collect())
}
