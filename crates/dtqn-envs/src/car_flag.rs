//! Car Flag (`DiscreteCarFlag-v0`): a 1-D car must learn where heaven is from a priest zone.
//!
//! Rules (REFERENCE-BEHAVIOUR §5.2 and the conformance README), in `f64`: heaven is at +1 or −1
//! (½ each) and hell at the other end. The observation is `[position, velocity, direction]`,
//! where direction shows the heaven side only while `0.3 ≤ position ≤ 0.7`. A step applies force
//! `action − 1`: `vel += 0.0015·force`, clipped to ±0.07; `pos += vel`, clipped to ±1.1 (velocity
//! zeroed at the left wall); the episode ends when `|pos| ≥ 1` with +1 at heaven and −1 at hell.
//! `info["is_success"]` is `reward > 0` on every step.

use crate::env::{
    EnvError, EnvRng, EnvSpec, Environment, Observation, ObservationSpec, Step, check_action,
    from_state, rng_from_seed, to_state,
};
use rand::Rng;
use serde::{Deserialize, Serialize};

const MAX_SPEED: f64 = 0.07;
const MIN_POS: f64 = -1.1;
const MAX_POS: f64 = 1.1;
const POWER: f64 = 0.0015;
const PRIEST: f64 = 0.5;
const PRIEST_HALF_WIDTH: f64 = 0.2;

/// The dynamic state of Car Flag.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CarFlagState {
    /// Position.
    pub pos: f64,
    /// Velocity.
    pub vel: f64,
    /// Observed direction (heaven's side inside the priest zone, else 0).
    pub dir: f64,
    /// Heaven's side, ±1.
    pub heaven: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct State {
    rng: EnvRng,
    car: CarFlagState,
    ended: bool,
}

/// The Car Flag environment.
pub struct CarFlag {
    spec: EnvSpec,
    state: State,
}

impl Default for CarFlag {
    fn default() -> Self {
        Self::new()
    }
}

impl CarFlag {
    /// A new environment (call `reset` before stepping).
    pub fn new() -> Self {
        Self {
            spec: EnvSpec {
                name: "car-flag".into(),
                observation: ObservationSpec::Continuous {
                    dim: 3,
                    pad: -5.0,
                    // The original's declared `Box`: position, velocity, the priest's direction.
                    low: vec![MIN_POS, -MAX_SPEED, -1.0],
                    high: vec![MAX_POS, MAX_SPEED, 1.0],
                },
                n_actions: 3,
                max_episode_steps: None,
            },
            state: State {
                rng: rng_from_seed(0),
                car: CarFlagState { pos: 0.0, vel: 0.0, dir: 0.0, heaven: 1.0 },
                ended: true,
            },
        }
    }

    fn observe(&self) -> Observation {
        let c = &self.state.car;
        vec![c.pos, c.vel, c.dir]
    }

    /// The current state.
    pub fn state(&self) -> &CarFlagState {
        &self.state.car
    }

    /// Puts the car in a recorded state and returns its observation.
    pub fn restore(&mut self, car: CarFlagState) -> Result<Observation, EnvError> {
        if car.heaven.abs() != 1.0 || !car.pos.is_finite() || !car.vel.is_finite() {
            return Err(EnvError::BadState(
                "car-flag: heaven must be ±1 and the state finite".into(),
            ));
        }
        self.state.car = car;
        self.state.ended = false;
        Ok(self.observe())
    }
}

impl Environment for CarFlag {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Observation {
        if let Some(seed) = seed {
            self.state.rng = rng_from_seed(seed);
        }
        let rng = &mut self.state.rng;
        let heaven = if rng.random::<bool>() { 1.0 } else { -1.0 };
        let pos = rng.random_range(-0.2..0.2);
        self.state.car = CarFlagState { pos, vel: 0.0, dir: 0.0, heaven };
        self.state.ended = false;
        self.observe()
    }

    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        check_action(action, self.spec.n_actions)?;
        if self.state.ended {
            return Err(EnvError::NeedsReset);
        }
        let c = &mut self.state.car;
        let force = action as f64 - 1.0;
        c.vel = (c.vel + force * POWER).clamp(-MAX_SPEED, MAX_SPEED);
        c.pos = (c.pos + c.vel).clamp(MIN_POS, MAX_POS);
        if c.pos == MIN_POS && c.vel < 0.0 {
            c.vel = 0.0;
        }
        let terminated = c.pos >= 1.0 || c.pos <= -1.0;
        let at_heaven = (c.heaven > 0.0 && c.pos >= 1.0) || (c.heaven < 0.0 && c.pos <= -1.0);
        let reward = if !terminated {
            0.0
        } else if at_heaven {
            1.0
        } else {
            -1.0
        };
        let zone = (PRIEST - PRIEST_HALF_WIDTH..=PRIEST + PRIEST_HALF_WIDTH).contains(&c.pos);
        c.dir = if zone { c.heaven } else { 0.0 };
        self.state.ended = terminated;
        Ok(Step {
            observation: self.observe(),
            reward,
            terminated,
            truncated: false,
            success: Some(reward > 0.0),
        })
    }

    fn save_state(&self) -> serde_json::Value {
        to_state(&self.state)
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        self.state = from_state(state)?;
        Ok(())
    }

    fn render(&self) -> String {
        let c = &self.state.car;
        let cells = 45usize;
        let at =
            |x: f64| (((x - MIN_POS) / (MAX_POS - MIN_POS)) * (cells - 1) as f64).round() as usize;
        let mut line: Vec<char> = vec!['-'; cells];
        line[at(c.heaven)] = 'H';
        line[at(-c.heaven)] = 'X';
        line[at(PRIEST)] = 'P';
        line[at(c.pos)] = 'o';
        format!("{} pos {:.3} vel {:.4}", line.into_iter().collect::<String>(), c.pos, c.vel)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pushing_right_reaches_the_right_end() {
        let mut env = CarFlag::new();
        env.restore(CarFlagState { pos: 0.0, vel: 0.0, dir: 0.0, heaven: 1.0 }).unwrap();
        let mut saw_direction = false;
        for _ in 0..200 {
            let s = env.step(2).unwrap();
            saw_direction |= s.observation[2] == 1.0;
            if s.terminated {
                assert_eq!((s.reward, s.success), (1.0, Some(true)));
                assert!(saw_direction, "the priest zone shows heaven's side");
                return;
            }
        }
        panic!("never reached the end");
    }

    #[test]
    fn reset_is_in_range_and_seeded() {
        let mut env = CarFlag::new();
        for seed in 0..100 {
            let o = env.reset(Some(seed));
            assert!((-0.2..0.2).contains(&o[0]) && o[1] == 0.0 && o[2] == 0.0);
        }
        assert_eq!(env.reset(Some(4)), env.reset(Some(4)));
    }
}
