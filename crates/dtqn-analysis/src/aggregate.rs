//! Aggregation over seeds: align the evaluation steps of several runs, then mean and standard
//! error per step; final success rates as the paper's Table 1 defines them.

use crate::schema::EvalRecord;
use serde::Serialize;

/// Which column of `results.csv` a curve shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Metric {
    /// `mean_success_rate`: the 10-evaluation running mean the reference logs (the default).
    MeanSuccess,
    /// `success_rate`: the raw evaluation.
    Success,
    /// `mean_return`.
    MeanReturn,
}

impl Metric {
    /// The value of this metric in `r`.
    pub fn of(self, r: &EvalRecord) -> f64 {
        match self {
            Self::MeanSuccess => r.mean_success_rate,
            Self::Success => r.success_rate,
            Self::MeanReturn => r.mean_return,
        }
    }

    /// Axis label.
    pub fn label(self) -> &'static str {
        match self {
            Self::MeanSuccess => "success rate (10-evaluation mean)",
            Self::Success => "success rate",
            Self::MeanReturn => "return (10-evaluation mean)",
        }
    }
}

/// One aligned evaluation step, aggregated over seeds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AggPoint {
    /// Environment step of the evaluation.
    pub step: u64,
    /// Wall-clock hours at that step, averaged over seeds.
    pub hours: f64,
    /// Mean over seeds.
    pub mean: f64,
    /// Standard error over seeds (sample standard deviation / √n; 0 for one seed).
    pub stderr: f64,
    /// Number of seeds.
    pub n: usize,
}

