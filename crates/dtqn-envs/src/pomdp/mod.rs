//! Flat POMDPs read from `.pomdp` files, with gym-pomdps' episodic semantics.
//!
//! Reset draws `s ~ start` and returns the special initial observation `n_obs` (never produced
//! by a step; the observation space is `Discrete(n_obs + 1)`). A step from `s` with `a` draws
//! `s' ~ T[s, a]` (the start distribution on `reset` pairs), then `o ~ O[a, s']`; the reward is
//! `R[s, a, s', o]`, and the step terminates iff `(s, a)` is a `reset` pair.

mod parse;

pub use parse::{ParseError, PomdpModel, parse_pomdp};

use crate::env::{
    EnvError, EnvRng, EnvSpec, Environment, Observation, ObservationSpec, Step, check_action,
    from_state, rng_from_seed, to_state,
};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The HeavenHell model file (gym-pomdps `heavenhell_3.pomdp`), embedded.
pub const HEAVENHELL_3: &str = include_str!("../../data/heavenhell_3.pomdp");
/// The Hallway model file (gym-pomdps `hallway.pomdp`), embedded.
pub const HALLWAY: &str = include_str!("../../data/hallway.pomdp");

#[derive(Clone, Debug, Serialize, Deserialize)]
struct State {
    rng: EnvRng,
    /// Current state; `None` before reset and after a terminal step.
    s: Option<usize>,
}

/// An episodic environment over a [`PomdpModel`].
pub struct PomdpEnv {
    model: Arc<PomdpModel>,
    spec: EnvSpec,
    state: State,
}

/// Draws an index from a probability row (the last nonzero entry absorbs rounding).
fn sample(row: &[f64], rng: &mut EnvRng) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    let mut last = 0;
    for (i, &p) in row.iter().enumerate() {
        if p > 0.0 {
            acc += p;
            last = i;
            if u < acc {
                return i;
            }
        }
    }
    last
}

impl PomdpEnv {
    /// An environment named `name` over `model`.
    pub fn new(name: &str, model: Arc<PomdpModel>) -> Self {
        let spec = EnvSpec {
            name: name.into(),
            observation: ObservationSpec::Discrete { n: model.n_observations() as u32 + 1 },
            n_actions: model.n_actions(),
            max_episode_steps: None,
        };
        Self { model, spec, state: State { rng: rng_from_seed(0), s: None } }
    }

    /// The model.
    pub fn model(&self) -> &PomdpModel {
        &self.model
    }

    /// The current state (`None` before reset and after a terminal step).
    pub fn current_state(&self) -> Option<usize> {
        self.state.s
    }

    /// The initial observation token (`n_obs`).
    pub fn initial_observation(&self) -> usize {
        self.model.n_observations()
    }

    /// Puts the environment in state `s` (as a recorded reset) and returns the initial token.
    pub fn restore(&mut self, s: usize) -> Result<Observation, EnvError> {
        if s >= self.model.n_states() || self.model.start[s] == 0.0 {
            return Err(EnvError::BadState(format!("state {s} is not a possible start state")));
        }
        self.state.s = Some(s);
        Ok(vec![self.initial_observation() as f64])
    }

    /// Draws the outcome `(s', o)` of taking `action` in state `s` from this environment's
    /// generator, without changing its state (`s'` from the start distribution on reset pairs).
    pub fn sample_outcome(&mut self, s: usize, action: usize) -> (usize, usize) {
        let s2 = sample(self.model.next_state_row(s, action), &mut self.state.rng);
        (s2, sample(self.model.observation_row(action, s2), &mut self.state.rng))
    }

    /// Steps with a given outcome `(s', o)` instead of drawing it (for replaying recordings).
    /// Errors when the outcome has probability zero.
    pub fn step_with(&mut self, action: usize, s2: usize, o: usize) -> Result<Step, EnvError> {
        self.step_inner(action, Some((s2, o)))
    }

    fn step_inner(
        &mut self,
        action: usize,
        forced: Option<(usize, usize)>,
    ) -> Result<Step, EnvError> {
        check_action(action, self.spec.n_actions)?;
        let Some(s) = self.state.s else { return Err(EnvError::NeedsReset) };
        let m = &self.model;
        let row = m.next_state_row(s, action);
        let (s2, o) = match forced {
            Some((s2, o)) => {
                if s2 >= m.n_states() || row[s2] == 0.0 {
                    return Err(EnvError::BadState(format!(
                        "next state {s2} is impossible from state {s} with action {action}"
                    )));
                }
                if o >= m.n_observations() || m.observation_row(action, s2)[o] == 0.0 {
                    return Err(EnvError::BadState(format!(
                        "observation {o} is impossible in state {s2} after action {action}"
                    )));
                }
                (s2, o)
            }
            None => {
                let s2 = sample(row, &mut self.state.rng);
                (s2, sample(m.observation_row(action, s2), &mut self.state.rng))
            }
        };
        let terminated = m.is_reset(s, action);
        let reward = m.reward(s, action, s2, o);
        self.state.s = if terminated { None } else { Some(s2) };
        Ok(Step {
            observation: vec![o as f64],
            reward,
            terminated,
            truncated: false,
            success: None,
        })
    }
}

