//! Figures drawn from trained agents: attention bars over one episode (the paper's Figures 4,
//! 10, 11) and the similarity of learned positional encodings (Figure 12).

use crate::config::{ModelKind, RunConfig};
use crate::reproduce::PlannedRun;
use crate::trainer::argmax;
use anyhow::{Context, bail};
use burn::tensor::{Device, Tensor, TensorData};
use dtqn_analysis::plot::{AttentionBars, Heatmap, write_attention_bars, write_heatmaps};
use dtqn_envs::{Environment, make_env};
use dtqn_model::position::sinusoidal_table;
use dtqn_model::{Dtqn, QNetwork, QNetworkConfig};
use std::io::Write;
use std::path::Path;

/// The trained DTQN policy of a run directory, with its configuration.
pub fn load_dtqn(dir: &Path, device: &Device) -> anyhow::Result<(Dtqn, RunConfig)> {
    let policy = crate::checkpoint::load_policy(&dir.join(crate::trainer::files::CHECKPOINT))?;
    let cfg = RunConfig::from_toml(&policy.config_toml, &dir.display().to_string())?;
    if cfg.model != ModelKind::Dtqn {
        bail!("{}: a {} run; this figure needs a DTQN agent", dir.display(), cfg.model.name());
    }
    let spec = crate::trainer::run_input_spec(&cfg)?;
    let net = cfg.network.init(&spec, cfg.seed, device);
    Ok((crate::trainer::load_module(net, policy.weights)?, cfg))
}

fn thumbnail(obs: &[f64]) -> Vec<Vec<plotters::style::RGBColor>> {
    if obs.len() == 6 {
        return obs
            .chunks(3)
            .map(|row| row.iter().map(|&v| dtqn_envs::draw::observation_cell_color(v)).collect())
            .collect();
    }
    // Other domains: one grey cell per feature, darker for larger values.
    let max = obs.iter().copied().fold(1.0f64, f64::max);
    vec![
        obs.iter()
            .map(|&v| {
                let g = (230.0 - 200.0 * (v / max).clamp(0.0, 1.0)) as u8;
                plotters::style::RGBColor(g, g, g)
            })
            .collect(),
    ]
}

/// Plays one greedy evaluation episode (seed of the run) of the run's trained DTQN and draws,
/// for every step, the last layer's head-averaged attention of the newest observation on the
/// observations of its window. Writes `stem.png`, `.svg` and the weights as `stem.csv`.
pub fn attention_figure(run: &PlannedRun, title: &str, stem: &Path) -> anyhow::Result<()> {
    let device = Device::flex();
    let (net, cfg) = load_dtqn(&run.dir, &device)?;
    let mut env = make_env(&cfg.env)?;
    let d = env.spec().observation.dim();
    let k = net.context_len();
    let max_steps = k.min(24);
    let mut obs = env.reset(Some(cfg.seed));
    let mut history: Vec<f32> = Vec::new();
    let (mut weights, mut thumbs) = (Vec::new(), Vec::new());
    for _ in 0..max_steps {
        history.extend(obs.iter().map(|&x| x as f32));
        thumbs.push(thumbnail(&obs));
        let l = history.len() / d;
        let x = Tensor::<3>::from_data(TensorData::new(history.clone(), [1, l, d]), &device);
        // One forward gives both the weights and the greedy action (the last row's Q-values).
        let (q, layers) = net.forward_with_attention(x);
        let means = dtqn_model::attention::head_mean(&layers);
        let last = means.last().context("DTQN returns attention weights")?.clone();
        // [1, L, L], head-averaged → the row of the newest position.
        let row: Vec<f32> = last
            .slice([0..1, l - 1..l, 0..l])
            .into_data()
            .try_to_vec::<f32>()
            .expect("f32 weights");
        weights.push(row.into_iter().map(f64::from).collect::<Vec<_>>());
        let a = q.dims()[2];
        let q: Vec<f32> =
            q.slice([0..1, l - 1..l]).reshape([a]).into_data().try_to_vec().expect("f32 Q");
        let step = env.step(argmax(&q))?;
        if step.done() {
            break;
        }
        obs = step.observation;
    }
    let bars = AttentionBars {
        title: title.into(),
        weights: weights.clone(),
        threshold: 0.2,
        thumbnails: thumbs,
    };
    write_attention_bars(&bars, stem)?;
    let mut f = crate::fs::create(dtqn_analysis::stem::file(stem, "csv"))?;
    writeln!(f, "step,position,weight")?;
    for (t, row) in weights.iter().enumerate() {
        for (j, w) in row.iter().enumerate() {
            writeln!(f, "{t},{j},{w}")?;
        }
    }
    Ok(())
}

fn cosine_matrix(table: &[f32], k: usize, d: usize) -> Vec<f64> {
    let rows: Vec<&[f32]> = table.chunks(d).take(k).collect();
    let norm = |r: &[f32]| r.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>().sqrt();
    let mut out = vec![0.0; k * k];
    for i in 0..k {
        for j in 0..k {
            let dot: f64 =
                rows[i].iter().zip(rows[j]).map(|(&a, &b)| f64::from(a) * f64::from(b)).sum();
            let n = norm(rows[i]) * norm(rows[j]);
            out[i * k + j] = if n > 0.0 { dot / n } else { 0.0 };
        }
    }
    out
}

/// Cosine similarity between the learned positional encodings of the runs' trained DTQN agents,
/// beside the sinusoidal table's. Writes `stem.png`, `.svg` and `stem.csv`.
pub fn position_figure(runs: &[PlannedRun], stem: &Path) -> anyhow::Result<()> {
    let device = Device::flex();
    let mut maps = Vec::new();
    let mut kd = None;
    for run in runs {
        let (net, cfg) = load_dtqn(&run.dir, &device)?;
        let table = net
            .position
            .table()
            .with_context(|| format!("{}: this DTQN has no positional table", run.dir.display()))?;
        let [k, d] = table.dims();
        kd = Some((k, d));
        let v = table.into_data().try_to_vec::<f32>().expect("f32 table");
        maps.push(Heatmap {
            title: format!("{} (learned), cosine similarity", cfg.env.name),
            values: cosine_matrix(&v, k, d),
            n: k,
        });
    }
    let (k, d) = kd.context("no runs for the positional-encoding figure")?;
    maps.push(Heatmap {
        title: "sinusoidal, cosine similarity".into(),
        values: cosine_matrix(&sinusoidal_table(k, d), k, d),
        n: k,
    });
    write_heatmaps(&maps, (-1.0, 1.0), stem)?;
    let mut f = crate::fs::create(dtqn_analysis::stem::file(stem, "csv"))?;
    writeln!(f, "panel,i,j,cosine")?;
    for m in &maps {
        for i in 0..m.n {
            for j in 0..m.n {
                writeln!(f, "{},{i},{j},{}", m.title, m.values[i * m.n + j])?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn cosine_of_identical_rows_is_one_and_of_orthogonal_rows_zero() {
        let m = super::cosine_matrix(&[1.0, 0.0, 2.0, 0.0, 0.0, 3.0], 3, 2);
        assert_eq!(m, vec![1.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    }
}
