//! One full autodiff training update of DRQN and of ATTN in the paper's Gridverse configuration
//! (batch 32, k 50, d_model 128, 6-integer observations, 6 actions), timed like DTQN's in
//! dtqn-model (DRQN's fused update: `cargo bench -p dtqn-fused`):
//! the two no-grad target-side forwards, the policy forward, the MSE loss, backward, global-norm
//! clipping and the Adam step. Run: `cargo bench -p dtqn-baselines`.

use burn::optim::AdamConfig;
use burn::tensor::Device;
use criterion::{Criterion, criterion_main};
use dtqn_baselines::{AttnConfig, DrqnConfig};
use dtqn_model::position::PositionKind;
use dtqn_model::update::{LossPositions, TdBatch, UpdateConfig, td_update};
use dtqn_model::{InputSpec, QNetworkConfig};
use std::time::Duration;

/// The allocator the `dtqn` binary uses (it reuses freed tensor memory).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const B: usize = 32;
const K: usize = 50;

fn gridverse() -> InputSpec {
    InputSpec::paper_gridverse(K)
}

fn time_update<C: QNetworkConfig>(c: &mut Criterion, name: &str, cfg: C) {
    use burn::module::Module;
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let mut policy = Some(cfg.init(&gridverse(), 1, &ad));
    let target = policy.as_ref().unwrap().valid();
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let batch = TdBatch::synthetic(&gridverse(), B, 0, &device);
    let ucfg = UpdateConfig {
        gamma: 0.99,
        lr: 3e-4,
        max_grad_norm: Some(1.0),
        loss_positions: LossPositions::All,
        mask_padding: false,
    };
    let mut g = c.benchmark_group(name);
    g.sample_size(20).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(2));
    g.bench_function("training_update", |b| {
        b.iter(|| {
            let (p, stats) = td_update(policy.take().unwrap(), &target, &mut optim, &batch, &ucfg);
            policy = Some(p);
            stats
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    time_update(c, "drqn_gridverse", DrqnConfig { d_model: 128, obs_embed_per_dim: 8 });
    time_update(
        c,
        "attn_gridverse",
        AttnConfig {
            d_model: 128,
            n_heads: 8,
            obs_embed_per_dim: 8,
            position: PositionKind::Learned,
        },
    );
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
