//! The fused CPU training update: the TD-loss gradients of DTQN, ATTN and the LSTM baselines
//! (DRQN, ADRQN, DARQN) on burn-flex, computed by hand-written forward and backward passes over
//! host buffers instead of burn's autodiff.
//!
//! burn's autodiff runs a DTQN update as a few hundred separate tensor operations; on one CPU
//! core the matrix products run near the core's peak, but the elementwise passes between them
//! (copies around the attention products, masks, softmax, LayerNorm, bias and ReLU, their
//! backward passes and zero-filled gradient buffers) cost as much again. This crate computes the
//! same loss gradients with the products through the `gemm` crate that burn-flex itself uses,
//! the elementwise work fused into single loops, and the attention reading q, k and v in place.
//! The gradients go back into burn as [`GradientsParams`], so burn's optimizer, the checkpoints
//! and every other device are untouched. The math is `dtqn_model::update::td_gradients`'s; the
//! tests compare the two on every variant that has a fused form.
//!
//! The seam: [`FusedUpdate`] is implemented for every network of the catalogue (an `Err` with
//! the reason for those without a fused form); the trainer asks [`FusedUpdate::fused_support`]
//! once when a run starts, says which path runs, and then hands each batch to
//! [`FusedUpdate::fused_td_gradients`] as the replay buffer assembled it ([`HostBatch`]: host
//! slices, no tensors in between). Nothing in dtqn-model or dtqn-baselines depends on this
//! crate: without it the autodiff update runs unchanged.
//!
//! Files: `dtqn.rs` and `attn16.rs` (DTQN's passes, the AVX-512 attention for 16-wide heads),
//! `causal.rs` (one head's attention elsewhere, on the causal block only),
//! `gate.rs` (DTQN's GRU-type combine gate),
//! `attn.rs` (ATTN's host copy, which runs DTQN's passes without LayerNorms),
//! `drqn.rs` (DRQN's, ADRQN's and DARQN's), `soft_attention.rs` (DARQN's attention step),
//! `host.rs` (host copies of burn layers, the gradient list), `kernels/`
//! (matrix products, LayerNorm, softmax, the LSTM cell, the buffer pool).

mod attn;
mod attn16;
mod causal;
mod drqn;
mod dtqn;
mod gate;
mod host;
mod kernels;
mod soft_attention;
#[cfg(test)]
mod testing;

use burn::optim::GradientsParams;
use burn::tensor::Device;
use dtqn_baselines::{Attn, Dqn};
use dtqn_model::QNetwork;
use dtqn_model::update::{LossPositions, UpdateConfig, UpdateStats, previous_actions};

/// Gradients computed outside burn's autodiff, already clipped, with the update's statistics.
pub struct FusedGradients {
    /// The (clipped) gradients, keyed by the policy's parameter ids, on the plain device.
    pub grads: GradientsParams,
    /// Loss, norm before clipping, Q and target statistics.
    pub stats: UpdateStats,
}

/// The instruction set the fused kernels use on this CPU, picked once at run time: `"AVX-512"`,
/// `"AVX2 + FMA"` or `"portable"`. The three round differently, so a run on the fused route
/// repeats to the bit only on a CPU that picks the same one; `dtqn train` says it at the start
/// and writes it into the run's `finished.json`.
pub fn kernel_isa() -> &'static str {
    match kernels::simd_level() {
        2 => "AVX-512",
        1 => "AVX2 + FMA",
        _ => "portable",
    }
}

/// Whether `device` is burn-flex (with or without autodiff), the only device the fused passes
/// run on.
pub fn runs_on(device: &Device) -> bool {
    device.clone().inner() == Device::flex()
}

/// One training batch on the host, row-major, as the replay buffer assembles it.
#[derive(Clone, Copy, Debug)]
pub struct HostBatch<'a> {
    /// Windows `B`.
    pub b: usize,
    /// Window length `L`.
    pub l: usize,
    /// `[B, L, D]`: `o_t`.
    pub obs: &'a [f32],
    /// `[B, L, D]`: `o_{t+1}`.
    pub next_obs: &'a [f32],
    /// `[B, L]`: `a_t`.
    pub actions: &'a [i64],
    /// `[B, L]`: `r_t`.
    pub rewards: &'a [f32],
    /// `[B, L]`: 1 where terminal or padding.
    pub dones: &'a [f32],
    /// `[B, L]`: false for padded positions.
    pub valid: &'a [bool],
}

/// A network's fused CPU update, where it has one.
pub trait FusedUpdate: QNetwork {
    /// `Ok` when this network has a fused update; otherwise why not (said when a run starts).
    fn fused_support(&self) -> Result<(), &'static str>;

    /// The clipped TD-loss gradients of `batch` for this policy against `target` (the math of
    /// `dtqn_model::update::td_gradients`), keyed by this policy's parameter ids on `device`
    /// (the plain flex device), with the update's statistics; `Err` as
    /// [`FusedUpdate::fused_support`].
    fn fused_td_gradients(
        &self,
        target: &Self,
        batch: &HostBatch<'_>,
        config: &UpdateConfig,
        device: &Device,
    ) -> Result<FusedGradients, &'static str>;
}

