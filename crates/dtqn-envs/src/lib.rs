//! The partially observable domains of the DTQN paper.
//!
//! Invariant: this crate knows nothing of tensors, networks or training. Environments follow
//! Gymnasium's semantics (`reset` → observation, `step` → observation, reward, terminated,
//! truncated, info), observations are `f64` vectors (discrete features hold exact small integers),
//! and every environment can save and restore its full dynamic state (RNG included) so that a
//! training run can be checkpointed at any step.
//!
//! Build environments by name through [`registry::make_env`]; [`registry::list_envs`] lists them.

pub mod car_flag;
pub mod conformance;
pub mod cue_corridor;
#[cfg(feature = "draw")]
pub mod draw;
pub mod env;
pub mod gridverse;
pub mod memory_cards;
pub mod pomdp;
pub mod registry;
pub mod time_limit;

pub use env::{EnvError, EnvRng, EnvSpec, Environment, Observation, ObservationSpec, Step};
pub use registry::{EnvConfig, list_envs, make_env};
pub use time_limit::TimeLimit;
