//! A single-layer LSTM with PyTorch's parameter layout (gates input, forget, cell, output).
//!
//! Callers run it step by step ([`Lstm::input_gates`] then [`Lstm::step`]), feeding each step
//! its own input: slicing one long embedded sequence per step would make every step's gradient
//! a zero-padded copy of the whole sequence.

use burn::module::{Module, Param};
use burn::tensor::activation::{sigmoid, tanh};
use burn::tensor::{Device, Tensor};
use dtqn_model::init::{INIT_STD, ParamRng, normal_tensor};
use dtqn_model::torch::{StateDict, TorchError};

/// `nn.LSTM(d_in, hidden)` with one layer, batch first.
#[derive(Module, Debug)]
pub struct Lstm {
    /// Input weights `[d_in, 4·hidden]` (PyTorch's `weight_ih_l0` transposed).
    pub weight_ih: Param<Tensor<2>>,
    /// Recurrent weights `[hidden, 4·hidden]`.
    pub weight_hh: Param<Tensor<2>>,
    /// Input bias `[4·hidden]`.
    pub bias_ih: Param<Tensor<1>>,
    /// Recurrent bias `[4·hidden]` (kept separate, as PyTorch counts it).
    pub bias_hh: Param<Tensor<1>>,
}

/// Hidden and cell state, `[B, hidden]` each.
#[derive(Clone, Debug)]
pub struct LstmCarry {
    /// Hidden state h.
    pub h: Tensor<2>,
    /// Cell state c.
    pub c: Tensor<2>,
}

impl LstmCarry {
    /// The zero state.
    pub fn zeros(batch: usize, hidden: usize, device: &Device) -> Self {
        Self {
            h: Tensor::zeros([batch, hidden], device),
            c: Tensor::zeros([batch, hidden], device),
        }
    }
}

impl Lstm {
    /// N(0, 0.02²) weights and zero biases, as the reference initialises them.
    pub fn new(rng: &mut ParamRng, d_in: usize, hidden: usize, device: &Device) -> Self {
        Self {
            weight_ih: Param::from_tensor(normal_tensor(rng, [d_in, 4 * hidden], INIT_STD, device)),
            weight_hh: Param::from_tensor(normal_tensor(
                rng,
                [hidden, 4 * hidden],
                INIT_STD,
                device,
            )),
            bias_ih: Param::from_tensor(Tensor::zeros([4 * hidden], device)),
            bias_hh: Param::from_tensor(Tensor::zeros([4 * hidden], device)),
        }
    }

    /// Hidden width.
    pub fn hidden(&self) -> usize {
        self.weight_hh.dims()[0]
    }

    /// `x · W_ih + b_ih + b_hh` for every position: `[B, L, d_in]` → `[B, L, 4·hidden]`.
    pub fn input_gates(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, l, d] = x.dims();
        let g4 = self.weight_ih.dims()[1];
        let bias = (self.bias_ih.val() + self.bias_hh.val()).reshape([1, g4]);
        (x.reshape([b * l, d]).matmul(self.weight_ih.val()) + bias).reshape([b, l, g4])
    }

    /// One step from the input gates `[B, 4·hidden]` of this position.
    pub fn step(&self, input_gates: Tensor<2>, carry: LstmCarry) -> LstmCarry {
        let h = self.hidden();
        let gates = input_gates + carry.h.matmul(self.weight_hh.val());
        let i = sigmoid(gates.clone().narrow(1, 0, h));
        let f = sigmoid(gates.clone().narrow(1, h, h));
        let g = tanh(gates.clone().narrow(1, 2 * h, h));
        let o = sigmoid(gates.narrow(1, 3 * h, h));
        let c = f * carry.c + i * g;
        LstmCarry { h: o * tanh(c.clone()), c }
    }

    /// Takes `weight_ih_l0`, `weight_hh_l0`, `bias_ih_l0`, `bias_hh_l0` under `prefix`.
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        let [d_in, g4] = self.weight_ih.dims();
        let h = g4 / 4;
        Ok(Self {
            weight_ih: Param::from_tensor(state.transposed(
                &format!("{prefix}.weight_ih_l0"),
                d_in,
                g4,
                device,
            )?),
            weight_hh: Param::from_tensor(state.transposed(
                &format!("{prefix}.weight_hh_l0"),
                h,
                g4,
                device,
            )?),
            bias_ih: Param::from_tensor(state.tensor1(
                &format!("{prefix}.bias_ih_l0"),
                g4,
                device,
            )?),
            bias_hh: Param::from_tensor(state.tensor1(
                &format!("{prefix}.bias_hh_l0"),
                g4,
                device,
            )?),
        })
    }
}
