//! The replay buffer of DTQN: one context window of length `k` per environment step.
//!
//! Invariant: no burn, no tensors. Windows never cross an episode boundary.
//!
//! The reference stores every window as its own `k`-long copy (about 50 copies of each
//! observation). This buffer stores each step once, in a ring of `capacity + k − 1` steps, and
//! assembles the windows when sampling; the extra `k − 1` steps keep the history of the oldest
//! sampleable window alive. The windows it returns are exactly the reference's:
//!
//! * for episode step `t < k − 1`: `obs = [o_0 … o_t, PAD …]`, `next_obs = [o_1 … o_{t+1}, PAD …]`;
//! * for `t ≥ k − 1`: the last `k` steps, `obs = o_{t−k+1} … o_t`, `next_obs = o_{t−k+2} … o_{t+1}`;
//! * padded slots hold the padding observation, reward 0, done = true and the episode's one
//!   random padding action;
//! * `done` is the environment's termination (a time-limit truncation is stored as not done).
//!
//! Because each window ends at its step, an episode's last transition is in one window while a
//! transition `k` or more steps before the end is in `k`. With [`ReplayBuffer::with_tail_windows`]
//! the buffer also offers, for every ended episode, the `k − 1` windows that slide on past its
//! end (`[o_{T−k+1+j} … o_{T−1}, PAD …]` for `j = 1 … k − 1`, left-aligned, clipped at the
//! episode's start), so that every transition is in exactly `k` windows. Off by default: the
//! reference has no such windows.
//!
//! The reference's random prefill loops write their windows differently from its training loop
//! ([`WindowLayout`]): [`ReplayBuffer::set_layout`] says how the windows of the steps pushed next
//! are laid out, and each stored step remembers its layout, so prefill windows keep theirs for
//! as long as they are held.

use std::collections::VecDeque;

use rand::Rng;
use serde::{Deserialize, Serialize};

/// The random number generator used for sampling.
pub type ReplayRng = rand_chacha::ChaCha8Rng;

/// Errors from building or filling the buffer.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ReplayError {
    /// A size is zero or the padding observation has the wrong length.
    #[error("invalid replay configuration: {0}")]
    BadConfig(String),
    /// An observation has the wrong number of features.
    #[error("observation has {got} features, the buffer stores {expected}")]
    ObsDim {
        /// Features per observation in this buffer.
        expected: usize,
        /// Features given.
        got: usize,
    },
    /// `push` before `begin_episode`.
    #[error("push called before begin_episode")]
    NoEpisode,
}

/// How the window ending at a step is laid out (REFERENCE-BEHAVIOUR §4.3 and the reference's
/// `prepopulate` loops). Below, `t` is the window's newest step within its episode, "the
/// transition of step j" is `(a_j, r_j, done_j, o_{j+1})`, and a padded transition is (the
/// episode's padding action, 0, done, the padding observation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum WindowLayout {
    /// The training loop's windows: position `i` holds `o_i` beside the transition of step `i`.
    #[default]
    Aligned,
    /// `DtqnAgent.prepopulate` (DTQN, ATTN), which advances the episode step before writing:
    /// while `t < k − 1`, position 0 holds `o_0` beside a padded transition, position
    /// `1 ≤ i ≤ t` holds `o_i` beside the transition of step `i − 1`, position `t + 1` holds the
    /// padding observation beside the transition of step `t`, and the rest is padding. From
    /// `t = k − 1` on the windows are aligned.
    ShiftedByOne,
    /// `DrqnAgent.prepopulate` (DRQN, ADRQN, DARQN), which writes every transition at index 0:
    /// the observations are the aligned window's, position 0 holds the transition of step `t`
    /// and every other position a padded transition.
    NewestFirst,
}

impl WindowLayout {
    fn code(self) -> u8 {
        match self {
            Self::Aligned => 0,
            Self::ShiftedByOne => 1,
            Self::NewestFirst => 2,
        }
    }

    fn from_code(c: u8) -> Self {
        match c {
            1 => Self::ShiftedByOne,
            2 => Self::NewestFirst,
            _ => Self::Aligned,
        }
    }
}

