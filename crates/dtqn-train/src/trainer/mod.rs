//! The training loop (REFERENCE-BEHAVIOUR §4), top to bottom.
//!
//! ```text
//! prefill: uniform-random steps into the replay buffer
//! for step in 0..steps:
//!     act ε-greedily on the episode's last ≤ k observations, step the env, store the step
//!     anneal ε
//!     one double-DQN update on a sampled batch of k-windows
//!     step % target_update_period == 0 → hard target copy
//!     step % eval.period == 0          → greedy evaluation, CSV rows, checkpoint
//! ```

use crate::checkpoint::{self, EpisodeSnapshot, Snapshot};
use crate::config::{PrefillMode, ResolvedConfig, RunConfig, TrainConfig};
use crate::networks::CatalogueNetwork;
use crate::networks::{NetworkChoice, WithNetwork, with_network};
use crate::overestimate;
use crate::progress::Progress;
use crate::schedule::Epsilon;
use crate::update_route::UpdateRoute;
use anyhow::{Context, bail};
use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::store::ModuleRecord;
use burn::tensor::Device;
use dtqn_analysis::{EvalRecord, LossRecord, RunningMean, truncate_csv_after_step};
use dtqn_envs::{Environment, make_env};
use dtqn_fused::FusedUpdate;
use dtqn_model::update::{LossPositions, UpdateConfig, apply_gradients};
use dtqn_model::{InputSpec, ObsKind, QNetworkConfig};
use dtqn_replay::{ReplayBuffer, ReplayRng, SequenceBatch, WindowLayout};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File names inside a run directory (kept here under their old path).
pub use crate::run_dir as files;

mod act;
mod bench;
pub mod starts;
pub use act::{EvalOutcome, act_q, argmax, evaluate};
use act::{push_history, to_f32};
pub use bench::{BenchReport, UpdateBenchReport, bench, bench_update, peak_rss_mb};

/// How to start.
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// Continue from the directory's checkpoint (a finished run is left alone; an empty
    /// directory starts fresh).
    pub resume: bool,
    /// Progress reporting.
    pub progress: Progress,
    /// Stop after this training step as if the process had been killed there (no finish
    /// marker; the next `resume` continues from the last checkpoint). For job schedulers with
    /// time limits, and for tests.
    pub stop_after_step: Option<u64>,
    /// Move the files of a run already in the directory into `archive-N/` inside it (the first
    /// free N) and start afresh: the explicit way to start over without losing anything.
    pub start_over: bool,
}

/// What a run ended with.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainSummary {
    /// Every evaluation row, including those written before a resume.
    pub evaluations: Vec<EvalRecord>,
    /// Whether the run had already finished before this call.
    pub already_finished: bool,
}

/// The network input layout for `env`.
pub fn input_spec(env: &dyn Environment, context_len: usize) -> InputSpec {
    let spec = env.spec();
    InputSpec {
        obs_dim: spec.observation.dim(),
        obs_kind: match spec.observation.vocab_size() {
            Some(vocab_size) => ObsKind::Discrete { vocab_size },
            None => ObsKind::Continuous,
        },
        n_actions: spec.n_actions,
        context_len,
        pad_value: spec.observation.padding().into_iter().fold(f64::NEG_INFINITY, f64::max) as f32,
    }
}

/// The network input layout of the run `cfg` describes (its domain and context length).
pub fn run_input_spec(cfg: &RunConfig) -> anyhow::Result<InputSpec> {
    Ok(input_spec(make_env(&cfg.env)?.as_ref(), cfg.train.context_len))
}

/// Adam's `(β1, β2)`: burn's defaults, which are PyTorch's.
pub const ADAM_BETAS: (f32, f32) = (0.9, 0.999);

/// The optimizer of a run: Adam with the run's ε (PyTorch's 1e-8 by default) and [`ADAM_BETAS`].
pub fn optimizer(train: &TrainConfig) -> ModuleOptimizer {
    AdamConfig::new()
        .with_beta_1(ADAM_BETAS.0)
        .with_beta_2(ADAM_BETAS.1)
        .with_epsilon(train.adam_epsilon)
        .init()
}

