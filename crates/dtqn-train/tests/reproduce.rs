//! `dtqn reproduce`: plans for every id, a small figure end to end (runs, skip on re-run,
//! aggregated CSV, images, table), runs made with other settings refused, Slurm emission.

use dtqn_train::config::RunConfig;
use dtqn_train::device::DeviceChoice;
use dtqn_train::reproduce::{IDS, Scale, figure, plan};
use std::path::Path;
use std::process::Command;

fn dtqn(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_dtqn")).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_id_has_a_plan_at_every_scale() {
    let out = Path::new("/nonexistent");
    let expect_runs = [
        ("fig2", 8 * 4 * 5),
        ("fig3", 0),
        ("fig4", 1),
        ("fig5", 3 * 5 * 5),
        ("fig6", 4 * 4 * 5),
        ("fig7", 4 * 3 * 5),
        ("fig8", 4 * 2 * 5),
        ("fig9", 3 * 5),
        ("fig10", 1),
        ("fig11", 1),
        ("fig12", 3),
        ("table1", 3 * 7 * 5),
        ("table2", 0),
        ("table3", 3 * 5),
    ];
    assert_eq!(expect_runs.len(), IDS.len() - 1, "every id but `all` is listed");
    for (id, n) in expect_runs {
        let spec = figure(id).unwrap();
        let runs = plan(&spec, Scale::Paper, 5, DeviceChoice::Flex, out).unwrap();
        assert_eq!(runs.len(), n, "{id}");
        for r in &runs {
            assert_eq!(r.config.steps, 2_000_000, "{id}: the paper's length");
            assert_eq!(r.config.train.prefill_steps, 50_000);
        }
        for scale in [Scale::Smoke, Scale::Laptop] {
            plan(&spec, scale, 2, DeviceChoice::Flex, out).unwrap();
        }
    }
    // The paper's d_model per domain, and the ablation variants really differ.
    let runs = plan(&figure("fig6").unwrap(), Scale::Paper, 1, DeviceChoice::Flex, out).unwrap();
    let d = |dom: &str| runs.iter().find(|r| r.domain == dom).unwrap().config.network.d_model;
    assert_eq!((d("gv-memory-7x7"), d("hallway")), (128, 64));
    let cfgs: std::collections::HashSet<String> =
        runs.iter().filter(|r| r.domain == "hallway").map(|r| r.config.to_toml()).collect();
    assert_eq!(cfgs.len(), 4);
    assert!(figure("fig99").is_err());
}

#[test]
fn dry_run_prints_a_plan_and_an_estimate_for_every_id() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, out, err) = dtqn(&[
        "reproduce",
        "all",
        "--dry-run",
        "--scale",
        "laptop",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for id in IDS.iter().filter(|i| **i != "all") {
        assert!(
            out.lines().any(|l| l.starts_with(&format!("{id} ")))
                || out.contains(&format!("{id}: no runs")),
            "{id}: {out}"
        );
    }
    // Every planned run carries its estimate, once: a run that several ids share says so.
    let runs: Vec<&str> = out.lines().filter(|l| l.contains(" seed=")).collect();
    assert!(runs.len() > 100, "{out}");
    let estimated = |l: &&str| l.contains(" estimate=") && l.ends_with("min");
    assert!(runs.iter().all(|l| estimated(l) || l.ends_with(" (planned above)")), "{out}");
    assert!(runs.iter().filter(|l| estimated(l)).count() > 50, "{out}");
    let total = out.lines().last().unwrap();
    assert!(total.starts_with("total: ") && total.contains("estimated"), "{total}");
    // The evaluations are bounded apart, in minutes.
    assert!(total.contains("the evaluations add at most ") && total.contains(" min of one core"));
    assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none(), "a dry run writes nothing");
}

