//! How far the Gridverse cue lies from the decision: the number of steps between the last
//! sight of the beacon and the step onto an exit, against a context length `k`.
//!
//! Standing on an exit ends the episode and only the beacon says which exit is good, so a
//! network that sees the last `k` observations can pick the good exit better than a coin flip
//! only where the beacon was in view within its last `k` steps. For each Gridverse task this
//! prints, over many reset seeds:
//!
//! - **shortest**: the fewest actions from any pose that sees the beacon to standing on the
//!   good exit, with the layout known (a lower bound on the span any policy must remember),
//!   over the layouts where some pose reachable from the start sees the beacon (in four rooms
//!   an exit can stand in the only doorway to the beacon's room);
//! - **random**: for a uniformly random policy under the task's laptop time limit, how many of
//!   the episodes that end on an exit saw the beacon within the last 20 and the last 50 steps
//!   (the transitions a replay buffer filled early in training teaches the memory from). With
//!   `REPEAT` above 0 the random policy repeats its previous action with that probability, as
//!   the trainer's `exploration.repeat` does (a uniform draw otherwise).
//!
//! Run: `cargo run --release -p dtqn-envs --example beacon_gap [-- EPISODES [REPEAT]]`.

use dtqn_envs::Environment;
use dtqn_envs::gridverse::{Gridverse, Pose, cell};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashSet;

/// Whether an observation (the six cells in view) shows a beacon.
fn sees_beacon(obs: &[f64]) -> bool {
    // Encoded as type + colour: beacons are 10 + (1..=4).
    obs.iter().any(|&v| v > f64::from(cell::BEACON) && v <= f64::from(cell::BEACON + 4))
}

/// Breadth-first search over poses from `sources` (each with what it sees), with the
/// environment's own step: every pose reached without ending the episode, with what it sees,
/// and the fewest actions from any source to standing on the good exit (never on the bad one).
/// The search leaves the environment mid-episode; the caller resets it.
fn search(
    env: &mut Gridverse,
    sources: Vec<(Pose, Vec<f64>)>,
) -> (Vec<(Pose, Vec<f64>)>, Option<usize>) {
    let grid = env.grid().clone();
    let colour = env.beacon_colour();
    let key = |p: Pose| (p.y, p.x, p.orientation);
    let mut seen: HashSet<_> = sources.iter().map(|(p, _)| key(*p)).collect();
    let mut layer = sources;
    let (mut reached, mut to_exit) = (Vec::new(), None);
    for depth in 1.. {
        if layer.is_empty() {
            break;
        }
        let mut next_layer = Vec::new();
        for (p, _) in &layer {
            for action in 0..env.spec().n_actions {
                env.restore(grid.clone(), *p, colour).expect("a pose of this grid");
                let step = env.step(action).expect("a legal action");
                if step.terminated {
                    if step.reward > 0.0 && to_exit.is_none() {
                        to_exit = Some(depth);
                    }
                } else if seen.insert(key(env.agent())) {
                    next_layer.push((env.agent(), step.observation));
                }
            }
        }
        reached.append(&mut layer);
        layer = next_layer;
    }
    (reached, to_exit)
}

/// The fewest actions from a beacon sighting to the good exit, for the layout of one reset.
fn shortest_gap(env: &mut Gridverse) -> Option<usize> {
    let grid = env.grid().clone();
    let start = env.agent();
    let first = env.restore(grid, start, env.beacon_colour()).expect("the reset pose");
    let (reachable, _) = search(env, vec![(start, first)]);
    let sightings: Vec<_> = reachable.into_iter().filter(|(_, obs)| sees_beacon(obs)).collect();
    search(env, sightings).1
}

/// Steps since the beacon was last in view when a random episode ends on an exit, or `None`
/// if it never was; `None` overall if the episode hit the time limit.
fn random_episode(
    env: &mut Gridverse,
    seed: u64,
    limit: usize,
    repeat: f64,
    rng: &mut ChaCha8Rng,
) -> Option<Option<usize>> {
    let obs = env.reset(Some(seed));
    let mut last_seen = sees_beacon(&obs).then_some(0usize);
    let mut previous = None;
    for t in 1..=limit {
        let action = match previous {
            Some(a) if repeat > 0.0 && rng.random::<f64>() < repeat => a,
            _ => rng.random_range(0..env.spec().n_actions),
        };
        previous = Some(action);
        let step = env.step(action).expect("a legal action");
        if step.terminated {
            return Some(last_seen.map(|s| t - s));
        }
        if sees_beacon(&step.observation) {
            last_seen = Some(t);
        }
    }
    None
}

/// A task: its name, how to make it, and its laptop time limit.
type Task = (&'static str, fn() -> Gridverse, usize);

fn quantile(sorted: &[usize], q: f64) -> usize {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let episodes: u64 = std::env::args().nth(1).map_or(2000, |s| s.parse().expect("EPISODES"));
    let repeat: f64 = std::env::args().nth(2).map_or(0.0, |s| s.parse().expect("REPEAT"));
    assert!((0.0..1.0).contains(&repeat), "REPEAT is a probability below 1, not {repeat}");
    println!("random policy: repeat its previous action with probability {repeat}\n");
    let tasks: [Task; 4] = [
        ("gv-memory-5x5", || Gridverse::memory(5).expect("5x5"), 100),
        ("gv-memory-7x7", || Gridverse::memory(7).expect("7x7"), 100),
        ("gv-memory-9x9", || Gridverse::memory(9).expect("9x9"), 150),
        ("gv-memory-four-rooms-7x7", Gridverse::four_rooms, 150),
    ];
    println!(
        "| task | shortest: median, 90 %, max | layouts with a visible beacon | shortest > 20 | \
         random episodes on an exit | beacon within 20 | within 50 | never seen |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (name, make, limit) in tasks {
        let mut env = make();
        let mut gaps = Vec::new();
        let layouts = episodes.min(500);
        for seed in 0..layouts {
            env.reset(Some(seed));
            if let Some(g) = shortest_gap(&mut env) {
                gaps.push(g);
            }
        }
        gaps.sort_unstable();
        let over20 = gaps.iter().filter(|&&g| g > 20).count();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut ended, mut w20, mut w50, mut never) = (0usize, 0usize, 0usize, 0usize);
        for seed in 0..episodes {
            match random_episode(&mut env, 10_000 + seed, limit, repeat, &mut rng) {
                Some(Some(gap)) => {
                    ended += 1;
                    w20 += usize::from(gap <= 20);
                    w50 += usize::from(gap <= 50);
                }
                Some(None) => {
                    ended += 1;
                    never += 1;
                }
                None => {}
            }
        }
        let pct = |n: usize| 100.0 * n as f64 / ended.max(1) as f64;
        println!(
            "| {name} | {}, {}, {} | {} of {layouts} | {over20} | {ended} of {episodes} | {:.0} % | {:.0} % | {:.0} % |",
            quantile(&gaps, 0.5),
            quantile(&gaps, 0.9),
            gaps.last().copied().unwrap_or(0),
            gaps.len(),
            pct(w20),
            pct(w50),
            pct(never),
        );
    }
}