/// The update settings of a run.
pub fn update_config(train: &TrainConfig) -> UpdateConfig {
    UpdateConfig {
        gamma: train.gamma,
        lr: train.lr,
        max_grad_norm: Some(train.max_grad_norm),
        loss_positions: if train.intermediate_q { LossPositions::All } else { LossPositions::Last },
        mask_padding: train.mask_padding,
    }
}

struct Loop<N: FusedUpdate> {
    cfg: ResolvedConfig,
    out: PathBuf,
    device: Device,
    policy: N,
    target: N,
    optimizer: ModuleOptimizer,
    replay: ReplayBuffer,
    env: Box<dyn Environment>,
    eval_env: Box<dyn Environment>,
    eval_env_seeded: bool,
    explore_rng: rand_chacha::ChaCha8Rng,
    replay_rng: ReplayRng,
    epsilon: Epsilon,
    episode: EpisodeSnapshot,
    act_state: N::State,
    eval_means: [RunningMean; 3],
    evals_done: u64,
    /// Running means of the update statistics over the last `eval.loss_window` updates.
    loss_means: [RunningMean; 8],
    hours_before: f64,
    started: Instant,
    update_cfg: UpdateConfig,
    /// Fused or autodiff, chosen when the loop is built.
    route: UpdateRoute,
    /// Whether this thread flushes subnormal floats to zero (`train.flush_denormals`).
    flushing: bool,
    batch: SequenceBatch,
    obs_dim: usize,
    n_actions: usize,
}

impl<N: FusedUpdate> Loop<N> {
    fn hours(&self) -> f64 {
        self.hours_before + self.started.elapsed().as_secs_f64() / 3600.0
    }

    fn begin_episode(&mut self, first: &[f64]) {
        let pad_action = self.explore_rng.random_range(0..self.n_actions) as u32;
        self.replay.begin_episode(pad_action);
        self.episode.history.clear();
        push_history(&mut self.episode.history, &to_f32(first), self.cfg.train.context_len);
        self.episode.t = 0;
        self.act_state = self.policy.initial_state(&self.device);
    }

    /// The action of a random step (prefill and the ε draws): uniform, or with
    /// `exploration.repeat` the episode's previous action (the buffer's newest of the episode).
    fn random_action(&mut self) -> usize {
        let previous = self.replay.last_action().map(|a| a as usize);
        let repeat = self.cfg.exploration.repeat;
        crate::schedule::random_action(&mut self.explore_rng, self.n_actions, repeat, previous)
    }

    /// The ε-greedy action; recurrent networks run their forward on random steps too, so that
    /// their state follows the episode (as the reference's DRQN agent does).
    fn choose_action(&mut self) -> usize {
        let random = self.explore_rng.random::<f64>() < self.epsilon.value();
        let mut a = if random { Some(self.random_action()) } else { None };
        if a.is_none() || self.policy.acts_every_step() {
            let plain = self.policy.valid();
            let state = std::mem::replace(&mut self.act_state, plain.initial_state(&self.device));
            let (q, next) = act_q(&plain, &self.episode.history, self.obs_dim, state, &self.device);
            self.act_state = next;
            a.get_or_insert(argmax(&q));
        }
        let a = a.expect("chosen");
        self.policy.record_action(&mut self.act_state, a);
        a
    }

    /// One environment step with action `a`, stored in the buffer.
    fn env_step(&mut self, a: usize) -> anyhow::Result<()> {
        let k = self.cfg.train.context_len;
        let d = self.obs_dim;
        let step = self.env.step(a)?;
        let next = to_f32(&step.observation);
        let current = &self.episode.history[self.episode.history.len() - d..];
        self.replay.push(current, a as u32, step.reward as f32, step.terminated, &next)?;
        self.episode.t += 1;
        if step.done() {
            let first = self.env.reset(None);
            self.begin_episode(&first);
        } else {
            push_history(&mut self.episode.history, &next, k);
        }
        Ok(())
    }

