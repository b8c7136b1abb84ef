//! `dtqn plot`: any run directories, and optionally the reference implementation's own
//! `results.csv` files, aggregated over seeds into one figure and a table of curve milestones.

use crate::config::RunConfig;
use crate::networks::{ModelKind, NETWORKS, by_label};
use anyhow::{Context, bail};
use dtqn_analysis::plot::{self, LineFigure, Panel, Series, XAxis};
use dtqn_analysis::table::write_aggregated_csv;
use dtqn_analysis::{EvalRecord, Metric, Milestones, aggregate, mean_stderr, milestones};
use dtqn_model::gate::GateKind;
use dtqn_model::position::PositionKind;
use dtqn_model::transformer::LayerOrder;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The series label of a run: its network, with the DTQN variant when it is not the default.
fn label_of(cfg: &RunConfig) -> String {
    let n = &cfg.network;
    let label = cfg.model.entry().label.to_string();
    if cfg.model != ModelKind::Dtqn {
        return label;
    }
    let mut v = Vec::new();
    if n.gate == GateKind::Gru {
        v.push("gate");
    }
    if n.layer_order == LayerOrder::IdentityMap {
        v.push("identity");
    }
    match n.position {
        PositionKind::Sinusoidal => v.push("sin"),
        PositionKind::None => v.push("no pos"),
        PositionKind::Learned => {}
    }
    if !cfg.train.intermediate_q {
        v.push("last only");
    }
    if v.is_empty() { label } else { format!("DTQN ({})", v.join(", ")) }
}

/// Runs of one domain and label that differ in more than their seed (another lr, depth, …) are
/// not one series: each such label gets the settings that set its runs apart, as
/// `DTQN [lr = 0.0001]` beside `DTQN [lr = 0.0003]`. A setting sets a run apart when some other
/// run of its group lacks it, so with three or more variants the common base is labelled with
/// its own values of every setting the others change, never with nothing; a run that leaves at
/// its default what the others set (a line its config does not write) is labelled
/// `[KEY = default]`. Every such setting is named, however many, so two runs of other settings
/// never share a label (a label is a series: once only the first three were named, and runs
/// that differed further down their config were drawn as one curve).
fn distinguish_settings(runs: &mut [(String, RunConfig, Vec<EvalRecord>)]) {
    let settings = |c: &RunConfig| RunConfig { seed: 0, ..c.clone() }.to_toml();
    let keys: Vec<(String, String)> =
        runs.iter().map(|(l, c, _)| (format!("{}\0{l}", c.env.name), settings(c))).collect();
    for (i, (label, _, _)) in runs.iter_mut().enumerate() {
        let (group, mine) = &keys[i];
        let others: Vec<&str> =
            keys.iter().filter(|(g, t)| g == group && t != mine).map(|(_, t)| t.as_str()).collect();
        if others.is_empty() {
            continue;
        }
        let mut own: Vec<String> = mine
            .lines()
            .filter(|l| others.iter().any(|t| !t.lines().any(|x| x == *l)))
            .map(str::to_string)
            .collect();
        if own.is_empty() {
            // Every line of mine is in every other run: they add settings that mine leaves at
            // their defaults (an option written only when set, as `repeat = 0.5`).
            let key = |l: &str| l.split(" = ").next().unwrap_or(l).to_string();
            let mut added: Vec<String> = others
                .iter()
                .flat_map(|t| t.lines().filter(|l| !mine.lines().any(|x| x == *l)).map(key))
                .collect();
            added.sort();
            added.dedup();
            own = added.into_iter().map(|k| format!("{k} = default")).collect();
        }
        label.push_str(&format!(" [{}]", own.join("; ")));
    }
}

/// The step cap of an evaluation episode in the run `cfg` describes.
fn eval_cap(cfg: &RunConfig) -> f64 {
    match cfg.env.time_limit {
        Some(t) if t > 0 => t as f64,
        _ => cfg.eval.max_steps_without_limit.unwrap_or(100 * cfg.train.context_len as u64) as f64,
    }
}

/// One curve: its label and one log per seed, with the evaluation cap its episodes ran under.
struct Side {
    label: String,
    logs: Vec<Vec<EvalRecord>>,
    /// The seed of each log (a reference log's place in the `--reference` list).
    seeds: Vec<u64>,
    cap: f64,
    /// The running mean's window (`eval.running_mean_window`; the reference's 10 for its logs).
    window: usize,
}

