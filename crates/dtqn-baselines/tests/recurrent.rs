//! DARQN and ADRQN checked against a plain scalar re-derivation of their equations (there is no
//! reference case for DARQN: the reference's DARQN only runs at its training batch size).

use burn::tensor::{Device, Int, Tensor, TensorData};
use dtqn_baselines::{AdrqnConfig, DarqnConfig, DarqnInput, DrqnConfig};
use dtqn_model::torch::{FromTorch, StateDict};
use dtqn_model::{InputSpec, ObsKind, QNetwork, QNetworkConfig, Windows};
use rand::{Rng, SeedableRng};

const OBS: usize = 2;
const D: usize = 3;
const A: usize = 2;
const L: usize = 5;

fn spec() -> InputSpec {
    InputSpec {
        obs_dim: OBS,
        obs_kind: ObsKind::Continuous,
        n_actions: A,
        context_len: L,
        pad_value: -5.0,
    }
}

type Mat = Vec<Vec<f64>>;

struct Weights {
    emb: Mat,
    emb_b: Vec<f64>,
    u: Mat,
    u_b: Vec<f64>,
    w: Mat,
    v: Mat,
    v_b: Vec<f64>,
    wih: Mat,
    whh: Mat,
    bih: Vec<f64>,
    bhh: Vec<f64>,
    h1: Mat,
    h1_b: Vec<f64>,
    h2: Mat,
    h2_b: Vec<f64>,
}

fn rand_mat(rng: &mut impl Rng, rows: usize, cols: usize) -> Mat {
    (0..rows).map(|_| (0..cols).map(|_| rng.random_range(-0.8..0.8)).collect()).collect()
}

fn rand_vec(rng: &mut impl Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.random_range(-0.5..0.5)).collect()
}

fn weights() -> Weights {
    let r = &mut rand_chacha::ChaCha8Rng::seed_from_u64(3);
    Weights {
        emb: rand_mat(r, D, OBS),
        emb_b: rand_vec(r, D),
        u: rand_mat(r, D, D),
        u_b: rand_vec(r, D),
        w: rand_mat(r, D, D),
        v: rand_mat(r, D, D),
        v_b: rand_vec(r, D),
        wih: rand_mat(r, 4 * D, D),
        whh: rand_mat(r, 4 * D, D),
        bih: rand_vec(r, 4 * D),
        bhh: rand_vec(r, 4 * D),
        h1: rand_mat(r, D, D),
        h1_b: rand_vec(r, D),
        h2: rand_mat(r, A, D),
        h2_b: rand_vec(r, A),
    }
}

fn state_dict(w: &Weights) -> StateDict {
    let m = |name: &str, m: &Mat| {
        (
            name.to_string(),
            vec![m.len(), m[0].len()],
            m.iter().flatten().map(|&x| x as f32).collect(),
        )
    };
    let v = |name: &str, v: &[f64]| {
        (name.to_string(), vec![v.len()], v.iter().map(|&x| x as f32).collect())
    };
    StateDict::from_tensors([
        m("obs_embed.embedding.weight", &w.emb),
        v("obs_embed.embedding.bias", &w.emb_b),
        m("attention.input.weight", &w.u),
        v("attention.input.bias", &w.u_b),
        m("attention.hidden.weight", &w.w),
        m("attention.score.weight", &w.v),
        v("attention.score.bias", &w.v_b),
        m("lstm.weight_ih_l0", &w.wih),
        m("lstm.weight_hh_l0", &w.whh),
        v("lstm.bias_ih_l0", &w.bih),
        v("lstm.bias_hh_l0", &w.bhh),
        m("ffn.0.weight", &w.h1),
        v("ffn.0.bias", &w.h1_b),
        m("ffn.2.weight", &w.h2),
        v("ffn.2.bias", &w.h2_b),
    ])
}

