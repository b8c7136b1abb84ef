//! `reproduce --dry-run`: the plan and its estimated time, from one timed training step per
//! distinct network.

use super::ReproduceOptions;
use super::catalogue::FigureSpec;
use super::runner::{PlannedRun, is_finished};
use crate::config::RunConfig;

/// Training steps a dry run times per distinct configuration (medians of these).
const TIMED_STEPS: u64 = 30;

/// Seconds one training step of `cfg` takes here (`dtqn bench`'s medians of acting, the
/// environment step, sampling and the update, over [`TIMED_STEPS`] steps), for `--dry-run`
/// estimates.
pub fn measure_step_secs(cfg: &RunConfig) -> anyhow::Result<f64> {
    let r = crate::trainer::bench(cfg, TIMED_STEPS, cfg.train.batch_size as u64)?;
    Ok((r.update_ms_median + r.sample_ms_median + r.act_ms_median + r.env_ms_median) / 1e3)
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
    for (spec, runs) in specs.iter().zip(plans) {
        if runs.is_empty() {
            println!("{}: no runs (drawn directly)", spec.id);
        }
        for r in runs {
            let c = &r.config;
            let finished = is_finished(&r.dir);
            let new = seen.insert(r.dir.clone()) && !finished;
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
                if finished { " (finished)" } else { "" },
                estimate
            );
        }
    }
    let hours = total_secs / 3600.0;
    println!(
        "total: {} distinct unfinished runs, {} environment steps, estimated {:.1} h of one core ({:.1} h with --jobs {}); estimate = one training step timed here (dtqn bench) × steps, evaluations not included",
        seen.len(),
        total_steps,
        hours,
        hours / o.jobs.max(1) as f64,
        o.jobs
    );
    Ok(())
}
