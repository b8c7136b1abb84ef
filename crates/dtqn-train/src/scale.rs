//! How much compute a reproduction uses: the scales, and the run configuration each gives a
//! domain and a series. Every series of a figure gets the same settings at a scale; only the
//! network (or the DTQN variant) differs.

use crate::config::{ExplorationConfig, PrefillMode, RunConfig, paper_config};
use crate::networks::ModelKind;
use crate::reproduce::SeriesKind;
use dtqn_model::DtqnConfig;

/// How much compute a reproduction uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Scale {
    /// Minutes: 1,500 steps, a tiny network, 2 seeds — proves the pipeline.
    Smoke,
    /// Minutes a run on one core of a laptop (4 to 28 here): a small network and per-domain
    /// lengths at which DTQN learns the tasks it can learn at that budget
    /// (docs/results/laptop/), 3 seeds.
    Laptop,
    /// The paper: its hyperparameters, 2M steps, 5 seeds.
    Paper,
}

/// One domain's settings at the laptop scale (the rest is common to every domain: [`laptop`]).
#[derive(Clone, Copy, Debug)]
pub struct LaptopDomain {
    /// Registry name.
    pub domain: &'static str,
    /// Training steps.
    pub steps: u64,
    /// Context length k.
    pub context_len: usize,
    /// Time limit of training and evaluation episodes (`None`: the domain's own).
    pub time_limit: Option<u32>,
    /// Steps between target-network copies.
    pub target_update_period: u64,
    /// Adam's learning rate.
    pub lr: f64,
    /// DTQN's transformer layers (every DTQN variant's; the baselines have no such setting and
    /// keep the default 1 in their configs).
    pub dtqn_layers: usize,
    /// A preset whose settings replace the common laptop settings on this domain (for every
    /// series; only the network differs), where those do not learn it. The fields above then
    /// restate the preset's values, which a test keeps equal.
    pub preset: Option<&'static str>,
}

const fn row(
    domain: &'static str,
    steps: u64,
    context_len: usize,
    time_limit: Option<u32>,
    target_update_period: u64,
    lr: f64,
    dtqn_layers: usize,
) -> LaptopDomain {
    let preset = None;
    LaptopDomain {
        domain,
        steps,
        context_len,
        time_limit,
        target_update_period,
        lr,
        dtqn_layers,
        preset,
    }
}

/// The laptop scale, domain by domain. Why each value, and what each gives across seeds:
/// docs/results/laptop/README.md.
pub const LAPTOP: [LaptopDomain; 8] = [
    // k 10 (2026-12-25): a run fits five minutes here (4.1-4.5 min, one per core) and seeds 1-5
    // end at 0.80-1.00; at k 20 they needed about 6.6 min for 0.84-1.00, and 100k steps of k 20
    // (4.5 min) gave 2 of 5 (docs/results/laptop/investigations.md, "Five-minute budgets").
    row("hallway", 150_000, 10, None, 1_000, 3e-4, 1),
    // The laptop-heavenhell preset (d 16, one head, batch 64, k 50, 100,000 prefill steps, a
    // uniformly random behaviour with action repeat 0.5, tail windows, γ 0.95): with the common
    // settings (d 32, ε-greedy, 100,000 steps) DTQN ended at 0.09 on seeds 1-3
    // (docs/results/laptop-heavenhell/README.md).
    LaptopDomain {
        preset: Some("laptop-heavenhell"),
        ..row("heavenhell", 150_000, 50, Some(200), 2_000, 3e-4, 2)
    },
    // Two layers (the paper's depth): with one, seeds 1-4 ended at 0.39-0.94 (1 of 4 high) once
    // the update's rounding changed; with two, seeds 1-5 end at 0.98-1.00
    // (docs/results/laptop/investigations.md, "Gridverse 5x5: two layers"). k 10 (2026-12-25):
    // a run fits five minutes (4.7-4.9 min, one per core) and seeds 1-5 still end high, where k
    // 20 took about 9.3 min ("Five-minute budgets").
    row("gv-memory-5x5", 100_000, 10, Some(100), 1_000, 3e-4, 2),
    row("gv-memory-7x7", 100_000, 20, Some(100), 1_000, 3e-4, 1),
    row("gv-memory-9x9", 100_000, 20, Some(150), 1_000, 3e-4, 1),
    row("gv-memory-four-rooms-7x7", 100_000, 20, Some(150), 1_000, 3e-4, 1),
    row("car-flag", 100_000, 20, None, 1_000, 3e-4, 1),
    // lr 1e-4: at the paper's 3e-4 DTQN plateaued near 0.8 with Q-values above the largest
    // possible return (0) in most of its runs (docs/results/laptop/README.md, "Memory Cards:
    // from lr 3e-4 to 1e-4"). 40k steps (2026-12-25): a run fits about five minutes (5.3 min,
    // one per core) and seeds 1-5 still end high, where 50k took about 6.6 min
    // (docs/results/laptop/investigations.md, "Five-minute budgets").
    row("memory-cards", 40_000, 50, None, 10_000, 1e-4, 1),
];

