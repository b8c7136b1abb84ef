//! The paper's baseline Q-networks — DQN, DRQN, ADRQN, DARQN and ATTN — implemented against
//! `dtqn_model::QNetwork` so the trainer runs them unchanged.
//!
//! This crate holds no network yet: the baselines are the next piece of work. `dtqn train
//! --model` accepts `dtqn` only until they land, and says so for any other name.
