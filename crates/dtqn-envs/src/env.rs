//! The environment trait and the types it exchanges.

use rand::SeedableRng;
use serde::{Deserialize, Serialize};

/// The random number generator every environment owns (serialisable, portable across platforms).
pub type EnvRng = rand_chacha::ChaCha8Rng;

/// Builds an [`EnvRng`] from a seed.
pub fn rng_from_seed(seed: u64) -> EnvRng {
    EnvRng::seed_from_u64(seed)
}

/// A flattened observation. Discrete features hold exact small integers; continuous features
/// are kept in `f64` inside the environment (the network receives `f32`).
pub type Observation = Vec<f64>;

/// The observation space, which also fixes the padding token the replay windows use.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ObservationSpec {
    /// One integer in `0..n` (gym `Discrete(n)`).
    Discrete {
        /// Number of values.
        n: u32,
    },
    /// Several integers, feature `i` in `0..nvec[i]` (gym `MultiDiscrete(nvec)`).
    MultiDiscrete {
        /// Number of values per feature.
        nvec: Vec<u32>,
    },
    /// Real-valued features (gym `Box`).
    Continuous {
        /// Number of features.
        dim: usize,
        /// The padding value used for empty window slots (outside the feature range).
        pad: f64,
        /// Lower bound of each feature as the original declares it (empty: unbounded).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        low: Vec<f64>,
        /// Upper bound of each feature as the original declares it (empty: unbounded).
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        high: Vec<f64>,
    },
}

impl ObservationSpec {
    /// Number of features in one observation.
    pub fn dim(&self) -> usize {
        match self {
            Self::Discrete { .. } => 1,
            Self::MultiDiscrete { nvec } => nvec.len(),
            Self::Continuous { dim, .. } => *dim,
        }
    }

    /// The padding observation, as the reference builds it: `n` for `Discrete(n)`,
    /// `nvec[i] + 1` per feature for `MultiDiscrete`, the pad value for continuous spaces.
    pub fn padding(&self) -> Observation {
        match self {
            Self::Discrete { n } => vec![f64::from(*n)],
            Self::MultiDiscrete { nvec } => nvec.iter().map(|&v| f64::from(v) + 1.0).collect(),
            Self::Continuous { dim, pad, .. } => vec![*pad; *dim],
        }
    }

    /// Size of the shared embedding table for discrete spaces (`n + 1`, or `max(nvec) + 2`),
    /// `None` for continuous spaces.
    pub fn vocab_size(&self) -> Option<usize> {
        match self {
            Self::Discrete { n } => Some(*n as usize + 1),
            Self::MultiDiscrete { nvec } => nvec.iter().max().map(|&m| m as usize + 2),
            Self::Continuous { .. } => None,
        }
    }

    /// Whether `obs` lies in this space.
    pub fn contains(&self, obs: &[f64]) -> bool {
        let int_in = |x: f64, n: u32| x.fract() == 0.0 && x >= 0.0 && x < f64::from(n);
        match self {
            Self::Discrete { n } => obs.len() == 1 && int_in(obs[0], *n),
            Self::MultiDiscrete { nvec } => {
                obs.len() == nvec.len() && obs.iter().zip(nvec).all(|(&x, &n)| int_in(x, n))
            }
            Self::Continuous { dim, low, high, .. } => {
                let within = |i: usize, x: f64| {
                    low.get(i).is_none_or(|&l| x >= l) && high.get(i).is_none_or(|&h| x <= h)
                };
                obs.len() == *dim
                    && obs.iter().enumerate().all(|(i, &x)| x.is_finite() && within(i, x))
            }
        }
    }

    /// A short human-readable form, e.g. `MultiDiscrete([7; 10])`.
    pub fn describe(&self) -> String {
        match self {
            Self::Discrete { n } => format!("Discrete({n})"),
            Self::MultiDiscrete { nvec } => {
                if nvec.iter().all(|&v| v == nvec[0]) {
                    format!("MultiDiscrete([{}; {}])", nvec[0], nvec.len())
                } else {
                    format!("MultiDiscrete({nvec:?})")
                }
            }
            Self::Continuous { dim, .. } => format!("Box({dim})"),
        }
    }
}

