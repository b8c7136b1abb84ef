//! Memory Cards (`Memory-5-v0`): find the pairs among face-down cards, one card shown at a time.
//!
//! Rules (REFERENCE-BEHAVIOUR §5.1): `2·pairs` cards hold each value `1..=pairs` twice. Every
//! step exactly one card that is not removed is shown (the *current* card). Observation: one
//! integer per card, `0` face down, the value for the shown card, `pairs + 1` for removed cards.
//! Action `a` picks card `a`: the partner of the current card removes both (reward 0, and the
//! episode terminates with success once every card is removed); anything else (the current card
//! itself, a removed card, a card of another value) gives −1. When the episode goes on, a new
//! current card is drawn uniformly among the cards not removed (possibly the same one).

use crate::env::{
    EnvError, EnvRng, EnvSpec, Environment, Observation, ObservationSpec, Step, check_action,
    from_state, rng_from_seed, to_state,
};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// Card `i` of the deck before shuffling: each face `1..=n/2` twice, in order.
fn deck_card(i: usize) -> u8 {
    (i / 2 + 1) as u8
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct State {
    rng: EnvRng,
    cards: Vec<u8>,
    removed: Vec<bool>,
    current: usize,
    ended: bool,
}

/// The Memory Cards game.
pub struct MemoryCards {
    spec: EnvSpec,
    pairs: usize,
    state: State,
}

impl MemoryCards {
    /// A game with `pairs` pairs (1 ≤ pairs ≤ 100). The paper uses 5.
    pub fn new(pairs: usize) -> Result<Self, EnvError> {
        if !(1..=100).contains(&pairs) {
            return Err(EnvError::BadConfig(format!(
                "memory-cards needs 1 to 100 pairs, got {pairs}"
            )));
        }
        let n = 2 * pairs;
        Ok(Self {
            spec: EnvSpec {
                name: if pairs == 5 {
                    "memory-cards".into()
                } else {
                    format!("memory-cards-{pairs}")
                },
                observation: ObservationSpec::MultiDiscrete { nvec: vec![pairs as u32 + 2; n] },
                n_actions: n,
                max_episode_steps: None,
            },
            pairs,
            state: State {
                rng: rng_from_seed(0),
                cards: (0..n).map(deck_card).collect(),
                removed: vec![false; n],
                current: 0,
                ended: true,
            },
        })
    }

    fn observe(&self) -> Observation {
        let s = &self.state;
        (0..s.cards.len())
            .map(|i| {
                if s.removed[i] {
                    (self.pairs + 1) as f64
                } else if i == s.current && !s.ended {
                    f64::from(s.cards[i])
                } else {
                    0.0
                }
            })
            .collect()
    }

    /// The hidden card values.
    pub fn cards(&self) -> &[u8] {
        &self.state.cards
    }

    /// Index of the shown card.
    pub fn current(&self) -> usize {
        self.state.current
    }

    /// Puts the game in a recorded state: hidden `cards` (each value twice) and the shown index.
    /// Returns the observation of that state.
    pub fn restore(&mut self, cards: &[u8], current: usize) -> Result<Observation, EnvError> {
        let n = 2 * self.pairs;
        let mut counts = vec![0usize; self.pairs + 1];
        for &c in cards {
            if c == 0 || usize::from(c) > self.pairs {
                return Err(EnvError::BadState(format!("card value {c} out of range")));
            }
            counts[usize::from(c)] += 1;
        }
        if cards.len() != n || counts[1..].iter().any(|&k| k != 2) || current >= n {
            return Err(EnvError::BadState("cards must hold each value twice".into()));
        }
        self.state.cards = cards.to_vec();
        self.state.removed = vec![false; n];
        self.state.current = current;
        self.state.ended = false;
        Ok(self.observe())
    }

    /// Steps with a given next shown card instead of drawing it (for replaying recordings).
    /// `next_current` is ignored when the step ends the game; otherwise it must be a card that is
    /// not removed.
    pub fn step_with(&mut self, action: usize, next_current: usize) -> Result<Step, EnvError> {
        self.step_inner(action, Some(next_current))
    }

    fn step_inner(&mut self, action: usize, forced: Option<usize>) -> Result<Step, EnvError> {
        check_action(action, self.spec.n_actions)?;
        if self.state.ended {
            return Err(EnvError::NeedsReset);
        }
        let s = &mut self.state;
        let c = s.current;
        let mut reward = -1.0;
        if action != c && !s.removed[action] && s.cards[action] == s.cards[c] {
            s.removed[action] = true;
            s.removed[c] = true;
            reward = 0.0;
        }
        let terminated = s.removed.iter().all(|&r| r);
        if terminated {
            s.ended = true;
        } else {
            let open: Vec<usize> = (0..s.cards.len()).filter(|&i| !s.removed[i]).collect();
            s.current = match forced {
                Some(i) if i < s.cards.len() && !s.removed[i] => i,
                Some(i) => {
                    return Err(EnvError::BadState(format!("card {i} cannot be shown next")));
                }
                None => open[s.rng.random_range(0..open.len())],
            };
        }
        Ok(Step {
            observation: self.observe(),
            reward,
            terminated,
            truncated: false,
            success: terminated.then_some(true),
        })
    }
}

impl Environment for MemoryCards {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Observation {
        if let Some(seed) = seed {
            self.state.rng = rng_from_seed(seed);
        }
        let s = &mut self.state;
        // A fresh deck, so that the layout after `reset(Some(seed))` depends on the seed alone
        // (shuffling the previous layout made it depend on the episodes before).
        for (i, c) in s.cards.iter_mut().enumerate() {
            *c = deck_card(i);
        }
        s.cards.shuffle(&mut s.rng);
        s.removed.iter_mut().for_each(|r| *r = false);
        s.current = s.rng.random_range(0..s.cards.len());
        s.ended = false;
        self.observe()
    }

    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        self.step_inner(action, None)
    }

    fn save_state(&self) -> serde_json::Value {
        to_state(&self.state)
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        let s: State = from_state(state)?;
        if s.cards.len() != 2 * self.pairs || s.removed.len() != s.cards.len() {
            return Err(EnvError::BadState("memory-cards state has the wrong size".into()));
        }
        self.state = s;
        Ok(())
    }

    fn render(&self) -> String {
        let obs = self.observe();
        obs.iter()
            .map(|&v| match v as usize {
                0 => "#".to_string(),
                v if v == self.pairs + 1 => ".".to_string(),
                v => v.to_string(),
            })
            .collect::<Vec<_>>()
            .join(" ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seeded_reset_depends_on_the_seed_alone() {
        let mut a = MemoryCards::new(5).unwrap();
        let mut b = MemoryCards::new(5).unwrap();
        a.reset(Some(1));
        a.reset(None);
        let (first, cards) = (a.reset(Some(123)), a.cards().to_vec());
        assert_eq!(b.reset(Some(123)), first);
        assert_eq!(b.cards(), cards);
    }

    #[test]
    fn reset_shows_exactly_one_card() {
        let mut env = MemoryCards::new(5).unwrap();
        for seed in 0..50 {
            let obs = env.reset(Some(seed));
            assert_eq!(obs.iter().filter(|&&v| v != 0.0).count(), 1);
            assert!(env.spec().observation.contains(&obs));
        }
    }

    #[test]
    fn oracle_clears_the_board_in_five_steps() {
        let mut env = MemoryCards::new(5).unwrap();
        env.reset(Some(3));
        let mut ret = 0.0;
        for step in 0..5 {
            let c = env.state.current;
            let partner = (0..10).find(|&i| i != c && env.state.cards[i] == env.state.cards[c]);
            let s = env.step(partner.unwrap()).unwrap();
            ret += s.reward;
            assert_eq!(s.terminated, step == 4);
        }
        assert_eq!(ret, 0.0);
        assert_eq!(env.step(0), Err(EnvError::NeedsReset));
    }

    #[test]
    fn picking_the_shown_card_costs_one() {
        let mut env = MemoryCards::new(2).unwrap();
        env.reset(Some(0));
        let c = env.state.current;
        let s = env.step(c).unwrap();
        assert_eq!(s.reward, -1.0);
        assert!(!s.terminated);
    }

    #[test]
    fn bad_sizes_and_actions_are_errors() {
        assert!(MemoryCards::new(0).is_err());
        let mut env = MemoryCards::new(5).unwrap();
        env.reset(Some(0));
        assert!(matches!(env.step(10), Err(EnvError::InvalidAction { .. })));
    }
}
