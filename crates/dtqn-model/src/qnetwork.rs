//! The Q-network trait the trainer is generic over.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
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
}

/// A Q-network over observation histories.
///
/// `forward` maps a batch of windows `[B, L, obs_dim]` (L ≤ k; discrete features as exact
/// integers in a float tensor, right-padded windows allowed) to Q-values for every position,
/// `[B, L, n_actions]`; row `t` depends only on positions `≤ t`. Recurrent networks carry a
/// [`QNetwork::State`] while acting; window networks use `()`.
pub trait QNetwork: Module + Clone + Send + core::fmt::Debug + 'static {
    /// State carried from step to step while acting (`()` for window networks).
    type State: Clone + Send;

    /// Q-values for every position of every window.
    fn forward(&self, obs: Tensor<3>) -> Tensor<3>;

    /// Q-values plus, for attention networks, per-layer attention weights `[B, heads, L, L]`.
    /// The default returns no weights.
    fn forward_with_attention(&self, obs: Tensor<3>) -> (Tensor<3>, Vec<Tensor<4>>) {
        (self.forward(obs), Vec::new())
    }

    /// The acting state at the start of an episode.
    fn initial_state(&self, device: &Device) -> Self::State;

    /// Acting: Q-values `[n_actions]` for the newest step of `history` (`[1, L, obs_dim]`, the
    /// episode's last `L ≤ k` observations, no padding), and the next state.
    fn act(&self, history: Tensor<3>, state: Self::State) -> (Tensor<1>, Self::State);

    /// Context length `k`.
    fn context_len(&self) -> usize;

    /// Number of actions.
    fn n_actions(&self) -> usize;
}

/// A serialisable description that builds a [`QNetwork`].
pub trait QNetworkConfig {
    /// The network it builds.
    type Network: QNetwork;
    /// Builds the network for `spec`, drawing parameters from `seed`, on `device`.
    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> Self::Network;
}
