//! `dtqn render`: play an episode in the terminal, and draw Gridverse states as PNG images.

use anyhow::{Context, bail};
use dtqn_envs::draw::{PX, draw_observation, draw_state, state_size};
use dtqn_envs::gridverse::Gridverse;
use dtqn_envs::{EnvConfig, Environment, make_env, registry::gridverse_by_name};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use std::io::BufRead;
use std::path::Path;

/// Plays one episode of `env_name`: random actions from `seed`, or actions typed on stdin.
pub fn play(env_name: &str, seed: u64, typed: bool, max_steps: u64) -> anyhow::Result<()> {
    let mut env = make_env(&EnvConfig::new(env_name))?;
    let n = env.spec().n_actions;
    let obs = env.reset(Some(seed));
    println!("{}\nobservation {:?}", env.render(), obs);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut ret = 0.0f64;
    let stdin = std::io::stdin();
    let mut lines = stdin.lock().lines();
    let mut t = 0;
    while t < max_steps {
        let a = if typed {
            eprint!("action (0..{}, q to quit)> ", n - 1);
            let Some(line) = lines.next() else { break };
            let line = line?;
            let line = line.trim();
            if line == "q" {
                break;
            }
            match line.parse::<usize>() {
                Ok(a) => a,
                Err(_) => {
                    eprintln!("not an action: `{line}`");
                    continue;
                }
            }
        } else {
            rng.random_range(0..n)
        };
        let step = match env.step(a) {
            Ok(s) => s,
            Err(e) if typed => {
                eprintln!("{e}");
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        ret += step.reward;
        t += 1;
        println!(
            "step {} action {a} reward {} observation {:?}{}\n{}",
            t,
            step.reward,
            step.observation,
            if step.terminated {
                " (terminated)"
            } else if step.truncated {
                " (truncated)"
            } else {
                ""
            },
            env.render()
        );
        if step.done() {
            break;
        }
    }
    println!("return {ret}");
    Ok(())
}

/// Draws the state of a Gridverse task after `reset(seed)` like the paper's Figure 3: the grid,
/// the agent as a triangle pointing where it faces, and its 2 × 3 observation window outlined.
pub fn gridverse_png(env_name: &str, seed: u64, path: &Path) -> anyhow::Result<()> {
    let Some(mut env) = gridverse_by_name(env_name) else {
        bail!("--png draws Gridverse states only; `{env_name}` is not a Gridverse task");
    };
    env.reset(Some(seed));
    let root = BitMapBackend::new(path, state_size(&env)).into_drawing_area();
    draw_state(&env, &root)
        .map_err(anyhow::Error::from)
        .and_then(|()| root.present().map_err(|e| anyhow::anyhow!("{e}")))
        .with_context(|| format!("writing {}", path.display()))
}

/// The paper's Figure 3: Gridverse memory 7x7 and memory four rooms 7x7 after `reset(seed)`,
/// the state on top and the agent's 2 × 3 observation below; written as `stem.png` and `.svg`.
pub fn figure3(seed: u64, stem: &Path) -> anyhow::Result<()> {
    fn compose<DB: DrawingBackend>(
        envs: &[Gridverse],
        root: &DrawingArea<DB, plotters::coord::Shift>,
    ) -> anyhow::Result<()> {
        let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e:?}");
        root.fill(&WHITE).map_err(err)?;
        let cols = root.split_evenly((1, envs.len()));
        let titles = ["Gridverse Memory 7x7", "Gridverse Memory Four Rooms 7x7"];
        for ((env, col), title) in envs.iter().zip(cols).zip(titles) {
            let (head, col) = col.split_vertically(30);
            head.titled(title, ("sans-serif", 18)).map_err(err)?;
            let (top, bottom) = col.split_vertically(7 * PX + 10);
            draw_state(env, &top.margin(5, 5, 5, 5))?;
            draw_observation(&env.observe(), &bottom.margin(20, 10, 40, 40))?;
        }
        root.present().map_err(err)
    }
    let mut envs = Vec::new();
    for name in ["gv-memory-7x7", "gv-memory-four-rooms-7x7"] {
        let mut env = gridverse_by_name(name).expect("registered");
        env.reset(Some(seed));
        envs.push(env);
    }
    dtqn_analysis::plot::register_fonts();
    let size = (2 * (7 * PX as u32 + 10), 30 + 7 * PX as u32 + 10 + 2 * 80 + 30);
    let png = stem.with_extension("png");
    compose(&envs, &BitMapBackend::new(&png, size).into_drawing_area())
        .with_context(|| format!("writing {}", png.display()))?;
    let svg = stem.with_extension("svg");
    compose(&envs, &SVGBackend::new(&svg, size).into_drawing_area())
        .with_context(|| format!("writing {}", svg.display()))
}

#[cfg(test)]
mod tests {
    #[test]
    fn png_of_a_gridverse_state_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gv.png");
        super::gridverse_png("gv-memory-7x7", 3, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(super::gridverse_png("heavenhell", 3, &path).is_err());
    }
}
