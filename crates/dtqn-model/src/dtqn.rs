//! The Deep Transformer Q-Network (REFERENCE-BEHAVIOUR §2).

use crate::embedding::ObservationEmbedding;
use crate::gate::{Gate, GateKind, GruGate};
use crate::init::{self, param_rng};
use crate::position::{PositionEncoding, PositionKind};
use crate::qnetwork::{InputSpec, QNetwork, QNetworkConfig};
use crate::torch::{FromTorch, StateDict, TorchError};
use crate::transformer::{LayerOrder, TransformerLayer};
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Whether the GRU gates are shared by all layers (the reference) or owned by each layer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GateSharing {
    /// One attention gate and one FFN gate used by every layer, `b_z = 0` (what the reference
    /// code ends up with: its init resets the intended −2 bias).
    #[default]
    SharedReference,
    /// GTrXL's form: a gate pair per layer, `b_z = −2`.
    PerLayerGtrxl,
}

/// The DTQN hyperparameters; defaults are the paper's (d_model is 128 for Gridverse and
/// Memory Cards, 64 for the others).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DtqnConfig {
    /// Token width (`--inembed`).
    pub d_model: usize,
    /// Attention heads.
    pub n_heads: usize,
    /// Transformer blocks.
    pub n_layers: usize,
    /// Embedding width per discrete observation feature (`--obsembed`).
    pub obs_embed_per_dim: usize,
    /// Dropout probability (embedding sum, FFN output).
    pub dropout: f64,
    /// Combine step.
    pub gate: GateKind,
    /// GRU gate sharing (only used with `gate = "gru"`).
    pub gate_sharing: GateSharing,
    /// LayerNorm placement.
    pub layer_order: LayerOrder,
    /// Positional encoding.
    pub position: PositionKind,
}

impl Default for DtqnConfig {
    fn default() -> Self {
        Self {
            d_model: 128,
            n_heads: 8,
            n_layers: 2,
            obs_embed_per_dim: 8,
            dropout: 0.0,
            gate: GateKind::Residual,
            gate_sharing: GateSharing::SharedReference,
            layer_order: LayerOrder::PostNorm,
            position: PositionKind::Learned,
        }
    }
}

/// A pair of combine gates (attention, FFN).
#[derive(Module, Debug)]
pub struct GatePair {
    /// Gate after attention.
    pub attention: Gate,
    /// Gate after the FFN.
    pub ffn: Gate,
}

/// The DTQN network: embed → + positions → blocks → LayerNorm → `Linear-ReLU-Linear` head,
/// with Q-values at every position.
#[derive(Module, Debug)]
pub struct Dtqn {
    /// Observation embedding.
    pub embedding: ObservationEmbedding,
    /// Positional encoding.
    pub position: PositionEncoding,
    /// Dropout on the embedded tokens.
    pub dropout: Dropout,
    /// Transformer blocks.
    pub layers: Vec<TransformerLayer>,
    /// One pair shared by all layers, or one per layer.
    pub gates: Vec<GatePair>,
    /// Final LayerNorm.
    pub norm: LayerNorm,
    /// Head hidden layer `d → d`.
    pub head1: Linear,
    /// Head output `d → n_actions`.
    pub head2: Linear,
    /// Context length `k`.
    #[module(skip)]
    pub context_len: usize,
    /// Number of actions.
    #[module(skip)]
    pub n_actions: usize,
}

impl DtqnConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<(), String> {
        if self.d_model == 0
            || self.n_heads == 0
            || self.n_layers == 0
            || self.obs_embed_per_dim == 0
        {
            return Err(
                "d_model, n_heads, n_layers and obs_embed_per_dim must be at least 1".into()
            );
        }
        if !self.d_model.is_multiple_of(self.n_heads) {
            return Err(format!(
                "d_model {} is not divisible by n_heads {}",
                self.d_model, self.n_heads
            ));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(format!("dropout {} is not in [0, 1)", self.dropout));
        }
        Ok(())
    }
}

impl QNetworkConfig for DtqnConfig {
    type Network = Dtqn;

    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> Dtqn {
        let d = self.d_model;
        let rng = &mut param_rng(seed);
        let embedding = ObservationEmbedding::new(spec, self.obs_embed_per_dim, d, rng, device);
        let position = PositionEncoding::new(self.position, spec.context_len, d, device);
        let layers = (0..self.n_layers)
            .map(|_| {
                TransformerLayer::new(d, self.n_heads, self.dropout, self.layer_order, rng, device)
            })
            .collect();
        let mut gate = |bias: f32| match self.gate {
            GateKind::Residual => Gate::residual(),
            GateKind::Gru => Gate { gru: Some(GruGate::new(d, bias, rng, device)) },
        };
        let gates = match (self.gate, self.gate_sharing) {
            (GateKind::Gru, GateSharing::PerLayerGtrxl) => (0..self.n_layers)
                .map(|_| GatePair { attention: gate(-2.0), ffn: gate(-2.0) })
                .collect(),
            _ => vec![GatePair { attention: gate(0.0), ffn: gate(0.0) }],
        };
        Dtqn {
            embedding,
            position,
            dropout: DropoutConfig::new(self.dropout).init(),
            layers,
            gates,
            norm: LayerNormConfig::new(d).init(device),
            head1: init::linear(rng, d, d, true, device),
            head2: init::linear(rng, d, spec.n_actions, true, device),
            context_len: spec.context_len,
            n_actions: spec.n_actions,
        }
    }
}