    /// One training step, the one `train` runs and `dtqn bench` times: act (the ε draw first;
    /// window networks skip the forward on random steps), step the environment and store the
    /// transition, anneal ε, one update on a sampled batch (none until the buffer can sample),
    /// and the target copy on its period. A non-finite gradient norm is an error naming `step`,
    /// as the reference's `clip_grad_norm_(..., error_if_nonfinite=True)` raises one.
    fn train_step(&mut self, step: u64) -> anyhow::Result<StepTimes> {
        let t0 = Instant::now();
        let a = self.choose_action();
        let t1 = Instant::now();
        self.env_step(a)?;
        self.epsilon.anneal();
        let t2 = Instant::now();
        let sampled = self.sample();
        let t3 = Instant::now();
        if sampled {
            self.apply_update(step)?;
        }
        let t4 = Instant::now();
        if step.is_multiple_of(self.cfg.train.target_update_period) {
            self.target = self.policy.valid();
        }
        Ok(StepTimes {
            act: (t1 - t0).as_secs_f64(),
            env: (t2 - t1).as_secs_f64(),
            sample: (t3 - t2).as_secs_f64(),
            update: (t4 - t3).as_secs_f64(),
        })
    }

    /// Samples a batch of windows into `self.batch` (`false` until the buffer can sample).
    fn sample(&mut self) -> bool {
        let t = &self.cfg.train;
        if !self.replay.can_sample(t.batch_size) {
            return false;
        }
        self.replay.sample_into(t.batch_size, &mut self.replay_rng, &mut self.batch);
        true
    }

    /// One gradient step on the sampled batch (on the loop's [`UpdateRoute`]), its statistics
    /// added to the running means. A non-finite gradient norm leaves the policy unchanged and is
    /// an error.
    fn apply_update(&mut self, step: u64) -> anyhow::Result<()> {
        let (grads, stats) = self.route.gradients(
            &self.policy,
            &self.target,
            &self.batch,
            &self.update_cfg,
            &self.device,
        )?;
        let policy = self.policy.clone();
        self.policy =
            apply_gradients(policy, &mut self.optimizer, grads, &stats, self.update_cfg.lr);
        if !stats.grad_norm.is_finite() {
            bail!(
                "step {step}: the gradient norm is {} (training diverged; the run stops here as \
                 the reference's does; the last checkpoint and every row written before it are \
                 kept, so --resume continues from that checkpoint)",
                stats.grad_norm
            );
        }
        for (mean, v) in self.loss_means.iter_mut().zip(stats.to_array()) {
            mean.push(v);
        }
        Ok(())
    }

    fn append_row<T: serde::Serialize>(&self, file: &str, row: &T) -> anyhow::Result<()> {
        let path = self.out.join(file);
        let exists = path.exists() && std::fs::metadata(&path)?.len() > 0;
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        let mut w = csv::WriterBuilder::new().has_headers(!exists).from_writer(f);
        w.serialize(row).with_context(|| format!("writing {}", path.display()))?;
        w.flush()?;
        Ok(())
    }

    /// Evaluates greedily and appends a row to `results.csv` and to `losses.csv` (both returned).
    fn evaluate_and_log(&mut self, step: u64) -> anyhow::Result<(EvalRecord, LossRecord)> {
        let seed = (!self.eval_env_seeded).then_some(self.cfg.seed);
        self.eval_env_seeded = true;
        let plain = self.policy.valid();
        let cap = self.cfg.eval_step_cap();
        let outcome = evaluate(
            &plain,
            self.eval_env.as_mut(),
            self.cfg.eval.episodes,
            cap,
            seed,
            &self.device,
            None,
        )?;
        let hours = self.hours();
        let [ms, mr, ml] = &mut self.eval_means;
        let record = EvalRecord {
            step,
            success_rate: outcome.success_rate,
            episode_return: outcome.mean_return,
            episode_length: outcome.mean_length,
            hours,
            mean_success_rate: ms.push(outcome.success_rate),
            mean_return: mr.push(outcome.mean_return),
            mean_episode_length: ml.push(outcome.mean_length),
        };
        self.append_row(files::RESULTS, &record)?;
        let updates = self.loss_means[0].len() as u64;
        let means = self.loss_means.each_ref().map(RunningMean::mean);
        let losses = LossRecord::from_stats(step, updates, means);
        self.append_row(files::LOSSES, &losses)?;
        self.evals_done += 1;
        Ok((record, losses))
    }

