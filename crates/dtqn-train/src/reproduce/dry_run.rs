//! `reproduce --dry-run`: the plan and its estimated time, from timed training and evaluation
//! steps of each distinct configuration.

use super::ReproduceOptions;
use super::catalogue::FigureSpec;
use super::runner::{PlannedRun, is_done};
use crate::config::{ExplorationConfig, ResolvedConfig, RunConfig};
use crate::schedule::Epsilon;

/// Training steps a dry run times per distinct configuration.
const TIMED_STEPS: u64 = 60;

/// Untimed training steps before them: the first steps of a network's update and acting paths
/// pay one-off costs (first touches of their code and buffers) that are a large share of 60
/// fast steps: on 2026-12-25 the first configuration a dry run timed was estimated at 1.25-1.7
/// times its real runs (docs/results/laptop/dry-run.md, "Hallway and Gridverse 5x5 at k 10").
const WARMUP_STEPS: u64 = 20;

/// Episodes of the one evaluation a dry run times per distinct configuration (to price an
/// evaluation step; a run's own evaluations play `eval.episodes`).
const TIMED_EVAL_EPISODES: usize = 3;

/// What a configuration's steps cost here, for `--dry-run`'s estimates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepCost {
    /// Seconds of one training step: the mean over [`TIMED_STEPS`] steps of the real loop.
    pub train_s: f64,
    /// Seconds of one greedy evaluation step: one timed evaluation's time over its steps.
    pub eval_step_s: f64,
}

impl StepCost {
    /// The estimate of a run of `cfg`: its training steps only (evaluations left out).
    pub fn train_secs(&self, cfg: &RunConfig) -> f64 {
        self.train_s * cfg.steps as f64
    }

    /// The most a run's evaluations can add: every evaluation episode played to its step cap
    /// (`cap`), as a policy that never ends an episode plays them.
    pub fn eval_secs_at_most(&self, cfg: &RunConfig, cap: u64) -> f64 {
        let evals = cfg.steps.div_ceil(cfg.eval.period.max(1));
        self.eval_step_s * (evals * cfg.eval.episodes as u64 * cap) as f64
    }
}

/// What one training step and one evaluation step of `cfg` take here (`dtqn bench`: acting,
/// the environment, sampling, the update and the target copies, then one evaluation of
/// [`TIMED_EVAL_EPISODES`] episodes), and the evaluation's episode cap. The training step is
/// the mean, not the median: a run's time is the sum of its steps, and the medians of the
/// phases missed a quarter of it on the laptop scale. The timed steps act with ε fixed at the
/// run's mean ε ([`mean_epsilon`]): the first steps of a run act almost only at random, which
/// skips the acting forward that most of its steps pay. The evaluation step is priced per
/// step, so how long the nearly untrained network's episodes last does not matter (timing
/// whole evaluations did: docs/results/laptop/dry-run.md). Measured on an idle machine it is
/// the time of one run per core; other work running meanwhile inflates it.
pub fn measure_step_cost(cfg: &RunConfig) -> anyhow::Result<(StepCost, u64)> {
    let mut timed = cfg.clone();
    timed.exploration = ExplorationConfig::constant(mean_epsilon(&cfg.clone().resolve()?));
    timed.eval.episodes = TIMED_EVAL_EPISODES;
    let prefill = cfg.train.batch_size as u64;
    let r = crate::trainer::bench(&timed, TIMED_STEPS, prefill, WARMUP_STEPS, true)?;
    let eval_s = r.eval_s.expect("bench timed an evaluation");
    let eval_steps = r.eval_steps.expect("bench counted the evaluation's steps").max(1);
    let cost = StepCost { train_s: 1.0 / r.steps_per_s, eval_step_s: eval_s / eval_steps as f64 };
    Ok((cost, r.eval_episode_cap))
}

/// The mean of ε over the training steps of `cfg`: the share of its steps that act at random.
pub fn mean_epsilon(cfg: &ResolvedConfig) -> f64 {
    let e = &cfg.exploration;
    let mut eps = Epsilon::new(e.schedule, e.start, e.end, cfg.epsilon_duration());
    let mut sum = 0.0;
    for _ in 0..cfg.steps {
        sum += eps.value();
        eps.anneal();
    }
    sum / cfg.steps.max(1) as f64
}