impl Environment for PomdpEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Observation {
        if let Some(seed) = seed {
            self.state.rng = rng_from_seed(seed);
        }
        let s = sample(&self.model.start, &mut self.state.rng);
        self.state.s = Some(s);
        vec![self.initial_observation() as f64]
    }

    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        self.step_inner(action, None)
    }

    fn save_state(&self) -> serde_json::Value {
        to_state(&self.state)
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        let s: State = from_state(state)?;
        if s.s.is_some_and(|s| s >= self.model.n_states()) {
            return Err(EnvError::BadState("POMDP state index out of range".into()));
        }
        self.state = s;
        Ok(())
    }

    fn render(&self) -> String {
        match self.state.s {
            Some(s) => format!("state {} ({})", s, self.model.states[s]),
            None => "episode ended".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_models_parse() {
        let hh = parse_pomdp(HEAVENHELL_3).unwrap();
        assert_eq!((hh.n_states(), hh.n_actions(), hh.n_observations()), (28, 4, 15));
        assert_eq!(hh.start[0], 0.5);
        assert_eq!(hh.start[14], 0.5);
        assert!(hh.is_reset(6, 2) && hh.is_reset(23, 0) && !hh.is_reset(5, 0));
        assert_eq!(hh.reward(6, 1, 3, 4), 1.0);
        assert_eq!(hh.reward(20, 1, 3, 4), -1.0);
        let hw = parse_pomdp(HALLWAY).unwrap();
        assert_eq!((hw.n_states(), hw.n_actions(), hw.n_observations()), (60, 5, 21));
    }

    #[test]
    fn heavenhell_optimal_route_takes_fifteen_steps() {
        let model = Arc::new(parse_pomdp(HEAVENHELL_3).unwrap());
        let mut env = PomdpEnv::new("heavenhell", model);
        env.restore(0).unwrap();
        // S, E E E (priest), W W W, N N N N, W W W (heaven), any.
        let route = [1, 2, 2, 2, 3, 3, 3, 0, 0, 0, 0, 3, 3, 3, 0];
        let mut ret = 0.0;
        for (i, &a) in route.iter().enumerate() {
            let s = env.step(a).unwrap();
            ret += s.reward;
            if i == 3 {
                assert_eq!(s.observation, vec![13.0], "the priest says `left`");
            }
            assert_eq!(s.terminated, i == route.len() - 1);
        }
        assert_eq!(ret, 1.0);
    }

    #[test]
    fn malformed_files_name_the_line() {
        let head = "discount: 0.9\nstates: 2\nactions: 1\nobservations: 1\n";
        let bad = format!("{head}T: 0 : 0\n0.5 0.2\nT: 0 : 1\n0 1\nO: *\n1\n1\n");
        let err = parse_pomdp(&bad).unwrap_err();
        assert_eq!(err.line, 5, "{err}");
        let err = parse_pomdp(&format!("{head}T: 7 : 0 : 0 1\n")).unwrap_err();
        assert_eq!(err.line, 5);
        assert!(err.message.contains("unknown action"), "{err}");
        // A discount outside [0, 1], or none, is an error.
        let tail = "T: * uniform\nO: * uniform\n";
        let err = parse_pomdp(&format!("{}{tail}", head.replace("0.9", "7"))).unwrap_err();
        assert!(err.message.contains("`discount: 7` must be in [0, 1]"), "{err}");
        let err = parse_pomdp(&format!("{}{tail}", &head[14..])).unwrap_err();
        assert!(err.message.contains("missing `discount`"), "{err}");
        // Sizes are bounded before anything is allocated.
        for states in ["18446744073709551615", "100000000"] {
            let text = format!("discount: 0.9\nstates: {states}\nactions: 1\nobservations: 1\n");
            let err = parse_pomdp(&text).unwrap_err();
            assert!(err.message.contains("more than 100000 states"), "{err}");
        }
        let text = "discount: 0.9\nstates: 50000\nactions: 4\nobservations: 50\nT: * uniform\n";
        let err = parse_pomdp(text).unwrap_err();
        assert!(err.message.contains("GB of tables"), "{err}");
    }
}
