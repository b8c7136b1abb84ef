//! The time-limit wrapper (gym's `TimeLimit`).

use crate::env::{EnvError, EnvSpec, Environment, Observation, Step};
use serde_json::json;

/// Ends an episode with `truncated = true` once `max_episode_steps` steps have been taken,
/// unless the environment terminated it on that very step (then it is a termination).
pub struct TimeLimit<E> {
    inner: E,
    spec: EnvSpec,
    max_episode_steps: u32,
    elapsed: u32,
    ended: bool,
}

impl<E: Environment> TimeLimit<E> {
    /// Wraps `inner`, limiting episodes to `max_episode_steps` steps (must be ≥ 1).
    pub fn new(inner: E, max_episode_steps: u32) -> Result<Self, EnvError> {
        if max_episode_steps == 0 {
            return Err(EnvError::BadConfig("a time limit must be at least 1 step".into()));
        }
        let mut spec = inner.spec().clone();
        spec.max_episode_steps = Some(max_episode_steps);
        Ok(Self { inner, spec, max_episode_steps, elapsed: 0, ended: true })
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.inner
    }

    /// The wrapped environment, mutably (to put it in a recorded state).
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.inner
    }

    /// Steps taken in the current episode.
    pub fn elapsed(&self) -> u32 {
        self.elapsed
    }
}

impl<E: Environment> Environment for TimeLimit<E> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Observation {
        self.elapsed = 0;
        self.ended = false;
        self.inner.reset(seed)
    }

    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        if self.ended {
            return Err(EnvError::NeedsReset);
        }
        let mut step = self.inner.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_episode_steps && !step.terminated {
            step.truncated = true;
        }
        self.ended = step.done();
        Ok(step)
    }

    fn save_state(&self) -> serde_json::Value {
        json!({ "elapsed": self.elapsed, "ended": self.ended, "inner": self.inner.save_state() })
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        let bad = || EnvError::BadState("time-limit state lacks `elapsed`/`ended`/`inner`".into());
        let elapsed = state.get("elapsed").and_then(|v| v.as_u64()).ok_or_else(bad)?;
        let ended = state.get("ended").and_then(|v| v.as_bool()).ok_or_else(bad)?;
        self.inner.load_state(state.get("inner").ok_or_else(bad)?)?;
        self.elapsed = u32::try_from(elapsed).map_err(|_| bad())?;
        self.ended = ended;
        Ok(())
    }

    fn render(&self) -> String {
        self.inner.render()
    }

    fn render_rgb(&self) -> Option<(u32, u32, Vec<u8>)> {
        self.inner.render_rgb()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cue_corridor::CueCorridor;

    #[test]
    fn truncates_at_the_limit_and_then_refuses_steps() {
        let mut env = TimeLimit::new(CueCorridor::new(10).unwrap(), 3).unwrap();
        env.reset(Some(0));
        assert!(!env.step(0).unwrap().done());
        assert!(!env.step(0).unwrap().done());
        let last = env.step(0).unwrap();
        assert!(last.truncated && !last.terminated);
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
    }

    #[test]
    fn termination_on_the_last_allowed_step_is_not_truncation() {
        // Cue corridor with delay 1 ends on its 3rd step.
        let mut env = TimeLimit::new(CueCorridor::new(1).unwrap(), 3).unwrap();
        env.reset(Some(0));
        env.step(0).unwrap();
        env.step(0).unwrap();
        let last = env.step(0).unwrap();
        assert!(last.terminated && !last.truncated);
    }
}
