//! Observation embeddings (REFERENCE-BEHAVIOUR §2.1).

use crate::init::{self, ParamRng};
use crate::qnetwork::{InputSpec, ObsKind};
use crate::torch::{StateDict, TorchError};
use burn::module::Module;
use burn::nn::{Embedding, Linear};
use burn::tensor::{Device, Int, Tensor};

/// Maps observations `[B, L, obs_dim]` to tokens `[B, L, d_model]`.
///
/// Discrete: ONE shared table of `vocab × per_feature` rows looked up by every feature, the
/// `obs_dim × per_feature` values concatenated in feature order, then `Linear(·, d_model)`.
/// Continuous: `Linear(obs_dim, d_model)` on the raw values.
#[derive(Module, Debug)]
pub enum ObservationEmbedding {
    /// Shared table + projection.
    Discrete(DiscreteEmbedding),
    /// Linear projection of raw features.
    Continuous(Linear),
}

/// The discrete form of [`ObservationEmbedding`].
#[derive(Module, Debug)]
pub struct DiscreteEmbedding {
    /// The shared table `[vocab, per_feature]`.
    pub table: Embedding,
    /// `Linear(obs_dim · per_feature, d_model)`.
    pub proj: Linear,
}

impl ObservationEmbedding {
    /// Builds the embedding of `spec`'s observations; `per_feature` is the reference's
    /// `--obsembed` (8).
    pub fn new(
        spec: &InputSpec,
        per_feature: usize,
        d_model: usize,
        rng: &mut ParamRng,
        device: &Device,
    ) -> Self {
        let obs_dim = spec.obs_dim;
        match &spec.obs_kind {
            ObsKind::Discrete { vocab_size } => {
                let table = init::embedding(rng, *vocab_size, per_feature, device);
                let proj = init::linear(rng, obs_dim * per_feature, d_model, true, device);
                Self::Discrete(DiscreteEmbedding { table, proj })
            }
            ObsKind::Continuous => {
                Self::Continuous(init::linear(rng, obs_dim, d_model, true, device))
            }
        }
    }

    /// `[B, L, obs_dim]` → `[B, L, d_model]`.
    pub fn forward(&self, obs: Tensor<3>) -> Tensor<3> {
        match self {
            Self::Discrete(e) => {
                let [b, l, f] = obs.dims();
                let ids: Tensor<2, Int> = obs.reshape([b, l * f]).int();
                let emb = e.table.forward(ids); // [B, L·F, per]
                let per = emb.dims()[2];
                e.proj.forward(emb.reshape([b, l, f * per]))
            }
            Self::Continuous(proj) => proj.forward(obs),
        }
    }
}

impl ObservationEmbedding {
    /// Takes the parameters of the reference's `ObservationEmbedding` under `prefix`
    /// (`{prefix}.embedding.0` table and `.2` projection; continuous: `{prefix}.embedding`).
    pub fn load_torch(
        self,
        state: &StateDict,
        prefix: &str,
        device: &Device,
    ) -> Result<Self, TorchError> {
        Ok(match self {
            Self::Discrete(e) => Self::Discrete(DiscreteEmbedding {
                table: state.embedding(&e.table, &format!("{prefix}.embedding.0"), device)?,
                proj: state.linear(&e.proj, &format!("{prefix}.embedding.2"), device)?,
            }),
            Self::Continuous(l) => {
                Self::Continuous(state.linear(&l, &format!("{prefix}.embedding"), device)?)
            }
        })
    }
}
