//! Statistical tests: the distributions our samplers draw from equal the original
//! implementations', compared with the counts in `tests/data/stats/` (recorded from the Python
//! environments). Each comparison is a two-sample chi-square test of homogeneity with cells of
//! expected count < 5 pooled into one; p-values are judged with a Bonferroni correction over
//! the tests of a file. Our samples come from fixed seeds, so the tests are deterministic.

mod common;

use dtqn_envs::Environment;
use dtqn_envs::car_flag::CarFlag;
use dtqn_envs::gridverse::{Gridverse, cell};
use dtqn_envs::memory_cards::MemoryCards;
use dtqn_envs::pomdp::{HALLWAY, HEAVENHELL_3, PomdpEnv, parse_pomdp};
use serde_json::Value;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Family-wise significance level.
const ALPHA: f64 = 0.01;

fn stats(name: &str) -> Value {
    let path = common::manifest_dir().join(format!("tests/data/stats/{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// p-value of the homogeneity of two count vectors over the same categories.
fn homogeneity_p(a: &[f64], b: &[f64]) -> f64 {
    let (na, nb): (f64, f64) = (a.iter().sum(), b.iter().sum());
    let n = na + nb;
    // Pool every category whose smaller expected count is below 5.
    let (mut cells, mut pool) = (Vec::new(), (0.0, 0.0));
    for (&x, &y) in a.iter().zip(b) {
        let col = x + y;
        if col * na.min(nb) / n < 5.0 {
            pool.0 += x;
            pool.1 += y;
        } else {
            cells.push((x, y));
        }
    }
    if pool.0 + pool.1 > 0.0 {
        cells.push(pool);
    }
    if cells.len() < 2 {
        return 1.0;
    }
    let mut chi2 = 0.0;
    for &(x, y) in &cells {
        let col = x + y;
        for (obs, tot) in [(x, na), (y, nb)] {
            let exp = col * tot / n;
            if exp > 0.0 {
                chi2 += (obs - exp).powi(2) / exp;
            }
        }
    }
    let dof = (cells.len() - 1) as f64;
    1.0 - ChiSquared::new(dof).unwrap().cdf(chi2)
}

/// Counts keyed by category, from a list of `[key…, count]` rows.
fn keyed(rows: &Value) -> BTreeMap<String, f64> {
    rows.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let r = r.as_array().unwrap();
            let key: Vec<String> = r[..r.len() - 1].iter().map(|v| v.to_string()).collect();
            (key.join(","), r[r.len() - 1].as_f64().unwrap())
        })
        .collect()
}

/// Tests `ours` against the recorded `theirs` over the union of categories.
fn compare(
    what: &str,
    ours: &BTreeMap<String, f64>,
    theirs: &BTreeMap<String, f64>,
    n_tests: usize,
) {
    let keys: std::collections::BTreeSet<&String> = ours.keys().chain(theirs.keys()).collect();
    let a: Vec<f64> = keys.iter().map(|k| ours.get(*k).copied().unwrap_or(0.0)).collect();
    let b: Vec<f64> = keys.iter().map(|k| theirs.get(*k).copied().unwrap_or(0.0)).collect();
    let p = homogeneity_p(&a, &b);
    assert!(p > ALPHA / n_tests as f64, "{what}: p = {p:.2e}\nours   {ours:?}\ntheirs {theirs:?}");
}

fn count(map: &mut BTreeMap<String, f64>, key: String) {
    *map.entry(key).or_insert(0.0) += 1.0;
}

#[test]
fn the_test_rejects_different_distributions() {
    assert!(homogeneity_p(&[500.0, 500.0], &[600.0, 400.0]) < 1e-4);
    assert!(homogeneity_p(&[500.0, 500.0], &[505.0, 495.0]) > 0.5);
}

fn pomdp_transitions(name: &str, text: &str) {
    let st = stats(name);
    let model = Arc::new(parse_pomdp(text).unwrap());
    let mut env = PomdpEnv::new(name, model);
    env.reset(Some(123));
    let pairs = st["state_action"].as_array().unwrap();
    let n_tests = 1 + 3 * pairs.len();
    // Resets.
    let n = st["n_resets"].as_u64().unwrap();
    let mut ours = BTreeMap::new();
    for _ in 0..n {
        env.reset(None);
        count(&mut ours, format!("{}", env.current_state().unwrap()));
    }
    compare(&format!("{name} reset states"), &ours, &keyed(&st["reset_state_counts"]), n_tests);
    // Every state-action pair: next state, observation, and their joint.
    for pair in pairs {
        let (s, a, n) = (
            pair["s"].as_u64().unwrap() as usize,
            pair["a"].as_u64().unwrap() as usize,
            pair["n"].as_u64().unwrap(),
        );
        let (mut next, mut obs, mut joint) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
        for _ in 0..n {
            let (s2, o) = env.sample_outcome(s, a);
            count(&mut next, format!("{s2}"));
            count(&mut obs, format!("{o}"));
            count(&mut joint, format!("{s2},{o}"));
        }
        let what = |k: &str| format!("{name} s={s} a={a} {k}");
        compare(&what("next state"), &next, &keyed(&pair["next_state_counts"]), n_tests);
        compare(&what("observation"), &obs, &keyed(&pair["obs_counts"]), n_tests);
        compare(&what("joint"), &joint, &keyed(&pair["joint_counts"]), n_tests);
    }
}

#[test]
fn hallway_transitions_and_resets_match() {
    pomdp_transitions("hallway.transition_stats", HALLWAY);
}

#[test]
fn heavenhell_transitions_and_resets_match() {
    pomdp_transitions("heavenhell_3.transition_stats", HEAVENHELL_3);
}

fn gridverse_resets(name: &str, mut env: Gridverse) {
    let st = stats(name);
    let n = st["n"].as_u64().unwrap();
    let keys = ["pair_color_counts", "good_exit_x_counts", "agent_orientation_counts"];
    let objects = ["agent", "beacon", "good_exit", "bad_exit"];
    let four_rooms = st.get("passage_layout_counts").is_some();
    let n_tests = keys.len() + objects.len() + usize::from(four_rooms);
    let mut ours: BTreeMap<&str, BTreeMap<String, f64>> = BTreeMap::new();
    env.reset(Some(77));
    for i in 0..n {
        if i > 0 {
            env.reset(None);
        }
        let g = env.grid().clone();
        let beacon = env.beacon_colour();
        let mut exits = Vec::new();
        let mut openings = Vec::new();
        for y in 0..g.height {
            for x in 0..g.width {
                let (t, c) = g.get(y, x);
                if t == cell::EXIT {
                    exits.push((y, x, c));
                }
                if t == cell::BEACON {
                    count(ours.entry("beacon").or_default(), format!("{y},{x}"));
                }
                let wall_line = y == 3 || x == 3;
                let border = y == 0 || x == 0 || y == g.height - 1 || x == g.width - 1;
                if four_rooms && wall_line && !border && t != cell::WALL {
                    openings.push(format!("{y},{x}"));
                }
            }
        }
        let good = exits.iter().find(|e| e.2 == beacon).unwrap();
        let bad = exits.iter().find(|e| e.2 != beacon).unwrap();
        count(ours.entry("pair_color_counts").or_default(), format!("{beacon},{}", bad.2));
        count(ours.entry("good_exit_x_counts").or_default(), format!("{}", good.1));
        let a = env.agent();
        count(ours.entry("agent_orientation_counts").or_default(), format!("{}", a.orientation));
        count(ours.entry("agent").or_default(), format!("{},{}", a.y, a.x));
        count(ours.entry("good_exit").or_default(), format!("{},{}", good.0, good.1));
        count(ours.entry("bad_exit").or_default(), format!("{},{}", bad.0, bad.1));
        if four_rooms {
            openings.sort();
            count(ours.entry("passage").or_default(), openings.join(","));
        }
    }
    for k in keys {
        compare(&format!("{name} {k}"), &ours[k], &keyed(&st[k]), n_tests);
    }
    for k in objects {
        compare(
            &format!("{name} {k} position"),
            &ours[k],
            &keyed(&st["position_counts"][k]),
            n_tests,
        );
    }
    if four_rooms {
        let theirs: BTreeMap<String, f64> = st["passage_layout_counts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| {
                let cells: Vec<i64> = serde_json::from_value(r[0].clone()).unwrap();
                let key: Vec<String> =
                    cells.chunks(2).map(|c| format!("{},{}", c[0], c[1])).collect();
                (key.join(","), r[1].as_f64().unwrap())
            })
            .collect();
        compare(&format!("{name} passages"), &ours["passage"], &theirs, n_tests);
    }
}