fn affine(m: &Mat, x: &[f64], b: Option<&[f64]>) -> Vec<f64> {
    m.iter()
        .enumerate()
        .map(|(i, row)| {
            row.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() + b.map_or(0.0, |b| b[i])
        })
        .collect()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// DARQN by hand: `a = softmax(V tanh(U x + W h) )`, LSTM on `a` (or `a ⊙ x`), head on `h`.
fn darqn_by_hand(w: &Weights, obs: &[[f64; OBS]], form: DarqnInput) -> Vec<Vec<f64>> {
    let (mut h, mut c) = (vec![0.0; D], vec![0.0; D]);
    let mut qs = Vec::new();
    for o in obs {
        let x = affine(&w.emb, o, Some(&w.emb_b));
        let pre: Vec<f64> = affine(&w.u, &x, Some(&w.u_b))
            .iter()
            .zip(affine(&w.w, &h, None))
            .map(|(a, b)| (a + b).tanh())
            .collect();
        let s = affine(&w.v, &pre, Some(&w.v_b));
        let z: f64 = s.iter().map(|v| v.exp()).sum();
        let a: Vec<f64> = s.iter().map(|v| v.exp() / z).collect();
        let input: Vec<f64> = match form {
            DarqnInput::Weights => a,
            DarqnInput::Weighted => a.iter().zip(&x).map(|(a, x)| a * x).collect(),
        };
        let gi = affine(&w.wih, &input, Some(&w.bih));
        let gh = affine(&w.whh, &h, Some(&w.bhh));
        let g: Vec<f64> = gi.iter().zip(&gh).map(|(a, b)| a + b).collect();
        for j in 0..D {
            let (i, f, gg, o) =
                (sigmoid(g[j]), sigmoid(g[D + j]), g[2 * D + j].tanh(), sigmoid(g[3 * D + j]));
            c[j] = f * c[j] + i * gg;
            h[j] = o * c[j].tanh();
        }
        let hidden: Vec<f64> =
            affine(&w.h1, &h, Some(&w.h1_b)).iter().map(|v| v.max(0.0)).collect();
        qs.push(affine(&w.h2, &hidden, Some(&w.h2_b)));
    }
    qs
}

fn observations() -> Vec<[f64; OBS]> {
    (0..L).map(|t| [0.3 * t as f64 - 0.5, (t as f64 * 1.7).sin()]).collect()
}

fn obs_tensor(obs: &[[f64; OBS]], device: &Device) -> Tensor<3> {
    let flat: Vec<f32> = obs.iter().flatten().map(|&x| x as f32).collect();
    Tensor::from_data(TensorData::new(flat, [1, obs.len(), OBS]), device)
}

fn host<const R: usize>(t: Tensor<R>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn darqn_matches_its_equations_in_both_forms_batched_and_stepwise() {
    let device = Device::flex();
    let w = weights();
    let state = state_dict(&w);
    let obs = observations();
    for form in [DarqnInput::Weights, DarqnInput::Weighted] {
        let cfg = DarqnConfig { d_model: D, obs_embed_per_dim: 8, input: form };
        let net = cfg.init(&spec(), 0, &device).load_torch(&state, &device).unwrap();
        let expected: Vec<f32> =
            darqn_by_hand(&w, &obs, form).into_iter().flatten().map(|x| x as f32).collect();
        let batched = host(net.forward(obs_tensor(&obs, &device)));
        let mut stepwise = Vec::new();
        let mut s = net.initial_state(&device);
        for t in 0..L {
            let (q, next) = net.act(obs_tensor(&obs[..=t], &device), s);
            s = next;
            stepwise.extend(host(q));
        }
        for (name, ours) in [("batched", batched), ("stepwise", stepwise)] {
            let diff = ours.iter().zip(&expected).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(diff < 1e-5, "{form:?} {name}: {diff} ({ours:?} vs {expected:?})");
        }
    }
    // The two forms differ: the reference's DARQN never sees the features' values.
    let q = |form| {
        let cfg = DarqnConfig { d_model: D, obs_embed_per_dim: 8, input: form };
        let net = cfg.init(&spec(), 0, &device).load_torch(&state, &device).unwrap();
        host(net.forward(obs_tensor(&obs, &device)))
    };
    assert_ne!(q(DarqnInput::Weights), q(DarqnInput::Weighted));
}

#[test]
fn darqn_ignores_padding_and_drqn_fills_it() {
    let device = Device::flex();
    let obs = obs_tensor(&observations(), &device);
    let valid =
        Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 1.0, 0.0, 0.0, 0.0], [1, L]), &device);
    let windows = Windows { obs: obs.clone(), prev_actions: None, valid: Some(valid) };
    let darqn = DarqnConfig { d_model: 4, obs_embed_per_dim: 8, input: DarqnInput::Weights }.init(
        &spec(),
        1,
        &device,
    );
    assert_eq!(host(darqn.forward_windows(windows.clone())), host(darqn.forward(obs.clone())));
    let drqn = DrqnConfig { d_model: 4, obs_embed_per_dim: 8 }.init(&spec(), 1, &device);
    let (filled, plain) = (host(drqn.forward_windows(windows)), host(drqn.forward(obs)));
    assert_eq!(filled[..2 * A], plain[..2 * A], "real positions are unchanged");
    // Padded positions all see the same (padding-valued) LSTM output: identical Q-vectors.
    assert_eq!(filled[2 * A..3 * A], filled[4 * A..5 * A]);
    assert_ne!(filled[2 * A..3 * A], plain[2 * A..3 * A]);
}

#[test]
fn adrqn_acting_with_recorded_actions_equals_the_shifted_training_pass() {
    let device = Device::flex();
    let net = AdrqnConfig { d_model: 4, obs_embed_per_dim: 8, reference_batch: 32 }.init(
        &spec(),
        2,
        &device,
    );
    let obs = observations();
    let actions = [1i64, 0, 1, 1, 0];
    // Training: previous actions shifted right; position 0 has none (the zero vector).
    let prev: Vec<i64> = std::iter::once(-1).chain(actions[..L - 1].iter().copied()).collect();
    let windows = Windows {
        obs: obs_tensor(&obs, &device),
        prev_actions: Some(Tensor::<2, Int>::from_data(TensorData::new(prev, [1, L]), &device)),
        valid: None,
    };
    let trained = host(net.forward_windows(windows));
    let mut s = net.initial_state(&device);
    let mut acted = Vec::new();
    for t in 0..L {
        let (q, next) = net.act(obs_tensor(&obs[..=t], &device), s);
        s = next;
        net.record_action(&mut s, actions[t] as usize);
        acted.extend(host(q));
    }
    // From step 1 on, both see the same previous actions; at step 0 acting sees action 0 where
    // training sees the zero vector (the reference's mismatch), so the first Q-vector differs.
    let diff =
        |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    assert!(diff(&trained[..A], &acted[..A]) > 1e-7);
    assert_eq!(s.prev_action, 0);
    // The state after step 0 differs too, so later steps are compared on a fresh pass that also
    // embeds action 0 at position 0.
    let prev0: Vec<i64> = std::iter::once(0).chain(actions[..L - 1].iter().copied()).collect();
    let windows0 = Windows {
        obs: obs_tensor(&obs, &device),
        prev_actions: Some(Tensor::<2, Int>::from_data(TensorData::new(prev0, [1, L]), &device)),
        valid: None,
    };
    assert!(diff(&host(net.forward_windows(windows0)), &acted) < 1e-5);
}
