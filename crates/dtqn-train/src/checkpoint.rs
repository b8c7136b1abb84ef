//! Checkpoint files: everything a run needs to continue exactly where it stopped.
//!
//! Layout: the 8-byte magic `DTQNCKP3`, a little-endian CRC-32 of the payload, then the payload
//! (postcard). Writes go to a temporary file that is synced and renamed over the old checkpoint,
//! so a kill at any moment leaves either the old or the new checkpoint, never a torn one.

use anyhow::{Context, bail};
use dtqn_analysis::RunningMean;
use dtqn_replay::{ReplayBuffer, ReplayRng};
use serde::{Deserialize, Serialize};
use std::path::Path;

use crate::schedule::Epsilon;

const MAGIC: &[u8; 8] = b"DTQNCKP3";
/// Earlier formats (1: before the replay buffer's tail windows; 2: before its prefill layouts
/// and the 100-update loss means), refused with a clear message.
const OLD_MAGICS: [(&[u8; 8], u32); 2] = [(b"DTQNCKP1", 1), (b"DTQNCKP2", 2)];

/// The in-progress training episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeSnapshot {
    /// The last ≤ k observations (flattened), the acting context.
    pub history: Vec<f32>,
    /// Steps taken in the episode.
    pub t: u64,
    /// The network's acting state (JSON; recurrent networks' hidden state and last action).
    pub act_state: String,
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
    /// Running means of the update statistics (in `UpdateStats::NAMES` order) over the last
    /// `eval.loss_window` updates.
    pub loss_means: [RunningMean; 8],
    /// Policy network (burnpack bytes).
    pub policy: Vec<u8>,
    /// Target network (burnpack bytes).
    pub target: Vec<u8>,
    /// Optimizer state (burnpack bytes).
    pub optimizer: Vec<u8>,
    /// Replay buffer.
    pub replay: ReplayBuffer,
}

/// Writes `magic + CRC + payload` to `path` atomically (write, sync, rename).
fn write_framed(path: &Path, magic: &[u8; 8], payload: &[u8]) -> anyhow::Result<()> {
    let mut bytes = Vec::with_capacity(12 + payload.len());
    bytes.extend_from_slice(magic);
    bytes.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    bytes.extend_from_slice(payload);
    crate::write_atomically(path, &bytes)
}

/// Reads a framed file: its magic and its CRC-checked payload.
fn read_framed(path: &Path) -> anyhow::Result<([u8; 8], Vec<u8>)> {
    let bytes =
        std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    if let Some((_, format)) =
        OLD_MAGICS.iter().find(|(m, _)| bytes.len() >= 8 && &bytes[..8] == *m)
    {
        bail!(
            "{} was written by an older dtqn (checkpoint format {format}) and cannot be read by \
             this version; start the run again",
            path.display()
        );
    }
    if bytes.len() < 12 || (&bytes[..8] != MAGIC && &bytes[..8] != POLICY_MAGIC) {
        bail!("{} is not a dtqn checkpoint", path.display());
    }
    let crc = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if crc32fast::hash(&bytes[12..]) != crc {
        bail!("checkpoint {} is corrupt (checksum mismatch)", path.display());
    }
    Ok((bytes[..8].try_into().expect("8 bytes"), bytes[12..].to_vec()))
}

/// Writes `snapshot` to `path` atomically.
pub fn save(path: &Path, snapshot: &Snapshot) -> anyhow::Result<()> {
    let payload = postcard::to_stdvec(snapshot).context("encoding the checkpoint")?;
    write_framed(path, MAGIC, &payload)
}

/// Reads a checkpoint, rejecting files that are truncated, corrupt or not checkpoints.
pub fn load(path: &Path) -> anyhow::Result<Snapshot> {
    let (magic, payload) = read_framed(path)?;
    if &magic != MAGIC {
        bail!(
            "{} is a policy file, not a training checkpoint (it cannot be resumed)",
            path.display()
        );
    }
    postcard::from_bytes(&payload)
        .with_context(|| format!("decoding checkpoint {}", path.display()))
}

const POLICY_MAGIC: &[u8; 8] = b"DTQNPOL1";

/// A policy alone: the configuration that builds its network, and its weights.
#[derive(Serialize, Deserialize)]
pub struct PolicyFile {
    /// The resolved configuration (network, domain, evaluation protocol).
    pub config_toml: String,
    /// Network weights (burnpack bytes).
    pub weights: Vec<u8>,
    /// The training step it was saved after (`None` for an imported policy).
    pub step_done: Option<u64>,
}

/// Writes a policy file (`dtqn import-torch`), atomically.
pub fn save_policy(path: &Path, config_toml: &str, weights: Vec<u8>) -> anyhow::Result<()> {
    let policy = PolicyFile { config_toml: config_toml.into(), weights, step_done: None };
    let payload = postcard::to_stdvec(&policy).context("encoding the policy")?;
    write_framed(path, POLICY_MAGIC, &payload)
}

/// Reads the policy of a training checkpoint or of a policy file.
pub fn load_policy(path: &Path) -> anyhow::Result<PolicyFile> {
    let (magic, payload) = read_framed(path)?;
    let decode = || format!("decoding {}", path.display());
    if &magic == POLICY_MAGIC {
        return postcard::from_bytes(&payload).with_context(decode);
    }
    let snap: Snapshot = postcard::from_bytes(&payload).with_context(decode)?;
    Ok(PolicyFile {
        config_toml: snap.config_toml,
        weights: snap.policy,
        step_done: Some(snap.step_done),
    })
}