    fn snapshot(&self, step_done: u64) -> anyhow::Result<Snapshot> {
        let bytes = |m: N| {
            m.into_record().into_bytes().map(|b| b.to_vec()).map_err(|e| anyhow::anyhow!("{e:?}"))
        };
        Ok(Snapshot {
            config_toml: self.cfg.to_toml(),
            step_done,
            hours: self.hours(),
            epsilon: self.epsilon.clone(),
            explore_rng: self.explore_rng.clone(),
            replay_rng: self.replay_rng.clone(),
            env_state: self.env.save_state().to_string(),
            eval_env_state: self.eval_env.save_state().to_string(),
            eval_env_seeded: self.eval_env_seeded,
            episode: EpisodeSnapshot {
                act_state: serde_json::to_string(&self.act_state)?,
                ..self.episode.clone()
            },
            eval_means: self.eval_means.clone(),
            evals_done: self.evals_done,
            loss_means: self.loss_means.clone(),
            policy: bytes(self.policy.clone())?,
            target: bytes(self.target.clone())?,
            optimizer: self.optimizer.into_bytes().map_err(|e| anyhow::anyhow!("{e:?}"))?.to_vec(),
            replay: self.replay.clone(),
        })
    }

    /// Puts the loop in the state [`Self::snapshot`] saved (the inverse of it); returns the last
    /// step done. The checkpoint's replay buffer must fit this configuration.
    fn restore(&mut self, snap: Snapshot) -> anyhow::Result<u64> {
        self.policy = load_module(self.policy.clone(), snap.policy)?;
        self.target = load_module(self.target.clone(), snap.target)?;
        // A fresh optimizer, as `new` makes it, given the saved state.
        self.optimizer = optimizer(&self.cfg.train)
            .from_bytes(burn::tensor::Bytes::from_bytes_vec(snap.optimizer))
            .map_err(|e| anyhow::anyhow!("checkpoint optimizer: {e:?}"))?;
        let parse = |s: &str| {
            serde_json::from_str::<serde_json::Value>(s).context("checkpoint environment state")
        };
        self.env.load_state(&parse(&snap.env_state)?)?;
        self.eval_env.load_state(&parse(&snap.eval_env_state)?)?;
        if snap.replay.context_len() != self.cfg.train.context_len
            || snap.replay.obs_dim() != self.obs_dim
        {
            bail!("checkpoint replay buffer does not fit the configuration");
        }
        self.replay = snap.replay;
        self.eval_env_seeded = snap.eval_env_seeded;
        self.explore_rng = snap.explore_rng;
        self.replay_rng = snap.replay_rng;
        self.epsilon = snap.epsilon;
        self.act_state =
            serde_json::from_str(&snap.episode.act_state).context("checkpoint acting state")?;
        self.episode = snap.episode;
        self.eval_means = snap.eval_means;
        self.evals_done = snap.evals_done;
        self.loss_means = snap.loss_means;
        self.hours_before = snap.hours;
        Ok(snap.step_done)
    }
}

