//! `reproduce --dry-run`: the plan and its estimated time, from one timed training step per
//! distinct network.

use super::ReproduceOptions;
use super::catalogue::FigureSpec;
use super::runner::{PlannedRun, is_done};
use crate::config::{ExplorationConfig, ResolvedConfig, RunConfig};
use crate::schedule::Epsilon;

/// Training steps a dry run times per distinct configuration.
const TIMED_STEPS: u64 = 60;

/// Seconds one training step of `cfg` takes here: the mean over [`TIMED_STEPS`] steps of the real
/// loop (`dtqn bench`: acting, the environment, sampling, the update and the target copies), for
/// `--dry-run` estimates. The mean, not the median: a run's time is the sum of its steps, and the
/// medians of the phases missed a quarter of it on the laptop scale. The timed steps act with ε
/// fixed at the run's mean ε ([`mean_epsilon`]): the first steps of a run act almost only at
/// random, which skips the acting forward that most of its steps pay. Measured on an idle
/// machine it is the time of one run per core; other work running meanwhile inflates it.
pub fn measure_step_secs(cfg: &RunConfig) -> anyhow::Result<f64> {
    let mut timed = cfg.clone();
    timed.exploration = ExplorationConfig::constant(mean_epsilon(&cfg.clone().resolve()?));
    let r = crate::trainer::bench(&timed, TIMED_STEPS, cfg.train.batch_size as u64, false)?;
    Ok(1.0 / r.steps_per_s)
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
    let mut speed: HashMap<String, f64> = HashMap::new();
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
            let finished = is_done(r);
            let new = seen.insert(r.dir.clone()) && !finished;
            unfinished += usize::from(new);
            let mut estimate = String::new();
            if new {
                // Runs that differ only by their seed take the same time: one timing for them.
                let key = RunConfig { seed: 0, ..c.clone() }.to_toml();
                let secs = match speed.get(&key) {
                    Some(s) => *s,
                    None => {
                        let s = measure_step_secs(c)?;
                        speed.insert(key, s);
                        s
                    }
                };
                total_steps += c.steps + c.train.prefill_steps;
                total_secs += secs * c.steps as f64;
                estimate = format!(" estimate={:.1}min", secs * c.steps as f64 / 60.0);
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
        "total: {} distinct unfinished runs, {} environment steps, estimated {:.1} h of one core ({:.1} h with --jobs {}); estimate = the mean training step timed here (dtqn bench, {TIMED_STEPS} steps at the run's mean ε) × steps, evaluations not included; run it on an idle machine",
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
