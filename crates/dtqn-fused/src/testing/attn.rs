//! ATTN's fused CPU update (DTQN's passes without LayerNorms) computes the same gradients and
//! statistics as burn's autodiff.

use super::warmed_agreement;
use crate::FusedUpdate;
use burn::tensor::Device;
use dtqn_baselines::AttnConfig;
use dtqn_model::position::PositionKind;
use dtqn_model::update::{LossPositions, UpdateConfig};
use dtqn_model::{InputSpec, ObsKind, QNetworkConfig};

fn config() -> UpdateConfig {
    super::update_config(0.9)
}

fn spec(obs_kind: ObsKind, context_len: usize) -> InputSpec {
    InputSpec { obs_dim: 3, obs_kind, n_actions: 3, context_len, pad_value: 6.0 }
}

fn check(spec: InputSpec, cfg: AttnConfig, config: UpdateConfig) {
    let a = warmed_agreement(&cfg, &spec, &config, 6).expect("ATTN has a fused path");
    assert!(a.compared >= 8, "{a:?}");
    assert!(a.worst_gradient < 2e-4 && a.worst_statistic < 1e-4, "{cfg:?}: {a:?}");
}

fn net(d_model: usize, n_heads: usize, position: PositionKind) -> AttnConfig {
    AttnConfig { d_model, n_heads, obs_embed_per_dim: 4, position }
}

#[test]
fn attn_learned_positions_all_positions() {
    let spec = spec(ObsKind::Discrete { vocab_size: 7 }, 6);
    check(spec, net(16, 2, PositionKind::Learned), config());
}

#[test]
fn attn_sinusoidal_last_position_clipped_masked() {
    let spec = spec(ObsKind::Discrete { vocab_size: 7 }, 9);
    let config = UpdateConfig {
        loss_positions: LossPositions::Last,
        max_grad_norm: Some(0.01),
        mask_padding: true,
        ..config()
    };
    check(spec, net(16, 4, PositionKind::Sinusoidal), config);
}

#[test]
fn attn_continuous_observations_no_positions_sixteen_wide_heads() {
    // d 32 / 2 heads: 16-wide heads, the AVX-512 attention kernels where the CPU has them; k 37
    // pads the attention blocks to 48.
    let spec = InputSpec { pad_value: -5.0, ..spec(ObsKind::Continuous, 37) };
    check(spec, net(32, 2, PositionKind::None), config());
}

#[test]
fn attn_has_a_fused_update() {
    let spec = spec(ObsKind::Discrete { vocab_size: 7 }, 6);
    let policy = net(16, 2, PositionKind::Learned).init(&spec, 1, &Device::flex());
    assert_eq!(policy.fused_support(), Ok(()));
}
