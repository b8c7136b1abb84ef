//! Parity with the reference networks: a case (`CASE.json` + `CASE.pt`, the format of
//! `../shared/golden-networks/README.md`) is loaded into our network of the same kind and every
//! recorded output is recomputed and compared.

use crate::config::{BaselineOptions, ModelKind};
use crate::networks::CatalogueNetwork;
use crate::networks::{NetworkChoice, WithNetwork, with_network};
use anyhow::{Context, bail};
use burn::tensor::{Device, Int, Tensor, TensorData};
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::torch::{FromTorch, StateDict};
use dtqn_model::transformer::LayerOrder;
use dtqn_model::{DtqnConfig, InputSpec, ObsKind, QNetwork, QNetworkConfig, Windows};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The reference network a recorded case was made with (the fields shared by the forward-pass
/// cases of `../shared/golden-networks` and the update cases of `../shared/golden-updates`).
#[derive(Clone, Debug, Deserialize)]
pub struct CaseNetwork {
    /// `DTQN`, `ATTN`, `DQN`, `DRQN` or `ADRQN`.
    pub model: String,
    /// DTQN options (`gate`, `identity`, `pos`).
    #[serde(default)]
    pub variant: serde_json::Map<String, serde_json::Value>,
    /// Features per observation.
    pub obs_dim: usize,
    /// Discrete or continuous observations.
    pub discrete: bool,
    /// Embedding rows (discrete).
    #[serde(default)]
    pub vocab_size: Option<usize>,
    /// Actions.
    pub n_actions: usize,
    /// Token width.
    pub d_model: usize,
    /// Embedding width per feature.
    pub embed_per_obs_dim: usize,
    /// Attention heads.
    pub heads: usize,
    /// Transformer blocks.
    pub layers: usize,
    /// Context length.
    pub context_len: usize,
    /// Padding value of the inputs.
    pub padding_value: f32,
}

impl CaseNetwork {
    /// Our network of the same kind and sizes (`batch_size`: what ADRQN's reference parameter
    /// count depends on).
    pub fn choice(&self, batch_size: usize) -> anyhow::Result<NetworkChoice> {
        self.check_sizes()?;
        let model = ModelKind::parse(&self.model)?;
        let v = &self.variant;
        let gate = match v.get("gate").and_then(|g| g.as_str()) {
            None | Some("res") => GateKind::Residual,
            Some("gru") => GateKind::Gru,
            Some(other) => bail!("unknown gate `{other}` in the case"),
        };
        let identity = v.get("identity").and_then(serde_json::Value::as_bool).unwrap_or(false);
        let position = match v.get("pos") {
            None => PositionKind::Learned,
            Some(p) if p.as_str() == Some("sin") => PositionKind::Sinusoidal,
            Some(p) if p.as_i64() == Some(0) => PositionKind::None,
            Some(p) if p.as_i64() == Some(1) => PositionKind::Learned,
            Some(p) => bail!("unknown pos `{p}` in the case"),
        };
        Ok(NetworkChoice {
            model,
            network: DtqnConfig {
                d_model: self.d_model,
                n_heads: self.heads,
                n_layers: self.layers,
                obs_embed_per_dim: self.embed_per_obs_dim,
                dropout: 0.0,
                gate,
                layer_order: if identity { LayerOrder::IdentityMap } else { LayerOrder::PostNorm },
                position,
                ..DtqnConfig::default()
            },
            baselines: BaselineOptions::default(),
            batch_size,
        })
    }

    /// Refuses sizes no reference network has and that would exhaust memory (a case is data
    /// from outside: it must give an error, never a panic or an abort).
    fn check_sizes(&self) -> anyhow::Result<()> {
        let limits = [
            ("d_model", self.d_model, 1, 4096),
            ("heads", self.heads, 1, 256),
            ("layers", self.layers, 1, 64),
            ("n_actions", self.n_actions, 1, 10_000),
            ("obs_dim", self.obs_dim, 1, 10_000),
            ("embed_per_obs_dim", self.embed_per_obs_dim, 1, 1024),
            ("context_len", self.context_len, 1, 10_000),
            ("vocab_size", self.vocab_size.unwrap_or(1), 1, 1_000_000),
        ];
        for (name, v, lo, hi) in limits {
            if !(lo..=hi).contains(&v) {
                bail!("the case's {name} is {v}, outside {lo}..={hi}");
            }
        }
        if !self.d_model.is_multiple_of(self.heads) {
            bail!(
                "the case's d_model {} is not divisible by its heads {}",
                self.d_model,
                self.heads
            );
        }
        Ok(())
    }

    /// For discrete observations, that every value is a token of the vocabulary.
    pub fn check_inputs(&self, values: impl Iterator<Item = f32>) -> Result<(), String> {
        let Some(vocab) = self.vocab_size.filter(|_| self.discrete) else { return Ok(()) };
        for v in values {
            if !(v >= 0.0 && v.fract() == 0.0 && (v as usize) < vocab) {
                return Err(format!(
                    "observation value {v} is not a token of the vocabulary (0..{vocab})"
                ));
            }
        }
        Ok(())
    }

    /// The input layout, with windows of `context_len` steps.
    pub fn spec_with_context(&self, context_len: usize) -> anyhow::Result<InputSpec> {
        let obs_kind = if self.discrete {
            ObsKind::Discrete {
                vocab_size: self.vocab_size.context("a discrete case needs vocab_size")?,
            }
        } else {
            ObsKind::Continuous
        };
        Ok(InputSpec {
            obs_dim: self.obs_dim,
            obs_kind,
            n_actions: self.n_actions,
            context_len,
            pad_value: self.padding_value,
        })
    }
}

/// One recorded forward-pass case.
#[derive(Clone, Debug, Deserialize)]
pub struct ParityCase {
    /// The network.
    #[serde(flatten)]
    pub net: CaseNetwork,
    /// The total the reference prints.
    pub param_count: usize,
    /// `[B, L, obs_dim]` inputs.
    pub input: Vec<Vec<Vec<f32>>>,
    /// Real steps per row.
    pub episode_lengths: Vec<usize>,
    /// `[B, L, n_actions]` outputs.
    pub q_values: Vec<Vec<Vec<f32>>>,
    /// Row 1 truncated to its real steps.
    #[serde(default)]
    pub q_values_unpadded_row1: Option<Vec<Vec<Vec<f32>>>>,
    /// Per layer `[B, L, L]` head-averaged attention.
    #[serde(default)]
    pub attention_head_mean: Option<Vec<Vec<Vec<Vec<f32>>>>>,
    /// DRQN: row 0 one observation at a time.
    #[serde(default)]
    pub q_values_stepwise_row0: Option<Vec<Vec<f32>>>,
    /// ADRQN: actions `[B, L]`.
    #[serde(default)]
    pub actions: Option<Vec<Vec<i64>>>,
    /// Absolute tolerance.
    pub tolerance: f64,
}

/// One compared output.
#[derive(Clone, Debug, PartialEq)]
pub struct ParityLine {
    /// Which output.
    pub field: String,
    /// Largest absolute difference (for `param_count`: the count difference).
    pub max_abs_diff: f64,
    /// Allowed difference.
    pub tolerance: f64,
}

impl ParityLine {
    /// Whether the output agrees.
    pub fn ok(&self) -> bool {
        self.max_abs_diff <= self.tolerance
    }
}

impl std::fmt::Display for ParityLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let verdict = if self.ok() { "OK" } else { "FAIL" };
        write!(
            f,
            "{}: max_abs_diff={:.3e} tol={:.0e} {verdict}",
            self.field, self.max_abs_diff, self.tolerance
        )
    }
}

