//! Causal multi-head self-attention, loaded from PyTorch's packed in-projection.

use crate::init::{self, ParamRng};
use crate::torch::{StateDict, TorchError};
use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::softmax;
use burn::tensor::{Bool, Device, Tensor, TensorData};

/// `nn.MultiheadAttention(d, heads)` used as causal self-attention: q, k, v projections
/// (PyTorch packs them into one `in_proj`; here they are three `Linear(d, d)`, so that the
/// backward pass never slices a packed gradient), scaled dot-product with an additive −∞ causal
/// mask, and an output `Linear(d, d)`.
#[derive(Module, Debug)]
pub struct CausalSelfAttention {
    /// Query projection (rows 0..d of PyTorch's `in_proj`).
    pub q_proj: Linear,
    /// Key projection (rows d..2d).
    pub k_proj: Linear,
    /// Value projection (rows 2d..3d).
    pub v_proj: Linear,
    /// Output projection.
    pub out_proj: Linear,
    /// Number of heads.
    pub n_heads: usize,
}

/// `Linear(d, d)`s from a row-major `[d, 3d]` burn weight (PyTorch's packed `in_proj`,
/// transposed) and a `[3d]` bias: column block `i` is projection `i` (q, k, v).
fn split_packed(weight: &[f32], bias: &[f32], d: usize, device: &Device) -> [Linear; 3] {
    std::array::from_fn(|i| {
        let w: Vec<f32> = (0..d)
            .flat_map(|row| &weight[row * 3 * d + i * d..row * 3 * d + (i + 1) * d])
            .copied()
            .collect();
        Linear {
            weight: Param::from_tensor(Tensor::from_data(TensorData::new(w, [d, d]), device)),
            bias: Some(Param::from_tensor(Tensor::from_data(
                TensorData::new(bias[i * d..(i + 1) * d].to_vec(), [d]),
                device,
            ))),
        }
    })
}

impl CausalSelfAttention {
    /// Attention of width `d` with `n_heads` heads (`d % n_heads == 0`). The q/k/v weights are
    /// drawn as one packed `[d, 3d]` matrix, as the reference draws its `in_proj`.
    pub fn new(d: usize, n_heads: usize, rng: &mut ParamRng, device: &Device) -> Self {
        assert!(
            n_heads > 0 && d.is_multiple_of(n_heads),
            "d_model {d} is not divisible by {n_heads} heads"
        );
        let packed = init::normal(rng, d * 3 * d, init::INIT_STD);
        let [q_proj, k_proj, v_proj] = split_packed(&packed, &vec![0.0; 3 * d], d, device);
        Self { q_proj, k_proj, v_proj, out_proj: init::linear(rng, d, d, true, device), n_heads }
    }

    /// `[B, L, d]` → `[B, heads, L, d/heads]`.
    fn heads(&self, t: Tensor<3>) -> Tensor<4> {
        let [b, l, d] = t.dims();
        t.reshape([b, l, self.n_heads, d / self.n_heads]).swap_dims(1, 2)
    }

    /// The queries of `x`, already divided by √(d/heads).
    fn queries(&self, x: Tensor<3>) -> Tensor<4> {
        let dh = x.dims()[2] / self.n_heads;
        self.heads(self.q_proj.forward(x).div_scalar((dh as f32).sqrt()))
    }

    /// `[B, L, d]` → (`[B, L, d]`, weights `[B, heads, L, L]` if `with_weights`).
    pub fn forward(&self, x: Tensor<3>, with_weights: bool) -> (Tensor<3>, Option<Tensor<4>>) {
        let [b, l, d] = x.dims();
        let h = self.n_heads;
        let q = self.queries(x.clone());
        let k = self.heads(self.k_proj.forward(x.clone()));
        let v = self.heads(self.v_proj.forward(x));
        let scores = q.matmul(k.transpose());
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
        let q = self.queries(x.clone().slice([0..b, l - 1..l, 0..d]));
        let k = self.heads(self.k_proj.forward(x.clone()));
        let v = self.heads(self.v_proj.forward(x));
        let ctx = softmax(q.matmul(k.transpose()), 3).matmul(v).swap_dims(1, 2).reshape([b, 1, d]);
        self.out_proj.forward(ctx)
    }
}

impl CausalSelfAttention {
    /// Takes `nn.MultiheadAttention`'s packed `in_proj_weight/bias` and `out_proj` under `prefix`.
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        let d = self.out_proj.weight.dims()[0];
        let w = state.values(&format!("{prefix}.in_proj_weight"), &[3 * d, d])?;
        // PyTorch's [3d, d] (out, in) as burn's row-major [d, 3d] (in, out).
        let wt: Vec<f32> = (0..d)
            .flat_map(|i| (0..3 * d).map(move |o| (i, o)))
            .map(|(i, o)| w[o * d + i])
            .collect();
        let bias = state.values(&format!("{prefix}.in_proj_bias"), &[3 * d])?;
        let [q_proj, k_proj, v_proj] = split_packed(&wt, &bias, d, device);
        Ok(Self {
            q_proj,
            k_proj,
            v_proj,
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
