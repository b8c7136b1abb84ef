//! A tiny memory task for fast learning tests: remember a cue across a short blank corridor.
//!
//! Step 0 shows a cue, `1` or `2` (uniform). The next `delay` observations are blank (`0`)
//! whatever the agent does, then a query (`3`) is shown. At the query, action `cue − 1` gives
//! +1 and success, the other action −1; either ends the episode. Before the query, actions have
//! no effect and give 0. An episode therefore lasts `delay + 2` steps.
//!
//! A policy without memory sees the same query observation whatever the cue was, so it picks the
//! same action on every query and succeeds exactly when the cue happens to match: chance level
//! 0.5. A policy that remembers the cue succeeds every time.

use crate::env::{
    EnvError, EnvRng, EnvSpec, Environment, Observation, ObservationSpec, Step, check_action,
    from_state, rng_from_seed, to_state,
};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Observation values.
const BLANK: f64 = 0.0;
const QUERY: f64 = 3.0;

#[derive(Clone, Debug, Serialize, Deserialize)]
struct State {
    rng: EnvRng,
    cue: u8,
    t: u32,
    ended: bool,
}

/// The cue-recall corridor.
pub struct CueCorridor {
    spec: EnvSpec,
    delay: u32,
    state: State,
}

impl CueCorridor {
    /// A corridor with `delay` blank steps between cue and query (`delay ≤ 1000`).
    pub fn new(delay: u32) -> Result<Self, EnvError> {
        if delay > 1000 {
            return Err(EnvError::BadConfig(format!("cue-corridor delay {delay} exceeds 1000")));
        }
        Ok(Self {
            spec: EnvSpec {
                name: if delay == 3 {
                    "cue-corridor".into()
                } else {
                    format!("cue-corridor-{delay}")
                },
                observation: ObservationSpec::Discrete { n: 4 },
                n_actions: 2,
                max_episode_steps: None,
            },
            delay,
            state: State { rng: rng_from_seed(0), cue: 1, t: 0, ended: true },
        })
    }

    /// The cue of the current episode (1 or 2).
    pub fn cue(&self) -> u8 {
        self.state.cue
    }
}

impl Environment for CueCorridor {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Observation {
        if let Some(seed) = seed {
            self.state.rng = rng_from_seed(seed);
        }
        self.state.cue = self.state.rng.random_range(1..=2);
        self.state.t = 0;
        self.state.ended = false;
        vec![f64::from(self.state.cue)]
    }

    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        check_action(action, self.spec.n_actions)?;
        if self.state.ended {
            return Err(EnvError::NeedsReset);
        }
        let s = &mut self.state;
        // t = index of the observation the agent acted on: 0 cue, 1..=delay blank, delay+1 query.
        let at_query = s.t == self.delay + 1;
        s.t += 1;
        if at_query {
            s.ended = true;
            let correct = action + 1 == usize::from(s.cue);
            return Ok(Step {
                observation: vec![BLANK],
                reward: if correct { 1.0 } else { -1.0 },
                terminated: true,
                truncated: false,
                success: Some(correct),
            });
        }
        let observation = if s.t == self.delay + 1 { vec![QUERY] } else { vec![BLANK] };
        Ok(Step { observation, reward: 0.0, terminated: false, truncated: false, success: None })
    }

    fn save_state(&self) -> serde_json::Value {
        to_state(&self.state)
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        self.state = from_state(state)?;
        Ok(())
    }

    fn render(&self) -> String {
        format!("cue {} step {} of {}", self.state.cue, self.state.t, self.delay + 2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remembering_the_cue_always_succeeds() {
        let mut env = CueCorridor::new(3).unwrap();
        for seed in 0..20 {
            let first = env.reset(Some(seed));
            let cue = first[0] as usize;
            for _ in 0..4 {
                let s = env.step(1).unwrap();
                assert!(!s.done());
            }
            let last = env.step(cue - 1).unwrap();
            assert_eq!((last.reward, last.terminated, last.success), (1.0, true, Some(true)));
        }
    }

    #[test]
    fn query_is_shown_on_the_last_step_only() {
        let mut env = CueCorridor::new(2).unwrap();
        env.reset(Some(1));
        assert_eq!(env.step(0).unwrap().observation, vec![BLANK]);
        assert_eq!(env.step(0).unwrap().observation, vec![BLANK]);
        assert_eq!(env.step(0).unwrap().observation, vec![QUERY]);
        assert!(env.step(0).unwrap().terminated);
    }

    #[test]
    fn a_fixed_answer_succeeds_at_chance_level() {
        let mut env = CueCorridor::new(1).unwrap();
        env.reset(Some(7));
        let mut wins = 0;
        for _ in 0..2000 {
            for _ in 0..2 {
                env.step(0).unwrap();
            }
            wins += usize::from(env.step(0).unwrap().success == Some(true));
            env.reset(None);
        }
        assert!((900..1100).contains(&wins), "{wins}");
    }

    #[test]
    fn invalid_action_is_an_error() {
        let mut env = CueCorridor::new(1).unwrap();
        env.reset(Some(0));
        assert_eq!(env.step(2), Err(EnvError::InvalidAction { action: 2, n_actions: 2 }));
    }
}
