//! The DTQN trainer: configuration, the training loop, evaluation, logging, checkpoints, and the
//! `dtqn` command line.
//!
//! The only crate that touches devices, files and the command line. The loop in [`trainer`] is
//! generic over [`dtqn_model::QNetwork`]; [`config::RunConfig`] says which network to build.

pub mod checkpoint;
pub mod cli;
pub mod config;
pub mod denormals;
pub mod device;
pub mod figures;
pub(crate) mod fs;
pub mod lock;
pub mod networks;
pub mod overestimate;
pub mod parity;
pub mod parity_update;
pub mod presets;
pub mod progress;
pub mod render;
pub mod repeat;
pub mod reproduce;
pub mod run_dir;
pub mod runplot;
pub mod scale;
pub mod schedule;
pub mod slurm;
pub mod trainer;
pub mod update_route;

pub use config::{RunConfig, paper_config};
pub use presets::preset;
pub use trainer::{TrainOptions, TrainSummary, train};

use anyhow::Context;

/// Writes `bytes` to `path` through a synced temporary file renamed over it, so that a kill or a
/// full disk leaves the old file or the new one, never a torn or empty one.
pub fn write_atomically(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    use std::io::Write;
    let tmp = path.with_extension("tmp");
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("writing {}", path.display()));
    }
    Ok(())
}

/// Reads a text file, gunzipping it when its name ends in `.gz`.
pub fn read_maybe_gz(path: &std::path::Path) -> anyhow::Result<String> {
    let bytes = read_bytes_maybe_gz(path)?;
    String::from_utf8(bytes).with_context(|| format!("{} is not UTF-8 text", path.display()))
}

/// Reads a file, gunzipping it when its name ends in `.gz`.
pub fn read_bytes_maybe_gz(path: &std::path::Path) -> anyhow::Result<Vec<u8>> {
    use std::io::Read;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if path.extension().is_none_or(|e| e != "gz") {
        return Ok(bytes);
    }
    let mut out = Vec::new();
    flate2::read::GzDecoder::new(bytes.as_slice())
        .read_to_end(&mut out)
        .with_context(|| format!("decompressing {}", path.display()))?;
    Ok(out)
}

/// Loads a PyTorch `state_dict` (`.pt`, or `.pt.gz` as the repository stores its test cases).
pub fn load_state_dict(path: &std::path::Path) -> anyhow::Result<dtqn_model::torch::StateDict> {
    if path.extension().is_none_or(|e| e != "gz") {
        return Ok(dtqn_model::torch::StateDict::load(path)?);
    }
    let mut tmp = tempfile::NamedTempFile::new().context("a temporary file")?;
    std::io::Write::write_all(&mut tmp, &read_bytes_maybe_gz(path)?)?;
    dtqn_model::torch::StateDict::load(tmp.path())
        .with_context(|| format!("reading {}", path.display()))
}
