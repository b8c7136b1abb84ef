//! The TD update: hand-checkable targets, global-norm clipping, and loss decrease.

use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor, TensorData};
use dtqn_model::update::{LossPositions, TdBatch, UpdateConfig, double_q_targets, td_update};
use dtqn_model::{DtqnConfig, InputSpec, ObsKind, QNetworkConfig};

#[test]
fn double_q_targets_use_the_policy_argmax_and_the_target_value() {
    let device = Device::flex();
    // One window of two positions, two actions.
    let q_policy =
        Tensor::<3>::from_data(TensorData::new(vec![1.0f32, 2.0, 5.0, 0.0], [1, 2, 2]), &device);
    let q_target = Tensor::<3>::from_data(
        TensorData::new(vec![10.0f32, 20.0, 30.0, 40.0], [1, 2, 2]),
        &device,
    );
    let r = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, -1.0], [1, 2]), &device);
    let d = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 1.0], [1, 2]), &device);
    let y = double_q_targets(q_policy, q_target, r, d, 0.5);
    // Position 0: argmax policy = 1 → target 20 → 1 + 0.5·20 = 11. Position 1: done → −1.
    assert_eq!(y.into_data().try_to_vec::<f32>().unwrap(), vec![11.0, -1.0]);
}

/// A one-layer DTQN over 4-step windows of one 6-valued feature, 2 actions.
fn tiny_net() -> (InputSpec, DtqnConfig) {
    let spec = InputSpec {
        obs_dim: 1,
        obs_kind: ObsKind::Discrete { vocab_size: 6 },
        n_actions: 2,
        context_len: 4,
        pad_value: 5.0,
    };
    (spec, DtqnConfig { d_model: 16, n_heads: 2, n_layers: 1, ..DtqnConfig::default() })
}

#[test]
fn repeated_updates_on_one_batch_reduce_the_loss() {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let (spec, cfg) = tiny_net();
    let mut policy = cfg.init(&spec, 1, &ad);
    let target = cfg.init(&spec, 1, &device);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let (b, k) = (4, 4);
    let obs: Vec<f32> = (0..b * k).map(|i| (i % 5) as f32).collect();
    let batch = TdBatch::from_vecs(
        b,
        k,
        1,
        obs.clone(),
        obs,
        (0..b * k).map(|i| (i % 2) as i64).collect(),
        (0..b * k).map(|i| if i % 3 == 0 { 1.0 } else { 0.0 }).collect(),
        vec![1.0; b * k],
        vec![true; b * k],
        &device,
    );
    let config = UpdateConfig {
        gamma: 0.99,
        lr: 1e-2,
        max_grad_norm: Some(1.0),
        loss_positions: LossPositions::All,
        mask_padding: false,
    };
    let mut losses = Vec::new();
    for _ in 0..60 {
        let (p, stats) = td_update(policy, &target, &mut optim, &batch, &config);
        policy = p;
        assert!(stats.td_error.is_finite() && stats.grad_norm.is_finite());
        losses.push(stats.td_error);
    }
    assert!(losses[59] < 0.15 * losses[0], "{losses:?}");
}

#[test]
fn global_norm_clipping_scales_all_gradients_together() {
    use burn::module::Module;
    use burn::optim::GradientsParams;
    use dtqn_model::update::clip_global_norm;
    let ad = Device::flex().autodiff();
    let lin = dtqn_model::init::linear(&mut dtqn_model::init::param_rng(1), 3, 2, true, &ad);
    let x = Tensor::<2>::from_data(
        TensorData::new(vec![1.0f32, -2.0, 3.0, 0.5, 0.0, -1.0], [2, 3]),
        &ad,
    );
    let loss = lin.forward(x).square().sum().mul_scalar(100.0);
    let mut grads = GradientsParams::from_grads(loss.backward(), &lin);
    let w = grads.get::<2>(lin.weight.id).unwrap().into_data().try_to_vec::<f32>().unwrap();
    let b = grads
        .get::<1>(lin.bias.as_ref().unwrap().id)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let manual = w.iter().chain(&b).map(|&g| f64::from(g) * f64::from(g)).sum::<f64>().sqrt();
    let norm = clip_global_norm(&mut grads, &lin, Some(0.5));
    assert!((norm - manual).abs() < 1e-3 * manual, "{norm} vs {manual}");
    let after = clip_global_norm(&mut grads, &lin, None);
    assert!((after - 0.5).abs() < 1e-4, "{after}");
    let w2 = grads.get::<2>(lin.weight.id).unwrap().into_data().try_to_vec::<f32>().unwrap();
    let ratio = f64::from(w2[0]) / f64::from(w[0]);
    assert!((ratio - 0.5 / (manual + 1e-6)).abs() < 1e-5);
    assert_eq!(lin.num_params(), 8);
}

#[test]
fn a_valid_snapshot_does_not_follow_later_updates() {
    use burn::module::Module;
    use dtqn_model::QNetwork;
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let (spec, cfg) = tiny_net();
    let mut policy = cfg.init(&spec, 1, &ad);
    let snapshot = policy.valid();
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let (b, k) = (4, 4);
    let obs: Vec<f32> = (0..b * k).map(|i| (i % 5) as f32).collect();
    let batch = TdBatch::from_vecs(
        b,
        k,
        1,
        obs.clone(),
        obs.clone(),
        vec![1; b * k],
        vec![1.0; b * k],
        vec![1.0; b * k],
        vec![true; b * k],
        &device,
    );
    let x = Tensor::<3>::from_data(TensorData::new(obs, [b, k, 1]), &device);
    let before = snapshot.forward(x.clone()).into_data().try_to_vec::<f32>().unwrap();
    let config = UpdateConfig {
        gamma: 0.99,
        lr: 1e-2,
        max_grad_norm: Some(1.0),
        loss_positions: LossPositions::All,
        mask_padding: false,
    };
    for _ in 0..5 {
        policy = td_update(policy, &snapshot, &mut optim, &batch, &config).0;
    }
    let after = snapshot.forward(x.clone()).into_data().try_to_vec::<f32>().unwrap();
    let live = policy.valid().forward(x).into_data().try_to_vec::<f32>().unwrap();
    assert_eq!(before, after, "the snapshot changed with the policy");
    assert_ne!(before, live, "the policy did not change");
}
