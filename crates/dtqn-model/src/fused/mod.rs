//! A fused CPU implementation of the training update for burn-flex.
//!
//! burn's autodiff runs a DTQN update as a few hundred separate tensor operations; on one CPU
//! core the matrix products run near the core's peak, but the elementwise passes between them
//! (copies around the attention products, masks, softmax, LayerNorm, bias and ReLU, their
//! backward passes and zero-filled gradient buffers) cost as much again. This module computes
//! the same loss gradients with hand-written forward and backward passes over host buffers: the
//! products go through the `gemm` crate that burn-flex itself uses, the elementwise work is
//! fused into single loops, and the attention reads q, k and v in place. The resulting
//! gradients go back into burn as [`GradientsParams`], so burn's optimizer, the checkpoints and
//! every other device are untouched. The math is the autodiff path's; tests compare the two.

pub(crate) mod attn16;
pub mod host;
pub mod kernels;

pub(crate) mod dtqn;

use crate::qnetwork::QNetwork;
use crate::update::{LossPositions, ParamList, TdBatch, UpdateConfig, UpdateStats, td_gradients};
use burn::module::ParamId;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor};

/// Gradients computed outside burn's autodiff, already clipped, with the update's statistics.
pub struct FusedGradients {
    /// The (clipped) gradients, keyed by the policy's parameter ids, on the plain device.
    pub grads: GradientsParams,
    /// Loss, norm before clipping, Q and target statistics.
    pub stats: UpdateStats,
}

