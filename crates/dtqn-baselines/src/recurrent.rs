//! The LSTM baselines: DRQN, ADRQN (previous action embedded) and DARQN (soft attention over
//! the embedding, conditioned on the LSTM state). One module, three configurations.

use crate::head::QHead;
use crate::lstm::{Lstm, LstmCarry};
use burn::module::Module;
use burn::nn::{Embedding, Linear};
use burn::tensor::activation::{softmax, tanh};
use burn::tensor::{Device, Int, Tensor, TensorData};
use dtqn_model::embedding::ObservationEmbedding;
use dtqn_model::init::{self, ParamRng, param_rng};
use dtqn_model::torch::{FromTorch, StateDict, TorchError};
use dtqn_model::{InputSpec, QNetwork, QNetworkConfig, Windows};
use serde::{Deserialize, Serialize};

/// Width of ADRQN's action embedding (the reference's `Embedding(A, 8)`).
pub const ACTION_EMBED: usize = 8;

/// What DARQN's LSTM receives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DarqnInput {
    /// The attention weights themselves (what the reference feeds, and what fig5 ran).
    #[default]
    Weights,
    /// The attention-weighted features `a_t ⊙ x_t` (Sorokin et al. 2015).
    Weighted,
}

/// DRQN sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DrqnConfig {
    /// Embedding and LSTM width.
    pub d_model: usize,
    /// Embedding width per discrete feature.
    pub obs_embed_per_dim: usize,
}

/// ADRQN sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdrqnConfig {
    /// Observation embedding width (the LSTM is `d_model + 8` wide).
    pub d_model: usize,
    /// Embedding width per discrete feature.
    pub obs_embed_per_dim: usize,
    /// Batch size the reference's non-trainable `zero_action` tensor is shaped for (it is
    /// counted in the printed parameter total).
    pub reference_batch: usize,
}

/// DARQN sizes and form.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DarqnConfig {
    /// Embedding and LSTM width.
    pub d_model: usize,
    /// Embedding width per discrete feature.
    pub obs_embed_per_dim: usize,
    /// What the LSTM receives.
    pub input: DarqnInput,
}

/// DARQN's soft attention `a_t = softmax(V tanh(U x_t + W h_{t−1}))` over the `d` features.
#[derive(Module, Debug)]
pub struct SoftAttention {
    /// `U` (with bias).
    pub input: Linear,
    /// `W` (no bias), applied to the previous hidden state.
    pub hidden: Linear,
    /// `V` (with bias).
    pub score: Linear,
    /// What the LSTM receives.
    #[module(skip)]
    pub form: DarqnInput,
}

impl SoftAttention {
    fn new(rng: &mut ParamRng, d: usize, form: DarqnInput, device: &Device) -> Self {
        Self {
            input: init::linear(rng, d, d, true, device),
            hidden: init::linear(rng, d, d, false, device),
            score: init::linear(rng, d, d, true, device),
            form,
        }
    }

    /// The attention weights `[B, d]` for features `x` `[B, d]` given the previous `h`.
    pub fn weights(&self, x: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let s = self.score.forward(tanh(self.input.forward(x) + self.hidden.forward(h)));
        softmax(s, 1)
    }

    /// What the LSTM receives at this step.
    pub fn lstm_input(&self, x: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let a = self.weights(x.clone(), h);
        match self.form {
            DarqnInput::Weights => a,
            DarqnInput::Weighted => a * x,
        }
    }
}

/// Embedding → (previous-action embedding ⊕) → (soft attention →) LSTM → head.
///
/// Training windows start from a zero state; with `fill_padding`, the LSTM outputs at padded
/// positions are replaced by the padding value before the head, as the reference's packed pass
/// does (DARQN's reference ignores episode lengths, so it does not fill). Acting carries the
/// state through the whole episode, one observation at a time.
#[derive(Module, Debug)]
pub struct RecurrentQNet {
    /// Observation embedding.
    pub embedding: ObservationEmbedding,
    /// ADRQN's previous-action embedding.
    pub action_embedding: Option<Embedding>,
    /// DARQN's soft attention.
    pub attention: Option<SoftAttention>,
    /// The LSTM.
    pub lstm: Lstm,
    /// Output head.
    pub head: QHead,
    /// Padding value written into padded LSTM outputs.
    #[module(skip)]
    pub pad_value: f32,
    /// Whether padded outputs are filled (DRQN, ADRQN).
    #[module(skip)]
    pub fill_padding: bool,
    /// Scalars the reference counts beyond our parameters (ADRQN's `zero_action`).
    #[module(skip)]
    pub reference_extra: usize,
    /// Context length of the training windows.
    #[module(skip)]
    pub context_len: usize,
    /// Number of actions.
    #[module(skip)]
    pub n_actions: usize,
}

