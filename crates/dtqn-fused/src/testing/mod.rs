//! Test helpers: random padded batches, and how far a network's fused gradients are from
//! burn's autodiff on one (the agreement tests of `dtqn.rs` and `drqn.rs` here).

mod attn;
mod drqn;
mod dtqn;

use crate::{FusedUpdate, HostBatch};
use burn::optim::AdamConfig;
use burn::tensor::Device;
use dtqn_model::update::{
    ParamList, TdBatch, UpdateConfig, gradient_values, td_gradients, td_update,
};
use dtqn_model::{InputSpec, ObsKind, QNetworkConfig};
use rand::{Rng, SeedableRng};

/// The agreement tests' update settings: discount `gamma`, all positions, no clip, no mask.
pub(crate) fn update_config(gamma: f32) -> UpdateConfig {
    UpdateConfig {
        gamma,
        lr: 1e-3,
        max_grad_norm: None,
        loss_positions: dtqn_model::update::LossPositions::All,
        mask_padding: false,
    }
}

/// A batch as the replay buffer assembles it, in plain vectors.
pub(crate) struct Vecs {
    b: usize,
    k: usize,
    d: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<i64>,
    rewards: Vec<f32>,
    dones: Vec<f32>,
    valid: Vec<bool>,
}

impl Vecs {
    /// `b` random windows of `spec`'s shape: every third window ends early and is right-padded
    /// (padding value, reward 0, done), rewards in `[−1, 1)`, 10 % of real steps terminal.
    pub(crate) fn random_padded(spec: &InputSpec, b: usize, seed: u64) -> Self {
        let (k, d, a) = (spec.context_len, spec.obs_dim, spec.n_actions);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let vocab = match spec.obs_kind {
            ObsKind::Discrete { vocab_size } => vocab_size,
            ObsKind::Continuous => 0,
        };
        let feat = |rng: &mut rand_chacha::ChaCha8Rng, pad: bool| -> f32 {
            match (vocab, pad) {
                (0, true) => spec.pad_value,
                (0, false) => rng.random_range(-1.0..1.0),
                (v, true) => (v - 1) as f32,
                (v, false) => rng.random_range(0..v - 1) as f32,
            }
        };
        let (mut obs, mut next_obs, mut rewards, mut dones, mut valid) =
            (vec![], vec![], vec![], vec![], vec![]);
        for w in 0..b {
            let real = if w % 3 == 0 { rng.random_range(1..k.max(2)) } else { k };
            for t in 0..k {
                for _ in 0..d {
                    obs.push(feat(&mut rng, t >= real));
                    next_obs.push(feat(&mut rng, t + 1 >= real));
                }
                rewards.push(if t < real { rng.random_range(-1.0..1.0) } else { 0.0 });
                dones.push(if t + 1 >= real || rng.random_bool(0.1) { 1.0 } else { 0.0 });
                valid.push(t < real);
            }
        }
        let actions = (0..b * k).map(|_| rng.random_range(0..a as i64)).collect();
        Self { b, k, d, obs, next_obs, actions, rewards, dones, valid }
    }

    /// The host view the fused path reads.
    pub(crate) fn host(&self) -> HostBatch<'_> {
        HostBatch {
            b: self.b,
            l: self.k,
            obs: &self.obs,
            next_obs: &self.next_obs,
            actions: &self.actions,
            rewards: &self.rewards,
            dones: &self.dones,
            valid: &self.valid,
        }
    }

    /// The tensors the autodiff path reads.
    pub(crate) fn tensors(&self, device: &Device) -> TdBatch {
        TdBatch::from_vecs(
            self.b,
            self.k,
            self.d,
            self.obs.clone(),
            self.next_obs.clone(),
            self.actions.clone(),
            self.rewards.clone(),
            self.dones.clone(),
            self.valid.clone(),
            device,
        )
    }
}

/// How far a network's fused gradients are from burn's autodiff on one batch.
#[derive(Clone, Debug)]
pub(crate) struct Agreement {
    /// Largest `|fused − autodiff|` of any gradient entry, relative to the largest magnitude of
    /// that parameter's autodiff gradient.
    pub(crate) worst_gradient: f64,
    /// Largest relative difference of the loss, the gradient norm and the Q and target
    /// statistics.
    pub(crate) worst_statistic: f64,
    /// Parameters compared.
    pub(crate) compared: usize,
}

/// Compares `policy`'s fused gradients with autodiff's on `batch`; `Err` when the network has
/// no fused path.
pub(crate) fn agreement<N: FusedUpdate>(
    policy: &N,
    target: &N,
    batch: &Vecs,
    config: &UpdateConfig,
) -> Result<Agreement, &'static str> {
    let device = Device::flex();
    let fast = policy.fused_td_gradients(target, &batch.host(), config, &device)?;
    let (slow, s) = td_gradients(policy, target, &batch.tensors(&device), config);
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(1e-2);
    let worst_statistic = s
        .to_array()
        .into_iter()
        .zip(fast.stats.to_array())
        .map(|(a, b)| rel(a, b))
        .fold(0.0, f64::max);
    let (mut worst_gradient, mut compared) = (0.0f64, 0);
    for (id, rank) in ParamList::of(policy).0 {
        match (gradient_values(&slow, id, rank), gradient_values(&fast.grads, id, rank)) {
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
    Ok(Agreement { worst_gradient, worst_statistic, compared })
}

/// [`agreement`] for a network built from `cfg` that first takes three autodiff steps (so no
/// parameter sits at its initial value) against a differently seeded target, compared on a
/// fresh padded batch of `b` windows.
pub(crate) fn warmed_agreement<C>(
    cfg: &C,
    spec: &InputSpec,
    config: &UpdateConfig,
    b: usize,
) -> Result<Agreement, &'static str>
where
    C: QNetworkConfig,
    C::Network: FusedUpdate,
{
    let (policy, target) = warmed(cfg, spec, config, b);
    agreement(&policy, &target, &Vecs::random_padded(spec, b, 7), config)
}

/// A policy built from `cfg` after three autodiff steps on padded batches of `b` windows
/// (on the autodiff device), and a differently seeded target (on the plain device).
pub(crate) fn warmed<C: QNetworkConfig>(
    cfg: &C,
    spec: &InputSpec,
    config: &UpdateConfig,
    b: usize,
) -> (C::Network, C::Network) {
    let device = Device::flex();
    let mut policy = cfg.init(spec, 1, &device.clone().autodiff());
    let target = cfg.init(spec, 2, &device);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let warm = UpdateConfig { lr: 3e-3, ..config.clone() };
    for s in 0..3 {
        let batch = Vecs::random_padded(spec, b, 100 + s).tensors(&device);
        policy = td_update(policy, &target, &mut optim, &batch, &warm).0;
    }
    (policy, target)
}