impl Dtqn {
    fn run(&self, obs: Tensor<3>, with_weights: bool) -> (Tensor<3>, Vec<Tensor<4>>) {
        let [_, l, _] = obs.dims();
        assert!(
            l <= self.context_len,
            "history of {l} exceeds the context length {}",
            self.context_len
        );
        let mut x = self.dropout.forward(self.position.forward(self.embedding.forward(obs)));
        let mut weights = Vec::new();
        for (i, layer) in self.layers.iter().enumerate() {
            let g = &self.gates[i.min(self.gates.len() - 1)];
            let (y, w) = layer.forward(x, &g.attention, &g.ffn, with_weights);
            x = y;
            weights.extend(w);
        }
        let q = self.head2.forward(relu(self.head1.forward(self.norm.forward(x))));
        (q, weights)
    }
}

impl QNetwork for Dtqn {
    type State = ();

    fn forward(&self, obs: Tensor<3>) -> Tensor<3> {
        self.run(obs, false).0
    }

    fn forward_with_attention(&self, obs: Tensor<3>) -> (Tensor<3>, Vec<Tensor<4>>) {
        self.run(obs, true)
    }

    fn initial_state(&self, _device: &Device) -> Self::State {}

    /// Computes only what the newest position needs: every block but the last runs on all
    /// positions (their outputs are the last block's keys and values), the last block, the
    /// LayerNorm and the head on the newest position alone.
    fn act(&self, history: Tensor<3>, _state: ()) -> (Tensor<1>, ()) {
        let [_, l, _] = history.dims();
        assert!(l <= self.context_len, "history of {l} exceeds the context length");
        let mut x = self.dropout.forward(self.position.forward(self.embedding.forward(history)));
        let n = self.layers.len();
        for (i, layer) in self.layers.iter().enumerate() {
            let g = &self.gates[i.min(self.gates.len() - 1)];
            x = if i + 1 == n {
                layer.forward_last(x, &g.attention, &g.ffn)
            } else {
                layer.forward(x, &g.attention, &g.ffn, false).0
            };
        }
        let q = self.head2.forward(relu(self.head1.forward(self.norm.forward(x))));
        (q.reshape([self.n_actions]), ())
    }

    fn context_len(&self) -> usize {
        self.context_len
    }

    fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// Every parameter plus the reference's non-trainable tensors: a `k × k` causal mask per
    /// block, and the zero table for `pos = none`.
    fn reference_param_count(&self) -> usize {
        let (k, d) = (self.context_len, self.head1.weight.dims()[0]);
        let zero_table = if self.position.table.is_none() { k * d } else { 0 };
        self.num_params() + self.layers.len() * k * k + zero_table
    }

    /// The sinusoidal table is fixed.
    fn trainable_param_count(&self) -> usize {
        self.num_params() - self.position.fixed_len()
    }
}

impl FromTorch for Dtqn {
    /// Names as in the reference's `DTQN` module (`obs_embedding`, `position_embedding`,
    /// `transformer_layers.{i}`, `layernorm`, `ffn.0/2`). Shared GRU gates come from layer 0.
    fn load_torch(self, state: &StateDict, device: &Device) -> Result<Self, TorchError> {
        let mut layers = Vec::with_capacity(self.layers.len());
        for (i, layer) in self.layers.into_iter().enumerate() {
            layers.push(layer.load_torch(state, &format!("transformer_layers.{i}"), device)?);
        }
        let mut gates = Vec::with_capacity(self.gates.len());
        for (i, g) in self.gates.into_iter().enumerate() {
            let p = format!("transformer_layers.{i}");
            gates.push(GatePair {
                attention: g.attention.load_torch(state, &format!("{p}.attn_gate"), device)?,
                ffn: g.ffn.load_torch(state, &format!("{p}.mlp_gate"), device)?,
            });
        }
        Ok(Self {
            embedding: self.embedding.load_torch(state, "obs_embedding", device)?,
            position: self.position.load_torch(state, "position_embedding", device)?,
            dropout: self.dropout,
            layers,
            gates,
            norm: state.layer_norm(self.norm, "layernorm", device)?,
            head1: state.linear(&self.head1, "ffn.0", device)?,
            head2: state.linear(&self.head2, "ffn.2", device)?,
            context_len: self.context_len,
            n_actions: self.n_actions,
        })
    }
}
