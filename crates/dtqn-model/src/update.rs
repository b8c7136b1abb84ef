//! One double-DQN training update (REFERENCE-BEHAVIOUR §4.4), shared by the trainer and the
//! benchmarks: TD targets, MSE loss, backward, global gradient-norm clipping, optimizer step.

use crate::qnetwork::{InputSpec, ObsKind, QNetwork, Windows};
use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Which positions of each window enter the loss.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossPositions {
    /// Every position (the paper's intermediate Q-value loss).
    #[default]
    All,
    /// The last position only (the reference's `--history` ablation).
    Last,
}

/// Settings of the update.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateConfig {
    /// Discount γ.
    pub gamma: f32,
    /// Learning rate.
    pub lr: f64,
    /// Global gradient-norm clip (`None`: no clipping).
    pub max_grad_norm: Option<f32>,
    /// Positions in the loss.
    pub loss_positions: LossPositions,
    /// Train only on real (non-padded) positions; the reference includes padding with target 0.
    pub mask_padding: bool,
}

/// One batch of windows as tensors (all on the plain, non-autodiff device).
#[derive(Clone, Debug)]
pub struct TdBatch {
    /// `[B, k, D]` observations `o_t`.
    pub obs: Tensor<3>,
    /// `[B, k, D]` next observations `o_{t+1}`.
    pub next_obs: Tensor<3>,
    /// `[B, k]` actions.
    pub actions: Tensor<2, Int>,
    /// `[B, k]` rewards.
    pub rewards: Tensor<2>,
    /// `[B, k]` 1 where the step terminated or the slot is padding.
    pub dones: Tensor<2>,
    /// `[B, k]` 1 for real positions, 0 for padding.
    pub valid: Tensor<2>,
    /// `[B, k]` the actions shifted right by one, `-1` at position 0: the previous action of
    /// each observation in `obs` (the reference's `shift=True`).
    pub prev_actions: Tensor<2, Int>,
}

/// Each observation's previous action in windows of length `k` (`actions` row-major `[B, k]`):
/// the actions shifted right by one within each window, `-1` (none) at its first position (the
/// reference's `shift=True`).
pub fn previous_actions(actions: &[i64], k: usize) -> Vec<i64> {
    (0..actions.len()).map(|i| if i % k == 0 { -1 } else { actions[i - 1] }).collect()
}

impl TdBatch {
    /// Builds the tensors from plain row-major vectors.
    #[allow(clippy::too_many_arguments)]
    pub fn from_vecs(
        b: usize,
        k: usize,
        d: usize,
        obs: Vec<f32>,
        next_obs: Vec<f32>,
        actions: Vec<i64>,
        rewards: Vec<f32>,
        dones: Vec<f32>,
        valid: Vec<bool>,
        device: &Device,
    ) -> Self {
        let valid: Vec<f32> = valid.into_iter().map(|v| if v { 1.0 } else { 0.0 }).collect();
        let prev = previous_actions(&actions, k);
        Self {
            prev_actions: Tensor::from_data(TensorData::new(prev, [b, k]), device),
            obs: Tensor::from_data(TensorData::new(obs, [b, k, d]), device),
            next_obs: Tensor::from_data(TensorData::new(next_obs, [b, k, d]), device),
            actions: Tensor::from_data(TensorData::new(actions, [b, k]), device),
            rewards: Tensor::from_data(TensorData::new(rewards, [b, k]), device),
            dones: Tensor::from_data(TensorData::new(dones, [b, k]), device),
            valid: Tensor::from_data(TensorData::new(valid, [b, k]), device),
        }
    }
}

impl TdBatch {
    /// A batch of `b` random full windows of `spec`'s shape for benchmarks: features drawn from
    /// `2..15` (narrowed to the real, non-padding values of a smaller vocabulary), reward −0.05,
    /// every 17th step terminal, no padding.
    pub fn synthetic(spec: &InputSpec, b: usize, seed: u64, device: &Device) -> Self {
        use rand::{Rng, SeedableRng};
        let (k, d, n_actions) = (spec.context_len, spec.obs_dim, spec.n_actions);
        let hi = match spec.obs_kind {
            ObsKind::Discrete { vocab_size } => 15.min(vocab_size.saturating_sub(1).max(1) as i64),
            ObsKind::Continuous => 15,
        };
        let lo = 2.min(hi - 1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut feats =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(lo..hi) as f32).collect() };
        let (obs, next) = (feats(b * k * d), feats(b * k * d));
        let actions = (0..b * k).map(|_| rng.random_range(0..n_actions as i64)).collect();
        Self::from_vecs(
            b,
            k,
            d,
            obs,
            next,
            actions,
            vec![-0.05; b * k],
            (0..b * k).map(|i| if i % 17 == 0 { 1.0 } else { 0.0 }).collect(),
            vec![true; b * k],
            device,
        )
    }
}

impl TdBatch {}

