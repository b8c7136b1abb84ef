//! The Q-network trait the trainer is generic over.

use burn::module::Module;
use burn::tensor::{Device, Int, Tensor};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// How observations enter the network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ObsKind {
    /// Integer features sharing one embedding table of `vocab_size` rows (padding included).
    Discrete {
        /// Rows of the shared embedding table.
        vocab_size: usize,
    },
    /// Real-valued features fed through a linear layer.
    Continuous,
}

/// What a network is built for: the observation layout, the actions and the context length.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputSpec {
    /// Features per observation.
    pub obs_dim: usize,
    /// Discrete or continuous features.
    pub obs_kind: ObsKind,
    /// Number of actions.
    pub n_actions: usize,
    /// Context length `k` (the longest history the network sees).
    pub context_len: usize,
    /// The scalar padding value (the largest per-feature padding token, or −5 for continuous
    /// features). Recurrent networks write it into padded positions before their head, as the
    /// reference does.
    pub pad_value: f32,
}

impl InputSpec {
    /// The paper's Gridverse memory input with context length `k`: 6 integer features over a
    /// 23-row vocabulary (padding 22 included), 6 actions — the configuration the benchmarks and
    /// `bench/pytorch` time.
    pub fn paper_gridverse(k: usize) -> Self {
        Self {
            obs_dim: 6,
            obs_kind: ObsKind::Discrete { vocab_size: 23 },
            n_actions: 6,
            context_len: k,
            pad_value: 22.0,
        }
    }
}

/// A batch of training windows with what some networks read besides the observations.
#[derive(Clone, Debug)]
pub struct Windows {
    /// `[B, L, obs_dim]` observations, right-padded.
    pub obs: Tensor<3>,
    /// `[B, L]` the action taken before each position's observation; `-1` = none (ADRQN's
    /// zero vector). `None`: the network does not need them.
    pub prev_actions: Option<Tensor<2, Int>>,
    /// `[B, L]` 1 for real positions, 0 for padding. `None`: all real.
    pub valid: Option<Tensor<2>>,
}

impl Windows {
    /// Windows of observations only (every position real, no previous actions).
    pub fn obs(obs: Tensor<3>) -> Self {
        Self { obs, prev_actions: None, valid: None }
    }

    /// The same windows on the autodiff form of their device.
    pub fn autodiff(self) -> Self {
        Self {
            obs: self.obs.autodiff(),
            prev_actions: self.prev_actions.map(Tensor::autodiff),
            valid: self.valid.map(Tensor::autodiff),
        }
    }
}

/// A Q-network over observation histories.
///
/// `forward` maps a batch of windows `[B, L, obs_dim]` (L ≤ k; discrete features as exact
/// integers in a float tensor, right-padded windows allowed) to Q-values for every position,
/// `[B, L, n_actions]`; row `t` depends only on positions `≤ t`. Recurrent networks carry a
/// [`QNetwork::State`] while acting (host vectors, so that checkpoints can store it); window
/// networks use `()`.
pub trait QNetwork: Module + Clone + Send + core::fmt::Debug + 'static {
    /// State carried from step to step while acting (`()` for window networks).
    type State: Clone + Send + core::fmt::Debug + Serialize + DeserializeOwned;

    /// Q-values for every position of every window (all positions real, no previous actions).
    fn forward(&self, obs: Tensor<3>) -> Tensor<3>;

    /// Q-values for training windows; networks that read previous actions or padding override
    /// it. The default ignores both.
    fn forward_windows(&self, windows: Windows) -> Tensor<3> {
        self.forward(windows.obs)
    }

    /// Whether `act` must run on every step, also when the action is drawn at random (recurrent
    /// networks update their state there).
    fn acts_every_step(&self) -> bool {
        false
    }

    /// Tells the acting state which action was taken (ADRQN embeds it at the next step).
    fn record_action(&self, _state: &mut Self::State, _action: usize) {}

    /// Q-values plus, for attention networks, per-layer attention weights `[B, heads, L, L]`.
    /// The default returns no weights.
    fn forward_with_attention(&self, obs: Tensor<3>) -> (Tensor<3>, Vec<Tensor<4>>) {
        (self.forward(obs), Vec::new())
    }

    /// The acting state at the start of an episode.
    fn initial_state(&self, device: &Device) -> Self::State;

    /// Acting: Q-values `[n_actions]` for the newest step of `history` (`[1, L, obs_dim]`, the
    /// episode's last `L ≤ k` observations, no padding), and the next state. Recurrent networks
    /// read only the newest observation and `state`.
    fn act(&self, history: Tensor<3>, state: Self::State) -> (Tensor<1>, Self::State);

    /// Context length `k`.
    fn context_len(&self) -> usize;

    /// Number of actions.
    fn n_actions(&self) -> usize;

    /// The count the reference prints (`sum(p.numel())`, non-trainable tensors included).
    fn reference_param_count(&self) -> usize {
        self.num_params()
    }

    /// Trainable scalars.
    fn trainable_param_count(&self) -> usize {
        self.num_params()
    }
}

/// A serialisable description that builds a [`QNetwork`].
pub trait QNetworkConfig {
    /// The network it builds.
    type Network: QNetwork;
    /// Builds the network for `spec`, drawing parameters from `seed`, on `device`.
    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> Self::Network;
}
