//! The run configuration: one TOML document, resolved from a preset (or the paper's defaults for
//! the domain), an optional config file and command-line flags, in that order.

use crate::device::DeviceChoice;
pub use crate::networks::ModelKind;
use crate::schedule::ScheduleKind;
use anyhow::{Context, bail};
use dtqn_baselines::DarqnInput;
use dtqn_envs::{EnvConfig, make_env, registry::canonical_name};
use dtqn_model::DtqnConfig;
use serde::{Deserialize, Serialize};

/// How the random prefill is stored.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PrefillMode {
    /// Exactly the windows the reference's `prepopulate` stores for the network's family
    /// ([`ModelKind::reference_prefill_layout`]), then a fresh episode for training, as the
    /// reference resets its environment and contexts after prefill.
    #[default]
    Reference,
    /// Windows laid out as in training, and the open prefill episode carried on into training
    /// (this project's behaviour before it matched the reference; docs/REPRODUCTION.md).
    Aligned,
}

/// Replay, optimisation and loss settings (REFERENCE-BEHAVIOUR §4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Uniform-random steps stored before training (not counted in `steps`).
    pub prefill_steps: u64,
    /// How the prefill windows are laid out (`reference` or `aligned`).
    pub prefill: PrefillMode,
    /// Windows per batch.
    pub batch_size: usize,
    /// Context length k.
    pub context_len: usize,
    /// Windows the replay buffer holds (one per environment step).
    pub buffer_capacity: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Adam ε (PyTorch's 1e-8; burn's default is 1e-5).
    pub adam_epsilon: f32,
    /// Discount γ.
    pub gamma: f32,
    /// Global gradient-norm clip.
    pub max_grad_norm: f32,
    /// Steps between hard copies of the policy into the target network (also at step 0).
    pub target_update_period: u64,
    /// `true`: the loss covers every position's Q-value (the paper's intermediate Q-value
    /// prediction); `false`: the last position only (the reference's `--history` ablation).
    pub intermediate_q: bool,
    /// Exclude padded positions from the loss (the reference includes them with target 0).
    pub mask_padding: bool,
    /// Also sample the `k − 1` windows that slide past each ended episode's end, so that an
    /// episode's last transitions are in as many windows (`k`) as its middle ones; the
    /// reference's one window per step puts the final (rewarding) transition in only one.
    pub tail_windows: bool,
    /// On burn-flex, compute the loss gradients with the network's fused CPU passes where it
    /// has them (DTQN with residual combine and no dropout): the same math as autodiff, faster.
    /// `false` always uses burn's autodiff.
    pub fused_cpu_update: bool,
    /// Flush subnormal floats to zero on the training thread (x86-64's FTZ and DAZ; see
    /// `crate::denormals`): values below 1.2e-38 become 0 instead of slowing every operation
    /// on them down. `false` keeps IEEE gradual underflow, as PyTorch does by default.
    pub flush_denormals: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            prefill_steps: 50_000,
            prefill: PrefillMode::Reference,
            batch_size: 32,
            context_len: 50,
            buffer_capacity: 500_000,
            lr: 3e-4,
            adam_epsilon: 1e-8,
            gamma: 0.99,
            max_grad_norm: 1.0,
            target_update_period: 10_000,
            intermediate_q: true,
            mask_padding: false,
            tail_windows: false,
            fused_cpu_update: true,
            flush_denormals: true,
        }
    }
}

/// The ε-greedy schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExplorationConfig {
    /// `geometric` (the reference's "LinearAnneal") or `linear`.
    pub schedule: ScheduleKind,
    /// ε at step 0.
    pub start: f64,
    /// Final ε.
    pub end: f64,
    /// Schedule "duration" D in steps; absent = `steps / 10` as in the reference.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duration: Option<u64>,
    /// Action repeat of the random steps (prefill and the ε draws): the probability that a
    /// random step takes the episode's previous action instead of a uniform one, so random
    /// episodes walk in runs (a run of repeats lasts about `1 / (1 − repeat)` steps). 0, the
    /// reference's uniform draws, by default; not in the reference or the paper
    /// (docs/REPRODUCTION.md, "Options the reference does not have").
    #[serde(skip_serializing_if = "is_zero")]
    pub repeat: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl ExplorationConfig {
    /// A truly linear schedule from `start` to `end` over `duration` steps.
    pub fn linear(start: f64, end: f64, duration: u64) -> Self {
        Self { schedule: ScheduleKind::Linear, start, end, duration: Some(duration), repeat: 0.0 }
    }

    /// ε fixed at `eps` for the whole run.
    pub fn constant(eps: f64) -> Self {
        Self::linear(eps, eps, 1)
    }
}

