//! Property test: with the reference's prefill layouts, the windows the buffer returns equal the
//! windows the reference's `DtqnAgent.prepopulate` and `DrqnAgent.prepopulate` loops store
//! (modelled statement by statement in `common::RefPrefill`), for episodes shorter and longer
//! than k, across ring eviction; and the training windows after prefill (a fresh episode) are the
//! training loop's aligned ones.

use dtqn_replay::{ReplayBuffer, SequenceBatch, WindowLayout};
use proptest::prelude::*;

mod common;

use common::{PrefillLoop, RefAgent, RefPrefill, RefWindow};

/// `(length, ends in a termination, padding action)` of one episode.
type Episode = (usize, bool, i64);

fn episodes() -> impl Strategy<Value = Vec<Episode>> {
    prop::collection::vec((1usize..15, any::<bool>(), 0i64..4), 1..6)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]
    #[test]
    fn prefill_windows_equal_the_reference_prepopulate_loops(
        k in 1usize..7,
        capacity in 1usize..60,
        d in 1usize..3,
        drqn in any::<bool>(),
        prefill in episodes(),
        cut_last in any::<bool>(),
        training in prop::collection::vec((1usize..15, any::<bool>(), 0i64..4), 0..4),
    ) {
        let (kind, layout) = if drqn {
            (PrefillLoop::Drqn, WindowLayout::NewestFirst)
        } else {
            (PrefillLoop::Dtqn, WindowLayout::ShiftedByOne)
        };
        let pad = vec![99.0; d];
        let mut buf = ReplayBuffer::new(capacity, k, pad.clone()).unwrap();
        buf.set_layout(layout);
        let mut counter = 0.0f32;
        let mut fresh = || -> Vec<f32> {
            (0..d).map(|_| { counter += 1.0; counter }).collect()
        };
        let mut stored: Vec<RefWindow> = Vec::new();

        // Prefill: the reference loop, and the trainer's pushes into the buffer.
        let mut cur = fresh();
        let mut model = RefPrefill::new(kind, k, pad.clone(), cur.clone(), prefill[0].2);
        buf.begin_episode(prefill[0].2 as u32);
        for (i, &(len, terminal, _)) in prefill.iter().enumerate() {
            let last_episode = i + 1 == prefill.len();
            for t in 0..len {
                let next = fresh();
                let a = ((t as i64) * 5 + i as i64) % 4;
                let r = t as f32 * 0.25 - 1.0;
                let ends = t + 1 == len && !(last_episode && cut_last);
                let buffer_done = terminal && t + 1 == len;
                let reset = ends.then(|| {
                    let pa = prefill.get(i + 1).map_or(0, |e| e.2);
                    (fresh(), pa)
                });
                stored.push(model.step(a, r, buffer_done, next.clone(), reset.clone()));
                buf.push(&cur, a as u32, r, buffer_done, &next).unwrap();
                cur = match reset {
                    Some((first, pa)) => {
                        buf.begin_episode(pa as u32);
                        first
                    }
                    None => next,
                };
            }
        }

        // Training: a fresh episode, aligned windows.
        buf.set_layout(WindowLayout::Aligned);
        let mut agent = RefAgent::new(k, pad.clone());
        for (i, &(len, terminal, pa)) in training.iter().enumerate() {
            let first = fresh();
            agent.start(first.clone(), pa);
            buf.begin_episode(pa as u32);
            let mut cur = first;
            for t in 0..len {
                let next = fresh();
                let a = ((t as i64) * 3 + i as i64) % 4;
                let done = terminal && t + 1 == len;
                stored.push(agent.step(a, -0.5, done, next.clone()));
                buf.push(&cur, a as u32, -0.5, done, &next).unwrap();
                cur = next;
            }
        }

        common::assert_holds_newest(&buf, &stored, capacity)?;
    }
}

/// The two reference layouts by hand: the window of the third step of a DTQN prefill episode
/// with k = 5, and of the second step of a DRQN one.
#[test]
fn dtqn_prefill_window_by_hand() {
    let mut buf = ReplayBuffer::new(10, 5, vec![9.0]).unwrap();
    buf.set_layout(WindowLayout::ShiftedByOne);
    buf.begin_episode(3);
    buf.push(&[0.0], 1, 0.1, false, &[1.0]).unwrap();
    buf.push(&[1.0], 2, 0.2, false, &[2.0]).unwrap();
    buf.push(&[2.0], 0, 0.3, true, &[3.0]).unwrap();
    let mut b = SequenceBatch::default();
    buf.gather_into(&[2], &mut b);
    assert_eq!(b.obs, vec![0.0, 1.0, 2.0, 9.0, 9.0]);
    assert_eq!(b.next_obs, vec![9.0, 1.0, 2.0, 3.0, 9.0]);
    assert_eq!(b.actions, vec![3, 1, 2, 0, 3]);
    assert_eq!(b.rewards, vec![0.0, 0.1, 0.2, 0.3, 0.0]);
    assert_eq!(b.dones, vec![1.0, 0.0, 0.0, 1.0, 1.0]);
    assert_eq!(b.episode_lengths, vec![3]);

    let mut buf = ReplayBuffer::new(10, 5, vec![9.0]).unwrap();
    buf.set_layout(WindowLayout::NewestFirst);
    buf.begin_episode(3);
    buf.push(&[0.0], 1, 0.1, false, &[1.0]).unwrap();
    buf.push(&[1.0], 2, 0.2, false, &[2.0]).unwrap();
    buf.gather_into(&[1], &mut b);
    assert_eq!(b.obs, vec![0.0, 1.0, 9.0, 9.0, 9.0]);
    assert_eq!(b.next_obs, vec![2.0, 9.0, 9.0, 9.0, 9.0]);
    assert_eq!(b.actions, vec![2, 3, 3, 3, 3]);
    assert_eq!(b.rewards, vec![0.2, 0.0, 0.0, 0.0, 0.0]);
    assert_eq!(b.dones, vec![0.0, 1.0, 1.0, 1.0, 1.0]);
}
