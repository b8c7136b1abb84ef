//! Which computation a run's updates take — the fused CPU update of `dtqn-fused` or burn's
//! autodiff — chosen once when the run starts ([`UpdateRoute::choose`], said by `dtqn train`),
//! and the gradients of one batch on that route. The training loop, `dtqn bench` and
//! `dtqn parity` all go through [`UpdateRoute::gradients`]; removing the fused route is removing
//! its arm here.

use burn::optim::GradientsParams;
use burn::tensor::Device;
use dtqn_fused::{FusedUpdate, HostBatch};
use dtqn_model::QNetwork;
use dtqn_model::update::{TdBatch, UpdateConfig, UpdateStats, td_gradients};
use dtqn_replay::SequenceBatch;

/// The route of a run's gradient computations.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum UpdateRoute {
    /// The network's fused CPU passes on burn-flex (`dtqn-fused`).
    Fused,
    /// burn's autodiff, and why the fused route does not run.
    Autodiff {
        /// The reason, for the run's start message.
        why: String,
    },
}

impl UpdateRoute {
    /// The fused route where `policy` has one, the device is burn-flex and `enabled`
    /// (`train.fused_cpu_update`); autodiff otherwise, with the first reason that applies.
    pub fn choose<N: FusedUpdate>(policy: &N, device: &Device, enabled: bool) -> Self {
        let why = if !enabled {
            "train.fused_cpu_update = false".to_string()
        } else if !dtqn_fused::runs_on(device) {
            "the fused update runs on burn-flex only".to_string()
        } else if let Err(why) = policy.fused_support() {
            why.to_string()
        } else {
            return Self::Fused;
        };
        Self::Autodiff { why }
    }

    /// `policy` as this route trains it: without require-grad parameters on the fused route,
    /// unchanged on the autodiff route.
    ///
    /// burn-autodiff registers a graph root for every require-grad parameter the optimizer
    /// writes (one per parameter tensor and step) and frees such roots only in a backward. The
    /// fused route runs none, so a require-grad policy there grew by about 26 KB a step (DTQN
    /// at the laptop settings: 15 GB after 550,000 steps). Its parameters stay on the autodiff
    /// device (burn's optimizer needs that) but untracked, which registers nothing; the
    /// optimizer's arithmetic is the same.
    pub fn hold<N: QNetwork>(&self, policy: N) -> N {
        match self {
            Self::Fused => policy.no_grad(),
            Self::Autodiff { .. } => policy,
        }
    }

    /// The route in words, with the fused kernels' instruction set (what a run's bits depend
    /// on besides its config): the `update_path` of a run's `finished.json`.
    pub fn name(&self) -> String {
        match self {
            Self::Fused => {
                format!("fused CPU passes (dtqn-fused, {} kernels)", dtqn_fused::kernel_isa())
            }
            Self::Autodiff { why } => format!("burn autodiff ({why})"),
        }
    }

    /// One line for the start of a run.
    pub fn describe(&self) -> String {
        format!("update path: {}", self.name())
    }

    /// The clipped gradients of the TD loss of `batch` for `policy` against `target`, with the
    /// update's statistics. The fused route reads the batch's host vectors as they are; the
    /// autodiff route makes its tensors on `device`.
    pub fn gradients<N: FusedUpdate>(
        &self,
        policy: &N,
        target: &N,
        batch: &SequenceBatch,
        config: &UpdateConfig,
        device: &Device,
    ) -> anyhow::Result<(GradientsParams, UpdateStats)> {
        match self {
            Self::Fused => {
                let view = HostBatch {
                    b: batch.batch_size,
                    l: batch.context_len,
                    obs: &batch.obs,
                    next_obs: &batch.next_obs,
                    actions: &batch.actions,
                    rewards: &batch.rewards,
                    dones: &batch.dones,
                    valid: &batch.valid,
                };
                let f = policy
                    .fused_td_gradients(target, &view, config, device)
                    .map_err(|why| anyhow::anyhow!("the fused update failed: {why}"))?;
                Ok((f.grads, f.stats))
            }
            Self::Autodiff { .. } => {
                Ok(td_gradients(policy, target, &tensors(batch, device), config))
            }
        }
    }
}

/// The tensors of a batch, on `device`.
pub fn tensors(b: &SequenceBatch, device: &Device) -> TdBatch {
    TdBatch::from_vecs(
        b.batch_size,
        b.context_len,
        b.obs_dim,
        b.obs.clone(),
        b.next_obs.clone(),
        b.actions.clone(),
        b.rewards.clone(),
        b.dones.clone(),
        b.valid.clone(),
        device,
    )
}

/// A batch read back from its tensors, for benchmarks that start from a synthetic `TdBatch`.
pub fn host_batch(t: &TdBatch) -> SequenceBatch {
    let floats = |x: burn::tensor::TensorData| x.convert::<f32>().try_to_vec::<f32>().expect("f32");
    let [b, k, d] = t.obs.dims();
    SequenceBatch {
        batch_size: b,
        context_len: k,
        obs_dim: d,
        obs: floats(t.obs.to_data()),
        next_obs: floats(t.next_obs.to_data()),
        actions: t.actions.to_data().convert::<i64>().try_to_vec::<i64>().expect("i64"),
        rewards: floats(t.rewards.to_data()),
        dones: floats(t.dones.to_data()),
        valid: floats(t.valid.to_data()).into_iter().map(|v| v > 0.5).collect(),
        episode_lengths: Vec::new(),
    }
}

