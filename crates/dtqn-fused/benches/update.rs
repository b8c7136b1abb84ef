//! One full fused training update of DTQN, DRQN, ADRQN and DARQN in the paper's Gridverse
//! configuration (batch 32, k 50, d_model 128, DTQN with 8 heads and 2 layers, 6-integer
//! observations, 6 actions): the two target-side forwards, the policy forward, the loss, the
//! backward, the global-norm clip and the Adam step, as the trainer runs them on burn-flex. The
//! autodiff update of the same networks is timed by `cargo bench -p dtqn-model` (DTQN) and
//! `cargo bench -p dtqn-baselines` (DRQN); `dtqn bench` with `train.fused_cpu_update = false`
//! times either route in the real loop. Run: `cargo bench -p dtqn-fused`.

use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor};
use criterion::{Criterion, criterion_main};
use dtqn_baselines::{AdrqnConfig, DarqnConfig, DarqnInput, DrqnConfig};
use dtqn_fused::{FusedUpdate, HostBatch};
use dtqn_model::update::{LossPositions, TdBatch, UpdateConfig, apply_gradients};
use dtqn_model::{DtqnConfig, InputSpec, QNetworkConfig};
use std::time::Duration;

/// The allocator the `dtqn` binary uses.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const B: usize = 32;
const K: usize = 50;

fn gridverse() -> InputSpec {
    InputSpec::paper_gridverse(K)
}

fn host<const N: usize, T: burn::tensor::Element>(t: &Tensor<N>) -> Vec<T> {
    t.to_data().convert::<T>().try_to_vec::<T>().expect("host values")
}

fn time_update<C>(c: &mut Criterion, name: &str, cfg: C)
where
    C: QNetworkConfig,
    C::Network: FusedUpdate,
{
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let mut policy = Some(cfg.init(&gridverse(), 1, &ad));
    let target = policy.as_ref().unwrap().valid();
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    // The synthetic batch the autodiff benches use, read back to the host once (the trainer
    // hands the fused path the replay buffer's own vectors).
    let batch = TdBatch::synthetic(&gridverse(), B, 0, &device);
    let (obs, next_obs): (Vec<f32>, Vec<f32>) = (host(&batch.obs), host(&batch.next_obs));
    let actions: Vec<i64> = batch.actions.to_data().convert::<i64>().try_to_vec().unwrap();
    let (rewards, dones): (Vec<f32>, Vec<f32>) = (host(&batch.rewards), host(&batch.dones));
    let valid: Vec<bool> = host::<2, f32>(&batch.valid).iter().map(|&v| v > 0.5).collect();
    let view = HostBatch {
        b: B,
        l: K,
        obs: &obs,
        next_obs: &next_obs,
        actions: &actions,
        rewards: &rewards,
        dones: &dones,
        valid: &valid,
    };
    let ucfg = UpdateConfig {
        gamma: 0.99,
        lr: 3e-4,
        max_grad_norm: Some(1.0),
        loss_positions: LossPositions::All,
        mask_padding: false,
    };
    let mut g = c.benchmark_group(name);
    g.sample_size(20).measurement_time(Duration::from_secs(8)).warm_up_time(Duration::from_secs(2));
    g.bench_function("fused_training_update", |b| {
        b.iter(|| {
            let p = policy.take().unwrap();
            let f = p.fused_td_gradients(&target, &view, &ucfg, &device).expect("a fused path");
            policy = Some(apply_gradients(p, &mut optim, f.grads, &f.stats, ucfg.lr));
            f.stats
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    time_update(c, "dtqn_gridverse", DtqnConfig::default());
    time_update(c, "drqn_gridverse", DrqnConfig { d_model: 128, obs_embed_per_dim: 8 });
    let adrqn = AdrqnConfig { d_model: 128, obs_embed_per_dim: 8, reference_batch: B };
    time_update(c, "adrqn_gridverse", adrqn);
    let darqn = DarqnConfig { d_model: 128, obs_embed_per_dim: 8, input: DarqnInput::Weights };
    time_update(c, "darqn_gridverse", darqn);
}

#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::bench);
}
use group::benches;
criterion_main!(benches);
