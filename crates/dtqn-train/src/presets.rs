//! The named presets of `--preset`: small configurations that learn something quickly, the
//! configuration of the reference's own curves, and the paper's settings by name. Each is the
//! paper's configuration for its domain with what it changes written out.

use crate::config::{ExplorationConfig, PrefillMode, RunConfig, paper_config};
use dtqn_model::DtqnConfig;

/// A named preset with its one-line description.
pub struct Preset {
    /// Name for `--preset`.
    pub name: &'static str,
    /// What it is for.
    pub description: &'static str,
    build: fn() -> RunConfig,
}

fn demo() -> RunConfig {
    let mut c = paper_config("cue-corridor-6").expect("registered");
    c.steps = 6_000;
    c.network = DtqnConfig { d_model: 32, n_heads: 4, n_layers: 1, ..DtqnConfig::default() };
    c.train.prefill_steps = 1_000;
    c.train.context_len = 10;
    c.train.buffer_capacity = 20_000;
    c.train.lr = 1e-3;
    c.train.target_update_period = 250;
    c.exploration = ExplorationConfig::linear(1.0, 0.05, 1_500);
    c.eval.period = 250;
    c.eval.episodes = 20;
    c
}

/// HeavenHell, small and fast: d_model 16, one layer, one head, batch 64, γ 0.95, target copy
/// every 2,000 steps, a 200-step time limit (evaluation capped there too), 100,000 random
/// prefill steps, a uniformly random behaviour policy throughout (ε = 1; Q-learning is
/// off-policy and evaluation is greedy), and tail windows, so the rewarding last transition of
/// each episode is in as many windows as every other one. 300,000 steps, about 25 minutes on a
/// 2-core CPU. See docs/BENCHMARKS.md for its curve and what else was tried; it solves 2 of
/// seeds 1–5, [`laptop_heavenhell`] (built on it) 4.
fn smoke_heavenhell() -> RunConfig {
    let mut c = paper_config("heavenhell").expect("registered");
    c.steps = 300_000;
    c.env.time_limit = Some(200);
    c.network = DtqnConfig { d_model: 16, n_heads: 1, n_layers: 1, ..DtqnConfig::default() };
    c.train.prefill_steps = 100_000;
    c.train.batch_size = 64;
    c.train.context_len = 50;
    c.train.buffer_capacity = 500_000;
    c.train.lr = 3e-4;
    c.train.gamma = 0.95;
    c.train.target_update_period = 2_000;
    c.train.tail_windows = true;
    // Designed and measured with aligned prefill windows (before the reference's layout was
    // the default); its documented curve is kept.
    c.train.prefill = PrefillMode::Aligned;
    c.exploration = ExplorationConfig::constant(1.0);
    c.eval.period = 5_000;
    c
}

/// HeavenHell across seeds, the successor of `smoke-heavenhell`: that preset with the paper's
/// two layers and action repeat 0.5 on the random steps (an option of this project: a random
/// step repeats the episode's previous action half the time), 150,000 steps after the 100,000
/// prefill steps; the laptop scale's HeavenHell settings (`crate::scale::LAPTOP`). Its seeds,
/// their minutes and what else was tried are in docs/results/laptop-heavenhell/README.md.
fn laptop_heavenhell() -> RunConfig {
    let mut c = smoke_heavenhell();
    c.steps = 150_000;
    c.network.n_layers = 2;
    c.exploration.repeat = 0.5;
    c
}

/// Memory Cards, small and fast: d_model 32, one layer, 5,000 prefill steps, the paper's lr
/// (3e-4) and target period (10,000; with 1e-3 and 1,000 the Q-values diverged upward), ε linear
/// 1 → 0.1 over 20,000 steps, 40,000 steps.
fn smoke_memory_cards() -> RunConfig {
    let mut c = paper_config("memory-cards").expect("registered");
    c.steps = 40_000;
    c.network = DtqnConfig { d_model: 32, n_heads: 4, n_layers: 1, ..DtqnConfig::default() };
    c.train.prefill_steps = 5_000;
    c.train.buffer_capacity = 100_000;
    c.exploration = ExplorationConfig::linear(1.0, 0.1, 20_000);
    c.eval.period = 2_000;
    c
}

/// The configuration of the reference's own curves in `../shared/reference-curves/`
/// (heavenhell-quick): the paper's HeavenHell settings (d_model 64, 2 layers, 8 heads, k 50,
/// batch 32, lr 3e-4, γ 0.99, no time limit in training, evaluation capped at 5,000 steps) with
/// 40,000 steps, 5,000 prefill steps, a target copy every 1,000 steps and an evaluation every
/// 1,000 steps; ε the reference's schedule with duration 40,000 / 10 = 4,000.
fn ref_heavenhell_quick() -> RunConfig {
    let mut c = paper_config("heavenhell").expect("registered");
    c.steps = 40_000;
    c.train.prefill_steps = 5_000;
    c.train.target_update_period = 1_000;
    c.eval.period = 1_000;
    c
}