impl<N: FusedUpdate> Loop<N> {
    /// A fresh loop for `cfg` writing into `out`: networks, optimizer, replay, environments,
    /// streams (nothing stepped yet).
    fn new<C: QNetworkConfig<Network = N>>(
        net_cfg: C,
        cfg: ResolvedConfig,
        out: &Path,
    ) -> anyhow::Result<Self> {
        let device = cfg.device.device()?;
        let ad_device = device.clone().autodiff();
        let env = make_env(&cfg.env)?;
        let eval_env = make_env(&cfg.env)?;
        let spec = input_spec(env.as_ref(), cfg.train.context_len);
        let pad: Vec<f32> = to_f32(&env.spec().observation.padding());
        let policy = net_cfg.init(&spec, cfg.seed, &ad_device);
        let route = UpdateRoute::choose(&policy, &device, cfg.train.fused_cpu_update);
        let policy = route.hold(policy);
        let target = policy.valid();
        let act_state = policy.initial_state(&device);
        let update_cfg = update_config(&cfg.train);
        // Set here, on the thread that will train, before anything is computed.
        let flushing = cfg.train.flush_denormals && crate::denormals::flush_on_this_thread();
        let seed = cfg.seed;
        Ok(Loop {
            out: out.to_path_buf(),
            device: device.clone(),
            replay: ReplayBuffer::new(cfg.train.buffer_capacity, cfg.train.context_len, pad)?
                .with_tail_windows(cfg.train.tail_windows),
            obs_dim: spec.obs_dim,
            n_actions: spec.n_actions,
            policy,
            target,
            optimizer: optimizer(&cfg.train),
            env,
            eval_env,
            eval_env_seeded: false,
            explore_rng: rand_chacha::ChaCha8Rng::seed_from_u64(
                seed.wrapping_mul(0x9E37_79B9).wrapping_add(1),
            ),
            replay_rng: ReplayRng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9).wrapping_add(2)),
            epsilon: Epsilon::new(
                cfg.exploration.schedule,
                cfg.exploration.start,
                cfg.exploration.end,
                cfg.epsilon_duration(),
            ),
            episode: EpisodeSnapshot { history: Vec::new(), t: 0, act_state: String::new() },
            act_state,
            eval_means: std::array::from_fn(|_| RunningMean::new(cfg.eval.running_mean_window)),
            evals_done: 0,
            loss_means: std::array::from_fn(|_| RunningMean::new(cfg.eval.loss_window)),
            hours_before: 0.0,
            started: Instant::now(),
            update_cfg,
            route,
            flushing,
            batch: SequenceBatch::default(),
            cfg,
        })
    }
}

/// Loads network parameters saved in a checkpoint (burnpack bytes) into `module`.
pub fn load_module<N: Module>(module: N, bytes: Vec<u8>) -> anyhow::Result<N> {
    let record = ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| anyhow::anyhow!("checkpoint network: {e:?}"))?;
    module.try_load_record(record).map_err(|e| anyhow::anyhow!("checkpoint network: {e:?}"))
}

/// Trains (or resumes) the run described by `cfg` in directory `out`.
pub fn train(cfg: &RunConfig, out: &Path, options: &TrainOptions) -> anyhow::Result<TrainSummary> {
    let cfg = cfg.clone().resolve()?;
    with_network(&NetworkChoice::of(&cfg), TrainJob { cfg: &cfg, out, options })
}

struct TrainJob<'a> {
    cfg: &'a ResolvedConfig,
    out: &'a Path,
    options: &'a TrainOptions,
}

impl WithNetwork for TrainJob<'_> {
    type Output = anyhow::Result<TrainSummary>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        train_with(net_cfg, self.cfg.clone(), self.out, self.options)
    }
}

/// Checks a run's `finished.json` (a finished run's summary): it must hold its step count.
fn check_finished(path: &Path) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v.get("steps").and_then(serde_json::Value::as_u64))
        .with_context(|| {
            format!(
                "{} is empty or corrupt (a run that ended while its disk was full?); delete it and \
             pass --resume to finish the run from its checkpoint",
                path.display()
            )
        })?;
    Ok(())
}

fn read_rows(out: &Path) -> anyhow::Result<Vec<EvalRecord>> {
    let path = out.join(files::RESULTS);
    if !path.exists() {
        return Ok(Vec::new());
    }
    Ok(dtqn_analysis::read_csv(&path)?)
}

