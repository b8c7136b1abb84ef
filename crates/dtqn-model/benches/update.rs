//! One full DTQN training update through burn's autodiff and one acting forward, in the paper's
//! Gridverse configuration (batch 32, k 50, d_model 128, 8 heads, 2 layers, 6-integer
//! observations, 6 actions).
//!
//! The update is everything the trainer does per gradient step on the autodiff path (wgpu, or
//! `train.fused_cpu_update = false`): the two no-grad target-side forwards (policy argmax and
//! target value on the next windows), the policy forward, the MSE loss, backward, global-norm
//! clipping and the Adam step. The fused CPU update is timed by `cargo bench -p dtqn-fused`.
//! Run: `cargo bench -p dtqn-model`.

use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor, TensorData};
use criterion::{Criterion, criterion_main};
use dtqn_model::update::{LossPositions, TdBatch, UpdateConfig, td_update};
use dtqn_model::{DtqnConfig, InputSpec, QNetwork, QNetworkConfig};
use std::time::Duration;

/// The allocator the `dtqn` binary uses (it reuses freed tensor memory).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const B: usize = 32;
const K: usize = 50;
const D: usize = 6;

fn gridverse() -> InputSpec {
    InputSpec::paper_gridverse(K)
}

fn bench(c: &mut Criterion) {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let cfg = DtqnConfig::default();
    let mut policy = Some(cfg.init(&gridverse(), 1, &ad));
    let target = cfg.init(&gridverse(), 2, &device);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let batch = TdBatch::synthetic(&gridverse(), B, 0, &device);
    let ucfg = UpdateConfig {
        gamma: 0.99,
        lr: 3e-4,
        max_grad_norm: Some(1.0),
        loss_positions: LossPositions::All,
        mask_padding: false,
    };
    let mut g = c.benchmark_group("dtqn_gridverse");
    g.sample_size(20).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(2));
    g.bench_function("training_update", |b| {
        b.iter(|| {
            let (p, stats) = td_update(policy.take().unwrap(), &target, &mut optim, &batch, &ucfg);
            policy = Some(p);
            stats
        })
    });
    let acting = policy.as_ref().unwrap().valid();
    let history = Tensor::<3>::from_data(
        TensorData::new((0..K * D).map(|i| (2 + i % 12) as f32).collect::<Vec<f32>>(), [1, K, D]),
        &device,
    );
    g.bench_function("acting_forward_k50", |b| {
        b.iter(|| {
            let (q, ()) = acting.act(history.clone(), ());
            q.into_data()
        })
    });
    g.finish();
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
