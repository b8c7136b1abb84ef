//! The fused CPU update computes the same gradients and statistics as burn's autodiff.

use burn::module::{Module, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use dtqn_model::update::{LossPositions, TdBatch, UpdateConfig, td_gradients, td_update};
use dtqn_model::{Dtqn, DtqnConfig, InputSpec, ObsKind, QNetwork, QNetworkConfig};
use rand::{Rng, SeedableRng};

struct Ids(Vec<(ParamId, usize, String)>);

impl ModuleVisitor for Ids {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.0.push((param.id, D, format!("{:?}", param.dims())));
    }
}

fn values(g: &GradientsParams, id: ParamId, rank: usize) -> Option<Vec<f32>> {
    let data = match rank {
        1 => g.get::<1>(id)?.into_data(),
        2 => g.get::<2>(id)?.into_data(),
        r => panic!("rank {r}"),
    };
    Some(data.try_to_vec::<f32>().unwrap())
}

/// Windows of `k` steps with padding at the end of some windows (reward 0, done, as stored).
fn batch(spec: &InputSpec, b: usize, seed: u64, device: &Device) -> TdBatch {
    let (k, d, a) = (spec.context_len, spec.obs_dim, spec.n_actions);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let real: Vec<usize> =
        (0..b).map(|i| if i % 3 == 0 { rng.random_range(1..k) } else { k }).collect();
    let vocab = match spec.obs_kind {
        ObsKind::Discrete { vocab_size } => vocab_size,
        ObsKind::Continuous => 0,
    };
    let feat = |rng: &mut rand_chacha::ChaCha8Rng, pad: bool| -> f32 {
        match (vocab, pad) {
            (0, true) => -5.0,
            (0, false) => rng.random_range(-1.0..1.0),
            (v, true) => (v - 1) as f32,
            (v, false) => rng.random_range(0..v - 1) as f32,
        }
    };
    let (mut obs, mut next, mut rewards, mut dones, mut valid) =
        (vec![], vec![], vec![], vec![], vec![]);
    for &r in &real {
        for t in 0..k {
            for _ in 0..d {
                obs.push(feat(&mut rng, t >= r));
                next.push(feat(&mut rng, t + 1 >= r));
            }
            rewards.push(if t < r { rng.random_range(-1.0..1.0) } else { 0.0 });
            dones.push(if t + 1 >= r || rng.random_bool(0.1) { 1.0 } else { 0.0 });
            valid.push(t < r);
        }
    }
    let actions = (0..b * k).map(|_| rng.random_range(0..a as i64)).collect();
    TdBatch::from_vecs(b, k, d, obs, next, actions, rewards, dones, valid, device)
}

/// A policy that has taken a few autodiff steps (so LayerNorms and positions are not at their
/// initial values), a different target, and a fresh batch.
fn setup(spec: &InputSpec, cfg: &DtqnConfig, config: &UpdateConfig) -> (Dtqn, Dtqn, TdBatch) {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let mut policy = cfg.init(spec, 1, &ad);
    let target = cfg.init(spec, 2, &device);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let warm = UpdateConfig { fused: false, lr: 3e-3, ..config.clone() };
    for s in 0..3 {
        policy = td_update(policy, &target, &mut optim, &batch(spec, 6, 100 + s, &device), &warm).0;
    }
    (policy, target, batch(spec, 6, 7, &device))
}

fn compare(spec: InputSpec, cfg: DtqnConfig, config: UpdateConfig) {
    let (policy, target, batch) = setup(&spec, &cfg, &config);
    let (slow, slow_stats) =
        td_gradients(&policy, &target, &batch, &UpdateConfig { fused: false, ..config.clone() });
    assert!(
        policy.fused_td_gradients(&target, &batch, &config).is_some(),
        "the fused path declined {cfg:?}"
    );
    let (fast, fast_stats) = td_gradients(&policy, &target, &batch, &config);
    let close = |a: f64, b: f64, what: &str| {
        assert!((a - b).abs() <= 1e-4 * a.abs().max(1e-2), "{what}: autodiff {a} vs fused {b}");
    };
    close(slow_stats.td_error, fast_stats.td_error, "td_error");
    close(slow_stats.grad_norm, fast_stats.grad_norm, "grad_norm");
    close(slow_stats.q_mean, fast_stats.q_mean, "q_mean");
    close(slow_stats.q_max, fast_stats.q_max, "q_max");
    close(slow_stats.target_min, fast_stats.target_min, "target_min");
    close(slow_stats.target_mean, fast_stats.target_mean, "target_mean");
    let mut ids = Ids(Vec::new());
    policy.visit(&mut ids);
    let mut compared = 0;
    for (id, rank, shape) in ids.0 {
        let s = values(&slow, id, rank);
        let f = values(&fast, id, rank);
        let (s, f) = match (s, f) {
            (Some(s), Some(f)) => (s, f),
            (None, None) => continue,
            (s, f) => {
                panic!("param {shape}: autodiff {:?} vs fused {:?}", s.is_some(), f.is_some())
            }
        };
        let scale = s.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = s.iter().zip(&f).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(
            worst <= 2e-4 * scale + 1e-7,
            "param {shape}: max difference {worst} (scale {scale})"
        );
        compared += 1;
    }
    assert!(compared >= 10, "only {compared} gradients compared");
}

fn spec(obs_kind: ObsKind) -> InputSpec {
    InputSpec { obs_dim: 3, obs_kind, n_actions: 3, context_len: 6, pad_value: 6.0 }
}

fn config() -> UpdateConfig {
    UpdateConfig {
        gamma: 0.9,
        lr: 1e-3,
        max_grad_norm: None,
        loss_positions: LossPositions::All,
        mask_padding: false,
        fused: true,
    }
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
    compare(
        spec(ObsKind::Continuous),
        DtqnConfig { n_heads: 4, ..net(LayerOrder::PostNorm, PositionKind::None) },
        UpdateConfig { mask_padding: true, ..config() },
    );
}

#[test]
fn gru_gates_fall_back_to_autodiff() {
    let cfg =
        DtqnConfig { gate: GateKind::Gru, ..net(LayerOrder::PostNorm, PositionKind::Learned) };
    let spec = spec(ObsKind::Discrete { vocab_size: 7 });
    let device = Device::flex();
    let policy = cfg.init(&spec, 1, &device.clone().autodiff());
    let target = cfg.init(&spec, 2, &device);
    assert!(policy.fused_td_gradients(&target, &batch(&spec, 2, 1, &device), &config()).is_none());
}