/// For networks without a fused form.
macro_rules! no_fused_update {
    ($net:ty, $why:literal) => {
        impl FusedUpdate for $net {
            fn fused_support(&self) -> Result<(), &'static str> {
                Err($why)
            }

            fn fused_td_gradients(
                &self,
                _target: &Self,
                _batch: &HostBatch<'_>,
                _config: &UpdateConfig,
                _device: &Device,
            ) -> Result<FusedGradients, &'static str> {
                Err($why)
            }
        }
    };
}

/// For networks with a fused form: `$unsupported` says why a variant has none, `$copy` makes the
/// host copy (a [`HostNet`]) that [`fused_td_gradients`] runs.
macro_rules! fused_update {
    ($net:ty, $unsupported:path, $copy:path) => {
        impl FusedUpdate for $net {
            fn fused_support(&self) -> Result<(), &'static str> {
                $unsupported(self)
            }

            fn fused_td_gradients(
                &self,
                target: &Self,
                batch: &HostBatch<'_>,
                config: &UpdateConfig,
                device: &Device,
            ) -> Result<FusedGradients, &'static str> {
                let (p, t) = ($copy(self)?, $copy(target)?);
                Ok(fused_td_gradients(p, t, batch, config, device))
            }
        }
    };
}

fused_update!(dtqn_model::Dtqn, dtqn::HostDtqn::unsupported, dtqn::HostDtqn::new);
fused_update!(dtqn_baselines::RecurrentQNet, drqn::HostDrqn::unsupported, drqn::HostDrqn::new);
fused_update!(Attn, attn::unsupported, attn::host_copy);
no_fused_update!(Dqn, "DQN has no fused update");

/// The batch with the fields the passes read in another form: actions as indices, the mask as
/// 0/1 floats, and each observation's previous action (`previous_actions`, as
/// `TdBatch::prev_actions`).
struct Prepared<'a> {
    raw: HostBatch<'a>,
    actions: Vec<usize>,
    valid: Vec<f32>,
    prev_actions: Vec<i64>,
}

impl<'a> Prepared<'a> {
    fn new(raw: HostBatch<'a>) -> Self {
        Self {
            actions: raw.actions.iter().map(|&a| a as usize).collect(),
            valid: raw.valid.iter().map(|&v| if v { 1.0 } else { 0.0 }).collect(),
            prev_actions: previous_actions(raw.actions, raw.l),
            raw,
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
    batch: &Prepared<'_>,
    n_actions: usize,
    config: &UpdateConfig,
) -> (Vec<f32>, UpdateStats) {
    let (b, l) = (batch.raw.b, batch.raw.l);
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
        let y = batch.raw.rewards[row] + (1.0 - batch.raw.dones[row]) * (value * config.gamma);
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

/// What a forward reads of a batch of windows.
#[derive(Clone, Copy)]
pub(crate) struct Inputs<'a> {
    /// `[B, L, features]` observations.
    obs: &'a [f32],
    /// `[B, L]` each observation's previous action (`-1`: none), read by ADRQN.
    prev_actions: &'a [i64],
    /// `[B, L]` 1 for real positions, 0 for padding.
    valid: &'a [f32],
}

/// A network's forward and backward passes on host buffers, for [`fused_td_gradients`].
pub(crate) trait HostNet {
    /// What the backward needs from a forward.
    type Cache;
    /// Q-values `[B·L, n_actions]` of windows `x`, keeping the backward's activations when
    /// `keep`.
    fn forward(&self, x: Inputs<'_>, b: usize, l: usize, keep: bool)
    -> (kernels::Buf, Self::Cache);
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

/// One fused update's clipped gradients from host copies of the policy and target: the policy
/// and target forwards on the next windows, the cached policy forward, the TD loss, the
/// backward and the global-norm clip.
fn fused_td_gradients<H: HostNet>(
    policy: H,
    target: H,
    batch: &HostBatch<'_>,
    config: &UpdateConfig,
    device: &Device,
) -> FusedGradients {
    let hb = Prepared::new(*batch);
    let (b, l, valid) = (batch.b, batch.l, &hb.valid);
    // The next windows pair o_{t+1} with a_t: the unshifted actions are their previous actions.
    let next = Inputs { obs: batch.next_obs, prev_actions: batch.actions, valid };
    let (q_next_policy, _) = policy.forward(next, b, l, false);
    let (q_next_target, _) = target.forward(next, b, l, false);
    let now = Inputs { obs: batch.obs, prev_actions: &hb.prev_actions, valid };
    let (q, cache) = policy.forward(now, b, l, true);
    let (dq, mut stats) =
        td_loss(&q, &q_next_policy, &q_next_target, &hb, policy.n_actions(), config);
    let mut grads = policy.backward(&cache, &dq, valid, b, l);
    stats.grad_norm = grads.clip(config.max_grad_norm);
    FusedGradients { grads: grads.into_params(&device.clone().inner()), stats }
}