/// Trains in `out` holding its lock; a directory this call created is removed again when the run
/// fails before anything but its lock was written (a bad device, a config the network
/// rejects, …).
fn train_with<C: QNetworkConfig<Network: FusedUpdate>>(
    net_cfg: C,
    cfg: ResolvedConfig,
    out: &Path,
    options: &TrainOptions,
) -> anyhow::Result<TrainSummary> {
    let created = !out.exists();
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    // One process per run directory, from before anything in it is read until the run ends.
    let lock = crate::lock::RunLock::acquire(out)?;
    let result = train_in(net_cfg, cfg, out, options);
    if result.is_err() && created {
        // Still holding the lock: no other process is using the directory.
        let untouched = std::fs::read_dir(out).is_ok_and(|entries| {
            entries.filter_map(Result::ok).all(|e| e.file_name() == crate::lock::LOCK_FILE)
        });
        if untouched {
            let _ = std::fs::remove_dir_all(out);
        }
    }
    drop(lock);
    result
}

/// Moves every file and folder of `out` except its lock and earlier archives into
/// `out/archive-N` (the first free N); `None` when there was nothing to move.
pub(crate) fn archive_run(out: &Path) -> anyhow::Result<Option<std::path::PathBuf>> {
    let is_archive =
        |name: &str| name.strip_prefix("archive-").is_some_and(|n| n.parse::<u64>().is_ok());
    let mut entries = Vec::new();
    for e in std::fs::read_dir(out).with_context(|| format!("reading {}", out.display()))? {
        let name = e.with_context(|| format!("reading {}", out.display()))?.file_name();
        let text = name.to_string_lossy();
        if text != crate::lock::LOCK_FILE && !is_archive(&text) {
            entries.push(name);
        }
    }
    if entries.is_empty() {
        return Ok(None);
    }
    let archive =
        (1..).map(|n| out.join(format!("archive-{n}"))).find(|p| !p.exists()).expect("a free name");
    crate::fs::create_dir_all(&archive)?;
    for name in entries {
        let (from, to) = (out.join(&name), archive.join(&name));
        std::fs::rename(&from, &to)
            .with_context(|| format!("moving {} to {}", from.display(), to.display()))?;
    }
    Ok(Some(archive))
}

/// `stored` run to `requested.steps` when `requested` differs from it only by more steps (and the
/// ε duration, which a config derives from the steps when it does not set it: the run keeps its
/// own).
pub(crate) fn extension_of(stored: &RunConfig, requested: &RunConfig) -> Option<RunConfig> {
    let mut same = requested.clone();
    same.steps = stored.steps;
    same.exploration.duration = stored.exploration.duration;
    (same == *stored && requested.steps > stored.steps)
        .then(|| RunConfig { steps: requested.steps, ..stored.clone() })
}