/// Static facts about an environment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// Canonical registry name.
    pub name: String,
    /// Observation space.
    pub observation: ObservationSpec,
    /// Number of discrete actions.
    pub n_actions: usize,
    /// Time limit (`None`: the episode only ends when the environment terminates it).
    pub max_episode_steps: Option<u32>,
}

/// The result of one `step`.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Observation after the step.
    pub observation: Observation,
    /// Reward of the step.
    pub reward: f64,
    /// The environment ended the episode.
    pub terminated: bool,
    /// The time limit ended the episode (and the environment did not).
    pub truncated: bool,
    /// `info["is_success"]` where the environment sets one on this step.
    pub success: Option<bool>,
}

impl Step {
    /// `terminated || truncated`.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Errors an environment reports instead of panicking or clamping.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    /// The action index is outside `0..n_actions`.
    #[error("action {action} is out of range: this environment has {n_actions} actions")]
    InvalidAction {
        /// The action passed.
        action: usize,
        /// The size of the action space.
        n_actions: usize,
    },
    /// `step` was called before `reset`, or after the episode ended.
    #[error("step called on an episode that has ended (or was never reset); call reset first")]
    NeedsReset,
    /// No environment of that name.
    #[error("unknown environment `{0}` (run `dtqn envs` for the list)")]
    UnknownName(String),
    /// A configuration value is invalid.
    #[error("invalid environment configuration: {0}")]
    BadConfig(String),
    /// A saved or recorded state does not fit this environment.
    #[error("invalid environment state: {0}")]
    BadState(String),
    /// A `.pomdp` model file could not be parsed.
    #[error("{0}")]
    Parse(#[from] crate::pomdp::ParseError),
}

/// A partially observable environment with Gymnasium semantics.
///
/// The environment owns its random number generator: `reset(Some(seed))` reseeds it (as gym's
/// `env.seed(seed)` followed by `reset()`), `reset(None)` continues its stream.
pub trait Environment: Send {
    /// Static facts: spaces, actions, time limit.
    fn spec(&self) -> &EnvSpec;
    /// Starts a new episode and returns its first observation.
    fn reset(&mut self, seed: Option<u64>) -> Observation;
    /// Applies `action`. Errors on an invalid action or an ended episode.
    fn step(&mut self, action: usize) -> Result<Step, EnvError>;
    /// The full dynamic state, random number generator included, for checkpoints.
    fn save_state(&self) -> serde_json::Value;
    /// Restores a state written by [`Environment::save_state`].
    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError>;
    /// Renders the current state as text for terminals.
    fn render(&self) -> String {
        String::new()
    }
    /// Draws the current state as an RGB image, `(height, width, rows of RGB bytes)`, where the
    /// domain has a drawing (Gridverse, with the `draw` feature: the paper's Figure 3).
    fn render_rgb(&self) -> Option<(u32, u32, Vec<u8>)> {
        None
    }
}

impl<E: Environment + ?Sized> Environment for Box<E> {
    fn spec(&self) -> &EnvSpec {
        (**self).spec()
    }
    fn reset(&mut self, seed: Option<u64>) -> Observation {
        (**self).reset(seed)
    }
    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        (**self).step(action)
    }
    fn save_state(&self) -> serde_json::Value {
        (**self).save_state()
    }
    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        (**self).load_state(state)
    }
    fn render(&self) -> String {
        (**self).render()
    }
    fn render_rgb(&self) -> Option<(u32, u32, Vec<u8>)> {
        (**self).render_rgb()
    }
}

/// Checks `action` against `n_actions`.
pub(crate) fn check_action(action: usize, n_actions: usize) -> Result<(), EnvError> {
    if action < n_actions { Ok(()) } else { Err(EnvError::InvalidAction { action, n_actions }) }
}

/// Serialises a state struct (infallible for the plain structs used here).
pub(crate) fn to_state<T: Serialize>(value: &T) -> serde_json::Value {
    serde_json::to_value(value).expect("environment state serialises")
}

/// Deserialises a state struct.
pub(crate) fn from_state<T: for<'de> Deserialize<'de>>(
    state: &serde_json::Value,
) -> Result<T, EnvError> {
    T::deserialize(state).map_err(|e| EnvError::BadState(e.to_string()))
}