impl ParityCase {
    /// Reads `CASE.json`, checking that its arrays have the shapes its network implies.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text = crate::read_maybe_gz(path)?;
        let case: Self = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a parity case", path.display()))?;
        let bad = |what: &str| anyhow::anyhow!("{}: {what}", path.display());
        let (b, l) = (case.input.len(), case.input.first().map_or(0, Vec::len));
        if b == 0 || l == 0 {
            return Err(bad("the case has no input"));
        }
        let rows_ok = |v: &[Vec<Vec<f32>>], width: usize| {
            v.len() == b && v.iter().all(|r| r.len() == l && r.iter().all(|x| x.len() == width))
        };
        if !rows_ok(&case.input, case.net.obs_dim) || l > case.net.context_len {
            return Err(bad("`input` is not [B, L, obs_dim] with L ≤ context_len"));
        }
        if !rows_ok(&case.q_values, case.net.n_actions) {
            return Err(bad("`q_values` is not [B, L, n_actions] like the input"));
        }
        if case.episode_lengths.len() != b || case.episode_lengths.iter().any(|&n| n == 0 || n > l)
        {
            return Err(bad("`episode_lengths` does not give 1..=L real steps per input row"));
        }
        if b < 2 && case.q_values_unpadded_row1.is_some() {
            return Err(bad("`q_values_unpadded_row1` needs at least two input rows"));
        }
        if let Some(a) = &case.actions {
            if a.len() != b || a.iter().any(|r| r.len() != l) {
                return Err(bad("`actions` is not [B, L]"));
            }
            if a.iter().flatten().any(|&x| x < 0 || x as usize >= case.net.n_actions) {
                return Err(bad("`actions` holds an action outside 0..n_actions"));
            }
        }
        case.net
            .check_inputs(case.input.iter().flatten().flatten().copied())
            .map_err(|e| bad(&e))?;
        Ok(case)
    }

    /// The network this case was recorded from.
    pub fn choice(&self) -> anyhow::Result<NetworkChoice> {
        self.net.choice(self.input.len())
    }

    /// The input layout.
    pub fn spec(&self) -> anyhow::Result<InputSpec> {
        self.net.spec_with_context(self.net.context_len)
    }
}

