//! Exploration schedules (REFERENCE-BEHAVIOUR §4.5).

use serde::{Deserialize, Serialize};

/// How ε moves from `start` to `end`, once per training step (not during prefill).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScheduleKind {
    /// The reference's `LinearAnneal`, which is geometric: `ε ← max(end, ε − (ε − end)/D)`,
    /// so `ε_t = end + (start − end)(1 − 1/D)^t`.
    #[default]
    #[doc(alias = "LinearAnneal")]
    Geometric,
    /// A truly linear decay reaching `end` after `D` steps.
    Linear,
}

/// ε schedule state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Epsilon {
    kind: ScheduleKind,
    start: f64,
    end: f64,
    duration: f64,
    value: f64,
    steps: u64,
}

impl Epsilon {
    /// A schedule from `start` to `end` with "duration" `duration` steps (≥ 1).
    pub fn new(kind: ScheduleKind, start: f64, end: f64, duration: u64) -> Self {
        Self { kind, start, end, duration: duration.max(1) as f64, value: start, steps: 0 }
    }

    /// The current ε.
    pub fn value(&self) -> f64 {
        self.value
    }

    /// Advances one step.
    pub fn anneal(&mut self) {
        self.steps += 1;
        self.value = match self.kind {
            ScheduleKind::Geometric => {
                (self.value - (self.value - self.end) / self.duration).max(self.end)
            }
            ScheduleKind::Linear => {
                let frac = self.steps as f64 / self.duration;
                if frac >= 1.0 { self.end } else { self.start + (self.end - self.start) * frac }
            }
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometric_matches_the_reference_values() {
        // REFERENCE-BEHAVIOUR §4.5: D = 200k gives 0.431 at 200k and 0.106 at 1M.
        let mut e = Epsilon::new(ScheduleKind::Geometric, 1.0, 0.1, 200_000);
        assert_eq!(e.value(), 1.0);
        for _ in 0..200_000 {
            e.anneal();
        }
        assert!((e.value() - 0.431).abs() < 1e-3, "{}", e.value());
        for _ in 200_000..1_000_000 {
            e.anneal();
        }
        assert!((e.value() - 0.106).abs() < 1e-3, "{}", e.value());
    }

    #[test]
    fn linear_reaches_the_end_after_the_duration() {
        let mut e = Epsilon::new(ScheduleKind::Linear, 1.0, 0.1, 10);
        for _ in 0..5 {
            e.anneal();
        }
        assert!((e.value() - 0.55).abs() < 1e-12);
        for _ in 0..10 {
            e.anneal();
        }
        assert_eq!(e.value(), 0.1);
    }
}
