//! `--emit slurm DIR`: the runs of a reproduction as a Slurm job array.
//!
//! `DIR/manifest.tsv` lists one run per line (`index`, `env`, `config`, `out`); `DIR/job.sh` is
//! an `sbatch` script whose array task `i` trains line `i` with `dtqn train --resume`, so a
//! resubmitted array finishes what a preempted one left. Afterwards `dtqn reproduce ID
//! --plot-only` (same `--out`) draws the figure from what the tasks wrote.

use crate::reproduce::PlannedRun;
use anyhow::Context;
use std::io::Write;
use std::path::Path;

/// Writes the manifest, each run's config and the array script into `dir`.
pub fn emit(runs: &[&PlannedRun], dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir.join("logs"))
        .with_context(|| format!("creating {}", dir.display()))?;
    let abs = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let mut manifest = crate::fs::create(dir.join("manifest.tsv"))?;
    let mut n = 0;
    let mut seen = std::collections::HashSet::new();
    for run in runs {
        if !seen.insert(run.dir.clone()) {
            continue;
        }
        crate::fs::create_dir_all(&run.dir)?;
        let cfg = run.dir.join(crate::run_dir::REQUESTED);
        crate::fs::write(&cfg, run.config.to_toml())?;
        writeln!(
            manifest,
            "{n}\t{}\t{}\t{}",
            run.config.env.name,
            abs(&cfg).display(),
            abs(&run.dir).display()
        )?;
        n += 1;
    }
    let exe = std::env::current_exe().context("locating the dtqn executable")?;
    let dir_abs = abs(dir);
    let script = format!(
        r#"#!/bin/bash
#SBATCH --job-name=dtqn-reproduce
#SBATCH --array=0-{last}
#SBATCH --cpus-per-task=1
#SBATCH --output={logs}/%A_%a.out
# Trains line SLURM_ARRAY_TASK_ID of manifest.tsv; resubmitting resumes unfinished runs.
set -euo pipefail
DTQN="${{DTQN_BIN:-{exe}}}"
line=$(awk -F'\t' -v i="$SLURM_ARRAY_TASK_ID" '$1 == i' "{manifest}")
IFS=$'\t' read -r _ env cfg out <<< "$line"
exec "$DTQN" train --env "$env" --config "$cfg" --out "$out" --resume --quiet
"#,
        last = n.max(1) - 1,
        logs = dir_abs.join("logs").display(),
        exe = exe.display(),
        manifest = dir_abs.join("manifest.tsv").display(),
    );
    let job = dir.join("job.sh");
    crate::fs::write(&job, script)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&job, std::fs::Permissions::from_mode(0o755))
            .with_context(|| format!("making {} executable", job.display()))?;
    }
    println!("wrote {} ({n} runs) and {}", dir.join("manifest.tsv").display(), job.display());
    println!("submit with `sbatch {}`, then draw with --plot-only", job.display());
    Ok(())
}
