//! The CSV schema of a run directory.

use serde::{Deserialize, Serialize, de::DeserializeOwned};
use std::collections::VecDeque;
use std::path::Path;

/// One evaluation: a row of `results.csv`.
///
/// Columns: `step,success_rate,return,episode_length,hours,mean_success_rate,mean_return,
/// mean_episode_length`; the `mean_*` columns are running means over the last 10 evaluations,
/// as the reference logs them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// Training step (gradient steps done, counted from 0 after prefill).
    pub step: u64,
    /// Fraction of evaluation episodes that succeeded.
    pub success_rate: f64,
    /// Mean undiscounted return.
    #[serde(rename = "return")]
    pub episode_return: f64,
    /// Mean episode length.
    pub episode_length: f64,
    /// Wall-clock hours since the run started (summed over resumes).
    pub hours: f64,
    /// Running mean of `success_rate`.
    pub mean_success_rate: f64,
    /// Running mean of `return`.
    pub mean_return: f64,
    /// Running mean of `episode_length`.
    pub mean_episode_length: f64,
}

/// Training statistics at one evaluation, each the mean over the last (up to) 100 updates as the
/// reference logs them: a row of `losses.csv`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossRecord {
    /// Step of the evaluation.
    pub step: u64,
    /// Number of updates averaged (`eval.loss_window`, fewer early in the run).
    pub updates: u64,
    /// Mean squared TD error.
    pub td_error: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Max Q of the taken actions.
    pub q_max: f64,
    /// Mean Q.
    pub q_mean: f64,
    /// Min Q.
    pub q_min: f64,
    /// Max target.
    pub target_max: f64,
    /// Mean target.
    pub target_mean: f64,
    /// Min target.
    pub target_min: f64,
}

impl LossRecord {
    /// A row from the eight statistics in column order (`td_error` … `target_min`, the order of
    /// dtqn-model's `UpdateStats::NAMES`; a dtqn-train test keeps the two equal).
    pub fn from_stats(step: u64, updates: u64, stats: [f64; 8]) -> Self {
        let [td_error, grad_norm, q_max, q_mean, q_min, target_max, target_mean, target_min] =
            stats;
        Self {
            step,
            updates,
            td_error,
            grad_norm,
            q_max,
            q_mean,
            q_min,
            target_max,
            target_mean,
            target_min,
        }
    }
}

/// A row of the reference implementation's own `results.csv` (columns `Step,Success Rate,Return,
/// Episode Length,Hours,Mean Success Rate,Mean Return,Mean Episode Length`). Its `Step` is the
/// number of gradient steps done (1, 1001, …), one more than our `step` (the loop index).
#[derive(Clone, Debug, PartialEq, Deserialize)]
struct ReferenceEvalRow {
    #[serde(rename = "Step")]
    step: u64,
    #[serde(rename = "Success Rate")]
    success_rate: f64,
    #[serde(rename = "Return")]
    episode_return: f64,
    #[serde(rename = "Episode Length")]
    episode_length: f64,
    #[serde(rename = "Hours")]
    hours: f64,
    #[serde(rename = "Mean Success Rate")]
    mean_success_rate: f64,
    #[serde(rename = "Mean Return")]
    mean_return: f64,
    #[serde(rename = "Mean Episode Length")]
    mean_episode_length: f64,
}

/// Reads the reference implementation's `results.csv` as [`EvalRecord`]s, its `Step` kept as it
/// is (gradient steps done).
pub fn read_reference_results(path: &Path) -> Result<Vec<EvalRecord>, SchemaError> {
    let rows: Vec<ReferenceEvalRow> = read_csv(path)?;
    Ok(rows
        .into_iter()
        .map(|r| EvalRecord {
            step: r.step,
            success_rate: r.success_rate,
            episode_return: r.episode_return,
            episode_length: r.episode_length,
            hours: r.hours,
            mean_success_rate: r.mean_success_rate,
            mean_return: r.mean_return,
            mean_episode_length: r.mean_episode_length,
        })
        .collect())
}

/// A running mean over the last `window` values (the reference's ring buffer of 10).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMean {
    window: usize,
    values: VecDeque<f64>,
}

impl RunningMean {
    /// A mean over the last `window` values (`window ≥ 1`).
    pub fn new(window: usize) -> Self {
        Self { window: window.max(1), values: VecDeque::new() }
    }

    /// Adds a value and returns the mean of the last `window` values.
    pub fn push(&mut self, x: f64) -> f64 {
        if self.values.len() == self.window {
            self.values.pop_front();
        }
        self.values.push_back(x);
        self.mean()
    }

    /// Values in the mean (at most `window`).
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether no value has been pushed.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The current mean (0 when empty).
    pub fn mean(&self) -> f64 {
        if self.values.is_empty() {
            0.0
        } else {
            self.values.iter().sum::<f64>() / self.values.len() as f64
        }
    }
}

/// Errors reading run files.
#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    /// The file could not be read or written.
    // The cause is part of the message and deliberately not a `source()`: error chains printed
    // with `{:#}` would show it twice.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
    },
    /// A row does not fit the schema.
    #[error("{path}: {cause}")]
    Csv {
        /// The file.
        path: String,
        /// The cause.
        cause: csv::Error,
    },
    /// The file parses but cannot be plotted as a learning curve.
    #[error("{path}: {message}")]
    BadLog {
        /// The file.
        path: String,
        /// What is wrong, with the line.
        message: String,
    },
}