pub(super) fn dry_run(
    specs: &[FigureSpec],
    plans: &[Vec<PlannedRun>],
    o: &ReproduceOptions,
) -> anyhow::Result<()> {
    use std::collections::HashMap;
    let mut speed: HashMap<String, (StepCost, u64)> = HashMap::new();
    let mut total_steps = 0u64;
    let (mut total_secs, mut total_eval_secs) = (0.0, 0.0);
    let mut seen = std::collections::HashSet::new();
    let mut unfinished = 0;
    for (spec, runs) in specs.iter().zip(plans) {
        if runs.is_empty() {
            println!("{}: no runs (drawn directly)", spec.id);
        }
        for r in runs {
            let c = &r.config;
            let finished = is_done(r);
            let new = seen.insert(r.dir.clone()) && !finished;
            unfinished += usize::from(new);
            let mut estimate = String::new();
            if new {
                // Runs that differ only by their seed take the same time: one timing for them.
                let key = RunConfig { seed: 0, ..c.clone() }.to_toml();
                let (cost, cap) = match speed.get(&key) {
                    Some(s) => *s,
                    None => {
                        let s = measure_step_cost(c)?;
                        speed.insert(key, s);
                        s
                    }
                };
                let train = cost.train_secs(c);
                total_steps += c.steps + c.train.prefill_steps;
                total_secs += train;
                total_eval_secs += cost.eval_secs_at_most(c, cap);
                estimate = format!(" estimate={:.1}min", train / 60.0);
            }
            println!(
                "{} {} {} {} seed={} steps={}{}{}",
                spec.id,
                r.domain,
                c.model.name(),
                r.series.key(),
                r.seed,
                c.steps,
                match (finished, new) {
                    (true, _) => " (finished)",
                    (false, false) => " (planned above)",
                    (false, true) => "",
                },
                estimate
            );
        }
    }
    let hours = total_secs / 3600.0;
    println!(
        "total: {} distinct unfinished runs, {} environment steps, estimated {:.1} h of one core ({:.1} h with --jobs {}), and the evaluations add at most {:.1} min of one core; estimate = the mean training step timed here (dtqn bench, {TIMED_STEPS} steps after {WARMUP_STEPS} untimed ones, at the run's mean ε) × steps; the evaluations' bound = one greedy step's time × every evaluation episode played to its step limit, as a policy that never ends one plays them; run it on an idle machine",
        unfinished,
        total_steps,
        hours,
        hours / o.jobs.max(1) as f64,
        o.jobs,
        total_eval_secs / 60.0,
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_evaluations_bound_plays_every_episode_to_its_cap() {
        // fig2's Gridverse four rooms at the laptop scale: 100,000 steps, an evaluation every
        // 2,500 (40 of them, the first at step 0), 10 episodes each, a 150-step limit.
        let c = crate::scale::Scale::Laptop
            .config("gv-memory-four-rooms-7x7", super::super::catalogue::DTQN, 1)
            .unwrap();
        let cost = StepCost { train_s: 2e-3, eval_step_s: 1e-5 };
        assert!((cost.train_secs(&c) - 200.0).abs() < 1e-9);
        assert!((cost.eval_secs_at_most(&c, 150) - 40.0 * 10.0 * 150.0 * 1e-5).abs() < 1e-9);
        // A period that does not divide the steps still counts the last, partial stretch.
        let odd = RunConfig { steps: 100_001, ..c };
        assert!((cost.eval_secs_at_most(&odd, 150) - 41.0 * 10.0 * 150.0 * 1e-5).abs() < 1e-9);
    }

    #[test]
    fn the_mean_epsilon_of_the_laptop_schedule() {
        // Linear 1 → 0.1 over the first 30 % of the steps, then 0.1: 0.3 · 0.55 + 0.7 · 0.1.
        let c = crate::scale::Scale::Laptop
            .config("hallway", super::super::catalogue::DTQN, 1)
            .unwrap()
            .resolve()
            .unwrap();
        assert!((mean_epsilon(&c) - 0.235).abs() < 1e-3, "{}", mean_epsilon(&c));
        let fixed = RunConfig { exploration: ExplorationConfig::constant(0.3), ..c.into_config() };
        assert!((mean_epsilon(&fixed.resolve().unwrap()) - 0.3).abs() < 1e-12);
    }
}