/// The acting state: LSTM hidden and cell vectors, and the previous action (ADRQN).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecurrentState {
    /// Hidden state (empty = zeros).
    pub h: Vec<f32>,
    /// Cell state (empty = zeros).
    pub c: Vec<f32>,
    /// The previous action. At an episode's start it is action 0, as the reference's acting
    /// does (training uses a zero vector there: a train/act mismatch kept from the reference).
    pub prev_action: u32,
}

struct Parts {
    action_embed: bool,
    attention: Option<DarqnInput>,
    fill_padding: bool,
    reference_extra: usize,
}

fn build(
    spec: &InputSpec,
    d: usize,
    per_dim: usize,
    parts: Parts,
    seed: u64,
    device: &Device,
) -> RecurrentQNet {
    let rng = &mut param_rng(seed);
    let embedding = ObservationEmbedding::new(spec, per_dim, d, rng, device);
    let action_embedding =
        parts.action_embed.then(|| init::embedding(rng, spec.n_actions, ACTION_EMBED, device));
    let attention = parts.attention.map(|form| SoftAttention::new(rng, d, form, device));
    let width = if parts.action_embed { d + ACTION_EMBED } else { d };
    RecurrentQNet {
        embedding,
        action_embedding,
        attention,
        lstm: Lstm::new(rng, width, width, device),
        head: QHead::new(rng, width, d, spec.n_actions, device),
        pad_value: spec.pad_value,
        fill_padding: parts.fill_padding,
        reference_extra: parts.reference_extra,
        context_len: spec.context_len,
        n_actions: spec.n_actions,
    }
}

impl QNetworkConfig for DrqnConfig {
    type Network = RecurrentQNet;

    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> RecurrentQNet {
        let parts =
            Parts { action_embed: false, attention: None, fill_padding: true, reference_extra: 0 };
        build(spec, self.d_model, self.obs_embed_per_dim, parts, seed, device)
    }
}

impl QNetworkConfig for AdrqnConfig {
    type Network = RecurrentQNet;

    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> RecurrentQNet {
        let parts = Parts {
            action_embed: true,
            attention: None,
            fill_padding: true,
            reference_extra: self.reference_batch * ACTION_EMBED,
        };
        build(spec, self.d_model, self.obs_embed_per_dim, parts, seed, device)
    }
}

impl QNetworkConfig for DarqnConfig {
    type Network = RecurrentQNet;

    fn init(&self, spec: &InputSpec, seed: u64, device: &Device) -> RecurrentQNet {
        let parts = Parts {
            action_embed: false,
            attention: Some(self.input),
            fill_padding: false,
            reference_extra: 0,
        };
        build(spec, self.d_model, self.obs_embed_per_dim, parts, seed, device)
    }
}

impl RecurrentQNet {
    /// LSTM inputs `[B, L, width]`: the embedding, with the previous-action embedding appended
    /// for ADRQN (`prev_actions` `-1` or absent = the zero vector).
    fn inputs(&self, obs: Tensor<3>, prev_actions: Option<Tensor<2, Int>>) -> Tensor<3> {
        let x = self.embedding.forward(obs);
        let Some(table) = &self.action_embedding else { return x };
        let [b, l, _] = x.dims();
        let device = x.device();
        let a = match prev_actions {
            Some(a) => {
                let present = a.clone().greater_equal_elem(0).float().reshape([b, l, 1]);
                table.forward(a.clamp_min(0)) * present
            }
            None => Tensor::zeros([b, l, ACTION_EMBED], &device),
        };
        Tensor::cat(vec![x, a], 2)
    }

    /// LSTM outputs `[B, L, width]` from `carry`, one step at a time. Each step embeds its own
    /// observation: slicing the (untracked) inputs costs nothing in the backward pass, whereas
    /// slicing an embedded `[B, L, ·]` sequence would make every step's gradient a zero-padded
    /// copy of the whole sequence.
    fn recur(
        &self,
        obs: Tensor<3>,
        prev_actions: Option<Tensor<2, Int>>,
        mut carry: LstmCarry,
    ) -> (Tensor<3>, LstmCarry) {
        let [b, l, f] = obs.dims();
        let g4 = 4 * self.lstm.hidden();
        let mut outs = Vec::with_capacity(l);
        for t in 0..l {
            let prev = prev_actions.as_ref().map(|a| a.clone().slice([0..b, t..t + 1]));
            let x = self.inputs(obs.clone().slice([0..b, t..t + 1, 0..f]), prev);
            let w = x.dims()[2];
            let x = x.reshape([b, w]);
            let input = match &self.attention {
                Some(att) => att.lstm_input(x, carry.h.clone()),
                None => x,
            };
            let gates = self.lstm.input_gates(input.unsqueeze_dim(1)).reshape([b, g4]);
            carry = self.lstm.step(gates, carry);
            outs.push(carry.h.clone().unsqueeze_dim::<3>(1));
        }
        (Tensor::cat(outs, 1), carry)
    }

