//! The catalogue of networks: every model `dtqn` trains, listed once with its name, label,
//! colour and constructor, and read by the CLI, the trainer, `reproduce` and the plots.
//!
//! Adding a network is its file (in dtqn-baselines or dtqn-model), a [`ModelKind`] variant, one
//! [`NETWORKS`] entry and one arm of [`with_network`] (the compiler points at it). Code that
//! works with any network (training, evaluation, import, parity, parameter counts) implements
//! [`WithNetwork`] once, generically, and [`with_network`] calls it with the configuration of the
//! model the run names.

use crate::config::{BaselineOptions, RunConfig};
use anyhow::bail;
use dtqn_baselines::{AdrqnConfig, AttnConfig, DarqnConfig, DqnConfig, DrqnConfig};
use dtqn_fused::FusedUpdate;
use dtqn_model::DtqnConfig;
use dtqn_model::torch::FromTorch;
use dtqn_model::{QNetwork, QNetworkConfig};
use dtqn_replay::WindowLayout;
use plotters::style::RGBColor;
use serde::{Deserialize, Serialize};

/// Which network is trained (`model` in a run's config; the names are [`NETWORKS`]' `name`s).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Deep Transformer Q-Network.
    #[default]
    Dtqn,
    /// No memory: one observation (context length 1).
    Dqn,
    /// LSTM over the episode.
    Drqn,
    /// LSTM with the previous action embedded.
    Adrqn,
    /// LSTM with soft attention over the embedding.
    Darqn,
    /// One attention + FFN block, no LayerNorm.
    Attn,
}

/// One network of the catalogue.
#[derive(Clone, Copy, Debug)]
pub struct NetworkEntry {
    /// Which one.
    pub kind: ModelKind,
    /// Lowercase name: `--model`, the `model` key of a config, run directory names.
    pub name: &'static str,
    /// Legend label in figures and tables.
    pub label: &'static str,
    /// Its colour in the paper's figures.
    pub color: RGBColor,
    /// One line for `dtqn models`.
    pub summary: &'static str,
    /// How the reference's random prefill lays out this family's windows (quirk 11):
    /// `DtqnAgent` (DTQN, ATTN) advances the episode step before writing, `DrqnAgent` (DRQN,
    /// ADRQN, DARQN) writes every transition at index 0, `DqnAgent` stores aligned single steps.
    pub reference_prefill_layout: WindowLayout,
}

/// Every network, in the order `dtqn models` lists them.
pub const NETWORKS: [NetworkEntry; 6] = [
    NetworkEntry {
        kind: ModelKind::Dtqn,
        name: "dtqn",
        label: "DTQN",
        color: RGBColor(31, 119, 180),
        summary: "Deep Transformer Q-Network: a Q-value at every position of the last k steps",
        reference_prefill_layout: WindowLayout::ShiftedByOne,
    },
    NetworkEntry {
        kind: ModelKind::Dqn,
        name: "dqn",
        label: "DQN",
        color: RGBColor(148, 103, 189),
        summary: "no memory: the current observation only",
        reference_prefill_layout: WindowLayout::Aligned,
    },
    NetworkEntry {
        kind: ModelKind::Drqn,
        name: "drqn",
        label: "DRQN",
        color: RGBColor(255, 127, 14),
        summary: "an LSTM over the episode",
        reference_prefill_layout: WindowLayout::NewestFirst,
    },
    NetworkEntry {
        kind: ModelKind::Adrqn,
        name: "adrqn",
        label: "ADRQN",
        color: RGBColor(128, 0, 0),
        summary: "an LSTM that also reads the previous action",
        reference_prefill_layout: WindowLayout::NewestFirst,
    },
    NetworkEntry {
        kind: ModelKind::Darqn,
        name: "darqn",
        label: "DARQN",
        color: RGBColor(219, 190, 30),
        summary: "an LSTM with soft attention over the observation's embedding",
        reference_prefill_layout: WindowLayout::NewestFirst,
    },
    NetworkEntry {
        kind: ModelKind::Attn,
        name: "attn",
        label: "ATTN",
        color: RGBColor(140, 86, 75),
        summary: "one attention and feed-forward block without LayerNorm",
        reference_prefill_layout: WindowLayout::ShiftedByOne,
    },
];

