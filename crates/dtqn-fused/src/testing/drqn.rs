//! DRQN's fused CPU update computes the same gradients and statistics as burn's autodiff;
//! ADRQN and DARQN keep autodiff.

use super::{Vecs, warmed_agreement};
use crate::FusedUpdate;
use burn::tensor::Device;
use dtqn_baselines::{AdrqnConfig, DarqnConfig, DrqnConfig};
use dtqn_model::update::{LossPositions, UpdateConfig};
use dtqn_model::{InputSpec, ObsKind, QNetworkConfig};

fn config() -> UpdateConfig {
    super::update_config(0.95)
}

fn check(spec: InputSpec, config: UpdateConfig) {
    let cfg = DrqnConfig { d_model: 12, obs_embed_per_dim: 4 };
    let a = warmed_agreement(&cfg, &spec, &config, 5).expect("DRQN has a fused path");
    assert!(a.compared >= 8, "{a:?}");
    assert!(a.worst_gradient < 2e-4 && a.worst_statistic < 1e-4, "{a:?}");
}

#[test]
fn drqn_discrete_observations() {
    let spec = InputSpec {
        obs_dim: 2,
        obs_kind: ObsKind::Discrete { vocab_size: 6 },
        n_actions: 3,
        context_len: 7,
        pad_value: 5.0,
    };
    check(spec, config());
}

#[test]
fn drqn_continuous_observations_last_position_clipped_masked() {
    let spec = InputSpec {
        obs_dim: 3,
        obs_kind: ObsKind::Continuous,
        n_actions: 4,
        context_len: 5,
        pad_value: -5.0,
    };
    let cfg = UpdateConfig {
        loss_positions: LossPositions::Last,
        max_grad_norm: Some(0.01),
        mask_padding: true,
        ..config()
    };
    check(spec, cfg);
}

#[test]
fn adrqn_and_darqn_keep_autodiff() {
    let spec = InputSpec {
        obs_dim: 2,
        obs_kind: ObsKind::Discrete { vocab_size: 6 },
        n_actions: 3,
        context_len: 4,
        pad_value: 5.0,
    };
    let device = Device::flex();
    let batch = Vecs::random_padded(&spec, 2, 1);
    let ad = device.clone().autodiff();
    let adrqn = AdrqnConfig { d_model: 8, obs_embed_per_dim: 4, reference_batch: 2 };
    let (p, t) = (adrqn.init(&spec, 1, &ad), adrqn.init(&spec, 2, &device));
    assert!(p.fused_td_gradients(&t, &batch.host(), &config(), &device).is_err());
    assert!(p.fused_support().is_err());
    let darqn = DarqnConfig { d_model: 8, obs_embed_per_dim: 4, input: Default::default() };
    let (p, t) = (darqn.init(&spec, 1, &ad), darqn.init(&spec, 2, &device));
    assert!(p.fused_td_gradients(&t, &batch.host(), &config(), &device).is_err());
    assert!(p.fused_support().is_err());
}
