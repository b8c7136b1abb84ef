//! Builds environments from names or serde configs.

use crate::car_flag::CarFlag;
use crate::cue_corridor::CueCorridor;
use crate::env::{EnvError, EnvSpec, Environment};
use crate::gridverse::Gridverse;
use crate::memory_cards::MemoryCards;
use crate::pomdp::{HALLWAY, HEAVENHELL_3, PomdpEnv, PomdpModel, parse_pomdp};
use crate::time_limit::TimeLimit;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, OnceLock};

/// What to build: a registry name (or a reference alias) and an optional time-limit override.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvConfig {
    /// Registry name or alias, e.g. `heavenhell` or `POMDP-heavenhell_3-episodic-v0`.
    pub name: String,
    /// Time limit in steps: absent = the domain's default as the paper ran it, `0` = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit: Option<u32>,
}

impl EnvConfig {
    /// A config for `name` with the domain's default time limit.
    pub fn new(name: impl Into<String>) -> Self {
        Self { name: name.into(), time_limit: None }
    }
}

/// One registry entry, as `dtqn envs` lists it.
#[derive(Clone, Debug)]
pub struct EnvInfo {
    /// Canonical name.
    pub name: &'static str,
    /// Its id in Gymnasium's registry (namespace `dtqn/`), as the Python package registers it.
    pub gymnasium_id: &'static str,
    /// Names from the reference code that build the same domain.
    pub aliases: &'static [&'static str],
    /// One line on the domain.
    pub description: &'static str,
    /// Its title in figures and tables.
    pub title: &'static str,
    /// The `d_model` the paper trained DTQN with on it (`None`: not a domain of the paper).
    pub paper_d_model: Option<usize>,
    /// The largest return one episode can collect, whatever γ (see [`return_bound`]).
    pub return_bound: Option<f64>,
    /// Spaces and default time limit.
    pub spec: EnvSpec,
}

struct Entry {
    name: &'static str,
    gymnasium_id: &'static str,
    aliases: &'static [&'static str],
    description: &'static str,
    title: &'static str,
    paper_d_model: Option<usize>,
    /// Every step's reward is at most 0 except the one that ends an episode, so no discounted
    /// return exceeds the largest final reward (less a step's penalty where there is one).
    return_bound: Option<f64>,
    default_time_limit: Option<u32>,
    build: fn() -> Result<Box<dyn Environment>, EnvError>,
}

/// An environment over one of the embedded `.pomdp` models, parsed once per process and shared
/// by every environment built from it (Hallway's reward table alone is 3 MB: a vector of 1,024
/// Hallways must not hold 1,024 copies).
fn pomdp(
    name: &str,
    text: &'static str,
    parsed: &'static OnceLock<Arc<PomdpModel>>,
) -> Result<Box<dyn Environment>, EnvError> {
    Ok(Box::new(PomdpEnv::new(name, shared_model(text, parsed))))
}

/// The parsed form of an embedded model text, parsed on first use.
fn shared_model(text: &'static str, parsed: &'static OnceLock<Arc<PomdpModel>>) -> Arc<PomdpModel> {
    // The embedded files parse (`pomdp::tests::embedded_models_parse`).
    parsed.get_or_init(|| Arc::new(parse_pomdp(text).expect("embedded model parses"))).clone()
}

static HALLWAY_MODEL: OnceLock<Arc<PomdpModel>> = OnceLock::new();
static HEAVENHELL_MODEL: OnceLock<Arc<PomdpModel>> = OnceLock::new();