#[test]
fn gridverse_memory_resets_match() {
    gridverse_resets("gv_memory_5x5.reset_stats", Gridverse::memory(5).unwrap());
    gridverse_resets("gv_memory_7x7.reset_stats", Gridverse::memory(7).unwrap());
    gridverse_resets("gv_memory_9x9.reset_stats", Gridverse::memory(9).unwrap());
}

#[test]
fn gridverse_four_rooms_resets_match() {
    gridverse_resets("gv_memory_four_rooms_7x7.reset_stats", Gridverse::four_rooms());
}

#[test]
fn car_flag_resets_match() {
    let st = stats("car_flag.reset_stats");
    let n = st["n"].as_u64().unwrap();
    let edges: Vec<f64> = serde_json::from_value(st["initial_position_hist_bins"].clone()).unwrap();
    let mut env = CarFlag::new();
    let (mut heaven, mut hist) = (BTreeMap::new(), vec![0.0; edges.len() - 1]);
    env.reset(Some(9));
    for i in 0..n {
        if i > 0 {
            env.reset(None);
        }
        let s = env.state();
        count(&mut heaven, format!("{:?}", s.heaven));
        let bin =
            edges.windows(2).position(|w| s.pos >= w[0] && s.pos < w[1]).unwrap_or(edges.len() - 2);
        hist[bin] += 1.0;
    }
    let theirs: BTreeMap<String, f64> = st["heaven_position_counts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (format!("{:?}", r[0].as_f64().unwrap()), r[1].as_f64().unwrap()))
        .collect();
    compare("car-flag heaven side", &heaven, &theirs, 2);
    let their_hist: Vec<f64> =
        serde_json::from_value(st["initial_position_hist_counts"].clone()).unwrap();
    let p = homogeneity_p(&hist, &their_hist);
    assert!(p > ALPHA / 2.0, "car-flag initial position: p = {p:.2e}");
}

#[test]
fn memory_cards_resets_match() {
    let st = stats("memory_cards_5.reveal_stats");
    let n = st["n"].as_u64().unwrap();
    let mut env = MemoryCards::new(5).unwrap();
    let mut revealed = vec![0.0; 10];
    let mut values = vec![vec![0.0; 5]; 10];
    env.reset(Some(5));
    for i in 0..n {
        if i > 0 {
            env.reset(None);
        }
        revealed[env.current()] += 1.0;
        for (pos, &v) in env.cards().iter().enumerate() {
            values[pos][usize::from(v) - 1] += 1.0;
        }
    }
    let theirs: Vec<f64> =
        serde_json::from_value(st["initial_revealed_index_counts"].clone()).unwrap();
    let n_tests = 11;
    let p = homogeneity_p(&revealed, &theirs);
    assert!(p > ALPHA / n_tests as f64, "revealed index: p = {p:.2e}");
    let their_values: Vec<Vec<f64>> =
        serde_json::from_value(st["initial_position_value_counts"].clone()).unwrap();
    for pos in 0..10 {
        let p = homogeneity_p(&values[pos], &their_values[pos]);
        assert!(p > ALPHA / n_tests as f64, "values at position {pos}: p = {p:.2e}");
    }
}