/// The presets `--preset` accepts.
pub const PRESETS: &[Preset] = &[
    Preset {
        name: "demo",
        description: "DTQN learns to recall a cue over 6 blank steps (cue-corridor-6), ~20 s on a 2-core CPU",
        build: demo,
    },
    Preset {
        name: "laptop-heavenhell",
        description: "DTQN on HeavenHell, solves 4 of seeds 1-5 and 4 of 1-7 (two layers, action repeat 0.5, 150k steps: under 30 min a run, one per core, on a 2-core AVX2 CPU; docs/results/laptop-heavenhell)",
        build: laptop_heavenhell,
    },
    Preset {
        name: "smoke-heavenhell",
        description: "one-layer DTQN on HeavenHell, laptop-heavenhell's predecessor (300k steps: 25 min at ~200 steps/s, 55 at ~90; solves 2 of seeds 1-5; docs/BENCHMARKS.md)",
        build: smoke_heavenhell,
    },
    Preset {
        name: "smoke-memory-cards",
        description: "small, fast DTQN on Memory Cards (40k steps, ~15 min on a 2-core CPU)",
        build: smoke_memory_cards,
    },
    Preset {
        name: "ref-heavenhell-quick",
        description: "the configuration of the reference's curves in shared/reference-curves (HeavenHell, 40k steps; docs/REPRODUCTION.md)",
        build: ref_heavenhell_quick,
    },
    Preset {
        name: "paper-heavenhell",
        description: "the paper's settings on HeavenHell (d_model 64, 2M steps)",
        build: || paper_config("heavenhell").expect("registered"),
    },
    Preset {
        name: "paper-memory-cards",
        description: "the paper's settings on Memory Cards (d_model 128, 2M steps)",
        build: || paper_config("memory-cards").expect("registered"),
    },
    Preset {
        name: "paper-hallway",
        description: "the paper's settings on Hallway (d_model 64, 2M steps)",
        build: || paper_config("hallway").expect("registered"),
    },
];

/// The preset called `name`.
pub fn preset(name: &str) -> anyhow::Result<RunConfig> {
    PRESETS.iter().find(|p| p.name.eq_ignore_ascii_case(name)).map(|p| (p.build)()).ok_or_else(
        || {
            let names: Vec<&str> = PRESETS.iter().map(|p| p.name).collect();
            anyhow::anyhow!("unknown preset `{name}`; available: {}", names.join(", "))
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_resolve_and_round_trip() {
        for p in PRESETS {
            let c = preset(p.name).unwrap().resolve().unwrap();
            assert_eq!(RunConfig::from_toml(&c.to_toml(), "test").unwrap(), *c, "{}", p.name);
        }
    }

    /// Every field a full config writes is one a config file may hold (the file check knows
    /// them all).
    #[test]
    fn a_presets_whole_config_is_a_valid_config_file() {
        let base = paper_config("heavenhell").unwrap();
        for p in PRESETS {
            let c = preset(p.name).unwrap().resolve().unwrap();
            assert_eq!(base.overlay_toml(&c.to_toml(), "full").unwrap(), *c, "{}", p.name);
        }
    }

    /// The runs the laptop-heavenhell README tabulates (fig2's HeavenHell DTQN runs at the
    /// laptop scale, which takes this preset) are this preset's: each committed
    /// `seed-N/config.toml` is the preset's resolved config with seed N (seeds 1–5 at least),
    /// so a change to the preset that leaves its table behind fails here.
    #[test]
    fn the_laptop_heavenhell_table_is_of_the_preset() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../docs/results/laptop/runs/laptop/heavenhell/dtqn");
        let mut seeds = Vec::new();
        for entry in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            let Some(seed) = name.strip_prefix("seed-") else { continue };
            let seed: u64 = seed.parse().unwrap_or_else(|_| panic!("{name}: not seed-N"));
            let text = std::fs::read_to_string(path.join("config.toml"))
                .unwrap_or_else(|e| panic!("{name}/config.toml: {e}"));
            let run = RunConfig::from_toml(&text, "run").unwrap();
            let want = RunConfig { seed, ..preset("laptop-heavenhell").unwrap() };
            assert_eq!(run, *want.resolve().unwrap(), "{name}");
            seeds.push(seed);
        }
        seeds.sort_unstable();
        assert!(seeds.starts_with(&[1, 2, 3, 4, 5]), "seeds found: {seeds:?}");
    }

    #[test]
    fn an_unknown_preset_is_refused_with_the_names_available() {
        let err = preset("nope").unwrap_err().to_string();
        assert!(err.contains("available") && err.contains("smoke-heavenhell"), "{err}");
        assert_eq!(preset("DEMO").unwrap(), preset("demo").unwrap());
    }
}
