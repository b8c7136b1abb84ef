//! Whether this machine repeats a recorded run (`dtqn check-repeat RUN`): train the run's own
//! `config.toml` cut to its first few evaluations, then compare the rows with the recorded
//! `results.csv` and `losses.csv`, every column but `hours`.
//!
//! Results repeat per CPU kind (the fused kernels pick AVX-512, AVX2 or portable code at run
//! time and round differently; docs/REPRODUCTION.md), so this is the minutes-long answer to
//! "can I extend or redraw this committed run here", where the alternative is the whole run.
//! A run resumed on another update path (its `starts.json`) is compared only up to the step
//! where its path changed: the rows after it repeat on no one machine.

use crate::config::RunConfig;
use crate::progress::Progress;
use crate::trainer::starts::{self, Start, finished_json, update_path};
use crate::trainer::{self, TrainOptions, files};
use anyhow::{Context, bail};
use std::path::{Path, PathBuf};

/// The `results.csv` column that is wall-clock time, the one column that never repeats.
const HOURS: &str = "hours";

/// How to check.
#[derive(Clone, Debug)]
pub struct RepeatOptions {
    /// Evaluations to train for (the rows compared); at least 1.
    pub evals: u64,
    /// Where to train the short run (kept); `None`: a temporary directory, removed when the
    /// run repeats and kept (and named) when it does not.
    pub out: Option<PathBuf>,
    /// Progress of the short run.
    pub progress: Progress,
}

/// The first cell where the short run and the recorded one part.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// `results.csv` or `losses.csv`.
    pub file: &'static str,
    /// The row's `step`.
    pub step: String,
    /// The column's name.
    pub column: String,
    /// This machine's value.
    pub here: String,
    /// The recorded value.
    pub recorded: String,
}

/// What the check found.
#[derive(Clone, Debug)]
pub struct RepeatReport {
    /// The recorded run's directory.
    pub run: PathBuf,
    /// Training steps of the short run.
    pub steps: u64,
    /// Rows compared in `results.csv` and `losses.csv`.
    pub rows: (usize, usize),
    /// `None`: every compared cell is equal.
    pub difference: Option<Difference>,
    /// The recorded run's `update_path` (its `finished.json`), or why it has none.
    pub recorded_path: String,
    /// This machine's update path (the short run's `finished.json`).
    pub here_path: Option<String>,
    /// Where the short run's files are, when they were kept.
    pub kept: Option<PathBuf>,
    /// Where the recorded run was resumed on another update path: that start's first step and
    /// the path of the starts before it (the rows compared are those before that step).
    pub cut: Option<(u64, String)>,
}

impl RepeatReport {
    /// Whether this machine repeats the run.
    pub fn repeats(&self) -> bool {
        self.difference.is_none()
    }

    /// The lines `dtqn check-repeat` prints.
    pub fn lines(&self) -> Vec<String> {
        let mut lines = vec![
            format!(
                "update path here: {}",
                self.here_path.as_deref().unwrap_or("(not recorded by the short run)")
            ),
            format!("update path of the run: {}", self.recorded_path),
        ];
        if let Some((step, path)) = &self.cut {
            lines.push(format!(
                "the run was resumed on another update path at step {step}: only its rows before \
                 step {step} (made on `{path}`) are compared"
            ));
        }
        match &self.difference {
            None => lines.push(format!(
                "this machine repeats {}: its first {} rows of results.csv (every column but \
                 hours) and {} of losses.csv are equal, after {} training steps",
                self.run.display(),
                self.rows.0,
                self.rows.1,
                self.steps
            )),
            Some(d) => lines.push(format!(
                "this machine does not repeat {}: {} at step {} differs in `{}` ({} here, {} \
                 recorded); a run resumed or extended here would not continue it as it was made",
                self.run.display(),
                d.file,
                d.step,
                d.column,
                d.here,
                d.recorded
            )),
        }
        if let Some(dir) = &self.kept {
            lines.push(format!("the short run's files: {}", dir.display()));
        }
        lines
    }
}

/// `cfg` cut to its first `evals` evaluations (or left whole where it has no more), with the ε
/// schedule's duration pinned to the whole run's, so that the short run's rows are the long
/// run's first rows.
pub fn shortened(cfg: RunConfig, evals: u64) -> anyhow::Result<RunConfig> {
    if evals == 0 {
        bail!("--evals must be at least 1");
    }
    let whole = cfg.clone().resolve()?;
    let mut short = cfg;
    short.exploration.duration = Some(whole.epsilon_duration());
    short.steps = whole.steps.min(evals.saturating_mul(whole.eval.period));
    Ok(short)
}

