//! The figures and tables of the paper: each id's domains (panels), series (curves) and kind.

use crate::config::{ModelKind, RunConfig};
use anyhow::bail;
use dtqn_analysis::plot::XAxis;
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use plotters::style::RGBColor;

/// One curve of a figure: a network, or a DTQN variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeriesKind {
    /// A network at its defaults.
    Model(ModelKind),
    /// DTQN with GRU gates and identity-map reordering.
    GateIdentity,
    /// DTQN with GRU gates.
    Gate,
    /// DTQN with identity-map reordering.
    Identity,
    /// DTQN with sinusoidal positions.
    Sinusoidal,
    /// DTQN without positions.
    NoPositions,
    /// DTQN trained on the last position only.
    LastOnly,
}

impl SeriesKind {
    /// Directory name.
    pub fn key(self) -> String {
        match self {
            Self::Model(m) => m.name().into(),
            Self::GateIdentity => "dtqn-gate-identity".into(),
            Self::Gate => "dtqn-gate".into(),
            Self::Identity => "dtqn-identity".into(),
            Self::Sinusoidal => "dtqn-pos-sin".into(),
            Self::NoPositions => "dtqn-pos-none".into(),
            Self::LastOnly => "dtqn-last-only".into(),
        }
    }

    /// Legend label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Model(m) => m.entry().label,
            Self::GateIdentity => "Gate and identity",
            Self::Gate => "Gate only",
            Self::Identity => "Identity only",
            Self::Sinusoidal => "Sinusoidal",
            Self::NoPositions => "None",
            Self::LastOnly => "No intermediate Q",
        }
    }

    /// The paper's colour for it.
    pub fn color(self) -> RGBColor {
        match self {
            Self::Model(m) => m.entry().color,
            Self::GateIdentity => RGBColor(44, 160, 44),
            Self::Gate => RGBColor(128, 128, 0),
            Self::Identity => RGBColor(227, 119, 194),
            Self::Sinusoidal => RGBColor(120, 180, 235),
            Self::NoPositions => RGBColor(140, 86, 75),
            Self::LastOnly => RGBColor(214, 39, 40),
        }
    }

    pub(crate) fn apply(self, c: &mut RunConfig) {
        c.model = match self {
            Self::Model(m) => m,
            _ => ModelKind::Dtqn,
        };
        let n = &mut c.network;
        match self {
            Self::GateIdentity => {
                n.gate = GateKind::Gru;
                n.layer_order = LayerOrder::IdentityMap;
            }
            Self::Gate => n.gate = GateKind::Gru,
            Self::Identity => n.layer_order = LayerOrder::IdentityMap,
            Self::Sinusoidal => n.position = PositionKind::Sinusoidal,
            Self::NoPositions => n.position = PositionKind::None,
            Self::LastOnly => c.train.intermediate_q = false,
            Self::Model(_) => {}
        }
    }
}

pub(crate) const DTQN: SeriesKind = SeriesKind::Model(ModelKind::Dtqn);
/// DTQN's learned positions in fig 7 (darker than DTQN's blue, beside the light sinusoidal).
pub(crate) const LEARNED_POSITIONS: RGBColor = RGBColor(12, 50, 120);
const ABLATION_DOMAINS: [&str; 4] = ["gv-memory-7x7", "memory-cards", "hallway", "heavenhell"];
const TABLE1_DOMAINS: [&str; 3] = ["gv-memory-7x7", "memory-cards", "hallway"];

/// What a figure id draws.
#[derive(Clone, Debug, PartialEq)]
pub enum FigureKind {
    /// Learning curves, one panel per domain, against these horizontal axes.
    Curves(Vec<XAxis>),
    /// Gridverse states and observations (no runs).
    Gridverse,
    /// Attention bars of a trained DTQN on the (single) domain.
    Attention,
    /// Cosine similarity of learned positions, beside the sinusoidal table.
    Positions,
    /// The ablation table.
    Ablations,
    /// The hyperparameters (no runs).
    Hyperparameters,
    /// Parameter counts and time to 1M steps.
    ModelComparison,
}

/// A figure or table id: its domains, series and kind.
#[derive(Clone, Debug, PartialEq)]
pub struct FigureSpec {
    /// The paper's id (`fig2`, `table1`, …).
    pub id: &'static str,
    /// Domains (panels).
    pub domains: Vec<&'static str>,
    /// Series.
    pub series: Vec<SeriesKind>,
    /// What is drawn.
    pub kind: FigureKind,
}

/// Every id `reproduce` accepts.
pub const IDS: [&str; 15] = [
    "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "fig12",
    "table1", "table2", "table3", "all",
];

/// The spec of `id`.
pub fn figure(id: &str) -> anyhow::Result<FigureSpec> {
    use ModelKind::*;
    use SeriesKind::*;
    let m = SeriesKind::Model;
    let spec = |id, domains: &[&'static str], series: Vec<SeriesKind>, kind| FigureSpec {
        id,
        domains: domains.to_vec(),
        series,
        kind,
    };
    let curves = || FigureKind::Curves(vec![XAxis::Steps]);
    let paper = dtqn_envs::registry::paper_domains();
    Ok(match id.to_ascii_lowercase().as_str() {
        "fig2" => spec("fig2", &paper, vec![DTQN, m(Attn), m(Drqn), m(Dqn)], curves()),
        "fig3" => spec("fig3", &[], vec![], FigureKind::Gridverse),
        "fig4" => spec("fig4", &["gv-memory-7x7"], vec![DTQN], FigureKind::Attention),
        "fig10" => spec("fig10", &["gv-memory-5x5"], vec![DTQN], FigureKind::Attention),
        "fig11" => spec("fig11", &["gv-memory-7x7"], vec![DTQN], FigureKind::Attention),
        "fig5" => {
            spec("fig5", &TABLE1_DOMAINS, vec![DTQN, m(Drqn), m(Darqn), m(Adrqn), m(Dqn)], curves())
        }
        "fig6" => {
            spec("fig6", &ABLATION_DOMAINS, vec![DTQN, GateIdentity, Gate, Identity], curves())
        }
        "fig7" => spec("fig7", &ABLATION_DOMAINS, vec![DTQN, Sinusoidal, NoPositions], curves()),
        "fig8" => spec("fig8", &ABLATION_DOMAINS, vec![DTQN, LastOnly], curves()),
        "fig9" => spec(
            "fig9",
            &["gv-memory-5x5"],
            vec![DTQN, m(Drqn), m(Dqn)],
            FigureKind::Curves(vec![XAxis::Steps, XAxis::Hours]),
        ),
        "fig12" => spec("fig12", &TABLE1_DOMAINS, vec![DTQN], FigureKind::Positions),
        "table1" => spec(
            "table1",
            &TABLE1_DOMAINS,
            vec![DTQN, GateIdentity, Gate, Identity, Sinusoidal, NoPositions, LastOnly],
            FigureKind::Ablations,
        ),
        "table2" => spec("table2", &paper, vec![DTQN], FigureKind::Hyperparameters),
        "table3" => spec(
            "table3",
            &["gv-memory-5x5"],
            vec![DTQN, m(Drqn), m(Dqn)],
            FigureKind::ModelComparison,
        ),
        other => bail!("unknown figure id `{other}`; available: {}", IDS.join(", ")),
    })
}
