//! Causal multi-head self-attention with PyTorch's packed in-projection.

use crate::init::{self, ParamRng};
use crate::torch::{StateDict, TorchError};
use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::activation::softmax;
use burn::tensor::{Bool, Device, Tensor};

/// `nn.MultiheadAttention(d, heads)` used as causal self-attention: one packed `Linear(d, 3d)`
/// for q, k, v (PyTorch's `in_proj`), scaled dot-product with an additive −∞ causal mask,
/// and an output `Linear(d, d)`.
#[derive(Module, Debug)]
pub struct CausalSelfAttention {
    /// Packed q/k/v projection `[d, 3d]` (q columns first).
    pub in_proj: Linear,
    /// Output projection.
    pub out_proj: Linear,
    /// Number of heads.
    pub n_heads: usize,
}

impl CausalSelfAttention {
    /// Attention of width `d` with `n_heads` heads (`d % n_heads == 0`).
    pub fn new(d: usize, n_heads: usize, rng: &mut ParamRng, device: &Device) -> Self {
        assert!(
            n_heads > 0 && d.is_multiple_of(n_heads),
            "d_model {d} is not divisible by {n_heads} heads"
        );
        Self {
            in_proj: init::linear(rng, d, 3 * d, true, device),
            out_proj: init::linear(rng, d, d, true, device),
            n_heads,
        }
    }

    /// `[B, L, d]` → (`[B, L, d]`, weights `[B, heads, L, L]` if `with_weights`).
    pub fn forward(&self, x: Tensor<3>, with_weights: bool) -> (Tensor<3>, Option<Tensor<4>>) {
        let [b, l, d] = x.dims();
        let h = self.n_heads;
        let dh = d / h;
        let qkv = self.in_proj.forward(x);
        let split =
            |i: usize| qkv.clone().narrow(2, i * d, d).reshape([b, l, h, dh]).swap_dims(1, 2);
        let (q, k, v) = (split(0), split(1), split(2));
        let scores = q.matmul(k.transpose()).div_scalar((dh as f32).sqrt());
        let mask: Tensor<2, Bool> = Tensor::tril_mask([l, l], 0, &scores.device());
        let scores =
            scores.mask_fill(mask.reshape([1, 1, l, l]).expand([b, h, l, l]), f32::NEG_INFINITY);
        let weights = softmax(scores, 3);
        let ctx = weights.clone().matmul(v).swap_dims(1, 2).reshape([b, l, d]);
        (self.out_proj.forward(ctx), with_weights.then_some(weights))
    }
}

impl CausalSelfAttention {
    /// The output at the last position only, `[B, 1, d]`: the newest query attends to every
    /// position (causality leaves it all of them). What acting needs from the last block.
    pub fn forward_last(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, l, d] = x.dims();
        let h = self.n_heads;
        let dh = d / h;
        let qkv = self.in_proj.forward(x);
        let q = qkv.clone().slice([0..b, l - 1..l, 0..d]).reshape([b, 1, h, dh]).swap_dims(1, 2);
        let split =
            |i: usize| qkv.clone().narrow(2, i * d, d).reshape([b, l, h, dh]).swap_dims(1, 2);
        let (k, v) = (split(1), split(2));
        let scores = q.matmul(k.transpose()).div_scalar((dh as f32).sqrt());
        let ctx = softmax(scores, 3).matmul(v).swap_dims(1, 2).reshape([b, 1, d]);
        self.out_proj.forward(ctx)
    }
}

impl CausalSelfAttention {
    /// Takes `nn.MultiheadAttention`'s `in_proj_weight/bias` and `out_proj` under `prefix`.
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        let w = format!("{prefix}.in_proj_weight");
        let b = format!("{prefix}.in_proj_bias");
        Ok(Self {
            in_proj: state.linear_named(&self.in_proj, &w, Some(&b), device)?,
            out_proj: state.linear(&self.out_proj, &format!("{prefix}.out_proj"), device)?,
            n_heads: self.n_heads,
        })
    }
}

/// Head-averaged attention weights per layer: each `[B, heads, L, L]` → `[B, L, L]` (row =
/// query position), as the reference stores them for plots.
pub fn head_mean(weights: &[Tensor<4>]) -> Vec<Tensor<3>> {
    weights.iter().map(|w| w.clone().mean_dim(1).squeeze_dim(1)).collect()
}
