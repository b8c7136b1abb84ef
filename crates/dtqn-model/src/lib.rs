//! The DTQN network and the pieces every Q-network shares.
//!
//! Invariant: this crate knows nothing of environments, replay, files or the command line.
//! Model code has no backend type parameter: burn 0.22 keeps the backend in the [`Device`]
//! (`burn::tensor::Device`), so the same network runs on flex or wgpu.
//!
//! * [`QNetwork`] — the trait the trainer is generic over: `[B, L, obs_dim] → [B, L, n_actions]`.
//! * [`Dtqn`] / [`DtqnConfig`] — the Deep Transformer Q-Network (REFERENCE-BEHAVIOUR §2).
//! * [`update`] — the double-DQN TD loss, global-norm clipping and the optimizer step, shared by
//!   the trainer and the benchmarks.
//!
//! [`Device`]: burn::tensor::Device

pub mod attention;
pub mod dtqn;
pub mod embedding;
pub mod gate;
pub mod init;
pub mod position;
pub mod qnetwork;
pub mod torch;
pub mod transformer;
pub mod update;

pub use dtqn::{Dtqn, DtqnConfig};
pub use qnetwork::{InputSpec, ObsKind, QNetwork, QNetworkConfig, Windows};