impl ModelKind {
    /// Its catalogue entry.
    pub fn entry(self) -> &'static NetworkEntry {
        NETWORKS.iter().find(|e| e.kind == self).expect("every ModelKind has a NETWORKS entry")
    }

    /// The lowercase name.
    pub fn name(self) -> &'static str {
        self.entry().name
    }

    /// The reference's prefill layout for this family ([`NetworkEntry::reference_prefill_layout`]).
    pub fn reference_prefill_layout(self) -> WindowLayout {
        self.entry().reference_prefill_layout
    }

    /// Parses a `--model` value (case-insensitive).
    pub fn parse(name: &str) -> anyhow::Result<Self> {
        match NETWORKS.iter().find(|e| e.name.eq_ignore_ascii_case(name)) {
            Some(e) => Ok(e.kind),
            None => bail!("unknown model `{name}`; available: {}", names().join(", ")),
        }
    }
}

/// Every network's name, in catalogue order.
pub fn names() -> Vec<&'static str> {
    NETWORKS.iter().map(|e| e.name).collect()
}

/// The entry whose legend label is `label`.
pub fn by_label(label: &str) -> Option<&'static NetworkEntry> {
    NETWORKS.iter().find(|e| e.label == label)
}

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

/// What every network of the catalogue implements: the Q-network, loading the reference's
/// weights, and the fused-update seam (an `Err` with the reason where it has no fused form).
pub trait CatalogueNetwork: QNetwork + FromTorch + FusedUpdate {}

impl<N: QNetwork + FromTorch + FusedUpdate> CatalogueNetwork for N {}

/// Something to do with a network config of any type.
pub trait WithNetwork {
    /// What it produces.
    type Output;
    /// Does it with `net_cfg`.
    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork;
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
            C::Network: CatalogueNetwork,
        {
            let spec = crate::trainer::run_input_spec(self.0)?;
            let net = net_cfg.init(&spec, self.0.seed, &burn::tensor::Device::flex());
            Ok((net.reference_param_count(), net.trainable_param_count()))
        }
    }
    with_network(&NetworkChoice::of(cfg), Count(cfg))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_has_one_entry_with_a_unique_name_label_and_colour() {
        let kinds = [
            ModelKind::Dtqn,
            ModelKind::Dqn,
            ModelKind::Drqn,
            ModelKind::Adrqn,
            ModelKind::Darqn,
            ModelKind::Attn,
        ];
        for kind in kinds {
            // The match makes a new variant fail to compile here until it is listed above.
            match kind {
                ModelKind::Dtqn
                | ModelKind::Dqn
                | ModelKind::Drqn
                | ModelKind::Adrqn
                | ModelKind::Darqn
                | ModelKind::Attn => {}
            }
            assert_eq!(NETWORKS.iter().filter(|e| e.kind == kind).count(), 1, "{kind:?}");
        }
        for (i, a) in NETWORKS.iter().enumerate() {
            for b in &NETWORKS[i + 1..] {
                assert_ne!(a.name, b.name);
                assert_ne!(a.label, b.label);
                assert_ne!(a.color, b.color, "{} and {}", a.name, b.name);
            }
            // The serde name of the variant is the catalogue name.
            let toml = toml::to_string(&std::collections::BTreeMap::from([("m", a.kind)])).unwrap();
            assert_eq!(toml.trim(), format!("m = \"{}\"", a.name));
            assert_eq!(ModelKind::parse(&a.name.to_ascii_uppercase()).unwrap(), a.kind);
        }
        let err = ModelKind::parse("lstm").unwrap_err().to_string();
        assert!(err.contains("dtqn, dqn, drqn, adrqn, darqn, attn"), "{err}");
    }
}
