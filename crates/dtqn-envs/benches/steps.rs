//! Environment steps per second per domain (uniform random actions, single thread, resets
//! included). Run: `cargo bench -p dtqn-envs`.

use criterion::{Criterion, Throughput, criterion_main};
use dtqn_envs::{EnvConfig, list_envs, make_env};
use rand::{Rng, SeedableRng};
use std::hint::black_box;
use std::time::Duration;

const STEPS: u64 = 10_000;

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("env_step");
    g.throughput(Throughput::Elements(STEPS))
        .sample_size(20)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    for info in list_envs() {
        let mut env = make_env(&EnvConfig::new(info.name)).unwrap();
        let n = info.spec.n_actions;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        env.reset(Some(0));
        g.bench_function(info.name, |b| {
            b.iter(|| {
                for _ in 0..STEPS {
                    let step = env.step(rng.random_range(0..n)).unwrap();
                    if step.done() {
                        black_box(env.reset(None));
                    } else {
                        black_box(step);
                    }
                }
            })
        });
    }
    g.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
