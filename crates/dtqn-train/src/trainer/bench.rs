//! `dtqn bench` and `dtqn bench-update`: the training loop's own step (`Loop::train_step`) and
//! update (`Loop::apply_update`) timed, not a copy of them.

use super::{Loop, input_spec};
use crate::config::{ResolvedConfig, RunConfig};
use crate::networks::{CatalogueNetwork, NetworkChoice, WithNetwork, with_network};
use anyhow::bail;
use dtqn_fused::FusedUpdate;
use dtqn_model::QNetworkConfig;
use dtqn_model::update::TdBatch;
use std::path::Path;
use std::time::Instant;

/// What `dtqn bench` measured on the real training loop.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchReport {
    /// Training steps timed.
    pub steps: u64,
    /// Training steps per second (acting, environment, sampling, update, target copies).
    pub steps_per_s: f64,
    /// Median of the update alone: forwards, loss, backward, clip, optimizer step.
    pub update_ms_median: f64,
    /// Median of replay sampling and batch assembly (host vectors → tensors).
    pub sample_ms_median: f64,
    /// Median of the acting step (ε draw, and the forward when greedy or recurrent).
    pub act_ms_median: f64,
    /// Median of one environment step with its replay insertion.
    pub env_ms_median: f64,
    /// Seconds of one evaluation (`eval.episodes` greedy episodes on the evaluation
    /// environment, as the run makes them) with the network the timed steps left: nearly
    /// untrained, so its episodes last as long as an untrained policy's, which for domains
    /// with a time limit is usually longer than a trained one's. `None` when not asked for.
    pub eval_s: Option<f64>,
    /// Greedy steps that evaluation took (its episodes' lengths summed); `None` when not
    /// asked for. `eval_s / eval_steps` is the cost of one evaluation step, whatever the
    /// episodes' lengths.
    pub eval_steps: Option<u64>,
    /// The most steps an evaluation episode can take: the domain's time limit, or the
    /// evaluation's cap where it has none.
    pub eval_episode_cap: u64,
    /// Peak resident memory of the process.
    pub peak_rss_mb: f64,
    /// Which update path ran ([`UpdateRoute::describe`]).
    pub update_route: String,
}

/// What `dtqn bench-update` measured: the training update alone on a fixed synthetic batch.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateBenchReport {
    /// Median of one update: the three forwards, loss, backward, clip, optimizer step.
    pub update_ms_median: f64,
    /// Median of one acting forward on a full history of `context_len` observations.
    pub act_ms_median: f64,
    /// Which update path ran ([`UpdateRoute::describe`]).
    pub update_route: String,
}

/// Times `reps` training updates (after `warmup` untimed ones) of `cfg`'s network on a synthetic
/// batch of `batch_size` full windows, and as many acting forwards on a full history: the same
/// work as `cargo bench -p dtqn-model`, in the shape `bench/pytorch/bench_update.py` times.
pub fn bench_update(
    cfg: &RunConfig,
    reps: usize,
    warmup: usize,
) -> anyhow::Result<UpdateBenchReport> {
    if reps == 0 {
        bail!("--reps must be at least 1");
    }
    match run_bench(cfg, BenchMode::Update { reps, warmup })? {
        BenchOutcome::Update(r) => Ok(r),
        BenchOutcome::Loop(_) => unreachable!("an update bench reports an update"),
    }
}

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).map_or(f64::NAN, |s| s * 1e3)
}

/// Peak resident set size (Linux `VmHWM`), in MB.
pub fn peak_rss_mb() -> f64 {
    crate::fs::proc_kb("/proc/self/status", "VmHWM").map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Runs the training loop of `cfg` for `steps` timed steps after `prefill` random steps and
/// `warmup` untimed training steps, without files, timing each phase, then (with `time_eval`)
/// one evaluation.
pub fn bench(
    cfg: &RunConfig,
    steps: u64,
    prefill: u64,
    warmup: u64,
    time_eval: bool,
) -> anyhow::Result<BenchReport> {
    match run_bench(cfg, BenchMode::Loop { steps, prefill, warmup, time_eval })? {
        BenchOutcome::Loop(r) => Ok(r),
        BenchOutcome::Update(_) => unreachable!("a loop bench reports the loop"),
    }
}

/// What a benchmark times.
enum BenchMode {
    /// The real loop: `prefill` random steps, `warmup` untimed training steps, then `steps`
    /// timed training steps, then one timed evaluation if `time_eval`.
    Loop { steps: u64, prefill: u64, warmup: u64, time_eval: bool },
    /// `warmup` + `reps` updates on a synthetic batch, then acting forwards.
    Update { reps: usize, warmup: usize },
}

enum BenchOutcome {
    Loop(BenchReport),
    Update(UpdateBenchReport),
}

fn run_bench(cfg: &RunConfig, mode: BenchMode) -> anyhow::Result<BenchOutcome> {
    let cfg = cfg.clone().resolve()?;
    with_network(&NetworkChoice::of(&cfg), BenchJob { cfg: &cfg, mode })
}

struct BenchJob<'a> {
    cfg: &'a ResolvedConfig,
    mode: BenchMode,
}

