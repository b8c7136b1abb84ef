//! The output head most networks share: `Linear(d_in, d) → ReLU → Linear(d, n_actions)`.

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use dtqn_model::init::{self, ParamRng};
use dtqn_model::torch::{StateDict, TorchError};

/// The reference's `ffn` head.
#[derive(Module, Debug)]
pub struct QHead {
    /// `d_in → d`.
    pub hidden: Linear,
    /// `d → n_actions`.
    pub out: Linear,
}

impl QHead {
    /// N(0, 0.02²) weights, zero biases.
    pub fn new(
        rng: &mut ParamRng,
        d_in: usize,
        d: usize,
        n_actions: usize,
        device: &Device,
    ) -> Self {
        Self {
            hidden: init::linear(rng, d_in, d, true, device),
            out: init::linear(rng, d, n_actions, true, device),
        }
    }

    /// `[.., d_in]` → `[.., n_actions]`.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.out.forward(relu(self.hidden.forward(x)))
    }

    /// Takes `{prefix}.0` and `{prefix}.2`.
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        Ok(Self {
            hidden: state.linear(&self.hidden, &format!("{prefix}.0"), device)?,
            out: state.linear(&self.out, &format!("{prefix}.2"), device)?,
        })
    }
}