const ENTRIES: &[Entry] = &[
    Entry {
        name: "hallway",
        gymnasium_id: "Hallway-v0",
        aliases: &["POMDP-hallway-episodic-v0"],
        description: "Littman's Hallway: noisy navigation to a goal cell",
        title: "Hallway",
        paper_d_model: Some(64),
        return_bound: Some(1.0),
        default_time_limit: None,
        build: || pomdp("hallway", HALLWAY, &HALLWAY_MODEL),
    },
    Entry {
        name: "heavenhell",
        gymnasium_id: "HeavenHell-v0",
        aliases: &["POMDP-heavenhell_3-episodic-v0", "heavenhell_3"],
        description: "HeavenHell: ask the priest which side heaven is on, then walk there",
        title: "Heaven hell",
        paper_d_model: Some(64),
        return_bound: Some(1.0),
        default_time_limit: None,
        build: || pomdp("heavenhell", HEAVENHELL_3, &HEAVENHELL_MODEL),
    },
    Entry {
        name: "gv-memory-5x5",
        gymnasium_id: "GridverseMemory5x5-v0",
        aliases: &["gv_memory.5x5.yaml"],
        description: "Gridverse Memory 5x5: see the beacon's colour, then take the exit of that colour",
        title: "Gridverse memory 5x5",
        paper_d_model: Some(128),
        return_bound: Some(4.95),
        default_time_limit: Some(500),
        build: || Ok(Box::new(Gridverse::memory(5)?)),
    },
    Entry {
        name: "gv-memory-7x7",
        gymnasium_id: "GridverseMemory7x7-v0",
        aliases: &["gv_memory.7x7.yaml"],
        description: "Gridverse Memory 7x7",
        title: "Gridverse memory 7x7",
        paper_d_model: Some(128),
        return_bound: Some(4.95),
        default_time_limit: Some(500),
        build: || Ok(Box::new(Gridverse::memory(7)?)),
    },
    Entry {
        name: "gv-memory-9x9",
        gymnasium_id: "GridverseMemory9x9-v0",
        aliases: &["gv_memory.9x9.yaml"],
        description: "Gridverse Memory 9x9",
        title: "Gridverse memory 9x9",
        paper_d_model: Some(128),
        return_bound: Some(4.95),
        default_time_limit: Some(500),
        build: || Ok(Box::new(Gridverse::memory(9)?)),
    },
    Entry {
        name: "gv-memory-four-rooms-7x7",
        gymnasium_id: "GridverseFourRooms7x7-v0",
        aliases: &["gv_memory_four_rooms.7x7.yaml"],
        description: "Gridverse Memory Four Rooms 7x7: random rooms, beacon and exits",
        title: "Gridverse four rooms 7x7",
        paper_d_model: Some(128),
        return_bound: Some(4.95),
        default_time_limit: Some(500),
        build: || Ok(Box::new(Gridverse::four_rooms())),
    },
    Entry {
        name: "car-flag",
        gymnasium_id: "CarFlag-v0",
        aliases: &["DiscreteCarFlag-v0"],
        description: "Car Flag: drive to the priest zone to learn which end is heaven",
        title: "Car flag",
        paper_d_model: Some(64),
        return_bound: Some(1.0),
        default_time_limit: Some(200),
        build: || Ok(Box::new(CarFlag::new())),
    },
    Entry {
        name: "memory-cards",
        gymnasium_id: "MemoryCards-v0",
        aliases: &["Memory-5-v0", "memory-cards-5"],
        description: "Memory Cards, 5 pairs: find each card's partner, one card shown at a time",
        title: "Memory cards",
        paper_d_model: Some(128),
        return_bound: Some(0.0),
        default_time_limit: Some(50),
        build: || Ok(Box::new(MemoryCards::new(5)?)),
    },
    Entry {
        name: "cue-corridor",
        gymnasium_id: "CueCorridor-v0",
        aliases: &["cue-corridor-3"],
        description: "Tiny memory probe: recall a cue after 3 blank steps (chance level 0.5)",
        title: "Cue corridor",
        paper_d_model: None,
        return_bound: Some(1.0),
        default_time_limit: None,
        build: || Ok(Box::new(CueCorridor::new(3)?)),
    },
];

fn find(name: &str) -> Option<&'static Entry> {
    ENTRIES.iter().find(|e| {
        e.name.eq_ignore_ascii_case(name) || e.aliases.iter().any(|a| a.eq_ignore_ascii_case(name))
    })
}

/// A built environment with its default time limit.
type Built = (Box<dyn Environment>, Option<u32>);

/// A family of parameterised names, `PREFIX-N`.
struct Family {
    prefix: &'static str,
    default_time_limit: Option<u32>,
    /// As [`Entry`]'s, for every `N`.
    return_bound: Option<f64>,
    build: fn(u32) -> Result<Box<dyn Environment>, EnvError>,
}