impl Default for ExplorationConfig {
    fn default() -> Self {
        Self {
            schedule: ScheduleKind::Geometric,
            start: 1.0,
            end: 0.1,
            duration: None,
            repeat: 0.0,
        }
    }
}

/// Evaluation protocol (REFERENCE-BEHAVIOUR §4.7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Steps between evaluations (also at step 0).
    pub period: u64,
    /// Greedy episodes per evaluation.
    pub episodes: usize,
    /// Step cap of an evaluation episode on domains without a time limit; absent =
    /// `100 × context_len` (5,000) as in the reference.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_steps_without_limit: Option<u64>,
    /// Evaluations in the running means of the `mean_*` columns.
    pub running_mean_window: usize,
    /// Updates in the means that `losses.csv` logs at each evaluation (the reference's 100: the
    /// mean of the last 100 updates, or of all so far while fewer were done).
    pub loss_window: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            period: 5_000,
            episodes: 10,
            max_steps_without_limit: None,
            running_mean_window: 10,
            loss_window: 100,
        }
    }
}

/// Checkpoint frequency.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckpointConfig {
    /// Write a checkpoint every this many evaluations (1 = every evaluation).
    pub every_evals: u64,
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        Self { every_evals: 1 }
    }
}

/// Everything that defines a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// Seed of every random stream (networks, replay sampling, exploration, both environments).
    pub seed: u64,
    /// Training steps after prefill (one environment step and one gradient step each).
    pub steps: u64,
    /// Backend.
    #[serde(default)]
    pub device: DeviceChoice,
    /// Network family.
    #[serde(default)]
    pub model: ModelKind,
    /// Domain.
    pub env: EnvConfig,
    /// Network sizes and DTQN variants (`[network]`, also read as `[dtqn]`). The baselines
    /// take `d_model`, `obs_embed_per_dim` and (ATTN) `n_heads` and `position` from it.
    #[serde(default, alias = "dtqn")]
    pub network: DtqnConfig,
    /// Options of the baseline networks.
    #[serde(default)]
    pub baselines: BaselineOptions,
    /// Replay, optimiser, loss.
    #[serde(default)]
    pub train: TrainConfig,
    /// ε schedule.
    #[serde(default)]
    pub exploration: ExplorationConfig,
    /// Evaluation protocol.
    #[serde(default)]
    pub eval: EvalConfig,
    /// Checkpoints.
    #[serde(default)]
    pub checkpoint: CheckpointConfig,
}

/// Options only some baselines read.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaselineOptions {
    /// What DARQN's LSTM receives: the attention `weights` (the reference, default) or the
    /// `weighted` features (Sorokin et al.).
    pub darqn_input: DarqnInput,
}

/// A run configuration with every default filled in and every value checked: what a run trains
/// with. Only [`RunConfig::resolve`] makes one; it reads as the [`RunConfig`] it holds.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvedConfig {
    config: RunConfig,
    epsilon_duration: u64,
    eval_step_cap: u64,
}

impl ResolvedConfig {
    /// The ε schedule's duration D in steps.
    pub fn epsilon_duration(&self) -> u64 {
        self.epsilon_duration
    }

    /// The step cap of an evaluation episode on a domain without a time limit.
    pub fn eval_step_cap(&self) -> u64 {
        self.eval_step_cap
    }

    /// The plain configuration (every field filled in), for changing and resolving again.
    pub fn into_config(self) -> RunConfig {
        self.config
    }
}

impl std::ops::Deref for ResolvedConfig {
    type Target = RunConfig;
    fn deref(&self) -> &RunConfig {
        &self.config
    }
}