/// The first start of `starts` on another update path than the first one: its first step and
/// the first start's path. Rows from that step on were trained on the other path.
pub fn path_change(starts: &[Start]) -> Option<(u64, String)> {
    let first = starts.first()?;
    let change = starts.iter().find(|s| s.update_path != first.update_path)?;
    Some((change.step, first.update_path.clone()))
}

/// Compares the rows of `here` with the first rows of `recorded` (two CSV texts of `file`),
/// every column but those in `skip`: the first differing cell, and the rows compared. The
/// headers must be equal; `recorded` must hold at least one row.
pub fn compare_csv(
    file: &'static str,
    here: &str,
    recorded: &str,
    skip: &[&str],
) -> anyhow::Result<(Option<Difference>, usize)> {
    let mut here_lines = here.lines();
    let mut recorded_lines = recorded.lines();
    let header = here_lines.next().with_context(|| format!("the short run's {file} is empty"))?;
    let recorded_header =
        recorded_lines.next().with_context(|| format!("the recorded {file} is empty"))?;
    if header != recorded_header {
        bail!(
            "{file}: the columns differ (here `{header}`, recorded `{recorded_header}`): the run \
             was made by another version of the trainer"
        );
    }
    let columns: Vec<&str> = header.split(',').collect();
    let mut rows = 0;
    for (a, b) in here_lines.zip(recorded_lines) {
        let (a, b): (Vec<&str>, Vec<&str>) = (a.split(',').collect(), b.split(',').collect());
        if a.len() != columns.len() || b.len() != columns.len() {
            bail!(
                "{file}: a row with {} or {} cells under {} columns",
                a.len(),
                b.len(),
                columns.len()
            );
        }
        for (i, name) in columns.iter().enumerate() {
            if !skip.contains(name) && a[i] != b[i] {
                let d = Difference {
                    file,
                    step: a[0].to_string(),
                    column: name.to_string(),
                    here: a[i].to_string(),
                    recorded: b[i].to_string(),
                };
                return Ok((Some(d), rows));
            }
        }
        rows += 1;
    }
    if rows == 0 {
        bail!("{file}: no row to compare (the recorded run has not evaluated yet)");
    }
    Ok((None, rows))
}

