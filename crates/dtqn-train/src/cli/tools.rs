//! The commands that check and measure: `conformance` (recorded episodes), `parity` (the
//! reference's forward passes and update steps), `bench`, `bench-update`, `params` and
//! `import-torch` (a reference `state_dict` into a policy file).

use super::args::NetworkArgs;
use crate::config::RunConfig;
use crate::device::DeviceChoice;
use crate::networks::CatalogueNetwork;
use crate::networks::{NetworkChoice, WithNetwork, with_network};
use crate::trainer;
use anyhow::{Context, bail};
use dtqn_model::QNetworkConfig;
use dtqn_model::torch::FromTorch;
use std::path::PathBuf;

pub(super) fn cmd_conformance(files: &[PathBuf]) -> anyhow::Result<()> {
    let (mut passed, mut failed) = (0, 0);
    for path in files {
        let report = dtqn_envs::conformance::replay_jsonl(&crate::read_maybe_gz(path)?)
            .with_context(|| path.display().to_string())?;
        if report.episodes == 0 {
            bail!("{}: no recorded episodes in the file", path.display());
        }
        println!(
            "{}: {} episodes, {} passed, {} failed",
            path.display(),
            report.episodes,
            report.passed,
            report.failed()
        );
        if let Some(first) = &report.first_failure {
            println!("  first difference: {first}");
        }
        passed += report.passed;
        failed += report.failed();
    }
    println!("{passed} passed, {failed} failed");
    if failed > 0 {
        bail!("{failed} recorded episodes differ");
    }
    Ok(())
}

pub(super) fn cmd_parity(
    cases: &[PathBuf],
    device: DeviceChoice,
    update_path: Option<crate::parity_update::UpdatePath>,
) -> anyhow::Result<()> {
    use crate::parity_update::{Sabotage, UpdatePath, is_update_case, run_update_case};
    let device = device.device()?;
    let cases = crate::parity::expand_cases(cases)?;
    let paths = match update_path {
        Some(p) => vec![p],
        None => vec![UpdatePath::Fused, UpdatePath::Autodiff],
    };
    let (mut passed, mut failed) = (0, 0);
    for path in &cases {
        if cases.len() > 1 {
            println!("{}", path.display());
        }
        let lines = match is_update_case(path) {
            Ok(true) => run_update_case(path, &device, &paths, Sabotage::None).map(|(l, notes)| {
                for n in notes {
                    println!("note: {n}");
                }
                l
            }),
            Ok(false) => crate::parity::run_case(path, &device),
            Err(e) => Err(e),
        };
        // A case that cannot be run counts as a failure; the others still run.
        let lines = match lines {
            Ok(lines) => lines,
            Err(e) => {
                let (msg, shown) = (format!("{e:#}"), path.display().to_string());
                if msg.starts_with(&shown) {
                    println!("error: {msg}");
                } else {
                    println!("error: {shown}: {msg}");
                }
                failed += 1;
                continue;
            }
        };
        for line in lines {
            println!("{line}");
            if line.ok() { passed += 1 } else { failed += 1 }
        }
    }
    println!("{passed} passed, {failed} failed");
    if failed > 0 {
        bail!("{failed} outputs differ from the reference");
    }
    Ok(())
}

pub(super) fn cmd_bench(args: &NetworkArgs, steps: u64, prefill: u64) -> anyhow::Result<()> {
    if steps == 0 {
        bail!("--steps must be at least 1");
    }
    let cfg = args.resolve()?;
    eprintln!(
        "bench: {} on {} (d_model {}, k {}), {prefill} prefill steps, then {steps} timed steps",
        cfg.model.name(),
        cfg.env.name,
        cfg.network.d_model,
        cfg.train.context_len
    );
    let r = trainer::bench(&cfg, steps, prefill, 0, true)?;
    eprintln!("{}", r.update_route);
    println!("steps: {}", r.steps);
    println!("steps_per_s: {:.3}", r.steps_per_s);
    println!("update_ms_median: {:.3}", r.update_ms_median);
    println!("sample_ms_median: {:.4}", r.sample_ms_median);
    println!("act_ms_median: {:.4}", r.act_ms_median);
    println!("env_ms_median: {:.5}", r.env_ms_median);
    println!("eval_s: {:.3}", r.eval_s.unwrap_or(f64::NAN));
    if let Some(steps) = r.eval_steps {
        println!("eval_steps: {steps}");
    }
    println!("eval_episode_cap: {}", r.eval_episode_cap);
    println!("peak_rss_mb: {:.1}", r.peak_rss_mb);
    Ok(())
}

pub(super) fn cmd_bench_update(
    args: &NetworkArgs,
    reps: usize,
    warmup: usize,
) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    eprintln!(
        "bench-update: {} on {} (batch {}, k {}, d_model {}), {warmup} + {reps} updates",
        cfg.model.name(),
        cfg.env.name,
        cfg.train.batch_size,
        cfg.train.context_len,
        cfg.network.d_model
    );
    let r = trainer::bench_update(&cfg, reps, warmup)?;
    eprintln!("{}", r.update_route);
    println!("update_ms_median: {:.3}", r.update_ms_median);
    println!("act_ms_median: {:.4}", r.act_ms_median);
    Ok(())
}

pub(super) fn cmd_params(args: &NetworkArgs) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    let (total, trainable) = crate::networks::param_counts(&cfg)?;
    println!("total: {total}");
    println!("trainable: {trainable}");
    Ok(())
}

/// Loads a reference `state_dict` into the config's network and returns its weights.
struct ImportJob<'a> {
    cfg: &'a RunConfig,
    file: &'a std::path::Path,
}

impl WithNetwork for ImportJob<'_> {
    type Output = anyhow::Result<Vec<u8>>;

    fn run<C>(self, net_cfg: C) -> Self::Output
    where
        C: QNetworkConfig,
        C::Network: CatalogueNetwork,
    {
        use burn::module::Module;
        let cfg = self.cfg;
        let device = burn::tensor::Device::flex();
        let spec = trainer::run_input_spec(cfg)?;
        let state = crate::load_state_dict(self.file)?;
        let net = net_cfg.init(&spec, cfg.seed, &device).load_torch(&state, &device).with_context(
            || {
                format!(
                    "{} does not fit --model {} --env {}",
                    self.file.display(),
                    cfg.model.name(),
                    cfg.env.name
                )
            },
        )?;
        net.into_record().into_bytes().map(|b| b.to_vec()).map_err(|e| anyhow::anyhow!("{e:?}"))
    }
}

pub(super) fn cmd_import_torch(
    file: &std::path::Path,
    args: &NetworkArgs,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    let cfg = args.resolve()?;
    let weights = with_network(&NetworkChoice::of(&cfg), ImportJob { cfg: &cfg, file })?;
    crate::checkpoint::save_policy(out, &cfg.to_toml(), weights)?;
    println!(
        "wrote {} ({} on {}); run it with `dtqn eval --checkpoint {}`",
        out.display(),
        cfg.model.name(),
        cfg.env.name,
        out.display()
    );
    Ok(())
}