/// The paper's configuration for a domain: its hyperparameters with the paper's `d_model` for
/// the domain (the environment registry's, REFERENCE-BEHAVIOUR §1.3), 128 for domains the paper
/// did not run.
pub fn paper_config(env_name: &str) -> anyhow::Result<RunConfig> {
    let name = canonical_name(env_name)?;
    let d_model = dtqn_envs::registry::paper_d_model(&name).unwrap_or(128);
    Ok(RunConfig {
        seed: 1,
        steps: 2_000_000,
        device: DeviceChoice::Flex,
        model: ModelKind::Dtqn,
        env: EnvConfig::new(name),
        network: DtqnConfig { d_model, ..DtqnConfig::default() },
        baselines: BaselineOptions::default(),
        train: TrainConfig::default(),
        exploration: ExplorationConfig::default(),
        eval: EvalConfig::default(),
        checkpoint: CheckpointConfig::default(),
    })
}

/// This machine's memory (`MemTotal` of `/proc/meminfo`; 64 GB where that cannot be read).
fn machine_memory_bytes() -> f64 {
    crate::fs::proc_kb("/proc/meminfo", "MemTotal").map_or(64.0 * 2f64.powi(30), |kb| kb * 1024.0)
}

fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// What a config file may hold: every field of [`RunConfig`], each optional (the sections
/// default field by field), so that a file can be checked against the schema on its own.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // read only for its errors
struct PartialConfig {
    seed: Option<u64>,
    steps: Option<u64>,
    device: Option<DeviceChoice>,
    model: Option<ModelKind>,
    env: Option<PartialEnv>,
    #[serde(alias = "dtqn")]
    network: Option<DtqnConfig>,
    baselines: Option<BaselineOptions>,
    train: Option<TrainConfig>,
    exploration: Option<ExplorationConfig>,
    eval: Option<EvalConfig>,
    checkpoint: Option<CheckpointConfig>,
}

/// [`EnvConfig`] with its name optional (a file may change only the time limit).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)] // read only for its errors
struct PartialEnv {
    name: Option<String>,
    time_limit: Option<u32>,
}

impl RunConfig {
    /// Overlays a TOML document (`text`, read from `origin`) on this config.
    pub fn overlay_toml(&self, text: &str, origin: &str) -> anyhow::Result<Self> {
        // Checked on its own first, so that a wrong type or an unknown field is reported at its
        // line of the user's file, not of the merged document.
        toml::from_str::<PartialConfig>(text).with_context(|| format!("config {origin}"))?;
        let mut over: toml::Table =
            toml::from_str(text).with_context(|| format!("config {origin}"))?;
        if let Some(section) = over.remove("dtqn") {
            if over.contains_key("network") {
                bail!("config {origin}: give either [network] or its old name [dtqn], not both");
            }
            over.insert("network".into(), section);
        }
        let mut base = toml::Table::try_from(self).context("serialising the base config")?;
        merge(&mut base, over);
        let merged = toml::to_string(&base).context("serialising the merged config")?;
        toml::from_str(&merged).with_context(|| format!("config {origin}"))
    }

    /// Parses a complete config (as written to a run's `config.toml`).
    pub fn from_toml(text: &str, origin: &str) -> anyhow::Result<Self> {
        toml::from_str(text).with_context(|| format!("config {origin}"))
    }

