//! DQN: no memory, Q-values from the current observation alone.

use crate::head::QHead;
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use dtqn_model::embedding::ObservationEmbedding;
use dtqn_model::init::param_rng;
use dtqn_model::torch::{FromTorch, StateDict, TorchError};
use dtqn_model::{InputSpec, QNetwork, QNetworkConfig};
use serde::{Deserialize, Serialize};

/// DQN sizes (the reference's `--inembed` and `--obsembed`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DqnConfig {
    /// Embedding width.
    pub d_model: usize,
    /// Embedding width per discrete feature.
    pub obs_embed_per_dim: usize,
}

/// `embed(o_t) → Linear-ReLU-Linear`, applied to every position independently. Trained on
/// single transitions (context length 1); works on one-feature observations too (the
/// reference's squeeze crashes there).
#[derive(Module, Debug)]
pub struct Dqn {
    /// Observation embedding.
    pub embedding: ObservationEmbedding,
    /// Output head.
    pub head: QHead,
    /// Context length (1 when trained as the reference trains it).
    #[module(skip)]
    pub context_len: usize,
    /// Number of actions.
    #[module(skip)]
    pub n_actions: usize,
}

impl QNetworkConfig for DqnConfig {
    type Network = Dqn;

    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> Dqn {
        let rng = &mut param_rng(seed);
        let d = self.d_model;
        Dqn {
            embedding: ObservationEmbedding::new(spec, self.obs_embed_per_dim, d, rng, device),
            head: QHead::new(rng, d, d, spec.n_actions, device),
            context_len: spec.context_len,
            n_actions: spec.n_actions,
        }
    }
}

impl QNetwork for Dqn {
    type State = ();

    fn forward(&self, obs: Tensor<3>) -> Tensor<3> {
        self.head.forward(self.embedding.forward(obs))
    }

    fn initial_state(&self, _device: &Device) {}

    fn act(&self, history: Tensor<3>, _state: ()) -> (Tensor<1>, ()) {
        let [_, l, d] = history.dims();
        let last = history.slice([0..1, l - 1..l, 0..d]);
        (self.forward(last).reshape([self.n_actions]), ())
    }

    fn context_len(&self) -> usize {
        self.context_len
    }

    fn n_actions(&self) -> usize {
        self.n_actions
    }
}

impl FromTorch for Dqn {
    /// Names as in the reference's `DQN` (`obs_embed`, `ffn.0/2`).
    fn load_torch(self, state: &StateDict, device: &Device) -> Result<Self, TorchError> {
        Ok(Self {
            embedding: self.embedding.load_torch(state, "obs_embed", device)?,
            head: self.head.load_torch(state, "ffn", device)?,
            ..self
        })
    }
}