/// `memory-cards-N` (N pairs) and `cue-corridor-N` (N blank steps).
const FAMILIES: &[Family] = &[
    Family {
        prefix: "memory-cards",
        default_time_limit: Some(50),
        return_bound: Some(0.0),
        build: |n| Ok(Box::new(MemoryCards::new(n as usize)?)),
    },
    Family {
        prefix: "cue-corridor",
        default_time_limit: None,
        return_bound: Some(1.0),
        build: |n| Ok(Box::new(CueCorridor::new(n)?)),
    },
];

/// The family `name` belongs to, with its `N`.
fn family(name: &str) -> Option<(&'static Family, u32)> {
    let lower = name.to_ascii_lowercase();
    let (prefix, n) = lower.rsplit_once('-')?;
    let n: u32 = n.parse().ok()?;
    FAMILIES.iter().find(|f| f.prefix == prefix).map(|f| (f, n))
}

/// A parameterised name's environment and default time limit.
fn parameterised(name: &str) -> Option<Result<Built, EnvError>> {
    let (f, n) = family(name)?;
    Some((f.build)(n).map(|e| (e, f.default_time_limit)))
}

/// The Gridverse task `name` names (canonical or alias), for drawing its grid.
pub fn gridverse_by_name(name: &str) -> Option<Gridverse> {
    match canonical_name(name).ok()?.as_str() {
        "gv-memory-5x5" => Gridverse::memory(5).ok(),
        "gv-memory-7x7" => Gridverse::memory(7).ok(),
        "gv-memory-9x9" => Gridverse::memory(9).ok(),
        "gv-memory-four-rooms-7x7" => Some(Gridverse::four_rooms()),
        _ => None,
    }
}

/// The canonical name for `name` (which may be an alias).
pub fn canonical_name(name: &str) -> Result<String, EnvError> {
    if name.starts_with("pomdp:") {
        return Ok(name.to_string());
    }
    if let Some(e) = find(name) {
        return Ok(e.name.to_string());
    }
    match parameterised(name) {
        Some(Ok(_)) => Ok(name.to_ascii_lowercase()),
        Some(Err(e)) => Err(e),
        None => Err(EnvError::UnknownName(name.into())),
    }
}

/// Builds the environment `config` names, wrapped in its time limit.
///
/// `pomdp:PATH` loads any `.pomdp` file (the one place this crate reads a file).
pub fn make_env(config: &EnvConfig) -> Result<Box<dyn Environment>, EnvError> {
    let (env, default_limit): Built = if let Some(path) = config.name.strip_prefix("pomdp:") {
        let text = std::fs::read_to_string(path)
            .map_err(|e| EnvError::BadConfig(format!("cannot read {path}: {e}")))?;
        let model = parse_pomdp(&text).map_err(|e| EnvError::BadConfig(format!("{path}: {e}")))?;
        (Box::new(PomdpEnv::new(&config.name, Arc::new(model))), None)
    } else {
        match find(&config.name) {
            Some(entry) => ((entry.build)()?, entry.default_time_limit),
            None => parameterised(&config.name)
                .ok_or_else(|| EnvError::UnknownName(config.name.clone()))??,
        }
    };
    match config.time_limit.or(default_limit) {
        None | Some(0) => Ok(env),
        Some(limit) => Ok(Box::new(TimeLimit::new(env, limit)?)),
    }
}

/// The paper's eight domains, in the order of its Figure 2 panels.
pub fn paper_domains() -> Vec<&'static str> {
    ENTRIES.iter().filter(|e| e.paper_d_model.is_some()).map(|e| e.name).collect()
}

/// The title of `name` (canonical or alias) in figures; the name itself for anything else
/// (a `pomdp:` file, a parameterised name).
pub fn title(name: &str) -> String {
    find(name).map_or_else(|| name.to_string(), |e| e.title.to_string())
}

/// The `d_model` the paper trained DTQN with on `name` (canonical or alias); `None` for a
/// domain the paper did not run.
pub fn paper_d_model(name: &str) -> Option<usize> {
    find(name).and_then(|e| e.paper_d_model)
}