    /// The config as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("configs serialise")
    }

    /// Fills every "absent = default" field with its value and checks every value, so that the
    /// written `config.toml` states everything the run used. Resolving a resolved config changes
    /// nothing.
    pub fn resolve(mut self) -> anyhow::Result<ResolvedConfig> {
        let env = make_env(&self.env)?;
        self.env.name = canonical_name(&self.env.name)?;
        self.env.time_limit = Some(env.spec().max_episode_steps.unwrap_or(0));
        let epsilon_duration = *self.exploration.duration.get_or_insert((self.steps / 10).max(1));
        if self.model == ModelKind::Dqn {
            // DQN learns from single transitions: its buffer holds windows of one step.
            self.train.context_len = 1;
        }
        let eval_step_cap = *self
            .eval
            .max_steps_without_limit
            .get_or_insert(100u64.saturating_mul(self.train.context_len as u64));
        self.validate()?;
        let obs_dim = env.spec().observation.dim();
        let need = self.memory_estimate(obs_dim, env.spec().n_actions);
        let have = machine_memory_bytes();
        if need.is_nan() || need > have {
            bail!(
                "invalid config: the run would need about {:.1} GB of memory (replay buffer, \
                 networks, optimizer state and one batch's activations), more than this machine's \
                 {:.1} GB; lower train.buffer_capacity, train.context_len, train.batch_size or the \
                 network's sizes",
                need / 1e9,
                have / 1e9
            );
        }
        Ok(ResolvedConfig { config: self, epsilon_duration, eval_step_cap })
    }

    /// A rough upper estimate of the bytes a run needs: the replay buffer (each step once), the
    /// policy, target, gradients and Adam's two moments, and the activations of one batch
    /// through every block (attention weights included), in `f32`.
    pub fn memory_estimate(&self, obs_dim: usize, n_actions: usize) -> f64 {
        // In f64: hostile sizes give a huge estimate (or infinity), never an overflow.
        let t = &self.train;
        let n = &self.network;
        let f = |x: usize| x as f64;
        let (k, b, d) = (f(t.context_len), f(t.batch_size), f(n.d_model));
        let (layers, heads, e) = (f(n.n_layers), f(n.n_heads), f(n.obs_embed_per_dim));
        let replay = (f(t.buffer_capacity) + k) * (8.0 * f(obs_dim) + 18.0);
        let embed = f(obs_dim) * e * d + 256.0 * e;
        let params = embed + k * d + layers * (12.0 * d * d + k * k) + d * d + d * f(n_actions);
        let weights = 5.0 * 4.0 * params;
        let activations = 4.0 * 3.0 * b * k * layers * (16.0 * d + 2.0 * heads * k);
        replay + weights + activations
    }

    fn validate(&self) -> anyhow::Result<()> {
        let t = &self.train;
        let check = |ok: bool, what: &str| {
            if ok { Ok(()) } else { Err(anyhow::anyhow!("invalid config: {what}")) }
        };
        check(self.steps >= 1, "steps must be at least 1")?;
        check(t.batch_size >= 1, "train.batch_size must be at least 1")?;
        check(t.context_len >= 1, "train.context_len must be at least 1")?;
        check(
            t.buffer_capacity >= t.batch_size,
            "train.buffer_capacity must be at least train.batch_size",
        )?;
        check(
            t.lr > 0.0 && (t.lr as f32).is_finite(),
            "train.lr must be positive and fit a 32-bit float (at most 3.4e38)",
        )?;
        check(
            t.adam_epsilon > 0.0 && t.adam_epsilon.is_finite(),
            "train.adam_epsilon must be positive and finite",
        )?;
        check((0.0..=1.0).contains(&t.gamma), "train.gamma must be in [0, 1]")?;
        check(
            t.max_grad_norm > 0.0 && t.max_grad_norm.is_finite(),
            "train.max_grad_norm must be positive and finite",
        )?;
        check(t.target_update_period >= 1, "train.target_update_period must be at least 1")?;
        let e = &self.exploration;
        check(
            (0.0..=1.0).contains(&e.start) && (0.0..=1.0).contains(&e.end),
            "exploration.start and end must be in [0, 1]",
        )?;
        check((0.0..1.0).contains(&e.repeat), "exploration.repeat must be in [0, 1)")?;
        check(self.eval.period >= 1, "eval.period must be at least 1")?;
        check(self.eval.episodes >= 1, "eval.episodes must be at least 1")?;
        check(self.eval.running_mean_window >= 1, "eval.running_mean_window must be at least 1")?;
        check(self.eval.loss_window >= 1, "eval.loss_window must be at least 1")?;
        check(
            self.eval.max_steps_without_limit != Some(0),
            "eval.max_steps_without_limit must be at least 1",
        )?;
        check(self.checkpoint.every_evals >= 1, "checkpoint.every_evals must be at least 1")?;
        self.network.validate().map_err(|e| anyhow::anyhow!("invalid config: network: {e}"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_defaults_per_domain() {
        let c = paper_config("Memory-5-v0").unwrap().resolve().unwrap();
        assert_eq!(c.network.d_model, 128);
        assert_eq!(c.env.time_limit, Some(50));
        assert_eq!(c.exploration.duration, Some(200_000));
        assert_eq!(c.eval.max_steps_without_limit, Some(5_000));
        assert_eq!((c.epsilon_duration(), c.eval_step_cap()), (200_000, 5_000));
        assert_eq!(paper_config("heavenhell").unwrap().network.d_model, 64);
        // Resolving again changes nothing, and what was resolved is what the file states.
        let again = c.clone().into_config().resolve().unwrap();
        assert_eq!(again, c);
        assert_eq!(RunConfig::from_toml(&c.to_toml(), "t").unwrap(), *c);
    }

    #[test]
    fn action_repeat_is_off_unless_asked_and_checked() {
        let plain = paper_config("heavenhell").unwrap();
        assert_eq!(plain.exploration.repeat, 0.0);
        // Off: config.toml is what it was before the option (runs made then still match a plan).
        assert!(!plain.to_toml().contains("repeat"), "{}", plain.to_toml());
        let mut on = plain.clone();
        on.exploration.repeat = 0.5;
        assert_eq!(RunConfig::from_toml(&on.to_toml(), "t").unwrap(), on);
        on.exploration.repeat = 1.0;
        let err = on.resolve().unwrap_err().to_string();
        assert!(err.contains("exploration.repeat must be in [0, 1)"), "{err}");
    }

    #[test]
    fn every_domain_name_and_alias_resolves_to_a_run() {
        for info in dtqn_envs::list_envs() {
            for name in std::iter::once(&info.name).chain(info.aliases) {
                let c = paper_config(name).unwrap().resolve().unwrap();
                assert_eq!(c.env.name, info.name, "{name}");
            }
        }
        assert_eq!(paper_config("DiscreteCarFlag-v0").unwrap().network.d_model, 64);
        assert_eq!(paper_config("gv_memory.9x9.yaml").unwrap().network.d_model, 128);
    }

    #[test]
    fn overlay_changes_only_what_it_names_and_rejects_typos() {
        let base = paper_config("heavenhell").unwrap();
        let c = base.overlay_toml("[train]\nlr = 0.001\n", "x.toml").unwrap();
        assert_eq!(c.train.lr, 0.001);
        assert_eq!(c.train.batch_size, 32);
        let err = base.overlay_toml("[train]\nlrr = 0.001\n", "x.toml").unwrap_err();
        assert!(format!("{err:#}").contains("lrr"), "{err:#}");
        assert!(base.overlay_toml("[train\n", "x.toml").is_err());
    }

    #[test]
    fn overlay_errors_point_at_the_users_line() {
        let base = paper_config("heavenhell").unwrap();
        let at = |text: &str| format!("{:#}", base.overlay_toml(text, "x.toml").unwrap_err());
        // A two-line file: the merged document has its `lr` at another line.
        let err = at("[train]\nlr = \"fast\"\n");
        assert!(err.contains("line 2") && err.contains("x.toml"), "{err}");
        let err = at("steps = 10\n\n[eval]\nperoid = 5\n");
        assert!(err.contains("line 4") && err.contains("peroid"), "{err}");
        let err = at("[env]\ntime_limit = -3\n");
        assert!(err.contains("line 2"), "{err}");
    }

    #[test]
    fn sizes_beyond_the_machine_are_refused_with_the_estimate() {
        let mut c = paper_config("gv-memory-5x5").unwrap();
        c.network.d_model = 100_000;
        let err = c.clone().resolve().unwrap_err().to_string();
        assert!(err.contains("GB of memory"), "{err}");
        c.network.d_model = 128;
        c.train.buffer_capacity = 10_000_000_000_000;
        assert!(c.clone().resolve().unwrap_err().to_string().contains("GB of memory"));
        c.train.buffer_capacity = 500_000;
        c.train.context_len = 100_000_000;
        assert!(c.clone().resolve().unwrap_err().to_string().contains("GB of memory"));
        // The paper's settings fit: 500,000 Gridverse steps and a 128-wide DTQN are well under 1 GB.
        let paper = paper_config("gv-memory-5x5").unwrap();
        assert!(paper.memory_estimate(6, 6) < 1e9, "{}", paper.memory_estimate(6, 6));
        // Sizes whose products overflow every integer type are refused, not a panic.
        let mut huge = paper_config("gv-memory-5x5").unwrap();
        huge.train.context_len = usize::MAX / 2;
        assert!(huge.resolve().unwrap_err().to_string().contains("GB of memory"));
        assert!(paper.resolve().is_ok());
    }

    #[test]
    fn bad_values_are_rejected() {
        let mut c = paper_config("heavenhell").unwrap();
        c.train.gamma = 1.5;
        assert!(c.resolve().unwrap_err().to_string().contains("gamma"));
        let mut c = paper_config("heavenhell").unwrap();
        c.network.n_heads = 5;
        assert!(c.resolve().is_err());
        assert!(paper_config("nope").is_err());
    }
}