fn train_in<C: QNetworkConfig<Network: FusedUpdate>>(
    net_cfg: C,
    mut cfg: ResolvedConfig,
    out: &Path,
    options: &TrainOptions,
) -> anyhow::Result<TrainSummary> {
    if options.start_over
        && let Some(archive) = archive_run(out)?
    {
        options.progress.notice(&format!(
            "moved the earlier run's files into {}; starting afresh",
            archive.display()
        ));
    }
    let mut extending = false;
    let config_path = out.join(files::CONFIG);
    let ckpt_path = out.join(files::CHECKPOINT);
    let finished = out.join(files::FINISHED);
    let has_results = out.join(files::RESULTS).exists();
    let has_run = config_path.exists() || has_results;
    let stored = if config_path.exists() {
        let text = std::fs::read_to_string(&config_path)
            .with_context(|| format!("reading {}", config_path.display()))?;
        Some(RunConfig::from_toml(&text, &config_path.display().to_string())?)
    } else {
        None
    };
    // Before an extension removes finished.json, which names the update path of a run made
    // before starts.json existed.
    let earlier_starts = if options.resume { starts::read(out)? } else { Vec::new() };
    if options.resume {
        if finished.exists() {
            check_finished(&finished)?;
            match &stored {
                Some(stored) if *stored != *cfg => {
                    let Some(longer) = extension_of(stored, &cfg) else {
                        bail!(
                            "{} finished with a different configuration; it is left as it is \
                             (see {}; a finished run can only be extended, with a larger \
                             --steps; use another --out for other settings)",
                            out.display(),
                            config_path.display()
                        );
                    };
                    if !ckpt_path.exists() {
                        bail!("{} has no checkpoint to extend the run from", out.display());
                    }
                    options.progress.notice(&format!(
                        "extending {} from {} to {} steps (ε keeps the schedule the run \
                         started with: duration {})",
                        out.display(),
                        stored.steps,
                        longer.steps,
                        longer.exploration.duration.unwrap_or_default()
                    ));
                    crate::write_atomically(&config_path, longer.to_toml().as_bytes())?;
                    crate::fs::remove_file(&finished)?;
                    extending = true;
                    cfg = longer.resolve()?;
                }
                _ => {
                    options
                        .progress
                        .note(&format!("{} already finished; nothing to do", out.display()));
                    return Ok(TrainSummary {
                        evaluations: read_rows(out)?,
                        already_finished: true,
                    });
                }
            }
        }
        if !extending && stored.as_ref().is_some_and(|stored| *stored != *cfg) {
            bail!(
                "{} was started with a different configuration; resume with the same command (see {})",
                out.display(),
                config_path.display()
            );
        }
        if has_results && !ckpt_path.exists() {
            bail!(
                "{} has results but no checkpoint to resume from ({} is missing); nothing was \
                 changed: start over with another --out, or with --start-over (which moves \
                 the old files into an archive-N folder there)",
                out.display(),
                ckpt_path.display()
            );
        }
    } else if has_run {
        bail!(
            "{} already holds a run; pass --resume to continue it, --start-over to move its \
             files into an archive-N folder there and start again, or choose another --out",
            out.display()
        );
    }

    let mut lp = Loop::new(net_cfg, cfg, out)?;
    let seed = lp.cfg.seed;
    options.progress.note(&lp.route.describe());
    options.progress.note(match (lp.flushing, lp.cfg.train.flush_denormals) {
        (true, _) => "subnormal floats: flushed to zero (train.flush_denormals)",
        (false, true) => "subnormal floats: kept (no flush switch on this CPU architecture)",
        (false, false) => "subnormal floats: kept (train.flush_denormals = false)",
    });

    let mut first_step = 0;
    let resumed = options.resume && ckpt_path.exists();
    if resumed {
        let snap = checkpoint::load(&ckpt_path)?;
        let stored = RunConfig::from_toml(&snap.config_toml, "checkpoint")?;
        let same_run =
            if extending { extension_of(&stored, &lp.cfg).is_some() } else { stored == *lp.cfg };
        if !same_run {
            bail!("checkpoint {} belongs to a different configuration", ckpt_path.display());
        }
        let step_done = lp.restore(snap)?;
        first_step = step_done + 1;
        truncate_csv_after_step(&out.join(files::RESULTS), step_done)?;
        truncate_csv_after_step(&out.join(files::LOSSES), step_done)?;
        options.progress.note(&format!("resuming {} after step {step_done}", out.display()));
        if let Some(warning) = starts::record(out, earlier_starts, first_step, &lp.route.name())? {
            options.progress.notice(&warning);
        }
    } else {
        // A fresh start (also after a kill before the first checkpoint): clear partial output.
        for f in [files::RESULTS, files::LOSSES, files::CHECKPOINT, files::STARTS] {
            let p = out.join(f);
            if p.exists() {
                crate::fs::remove_file(&p)?;
            }
        }
        crate::fs::write(&config_path, lp.cfg.to_toml())?;
        starts::record(out, Vec::new(), 0, &lp.route.name())?;
        let first = lp.env.reset(Some(seed));
        lp.begin_episode(&first);
        let prefill = lp.cfg.train.prefill_steps;
        let mode = lp.cfg.train.prefill;
        lp.replay.set_layout(match mode {
            PrefillMode::Reference => lp.cfg.model.reference_prefill_layout(),
            PrefillMode::Aligned => WindowLayout::Aligned,
        });
        let bar = options.progress.phase("prefill", prefill);
        for i in 0..prefill {
            let a = lp.random_action();
            lp.env_step(a)?;
            if i % 256 == 0 {
                bar.set(i);
            }
        }
        lp.replay.set_layout(WindowLayout::Aligned);
        if mode == PrefillMode::Reference {
            // The reference resets the environment and its contexts after prefill.
            let first = lp.env.reset(None);
            lp.begin_episode(&first);
        }
        bar.finish();
    }

    let steps = lp.cfg.steps;
    let bar = options.progress.phase("train", steps);
    bar.set(first_step);
    let loop_start = Instant::now();
    let mut last_success = None;
    let mut q_bound = dtqn_envs::registry::return_bound(&lp.cfg.env.name);
    for step in first_step..steps {
        lp.train_step(step)?;
        if step % lp.cfg.eval.period == 0 {
            let (record, losses) = lp.evaluate_and_log(step)?;
            bar.evaluation(&record, lp.epsilon.value());
            last_success = Some(record.success_rate);
            if let Some(bound) =
                q_bound.filter(|&b| overestimate::row_passes(step, losses.q_max, b))
            {
                bar.line(&overestimate::first_note(&lp.cfg.env.name, step, losses.q_max, bound));
                q_bound = None;
            }
            if lp.evals_done % lp.cfg.checkpoint.every_evals == 0 {
                checkpoint::save(&ckpt_path, &lp.snapshot(step)?)?;
            }
        }
        if options.stop_after_step == Some(step) {
            bar.finish();
            options.progress.note(&format!("stopped after step {step}"));
            return Ok(TrainSummary { evaluations: read_rows(out)?, already_finished: false });
        }
        if step % 16 == 0 {
            let rate =
                (step + 1 - first_step) as f64 / loop_start.elapsed().as_secs_f64().max(1e-9);
            bar.train_status(step + 1, rate, lp.epsilon.value(), last_success);
        }
    }
    bar.finish();
    let evaluations = read_rows(out)?;
    let all_starts = starts::read(out)?;
    let summary = serde_json::json!({
        "steps": steps,
        "hours": lp.hours(),
        "final_mean_success_rate": evaluations.last().map(|r| r.mean_success_rate),
        "final_mean_return": evaluations.last().map(|r| r.mean_return),
        // Of this start: a resumed run names the route it finished on, and `update_paths` every
        // route its starts trained on (more than one: the run is not one start's on any).
        "update_path": lp.route.name(),
        "update_paths": starts::distinct_paths(&all_starts),
    });
    crate::write_atomically(&finished, serde_json::to_string_pretty(&summary)?.as_bytes())?;
    options.progress.note(&format!("done: results in {}", out.join(files::RESULTS).display()));
    Ok(TrainSummary { evaluations, already_finished: false })
}

/// Seconds each phase of one training step took.
struct StepTimes {
    act: f64,
    env: f64,
    sample: f64,
    update: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loop holds its policy as its route says: on the fused route untracked, before and
    /// after updates (a tracked one leaks an autodiff graph root per parameter and step).
    #[test]
    fn the_loop_trains_the_fused_route_on_an_untracked_policy() {
        let cfg = crate::presets::preset("demo").unwrap().resolve().unwrap();
        let net = cfg.network.clone();
        let mut lp = Loop::new(net, cfg, Path::new(".")).unwrap();
        assert_eq!(lp.route, UpdateRoute::Fused);
        let untracked = |lp: &Loop<dtqn_model::Dtqn>| {
            crate::update_route::tracked(&lp.policy).iter().all(|&t| !t)
        };
        assert!(untracked(&lp));
        let first = lp.env.reset(Some(1));
        lp.begin_episode(&first);
        for step in 0..100 {
            lp.train_step(step).unwrap();
        }
        assert!(untracked(&lp), "after updates");
    }
}
