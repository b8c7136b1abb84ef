//! ATTN: one causal attention + FFN block without LayerNorm, and a linear head.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use dtqn_model::attention::CausalSelfAttention;
use dtqn_model::embedding::ObservationEmbedding;
use dtqn_model::init::{self, param_rng};
use dtqn_model::position::{PositionEncoding, PositionKind};
use dtqn_model::torch::{FromTorch, StateDict, TorchError};
use dtqn_model::{InputSpec, QNetwork, QNetworkConfig};
use serde::{Deserialize, Serialize};

/// ATTN sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AttnConfig {
    /// Token width.
    pub d_model: usize,
    /// Attention heads.
    pub n_heads: usize,
    /// Embedding width per discrete feature.
    pub obs_embed_per_dim: usize,
    /// Positional encoding (learned through the reference's command line).
    pub position: PositionKind,
}

/// `x = embed + pos; x = x + relu(MHA(x)); x = x + relu(FFN(x)); Linear(d, A)`.
#[derive(Module, Debug)]
pub struct Attn {
    /// Observation embedding.
    pub embedding: ObservationEmbedding,
    /// Positional encoding.
    pub position: PositionEncoding,
    /// Causal self-attention.
    pub attention: CausalSelfAttention,
    /// FFN `d → 4d`.
    pub ffn1: Linear,
    /// FFN `4d → d`.
    pub ffn2: Linear,
    /// Linear head `d → n_actions`.
    pub to_actions: Linear,
    /// Context length.
    #[module(skip)]
    pub context_len: usize,
    /// Number of actions.
    #[module(skip)]
    pub n_actions: usize,
}

impl QNetworkConfig for AttnConfig {
    type Network = Attn;

    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> Attn {
        let rng = &mut param_rng(seed);
        let d = self.d_model;
        Attn {
            embedding: ObservationEmbedding::new(spec, self.obs_embed_per_dim, d, rng, device),
            position: PositionEncoding::new(self.position, spec.context_len, d, device),
            attention: CausalSelfAttention::new(d, self.n_heads, rng, device),
            ffn1: init::linear(rng, d, 4 * d, true, device),
            ffn2: init::linear(rng, 4 * d, d, true, device),
            to_actions: init::linear(rng, d, spec.n_actions, true, device),
            context_len: spec.context_len,
            n_actions: spec.n_actions,
        }
    }
}

impl Attn {
    fn run(&self, obs: Tensor<3>, with_weights: bool) -> (Tensor<3>, Vec<Tensor<4>>) {
        let [_, l, _] = obs.dims();
        assert!(l <= self.context_len, "history of {l} exceeds the context length");
        let x = self.position.forward(self.embedding.forward(obs));
        let (a, w) = self.attention.forward(x.clone(), with_weights);
        let x = x + relu(a);
        let x = x.clone() + relu(self.ffn2.forward(relu(self.ffn1.forward(x))));
        (self.to_actions.forward(x), w.into_iter().collect())
    }
}

impl QNetwork for Attn {
    type State = ();

    fn forward(&self, obs: Tensor<3>) -> Tensor<3> {
        self.run(obs, false).0
    }

    fn forward_with_attention(&self, obs: Tensor<3>) -> (Tensor<3>, Vec<Tensor<4>>) {
        self.run(obs, true)
    }

    fn initial_state(&self, _device: &Device) {}

    fn act(&self, history: Tensor<3>, _state: ()) -> (Tensor<1>, ()) {
        let [_, l, _] = history.dims();
        let q = self.forward(history);
        (q.slice([0..1, l - 1..l]).reshape([self.n_actions]), ())
    }

    fn context_len(&self) -> usize {
        self.context_len
    }

    fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The reference's mask and fixed tables are buffers, not parameters: not counted.
    fn reference_param_count(&self) -> usize {
        self.num_params() - self.position.fixed_len()
    }

    fn trainable_param_count(&self) -> usize {
        self.num_params() - self.position.fixed_len()
    }
}

impl FromTorch for Attn {
    /// Names as in the reference's `AttentionNetwork`.
    fn load_torch(self, state: &StateDict, device: &Device) -> Result<Self, TorchError> {
        let position = if state.contains("position_embedding") {
            self.position.load_torch(state, "position_embedding", device)?
        } else {
            self.position
        };
        Ok(Self {
            embedding: self.embedding.load_torch(state, "obs_embedding", device)?,
            position,
            attention: self.attention.load_torch(state, "attention", device)?,
            ffn1: state.linear(&self.ffn1, "ffn.0", device)?,
            ffn2: state.linear(&self.ffn2, "ffn.2", device)?,
            to_actions: state.linear(&self.to_actions, "to_actions", device)?,
            ..self
        })
    }
}