/// The largest return one episode of `name` (canonical, alias or parameterised) can collect:
/// an upper bound on every true Q-value, so a network whose Q-values pass it overestimates.
/// Heaven, a goal or the right flag pay 1 (Gridverse's right exit 5, less its step's 0.05) and
/// every other step pays at most 0; in Memory Cards every step pays 0 or −1. `None` for a
/// `pomdp:` file and unknown names.
pub fn return_bound(name: &str) -> Option<f64> {
    match find(name) {
        Some(e) => e.return_bound,
        None => family(name)?.0.return_bound,
    }
}

/// Every registered environment with its spaces and default time limit.
pub fn list_envs() -> Vec<EnvInfo> {
    ENTRIES
        .iter()
        .map(|e| EnvInfo {
            name: e.name,
            gymnasium_id: e.gymnasium_id,
            aliases: e.aliases,
            description: e.description,
            title: e.title,
            paper_d_model: e.paper_d_model,
            return_bound: e.return_bound,
            spec: make_env(&EnvConfig::new(e.name)).expect("registered envs build").spec().clone(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_aliases_build_the_same_domain() {
        for info in list_envs() {
            for alias in info.aliases {
                let env = make_env(&EnvConfig::new(*alias)).unwrap();
                assert_eq!(env.spec(), &info.spec);
            }
        }
        assert_eq!(
            make_env(&EnvConfig::new("Memory-5-v0")).unwrap().spec().max_episode_steps,
            Some(50)
        );
        assert_eq!(make_env(&EnvConfig::new("heavenhell")).unwrap().spec().max_episode_steps, None);
        let cards = make_env(&EnvConfig::new("memory-cards-3")).unwrap();
        assert_eq!(cards.spec().n_actions, 6);
        assert!(matches!(make_env(&EnvConfig::new("memory-cards-0")), Err(EnvError::BadConfig(_))));
        assert_eq!(canonical_name("POMDP-heavenhell_3-episodic-v0").unwrap(), "heavenhell");
    }

    #[test]
    fn the_papers_domains_in_figure_order_with_their_d_model() {
        let names = paper_domains();
        assert_eq!(
            names,
            [
                "hallway",
                "heavenhell",
                "gv-memory-5x5",
                "gv-memory-7x7",
                "gv-memory-9x9",
                "gv-memory-four-rooms-7x7",
                "car-flag",
                "memory-cards"
            ]
        );
        // REFERENCE-BEHAVIOUR §1.3: 64 for Hallway, HeavenHell and Car Flag, 128 elsewhere.
        let small: Vec<_> = names.iter().filter(|n| paper_d_model(n) == Some(64)).collect();
        assert_eq!(small, [&"hallway", &"heavenhell", &"car-flag"]);
        assert_eq!(paper_d_model("Memory-5-v0"), Some(128));
        assert_eq!(paper_d_model("cue-corridor"), None);
        assert_eq!(title("gv_memory.7x7.yaml"), "Gridverse memory 7x7");
        assert_eq!(title("pomdp:x.pomdp"), "pomdp:x.pomdp");
    }

    #[test]
    fn gymnasium_ids_are_unique_and_valid() {
        let envs = list_envs();
        let ids: std::collections::BTreeSet<_> = envs.iter().map(|e| e.gymnasium_id).collect();
        assert_eq!(ids.len(), envs.len());
        for id in ids {
            // Gymnasium's rule for a versioned name: word characters, `.`, `-`, then `-vN`.
            let (name, version) = id.rsplit_once("-v").unwrap();
            assert!(version.parse::<u32>().is_ok(), "{id}");
            assert!(name.chars().all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c)), "{id}");
        }
    }

    #[test]
    fn environments_of_an_embedded_model_share_one_parsed_copy() {
        let a = shared_model(HALLWAY, &HALLWAY_MODEL);
        assert!(Arc::ptr_eq(&a, &shared_model(HALLWAY, &HALLWAY_MODEL)));
        assert!(!Arc::ptr_eq(&a, &shared_model(HEAVENHELL_3, &HEAVENHELL_MODEL)));
        assert_eq!(a.n_states(), 60);
    }

    #[test]
    fn unknown_names_are_errors() {
        assert!(matches!(
            make_env(&EnvConfig::new("no-such-env")),
            Err(EnvError::UnknownName(n)) if n == "no-such-env"
        ));
    }

    #[test]
    fn any_pomdp_file_loads_and_a_malformed_one_names_the_line() {
        let dir = std::env::temp_dir().join(format!("dtqn-pomdp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("two.pomdp");
        std::fs::write(&good, "discount: 0.95\nstates: 2\nactions: a b\nobservations: 2\nT: * uniform\nO: * uniform\nR: a : * : * : * 1.0\n").unwrap();
        let env = make_env(&EnvConfig::new(format!("pomdp:{}", good.display()))).unwrap();
        assert_eq!(env.spec().n_actions, 2);
        assert_eq!(env.spec().observation, crate::ObservationSpec::Discrete { n: 3 });
        let bad = dir.join("bad.pomdp");
        std::fs::write(
            &bad,
            "discount: 0.95\nstates: 2\nactions: 1\nobservations: 2\nT: 0 : 0 : 5 1.0\n",
        )
        .unwrap();
        let err = make_env(&EnvConfig::new(format!("pomdp:{}", bad.display()))).err().unwrap();
        assert!(err.to_string().contains("line 5"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn time_limit_override() {
        let cfg = EnvConfig { name: "heavenhell".into(), time_limit: Some(7) };
        assert_eq!(make_env(&cfg).unwrap().spec().max_episode_steps, Some(7));
        let cfg = EnvConfig { name: "memory-cards".into(), time_limit: Some(0) };
        assert_eq!(make_env(&cfg).unwrap().spec().max_episode_steps, None);
    }

    #[test]
    fn saved_state_restores_the_same_future() {
        for info in list_envs() {
            let mut a = make_env(&EnvConfig::new(info.name)).unwrap();
            a.reset(Some(5));
            let n = info.spec.n_actions;
            for i in 0..3 {
                if a.step(i % n).unwrap().done() {
                    a.reset(None);
                }
            }
            let saved = a.save_state();
            let mut b = make_env(&EnvConfig::new(info.name)).unwrap();
            b.load_state(&saved).unwrap();
            for i in 0..40 {
                let (sa, sb) = (a.step(i % n), b.step(i % n));
                assert_eq!(sa, sb, "{}", info.name);
                if sa.unwrap().done() {
                    assert_eq!(a.reset(None), b.reset(None));
                }
            }
        }
    }

    /// Random play never collects more than a domain's bound from any step on (the largest
    /// undiscounted return-to-go bounds every discounted one, the rewards before the last being
    /// at most 0) and reaches it exactly, so the bound is neither too low nor loose.
    #[test]
    fn random_play_reaches_the_return_bound_and_never_passes_it() {
        use rand::{Rng, SeedableRng};
        for info in list_envs() {
            let bound = info.return_bound.unwrap_or_else(|| panic!("{} has no bound", info.name));
            assert_eq!(return_bound(info.name), Some(bound));
            let cfg = EnvConfig { name: info.name.into(), time_limit: Some(300) };
            let mut env = make_env(&cfg).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
            let mut best = f64::NEG_INFINITY;
            for episode in 0..400 {
                env.reset(Some(episode));
                let mut rewards = Vec::new();
                loop {
                    let s = env.step(rng.random_range(0..info.spec.n_actions)).unwrap();
                    rewards.push(s.reward);
                    if s.done() {
                        break;
                    }
                }
                let mut to_go = 0.0;
                for r in rewards.iter().rev() {
                    to_go += r;
                    best = best.max(to_go);
                }
            }
            assert!(best <= bound + 1e-9, "{}: a return of {best} passes {bound}", info.name);
            assert!((best - bound).abs() < 1e-9, "{}: best {best}, bound {bound}", info.name);
        }
        assert_eq!(return_bound("Memory-5-v0"), Some(0.0));
        assert_eq!(return_bound("memory-cards-3"), Some(0.0));
        assert_eq!(return_bound("cue-corridor-7"), Some(1.0));
        assert_eq!(return_bound("pomdp:x.pomdp"), None);
        assert_eq!(return_bound("no-such-domain"), None);
    }
}
