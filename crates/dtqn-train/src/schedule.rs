//! Exploration: the ε schedules (REFERENCE-BEHAVIOUR §4.5) and the random action.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// The action of a random step (prefill, or an ε draw) among `n_actions`: with probability
/// `repeat`, and when the episode has taken an action, that `previous` action; otherwise a
/// uniform one. With `repeat = 0` (the reference's behaviour) it makes exactly one uniform draw
/// from `rng`, as before the option existed, so runs without it are unchanged draw for draw.
pub fn random_action<R: Rng>(
    rng: &mut R,
    n_actions: usize,
    repeat: f64,
    previous: Option<usize>,
) -> usize {
    if let Some(a) = previous
        && repeat > 0.0
        && rng.random::<f64>() < repeat
    {
        return a;
    }
    rng.random_range(0..n_actions)
}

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
    fn random_actions_without_repeat_are_the_plain_uniform_draws() {
        use rand::SeedableRng;
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut b = a.clone();
        for i in 0..1_000 {
            let previous = (i % 3 != 0).then_some(i % 4);
            assert_eq!(random_action(&mut a, 4, 0.0, previous), b.random_range(0..4));
        }
    }

    #[test]
    fn random_actions_repeat_the_previous_one_at_the_given_rate() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let (n, repeat) = (20_000, 0.5);
        let mut previous = None;
        let mut same = 0;
        for _ in 0..n {
            let a = random_action(&mut rng, 4, repeat, previous);
            same += usize::from(previous == Some(a));
            previous = Some(a);
        }
        // Repeated on purpose half the time, and by chance a quarter of the other half.
        let rate = same as f64 / (n - 1) as f64;
        assert!((rate - (repeat + (1.0 - repeat) / 4.0)).abs() < 0.015, "{rate}");
        // The first action of an episode has nothing to repeat: always a uniform draw.
        let firsts: Vec<usize> = (0..400).map(|_| random_action(&mut rng, 4, 0.9, None)).collect();
        assert!((0..4).all(|a| firsts.iter().filter(|&&f| f == a).count() > 60), "{firsts:?}");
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