/// At the laptop scale every panel's series share every setting but the network (DQN's window
/// of one step aside), and each domain has its own row of `scale::LAPTOP` (DTQN's depth too).
#[test]
fn laptop_series_of_a_panel_differ_only_in_the_network() {
    let out = Path::new("/nonexistent");
    for id in ["fig2", "fig5", "fig6", "fig7", "fig8", "table1"] {
        let runs = plan(&figure(id).unwrap(), Scale::Laptop, 2, DeviceChoice::Flex, out).unwrap();
        for r in &runs {
            let row = dtqn_train::scale::laptop_domain(r.domain).unwrap();
            assert_eq!(r.config.steps, row.steps, "{id} {}", r.domain);
            assert_eq!(r.config.train.target_update_period, row.target_update_period);
            assert_eq!(r.config.train.lr, row.lr);
            let dtqn = r.config.model == dtqn_train::networks::ModelKind::Dtqn;
            let layers = if dtqn { row.dtqn_layers } else { 1 };
            assert_eq!(r.config.network.n_layers, layers, "{id} {}", r.series.key());
            let first = runs.iter().find(|o| o.domain == r.domain && o.seed == r.seed).unwrap();
            let (mut a, mut b) = (r.config.clone(), first.config.clone());
            for c in [&mut a, &mut b] {
                c.model = Default::default();
                c.network = Default::default();
                c.train.intermediate_q = true;
                c.train.context_len = row.context_len;
            }
            assert_eq!(a, b, "{id} {} {}", r.domain, r.series.key());
        }
    }
}

/// The laptop results committed under docs/results/laptop are what `reproduce --scale laptop`
/// plans today: every run of seeds 1-3 of the figures drawn there is there, finished, with the
/// planned configuration. A laptop row changed in `scale.rs` without its panels re-run (and
/// their old runs moved aside) fails here, before the figures and the README say the wrong thing.
#[test]
fn the_committed_laptop_runs_are_todays_laptop_plan() {
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/results/laptop");
    let mut checked = std::collections::HashSet::new();
    for id in ["fig2", "fig5", "fig6", "fig7", "fig8", "table1"] {
        let runs = plan(&figure(id).unwrap(), Scale::Laptop, 3, DeviceChoice::Flex, &out).unwrap();
        for r in &runs {
            let path = r.dir.join("config.toml");
            let text = std::fs::read_to_string(&path)
                .unwrap_or_else(|e| panic!("{id}: {}: {e}", path.display()));
            let stored = RunConfig::from_toml(&text, &path.display().to_string()).unwrap();
            assert!(stored == r.config, "{id}: {} was run with other settings", r.dir.display());
            let finished = r.dir.join("finished.json");
            assert!(finished.exists(), "{id}: {} is not finished", r.dir.display());
            checked.insert(r.dir.clone());
        }
    }
    // fig2's 96; table1's six variants on three domains (54) and fig5's ADRQN and DARQN on three
    // (18), their DTQN, DRQN and DQN being fig2's; fig6-fig8's HeavenHell variants (18).
    assert_eq!(checked.len(), 96 + 54 + 18 + 18);
}

#[test]
fn domain_and_series_filters_keep_only_those_runs() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    // `reproduce ARGS --dry-run --out D`: success, and the plan's run lines.
    let dry = |args: &str| {
        let mut all: Vec<&str> = args.split_whitespace().collect();
        all.extend(["--dry-run", "--out", d]);
        let (ok, out, err) = dtqn(&all);
        (
            ok,
            out.lines().filter(|l| l.starts_with("fig2 ")).map(String::from).collect::<Vec<_>>(),
            err,
        )
    };
    let (ok, runs, err) = dry("reproduce fig2 --scale laptop --domain gv_memory.5x5.yaml");
    assert!(ok, "{err}");
    assert_eq!(runs.len(), 4 * 3, "{runs:?}");
    assert!(runs.iter().all(|l| l.starts_with("fig2 gv-memory-5x5 ")), "{runs:?}");
    let (ok, _, err) = dry("reproduce table1 --domain car-flag");
    assert!(!ok && err.contains("not a panel of table1"), "{err}");
    // And a series filter: DTQN's five seeds on one panel, in the tree fig2 reads.
    let (ok, runs, err) =
        dry("reproduce fig2 --scale laptop --domain hallway --series dtqn --seeds 5");
    assert!(ok, "{err}");
    assert_eq!(runs.len(), 5, "{runs:?}");
    assert!(runs.iter().all(|l| l.starts_with("fig2 hallway dtqn dtqn seed=")), "{runs:?}");
    let (ok, _, err) = dry("reproduce fig2 --series dtqn-gate");
    assert!(!ok && err.contains("not a series of fig2"), "{err}");
}

