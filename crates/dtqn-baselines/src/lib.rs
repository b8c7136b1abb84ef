//! The paper's baseline Q-networks (REFERENCE-BEHAVIOUR §3), all behind
//! [`dtqn_model::QNetwork`] so that the trainer runs them unchanged:
//!
//! * [`Dqn`] — no memory, one observation;
//! * [`RecurrentQNet`] — DRQN ([`DrqnConfig`]), ADRQN ([`AdrqnConfig`], previous action
//!   embedded) and DARQN ([`DarqnConfig`], soft attention conditioned on the LSTM state);
//! * [`Attn`] — one attention + FFN block without LayerNorm.
//!
//! Every network loads the reference's PyTorch `state_dict` through
//! [`dtqn_model::torch::FromTorch`].

pub mod attn;
pub mod dqn;
pub mod head;
pub mod lstm;
pub mod recurrent;

pub use attn::{Attn, AttnConfig};
pub use dqn::{Dqn, DqnConfig};
pub use recurrent::{
    AdrqnConfig, DarqnConfig, DarqnInput, DrqnConfig, RecurrentQNet, RecurrentState,
};