pub(crate) fn flat3(v: &[Vec<Vec<f32>>]) -> (Vec<f32>, [usize; 3]) {
    let (b, l) = (v.len(), v.first().map_or(0, Vec::len));
    let d = v.first().and_then(|r| r.first()).map_or(0, Vec::len);
    (v.iter().flatten().flatten().copied().collect(), [b, l, d])
}

fn max_diff(ours: Vec<f32>, reference: &[f32]) -> f64 {
    if ours.len() != reference.len() {
        return f64::INFINITY;
    }
    ours.iter().zip(reference).map(|(a, b)| f64::from((a - b).abs())).fold(0.0, f64::max)
}

pub(crate) fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

struct ParityJob<'a> {
    case: &'a ParityCase,
    state: &'a StateDict,
    device: Device,
}

impl WithNetwork for ParityJob<'_> {
    type Output = anyhow::Result<Vec<ParityLine>>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        let (case, dev) = (self.case, &self.device);
        let net = net_cfg.init(&case.spec()?, 0, dev).load_torch(self.state, dev)?;
        let tol = case.tolerance;
        let mut lines = vec![ParityLine {
            field: "param_count".into(),
            max_abs_diff: (net.reference_param_count() as f64 - case.param_count as f64).abs(),
            tolerance: 0.0,
        }];
        let (x, [b, l, d]) = flat3(&case.input);
        let obs = Tensor::<3>::from_data(TensorData::new(x.clone(), [b, l, d]), dev);
        let valid: Vec<f32> = (0..b * l)
            .map(|i| if i % l < case.episode_lengths[i / l] { 1.0 } else { 0.0 })
            .collect();
        let prev_actions = case.actions.as_ref().map(|a| {
            let shifted: Vec<i64> = a
                .iter()
                .flat_map(|row| std::iter::once(-1).chain(row[..l - 1].iter().copied()))
                .collect();
            Tensor::<2, Int>::from_data(TensorData::new(shifted, [b, l]), dev)
        });
        let windows = Windows {
            obs: obs.clone(),
            prev_actions,
            valid: Some(Tensor::from_data(TensorData::new(valid, [b, l]), dev)),
        };
        let (q_ref, _) = flat3(&case.q_values);
        lines.push(ParityLine {
            field: "q_values".into(),
            max_abs_diff: max_diff(host(net.forward_windows(windows)), &q_ref),
            tolerance: tol,
        });
        if let Some(expected) = &case.q_values_unpadded_row1 {
            let n = case.episode_lengths[1];
            let row = obs.clone().slice([1..2, 0..n, 0..d]);
            let (e, _) = flat3(expected);
            lines.push(ParityLine {
                field: "q_values_unpadded_row1".into(),
                max_abs_diff: max_diff(host(net.forward(row.clone())), &e),
                tolerance: tol,
            });
            // The acting path (which may compute only the newest position) against the
            // recorded Q-values of row 1's last real step.
            let (q_act, _) = net.act(row, net.initial_state(dev));
            let a = case.net.n_actions;
            lines.push(ParityLine {
                field: "act_row1_last".into(),
                max_abs_diff: max_diff(host(q_act), &e[(n - 1) * a..n * a]),
                tolerance: tol,
            });
        }
        if let Some(expected) = &case.attention_head_mean {
            let (_, weights) = net.forward_with_attention(obs.clone());
            let means = dtqn_model::attention::head_mean(&weights);
            for (i, e) in expected.iter().enumerate() {
                let ours = means.get(i).map(|w| host(w.clone())).unwrap_or_default();
                let (e, _) = flat3(e);
                lines.push(ParityLine {
                    field: format!("attention_head_mean[{i}]"),
                    max_abs_diff: max_diff(ours, &e),
                    tolerance: tol,
                });
            }
        }
        if let Some(expected) = &case.q_values_stepwise_row0 {
            let mut state = net.initial_state(dev);
            let mut ours = Vec::new();
            for t in 0..case.episode_lengths[0].min(expected.len()) {
                let hist = obs.clone().slice([0..1, 0..t + 1, 0..d]);
                let (q, next) = net.act(hist, state);
                state = next;
                ours.extend(host(q));
            }
            let e: Vec<f32> = expected.iter().flatten().copied().collect();
            lines.push(ParityLine {
                field: "q_values_stepwise_row0".into(),
                max_abs_diff: max_diff(ours, &e),
                tolerance: tol,
            });
        }
        Ok(lines)
    }
}

