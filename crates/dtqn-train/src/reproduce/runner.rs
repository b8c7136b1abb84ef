//! A figure's plan of runs and the process runner that trains them, `jobs` at a time.

use super::catalogue::{FigureKind, FigureSpec, SeriesKind};
use crate::config::RunConfig;
use crate::device::DeviceChoice;
use crate::scale::Scale;
use anyhow::{Context, bail};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// One planned run.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Domain.
    pub domain: &'static str,
    /// Series.
    pub series: SeriesKind,
    /// Seed.
    pub seed: u64,
    /// Its resolved configuration.
    pub config: RunConfig,
    /// Its directory.
    pub dir: PathBuf,
}

/// The runs `spec` needs at `scale` with `seeds` seeds (1..=seeds), under `out`.
pub fn plan(
    spec: &FigureSpec,
    scale: Scale,
    seeds: u64,
    device: DeviceChoice,
    out: &Path,
) -> anyhow::Result<Vec<PlannedRun>> {
    let mut runs = Vec::new();
    if matches!(spec.kind, FigureKind::Gridverse | FigureKind::Hyperparameters) {
        return Ok(runs);
    }
    // Attention and position figures read one trained agent per domain (seed 1).
    let seeds =
        if matches!(spec.kind, FigureKind::Attention | FigureKind::Positions) { 1 } else { seeds };
    for &domain in &spec.domains {
        for &series in &spec.series {
            for seed in 1..=seeds {
                let mut config = scale.config(domain, series, seed)?;
                config.device = device;
                let dir = out
                    .join("runs")
                    .join(scale.name())
                    .join(domain)
                    .join(series.key())
                    .join(format!("seed-{seed}"));
                runs.push(PlannedRun { domain, series, seed, config, dir });
            }
        }
    }
    Ok(runs)
}

/// Whether a `dtqn train` holds `dir` (its run-directory lock).
fn held_by_live_process(dir: &Path) -> bool {
    crate::lock::RunLock::is_held(dir)
}

pub(crate) fn is_finished(dir: &Path) -> bool {
    dir.join(crate::trainer::files::FINISHED).exists()
}

/// Whether `run` is done: finished with the planned settings. A finished run that asked for
/// fewer steps is not ([`check_settings`] lets only that difference through; `dtqn train
/// --resume` extends it).
pub(crate) fn is_done(run: &PlannedRun) -> bool {
    is_finished(&run.dir) && stored_config(&run.dir).ok().flatten().as_ref() == Some(&run.config)
}

/// The configuration a run directory's `config.toml` holds, if it has one.
fn stored_config(dir: &Path) -> anyhow::Result<Option<RunConfig>> {
    let path = dir.join(crate::trainer::files::CONFIG);
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    RunConfig::from_toml(&text, &path.display().to_string()).map(Some)
}

/// Refuses a plan whose directories hold runs made with other settings (an earlier scale, say):
/// resuming would fail, and drawing would put their curves under this plan's name. A finished
/// run with fewer steps than planned passes (it is extended); an unfinished one does not.
/// Nothing is changed; the error names each such run and its first differing setting.
pub fn check_settings(runs: &[PlannedRun]) -> anyhow::Result<()> {
    let mut stale = Vec::new();
    for r in runs {
        let finished = is_finished(&r.dir);
        let Some(stored) = stored_config(&r.dir)? else {
            if finished {
                stale.push(format!("{} (finished, but has no config.toml)", r.dir.display()));
            }
            continue;
        };
        // Only a finished run can be extended (an unfinished one must resume as it started).
        let extends = finished && crate::trainer::extension_of(&stored, &r.config).is_some();
        if stored == r.config || extends {
            continue;
        }
        let (old, new) = (stored.to_toml(), r.config.to_toml());
        let differs = new.lines().zip(old.lines()).find(|(n, o)| n != o).map_or_else(
            || ": its config.toml differs from the plan".to_string(),
            |(n, o)| format!(": `{o}`, planned `{n}`"),
        );
        stale.push(format!("{}{differs}", r.dir.display()));
    }
    if stale.is_empty() {
        return Ok(());
    }
    let shown = stale.len().min(5);
    bail!(
        "{} run directories of this plan hold runs made with other settings; nothing was run \
         or drawn. Move them aside (or choose another --out) and run again:\n  {}{}",
        stale.len(),
        stale[..shown].join("\n  "),
        if stale.len() > shown {
            format!("\n  … and {} more", stale.len() - shown)
        } else {
            String::new()
        }
    )
}

/// A run that wrote results but was stopped before its first checkpoint: it cannot be resumed,
/// so it is started again.
fn stopped_before_first_checkpoint(dir: &Path) -> bool {
    use crate::trainer::files;
    dir.join(files::RESULTS).exists() && !dir.join(files::CHECKPOINT).exists() && !is_finished(dir)
}