#[test]
fn a_figure_end_to_end_then_a_rerun_skips_finished_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    // fig9: Gridverse memory 5x5, DTQN/DRQN/DQN, 2 seeds, against steps and wall-clock time.
    let (ok, stdout, err) =
        dtqn(&["reproduce", "fig9", "--scale", "smoke", "--jobs", "2", "--out", out]);
    assert!(ok, "{err}");
    assert!(err.contains("6 runs: 0 already finished, 6 to run"), "{err}");
    // It ends with the runs' wall time and summed time, to lay beside the dry run's estimate.
    assert!(err.contains("6 runs took ") && err.contains(" h (2 at a time), "), "{err}");
    for ext in ["png", "svg", "csv"] {
        let f = dir.path().join(format!("fig9/fig9.{ext}"));
        assert!(
            f.exists() && std::fs::metadata(&f).unwrap().len() > 100,
            "{}: {stdout}",
            f.display()
        );
    }
    let rows: Vec<dtqn_analysis::table::AggRow> =
        dtqn_analysis::read_csv(&dir.path().join("fig9/fig9.csv")).unwrap();
    let series: std::collections::BTreeSet<&str> = rows.iter().map(|r| r.series.as_str()).collect();
    assert_eq!(series, ["DQN", "DRQN", "DTQN"].into_iter().collect());
    assert!(rows.iter().all(|r| r.panel == "Gridverse memory 5x5" && r.seeds == 2));
    assert!(
        rows.iter()
            .all(|r| r.stderr.is_finite() && r.stderr >= 0.0 && (0.0..=1.0).contains(&r.mean))
    );
    // Evaluations at 0, 250, …, 1250 for every network.
    assert_eq!(rows.iter().filter(|r| r.series == "DTQN").count(), 6);
    let svg = std::fs::read_to_string(dir.path().join("fig9/fig9.svg")).unwrap();
    assert!(svg.contains("wall-clock hours") && svg.contains("environment steps"), "both axes");
    assert!(
        svg.contains("DRQN") && svg.to_ascii_uppercase().contains("#1F77B4"),
        "labels and DTQN blue"
    );

    // The same runs give table3; a re-run skips every finished run.
    let (ok, stdout, err) = dtqn(&["reproduce", "table3", "--scale", "smoke", "--out", out]);
    assert!(ok, "{err}");
    assert!(err.contains("6 runs: 6 already finished, 0 to run"), "{err}");
    assert!(!err.contains("runs took"), "nothing ran: {err}");
    let md = std::fs::read_to_string(dir.path().join("table3/table3.md")).unwrap();
    assert!(md.contains("| DTQN |") && md.contains("extrapolated"), "{md}{stdout}");
    // An interrupted run (no finished marker) is resumed, not redone.
    let run = dir.path().join("runs/smoke/gv-memory-5x5/dqn/seed-1");
    std::fs::remove_file(run.join("finished.json")).unwrap();
    let (ok, _, err) = dtqn(&["reproduce", "fig9", "--plot-only", "--out", out]);
    assert!(ok, "{err}");
    let (ok, _, err) = dtqn(&["reproduce", "fig9", "--out", out]);
    assert!(ok, "{err}");
    assert!(err.contains("6 runs: 5 already finished, 1 to run"), "{err}");
    assert!(run.join("finished.json").exists());
    // Its log keeps the first attempt's lines and adds the second's.
    let log = std::fs::read_to_string(run.join("train.log")).unwrap();
    assert_eq!(log.matches("--- dtqn reproduce: started").count(), 2, "{log}");
    // One stopped before its first checkpoint cannot resume: it starts again, and its earlier
    // files are kept in an archive folder.
    let run = dir.path().join("runs/smoke/gv-memory-5x5/drqn/seed-2");
    std::fs::remove_file(run.join("finished.json")).unwrap();
    std::fs::remove_file(run.join("checkpoint.bin")).unwrap();
    let before = std::fs::read_to_string(run.join("results.csv")).unwrap();
    let (ok, _, err) = dtqn(&["reproduce", "fig9", "--out", out]);
    assert!(ok, "{err}");
    assert!(err.contains("drqn seed 2: stopped before its first checkpoint"), "{err}");
    assert!(run.join("finished.json").exists() && run.join("checkpoint.bin").exists());
    assert_eq!(std::fs::read_to_string(run.join("archive-1/results.csv")).unwrap(), before);

    // --export copies the small files and the figure, never a checkpoint; the copy redraws the
    // same figure with --plot-only.
    let export = dir.path().join("export");
    let (ok, stdout, err) = dtqn(&[
        "reproduce",
        "fig9",
        "--plot-only",
        "--out",
        out,
        "--export",
        export.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(stdout.contains("exported 33 files"), "{stdout}"); // 6 runs × 5 files + 3 figure files
    let copied = export.join("runs/smoke/gv-memory-5x5/dqn/seed-1");
    for f in ["config.toml", "results.csv", "losses.csv", "starts.json", "finished.json"] {
        assert!(copied.join(f).exists(), "{f}");
    }
    assert!(!copied.join("checkpoint.bin").exists() && run.join("checkpoint.bin").exists());
    let before = std::fs::read_to_string(export.join("fig9/fig9.csv")).unwrap();
    let (ok, _, err) =
        dtqn(&["reproduce", "fig9", "--plot-only", "--out", export.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(std::fs::read_to_string(export.join("fig9/fig9.csv")).unwrap(), before);

    // A figure drawn a piece at a time goes to a file named by the selection and leaves the
    // whole figure as it was.
    let whole = std::fs::read_to_string(dir.path().join("fig9/fig9.csv")).unwrap();
    let (ok, stdout, err) = dtqn(&[
        "reproduce",
        "fig9",
        "--plot-only",
        "--series",
        "DTQN",
        "--series",
        "dqn",
        "--seeds",
        "1",
        "--out",
        out,
    ]);
    assert!(ok, "{err}");
    assert!(stdout.contains("fig9/fig9.dqn+dtqn.1-seeds.png"), "{stdout}");
    assert_eq!(std::fs::read_to_string(dir.path().join("fig9/fig9.csv")).unwrap(), whole);
    let rows: Vec<dtqn_analysis::table::AggRow> =
        dtqn_analysis::read_csv(&dir.path().join("fig9/fig9.dqn+dtqn.1-seeds.csv")).unwrap();
    let series: std::collections::BTreeSet<&str> = rows.iter().map(|r| r.series.as_str()).collect();
    assert_eq!(series, ["DQN", "DTQN"].into_iter().collect());
    assert!(rows.iter().all(|r| r.seeds == 1), "seed 1 only");
    let (ok, _, err) = dtqn(&["reproduce", "fig9", "--plot-only", "--raw", "--out", out]);
    assert!(ok, "{err}");
    assert!(dir.path().join("fig9/fig9.raw.png").exists());
    assert_eq!(std::fs::read_to_string(dir.path().join("fig9/fig9.csv")).unwrap(), whole);

    // `dtqn plot` on the same directories.
    let dirs: Vec<String> = ["dtqn", "drqn"]
        .iter()
        .flat_map(|m| (1..=2).map(move |s| format!("{out}/runs/smoke/gv-memory-5x5/{m}/seed-{s}")))
        .collect();
    let stem = format!("{out}/plot/curves");
    let mut args = vec!["plot", "--out", stem.as_str()];
    args.extend(dirs.iter().map(String::as_str));
    let (ok, _, err) = dtqn(&args);
    assert!(ok, "{err}");
    let rows: Vec<dtqn_analysis::table::AggRow> =
        dtqn_analysis::read_csv(&dir.path().join("plot/curves.csv")).unwrap();
    assert!(rows.iter().all(|r| r.seeds == 2) && rows.iter().any(|r| r.series == "DRQN"));
    // The milestone table names each run's own seed, not its place in the list.
    let (ok, _, err) = dtqn(&["plot", "--out", stem.as_str(), dirs[1].as_str()]);
    assert!(ok, "{err}");
    let md = std::fs::read_to_string(dir.path().join("plot/curves.md")).unwrap();
    assert!(md.contains("| gv-memory-5x5 | DTQN | 2 |") && !md.contains("| DTQN | 1 |"), "{md}");
    // `--per-seed`: one curve per run, named by its seed, each of one log.
    let mut args = vec!["plot", "--per-seed", "--out", stem.as_str()];
    args.extend(dirs.iter().map(String::as_str));
    let (ok, _, err) = dtqn(&args);
    assert!(ok, "{err}");
    let rows: Vec<dtqn_analysis::table::AggRow> =
        dtqn_analysis::read_csv(&dir.path().join("plot/curves.csv")).unwrap();
    let mut series: Vec<&str> = rows.iter().map(|r| r.series.as_str()).collect();
    series.dedup();
    assert_eq!(series, ["DRQN (seed 1)", "DRQN (seed 2)", "DTQN (seed 1)", "DTQN (seed 2)"]);
    assert!(rows.iter().all(|r| r.seeds == 1));
    // A stem with a dot is kept whole; an extension the plot writes, typed at the end, is not
    // doubled.
    for (typed, stem) in
        [("plot/repeat-0.5-curves", "plot/repeat-0.5-curves"), ("plot/c.png", "plot/c")]
    {
        let typed = format!("{out}/{typed}");
        let (ok, _, err) = dtqn(&["plot", "--out", typed.as_str(), dirs[0].as_str()]);
        assert!(ok, "{err}");
        for e in ["png", "svg", "csv", "md"] {
            let file = dir.path().join(format!("{stem}.{e}"));
            assert!(file.is_file(), "{} not written for --out {typed}", file.display());
        }
    }
    assert!(!dir.path().join("plot/repeat-0.png").exists());

    // The reference's own results.csv beside our DTQN runs: one more series, and a table.
    let reference = dir.path().join("ref_results.csv");
    // Twelve evaluations whose running mean (the reference's, over up to 10) starts with a
    // lucky 0.6 from one evaluation, then sits at 0.1-0.2 and rises to 0.3 and 0.5 at the last
    // two: over full windows it crosses 0.25 at the eleventh and 0.5 at the twelfth.
    let means = [0.6, 0.3, 0.2, 0.15, 0.12, 0.1, 0.1, 0.1, 0.1, 0.2, 0.3, 0.5];
    let mut text = String::from(
        "Step,Success Rate,Return,Episode Length,Hours,Mean Success Rate,Mean Return,Mean Episode Length\n",
    );
    for (i, m) in means.iter().enumerate() {
        let len = if i == 0 { 500.0 } else { 40.0 };
        text.push_str(&format!("{},{m},0.0,{len},0.01,{m},0.0,{len}\n", 1 + 250 * i));
    }
    std::fs::write(&reference, text).unwrap();
    let stem = format!("{out}/plot/cmp");
    let mut args = vec!["plot", "--out", stem.as_str(), "--reference", reference.to_str().unwrap()];
    args.extend(dirs.iter().take(2).map(String::as_str));
    let (ok, stdout, err) = dtqn(&args);
    assert!(ok, "{err}");
    let rows: Vec<dtqn_analysis::table::AggRow> =
        dtqn_analysis::read_csv(&dir.path().join("plot/cmp.csv")).unwrap();
    let series: std::collections::BTreeSet<&str> = rows.iter().map(|r| r.series.as_str()).collect();
    assert_eq!(series, ["DTQN (dtqn-rs)", "DTQN (reference, PyTorch)"].into_iter().collect());
    assert_eq!(rows.iter().filter(|r| r.series.contains("reference")).count(), 12);
    let md = std::fs::read_to_string(dir.path().join("plot/cmp.md")).unwrap();
    // Over full windows of 10 the reference crosses 0.25 at step 2,501 and 0.5 at 2,751 (not
    // at step 1, where one evaluation makes the logged mean 0.6); one of its twelve evaluations
    // is at the 500-step cap.
    assert!(
        md.contains("| DTQN (reference, PyTorch) | 1 | 12 | 2751 | 2501 | 2751 | 0.08 | 0.50 |"),
        "{md}"
    );
    assert!(stdout.contains("| DTQN (dtqn-rs) | mean |"), "{stdout}");
    // Our own results.csv is not a reference file.
    let ours = format!("{}/results.csv", dirs[0]);
    let (ok, _, err) = dtqn(&["plot", "--out", stem.as_str(), "--reference", ours.as_str()]);
    assert!(!ok && err.contains("not a reference results.csv"), "{err}");
}

/// Hand-written results of a smoke-scale run: twelve evaluations, the first two at 0 success,
/// then ten at `success` (a table's figure is the mean of the last ten).
fn write_smoke_results(out: &Path, domain: &str, series: &str, seed: u64, success: f64) {
    let run = out.join(format!("runs/smoke/{domain}/{series}/seed-{seed}"));
    std::fs::create_dir_all(&run).unwrap();
    let mut csv = String::from(
        "step,success_rate,return,episode_length,hours,mean_success_rate,mean_return,mean_episode_length\n",
    );
    for i in 0..12 {
        let s = if i < 2 { 0.0 } else { success };
        csv.push_str(&format!("{},{s},{s},10.0,0.01,{s},{s},10.0\n", i * 100));
    }
    std::fs::write(run.join("results.csv"), csv).unwrap();
}

/// `reproduce table1 --plot-only` at the smoke scale, seeds 1–2, of DTQN and its last-only
/// variant on `domains`, with `out` as its tree.
fn smoke_last_only_table1(out: &str, domains: &[&str]) -> (bool, String, String) {
    let mut args = vec!["reproduce", "table1", "--scale", "smoke", "--seeds", "2", "--plot-only"];
    for d in domains {
        args.extend(["--domain", d]);
    }
    args.extend(["--series", "dtqn", "--series", "dtqn-last-only", "--out", out]);
    dtqn(&args)
}

#[test]
fn a_table1_cell_not_run_says_so_and_a_cell_run_in_part_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for (domain, series, seed, success) in [
        ("memory-cards", "dtqn", 1, 1.0),
        ("memory-cards", "dtqn", 2, 0.5),
        ("hallway", "dtqn", 1, 0.8),
        ("hallway", "dtqn", 2, 0.6),
        ("memory-cards", "dtqn-last-only", 1, 0.0),
        ("memory-cards", "dtqn-last-only", 2, 0.2),
    ] {
        write_smoke_results(dir.path(), domain, series, seed, success);
    }
    let domains = ["memory-cards", "hallway"];
    let (ok, _, err) = smoke_last_only_table1(out, &domains);
    assert!(ok, "{err}");
    let md = std::fs::read_to_string(
        dir.path().join("table1/table1.hallway+memory-cards.dtqn+dtqn-last-only.md"),
    )
    .unwrap();
    assert!(md.contains("| DTQN (ours) | 75.0 ± 25.0 | 70.0 ± 10.0 | 72.50 |"), "{md}");
    // Hallway's last-only cell has no runs: it says so, and the row has no average.
    assert!(md.contains("|  | None | 10.0 ± 10.0 | not run | — |"), "{md}");
    // One seed of a cell is not "not run" but a run missing.
    write_smoke_results(dir.path(), "hallway", "dtqn-last-only", 1, 0.4);
    let (ok, _, err) = smoke_last_only_table1(out, &domains);
    assert!(!ok && err.contains("no results"), "{err}");
}

#[test]
fn a_table1_of_the_variants_run_so_far_has_their_rows_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    for (series, seed, success) in
        [("dtqn", 1, 1.0), ("dtqn", 2, 0.5), ("dtqn-last-only", 1, 0.0), ("dtqn-last-only", 2, 0.2)]
    {
        write_smoke_results(dir.path(), "memory-cards", series, seed, success);
    }
    let (ok, _, err) = smoke_last_only_table1(out, &["memory-cards"]);
    assert!(ok, "{err}");
    let md = std::fs::read_to_string(
        dir.path().join("table1/table1.memory-cards.dtqn+dtqn-last-only.md"),
    )
    .unwrap();
    assert!(
        md.contains("| Intermediate Q-value prediction | DTQN (ours) | 75.0 ± 25.0 | 75.00 |"),
        "{md}"
    );
    assert!(md.contains("|  | None | 10.0 ± 10.0 | 10.00 |"), "{md}");
    // No row for a variant that was not asked for, and no section without one.
    assert!(!md.contains("Gate") && !md.contains("Positional") && !md.contains("NaN"), "{md}");
}

/// Writes a finished run with `config` into `dir` (results from [`write_smoke_results`]).
fn write_finished_run(out: &Path, dir: &Path, config: &dtqn_train::config::RunConfig) {
    write_smoke_results(out, "hallway", "dtqn", 1, 1.0);
    std::fs::write(dir.join("config.toml"), config.to_toml()).unwrap();
    std::fs::write(dir.join("finished.json"), format!("{{\"steps\": {}}}", config.steps)).unwrap();
}

#[test]
fn a_run_made_with_other_settings_stops_the_plan_and_a_shorter_one_is_extended() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let runs =
        plan(&figure("fig2").unwrap(), Scale::Smoke, 1, DeviceChoice::Flex, dir.path()).unwrap();
    let run = runs.iter().find(|r| r.domain == "hallway" && r.series.key() == "dtqn").unwrap();
    let args = |mode: &'static str| {
        let mut a = vec!["reproduce", "fig2", "--scale", "smoke", "--seeds", "1", mode];
        a.extend(["--domain", "hallway", "--series", "dtqn", "--out", out]);
        a
    };
    // Another learning rate (as after a change of the scale): refused, in every mode, and the
    // error says which setting differs.
    let mut other = run.config.clone();
    other.train.lr *= 2.0;
    write_finished_run(dir.path(), &run.dir, &other);
    for mode in ["--plot-only", "--dry-run"] {
        let (ok, _, err) = dtqn(&args(mode));
        assert!(!ok, "{mode} used a run made with other settings");
        assert!(err.contains("other settings") && err.contains("lr"), "{err}");
        assert!(err.contains(run.dir.to_str().unwrap()), "{err}");
    }
    assert!(!dir.path().join("fig2").exists(), "nothing is drawn");
    // The planned settings: finished, drawn, no estimate.
    write_finished_run(dir.path(), &run.dir, &run.config);
    let (ok, plan_text, err) = dtqn(&args("--dry-run"));
    assert!(ok, "{err}");
    assert!(plan_text.contains("(finished)") && !plan_text.contains("estimate="), "{plan_text}");
    let (ok, _, err) = dtqn(&args("--plot-only"));
    assert!(ok, "{err}");
    // Fewer steps than planned: drawn as it is, and not done (a run extends it).
    let shorter =
        dtqn_train::config::RunConfig { steps: run.config.steps / 2, ..run.config.clone() };
    write_finished_run(dir.path(), &run.dir, &shorter);
    let (ok, plan_text, err) = dtqn(&args("--dry-run"));
    assert!(ok, "{err}");
    assert!(!plan_text.contains("(finished)") && plan_text.contains("estimate="), "{plan_text}");
    assert!(dtqn(&args("--plot-only")).0);
    // Unfinished with fewer steps: it could only resume as it started, so it is refused too.
    std::fs::remove_file(run.dir.join("finished.json")).unwrap();
    let (ok, _, err) = dtqn(&args("--dry-run"));
    assert!(!ok && err.contains("other settings") && err.contains("steps"), "{err}");
}

#[test]
fn slurm_emission_writes_an_array_over_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let slurm = dir.path().join("slurm");
    let (ok, _, err) = dtqn(&[
        "reproduce",
        "fig8",
        "--scale",
        "smoke",
        "--out",
        dir.path().to_str().unwrap(),
        "--emit",
        "slurm",
        slurm.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let manifest = std::fs::read_to_string(slurm.join("manifest.tsv")).unwrap();
    assert_eq!(manifest.lines().count(), 4 * 2 * 2);
    let job = std::fs::read_to_string(slurm.join("job.sh")).unwrap();
    assert!(job.contains("#SBATCH --array=0-15") && job.contains("--resume"), "{job}");
    let (ok, _, err) = dtqn(&["reproduce", "fig8", "--emit", "pbs", "x"]);
    assert!(!ok && err.contains("only `slurm`"), "{err}");
}