/// What one update measured (the reference logs these).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// The loss (mean squared TD error).
    pub td_error: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Max of the Q-values of the taken actions.
    pub q_max: f64,
    /// Mean of them.
    pub q_mean: f64,
    /// Min of them.
    pub q_min: f64,
    /// Max of the targets.
    pub target_max: f64,
    /// Mean of the targets.
    pub target_mean: f64,
    /// Min of the targets.
    pub target_min: f64,
}

impl UpdateStats {
    /// The statistics' names, in the order of [`UpdateStats::to_array`] (and of `losses.csv`).
    pub const NAMES: [&'static str; 8] = [
        "td_error",
        "grad_norm",
        "q_max",
        "q_mean",
        "q_min",
        "target_max",
        "target_mean",
        "target_min",
    ];

    /// The statistics in [`UpdateStats::NAMES`] order (running means keep them this way).
    pub fn to_array(&self) -> [f64; 8] {
        [
            self.td_error,
            self.grad_norm,
            self.q_max,
            self.q_mean,
            self.q_min,
            self.target_max,
            self.target_mean,
            self.target_min,
        ]
    }
}

/// Double-DQN targets `r + γ (1 − done) Q_target(o', argmax_a Q_policy(o', a))`, `[B, k]`.
pub fn double_q_targets(
    q_next_policy: Tensor<3>,
    q_next_target: Tensor<3>,
    rewards: Tensor<2>,
    dones: Tensor<2>,
    gamma: f32,
) -> Tensor<2> {
    let best = q_next_policy.argmax(2);
    let value: Tensor<2> = q_next_target.gather(2, best).squeeze_dim(2);
    rewards + dones.neg().add_scalar(1.0) * value.mul_scalar(gamma)
}

/// Every float parameter's id and rank, in visiting order.
pub struct ParamList(pub Vec<(ParamId, usize)>);

impl ParamList {
    /// The parameters of `module`.
    pub fn of<M: Module>(module: &M) -> Self {
        let mut list = Self(Vec::new());
        module.visit(&mut list);
        list
    }
}

/// Work on a tensor whose rank is known only at run time (gradients are stored by parameter
/// id; [`ParamList`] gives each one's rank): [`for_rank`] runs `run::<D>` with `D` = the rank.
/// The one place that turns a run-time rank into a compile-time one.
pub trait RankJob {
    /// What the job returns.
    type Output;
    /// The job for rank `D`.
    fn run<const D: usize>(self) -> Self::Output;
}

/// Runs `job` at rank `rank` (1 to 4, the ranks parameters have here).
///
/// # Panics
/// On any other rank.
pub fn for_rank<J: RankJob>(rank: usize, job: J) -> J::Output {
    match rank {
        1 => job.run::<1>(),
        2 => job.run::<2>(),
        3 => job.run::<3>(),
        4 => job.run::<4>(),
        r => panic!("parameters of rank {r} are not supported"),
    }
}

/// The gradient of parameter `id` (of rank `rank`) in `grads` as host values, if it has one.
pub fn gradient_values(grads: &GradientsParams, id: ParamId, rank: usize) -> Option<Vec<f32>> {
    struct Values<'a>(&'a GradientsParams, ParamId);
    impl RankJob for Values<'_> {
        type Output = Option<Vec<f32>>;
        fn run<const D: usize>(self) -> Self::Output {
            let data = self.0.get::<D>(self.1)?.into_data();
            Some(data.try_to_vec::<f32>().expect("f32 gradient"))
        }
    }
    for_rank(rank, Values(grads, id))
}

impl ModuleVisitor for ParamList {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push((param.id, D));
    }
}

/// Scales all gradients so that their global L2 norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`: coefficient `max_norm / (norm + 1e-6)`, capped at 1). Returns the norm
/// before clipping. burn's own `GradientClipping::Norm` clips each parameter separately.
pub fn clip_global_norm<M: Module>(
    grads: &mut GradientsParams,
    module: &M,
    max_norm: Option<f32>,
) -> f64 {
    /// The sum of squares of one gradient.
    struct SquaredSum<'a>(&'a GradientsParams, ParamId);
    impl RankJob for SquaredSum<'_> {
        type Output = Option<Tensor<1>>;
        fn run<const D: usize>(self) -> Self::Output {
            Some(self.0.get::<D>(self.1)?.square().sum())
        }
    }
    /// Multiplies one gradient by a coefficient.
    struct Scale<'a>(&'a mut GradientsParams, ParamId, f32);
    impl RankJob for Scale<'_> {
        type Output = ();
        fn run<const D: usize>(self) {
            if let Some(g) = self.0.remove::<D>(self.1) {
                self.0.register(self.1, g.mul_scalar(self.2));
            }
        }
    }
    let list = ParamList::of(module);
    let sums = list.0.iter().filter_map(|&(id, rank)| for_rank(rank, SquaredSum(grads, id)));
    let Some(sq) = sums.reduce(|acc, s| acc + s) else { return 0.0 };
    let norm = f64::from(sq.into_scalar::<f32>()).sqrt();
    if let Some(max_norm) = max_norm {
        let coef = f64::from(max_norm) / (norm + 1e-6);
        if coef < 1.0 {
            for &(id, rank) in &list.0 {
                for_rank(rank, Scale(grads, id, coef as f32));
            }
        }
    }
    norm
}