/// The weights beside a case file: `X.json` or `X.json.gz` → `X.pt`, or `X.pt.gz` if only
/// that exists.
pub fn weights_path(case: &Path) -> PathBuf {
    let name = case.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.trim_end_matches(".gz").trim_end_matches(".json");
    let plain = case.with_file_name(format!("{stem}.pt"));
    let gz = case.with_file_name(format!("{stem}.pt.gz"));
    if !plain.exists() && gz.exists() { gz } else { plain }
}

/// Runs one case on `device`: every recorded output, compared.
pub fn run_case(case_path: &Path, device: &Device) -> anyhow::Result<Vec<ParityLine>> {
    let case = ParityCase::load(case_path)?;
    let pt = weights_path(case_path);
    let state = crate::load_state_dict(&pt)?;
    with_network(&case.choice()?, ParityJob { case: &case, state: &state, device: device.clone() })
}

/// Expands directories and `INDEX.json` files into the case files they list.
pub fn expand_cases(paths: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    #[derive(Deserialize)]
    struct Index {
        cases: Vec<String>,
    }
    let mut out = Vec::new();
    for p in paths {
        let index = if p.is_dir() { Some(p.join("INDEX.json")) } else { None };
        let index =
            index.or_else(|| (p.file_name().is_some_and(|n| n == "INDEX.json")).then(|| p.clone()));
        let Some(index) = index else {
            out.push(p.clone());
            continue;
        };
        let dir = index.parent().map(Path::to_path_buf).unwrap_or_default();
        let list: Index = serde_json::from_str(&crate::read_maybe_gz(&index)?)
            .with_context(|| format!("{}: not a case index", index.display()))?;
        for name in list.cases {
            let plain = dir.join(format!("{name}.json"));
            let gz = dir.join(format!("{name}.json.gz"));
            out.push(if !plain.exists() && gz.exists() { gz } else { plain });
        }
    }
    Ok(out)
}