impl Scale {
    /// Lowercase name (directory component).
    pub fn name(self) -> &'static str {
        match self {
            Self::Smoke => "smoke",
            Self::Laptop => "laptop",
            Self::Paper => "paper",
        }
    }

    /// Seeds used when `--seeds` is not given.
    pub fn default_seeds(self) -> u64 {
        match self {
            Self::Smoke => 2,
            Self::Laptop => 3,
            Self::Paper => 5,
        }
    }

    /// The run configuration of `series` on `domain` at this scale.
    pub fn config(self, domain: &str, series: SeriesKind, seed: u64) -> anyhow::Result<RunConfig> {
        let mut c = paper_config(domain)?;
        c.seed = seed;
        match self {
            Self::Paper => {}
            Self::Smoke => {
                c.steps = 1_500;
                c.network = DtqnConfig { d_model: 32, n_heads: 4, n_layers: 1, ..c.network };
                c.train.prefill_steps = 500;
                c.train.context_len = 10;
                c.train.buffer_capacity = 10_000;
                c.train.lr = 1e-3;
                c.train.target_update_period = 500;
                c.exploration = ExplorationConfig::linear(1.0, 0.1, 1_000);
                c.eval.period = 250;
                c.eval.episodes = 5;
                c.eval.max_steps_without_limit = Some(200);
                c.checkpoint.every_evals = 2;
            }
            Self::Laptop => laptop(&mut c)?,
        }
        series.apply(&mut c);
        if self == Self::Laptop && c.model == ModelKind::Dtqn {
            c.network.n_layers = laptop_domain(&c.env.name)?.dtqn_layers;
        }
        Ok(c.resolve()?.into_config())
    }
}

/// The laptop settings of `c`'s domain.
pub fn laptop_domain(domain: &str) -> anyhow::Result<&'static LaptopDomain> {
    let name = dtqn_envs::registry::canonical_name(domain)?;
    LAPTOP.iter().find(|d| d.domain == name).ok_or_else(|| {
        anyhow::anyhow!("the laptop scale has no settings for `{name}` (only the paper's domains)")
    })
}

