//! Q-values above the largest return a domain can give ([`dtqn_envs::registry::return_bound`]):
//! an overestimation no true Q-value can have. It is a fact about the Q-values, not a verdict on
//! the run: of the committed laptop runs, Gridverse 5x5's learners pass Gridverse's 4.95 (up to
//! 6.46) while Car Flag's learners at 500,000 steps stay within 1.02 and its one seed that fell
//! back reached 1.94 (docs/results/laptop/investigations.md, "Q-values above the largest return").
//! The trainer notes the first logged batch that passes the bound; `dtqn train` sums a run's
//! `losses.csv` up at its end.

use dtqn_analysis::LossRecord;

/// A batch's `q_max` counts as above the bound when it passes it by more than this share of
/// the reward scale (`max(1, |bound|)`), so that the noise of a network which has learned the
/// largest return (Car Flag's learners: at most 1.02 against 1) is not flagged.
pub const SLACK: f64 = 0.05;

/// Whether `q_max` passes `bound` by more than [`SLACK`].
pub fn passes(q_max: f64, bound: f64) -> bool {
    q_max > bound + SLACK * bound.abs().max(1.0)
}

/// Whether the logged row at `step` passes `bound`. The row of step 0 is left out: its one
/// update is the untrained network's, whose Q-values are its initialisation's noise (up to 0.22
/// on Memory Cards, bound 0).
pub fn row_passes(step: u64, q_max: f64, bound: f64) -> bool {
    step > 0 && passes(q_max, bound)
}

/// The logged batches of a run whose `q_max` passed its domain's bound.
#[derive(Clone, Debug, PartialEq)]
pub struct Overestimates {
    /// The domain's bound.
    pub bound: f64,
    /// Rows of `losses.csv` read.
    pub rows: usize,
    /// Rows whose `q_max` passed the bound.
    pub above: usize,
    /// The step of the first of them.
    pub first_step: u64,
    /// The largest `q_max` of the run (after step 0).
    pub largest: f64,
}

impl Overestimates {
    /// The rows of `rows` above `bound`; `None` when there is none.
    pub fn of(rows: &[LossRecord], bound: f64) -> Option<Self> {
        let above = |r: &&LossRecord| row_passes(r.step, r.q_max, bound);
        let first_step = rows.iter().find(above)?.step;
        Some(Self {
            bound,
            rows: rows.len(),
            above: rows.iter().filter(above).count(),
            first_step,
            largest: rows
                .iter()
                .filter(|r| r.step > 0)
                .map(|r| r.q_max)
                .fold(f64::NEG_INFINITY, f64::max),
        })
    }

    /// One line for the end of a run on `domain`.
    pub fn summary(&self, domain: &str) -> String {
        format!(
            "note: q_max passed the largest return {domain} can give ({}) in {} of {} logged \
             batches (losses.csv), first at step {}, up to {:.2}: the Q-values overestimate \
             (docs/results/laptop/investigations.md, \"Q-values above the largest return\")",
            self.bound, self.above, self.rows, self.first_step, self.largest
        )
    }
}

/// The note printed the first time a run's logged `q_max` passes the bound.
pub fn first_note(domain: &str, step: u64, q_max: f64, bound: f64) -> String {
    format!(
        "note: q_max {q_max:.2} at step {step} passes the largest return {domain} can give \
         ({bound}): the Q-values overestimate (noted once)"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(step: u64, q_max: f64) -> LossRecord {
        LossRecord { step, q_max, ..LossRecord::default() }
    }

    #[test]
    fn counts_the_batches_past_the_bound_and_not_those_within_the_slack() {
        // Car Flag seed 1 at 500k: q_max up to 1.94 from 362,500; its learners at most 1.02.
        // Step 0's row (the untrained network) is neither counted nor the largest.
        let rows = [row(0, 2.5), row(12_500, 1.02), row(362_500, 1.4), row(375_000, 1.94)];
        let o = Overestimates::of(&rows, 1.0).unwrap();
        assert_eq!((o.rows, o.above, o.first_step), (4, 2, 362_500));
        assert_eq!(o.largest, 1.94);
        assert!(o.summary("car-flag").contains("in 2 of 4 logged batches"));
        assert_eq!(Overestimates::of(&rows[..2], 1.0), None);
        // A bound of 0 (Memory Cards) flags 0.06, not 0.04; Gridverse's 4.95 scales the slack.
        assert!(passes(0.06, 0.0) && !passes(0.04, 0.0));
        assert!(passes(5.25, 4.95) && !passes(5.15, 4.95));
    }
}
