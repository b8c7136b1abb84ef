//! The fused CPU update computes the same gradients and statistics as burn's autodiff.

use super::{Vecs, warmed_agreement};
use crate::FusedUpdate;
use burn::tensor::Device;
use dtqn_model::dtqn::GateSharing;
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use dtqn_model::update::{LossPositions, UpdateConfig};
use dtqn_model::{DtqnConfig, InputSpec, ObsKind, QNetworkConfig};

fn compare(spec: InputSpec, cfg: DtqnConfig, config: UpdateConfig) {
    let a = warmed_agreement(&cfg, &spec, &config, 6).expect("a fused path");
    assert!(a.compared >= 10, "{a:?}");
    assert!(a.worst_gradient < 2e-4 && a.worst_statistic < 1e-4, "{cfg:?}: {a:?}");
}

fn spec(obs_kind: ObsKind) -> InputSpec {
    InputSpec { obs_dim: 3, obs_kind, n_actions: 3, context_len: 6, pad_value: 6.0 }
}

fn config() -> UpdateConfig {
    super::update_config(0.9)
}

fn net(order: LayerOrder, position: PositionKind) -> DtqnConfig {
    DtqnConfig {
        d_model: 16,
        n_heads: 2,
        n_layers: 2,
        layer_order: order,
        position,
        ..DtqnConfig::default()
    }
}

#[test]
fn post_norm_learned_positions_all_positions() {
    compare(
        spec(ObsKind::Discrete { vocab_size: 7 }),
        net(LayerOrder::PostNorm, PositionKind::Learned),
        config(),
    );
}

#[test]
fn identity_map_sinusoidal_last_position_clipped() {
    compare(
        spec(ObsKind::Discrete { vocab_size: 7 }),
        net(LayerOrder::IdentityMap, PositionKind::Sinusoidal),
        UpdateConfig { loss_positions: LossPositions::Last, max_grad_norm: Some(0.01), ..config() },
    );
}

#[test]
fn continuous_observations_no_positions_masked_padding() {
    let spec = InputSpec { pad_value: -5.0, ..spec(ObsKind::Continuous) };
    compare(
        spec,
        DtqnConfig { n_heads: 4, ..net(LayerOrder::PostNorm, PositionKind::None) },
        UpdateConfig { mask_padding: true, ..config() },
    );
}

#[test]
fn longer_windows_than_one_softmax_vector() {
    // k = 37: attention blocks wider than 16 and 32 floats, padded to 48 (8-wide heads: the
    // matrix-product attention).
    let spec = InputSpec { context_len: 37, ..spec(ObsKind::Discrete { vocab_size: 7 }) };
    compare(spec, net(LayerOrder::PostNorm, PositionKind::Learned), config());
}

#[test]
fn sixteen_wide_heads() {
    // 16-wide heads (d 32 / 2 heads: the AVX-512 attention kernels where the CPU has them),
    // short and long windows, both LayerNorm orders.
    for k in [6, 37] {
        let spec = InputSpec { context_len: k, ..spec(ObsKind::Discrete { vocab_size: 7 }) };
        let cfg = DtqnConfig { d_model: 32, ..net(LayerOrder::PostNorm, PositionKind::Learned) };
        compare(spec.clone(), cfg.clone(), config());
        let cfg = DtqnConfig { layer_order: LayerOrder::IdentityMap, ..cfg };
        compare(spec, cfg, UpdateConfig { loss_positions: LossPositions::Last, ..config() });
    }
}

#[test]
fn gru_gates_shared_and_per_layer_both_orders() {
    // The reference shares one gate pair by all layers (their gradients add up); GTrXL's
    // sharing gives each layer its own, with b_z = −2. 8- and 16-wide heads, all positions and
    // the last only.
    let spec = spec(ObsKind::Discrete { vocab_size: 7 });
    for sharing in [GateSharing::SharedReference, GateSharing::PerLayerGtrxl] {
        for order in [LayerOrder::PostNorm, LayerOrder::IdentityMap] {
            let cfg = DtqnConfig {
                gate: GateKind::Gru,
                gate_sharing: sharing,
                ..net(order, PositionKind::Learned)
            };
            compare(spec.clone(), cfg.clone(), config());
            let cfg = DtqnConfig { d_model: 32, ..cfg };
            compare(
                spec.clone(),
                cfg,
                UpdateConfig { loss_positions: LossPositions::Last, ..config() },
            );
        }
    }
}

#[test]
fn gru_gates_with_clipping_and_masked_padding() {
    let spec = InputSpec { context_len: 37, ..spec(ObsKind::Discrete { vocab_size: 7 }) };
    let cfg =
        DtqnConfig { gate: GateKind::Gru, ..net(LayerOrder::PostNorm, PositionKind::Learned) };
    let config = UpdateConfig { mask_padding: true, max_grad_norm: Some(0.01), ..config() };
    compare(spec, cfg, config);
}

#[test]
fn dropout_falls_back_to_autodiff() {
    let spec = spec(ObsKind::Discrete { vocab_size: 7 });
    let device = Device::flex();
    let batch = Vecs::random_padded(&spec, 2, 1);
    let cfg = DtqnConfig { dropout: 0.1, ..net(LayerOrder::PostNorm, PositionKind::Learned) };
    let policy = cfg.init(&spec, 1, &device.clone().autodiff());
    let target = cfg.init(&spec, 2, &device);
    assert!(policy.fused_td_gradients(&target, &batch.host(), &config(), &device).is_err());
    assert!(policy.fused_support().is_err());
}

#[test]
fn the_default_dtqn_has_a_fused_update_on_flex_only() {
    let spec = spec(ObsKind::Discrete { vocab_size: 7 });
    let device = Device::flex();
    let policy = net(LayerOrder::PostNorm, PositionKind::Learned).init(&spec, 1, &device);
    assert_eq!(policy.fused_support(), Ok(()));
    assert!(crate::runs_on(&device) && crate::runs_on(&device.clone().autodiff()));
}
