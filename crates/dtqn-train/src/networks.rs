//! From a run configuration to a concrete network: the one place that knows every model.
//!
//! Code that works with any network (training, evaluation, import, parity, parameter counts)
//! implements [`WithNetwork`] once, generically, and [`with_network`] calls it with the
//! configuration of the model the run names.

use crate::config::{BaselineOptions, ModelKind, RunConfig};
use dtqn_baselines::{AdrqnConfig, AttnConfig, DarqnConfig, DqnConfig, DrqnConfig};
use dtqn_model::DtqnConfig;
use dtqn_model::torch::FromTorch;
use dtqn_model::{QNetwork, QNetworkConfig};

/// Which network, with every setting its construction reads.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkChoice {
    /// The family.
    pub model: ModelKind,
    /// Sizes and DTQN variants.
    pub network: DtqnConfig,
    /// Baseline options.
    pub baselines: BaselineOptions,
    /// Training batch size (ADRQN's reference parameter count depends on it).
    pub batch_size: usize,
}

impl NetworkChoice {
    /// The network a run trains.
    pub fn of(cfg: &RunConfig) -> Self {
        Self {
            model: cfg.model,
            network: cfg.network.clone(),
            baselines: cfg.baselines.clone(),
            batch_size: cfg.train.batch_size,
        }
    }
}

/// Something to do with a network config of any type.
pub trait WithNetwork {
    /// What it produces.
    type Output;
    /// Does it with `net_cfg`.
    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: FromTorch;
}

/// Calls `job` with the network configuration of `choice.model`, sized by `choice.network`.
pub fn with_network<J: WithNetwork>(choice: &NetworkChoice, job: J) -> J::Output {
    let n = &choice.network;
    match choice.model {
        ModelKind::Dtqn => job.run(n.clone()),
        ModelKind::Dqn => {
            job.run(DqnConfig { d_model: n.d_model, obs_embed_per_dim: n.obs_embed_per_dim })
        }
        ModelKind::Drqn => {
            job.run(DrqnConfig { d_model: n.d_model, obs_embed_per_dim: n.obs_embed_per_dim })
        }
        ModelKind::Adrqn => job.run(AdrqnConfig {
            d_model: n.d_model,
            obs_embed_per_dim: n.obs_embed_per_dim,
            reference_batch: choice.batch_size,
        }),
        ModelKind::Darqn => job.run(DarqnConfig {
            d_model: n.d_model,
            obs_embed_per_dim: n.obs_embed_per_dim,
            input: choice.baselines.darqn_input,
        }),
        ModelKind::Attn => job.run(AttnConfig {
            d_model: n.d_model,
            n_heads: n.n_heads,
            obs_embed_per_dim: n.obs_embed_per_dim,
            position: n.position,
        }),
    }
}

/// The parameter counts of the network `cfg` trains: (total as the reference prints it,
/// trainable).
pub fn param_counts(cfg: &RunConfig) -> anyhow::Result<(usize, usize)> {
    struct Count<'a>(&'a RunConfig);
    impl WithNetwork for Count<'_> {
        type Output = anyhow::Result<(usize, usize)>;
        fn run<C>(self, net_cfg: C) -> Self::Output
        where
            C: QNetworkConfig,
            C::Network: FromTorch,
        {
            let spec = crate::trainer::run_input_spec(self.0)?;
            let net = net_cfg.init(&spec, self.0.seed, &burn::tensor::Device::flex());
            Ok((net.reference_param_count(), net.trainable_param_count()))
        }
    }
    with_network(&NetworkChoice::of(cfg), Count(cfg))
}