/// A panel's title: the domain's, with the options of this project that the paper did not use
/// and some of `configs` do (tail windows, action repeat) in brackets, so that a figure shows
/// where its settings go beyond the paper's. `reproduce`'s figures and `dtqn plot` both title
/// their panels here.
pub(crate) fn panel_title<'a>(
    domain: &str,
    configs: impl IntoIterator<Item = &'a RunConfig>,
) -> String {
    let (mut tail_windows, mut repeat) = (false, 0.0f64);
    for c in configs {
        tail_windows |= c.train.tail_windows;
        repeat = repeat.max(c.exploration.repeat);
    }
    let mut notes = Vec::new();
    if tail_windows {
        notes.push("tail windows".to_string());
    }
    if repeat > 0.0 {
        notes.push(format!("action repeat {repeat}"));
    }
    let title = dtqn_envs::registry::title(domain);
    if notes.is_empty() { title } else { format!("{title} ({})", notes.join(", ")) }
}

/// Draws `dirs` (grouped by domain into panels and by network into series) and `references`
/// (reference `results.csv` files, one series beside the runs of their single domain) as
/// `STEM.{png,svg,csv}`, and writes `STEM.md`, a table of each series' milestones per seed.
/// With `per_seed` every run is a series of its own (`DTQN (seed 3)`), to see the seeds that a
/// mean hides.
pub fn plot_runs(
    dirs: &[PathBuf],
    references: &[PathBuf],
    stem: &Path,
    raw: bool,
    per_seed: bool,
) -> anyhow::Result<()> {
    if dirs.is_empty() && references.is_empty() {
        bail!("nothing to plot: name run directories and/or --reference files");
    }
    let mut runs = Vec::new();
    for dir in dirs {
        let path = dir.join(crate::trainer::files::CONFIG);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("{}: not a run directory (no config.toml)", dir.display()))?;
        let cfg = RunConfig::from_toml(&text, &path.display().to_string())?;
        let results = dir.join(crate::trainer::files::RESULTS);
        let log: Vec<EvalRecord> = dtqn_analysis::read_eval_log(&results, false)?;
        runs.push((label_of(&cfg), cfg, log));
    }
    distinguish_settings(&mut runs);
    let mut titles: BTreeMap<String, String> = BTreeMap::new();
    for (_, cfg, _) in &runs {
        let domain = &cfg.env.name;
        if !titles.contains_key(domain) {
            let of = runs.iter().map(|r| &r.1).filter(|c| &c.env.name == domain);
            titles.insert(domain.clone(), panel_title(domain, of));
        }
    }
    let mut groups: BTreeMap<String, BTreeMap<String, Side>> = BTreeMap::new();
    for (mut label, cfg, log) in runs {
        if per_seed {
            label.push_str(&format!(" (seed {})", cfg.seed));
        }
        if !references.is_empty() {
            label.push_str(" (dtqn-rs)");
        }
        let side =
            groups.entry(cfg.env.name.clone()).or_default().entry(label.clone()).or_insert_with(
                || Side {
                    label,
                    logs: Vec::new(),
                    seeds: Vec::new(),
                    cap: eval_cap(&cfg),
                    window: cfg.eval.running_mean_window,
                },
            );
        side.logs.push(log);
        side.seeds.push(cfg.seed);
    }
    if !references.is_empty() {
        let logs = references
            .iter()
            .map(|p| {
                dtqn_analysis::read_eval_log(p, true).map_err(|e| match e {
                    dtqn_analysis::SchemaError::Csv { .. } => anyhow::anyhow!(
                        "{}: not a reference results.csv (Step,Success Rate,…): {e}",
                        p.display()
                    ),
                    other => other.into(),
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        if groups.len() > 1 {
            bail!("--reference files go beside the runs of one domain; these runs cover several");
        }
        let (domain, cap) = match groups.iter().next() {
            Some((d, series)) => (d.clone(), series.values().next().map_or(5000.0, |s| s.cap)),
            None => ("reference".to_string(), 5000.0),
        };
        let label = "DTQN (reference, PyTorch)".to_string();
        let seeds = (1..=logs.len() as u64).collect();
        // The reference's window is the default one (its `results.csv` means over 10).
        let window = crate::config::EvalConfig::default().running_mean_window;
        let side = Side { label: label.clone(), logs, seeds, cap, window };
        groups.entry(domain).or_default().insert(label, side);
    }

    let metric = if raw { Metric::Success } else { Metric::MeanSuccess };
    // A network's own colour (the reference's curve in DRQN's orange, beside ours in DTQN's
    // blue); DTQN variants and anything else take the catalogue's colours in turn.
    let palette: Vec<_> = NETWORKS.iter().map(|e| e.color).collect();
    let color_of = |label: &str, i: usize| {
        if label.contains("reference") {
            return ModelKind::Drqn.entry().color;
        }
        let plain = label.strip_suffix(" (dtqn-rs)").unwrap_or(label);
        by_label(plain).map_or(palette[i % palette.len()], |e| e.color)
    };
    let mut table = String::from(
        "| domain | series | seed | evaluations | last step | running mean (full window) ≥ 0.25 at | \
         ≥ 0.5 at | \
         evaluations at the cap | final running mean |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let panels: Vec<Panel> = groups
        .into_iter()
        .map(|(domain, series)| {
            for side in series.values() {
                milestone_rows(&mut table, &domain, side);
            }
            Panel {
                // A domain of `runs` has its title (with the options it used); reference
                // files plotted without runs sit under the bare "reference" panel.
                title: titles
                    .get(&domain)
                    .cloned()
                    .unwrap_or_else(|| dtqn_envs::registry::title(&domain)),
                series: series
                    .into_values()
                    .enumerate()
                    .map(|(i, side)| Series {
                        color: color_of(&side.label, i),
                        points: aggregate(&side.logs, metric),
                        label: side.label,
                    })
                    .collect(),
                x: XAxis::Steps,
            }
        })
        .collect();
    let fig = LineFigure { panels, y_label: metric.label().into(), y_range: (0.0, 1.0) };
    if let Some(parent) = stem.parent().filter(|p| !p.as_os_str().is_empty()) {
        crate::fs::create_dir_all(parent)?;
    }
    plot::write_line_figure(&fig, stem)?;
    write_aggregated_csv(&fig, &dtqn_analysis::stem::file(stem, "csv"))?;
    crate::fs::write(dtqn_analysis::stem::file(stem, "md"), &table)?;
    print!("{table}");
    for f in dtqn_analysis::stem::files(stem, &["png", "svg", "csv", "md"]) {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Appends one row per seed of `side` and a row of their means to a Markdown table.
fn milestone_rows(table: &mut String, domain: &str, side: &Side) {
    let ms: Vec<Milestones> =
        side.logs.iter().map(|l| milestones(l, side.cap, side.window)).collect();
    let step = |s: Option<u64>| s.map_or("never".to_string(), |s| s.to_string());
    for (m, seed) in ms.iter().zip(&side.seeds) {
        let _ = writeln!(
            table,
            "| {domain} | {} | {seed} | {} | {} | {} | {} | {:.2} | {:.2} |",
            side.label,
            m.evaluations,
            m.last_step,
            step(m.first_mean_025),
            step(m.first_mean_05),
            m.capped_fraction,
            m.final_mean
        );
    }
    let (capped, _) = mean_stderr(&ms.iter().map(|m| m.capped_fraction).collect::<Vec<_>>());
    let (fin, se) = mean_stderr(&ms.iter().map(|m| m.final_mean).collect::<Vec<_>>());
    let reached = |f: fn(&Milestones) -> Option<u64>| {
        format!("{} of {}", ms.iter().filter(|m| f(m).is_some()).count(), ms.len())
    };
    let _ = writeln!(
        table,
        "| {domain} | {} | mean | | | {} reached | {} reached | {capped:.2} | {fin:.2} ± {se:.2} |",
        side.label,
        reached(|m| m.first_mean_025),
        reached(|m| m.first_mean_05),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::catalogue::DTQN;
    use crate::scale::Scale;

    #[test]
    fn a_panel_title_names_the_options_the_paper_did_not_use() {
        let config = |domain| Scale::Laptop.config(domain, DTQN, 1).unwrap();
        let (heavenhell, hallway) = (config("heavenhell"), config("hallway"));
        assert_eq!(
            panel_title("heavenhell", [&hallway, &heavenhell]),
            "Heaven hell (tail windows, action repeat 0.5)"
        );
        assert_eq!(panel_title("hallway", [&hallway]), "Hallway");
        // `dtqn plot` titles its panels so too: the aggregated CSV's `panel` column.
        let dir = tempfile::tempdir().unwrap();
        let mut dirs = Vec::new();
        for (name, cfg) in [("hh", &heavenhell), ("hw", &hallway)] {
            let run = dir.path().join(name);
            std::fs::create_dir_all(&run).unwrap();
            std::fs::write(run.join(crate::trainer::files::CONFIG), cfg.to_toml()).unwrap();
            std::fs::write(
                run.join(crate::trainer::files::RESULTS),
                "step,success_rate,return,episode_length,hours,mean_success_rate,mean_return,\
                 mean_episode_length\n0,0.0,0.0,200.0,0.01,0.0,0.0,200.0\n",
            )
            .unwrap();
            dirs.push(run);
        }
        let stem = dir.path().join("curves");
        plot_runs(&dirs, &[], &stem, false, false).unwrap();
        let rows: Vec<dtqn_analysis::table::AggRow> =
            dtqn_analysis::read_csv(&dir.path().join("curves.csv")).unwrap();
        let mut panels: Vec<&str> = rows.iter().map(|r| r.panel.as_str()).collect();
        panels.dedup();
        assert_eq!(panels, ["Hallway", "Heaven hell (tail windows, action repeat 0.5)"]);
    }

    #[test]
    fn runs_of_one_label_with_other_settings_are_told_apart() {
        let base = crate::config::paper_config("hallway").unwrap();
        let with = |seed, lr| {
            let mut c = RunConfig { seed, ..base.clone() };
            c.train.lr = lr;
            (label_of(&c), c, Vec::new())
        };
        let mut drqn = with(1, 3e-4);
        drqn.1.model = ModelKind::Drqn;
        drqn.0 = label_of(&drqn.1);
        let mut runs = vec![with(1, 3e-4), with(2, 3e-4), with(1, 1e-4), drqn];
        distinguish_settings(&mut runs);
        let labels: Vec<&str> = runs.iter().map(|r| r.0.as_str()).collect();
        assert_eq!(
            labels,
            ["DTQN [lr = 0.0003]", "DTQN [lr = 0.0003]", "DTQN [lr = 0.0001]", "DRQN"]
        );
        // Three variants of one base: the base is named by its values of what the others
        // change (once it was named by nothing, `DTQN []`, as each of its settings was in one
        // of the other two).
        let mut bigger = with(1, 3e-4);
        bigger.1.train.buffer_capacity = 2 * base.train.buffer_capacity;
        let mut three = vec![with(1, 3e-4), with(1, 1e-4), bigger];
        distinguish_settings(&mut three);
        let (b, b2) = (base.train.buffer_capacity, 2 * base.train.buffer_capacity);
        let labels: Vec<&str> = three.iter().map(|r| r.0.as_str()).collect();
        assert_eq!(
            labels,
            [
                format!("DTQN [buffer_capacity = {b}; lr = 0.0003]"),
                format!("DTQN [buffer_capacity = {b}; lr = 0.0001]"),
                format!("DTQN [buffer_capacity = {b2}; lr = 0.0003]"),
            ]
        );
        // An option written only when set (`exploration.repeat`): the run without it is named
        // by its default, not by nothing (once `DTQN []`).
        let mut repeat = with(1, 3e-4);
        repeat.1.exploration.repeat = 0.5;
        let mut pair = vec![with(1, 3e-4), repeat];
        distinguish_settings(&mut pair);
        let labels: Vec<&str> = pair.iter().map(|r| r.0.as_str()).collect();
        assert_eq!(labels, ["DTQN [repeat = default]", "DTQN [repeat = 0.5]"]);
        // Runs that share their first three differences and differ in a fourth stay apart.
        let far = |episodes| {
            let mut c = with(1, 1e-4);
            c.1.train.batch_size = 16;
            c.1.train.gamma = 0.9;
            c.1.eval.episodes = episodes;
            c
        };
        let mut four = vec![with(1, 3e-4), far(5), far(20)];
        distinguish_settings(&mut four);
        assert_ne!(four[1].0, four[2].0, "{:?}", four.iter().map(|r| &r.0).collect::<Vec<_>>());
        // Seeds alone set nothing apart.
        let mut same = vec![with(1, 3e-4), with(2, 3e-4)];
        distinguish_settings(&mut same);
        assert!(
            same.iter().all(|r| r.0 == "DTQN"),
            "{:?}",
            same.iter().map(|r| &r.0).collect::<Vec<_>>()
        );
    }
}
