//! Shape, causality, acting and parameter-count checks of the DTQN network.

use burn::tensor::{Device, Tensor, TensorData};
use dtqn_model::position::PositionKind;
use dtqn_model::{DtqnConfig, InputSpec, ObsKind, QNetwork, QNetworkConfig};

fn gridverse_spec() -> InputSpec {
    InputSpec {
        obs_dim: 6,
        obs_kind: ObsKind::Discrete { vocab_size: 23 },
        n_actions: 6,
        context_len: 50,
        pad_value: 22.0,
    }
}

fn obs(b: usize, l: usize, d: usize, seed: u32, device: &Device) -> Tensor<3> {
    let v: Vec<f32> = (0..b * l * d).map(|i| ((i as u32 * 7 + seed * 13) % 21) as f32).collect();
    Tensor::from_data(TensorData::new(v, [b, l, d]), device)
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn parameter_counts_match_the_reference() {
    let device = Device::flex();
    let net = DtqnConfig::default().init(&gridverse_spec(), 1, &device);
    assert_eq!(net.reference_param_count(), 431_942);
    assert_eq!(net.trainable_param_count(), 426_942);
    // HeavenHell: d_model 64, Discrete(16) observations → vocabulary 17.
    let spec = InputSpec {
        obs_dim: 1,
        obs_kind: ObsKind::Discrete { vocab_size: 17 },
        n_actions: 4,
        context_len: 50,
        pad_value: 16.0,
    };
    let cfg = DtqnConfig { d_model: 64, ..DtqnConfig::default() };
    assert_eq!(cfg.init(&spec, 1, &device).reference_param_count(), 113_428);
}

#[test]
fn q_values_for_every_position_and_causal() {
    let device = Device::flex();
    let cfg = DtqnConfig { d_model: 32, n_heads: 4, ..DtqnConfig::default() };
    let spec = InputSpec { context_len: 10, ..gridverse_spec() };
    let net = cfg.init(&spec, 3, &device);
    // Positions start at zero: perturb them so that position matters.
    let x = obs(2, 10, 6, 0, &device);
    let q = net.forward(x.clone());
    assert_eq!(q.dims(), [2, 10, 6]);
    // Changing observations after position 4 leaves positions 0..=4 unchanged.
    let y = Tensor::cat(vec![x.clone().slice([0..2, 0..5]), obs(2, 5, 6, 9, &device)], 1);
    let qy = net.forward(y);
    let a = to_vec(q.clone().slice([0..2, 0..5]));
    let b = to_vec(qy.clone().slice([0..2, 0..5]));
    for (u, v) in a.iter().zip(&b) {
        assert!((u - v).abs() < 1e-5, "{u} vs {v}");
    }
    assert_ne!(to_vec(q.slice([0..2, 5..10])), to_vec(qy.slice([0..2, 5..10])));
}

#[test]
fn acting_on_a_short_history_equals_the_padded_window() {
    let device = Device::flex();
    let cfg = DtqnConfig {
        d_model: 16,
        n_heads: 2,
        n_layers: 1,
        position: PositionKind::Sinusoidal,
        ..DtqnConfig::default()
    };
    let spec = InputSpec { context_len: 8, ..gridverse_spec() };
    let net = cfg.init(&spec, 5, &device);
    let hist = obs(1, 3, 6, 2, &device);
    let (q_act, ()) = net.act(hist.clone(), ());
    let padded = Tensor::cat(vec![hist, Tensor::full([1, 5, 6], 22.0, &device)], 1);
    let q_full = net.forward(padded).slice([0..1, 2..3]).reshape([6]);
    for (u, v) in to_vec(q_act).iter().zip(&to_vec(q_full)) {
        assert!((u - v).abs() < 1e-5);
    }
}

#[test]
fn same_seed_same_network_other_seed_other_network() {
    let device = Device::flex();
    let cfg = DtqnConfig { d_model: 16, n_heads: 2, ..DtqnConfig::default() };
    let spec = InputSpec { context_len: 4, ..gridverse_spec() };
    let x = obs(1, 4, 6, 1, &device);
    let a = to_vec(cfg.init(&spec, 7, &device).forward(x.clone()));
    let b = to_vec(cfg.init(&spec, 7, &device).forward(x.clone()));
    let c = to_vec(cfg.init(&spec, 8, &device).forward(x));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn attention_weights_are_causal_distributions() {
    let device = Device::flex();
    let cfg = DtqnConfig { d_model: 16, n_heads: 2, ..DtqnConfig::default() };
    let spec = InputSpec { context_len: 5, ..gridverse_spec() };
    let net = cfg.init(&spec, 2, &device);
    let (_, w) = net.forward_with_attention(obs(1, 5, 6, 4, &device));
    assert_eq!(w.len(), 2);
    let w0 = to_vec(w[0].clone());
    assert_eq!(w[0].dims(), [1, 2, 5, 5]);
    for h in 0..2 {
        for i in 0..5 {
            let row = &w0[(h * 5 + i) * 5..(h * 5 + i + 1) * 5];
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
            assert!(row[i + 1..].iter().all(|&x| x == 0.0));
        }
    }
}

/// `act` computes only the newest position through the last block; it must equal the last row
/// of the full forward for every variant and depth.
#[test]
fn acting_equals_the_last_row_of_the_full_forward_for_every_variant() {
    use dtqn_model::dtqn::GateSharing;
    use dtqn_model::gate::GateKind;
    use dtqn_model::transformer::LayerOrder;
    let device = Device::flex();
    let base = DtqnConfig { d_model: 16, n_heads: 2, ..DtqnConfig::default() };
    let variants = [
        DtqnConfig { n_layers: 1, ..base.clone() },
        DtqnConfig { n_layers: 3, ..base.clone() },
        DtqnConfig { gate: GateKind::Gru, ..base.clone() },
        DtqnConfig {
            gate: GateKind::Gru,
            gate_sharing: GateSharing::PerLayerGtrxl,
            layer_order: LayerOrder::IdentityMap,
            ..base.clone()
        },
        DtqnConfig { layer_order: LayerOrder::IdentityMap, ..base.clone() },
        DtqnConfig { position: PositionKind::None, ..base.clone() },
    ];
    let spec = InputSpec { context_len: 8, ..gridverse_spec() };
    for (i, cfg) in variants.iter().enumerate() {
        let net = cfg.init(&spec, 9, &device);
        // Non-zero positions, so that position handling is exercised too.
        let mut net = net;
        if let Some(t) = &net.position.table {
            let v = to_vec(t.val())
                .iter()
                .enumerate()
                .map(|(j, _)| (j as f32 * 0.37).sin() * 0.1)
                .collect();
            net.position.table = Some(burn::module::Param::from_tensor(Tensor::from_data(
                TensorData::new(v, [8, 16]),
                &device,
            )));
        }
        for l in [1, 5, 8] {
            let hist = obs(1, l, 6, i as u32, &device);
            let (q_act, ()) = net.act(hist.clone(), ());
            let q_full = net.forward(hist).slice([0..1, l - 1..l]).reshape([6]);
            let (a, f) = (to_vec(q_act), to_vec(q_full));
            let diff = a.iter().zip(&f).map(|(u, v)| (u - v).abs()).fold(0.0, f32::max);
            assert!(diff < 1e-5, "variant {i}, L {l}: {diff}");
        }
    }
}
