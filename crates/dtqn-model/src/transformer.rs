//! The DTQN transformer block (REFERENCE-BEHAVIOUR §2.3).

use crate::attention::CausalSelfAttention;
use crate::gate::Gate;
use crate::init::{self, ParamRng};
use crate::torch::{StateDict, TorchError};
use burn::module::Module;
use burn::nn::{Dropout, DropoutConfig, LayerNorm, LayerNormConfig, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Where the LayerNorms sit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LayerOrder {
    /// `x = LN(g(x, relu(sublayer(x))))` (the paper's default).
    #[default]
    PostNorm,
    /// GTrXL's identity-map reordering: `x = g(x, relu(sublayer(LN(x))))`.
    IdentityMap,
}

/// One block: causal self-attention and a `d → 4d → d` ReLU FFN, each followed by a ReLU on its
/// output before the combine step (easy to miss in the paper's figure).
#[derive(Module, Debug)]
pub struct TransformerLayer {
    /// Self-attention.
    pub attention: CausalSelfAttention,
    /// LayerNorm of the attention sublayer.
    pub norm1: LayerNorm,
    /// LayerNorm of the FFN sublayer.
    pub norm2: LayerNorm,
    /// FFN `d → 4d`.
    pub ffn1: Linear,
    /// FFN `4d → d`.
    pub ffn2: Linear,
    /// Dropout on the FFN output.
    pub dropout: Dropout,
    /// Pre- or post-LayerNorm.
    #[module(skip)]
    pub order: LayerOrder,
}

impl TransformerLayer {
    /// A block of width `d`.
    pub fn new(
        d: usize,
        n_heads: usize,
        dropout: f64,
        order: LayerOrder,
        rng: &mut ParamRng,
        device: &Device,
    ) -> Self {
        Self {
            attention: CausalSelfAttention::new(d, n_heads, rng, device),
            norm1: LayerNormConfig::new(d).init(device),
            norm2: LayerNormConfig::new(d).init(device),
            ffn1: init::linear(rng, d, 4 * d, true, device),
            ffn2: init::linear(rng, 4 * d, d, true, device),
            dropout: DropoutConfig::new(dropout).init(),
            order,
        }
    }

    fn ffn(&self, x: Tensor<3>) -> Tensor<3> {
        self.dropout.forward(self.ffn2.forward(relu(self.ffn1.forward(x))))
    }

    /// Applies the block with combine gates `g1` (attention) and `g2` (FFN).
    pub fn forward(
        &self,
        x: Tensor<3>,
        g1: &Gate,
        g2: &Gate,
        with_weights: bool,
    ) -> (Tensor<3>, Option<Tensor<4>>) {
        match self.order {
            LayerOrder::PostNorm => {
                let (a, w) = self.attention.forward(x.clone(), with_weights);
                let x = self.norm1.forward(g1.forward(x, relu(a)));
                let f = self.ffn(x.clone());
                (self.norm2.forward(g2.forward(x, relu(f))), w)
            }
            LayerOrder::IdentityMap => {
                let (a, w) = self.attention.forward(self.norm1.forward(x.clone()), with_weights);
                let x = g1.forward(x, relu(a));
                let f = self.ffn(self.norm2.forward(x.clone()));
                (g2.forward(x, relu(f)), w)
            }
        }
    }
}

impl TransformerLayer {
    /// The block's output at the last position only, `[B, 1, d]` (acting, last block).
    pub fn forward_last(&self, x: Tensor<3>, g1: &Gate, g2: &Gate) -> Tensor<3> {
        let [b, l, d] = x.dims();
        let last = x.clone().slice([0..b, l - 1..l, 0..d]);
        match self.order {
            LayerOrder::PostNorm => {
                let a = self.attention.forward_last(x);
                let x = self.norm1.forward(g1.forward(last, relu(a)));
                let f = self.ffn(x.clone());
                self.norm2.forward(g2.forward(x, relu(f)))
            }
            LayerOrder::IdentityMap => {
                let a = self.attention.forward_last(self.norm1.forward(x));
                let x = g1.forward(last, relu(a));
                let f = self.ffn(self.norm2.forward(x.clone()));
                g2.forward(x, relu(f))
            }
        }
    }
}

impl TransformerLayer {
    /// Takes the reference's `TransformerLayer` under `prefix` (`attention`, `layernorm1/2`,
    /// `ffn.0/2`); its gates are loaded by the network, which may share them.
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        Ok(Self {
            attention: self.attention.load_torch(state, &format!("{prefix}.attention"), device)?,
            norm1: state.layer_norm(self.norm1, &format!("{prefix}.layernorm1"), device)?,
            norm2: state.layer_norm(self.norm2, &format!("{prefix}.layernorm2"), device)?,
            ffn1: state.linear(&self.ffn1, &format!("{prefix}.ffn.0"), device)?,
            ffn2: state.linear(&self.ffn2, &format!("{prefix}.ffn.2"), device)?,
            dropout: self.dropout,
            order: self.order,
        })
    }
}