/// Runs every unfinished run, `jobs` at a time, as `dtqn train` child processes (the current
/// executable). Finished runs are skipped (those with fewer steps than planned are extended);
/// interrupted ones resume from their checkpoints, and those stopped before their first
/// checkpoint start again, their files moved into an `archive-N` folder of the run directory
/// (nothing is deleted).
pub fn execute(runs: &[PlannedRun], jobs: usize, quiet: bool) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating the dtqn executable")?;
    let todo: Vec<&PlannedRun> = runs.iter().filter(|r| !is_done(r)).collect();
    let skipped = runs.len() - todo.len();
    if !quiet {
        eprintln!(
            "{} runs: {} already finished, {} to run ({} at a time)",
            runs.len(),
            skipped,
            todo.len(),
            jobs
        );
    }
    let mut pending: std::collections::VecDeque<&PlannedRun> = todo.into_iter().collect();
    let mut active: Vec<(std::process::Child, &PlannedRun, Instant)> = Vec::new();
    let mut done = skipped;
    let mut failures = Vec::new();
    let (started_all, mut run_secs, ran) = (Instant::now(), 0.0, pending.len());
    loop {
        let mut deferred = 0;
        while active.len() < jobs.max(1) && deferred < pending.len() {
            let Some(run) = pending.pop_front() else { break };
            // A run still trained by an earlier, killed `reproduce` (its orphaned child) is
            // waited for, not started twice.
            if held_by_live_process(&run.dir) {
                pending.push_back(run);
                deferred += 1;
                continue;
            }
            std::fs::create_dir_all(&run.dir)
                .with_context(|| format!("creating {}", run.dir.display()))?;
            if stopped_before_first_checkpoint(&run.dir)
                && let Some(archive) = crate::trainer::archive_run(&run.dir)?
            {
                eprintln!(
                    "{} {} seed {}: stopped before its first checkpoint, so it starts again \
                     (its earlier files are in {})",
                    run.domain,
                    run.series.key(),
                    run.seed,
                    archive.display()
                );
            }
            let requested = run.dir.join(crate::run_dir::REQUESTED);
            crate::fs::write(&requested, run.config.to_toml())?;
            // Appended to: a resumed run's log keeps what its earlier attempts printed.
            let mut log = crate::fs::append(run.dir.join(crate::run_dir::TRAIN_LOG))?;
            {
                use std::io::Write;
                let now = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs());
                writeln!(log, "--- dtqn reproduce: started at unix time {now}")?;
            }
            let child = std::process::Command::new(&exe)
                .args(["train", "--env", &run.config.env.name, "--config"])
                .arg(&requested)
                .arg("--out")
                .arg(&run.dir)
                .args(["--resume", "--quiet"])
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .context("starting dtqn train")?;
            active.push((child, run, Instant::now()));
        }
        if active.is_empty() && !pending.is_empty() {
            std::thread::sleep(Duration::from_millis(500));
            continue;
        }
        if active.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
        let mut i = 0;
        while i < active.len() {
            if let Some(status) = active[i].0.try_wait()? {
                let (_, run, started) = active.remove(i);
                done += 1;
                let secs = started.elapsed().as_secs_f64();
                run_secs += secs;
                let what = format!("{} {} seed {}", run.domain, run.series.key(), run.seed);
                if status.success() {
                    if !quiet {
                        eprintln!("[{done}/{}] {what}: {secs:.0} s", runs.len());
                    }
                } else {
                    failures.push(format!(
                        "{what} (see {})",
                        run.dir.join(crate::run_dir::TRAIN_LOG).display()
                    ));
                }
            } else {
                i += 1;
            }
        }
    }
    if !quiet && ran > 0 {
        eprintln!("{}", time_summary(ran, started_all.elapsed().as_secs_f64(), run_secs, jobs));
    }
    if !failures.is_empty() {
        bail!("{} runs failed: {}", failures.len(), failures.join("; "));
    }
    Ok(())
}

/// The line `execute` ends with: the wall time of the `ran` runs and their summed time, in the
/// units `--dry-run` estimates them in, so the two can be laid side by side.
fn time_summary(ran: usize, wall_secs: f64, run_secs: f64, jobs: usize) -> String {
    format!(
        "{ran} runs took {:.2} h ({jobs} at a time), {:.2} h of one core summed over the runs \
         (`--dry-run` estimates the summed time, without evaluations)",
        wall_secs / 3600.0,
        run_secs / 3600.0
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_time_summary_states_wall_and_summed_hours() {
        let line = super::time_summary(24, 3_780.0, 7_200.0, 2);
        assert!(
            line.starts_with("24 runs took 1.05 h (2 at a time), 2.00 h of one core"),
            "{line}"
        );
    }
}