/// Whether `device` is burn-flex (with or without autodiff), where the fused paths run.
pub fn is_flex(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// A [`TdBatch`] on the host.
struct HostBatch {
    b: usize,
    l: usize,
    /// `[B, L, D]`.
    obs: Vec<f32>,
    /// `[B, L, D]`.
    next_obs: Vec<f32>,
    /// `[B, L]` from here on.
    actions: Vec<usize>,
    rewards: Vec<f32>,
    /// 1 where terminal or padding.
    dones: Vec<f32>,
    /// 1 for real positions.
    valid: Vec<f32>,
}

fn floats<const D: usize>(t: &Tensor<D>) -> Vec<f32> {
    t.to_data().try_into_vec::<f32>().expect("f32 tensor")
}

impl HostBatch {
    /// Reads `batch` back from its device.
    fn new(batch: &TdBatch) -> Self {
        let [b, l] = batch.rewards.dims();
        let actions = batch.actions.to_data().iter::<i64>().map(|a| a as usize).collect();
        Self {
            b,
            l,
            obs: floats(&batch.obs),
            next_obs: floats(&batch.next_obs),
            actions,
            rewards: floats(&batch.rewards),
            dones: floats(&batch.dones),
            valid: floats(&batch.valid),
        }
    }
}

/// The TD loss and its gradient with respect to the Q-values, from the three forwards' outputs
/// (`[B·L, A]` each): double-DQN targets, the selected positions, the mean squared error.
/// Returns `dQ` and the statistics (grad norm left at 0).
fn td_loss(
    q: &[f32],
    q_next_policy: &[f32],
    q_next_target: &[f32],
    batch: &HostBatch,
    n_actions: usize,
    config: &UpdateConfig,
) -> (Vec<f32>, UpdateStats) {
    let (b, l) = (batch.b, batch.l);
    let n = b * l;
    let mut dq = vec![0.0; n * n_actions];
    let selected = |row: usize| config.loss_positions == LossPositions::All || row % l == l - 1;
    let weight = |row: usize| if config.mask_padding { batch.valid[row] } else { 1.0 };
    let mut count = 0.0f32;
    let mut sq = 0.0f32;
    let (mut q_stats, mut y_stats) = (Stats::default(), Stats::default());
    let mut diffs = Vec::with_capacity(n);
    for row in (0..n).filter(|&r| selected(r)) {
        let next = &q_next_policy[row * n_actions..(row + 1) * n_actions];
        let best =
            next.iter().enumerate().fold(0, |best, (a, &v)| if v > next[best] { a } else { best });
        let value = q_next_target[row * n_actions + best];
        let y = batch.rewards[row] + (1.0 - batch.dones[row]) * (value * config.gamma);
        let a = batch.actions[row];
        assert!(a < n_actions, "action {a} out of range for {n_actions} actions");
        let qa = q[row * n_actions + a];
        q_stats.push(qa);
        y_stats.push(y);
        let w = weight(row);
        count += w;
        sq += w * (qa - y) * (qa - y);
        diffs.push((row, a, w * (qa - y)));
    }
    let denom = if config.mask_padding { count.max(1.0) } else { count };
    for (row, a, wd) in diffs {
        dq[row * n_actions + a] = 2.0 * wd / denom;
    }
    let stats = UpdateStats {
        td_error: f64::from(sq / denom),
        grad_norm: 0.0,
        q_max: q_stats.max,
        q_mean: q_stats.mean(),
        q_min: q_stats.min,
        target_max: y_stats.max,
        target_mean: y_stats.mean(),
        target_min: y_stats.min,
    };
    (dq, stats)
}

struct Stats {
    max: f64,
    min: f64,
    sum: f64,
    n: usize,
}

impl Default for Stats {
    fn default() -> Self {
        Self { max: f64::NEG_INFINITY, min: f64::INFINITY, sum: 0.0, n: 0 }
    }
}

impl Stats {
    fn push(&mut self, v: f32) {
        let v = f64::from(v);
        self.max = self.max.max(v);
        self.min = self.min.min(v);
        self.sum += v;
        self.n += 1;
    }

    fn mean(&self) -> f64 {
        self.sum / self.n.max(1) as f64
    }
}

/// A network's forward and backward passes on host buffers, for [`fused_td_gradients`].
pub trait HostNet {
    /// What the backward needs from a forward.
    type Cache;
    /// Q-values `[B·L, n_actions]` of windows `obs` (`[B, L, features]`; `valid` `[B, L]`
    /// marks real positions), keeping the backward's activations when `keep`.
    fn forward(
        &self,
        obs: &[f32],
        valid: &[f32],
        b: usize,
        l: usize,
        keep: bool,
    ) -> (kernels::Buf, Self::Cache);
    /// Parameter gradients for `dq`, the loss gradient of the cached forward's Q-values.
    fn backward(
        &self,
        cache: &Self::Cache,
        dq: &[f32],
        valid: &[f32],
        b: usize,
        l: usize,
    ) -> host::GradList;
    /// Number of actions.
    fn n_actions(&self) -> usize;
}

/// One fused update's clipped gradients: when `config.fused` is set and `batch` is on
/// burn-flex, builds the host policy and target with `host` (`None`: the network uses
/// something the fused passes do not implement), runs the policy and target forwards on the
/// next windows, the cached policy forward, the TD loss, the backward and the global-norm
/// clip. `None` makes the caller fall back to autodiff.
pub fn fused_td_gradients<H: HostNet>(
    batch: &TdBatch,
    config: &UpdateConfig,
    host: impl FnOnce() -> Option<(H, H)>,
) -> Option<FusedGradients> {
    let device = batch.obs.device();
    if !config.fused || !is_flex(&device) {
        return None;
    }
    let (p, t) = host()?;
    let hb = HostBatch::new(batch);
    let (b, l, valid) = (hb.b, hb.l, &hb.valid);
    let (q_next_policy, _) = p.forward(&hb.next_obs, valid, b, l, false);
    let (q_next_target, _) = t.forward(&hb.next_obs, valid, b, l, false);
    let (q, cache) = p.forward(&hb.obs, valid, b, l, true);
    let (dq, mut stats) = td_loss(&q, &q_next_policy, &q_next_target, &hb, p.n_actions(), config);
    let mut grads = p.backward(&cache, &dq, valid, b, l);
    stats.grad_norm = grads.clip(config.max_grad_norm);
    Some(FusedGradients { grads: grads.into_params(&device.inner()), stats })
}

/// The fused update's gradients for a DTQN `policy` against `target` (residual combine, no
/// dropout; see [`fused_td_gradients`]).
pub fn dtqn_td_gradients(
    policy: &crate::Dtqn,
    target: &crate::Dtqn,
    batch: &TdBatch,
    config: &UpdateConfig,
) -> Option<FusedGradients> {
    fused_td_gradients(batch, config, || {
        Some((dtqn::HostDtqn::new(policy)?, dtqn::HostDtqn::new(target)?))
    })
}

/// How far a network's fused gradients are from burn's autodiff on one batch.
#[derive(Clone, Debug)]
pub struct Agreement {
    /// Largest `|fused − autodiff|` of any gradient entry, relative to the largest magnitude of
    /// that parameter's autodiff gradient.
    pub worst_gradient: f64,
    /// Largest relative difference of the loss, the gradient norm and the Q and target
    /// statistics.
    pub worst_statistic: f64,
    /// Parameters compared.
    pub compared: usize,
}

/// Compares `policy`'s fused gradients with autodiff's on `batch` (for tests); `None` when the
/// network has no fused path for this batch.
pub fn agreement<N: QNetwork>(
    policy: &N,
    target: &N,
    batch: &TdBatch,
    config: &UpdateConfig,
) -> Option<Agreement> {
    let fast = policy.fused_td_gradients(
        target,
        batch,
        &UpdateConfig { fused: true, ..config.clone() },
    )?;
    let (slow, s) =
        td_gradients(policy, target, batch, &UpdateConfig { fused: false, ..config.clone() });
    let f = fast.stats;
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(1e-2);
    let worst_statistic = [
        rel(s.td_error, f.td_error),
        rel(s.grad_norm, f.grad_norm),
        rel(s.q_max, f.q_max),
        rel(s.q_mean, f.q_mean),
        rel(s.q_min, f.q_min),
        rel(s.target_max, f.target_max),
        rel(s.target_mean, f.target_mean),
        rel(s.target_min, f.target_min),
    ]
    .into_iter()
    .fold(0.0, f64::max);
    let values = |g: &GradientsParams, id: ParamId, rank: usize| -> Option<Vec<f32>> {
        let data = match rank {
            1 => g.get::<1>(id)?.into_data(),
            2 => g.get::<2>(id)?.into_data(),
            3 => g.get::<3>(id)?.into_data(),
            _ => g.get::<4>(id)?.into_data(),
        };
        Some(data.try_to_vec::<f32>().expect("f32 gradient"))
    };
    let mut ids = ParamList(Vec::new());
    policy.visit(&mut ids);
    let (mut worst_gradient, mut compared) = (0.0f64, 0);
    for (id, rank) in ids.0 {
        match (values(&slow, id, rank), values(&fast.grads, id, rank)) {
            (Some(a), Some(b)) => {
                let scale = a.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
                let diff = a.iter().zip(&b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
                worst_gradient = worst_gradient.max(f64::from(diff / scale));
                compared += 1;
            }
            (None, None) => {}
            // A gradient one side has and the other lacks counts as a total mismatch.
            _ => worst_gradient = f64::INFINITY,
        }
    }
    Some(Agreement { worst_gradient, worst_statistic, compared })
}

/// [`agreement`] for a network built from `cfg` that first takes three autodiff steps (so no
/// parameter sits at its initial value) against a differently seeded target, compared on a
/// fresh padded batch of `b` windows (for tests).
pub fn warmed_agreement<C: crate::QNetworkConfig>(
    cfg: &C,
    spec: &crate::InputSpec,
    config: &UpdateConfig,
    b: usize,
) -> Option<Agreement> {
    use burn::optim::AdamConfig;
    let device = Device::flex();
    let mut policy = cfg.init(spec, 1, &device.clone().autodiff());
    let target = cfg.init(spec, 2, &device);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let warm = UpdateConfig { fused: false, lr: 3e-3, ..config.clone() };
    for s in 0..3 {
        let batch = TdBatch::random_padded(spec, b, 100 + s, &device);
        policy = crate::update::td_update(policy, &target, &mut optim, &batch, &warm).0;
    }
    agreement(&policy, &target, &TdBatch::random_padded(spec, b, 7, &device), config)
}
