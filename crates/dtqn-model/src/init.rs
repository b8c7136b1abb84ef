//! Parameter initialisation as the reference does it, drawn from our own seeded generator.
//!
//! The reference initialises every `Linear` and `Embedding` weight from N(0, 0.02²), sets biases
//! to 0, LayerNorms to (1, 0), and learned positions to 0. Drawing the numbers on the host from a
//! ChaCha stream (rather than with the backend's generator) makes the initial network identical
//! on every backend and independent of burn's lazy initialisation order.

use burn::module::Param;
use burn::nn::{Embedding, Linear};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand::SeedableRng;

/// The generator parameters are drawn from.
pub type ParamRng = rand_chacha::ChaCha8Rng;

/// A generator for parameter draws from `seed`.
pub fn param_rng(seed: u64) -> ParamRng {
    ParamRng::seed_from_u64(seed)
}

/// The reference's weight standard deviation.
pub const INIT_STD: f64 = 0.02;

/// `n` draws from N(0, std²) (Box–Muller on the ChaCha stream).
pub fn normal(rng: &mut ParamRng, n: usize, std: f64) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
        let u2: f64 = rng.random();
        let r = (-2.0 * u1.ln()).sqrt() * std;
        let theta = std::f64::consts::TAU * u2;
        out.push((r * theta.cos()) as f32);
        out.push((r * theta.sin()) as f32);
    }
    out.truncate(n);
    out
}

/// A `[rows, cols]` float tensor from N(0, std²).
pub fn normal_tensor(
    rng: &mut ParamRng,
    shape: [usize; 2],
    std: f64,
    device: &Device,
) -> Tensor<2> {
    Tensor::from_data(TensorData::new(normal(rng, shape[0] * shape[1], std), shape), device)
}

/// A `Linear(d_in → d_out)` with N(0, 0.02²) weights and a zero bias (burn stores the weight
/// as `[d_in, d_out]`, the transpose of PyTorch's).
pub fn linear(
    rng: &mut ParamRng,
    d_in: usize,
    d_out: usize,
    bias: bool,
    device: &Device,
) -> Linear {
    Linear {
        weight: Param::from_tensor(normal_tensor(rng, [d_in, d_out], INIT_STD, device)),
        bias: bias.then(|| Param::from_tensor(Tensor::zeros([d_out], device))),
    }
}

/// An `Embedding(vocab, dim)` with N(0, 0.02²) weights.
pub fn embedding(rng: &mut ParamRng, vocab: usize, dim: usize, device: &Device) -> Embedding {
    Embedding { weight: Param::from_tensor(normal_tensor(rng, [vocab, dim], INIT_STD, device)) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_draws_have_the_requested_spread() {
        let v = normal(&mut param_rng(1), 20_000, 0.02);
        let mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|&x| (f64::from(x) - mean).powi(2)).sum::<f64>() / v.len() as f64;
        assert!(mean.abs() < 1e-3, "{mean}");
        assert!((var.sqrt() - 0.02).abs() < 5e-4, "{}", var.sqrt());
        assert_eq!(normal(&mut param_rng(1), 5, 1.0), normal(&mut param_rng(1), 5, 1.0));
    }
}
