//! The combine step of a transformer block (REFERENCE-BEHAVIOUR §2.4).

use crate::init::{self, ParamRng};
use crate::torch::{StateDict, TorchError};
use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::{sigmoid, tanh};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// How a sublayer's output is combined with its input.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GateKind {
    /// `x + y` (the paper's default).
    #[default]
    Residual,
    /// GTrXL's GRU-type gate.
    Gru,
}

/// GTrXL's GRU-type gate, with `x` the skip stream and `y` the sublayer output:
/// `r = σ(W_r y + U_r x)`, `z = σ(W_z y + U_z x + b_z)`, `h = tanh(W_g y + U_g (r ⊙ x))`,
/// `out = (1 − z) ⊙ x + z ⊙ h`. Only `W_z` has a bias.
#[derive(Module, Debug)]
pub struct GruGate {
    /// `W_r` (reset gate, on the sublayer output).
    pub w_r: Linear,
    /// `U_r` (reset gate, on the skip stream).
    pub u_r: Linear,
    /// `W_z` with the bias `b_z` (update gate, on the sublayer output).
    pub w_z: Linear,
    /// `U_z` (update gate, on the skip stream).
    pub u_z: Linear,
    /// `W_g` (candidate, on the sublayer output).
    pub w_g: Linear,
    /// `U_g` (candidate, on the reset skip stream `r ⊙ x`).
    pub u_g: Linear,
}

impl GruGate {
    /// A gate of width `d`; `bias` initialises `b_z` (the reference's init leaves it at 0).
    pub fn new(d: usize, bias: f32, rng: &mut ParamRng, device: &Device) -> Self {
        let mut w_z = init::linear(rng, d, d, true, device);
        if bias != 0.0 {
            w_z.bias = Some(burn::module::Param::from_tensor(Tensor::full([d], bias, device)));
        }
        Self {
            w_r: init::linear(rng, d, d, false, device),
            u_r: init::linear(rng, d, d, false, device),
            w_z,
            u_z: init::linear(rng, d, d, false, device),
            w_g: init::linear(rng, d, d, false, device),
            u_g: init::linear(rng, d, d, false, device),
        }
    }

    /// Combines skip stream `x` with sublayer output `y`.
    pub fn forward(&self, x: Tensor<3>, y: Tensor<3>) -> Tensor<3> {
        let r = sigmoid(self.w_r.forward(y.clone()) + self.u_r.forward(x.clone()));
        let z = sigmoid(self.w_z.forward(y.clone()) + self.u_z.forward(x.clone()));
        let h = tanh(self.w_g.forward(y) + self.u_g.forward(r * x.clone()));
        let one_minus_z = z.clone().neg().add_scalar(1.0);
        one_minus_z * x + z * h
    }
}

/// A combine step: residual when `gru` is `None`.
#[derive(Module, Debug)]
pub struct Gate {
    /// The GRU-type gate, or `None` for `x + y`.
    pub gru: Option<GruGate>,
}

impl Gate {
    /// The residual combine `x + y`.
    pub fn residual() -> Self {
        Self { gru: None }
    }

    /// Combines skip stream `x` with sublayer output `y`.
    pub fn forward(&self, x: Tensor<3>, y: Tensor<3>) -> Tensor<3> {
        match &self.gru {
            None => x + y,
            Some(g) => g.forward(x, y),
        }
    }
}

impl Gate {
    /// Takes the reference's `GRUGate` under `prefix` (`w_r`, `u_r`, `w_z` with bias, …);
    /// a residual combine has nothing to load.
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        let Some(g) = self.gru else { return Ok(self) };
        let l = |lin: &Linear, name: &str| state.linear(lin, &format!("{prefix}.{name}"), device);
        Ok(Self {
            gru: Some(GruGate {
                w_r: l(&g.w_r, "w_r")?,
                u_r: l(&g.u_r, "u_r")?,
                w_z: l(&g.w_z, "w_z")?,
                u_z: l(&g.u_z, "u_z")?,
                w_g: l(&g.w_g, "w_g")?,
                u_g: l(&g.u_g, "u_g")?,
            }),
        })
    }
}