/// Whether each float parameter of `m` requires a gradient (for the tests of
/// [`UpdateRoute::hold`] and of the loop that uses it).
#[cfg(test)]
pub(crate) fn tracked<M: burn::module::Module>(m: &M) -> Vec<bool> {
    struct Tracked(Vec<bool>);
    impl burn::module::ModuleVisitor for Tracked {
        fn visit_float<const D: usize>(
            &mut self,
            p: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            self.0.push(p.val().is_require_grad());
        }
    }
    let mut t = Tracked(Vec::new());
    m.visit(&mut t);
    t.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Module;
    use dtqn_baselines::{AdrqnConfig, DarqnConfig, DqnConfig};
    use dtqn_model::gate::GateKind;
    use dtqn_model::{DtqnConfig, InputSpec, ObsKind, QNetworkConfig};

    /// A two-feature discrete input with three actions and a context of four.
    fn small_spec() -> InputSpec {
        InputSpec {
            obs_dim: 2,
            obs_kind: ObsKind::Discrete { vocab_size: 5 },
            n_actions: 3,
            context_len: 4,
            pad_value: 4.0,
        }
    }

    /// A one-layer DTQN of width 8 with two heads.
    fn small_dtqn() -> DtqnConfig {
        DtqnConfig { d_model: 8, n_heads: 2, n_layers: 1, ..DtqnConfig::default() }
    }

    /// Every float parameter of `m`, flattened in visiting order.
    fn values<M: burn::module::Module>(m: &M) -> Vec<f32> {
        crate::parity_update::params_of(m).into_iter().flat_map(|p| p.3).collect()
    }

    /// The fused route trains an untracked policy (a tracked one registers an autodiff graph
    /// root per parameter and step that only a backward frees, and the fused route runs none:
    /// the leak of `UpdateRoute::hold`'s docs), and an Adam step on it is the same arithmetic
    /// as on the tracked one. The autodiff route keeps the policy tracked.
    #[test]
    fn the_fused_route_holds_an_untracked_policy_and_steps_it_alike() {
        let spec = small_spec();
        let flex = Device::flex();
        let cfg = small_dtqn();
        let policy = cfg.init(&spec, 1, &flex.clone().autodiff());
        let target = policy.valid();
        let route = UpdateRoute::choose(&policy, &flex, true);
        assert_eq!(route, UpdateRoute::Fused);
        let held = route.hold(policy.clone());
        assert!(tracked(&policy).iter().all(|&t| t), "initialised on the autodiff device");
        assert!(tracked(&held).iter().all(|&t| !t), "the fused route's policy is untracked");
        let autodiff = UpdateRoute::Autodiff { why: "test".into() };
        assert_eq!(tracked(&autodiff.hold(policy.clone())), tracked(&policy));

        let batch = host_batch(&TdBatch::synthetic(&spec, 3, 7, &flex));
        let train = crate::config::paper_config("hallway").unwrap().train;
        let ucfg = crate::trainer::update_config(&train);
        let step = |net: dtqn_model::Dtqn| {
            let mut opt = crate::trainer::optimizer(&train);
            let (g, st) = route.gradients(&net, &target, &batch, &ucfg, &flex).unwrap();
            dtqn_model::update::apply_gradients(net, &mut opt, g, &st, 1e-2)
        };
        let (after_tracked, after_held) = (step(policy.clone()), step(held));
        assert_ne!(values(&after_held), values(&policy), "the step moved the parameters");
        assert_eq!(values(&after_held), values(&after_tracked));
        assert!(tracked(&after_held).iter().all(|&t| !t), "and left them untracked");
    }

    #[test]
    fn the_route_is_fused_only_where_it_can_be_and_says_why_not() {
        let spec = small_spec();
        let flex = Device::flex();
        let dtqn = small_dtqn();
        let net = dtqn.init(&spec, 1, &flex);
        assert_eq!(UpdateRoute::choose(&net, &flex, true), UpdateRoute::Fused);
        let fused = UpdateRoute::Fused.describe();
        assert!(fused.ends_with(&format!("{} kernels)", dtqn_fused::kernel_isa())), "{fused}");
        let off = UpdateRoute::choose(&net, &flex, false);
        assert!(off.describe().contains("train.fused_cpu_update = false"), "{off:?}");
        let gated = DtqnConfig { gate: GateKind::Gru, ..dtqn.clone() }.init(&spec, 1, &flex);
        assert_eq!(UpdateRoute::choose(&gated, &flex, true), UpdateRoute::Fused);
        let dropout = DtqnConfig { dropout: 0.1, ..dtqn }.init(&spec, 1, &flex);
        let why = UpdateRoute::choose(&dropout, &flex, true).describe();
        assert!(why.contains("autodiff (DTQN with dropout has no fused update)"), "{why}");
        let dqn = DqnConfig { d_model: 8, obs_embed_per_dim: 4 }.init(&spec, 1, &flex);
        assert!(UpdateRoute::choose(&dqn, &flex, true).describe().contains("DQN has no fused"));
        let adrqn = AdrqnConfig { d_model: 8, obs_embed_per_dim: 4, reference_batch: 2 };
        let adrqn = adrqn.init(&spec, 1, &flex);
        assert_eq!(UpdateRoute::choose(&adrqn, &flex, true), UpdateRoute::Fused);
        let darqn = DarqnConfig { d_model: 8, obs_embed_per_dim: 4, input: Default::default() };
        let darqn = darqn.init(&spec, 1, &flex);
        assert_eq!(UpdateRoute::choose(&darqn, &flex, true), UpdateRoute::Fused);
    }
}
