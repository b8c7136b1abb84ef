//! `cargo xtask bench-vs-torch`: the training update in burn (`dtqn bench-update`) and in
//! PyTorch (`bench/pytorch/bench_update.py`), run alternately on one thread each.

use std::path::{Path, PathBuf};
use std::process::Command;

/// Options of `bench-vs-torch`.
#[derive(Debug, PartialEq)]
pub struct Options {
    /// Alternating rounds per network.
    pub rounds: usize,
    /// Timed updates per process.
    pub reps: usize,
    /// Networks to compare (`dtqn`, `drqn`).
    pub models: Vec<String>,
}

impl Options {
    /// Parses `--rounds N --reps N --models a,b`.
    pub fn parse(args: &[String]) -> Result<Self, String> {
        let mut o = Self { rounds: 5, reps: 30, models: vec!["dtqn".into(), "drqn".into()] };
        let mut it = args.iter();
        while let Some(flag) = it.next() {
            let value = it.next().ok_or_else(|| format!("{flag} needs a value"))?;
            let number = || {
                value
                    .parse::<usize>()
                    .ok()
                    .filter(|n| *n > 0)
                    .ok_or_else(|| format!("{flag} wants a positive integer, not `{value}`"))
            };
            match flag.as_str() {
                "--rounds" => o.rounds = number()?,
                "--reps" => o.reps = number()?,
                "--models" => {
                    o.models = value.split(',').map(str::to_owned).collect();
                    if let Some(m) =
                        o.models.iter().find(|m| !["dtqn", "drqn"].contains(&m.as_str()))
                    {
                        return Err(format!("--models: `{m}` is not one of dtqn, drqn"));
                    }
                }
                _ => return Err(format!("unknown option {flag} (--rounds, --reps, --models)")),
            }
        }
        Ok(o)
    }
}

/// The value of the first `key: value` line of `output`.
pub fn value_of(output: &str, key: &str) -> Option<f64> {
    output.lines().find_map(|l| l.strip_prefix(key)?.strip_prefix(':')?.trim().parse().ok())
}

/// The median of `v` (the mean of the two middle values for an even count).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => (s[n / 2 - 1] + s[n / 2]) / 2.0,
    }
}

fn venv_dir() -> PathBuf {
    std::env::var_os("DTQN_TORCH_VENV").map(PathBuf::from).unwrap_or_else(|| {
        Path::new(&std::env::var("HOME").unwrap_or_else(|_| "/tmp".into()))
            .join(".cache/dtqn-bench-venv")
    })
}

/// The virtual environment's python, with torch and numpy installed into it when missing.
fn torch_python() -> Result<PathBuf, String> {
    let venv = venv_dir();
    let python = venv.join("bin/python");
    let ready = |p: &Path| {
        Command::new(p).args(["-c", "import torch, numpy"]).status().is_ok_and(|s| s.success())
    };
    if python.exists() && ready(&python) {
        return Ok(python);
    }
    eprintln!("installing PyTorch from PyPI into {} (a large download, done once)", venv.display());
    // The installers' chatter goes to stderr: stdout carries only the figures.
    if !python.exists() {
        let mut venv_cmd = Command::new("python3");
        crate::run(venv_cmd.arg("-m").arg("venv").arg(&venv).stdout(std::io::stderr()))?;
    }
    let mut pip = Command::new(&python);
    pip.args(["-m", "pip", "install", "--progress-bar", "off", "torch", "numpy"]);
    crate::run(pip.stdout(std::io::stderr()))?;
    if ready(&python) {
        Ok(python)
    } else {
        Err("torch still does not import after installing".into())
    }
}

fn capture(cmd: &mut Command) -> Result<String, String> {
    let out = cmd.output().map_err(|e| format!("{cmd:?}: {e}"))?;
    if !out.status.success() {
        return Err(format!("{cmd:?} failed: {}", String::from_utf8_lossy(&out.stderr)));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Runs the comparison and prints one `key: value` line per figure.
pub fn bench_vs_torch(args: &[String]) -> Result<(), String> {
    let opts = Options::parse(args)?;
    let python = torch_python()?;
    let dtqn = crate::dtqn_binary().ok_or("building dtqn failed")?;
    let script = crate::repo_root().join("bench/pytorch/bench_update.py");
    let reps = opts.reps.to_string();
    for model in &opts.models {
        let mut burn = Command::new(&dtqn);
        burn.args(["bench-update", "--env", "gv-memory-5x5", "--model", model, "--reps", &reps]);
        let mut torch = Command::new(&python);
        torch.arg(&script).args(["--model", model, "--reps", &reps, "--threads", "1"]);
        torch.env("OMP_NUM_THREADS", "1").env("MKL_NUM_THREADS", "1");
        let (mut b_upd, mut t_upd, mut b_act, mut t_act) = (vec![], vec![], vec![], vec![]);
        for round in 0..opts.rounds {
            // Alternate which side goes first, so drift in the machine's load hits both.
            let (b, t) = if round % 2 == 0 {
                let b = capture(&mut burn)?;
                (b, capture(&mut torch)?)
            } else {
                let t = capture(&mut torch)?;
                (capture(&mut burn)?, t)
            };
            let get = |o: &str, k: &str| value_of(o, k).ok_or_else(|| format!("no `{k}` in:\n{o}"));
            b_upd.push(get(&b, "update_ms_median")?);
            t_upd.push(get(&t, "update_ms_median")?);
            if model == "dtqn" {
                b_act.push(get(&b, "act_ms_median")?);
                t_act.push(get(&t, "act_ms_median")?);
            }
            eprintln!(
                "{model} round {}/{}: burn {:.1} ms, torch {:.1} ms",
                round + 1,
                opts.rounds,
                b_upd[round],
                t_upd[round]
            );
        }
        let (b, t) = (median(&b_upd), median(&t_upd));
        println!("{model}_update_ms_burn: {b:.2}");
        println!("{model}_update_ms_torch: {t:.2}");
        println!("{model}_update_ratio: {:.3}", b / t);
        if !b_act.is_empty() {
            let (b, t) = (median(&b_act), median(&t_act));
            println!("{model}_act_ms_burn: {b:.3}");
            println!("{model}_act_ms_torch: {t:.3}");
            println!("{model}_act_ratio: {:.3}", b / t);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn options_defaults_and_errors() {
        let d = Options::parse(&[]).unwrap();
        assert_eq!((d.rounds, d.reps, d.models.len()), (5, 30, 2));
        let o = Options::parse(&strings(&["--rounds", "3", "--models", "drqn"])).unwrap();
        assert_eq!((o.rounds, o.models), (3, vec!["drqn".to_string()]));
        assert!(Options::parse(&strings(&["--rounds", "0"])).unwrap_err().contains("positive"));
        assert!(Options::parse(&strings(&["--reps"])).unwrap_err().contains("needs a value"));
        assert!(Options::parse(&strings(&["--models", "lstm"])).unwrap_err().contains("lstm"));
        assert!(Options::parse(&strings(&["--fast", "1"])).unwrap_err().contains("unknown"));
    }

    #[test]
    fn reads_key_value_lines() {
        let out = "torch_version: 2.15.0\nupdate_ms_median: 104.25\nact_ms_median: 1.0815\n";
        assert_eq!(value_of(out, "update_ms_median"), Some(104.25));
        assert_eq!(value_of(out, "act_ms_median"), Some(1.0815));
        assert_eq!(value_of(out, "update_ms"), None);
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
    }
}
