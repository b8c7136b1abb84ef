//! Naive models of the reference agent's window arrays, shared by the replay tests.

#![allow(dead_code)]

use dtqn_replay::SequenceBatch;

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

/// The reference agent's running arrays, written the naive way: fill, then shift-and-append.
pub struct RefAgent {
    k: usize,
    d: usize,
    pad: Vec<f32>,
    obs: Vec<Vec<f32>>,
    next_obs: Vec<Vec<f32>>,
    action: Vec<i64>,
    reward: Vec<f32>,
    done: Vec<bool>,
    t: usize,
}

impl RefAgent {
    pub fn new(k: usize, pad: Vec<f32>) -> Self {
        let d = pad.len();
        Self {
            k,
            d,
            pad,
            obs: vec![],
            next_obs: vec![],
            action: vec![],
            reward: vec![],
            done: vec![],
            t: 0,
        }
    }

    pub fn start(&mut self, first: Vec<f32>, pad_action: i64) {
        self.obs = vec![self.pad.clone(); self.k];
        self.next_obs = vec![self.pad.clone(); self.k];
        self.action = vec![pad_action; self.k];
        self.reward = vec![0.0; self.k];
        self.done = vec![true; self.k];
        self.obs[0] = first;
        self.t = 0;
    }

    pub fn step(&mut self, a: i64, r: f32, d: bool, next: Vec<f32>) -> RefWindow {
        fn put<T: Clone>(v: &mut Vec<T>, t: usize, x: T) {
            if t < v.len() {
                v[t] = x;
            } else {
                v.remove(0);
                v.push(x);
            }
        }
        put(&mut self.action, self.t, a);
        put(&mut self.reward, self.t, r);
        put(&mut self.done, self.t, d);
        put(&mut self.next_obs, self.t, next.clone());
        let w = RefWindow {
            obs: self.obs.concat(),
            next_obs: self.next_obs.concat(),
            actions: self.action.clone(),
            rewards: self.reward.clone(),
            dones: self.done.clone(),
            episode_length: (self.t + 1).min(self.k) as u32,
        };
        put(&mut self.obs, self.t + 1, next);
        self.t += 1;
        let _ = self.d;
        w
    }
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
    obs: Vec<Vec<f32>>,
    next_obs: Vec<Vec<f32>>,
    action: Vec<i64>,
    reward: Vec<f32>,
    done: Vec<bool>,
    /// `episode_timestep`.
    e: usize,
}

/// `add_to_history`: drop the oldest entry, append `x`.
fn shift_in<T>(v: &mut Vec<T>, x: T) {
    v.remove(0);
    v.push(x);
}

impl RefPrefill {
    /// Fresh contexts (`make_empty_contexts`) around the first observation `first`.
    pub fn new(
        kind: PrefillLoop,
        k: usize,
        pad: Vec<f32>,
        first: Vec<f32>,
        pad_action: i64,
    ) -> Self {
        let mut p = Self {
            kind,
            k,
            pad,
            obs: vec![],
            next_obs: vec![],
            action: vec![],
            reward: vec![],
            done: vec![],
            e: 0,
        };
        p.empty(pad_action);
        p.obs[0] = first;
        p
    }

    fn empty(&mut self, pad_action: i64) {
        self.obs = vec![self.pad.clone(); self.k];
        self.next_obs = vec![self.pad.clone(); self.k];
        self.action = vec![pad_action; self.k];
        self.reward = vec![0.0; self.k];
        self.done = vec![true; self.k];
    }

    /// One prefill step: action `a` gave `next`, reward `r`; `buffer_done` is the stored done
    /// (false on a truncation), `ended` whether the episode is over. When it is, `reset` is the
    /// new episode's first observation and its padding action. Returns the stored window.
    pub fn step(
        &mut self,
        a: i64,
        r: f32,
        buffer_done: bool,
        next: Vec<f32>,
        ended: Option<(Vec<f32>, i64)>,
    ) -> RefWindow {
        let k = self.k;
        self.e += 1;
        // Where the transition goes: index `episode_timestep` (DTQN) or `self.timestep` = 0 (DRQN).
        let at = match self.kind {
            PrefillLoop::Dtqn => self.e,
            PrefillLoop::Drqn => 0,
        };
        if at < k {
            self.action[at] = a;
            self.reward[at] = r;
            self.done[at] = buffer_done;
            self.next_obs[at] = next.clone();
        } else {
            shift_in(&mut self.action, a);
            shift_in(&mut self.reward, r);
            shift_in(&mut self.done, buffer_done);
            shift_in(&mut self.next_obs, next.clone());
        }
        let w = RefWindow {
            obs: self.obs.concat(),
            next_obs: self.next_obs.concat(),
            actions: self.action.clone(),
            rewards: self.reward.clone(),
            dones: self.done.clone(),
            episode_length: self.e.min(k) as u32,
        };
        let mut o = next;
        if let Some((first, pad_action)) = ended {
            self.e = 0;
            self.empty(pad_action);
            o = first;
        }
        if self.e < k {
            self.obs[self.e] = o;
        } else {
            shift_in(&mut self.obs, o);
        }
        w
    }
}