    fn run(&self, windows: Windows) -> Tensor<3> {
        let [b, _, _] = windows.obs.dims();
        let carry = LstmCarry::zeros(b, self.lstm.hidden(), &windows.obs.device());
        let (mut out, _) = self.recur(windows.obs, windows.prev_actions, carry);
        if let (true, Some(valid)) = (self.fill_padding, windows.valid) {
            let [b, l, w] = out.dims();
            let valid = valid.reshape([b, l, 1]);
            let pad = valid.clone().neg().add_scalar(1.0).mul_scalar(self.pad_value);
            out = out * valid.expand([b, l, w]) + pad.expand([b, l, w]);
        }
        self.head.forward(out)
    }

    fn carry_from(&self, state: &RecurrentState, device: &Device) -> LstmCarry {
        let h = self.lstm.hidden();
        if state.h.is_empty() {
            return LstmCarry::zeros(1, h, device);
        }
        let t = |v: &Vec<f32>| Tensor::from_data(TensorData::new(v.clone(), [1, h]), device);
        LstmCarry { h: t(&state.h), c: t(&state.c) }
    }
}

fn host(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 state")
}

impl QNetwork for RecurrentQNet {
    type State = RecurrentState;

    /// All positions real; ADRQN sees no previous actions (zero vectors).
    fn forward(&self, obs: Tensor<3>) -> Tensor<3> {
        self.run(Windows::obs(obs))
    }

    fn forward_windows(&self, windows: Windows) -> Tensor<3> {
        self.run(windows)
    }

    fn acts_every_step(&self) -> bool {
        true
    }

    fn record_action(&self, state: &mut RecurrentState, action: usize) {
        state.prev_action = action as u32;
    }

    fn initial_state(&self, _device: &Device) -> RecurrentState {
        RecurrentState::default()
    }

    fn act(&self, history: Tensor<3>, state: RecurrentState) -> (Tensor<1>, RecurrentState) {
        let [_, l, d] = history.dims();
        let device = history.device();
        let last = history.slice([0..1, l - 1..l, 0..d]);
        let prev = self.action_embedding.as_ref().map(|_| {
            Tensor::<2, Int>::from_data(
                TensorData::new(vec![state.prev_action as i64], [1, 1]),
                &device,
            )
        });
        let (out, carry) = self.recur(last, prev, self.carry_from(&state, &device));
        let q = self.head.forward(out).reshape([self.n_actions]);
        let next =
            RecurrentState { h: host(carry.h), c: host(carry.c), prev_action: state.prev_action };
        (q, next)
    }

    fn context_len(&self) -> usize {
        self.context_len
    }

    fn n_actions(&self) -> usize {
        self.n_actions
    }

    fn reference_param_count(&self) -> usize {
        self.num_params() + self.reference_extra
    }
}

impl FromTorch for RecurrentQNet {
    /// Names as in the reference's `DRQN`/`ADRQN`/`DARQN` (`obs_embed`, `action_embed`,
    /// `lstm`, `ffn.0/2`; DARQN's attention as `attention.input`, `.hidden`, `.score`, which no
    /// reference file carries: its DARQN is only tested by hand).
    fn load_torch(self, state: &StateDict, device: &Device) -> Result<Self, TorchError> {
        let action_embedding = match self.action_embedding {
            Some(e) => Some(state.embedding(&e, "action_embed", device)?),
            None => None,
        };
        let attention = match self.attention {
            Some(a) => Some(SoftAttention {
                input: state.linear(&a.input, "attention.input", device)?,
                hidden: state.linear_named(&a.hidden, "attention.hidden.weight", None, device)?,
                score: state.linear(&a.score, "attention.score", device)?,
                form: a.form,
            }),
            None => None,
        };
        Ok(Self {
            embedding: self.embedding.load_torch(state, "obs_embed", device)?,
            action_embedding,
            attention,
            lstm: self.lstm.load_torch(state, "lstm", device)?,
            head: self.head.load_torch(state, "ffn", device)?,
            ..self
        })
    }
}