/// Trains `run`'s config cut to `options.evals` evaluations and compares (module docs).
pub fn check(run: &Path, options: &RepeatOptions) -> anyhow::Result<RepeatReport> {
    let config_path = run.join(files::CONFIG);
    let text = std::fs::read_to_string(&config_path).with_context(|| {
        format!("reading {} (give a run directory, with its config.toml)", config_path.display())
    })?;
    let recorded_results = read(&run.join(files::RESULTS))?;
    let recorded_losses = read(&run.join(files::LOSSES))?;
    let cfg = RunConfig::from_toml(&text, &config_path.display().to_string())?;
    let cut = path_change(&starts::read(run)?);
    let mut short = shortened(cfg, options.evals)?;
    if let Some((step, _)) = &cut {
        // Training steps 0..step were all made on the first path, and so were the rows before it.
        short.steps = short.steps.min(*step);
    }
    let short = short.resolve()?;

    let (out, temp) = match &options.out {
        Some(dir) => (dir.clone(), None),
        None => {
            let t = tempfile::tempdir().context("a temporary directory for the short run")?;
            (t.path().join("run"), Some(t))
        }
    };
    trainer::train(
        &short,
        &out,
        &TrainOptions { progress: options.progress, ..TrainOptions::default() },
    )?;
    let here_path = finished_json(&out.join(files::FINISHED)).and_then(|j| update_path(&j));

    let (mut difference, results_rows) = compare_csv(
        files::RESULTS,
        &read(&out.join(files::RESULTS))?,
        &recorded_results,
        &[HOURS],
    )?;
    let mut losses_rows = 0;
    if difference.is_none() {
        let (d, n) =
            compare_csv(files::LOSSES, &read(&out.join(files::LOSSES))?, &recorded_losses, &[])?;
        difference = d;
        losses_rows = n;
    }
    let kept = match (temp, difference.is_some()) {
        (None, _) => Some(out.clone()),
        (Some(t), true) => Some(t.keep().join("run")),
        (Some(_), false) => None,
    };
    Ok(RepeatReport {
        run: run.to_path_buf(),
        steps: short.steps,
        rows: (results_rows, losses_rows),
        difference,
        recorded_path: recorded_path(&run.join(files::FINISHED)),
        here_path,
        kept,
        cut,
    })
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

/// The recorded run's update path in words, or why its `finished.json` does not name one.
fn recorded_path(finished: &Path) -> String {
    let Some(json) = finished_json(finished) else {
        return match finished.exists() {
            true => "(not recorded: its finished.json does not parse)".to_string(),
            false => "(not recorded: the run has not finished)".to_string(),
        };
    };
    let paths: Vec<&str> = json
        .get("update_paths")
        .and_then(|p| p.as_array())
        .map(|a| a.iter().filter_map(|p| p.as_str()).collect())
        .unwrap_or_default();
    if paths.len() > 1 {
        return format!(
            "{} (resumed on another update path: its rows after the change repeat on no one \
             machine; starts.json says where)",
            paths.join(", then ")
        );
    }
    update_path(&json).unwrap_or_else(|| "(not recorded: a run finished before 2026-12-25)".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    const RESULTS: &str = "step,success_rate,hours,mean\n0,0.5,0.001,0.5\n100,0.25,0.002,0.375\n";

    #[test]
    fn equal_rows_but_hours_repeat() {
        let here = "step,success_rate,hours,mean\n0,0.5,0.009,0.5\n";
        let (d, rows) = compare_csv("results.csv", here, RESULTS, &[HOURS]).unwrap();
        assert_eq!((d, rows), (None, 1));
    }

    #[test]
    fn the_first_differing_cell_is_named() {
        let here = "step,success_rate,hours,mean\n0,0.5,0.001,0.5\n100,0.25,0.002,0.37500001\n";
        let (d, rows) = compare_csv("results.csv", here, RESULTS, &[HOURS]).unwrap();
        let d = d.expect("a difference");
        assert_eq!((d.step.as_str(), d.column.as_str()), ("100", "mean"));
        assert_eq!((d.here.as_str(), d.recorded.as_str()), ("0.37500001", "0.375"));
        assert_eq!(rows, 1, "rows before the differing one");
        // Without the skip, `hours` is compared like any other column.
        let here = "step,success_rate,hours,mean\n0,0.5,0.009,0.5\n";
        let (d, _) = compare_csv("results.csv", here, RESULTS, &[]).unwrap();
        assert_eq!(d.unwrap().column, "hours");
    }

    #[test]
    fn other_columns_or_no_rows_are_errors() {
        let e = compare_csv("losses.csv", "step,x\n0,1\n", "step,y\n0,1\n", &[]).unwrap_err();
        assert!(e.to_string().contains("columns differ"), "{e}");
        let e = compare_csv("losses.csv", "step,x\n0,1\n", "step,x\n", &[]).unwrap_err();
        assert!(e.to_string().contains("no row to compare"), "{e}");
    }

    #[test]
    fn the_recorded_update_path_says_when_a_run_mixed_two() {
        let dir = tempfile::tempdir().unwrap();
        let finished = dir.path().join("finished.json");
        assert!(recorded_path(&finished).contains("has not finished"));
        std::fs::write(&finished, r#"{"steps": 1}"#).unwrap();
        assert!(recorded_path(&finished).contains("before 2026-12-25"));
        std::fs::write(&finished, r#"{"update_path": "b", "update_paths": ["b"]}"#).unwrap();
        assert_eq!(recorded_path(&finished), "b");
        std::fs::write(&finished, r#"{"update_path": "b", "update_paths": ["a", "b"]}"#).unwrap();
        let said = recorded_path(&finished);
        assert!(said.starts_with("a, then b (resumed on another update path"), "{said}");
    }

    #[test]
    fn the_path_change_is_the_first_start_on_another_path() {
        let start = |step, p: &str| Start { step, update_path: p.into() };
        assert_eq!(path_change(&[]), None);
        assert_eq!(path_change(&[start(0, "a"), start(501, "a")]), None, "one path");
        let mixed = [start(0, "a"), start(501, "a"), start(901, "b"), start(1201, "a")];
        assert_eq!(path_change(&mixed), Some((901, "a".into())));
    }

    #[test]
    fn a_shortened_config_keeps_the_whole_runs_schedule() {
        let mut cfg = crate::presets::preset("demo").unwrap();
        cfg.steps = 10_000;
        cfg.eval.period = 500;
        cfg.exploration.duration = None;
        let short = shortened(cfg.clone(), 3).unwrap();
        assert_eq!(short.steps, 1_500);
        assert_eq!(short.exploration.duration, Some(1_000), "the whole run's steps / 10");
        assert_eq!(shortened(cfg.clone(), 1_000).unwrap().steps, 10_000, "never longer");
        assert!(shortened(cfg, 0).is_err());
    }
}
