//! Property test: every window the buffer returns equals the window the reference agent builds
//! with its five running arrays and stores whole (REFERENCE-BEHAVIOUR §4.2–4.3).

use dtqn_replay::{ReplayBuffer, SequenceBatch};
use proptest::prelude::*;

mod common;

use common::{RefAgent, RefWindow, window_of};

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn sampled_windows_equal_the_reference_windows(
        k in 1usize..7,
        capacity in 1usize..40,
        d in 1usize..3,
        episodes in prop::collection::vec((1usize..15, any::<bool>(), 0i64..4), 1..8),
        seed in any::<u64>(),
    ) {
        let pad = vec![99.0; d];
        let mut buf = ReplayBuffer::new(capacity, k, pad.clone()).unwrap();
        let mut agent = RefAgent::new(k, pad);
        let mut stored: Vec<RefWindow> = Vec::new();
        let mut counter = seed % 1000;
        let mut next_value = || { counter += 1; counter as f32 };
        for (len, terminal_end, pad_action) in episodes {
            let first: Vec<f32> = (0..d).map(|_| next_value()).collect();
            agent.start(first.clone(), pad_action);
            buf.begin_episode(pad_action as u32);
            let mut cur = first;
            for t in 0..len {
                let next: Vec<f32> = (0..d).map(|_| next_value()).collect();
                let a = ((t as i64) * 7 + pad_action) % 4;
                let r = t as f32 * 0.5 - 1.0;
                let done = terminal_end && t + 1 == len;
                stored.push(agent.step(a, r, done, next.clone()));
                buf.push(&cur, a as u32, r, done, &next).unwrap();
                cur = next;
            }
        }
        // The reference keeps the newest `capacity` windows in a FIFO.
        common::assert_holds_newest(&buf, &stored, capacity)?;
    }
}

#[test]
fn sampling_is_uniform_and_seeded() {
    use rand::SeedableRng;
    let mut buf = ReplayBuffer::new(8, 2, vec![0.0]).unwrap();
    buf.begin_episode(0);
    for i in 0..8 {
        buf.push(&[i as f32], 0, 0.0, false, &[i as f32 + 1.0]).unwrap();
    }
    let mut rng = dtqn_replay::ReplayRng::seed_from_u64(3);
    let mut counts = [0usize; 8];
    for _ in 0..4000 {
        let b = buf.sample(1, &mut rng);
        let last = if b.episode_lengths[0] == 1 { b.obs[0] } else { b.obs[1] };
        counts[last as usize] += 1;
    }
    assert!(counts.iter().all(|&c| (400..600).contains(&c)), "{counts:?}");
    let a = buf.sample(32, &mut dtqn_replay::ReplayRng::seed_from_u64(9));
    let b = buf.sample(32, &mut dtqn_replay::ReplayRng::seed_from_u64(9));
    assert_eq!(a, b);
}

/// One stored step: `(o_t, o_{t+1}, a_t, r_t, terminated)`.
type Step = (Vec<f32>, Vec<f32>, i64, f32, bool);

/// The window whose real part is `steps` (left-aligned), padded to `k`, built naively.
fn naive_window(steps: &[Step], k: usize, pad: &[f32], pad_action: i64) -> RefWindow {
    let mut w = RefWindow {
        obs: vec![],
        next_obs: vec![],
        actions: vec![],
        rewards: vec![],
        dones: vec![],
        episode_length: steps.len() as u32,
    };
    for (o, n, a, r, d) in steps {
        w.obs.extend_from_slice(o);
        w.next_obs.extend_from_slice(n);
        w.actions.push(*a);
        w.rewards.push(*r);
        w.dones.push(*d);
    }
    for _ in steps.len()..k {
        w.obs.extend_from_slice(pad);
        w.next_obs.extend_from_slice(pad);
        w.actions.push(pad_action);
        w.rewards.push(0.0);
        w.dones.push(true);
    }
    w
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// With tail windows the buffer holds the reference's windows (one ending at each step) and,
    /// for each ended episode still held, the `k − 1` windows sliding past its end; every
    /// transition of an ended episode then appears in exactly `k` windows.
    #[test]
    fn tail_windows_slide_past_each_episode_end(
        k in 1usize..7,
        capacity in 1usize..40,
        episodes in prop::collection::vec((1usize..15, any::<bool>(), 0i64..4), 1..8),
        close_last in any::<bool>(),
    ) {
        let pad = vec![99.0];
        let mut buf = ReplayBuffer::new(capacity, k, pad.clone()).unwrap().with_tail_windows(true);
        let mut counter = 0.0f32;
        // Per episode: its steps, padding action, and the push index of its first step.
        let mut eps: Vec<(Vec<Step>, i64, usize)> = Vec::new();
        let mut pushed = 0usize;
        for (len, terminal_end, pad_action) in episodes {
            buf.begin_episode(pad_action as u32);
            let mut steps = Vec::new();
            for t in 0..len {
                let (o, n) = (vec![counter], vec![counter + 0.5]);
                counter += 1.0;
                let a = ((t as i64) * 7 + pad_action) % 4;
                let r = t as f32 - 2.0;
                let done = terminal_end && t + 1 == len;
                buf.push(&o, a as u32, r, done, &n).unwrap();
                steps.push((o, n, a, r, done));
            }
            eps.push((steps, pad_action, pushed));
            pushed += len;
        }
        if close_last {
            buf.begin_episode(0);
        }
        let oldest = pushed.saturating_sub(capacity);
        let mut expected = Vec::new();
        for (steps, pa, first) in &eps {
            for t in 0..steps.len() {
                if first + t >= oldest {
                    let lo = (t + 1).saturating_sub(k);
                    expected.push(naive_window(&steps[lo..=t], k, &pad, *pa));
                }
            }
        }
        let ended = if close_last { eps.len() } else { eps.len() - 1 };
        for (steps, pa, first) in &eps[..ended] {
            let end = steps.len() - 1;
            if first + end < oldest {
                continue;
            }
            for j in 1..k {
                let lo = (end + j + 1).saturating_sub(k);
                expected.push(naive_window(&steps[lo..], k, &pad, *pa));
            }
        }
        prop_assert_eq!(buf.len(), expected.len());
        let mut batch = SequenceBatch::default();
        let mut got = Vec::new();
        for i in 0..buf.len() {
            buf.gather_into(&[i], &mut batch);
            got.push(window_of(&batch));
        }
        prop_assert_eq!(&got, &expected);
        // Every transition of an episode that ended and whose steps are all held is in k windows.
        for (steps, _, first) in &eps[..ended] {
            if *first < oldest {
                continue;
            }
            for (o, ..) in steps {
                let n = got.iter().filter(|w| w.obs.contains(&o[0])).count();
                prop_assert_eq!(n, k);
            }
        }
    }
}