/// The laptop settings (a domain with a [`LaptopDomain::preset`] takes that preset's instead):
/// d_model 32, one layer (DTQN's depth is set per domain after the series:
/// [`Scale::config`]), 4 heads, 5,000 random prefill steps stored as training stores them, a
/// 100,000-step buffer, the paper's γ, ε linear 1 → 0.1 over the first 30 % of the steps, 40
/// evaluations of 10 episodes (capped at 200 steps where the domain has no limit), and the
/// domain's row of [`LAPTOP`].
fn laptop(c: &mut RunConfig) -> anyhow::Result<()> {
    let d = laptop_domain(&c.env.name)?;
    if let Some(name) = d.preset {
        // The preset whole but the seed, and one layer (DTQN's depth is set after the series,
        // as on every domain).
        let seed = c.seed;
        *c = crate::presets::preset(name)?;
        c.seed = seed;
        c.network.n_layers = 1;
        // Unset, the evaluation cap (used only without a time limit) resolves from k, which
        // DQN's one-step window would make differ between the series: pin it at DTQN's.
        let cap = 100 * c.train.context_len as u64;
        c.eval.max_steps_without_limit.get_or_insert(cap);
        return Ok(());
    }
    c.steps = d.steps;
    if d.time_limit.is_some() {
        c.env.time_limit = d.time_limit;
    }
    c.network = DtqnConfig { d_model: 32, n_heads: 4, n_layers: 1, ..c.network };
    let t = &mut c.train;
    t.prefill_steps = 5_000;
    // Prefill windows laid out as training lays them out (not the reference's shifted layout,
    // quirk 11): the laptop rows were chosen with this layout (docs/results/laptop/README.md).
    t.prefill = PrefillMode::Aligned;
    t.context_len = d.context_len;
    t.buffer_capacity = 100_000;
    t.lr = d.lr;
    t.target_update_period = d.target_update_period;
    c.exploration = ExplorationConfig::linear(1.0, 0.1, d.steps * 3 / 10);
    // 40 evaluations: the final success (mean of the last 10) covers the last quarter.
    c.eval.period = d.steps / 40;
    c.eval.max_steps_without_limit = Some(200);
    c.checkpoint.every_evals = 10;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_laptop_rows_are_the_papers_domains() {
        let rows: Vec<&str> = LAPTOP.iter().map(|d| d.domain).collect();
        assert_eq!(rows, dtqn_envs::registry::paper_domains());
        assert!(laptop_domain("cue-corridor").is_err());
        assert_eq!(laptop_domain("Memory-5-v0").unwrap().context_len, 50);
    }

    #[test]
    fn dtqn_takes_its_domains_depth_and_the_baselines_keep_the_default() {
        let layers =
            |domain, series| Scale::Laptop.config(domain, series, 1).unwrap().network.n_layers;
        for d in &LAPTOP {
            assert_eq!(layers(d.domain, SeriesKind::Model(ModelKind::Dtqn)), d.dtqn_layers);
            assert_eq!(layers(d.domain, SeriesKind::Gate), d.dtqn_layers, "{}", d.domain);
            for m in [ModelKind::Attn, ModelKind::Drqn, ModelKind::Dqn] {
                assert_eq!(layers(d.domain, SeriesKind::Model(m)), 1, "{} {m:?}", d.domain);
            }
        }
        assert_eq!(laptop_domain("gv-memory-5x5").unwrap().dtqn_layers, 2);
    }

    /// A domain that takes a preset runs DTQN exactly as the preset does (so the preset's runs
    /// are that panel's DTQN runs), and its row restates the preset's values.
    #[test]
    fn a_preset_domain_runs_dtqn_as_its_preset_and_its_row_says_the_presets_values() {
        let mut with_preset = 0;
        for d in LAPTOP.iter().filter(|d| d.preset.is_some()) {
            with_preset += 1;
            let p = crate::presets::preset(d.preset.unwrap()).unwrap();
            for seed in [1, 4] {
                let got = Scale::Laptop.config(d.domain, SeriesKind::Model(ModelKind::Dtqn), seed);
                let want = RunConfig { seed, ..p.clone() }.resolve().unwrap().into_config();
                assert_eq!(got.unwrap(), want, "{}", d.domain);
            }
            let t = &p.train;
            assert_eq!(
                (d.steps, d.context_len, d.time_limit),
                (p.steps, t.context_len, p.env.time_limit)
            );
            assert_eq!((d.target_update_period, d.lr), (t.target_update_period, t.lr));
            assert_eq!(d.dtqn_layers, p.network.n_layers, "{}", d.domain);
        }
        assert_eq!(with_preset, 1, "HeavenHell takes laptop-heavenhell");
    }
}
