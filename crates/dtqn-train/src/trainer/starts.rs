//! `starts.json` in a run directory: the step each start of the run (the first, and every
//! resume or extension) began at and the update path it trained on.
//!
//! A run's bits depend on its update path (the fused kernels' instruction set among them:
//! results repeat per CPU kind), so a run resumed on another kind of CPU is no longer the run a
//! single start on either would have made. This file is how the trainer notices that at the
//! resume, and how `finished.json` says it afterwards.

use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One start of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Start {
    /// The first training step of this start (0 for the first).
    pub step: u64,
    /// `UpdateRoute::name` of this start.
    pub update_path: String,
}

/// The starts recorded in `out`; none where the file does not exist (a run made before it
/// did), the path of `finished.json` as the first start where that names one (a run extended
/// after it finished).
pub fn read(out: &Path) -> anyhow::Result<Vec<Start>> {
    let path = out.join(super::files::STARTS);
    if !path.exists() {
        let recorded =
            finished_json(&out.join(super::files::FINISHED)).and_then(|j| update_path(&j));
        return Ok(recorded.map(|p| Start { step: 0, update_path: p }).into_iter().collect());
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a list of starts", path.display()))
}

/// A `finished.json` as JSON, where it exists and parses.
pub fn finished_json(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

/// A `finished.json`'s `update_path` (the path its last start trained on), where it names one.
pub fn update_path(finished: &serde_json::Value) -> Option<String> {
    finished.get("update_path")?.as_str().map(str::to_string)
}

/// Records a start at `step` on `update_path` after those `earlier` (what [`read`] gave), and
/// returns the warning to print where the last earlier start trained on another path.
pub fn record(
    out: &Path,
    mut earlier: Vec<Start>,
    step: u64,
    update_path: &str,
) -> anyhow::Result<Option<String>> {
    let warning = earlier.last().filter(|last| last.update_path != update_path).map(|last| {
        format!(
            "{} was trained to step {} on update path `{}` and goes on here on `{}`: from step \
             {step} on its rows are not those a run made in one go on either would have \
             (results repeat per CPU kind; finished.json will list both)",
            out.display(),
            step.saturating_sub(1),
            last.update_path,
            update_path
        )
    });
    earlier.push(Start { step, update_path: update_path.to_string() });
    let json = serde_json::to_string_pretty(&earlier).context("serialising the starts")?;
    crate::write_atomically(&out.join(super::files::STARTS), json.as_bytes())?;
    Ok(warning)
}

/// The distinct update paths of `starts`, in the order they were first used.
pub fn distinct_paths(starts: &[Start]) -> Vec<&str> {
    let mut paths: Vec<&str> = Vec::new();
    for s in starts {
        if !paths.contains(&s.update_path.as_str()) {
            paths.push(&s.update_path);
        }
    }
    paths
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resume_on_another_path_is_warned_of_and_recorded() {
        let dir = tempfile::tempdir().unwrap();
        assert!(read(dir.path()).unwrap().is_empty());
        assert_eq!(record(dir.path(), vec![], 0, "fused (AVX-512)").unwrap(), None);
        let starts = read(dir.path()).unwrap();
        assert_eq!(record(dir.path(), starts, 5_001, "fused (AVX-512)").unwrap(), None);
        let starts = read(dir.path()).unwrap();
        let warning = record(dir.path(), starts, 9_001, "fused (AVX2 + FMA)").unwrap();
        let warning = warning.expect("another path is warned of");
        assert!(
            warning.contains("trained to step 9000 on update path `fused (AVX-512)`"),
            "{warning}"
        );
        let starts = read(dir.path()).unwrap();
        assert_eq!(starts.iter().map(|s| s.step).collect::<Vec<_>>(), [0, 5_001, 9_001]);
        assert_eq!(distinct_paths(&starts), ["fused (AVX-512)", "fused (AVX2 + FMA)"]);
    }

    #[test]
    fn a_run_finished_before_the_file_existed_starts_from_its_finished_json() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("finished.json"), r#"{"steps": 10, "update_path": "p"}"#)
            .unwrap();
        assert_eq!(read(dir.path()).unwrap(), [Start { step: 0, update_path: "p".into() }]);
        std::fs::write(dir.path().join("starts.json"), "not json").unwrap();
        assert!(read(dir.path()).unwrap_err().to_string().contains("not a list of starts"));
    }
}