/// Reads an evaluation log (ours or, with `reference`, the reference's) for plotting, refusing
/// one that has no rows, whose steps do not increase, or that holds a non-finite value; the
/// error names the file and the line.
pub fn read_eval_log(path: &Path, reference: bool) -> Result<Vec<EvalRecord>, SchemaError> {
    let rows = if reference { read_reference_results(path)? } else { read_csv(path)? };
    let bad = |message: String| SchemaError::BadLog { path: path.display().to_string(), message };
    if rows.is_empty() {
        return Err(bad("no evaluations (only a header, or empty)".into()));
    }
    for (i, r) in rows.iter().enumerate() {
        let line = i + 2;
        if i > 0 && r.step <= rows[i - 1].step {
            return Err(bad(format!(
                "line {line}: step {} does not follow step {} (duplicated or out of order)",
                r.step,
                rows[i - 1].step
            )));
        }
        let values = [
            r.success_rate,
            r.episode_return,
            r.episode_length,
            r.hours,
            r.mean_success_rate,
            r.mean_return,
            r.mean_episode_length,
        ];
        if values.iter().any(|v| !v.is_finite()) {
            return Err(bad(format!("line {line}: a value is not finite")));
        }
    }
    Ok(rows)
}

/// Reads every row of a CSV file written with this schema.
pub fn read_csv<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, SchemaError> {
    let p = path.display().to_string();
    let mut reader = csv::Reader::from_path(path)
        .map_err(|cause| SchemaError::Csv { path: p.clone(), cause })?;
    reader
        .deserialize()
        .collect::<Result<Vec<T>, _>>()
        .map_err(|cause| SchemaError::Csv { path: p, cause })
}

/// Rewrites a CSV file keeping the header and the rows whose `step` column is ≤ `step`
/// (used on resume to drop rows written after the checkpoint). Missing files are left alone.
pub fn truncate_csv_after_step(path: &Path, step: u64) -> Result<(), SchemaError> {
    let p = path.display().to_string();
    let io = |cause| SchemaError::Io { path: p.clone(), cause };
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io(e)),
    };
    let mut out = String::with_capacity(text.len());
    for (i, line) in text.lines().enumerate() {
        let keep = i == 0
            || line
                .split(',')
                .next()
                .and_then(|s| s.parse::<u64>().ok())
                .is_some_and(|s| s <= step);
        if keep && !line.is_empty() {
            out.push_str(line);
            out.push('\n');
        }
    }
    // Through a synced temporary file renamed over the original: a kill or a full disk leaves
    // the old file or the new one.
    let tmp = path.with_extension("csv.tmp");
    let written = (|| {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(out.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_logs_that_cannot_be_plotted_are_refused_with_their_line() {
        let dir = std::env::temp_dir().join(format!("dtqn-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("results.csv");
        let header = "step,success_rate,return,episode_length,hours,mean_success_rate,mean_return,mean_episode_length\n";
        let row = |step: u64, s: &str| format!("{step},{s},0,1,0.1,{s},0,1\n");
        for (body, needle) in [
            (String::new(), "no evaluations"),
            (row(0, "0.5") + &row(0, "0.5"), "line 3: step 0 does not follow step 0"),
            (row(0, "0.5") + &row(10, "NaN"), "line 3: a value is not finite"),
        ] {
            std::fs::write(&p, format!("{header}{body}")).unwrap();
            let err = read_eval_log(&p, false).unwrap_err().to_string();
            assert!(err.contains(needle) && err.contains("results.csv"), "{err}");
        }
        std::fs::write(&p, format!("{header}{}{}", row(0, "0.5"), row(10, "1"))).unwrap();
        assert_eq!(read_eval_log(&p, false).unwrap().len(), 2);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn reference_results_are_read_by_their_column_names() {
        let dir = std::env::temp_dir().join(format!("dtqn-ref-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.csv");
        std::fs::write(
            &p,
            "Step,Success Rate,Return,Episode Length,Hours,Mean Success Rate,Mean Return,Mean Episode Length\n\
             1,0.0,0.0,5000.0,0.01,0.0,0.0,5000.0\n1001,0.1,-0.8,31.0,0.02,0.05,-0.4,2515.5\n",
        )
        .unwrap();
        let rows = read_reference_results(&p).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (rows[1].step, rows[1].success_rate, rows[1].mean_episode_length),
            (1001, 0.1, 2515.5)
        );
        // Our own results.csv is not a reference file.
        std::fs::write(&p, "step,success_rate\n0,1.0\n").unwrap();
        assert!(read_reference_results(&p).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn running_mean_keeps_the_last_window() {
        let mut m = RunningMean::new(3);
        assert_eq!(m.push(1.0), 1.0);
        m.push(2.0);
        assert_eq!(m.push(3.0), 2.0);
        assert_eq!(m.push(7.0), 4.0);
    }

    #[test]
    fn csv_round_trip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("results.csv");
        let mut w = csv::Writer::from_path(&path).unwrap();
        for step in [0, 5, 10] {
            w.serialize(EvalRecord {
                step,
                success_rate: 0.5,
                episode_return: -1.0,
                episode_length: 3.0,
                hours: 0.1,
                mean_success_rate: 0.5,
                mean_return: -1.0,
                mean_episode_length: 3.0,
            })
            .unwrap();
        }
        w.flush().unwrap();
        drop(w);
        let header = std::fs::read_to_string(&path).unwrap();
        assert!(header.starts_with(
            "step,success_rate,return,episode_length,hours,mean_success_rate,mean_return,mean_episode_length\n"
        ));
        truncate_csv_after_step(&path, 5).unwrap();
        let rows: Vec<EvalRecord> = read_csv(&path).unwrap();
        assert_eq!(rows.iter().map(|r| r.step).collect::<Vec<_>>(), vec![0, 5]);
    }
}