/// A batch of windows in row-major plain vectors.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SequenceBatch {
    /// Number of windows `B`.
    pub batch_size: usize,
    /// Window length `k`.
    pub context_len: usize,
    /// Features per observation `D`.
    pub obs_dim: usize,
    /// `[B, k, D]`: `o_t`.
    pub obs: Vec<f32>,
    /// `[B, k, D]`: `o_{t+1}`.
    pub next_obs: Vec<f32>,
    /// `[B, k]`: `a_t` (the padding action in padded slots).
    pub actions: Vec<i64>,
    /// `[B, k]`: `r_t` (0 in padded slots).
    pub rewards: Vec<f32>,
    /// `[B, k]`: 1.0 if the step terminated the episode or the slot is padding, else 0.0.
    pub dones: Vec<f32>,
    /// `[B, k]`: false for padded slots.
    pub valid: Vec<bool>,
    /// `[B]`: number of real steps in each window, `min(k, t + 1)`.
    pub episode_lengths: Vec<u32>,
}

impl SequenceBatch {
    fn reset(&mut self, batch_size: usize, k: usize, d: usize) {
        self.batch_size = batch_size;
        self.context_len = k;
        self.obs_dim = d;
        self.obs.clear();
        self.next_obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.dones.clear();
        self.valid.clear();
        self.episode_lengths.clear();
    }
}

/// The buffer. See the crate documentation for the window layout.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ReplayBuffer {
    context_len: usize,
    capacity: usize,
    obs_dim: usize,
    pad_obs: Vec<f32>,
    slots: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<u32>,
    reward: Vec<f32>,
    done: Vec<bool>,
    /// Step index within its episode.
    step_in_episode: Vec<u32>,
    pad_action: Vec<u32>,
    /// Steps pushed since creation.
    pushed: u64,
    /// Step index of the next push within the current episode, with its padding action.
    current: Option<(u32, u32)>,
    /// Whether the windows sliding past each episode's end are sampled too.
    tail_windows: bool,
    /// With tail windows: the push index of the last step of every ended episode still held.
    ends: VecDeque<u64>,
    /// Per slot: the [`WindowLayout`] code of the window ending at that step.
    layout: Vec<u8>,
    /// The layout of the steps pushed next.
    next_layout: WindowLayout,
}

impl ReplayBuffer {
    /// A buffer holding `capacity` windows of `context_len` steps of `obs_dim`-feature
    /// observations, padded with `pad_obs`.
    pub fn new(
        capacity: usize,
        context_len: usize,
        pad_obs: Vec<f32>,
    ) -> Result<Self, ReplayError> {
        let obs_dim = pad_obs.len();
        if capacity == 0 || context_len == 0 || obs_dim == 0 {
            return Err(ReplayError::BadConfig(format!(
                "capacity ({capacity}), context length ({context_len}) and observation size \
                 ({obs_dim}) must all be at least 1"
            )));
        }
        let slots = capacity + context_len - 1;
        Ok(Self {
            context_len,
            capacity,
            obs_dim,
            pad_obs,
            slots,
            obs: vec![0.0; slots * obs_dim],
            next_obs: vec![0.0; slots * obs_dim],
            action: vec![0; slots],
            reward: vec![0.0; slots],
            done: vec![false; slots],
            step_in_episode: vec![0; slots],
            pad_action: vec![0; slots],
            pushed: 0,
            current: None,
            tail_windows: false,
            ends: VecDeque::new(),
            layout: vec![0; slots],
            next_layout: WindowLayout::Aligned,
        })
    }

    /// Also samples the `k − 1` windows that slide past the end of every ended episode (see the
    /// crate documentation). An episode counts as ended at the next [`ReplayBuffer::begin_episode`].
    pub fn with_tail_windows(mut self, on: bool) -> Self {
        self.tail_windows = on;
        self
    }

    /// Lays out the windows of the steps pushed from now on as `layout` (the windows of steps
    /// already stored keep theirs). Tail windows are always aligned.
    pub fn set_layout(&mut self, layout: WindowLayout) {
        self.next_layout = layout;
    }

    /// Whether tail windows are sampled.
    pub fn tail_windows(&self) -> bool {
        self.tail_windows
    }

    /// Steps whose regular window (the one ending at that step) can be sampled.
    fn steps_held(&self) -> usize {
        self.pushed.min(self.capacity as u64) as usize
    }

    /// Window length `k`.
    pub fn context_len(&self) -> usize {
        self.context_len
    }

    /// Features per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Number of windows that can be sampled: one per stored step (at most `capacity`), plus
    /// `k − 1` per ended episode with tail windows.
    pub fn len(&self) -> usize {
        self.steps_held() + self.ends.len() * (self.context_len - 1)
    }

    /// Whether nothing has been stored.
    pub fn is_empty(&self) -> bool {
        self.pushed == 0
    }

    /// Whether `batch_size` windows can be sampled.
    pub fn can_sample(&self, batch_size: usize) -> bool {
        self.len() >= batch_size
    }