/// Mean and standard error of `xs` (`sd` with n − 1; 0 when n < 2).
pub fn mean_stderr(xs: &[f64]) -> (f64, f64) {
    let n = xs.len();
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = xs.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

/// Aggregates runs (one per seed) at the evaluation steps all of them reached.
pub fn aggregate(runs: &[Vec<EvalRecord>], metric: Metric) -> Vec<AggPoint> {
    let Some(first) = runs.first() else { return Vec::new() };
    let mut out = Vec::new();
    for r0 in first {
        let at: Vec<&EvalRecord> =
            runs.iter().filter_map(|run| run.iter().find(|r| r.step == r0.step)).collect();
        if at.len() != runs.len() {
            continue;
        }
        let values: Vec<f64> = at.iter().map(|r| metric.of(r)).collect();
        let (mean, stderr) = mean_stderr(&values);
        let hours = at.iter().map(|r| r.hours).sum::<f64>() / at.len() as f64;
        out.push(AggPoint { step: r0.step, hours, mean, stderr, n: runs.len() });
    }
    out
}

/// A run's final success rate: the mean of its last 10 raw evaluations (fewer if it has fewer).
pub fn final_success(run: &[EvalRecord]) -> f64 {
    let tail: Vec<f64> = run.iter().rev().take(10).map(|r| r.success_rate).collect();
    tail.iter().sum::<f64>() / tail.len().max(1) as f64
}

/// Landmarks of one run's curve, for comparing two implementations on the same configuration.
///
/// The crossings count only running means over a full window: the logged running mean (the
/// reference's) averages over fewer evaluations while fewer than `window` have been done, so a
/// single lucky early evaluation (a coin flip at step 0) would otherwise count as a crossing.
/// A crossing at the step that completes the first full window means "at or before it".
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Milestones {
    /// Evaluations in the run.
    pub evaluations: usize,
    /// Step of the last evaluation.
    pub last_step: u64,
    /// First step at which the mean of the last `window` success rates reached 0.25.
    pub first_mean_025: Option<u64>,
    /// First step at which it reached 0.5.
    pub first_mean_05: Option<u64>,
    /// Fraction of evaluations whose mean episode length is at the cap (every episode capped).
    pub capped_fraction: f64,
    /// The running mean at the last evaluation.
    pub final_mean: f64,
}

/// The [`Milestones`] of `run`, with `cap` the evaluation episodes' step cap and `window` the
/// running mean's window (10 in the paper and the reference).
pub fn milestones(run: &[EvalRecord], cap: f64, window: usize) -> Milestones {
    let first = |x: f64| {
        run.iter()
            .enumerate()
            .find(|(i, r)| i + 1 >= window && r.mean_success_rate >= x)
            .map(|(_, r)| r.step)
    };
    let capped = run.iter().filter(|r| r.episode_length >= cap).count();
    Milestones {
        evaluations: run.len(),
        last_step: run.last().map_or(0, |r| r.step),
        first_mean_025: first(0.25),
        first_mean_05: first(0.5),
        capped_fraction: capped as f64 / run.len().max(1) as f64,
        final_mean: run.last().map_or(f64::NAN, |r| r.mean_success_rate),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(step: u64, s: f64) -> EvalRecord {
        EvalRecord {
            step,
            success_rate: s,
            episode_return: 0.0,
            episode_length: 1.0,
            hours: step as f64 / 100.0,
            mean_success_rate: s,
            mean_return: 0.0,
            mean_episode_length: 1.0,
        }
    }

    #[test]
    fn aligns_on_common_steps_with_standard_error() {
        let a = vec![rec(0, 0.0), rec(10, 0.5), rec(20, 1.0)];
        let b = vec![rec(0, 0.2), rec(10, 0.7)];
        let agg = aggregate(&[a, b], Metric::Success);
        assert_eq!(agg.len(), 2, "step 20 is missing from the second run");
        assert_eq!(agg[1].step, 10);
        assert!((agg[1].mean - 0.6).abs() < 1e-12);
        // sd of {0.5, 0.7} = 0.1414…, / √2 = 0.1
        assert!((agg[1].stderr - 0.1).abs() < 1e-12, "{}", agg[1].stderr);
        assert_eq!(mean_stderr(&[3.0]), (3.0, 0.0));
    }

    #[test]
    fn milestones_find_the_first_crossings_and_the_capped_evaluations() {
        let mut run: Vec<EvalRecord> = [0.0, 0.1, 0.3, 0.2, 0.6, 0.4]
            .iter()
            .enumerate()
            .map(|(i, &s)| rec(i as u64 * 10, s))
            .collect();
        run[0].episode_length = 100.0;
        run[3].episode_length = 100.0;
        let m = milestones(&run, 100.0, 1);
        assert_eq!((m.first_mean_025, m.first_mean_05), (Some(20), Some(40)));
        assert!((m.capped_fraction - 2.0 / 6.0).abs() < 1e-12);
        assert_eq!((m.final_mean, m.last_step, m.evaluations), (0.4, 50, 6));
        assert_eq!(milestones(&run[..2], 100.0, 1).first_mean_025, None);
    }

    #[test]
    fn milestones_wait_for_a_full_window() {
        // A lucky first evaluation: the reference's running mean is 0.6 at step 0 (one
        // evaluation), then falls; over full windows of 3 it reaches 0.5 only at step 50.
        let means = [0.6, 0.3, 0.2, 0.1, 0.4, 0.5];
        let run: Vec<EvalRecord> =
            means.iter().enumerate().map(|(i, &s)| rec(i as u64 * 10, s)).collect();
        assert_eq!(milestones(&run, 100.0, 1).first_mean_05, Some(0));
        let m = milestones(&run, 100.0, 3);
        assert_eq!((m.first_mean_025, m.first_mean_05), (Some(40), Some(50)));
        assert_eq!(milestones(&run[..2], 100.0, 3).first_mean_025, None);
    }

    #[test]
    fn final_success_is_the_mean_of_the_last_ten() {
        let run: Vec<EvalRecord> = (0..15).map(|i| rec(i, if i < 5 { 0.0 } else { 1.0 })).collect();
        assert_eq!(final_success(&run), 1.0);
        let run: Vec<EvalRecord> = (0..12).map(|i| rec(i, if i < 4 { 0.0 } else { 1.0 })).collect();
        assert!((final_success(&run) - 0.8).abs() < 1e-12);
    }
}
