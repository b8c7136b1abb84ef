//! Property tests of the grid model and the `.pomdp` parser.

use dtqn_envs::Environment;
use dtqn_envs::gridverse::{Gridverse, cell};
use dtqn_envs::pomdp::{PomdpModel, parse_pomdp};
use proptest::prelude::*;

/// The 2 × 3 view read the naive way: rotate the whole grid until the agent faces up, then take
/// the block above and beside it.
fn naive_view(env: &Gridverse) -> Vec<f64> {
    let g = env.grid();
    let a = env.agent();
    let (h, w) = (g.height, g.width);
    // Cell (y, x) of the grid rotated so that the agent's facing direction is up.
    let rotated = |ry: i32, rx: i32| -> (i32, i32) {
        match a.orientation {
            0 => (ry, rx),                 // facing up: no rotation
            1 => (h - 1 - ry, w - 1 - rx), // facing down: 180°
            2 => (h - 1 - rx, ry),         // facing left: the rotated frame's up is the grid's left
            _ => (rx, w - 1 - ry),         // facing right
        }
    };
    // The agent's position in the rotated frame.
    let (ay, ax) = (0..h.max(w))
        .flat_map(|y| (0..h.max(w)).map(move |x| (y, x)))
        .find(|&(y, x)| rotated(y, x) == (a.y, a.x))
        .unwrap();
    let mut out = Vec::new();
    for (dy, dx) in [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 0), (0, 1)] {
        let (y, x) = rotated(ay + dy, ax + dx);
        let (t, c) = g.get(y, x);
        out.push(f64::from(t + c));
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn walls_block_and_the_view_matches_the_pose(
        size in prop::sample::select(vec![5, 7, 9, 0]),
        seed in any::<u64>(),
        actions in prop::collection::vec(0usize..6, 1..80),
    ) {
        let mut env = if size == 0 { Gridverse::four_rooms() } else { Gridverse::memory(size).unwrap() };
        let mut obs = env.reset(Some(seed));
        prop_assert_eq!(&obs, &naive_view(&env));
        for a in actions {
            let before = env.agent();
            let step = env.step(a).unwrap();
            obs = step.observation;
            let now = env.agent();
            prop_assert!(env.grid().walkable(now.y, now.x), "agent on a wall");
            prop_assert_eq!(&obs, &naive_view(&env));
            if a >= 4 {
                prop_assert_eq!((now.y, now.x), (before.y, before.x), "turns do not move");
            } else {
                prop_assert_eq!(now.orientation, before.orientation, "moves do not turn");
                prop_assert!((now.y - before.y).abs() + (now.x - before.x).abs() <= 1);
            }
            prop_assert_eq!(step.terminated, env.grid().get(now.y, now.x).0 == cell::EXIT);
            if step.terminated {
                break;
            }
        }
    }

    #[test]
    fn turning_is_a_bijection(seed in any::<u64>(), turns in prop::collection::vec(4usize..6, 0..12)) {
        let mut env = Gridverse::memory(7).unwrap();
        env.reset(Some(seed));
        let start = env.agent();
        for &t in &turns {
            env.step(t).unwrap();
        }
        // Undo in reverse order with the opposite turns.
        for &t in turns.iter().rev() {
            env.step(9 - t).unwrap();
        }
        prop_assert_eq!(env.agent(), start);
    }
}

fn random_model(n: usize, na: usize, m: usize, seed: u64) -> PomdpModel {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut row = |len: usize| -> Vec<f64> {
        let v: Vec<f64> = (0..len)
            .map(|_| if rng.random::<f64>() < 0.3 { 0.0 } else { rng.random::<f64>() })
            .collect();
        let s: f64 = v.iter().sum();
        if s == 0.0 {
            let mut one = vec![0.0; len];
            one[0] = 1.0;
            one
        } else {
            v.iter().map(|x| x / s).collect()
        }
    };
    let start = row(n);
    let t: Vec<f64> = (0..na * n).flat_map(|_| row(n)).collect();
    let o: Vec<f64> = (0..na * n).flat_map(|_| row(m)).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 1);
    let r: Vec<f64> = (0..na * n * n * m)
        .map(|_| if rng.random::<f64>() < 0.8 { 0.0 } else { rng.random_range(-3..4) as f64 })
        .collect();
    let reset: Vec<bool> = (0..n * na).map(|_| rng.random::<f64>() < 0.2).collect();
    let mut t = t;
    for s in 0..n {
        for a in 0..na {
            if reset[s * na + a] {
                // A reset row's transition entries are irrelevant and not written out.
                t[(a * n + s) * n..(a * n + s + 1) * n].iter_mut().for_each(|p| *p = 0.0);
            }
        }
    }
    PomdpModel {
        discount: 0.95,
        states: (0..n).map(|i| format!("s{i}")).collect(),
        actions: (0..na).map(|i| format!("a{i}")).collect(),
        observations: (0..m).map(|i| format!("o{i}")).collect(),
        start,
        t,
        o,
        r,
        reset,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn pomdp_files_round_trip_and_rows_sum_to_one(
        n in 1usize..6, na in 1usize..4, m in 1usize..5, seed in any::<u64>(),
    ) {
        let model = random_model(n, na, m, seed);
        let parsed = parse_pomdp(&model.to_pomdp_string()).unwrap();
        prop_assert_eq!(&parsed, &model);
        for a in 0..na {
            for s in 0..n {
                let sum: f64 = parsed.next_state_row(s, a).iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-9);
                let sum: f64 = parsed.observation_row(a, s).iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-9);
            }
        }
    }
}
