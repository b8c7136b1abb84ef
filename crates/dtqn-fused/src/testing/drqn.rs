//! The LSTM baselines' fused CPU update (DRQN, ADRQN, DARQN in both input forms) computes the
//! same gradients and statistics as burn's autodiff.

use super::{Vecs, agreement, warmed, warmed_agreement};
use crate::FusedUpdate;
use burn::tensor::Device;
use dtqn_baselines::{AdrqnConfig, DarqnConfig, DarqnInput, DrqnConfig};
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

fn check_net<C>(cfg: &C, spec: InputSpec, config: UpdateConfig)
where
    C: QNetworkConfig,
    C::Network: crate::FusedUpdate,
{
    let a = warmed_agreement(cfg, &spec, &config, 5).expect("a fused path");
    assert!(a.compared >= 8, "{a:?}");
    assert!(a.worst_gradient < 2e-4 && a.worst_statistic < 1e-4, "{a:?}");
}

fn discrete(context_len: usize) -> InputSpec {
    InputSpec {
        obs_dim: 2,
        obs_kind: ObsKind::Discrete { vocab_size: 6 },
        n_actions: 3,
        context_len,
        pad_value: 5.0,
    }
}

fn continuous() -> InputSpec {
    InputSpec {
        obs_dim: 3,
        obs_kind: ObsKind::Continuous,
        n_actions: 4,
        context_len: 5,
        pad_value: -5.0,
    }
}

fn last_clipped_masked() -> UpdateConfig {
    UpdateConfig {
        loss_positions: LossPositions::Last,
        max_grad_norm: Some(0.01),
        mask_padding: true,
        ..config()
    }
}

const ADRQN: AdrqnConfig = AdrqnConfig { d_model: 12, obs_embed_per_dim: 4, reference_batch: 2 };

#[test]
fn adrqn_discrete_observations() {
    check_net(&ADRQN, discrete(7), config());
}

#[test]
fn adrqn_continuous_observations_last_position_clipped_masked() {
    check_net(&ADRQN, continuous(), last_clipped_masked());
}

fn darqn(input: DarqnInput) -> DarqnConfig {
    DarqnConfig { d_model: 12, obs_embed_per_dim: 4, input }
}

#[test]
fn darqn_weights_discrete_observations() {
    check_net(&darqn(DarqnInput::Weights), discrete(7), config());
}

#[test]
fn darqn_weighted_features_discrete_observations() {
    check_net(&darqn(DarqnInput::Weighted), discrete(6), config());
}

#[test]
fn darqn_continuous_observations_last_position_clipped_masked() {
    check_net(&darqn(DarqnInput::Weighted), continuous(), last_clipped_masked());
    check_net(&darqn(DarqnInput::Weights), continuous(), last_clipped_masked());
}

/// At initial scales DARQN's attention is nearly uniform and the gradient it passes back to
/// the previous hidden state is about 1e-5 of the others, below what the agreement tests above
/// can see; with its three matrices scaled up the attention is sharp and that path matters.
#[test]
fn darqn_attention_passes_its_gradient_to_the_previous_hidden_state() {
    let spec = discrete(6);
    for input in [DarqnInput::Weights, DarqnInput::Weighted] {
        let (mut policy, target) = warmed(&darqn(input), &spec, &config(), 5);
        let att = policy.attention.as_mut().expect("DARQN's attention");
        for linear in [&mut att.input, &mut att.hidden, &mut att.score] {
            linear.weight = linear.weight.clone().map(|w| (w * 15.0).detach().require_grad());
        }
        let batch = Vecs::random_padded(&spec, 5, 3);
        let a = agreement(&policy, &target, &batch, &config()).expect("a fused path");
        assert!(a.compared >= 8, "{a:?}");
        // Agreement to 1.5e-5 here; 1.4e-3 without that path.
        assert!(a.worst_gradient < 1e-4 && a.worst_statistic < 1e-4, "{input:?}: {a:?}");
    }
}

#[test]
fn every_recurrent_baseline_has_a_fused_form_and_dqn_has_none() {
    let spec = discrete(4);
    let device = Device::flex();
    let batch = Vecs::random_padded(&spec, 2, 1);
    let ad = device.clone().autodiff();
    let (p, t) = (ADRQN.init(&spec, 1, &ad), ADRQN.init(&spec, 2, &device));
    assert!(p.fused_support().is_ok());
    assert!(p.fused_td_gradients(&t, &batch.host(), &config(), &device).is_ok());
    let d = darqn(DarqnInput::Weights);
    let (p, t) = (d.init(&spec, 1, &ad), d.init(&spec, 2, &device));
    assert!(p.fused_support().is_ok());
    assert!(p.fused_td_gradients(&t, &batch.host(), &config(), &device).is_ok());
    let dqn = dtqn_baselines::DqnConfig { d_model: 8, obs_embed_per_dim: 4 };
    let (p, t) = (dqn.init(&spec, 1, &ad), dqn.init(&spec, 2, &device));
    assert!(p.fused_support().is_err());
    assert!(p.fused_td_gradients(&t, &batch.host(), &config(), &device).is_err());
}
