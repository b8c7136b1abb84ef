//! Naive models of the reference agent's window arrays, shared by the replay tests.

#![allow(dead_code)]

use dtqn_replay::{ReplayBuffer, SequenceBatch};
use proptest::prelude::*;

/// One stored window in the reference's layout.
#[derive(Clone, Debug, PartialEq)]
pub struct RefWindow {
    pub obs: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub actions: Vec<i64>,
    pub rewards: Vec<f32>,
    pub dones: Vec<bool>,
    pub episode_length: u32,
}

/// The reference agent's five context arrays (`make_empty_contexts`).
struct Contexts {
    obs: Vec<Vec<f32>>,
    next_obs: Vec<Vec<f32>>,
    action: Vec<i64>,
    reward: Vec<f32>,
    done: Vec<bool>,
}

impl Contexts {
    /// Fresh arrays of length `k`: padding observations, the padding action, reward 0, done.
    fn empty(k: usize, pad: &[f32], pad_action: i64) -> Self {
        Self {
            obs: vec![pad.to_vec(); k],
            next_obs: vec![pad.to_vec(); k],
            action: vec![pad_action; k],
            reward: vec![0.0; k],
            done: vec![true; k],
        }
    }

    /// Writes a transition at index `at` (the arrays' length or more: shift left and append).
    fn put_transition(&mut self, at: usize, a: i64, r: f32, d: bool, next: Vec<f32>) {
        put(&mut self.action, at, a);
        put(&mut self.reward, at, r);
        put(&mut self.done, at, d);
        put(&mut self.next_obs, at, next);
    }

    /// The stored copy (`replay_buffer.store`).
    fn store(&self, episode_length: usize) -> RefWindow {
        RefWindow {
            obs: self.obs.concat(),
            next_obs: self.next_obs.concat(),
            actions: self.action.clone(),
            rewards: self.reward.clone(),
            dones: self.done.clone(),
            episode_length: episode_length as u32,
        }
    }
}

/// `v[at] = x` inside the array, else `add_to_history` (drop the oldest entry, append `x`).
fn put<T>(v: &mut Vec<T>, at: usize, x: T) {
    if at < v.len() {
        v[at] = x;
    } else {
        v.remove(0);
        v.push(x);
    }
}

/// The reference agent's training loop (`DtqnAgent.step`) over its context arrays, naively.
pub struct RefAgent {
    k: usize,
    pad: Vec<f32>,
    ctx: Contexts,
    t: usize,
}

impl RefAgent {
    pub fn new(k: usize, pad: Vec<f32>) -> Self {
        let ctx = Contexts::empty(k, &pad, 0);
        Self { k, pad, ctx, t: 0 }
    }

    pub fn start(&mut self, first: Vec<f32>, pad_action: i64) {
        self.ctx = Contexts::empty(self.k, &self.pad, pad_action);
        self.ctx.obs[0] = first;
        self.t = 0;
    }

    pub fn step(&mut self, a: i64, r: f32, d: bool, next: Vec<f32>) -> RefWindow {
        self.ctx.put_transition(self.t, a, r, d, next.clone());
        let w = self.ctx.store((self.t + 1).min(self.k));
        put(&mut self.ctx.obs, self.t + 1, next);
        self.t += 1;
        w
    }
}

/// Asserts that `buf` holds exactly the newest `capacity` of the `stored` windows, in order.
pub fn assert_holds_newest(
    buf: &ReplayBuffer,
    stored: &[RefWindow],
    capacity: usize,
) -> Result<(), TestCaseError> {
    let keep = stored.len().min(capacity);
    let expected = &stored[stored.len() - keep..];
    prop_assert_eq!(buf.len(), keep);
    let mut batch = SequenceBatch::default();
    for (i, w) in expected.iter().enumerate() {
        buf.gather_into(&[i], &mut batch);
        prop_assert_eq!(&window_of(&batch), w, "window {} of {}", i, keep);
    }
    Ok(())
}

pub fn window_of(b: &SequenceBatch) -> RefWindow {
    RefWindow {
        obs: b.obs.clone(),
        next_obs: b.next_obs.clone(),
        actions: b.actions.clone(),
        rewards: b.rewards.clone(),
        dones: b.dones.iter().map(|&x| x == 1.0).collect(),
        episode_length: b.episode_lengths[0],
    }
}

/// Which reference `prepopulate` loop a [`RefPrefill`] follows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PrefillLoop {
    /// `DtqnAgent.prepopulate`: the episode step is advanced before the transition is written.
    Dtqn,
    /// `DrqnAgent.prepopulate`: the transition is written at the agent's training timestep,
    /// which stays 0 during prefill.
    Drqn,
}

/// The reference's prefill loop over its five context arrays, statement by statement.
pub struct RefPrefill {
    kind: PrefillLoop,
    k: usize,
    pad: Vec<f32>,
    ctx: Contexts,
    /// `episode_timestep`.
    e: usize,
}

impl RefPrefill {
    /// Fresh contexts around the first observation `first`.
    pub fn new(
        kind: PrefillLoop,
        k: usize,
        pad: Vec<f32>,
        first: Vec<f32>,
        pad_action: i64,
    ) -> Self {
        let mut ctx = Contexts::empty(k, &pad, pad_action);
        ctx.obs[0] = first;
        Self { kind, k, pad, ctx, e: 0 }
    }

    /// One prefill step: action `a` gave `next`, reward `r`; `buffer_done` is the stored done
    /// (false on a truncation). When the episode ended, `ended` is the new episode's first
    /// observation and its padding action. Returns the stored window.
    pub fn step(
        &mut self,
        a: i64,
        r: f32,
        buffer_done: bool,
        next: Vec<f32>,
        ended: Option<(Vec<f32>, i64)>,
    ) -> RefWindow {
        self.e += 1;
        // Where the transition goes: index `episode_timestep` (DTQN) or `self.timestep` = 0 (DRQN).
        let at = match self.kind {
            PrefillLoop::Dtqn => self.e,
            PrefillLoop::Drqn => 0,
        };
        self.ctx.put_transition(at, a, r, buffer_done, next.clone());
        let w = self.ctx.store(self.e.min(self.k));
        let mut o = next;
        if let Some((first, pad_action)) = ended {
            self.e = 0;
            self.ctx = Contexts::empty(self.k, &self.pad, pad_action);
            o = first;
        }
        put(&mut self.ctx.obs, self.e, o);
        w
    }
}