impl WithNetwork for BenchJob<'_> {
    type Output = anyhow::Result<BenchOutcome>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        let mut lp = Loop::new(net_cfg, self.cfg.clone(), Path::new("."))?;
        match self.mode {
            BenchMode::Loop { steps, prefill, warmup, time_eval } => {
                lp.bench_loop(steps, prefill, warmup, time_eval).map(BenchOutcome::Loop)
            }
            BenchMode::Update { reps, warmup } => {
                lp.bench_update(reps, warmup).map(BenchOutcome::Update)
            }
        }
    }
}

impl<N: FusedUpdate> Loop<N> {
    fn bench_loop(
        &mut self,
        steps: u64,
        prefill: u64,
        warmup: u64,
        time_eval: bool,
    ) -> anyhow::Result<BenchReport> {
        let first = self.env.reset(Some(self.cfg.seed));
        self.begin_episode(&first);
        for _ in 0..prefill.max(self.cfg.train.batch_size as u64) {
            let a = self.random_action();
            self.env_step(a)?;
        }
        for step in 0..warmup {
            self.train_step(step)?;
        }
        let (mut act, mut env, mut sample, mut update) = (vec![], vec![], vec![], vec![]);
        let start = Instant::now();
        for step in warmup..warmup + steps {
            let t = self.train_step(step)?;
            act.push(t.act);
            env.push(t.env);
            sample.push(t.sample);
            update.push(t.update);
        }
        let secs = start.elapsed().as_secs_f64();
        let (eval_s, eval_steps) = if time_eval {
            let start = Instant::now();
            let outcome = super::evaluate(
                &self.policy.valid(),
                self.eval_env.as_mut(),
                self.cfg.eval.episodes,
                self.cfg.eval_step_cap(),
                Some(self.cfg.seed),
                &self.device,
                None,
            )?;
            let steps = (outcome.mean_length * self.cfg.eval.episodes as f64).round() as u64;
            (Some(start.elapsed().as_secs_f64()), Some(steps))
        } else {
            (None, None)
        };
        let eval_episode_cap =
            super::act::episode_cap(self.eval_env.as_ref(), self.cfg.eval_step_cap());
        Ok(BenchReport {
            steps,
            steps_per_s: steps as f64 / secs.max(1e-12),
            update_ms_median: median_ms(update),
            sample_ms_median: median_ms(sample),
            act_ms_median: median_ms(act),
            env_ms_median: median_ms(env),
            eval_s,
            eval_steps,
            eval_episode_cap,
            peak_rss_mb: peak_rss_mb(),
            update_route: self.route.describe(),
        })
    }

    fn bench_update(&mut self, reps: usize, warmup: usize) -> anyhow::Result<UpdateBenchReport> {
        let k = self.cfg.train.context_len;
        let spec = input_spec(self.env.as_ref(), k);
        let batch = TdBatch::synthetic(&spec, self.cfg.train.batch_size, 0, &self.device);
        // Read back once: the loop hands the update the replay buffer's host vectors.
        self.batch = crate::update_route::host_batch(&batch);
        let mut update = Vec::with_capacity(reps);
        for i in 0..warmup + reps {
            let t = Instant::now();
            self.apply_update(i as u64)?;
            if i >= warmup {
                update.push(t.elapsed().as_secs_f64());
            }
        }
        let acting = self.policy.valid();
        let history = batch.obs.clone().slice([0..1, 0..k, 0..self.obs_dim]);
        let mut act = Vec::new();
        for i in 0..20 + reps.max(200) {
            let state = acting.initial_state(&self.device);
            let t = Instant::now();
            let (q, _) = acting.act(history.clone(), state);
            let _ = q.into_data();
            if i >= 20 {
                act.push(t.elapsed().as_secs_f64());
            }
        }
        Ok(UpdateBenchReport {
            update_ms_median: median_ms(update),
            act_ms_median: median_ms(act),
            update_route: self.route.describe(),
        })
    }
}
