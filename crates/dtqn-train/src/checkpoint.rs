//! Checkpoint files: everything a run needs to continue exactly where it stopped.
//!
//! Layout: the 8-byte magic `DTQNCKP1`, a little-endian CRC-32 of the payload, then the payload
//! (postcard). Writes go to a temporary file that is synced and renamed over the old checkpoint,
//! so a kill at any moment leaves either the old or the new checkpoint, never a torn one.

use anyhow::{Context, bail};
use dtqn_analysis::RunningMean;
use dtqn_replay::{ReplayBuffer, ReplayRng};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;

use crate::schedule::Epsilon;

const MAGIC: &[u8; 8] = b"DTQNCKP1";

/// The in-progress training episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSnapshot {
    /// The last ≤ k observations (flattened), the acting context.
    pub history: Vec<f32>,
    /// Steps taken in the episode.
    pub t: u64,
}

/// Sums of update statistics over the current evaluation period.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossSums {
    /// Updates summed.
    pub updates: u64,
    /// Sums of td_error, grad_norm, q_max, q_mean, q_min, target_max, target_mean, target_min.
    pub sums: [f64; 8],
}

/// The state of a run after a completed training step.
#[derive(Serialize, Deserialize)]
pub struct Snapshot {
    /// The resolved config the run was started with.
    pub config_toml: String,
    /// The last completed training step.
    pub step_done: u64,
    /// Wall-clock hours spent so far.
    pub hours: f64,
    /// ε schedule.
    pub epsilon: Epsilon,
    /// Exploration stream.
    pub explore_rng: rand_chacha::ChaCha8Rng,
    /// Replay-sampling stream.
    pub replay_rng: ReplayRng,
    /// Training environment (JSON).
    pub env_state: String,
    /// Evaluation environment (JSON).
    pub eval_env_state: String,
    /// Whether the evaluation environment has been seeded yet.
    pub eval_env_seeded: bool,
    /// Current training episode.
    pub episode: EpisodeSnapshot,
    /// Running means of success rate, return and length.
    pub eval_means: [RunningMean; 3],
    /// Evaluations done.
    pub evals_done: u64,
    /// Update statistics of the open period.
    pub loss_sums: LossSums,
    /// Policy network (burnpack bytes).
    pub policy: Vec<u8>,
    /// Target network (burnpack bytes).
    pub target: Vec<u8>,
    /// Optimizer state (burnpack bytes).
    pub optimizer: Vec<u8>,
    /// Replay buffer.
    pub replay: ReplayBuffer,
}

/// Writes `snapshot` to `path` atomically.
pub fn save(path: &Path, snapshot: &Snapshot) -> anyhow::Result<()> {
    let payload = postcard::to_stdvec(snapshot).context("encoding the checkpoint")?;
    let tmp = path.with_extension("tmp");
    {
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        f.write_all(MAGIC)?;
        f.write_all(&crc32fast::hash(&payload).to_le_bytes())?;
        f.write_all(&payload)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Reads a checkpoint, rejecting files that are truncated, corrupt or not checkpoints.
pub fn load(path: &Path) -> anyhow::Result<Snapshot> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        bail!("{} is not a dtqn checkpoint", path.display());
    }
    let crc = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    let payload = &bytes[12..];
    if crc32fast::hash(payload) != crc {
        bail!("checkpoint {} is corrupt (checksum mismatch)", path.display());
    }
    postcard::from_bytes(payload).with_context(|| format!("decoding checkpoint {}", path.display()))
}