fn gather_actions(q: Tensor<3>, actions: Tensor<2, Int>) -> Tensor<2> {
    q.gather(2, actions.unsqueeze_dim(2)).squeeze_dim(2)
}

/// One training update of `policy` (on an autodiff device) against `target`: the gradients of
/// [`td_gradients`], then one optimizer step. When the gradient norm is not finite the policy
/// comes back unchanged (no step): the caller stops, as the reference's
/// `clip_grad_norm_(..., error_if_nonfinite=True)` raises before its optimizer step.
pub fn td_update<N: QNetwork>(
    policy: N,
    target: &N,
    optimizer: &mut ModuleOptimizer,
    batch: &TdBatch,
    config: &UpdateConfig,
) -> (N, UpdateStats) {
    let (grads, stats) = td_gradients(&policy, target, batch, config);
    (apply_gradients(policy, optimizer, grads, &stats, config.lr), stats)
}

/// One optimizer step of `policy` with `grads` (from [`td_gradients`], or computed elsewhere for
/// the same loss), unless `stats` says the gradient norm is not finite: then `policy` comes back
/// unchanged (see [`td_update`]).
pub fn apply_gradients<N: QNetwork>(
    policy: N,
    optimizer: &mut ModuleOptimizer,
    grads: GradientsParams,
    stats: &UpdateStats,
    lr: f64,
) -> N {
    if !stats.grad_norm.is_finite() {
        return policy;
    }
    optimizer.step(lr, policy, grads)
}

/// The clipped gradients of the TD loss of `policy` (on an autodiff device) against `target`,
/// and the update's statistics.
///
/// The target side (both no-grad forwards on `next_obs`) runs on the plain device; the loss is
/// the mean over the selected positions of `(Q(o, a) − y)²`. (The dtqn-fused crate computes the
/// same gradients without autodiff for the networks that have a fused form.)
pub fn td_gradients<N: QNetwork>(
    policy: &N,
    target: &N,
    batch: &TdBatch,
    config: &UpdateConfig,
) -> (GradientsParams, UpdateStats) {
    let [_, k] = batch.rewards.dims();
    let plain_policy = policy.valid();
    // The next windows pair o_{t+1} with a_t: the unshifted actions are their previous actions.
    let next = Windows {
        obs: batch.next_obs.clone(),
        prev_actions: Some(batch.actions.clone()),
        valid: Some(batch.valid.clone()),
    };
    let q_next_policy = plain_policy.forward_windows(next.clone());
    let q_next_target = target.forward_windows(next);
    let mut y = double_q_targets(
        q_next_policy,
        q_next_target,
        batch.rewards.clone(),
        batch.dones.clone(),
        config.gamma,
    );
    let windows = Windows {
        obs: batch.obs.clone(),
        prev_actions: Some(batch.prev_actions.clone()),
        valid: Some(batch.valid.clone()),
    };
    let q_all = policy.forward_windows(windows.autodiff());
    let mut q = gather_actions(q_all, batch.actions.clone().autodiff());
    let mut w = batch.valid.clone();
    if config.loss_positions == LossPositions::Last {
        let b = y.dims()[0];
        y = y.slice([0..b, k - 1..k]);
        q = q.slice([0..b, k - 1..k]);
        w = w.slice([0..b, k - 1..k]);
    }
    let diff = q.clone() - y.clone().autodiff();
    let loss = if config.mask_padding {
        let w = w.autodiff();
        let count = w.clone().sum().clamp_min(1.0);
        (diff.square() * w).sum() / count
    } else {
        diff.square().mean()
    };
    let q_plain = q.inner();
    let stats_t = Tensor::cat(
        vec![
            loss.clone().inner(),
            q_plain.clone().max(),
            q_plain.clone().mean(),
            q_plain.min(),
            y.clone().max(),
            y.clone().mean(),
            y.min(),
        ],
        0,
    );
    let mut grads = GradientsParams::from_grads(loss.backward(), policy);
    let grad_norm = clip_global_norm(&mut grads, policy, config.max_grad_norm);
    let s: Vec<f32> = stats_t.into_data().try_to_vec::<f32>().expect("f32 stats");
    let stats = UpdateStats {
        td_error: f64::from(s[0]),
        grad_norm,
        q_max: f64::from(s[1]),
        q_mean: f64::from(s[2]),
        q_min: f64::from(s[3]),
        target_max: f64::from(s[4]),
        target_mean: f64::from(s[5]),
        target_min: f64::from(s[6]),
    };
    (grads, stats)
}