    /// Bytes held by the storage vectors.
    pub fn memory_bytes(&self) -> usize {
        self.obs.len() * 4 * 2 + self.slots * (4 + 4 + 1 + 4 + 4 + 1) + self.ends.capacity() * 8
    }

    /// Starts an episode whose padded slots will carry `pad_action` (and, with tail windows,
    /// marks the previous one as ended).
    pub fn begin_episode(&mut self, pad_action: u32) {
        if self.tail_windows
            && self.context_len > 1
            && matches!(self.current, Some((t, _)) if t > 0)
        {
            self.ends.push_back(self.pushed - 1);
        }
        self.current = Some((0, pad_action));
    }

    /// The action of the open episode's newest step (`None` before its first step).
    pub fn last_action(&self) -> Option<u32> {
        match self.current {
            Some((t, _)) if t > 0 => {
                Some(self.action[((self.pushed - 1) % self.slots as u64) as usize])
            }
            _ => None,
        }
    }

    /// Stores one step: `obs` = `o_t`, the action, reward and termination it led to, and
    /// `next_obs` = `o_{t+1}`. Pass `terminated = false` for a time-limit truncation.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: u32,
        reward: f32,
        terminated: bool,
        next_obs: &[f32],
    ) -> Result<(), ReplayError> {
        let d = self.obs_dim;
        for o in [obs, next_obs] {
            if o.len() != d {
                return Err(ReplayError::ObsDim { expected: d, got: o.len() });
            }
        }
        let (t, pad) = self.current.ok_or(ReplayError::NoEpisode)?;
        let slot = (self.pushed % self.slots as u64) as usize;
        self.obs[slot * d..(slot + 1) * d].copy_from_slice(obs);
        self.next_obs[slot * d..(slot + 1) * d].copy_from_slice(next_obs);
        self.action[slot] = action;
        self.reward[slot] = reward;
        self.done[slot] = terminated;
        self.step_in_episode[slot] = t;
        self.pad_action[slot] = pad;
        self.layout[slot] = self.next_layout.code();
        self.pushed += 1;
        self.current = Some((t + 1, pad));
        let oldest = self.pushed - self.steps_held() as u64;
        while self.ends.front().is_some_and(|&g| g < oldest) {
            self.ends.pop_front();
        }
        Ok(())
    }

    /// Appends window `index` (0 = oldest sampleable) to `batch`.
    fn append_window(&self, index: usize, batch: &mut SequenceBatch) {
        let (k, d) = (self.context_len, self.obs_dim);
        let slot_of = |g: u64| (g % self.slots as u64) as usize;
        let held = self.steps_held();
        // `last`: push index of the window's newest real step; `real`: its number of real steps.
        let (last, real) = if index < held {
            let last = self.pushed - held as u64 + index as u64;
            (last, (self.step_in_episode[slot_of(last)] as usize + 1).min(k))
        } else {
            let (e, j) = ((index - held) / (k - 1), (index - held) % (k - 1) + 1);
            let end = self.ends[e];
            let in_episode = self.step_in_episode[slot_of(end)] as usize + 1;
            (end, in_episode.min(k - j))
        };
        let last_slot = slot_of(last);
        let pad_action = i64::from(self.pad_action[last_slot]);
        let layout = if index < held {
            WindowLayout::from_code(self.layout[last_slot])
        } else {
            WindowLayout::Aligned
        };
        // The step at window position `pos` (for `pos < real`).
        let slot_at = |pos: usize| slot_of(last - (real - 1 - pos) as u64);
        let t = self.step_in_episode[last_slot] as usize;
        // Which step's transition (if any) sits at each position.
        let transition_at = |pos: usize| -> Option<usize> {
            match layout {
                WindowLayout::Aligned => (pos < real).then(|| slot_at(pos)),
                WindowLayout::ShiftedByOne if t + 1 >= k => (pos < real).then(|| slot_at(pos)),
                WindowLayout::ShiftedByOne => {
                    (1..=real).contains(&pos).then(|| slot_of(last - (real - pos) as u64))
                }
                WindowLayout::NewestFirst => (pos == 0).then_some(last_slot),
            }
        };
        for pos in 0..k {
            if pos < real {
                let s = slot_at(pos);
                batch.obs.extend_from_slice(&self.obs[s * d..(s + 1) * d]);
            } else {
                batch.obs.extend_from_slice(&self.pad_obs);
            }
            match transition_at(pos) {
                Some(s) => {
                    batch.next_obs.extend_from_slice(&self.next_obs[s * d..(s + 1) * d]);
                    batch.actions.push(i64::from(self.action[s]));
                    batch.rewards.push(self.reward[s]);
                    batch.dones.push(if self.done[s] { 1.0 } else { 0.0 });
                }
                None => {
                    batch.next_obs.extend_from_slice(&self.pad_obs);
                    batch.actions.push(pad_action);
                    batch.rewards.push(0.0);
                    batch.dones.push(1.0);
                }
            }
            batch.valid.push(pos < real);
        }
        batch.episode_lengths.push(real as u32);
    }

    /// The windows at `indices` (0 = oldest sampleable), written into `batch`.
    ///
    /// # Panics
    /// If an index is not below [`ReplayBuffer::len`].
    pub fn gather_into(&self, indices: &[usize], batch: &mut SequenceBatch) {
        batch.reset(indices.len(), self.context_len, self.obs_dim);
        for &i in indices {
            assert!(i < self.len(), "window {i} out of range ({} stored)", self.len());
            self.append_window(i, batch);
        }
    }

    /// Samples `batch_size` windows uniformly with replacement into `batch`.
    ///
    /// # Panics
    /// If the buffer is empty.
    pub fn sample_into(&self, batch_size: usize, rng: &mut ReplayRng, batch: &mut SequenceBatch) {
        assert!(!self.is_empty(), "sampling from an empty replay buffer");
        let n = self.len();
        let indices: Vec<usize> = (0..batch_size).map(|_| rng.random_range(0..n)).collect();
        self.gather_into(&indices, batch);
    }

    /// Samples `batch_size` windows uniformly with replacement.
    pub fn sample(&self, batch_size: usize, rng: &mut ReplayRng) -> SequenceBatch {
        let mut batch = SequenceBatch::default();
        self.sample_into(batch_size, rng, &mut batch);
        batch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn early_windows_are_right_padded() {
        let mut buf = ReplayBuffer::new(10, 4, vec![9.0]).unwrap();
        buf.begin_episode(2);
        buf.push(&[0.0], 1, -1.0, false, &[1.0]).unwrap();
        buf.push(&[1.0], 0, 0.5, true, &[2.0]).unwrap();
        let mut b = SequenceBatch::default();
        buf.gather_into(&[1], &mut b);
        assert_eq!(b.obs, vec![0.0, 1.0, 9.0, 9.0]);
        assert_eq!(b.next_obs, vec![1.0, 2.0, 9.0, 9.0]);
        assert_eq!(b.actions, vec![1, 0, 2, 2]);
        assert_eq!(b.rewards, vec![-1.0, 0.5, 0.0, 0.0]);
        assert_eq!(b.dones, vec![0.0, 1.0, 1.0, 1.0]);
        assert_eq!(b.valid, vec![true, true, false, false]);
        assert_eq!(b.episode_lengths, vec![2]);
    }

    #[test]
    fn the_last_action_is_the_open_episodes_newest() {
        // Capacity 2, k 2: three slots, so the fourth push wraps around.
        let mut buf = ReplayBuffer::new(2, 2, vec![9.0]).unwrap();
        assert_eq!(buf.last_action(), None);
        buf.begin_episode(3);
        assert_eq!(buf.last_action(), None, "the padding action is not an action taken");
        for (i, a) in [1, 0, 2, 1].into_iter().enumerate() {
            buf.push(&[i as f32], a, 0.0, false, &[i as f32 + 1.0]).unwrap();
            assert_eq!(buf.last_action(), Some(a));
        }
        buf.begin_episode(3);
        assert_eq!(buf.last_action(), None, "a new episode has taken none");
    }

    #[test]
    fn memory_for_half_a_million_gridverse_steps_is_under_100_mb() {
        let buf = ReplayBuffer::new(500_000, 50, vec![22.0; 6]).unwrap();
        assert!(buf.memory_bytes() < 100_000_000, "{}", buf.memory_bytes());
    }

    #[test]
    fn errors_instead_of_panics() {
        assert!(ReplayBuffer::new(0, 4, vec![0.0]).is_err());
        let mut buf = ReplayBuffer::new(4, 2, vec![0.0; 2]).unwrap();
        assert_eq!(buf.push(&[0.0; 2], 0, 0.0, false, &[0.0; 2]), Err(ReplayError::NoEpisode));
        buf.begin_episode(0);
        assert_eq!(
            buf.push(&[0.0; 3], 0, 0.0, false, &[0.0; 2]),
            Err(ReplayError::ObsDim { expected: 2, got: 3 })
        );
    }
}
