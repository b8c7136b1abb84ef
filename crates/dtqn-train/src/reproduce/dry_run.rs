//! `reproduce --dry-run`: the plan and its estimated time, from the training steps and the
//! evaluation timed once per distinct configuration.

use super::ReproduceOptions;
use super::catalogue::FigureSpec;
use super::runner::{PlannedRun, is_finished};
use crate::config::{ExplorationConfig, ResolvedConfig, RunConfig};
use crate::schedule::Epsilon;

/// Training steps a dry run times per distinct configuration.
const TIMED_STEPS: u64 = 60;

/// What one run of a configuration costs here, from `dtqn bench` on the real loop.
#[derive(Clone, Copy, Debug)]
pub struct RunCost {
    /// Seconds of one training step: the mean over [`TIMED_STEPS`] steps (acting, the
    /// environment, sampling, the update and the target copies).
    pub step_s: f64,
    /// Seconds of one evaluation by the nearly untrained network.
    pub eval_s: f64,
    /// Seconds of one random prefill step (the median environment step with its insertion).
    pub prefill_step_s: f64,
}

impl RunCost {
    /// Estimated seconds of a whole run of `cfg`: its training steps, its evaluations (one
    /// every `eval.period` steps from step 0) and its prefill.
    pub fn run_secs(&self, cfg: &RunConfig) -> f64 {
        let evals = cfg.steps.div_ceil(cfg.eval.period.max(1));
        self.step_s * cfg.steps as f64
            + self.eval_s * evals as f64
            + self.prefill_step_s * cfg.train.prefill_steps as f64
    }
}

/// What one run of `cfg` costs here, for `--dry-run` estimates. The step time is the mean, not
/// the median: a run's time is the sum of its steps, and the medians of the phases missed a
/// quarter of it on the laptop scale. The timed steps act with ε fixed at the run's mean ε
/// ([`mean_epsilon`]): the first steps of a run act almost only at random, which skips the
/// acting forward that most of its steps pay. The evaluation is timed once, after the timed
/// steps, with a nearly untrained network whose episodes often run to the time limit: for
/// domains that a run learns this overestimates its later evaluations. Measured on an idle machine it is the
/// cost of one run per core; other work running meanwhile inflates it.
pub fn measure_run_cost(cfg: &RunConfig) -> anyhow::Result<RunCost> {
    let mut timed = cfg.clone();
    timed.exploration = ExplorationConfig::constant(mean_epsilon(&cfg.clone().resolve()?));
    let r = crate::trainer::bench(&timed, TIMED_STEPS, cfg.train.batch_size as u64)?;
    Ok(RunCost {
        step_s: 1.0 / r.steps_per_s,
        eval_s: r.eval_s,
        prefill_step_s: r.env_ms_median / 1e3,
    })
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
    let mut speed: HashMap<String, RunCost> = HashMap::new();
    let mut total_steps = 0u64;
    let mut total_secs = 0.0;
    let mut seen = std::collections::HashSet::new();
    let mut unfinished = 0;
    for (spec, runs) in specs.iter().zip(plans) {
        if runs.is_empty() {
            println!("{}: no runs (drawn directly)", spec.id);
        }
        for r in runs {
            let c = &r.config;
            let finished = is_finished(&r.dir);
            let new = seen.insert(r.dir.clone()) && !finished;
            unfinished += usize::from(new);
            let mut estimate = String::new();
            if new {
                // Runs that differ only by their seed take the same time: one timing for them.
                let key = RunConfig { seed: 0, ..c.clone() }.to_toml();
                let cost = match speed.get(&key) {
                    Some(s) => *s,
                    None => {
                        let s = measure_run_cost(c)?;
                        speed.insert(key, s);
                        s
                    }
                };
                let secs = cost.run_secs(c);
                total_steps += c.steps + c.train.prefill_steps;
                total_secs += secs;
                estimate = format!(" estimate={:.1}min", secs / 60.0);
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
        "total: {} distinct unfinished runs, {} environment steps, estimated {:.1} h of one core ({:.1} h with --jobs {}); estimate = the mean training step timed here (dtqn bench, {TIMED_STEPS} steps at the run's mean ε) × steps, plus one evaluation timed at the start × evaluations, plus the prefill; run it on an idle machine",
        unfinished,
        total_steps,
        hours,
        hours / o.jobs.max(1) as f64,
        o.jobs
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_costs_its_steps_its_evaluations_and_its_prefill() {
        let mut c =
            crate::scale::Scale::Smoke.config("hallway", super::super::catalogue::DTQN, 1).unwrap();
        (c.steps, c.eval.period, c.train.prefill_steps) = (1_000, 300, 40);
        // Evaluations at steps 0, 300, 600 and 900, as the loop makes them (`step % period`).
        let cost = RunCost { step_s: 0.01, eval_s: 2.0, prefill_step_s: 0.5 };
        assert!((cost.run_secs(&c) - (10.0 + 4.0 * 2.0 + 20.0)).abs() < 1e-9);
        c.steps = 900;
        assert!((cost.run_secs(&c) - (9.0 + 3.0 * 2.0 + 20.0)).abs() < 1e-9);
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
