//! `dtqn render`: play an episode in the terminal, and draw Gridverse states as PNG images.

use anyhow::{Context, bail};
use dtqn_envs::gridverse::{Gridverse, cell};
use dtqn_envs::{EnvConfig, Environment, make_env, registry::gridverse_by_name};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use std::io::BufRead;
use std::path::Path;

/// Colours of gym-gridverse's colour indices (none, red, green, blue, yellow).
const PALETTE: [RGBColor; 5] = [
    RGBColor(200, 200, 200),
    RGBColor(220, 50, 47),
    RGBColor(60, 170, 60),
    RGBColor(38, 110, 210),
    RGBColor(230, 190, 30),
];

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
    let g = env.grid();
    let (w, h) = ((g.width * PX) as u32, (g.height * PX) as u32);
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    draw_state(&env, &root)
        .and_then(|()| root.present().map_err(|e| anyhow::anyhow!("{e}")))
        .with_context(|| format!("writing {}", path.display()))
}

const PX: i32 = 48;

/// The colour of one cell of a Gridverse observation (the value is cell type + colour index).
pub fn observation_cell_color(v: f64) -> RGBColor {
    let v = v as i64;
    match v {
        ..=1 => RGBColor(40, 40, 40), // hidden
        2 => RGBColor(245, 245, 245), // floor
        3 => RGBColor(90, 90, 90),    // wall
        4..=8 => PALETTE[(v - 4) as usize],
        _ => PALETTE[((v - 10).clamp(0, 4)) as usize],
    }
}

/// Draws `obs` (6 values: the row in front, then the agent's row, each left to right) as a
/// 2 × 3 grid filling `area`.
pub fn draw_observation<DB: DrawingBackend>(
    obs: &[f64],
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> anyhow::Result<()> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e:?}");
    let (w, h) = area.dim_in_pixel();
    let cell = ((w as i32) / 3).min((h as i32) / 2);
    let x0 = (w as i32 - 3 * cell) / 2;
    for (i, &v) in obs.iter().enumerate().take(6) {
        let (r, c) = ((i / 3) as i32, (i % 3) as i32);
        let rect = [(x0 + c * cell, r * cell), (x0 + (c + 1) * cell, (r + 1) * cell)];
        area.draw(&Rectangle::new(rect, observation_cell_color(v).filled())).map_err(err)?;
        area.draw(&Rectangle::new(rect, RGBColor(120, 120, 120))).map_err(err)?;
    }
    // The agent sits in the middle of the bottom row, facing up.
    let (cx, cy, r) = (x0 + cell + cell / 2, cell + cell / 2, cell / 3);
    area.draw(&Polygon::new(
        vec![(cx, cy - r), (cx - r, cy + r), (cx + r, cy + r)],
        RGBColor(110, 40, 160).filled(),
    ))
    .map_err(err)?;
    Ok(())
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

fn draw_state<DB: DrawingBackend>(
    env: &Gridverse,
    root: &DrawingArea<DB, plotters::coord::Shift>,
) -> anyhow::Result<()> {
    let g = env.grid();
    let px = PX;
    let rect = |y: i32, x: i32, inset: i32| {
        [(x * px + inset, y * px + inset), ((x + 1) * px - inset, (y + 1) * px - inset)]
    };
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e:?}");
    root.fill(&WHITE).map_err(err)?;
    for y in 0..g.height {
        for x in 0..g.width {
            let (t, c) = g.get(y, x);
            let fill = match t {
                cell::WALL => RGBColor(60, 60, 60),
                _ => RGBColor(245, 245, 245),
            };
            root.draw(&Rectangle::new(rect(y, x, 0), fill.filled())).map_err(err)?;
            root.draw(&Rectangle::new(rect(y, x, 0), RGBColor(120, 120, 120))).map_err(err)?;
            match t {
                cell::EXIT => root
                    .draw(&Rectangle::new(rect(y, x, 4), PALETTE[c as usize].filled()))
                    .map_err(err)?,
                cell::BEACON => root
                    .draw(&Circle::new(
                        (x * px + px / 2, y * px + px / 2),
                        px / 3,
                        PALETTE[c as usize].filled(),
                    ))
                    .map_err(err)?,
                _ => {}
            }
        }
    }
    let a = env.agent();
    let (cx, cy) = (a.x * px + px / 2, a.y * px + px / 2);
    let r = px / 3;
    let tri = match a.orientation {
        0 => [(cx, cy - r), (cx - r, cy + r), (cx + r, cy + r)],
        1 => [(cx, cy + r), (cx - r, cy - r), (cx + r, cy - r)],
        2 => [(cx - r, cy), (cx + r, cy - r), (cx + r, cy + r)],
        _ => [(cx + r, cy), (cx - r, cy - r), (cx - r, cy + r)],
    };
    root.draw(&Polygon::new(tri.to_vec(), RGBColor(110, 40, 160).filled())).map_err(err)?;
    // The observed 2 × 3 window: the agent's row and the row in front, one cell to each side.
    let ((fy, fx), (ry, rx)) = a.axes();
    let cells: Vec<(i32, i32)> = [(1, -1), (1, 0), (1, 1), (0, -1), (0, 0), (0, 1)]
        .iter()
        .map(|&(f, s)| (a.y + f * fy + s * ry, a.x + f * fx + s * rx))
        .collect();
    let (y0, y1) =
        (cells.iter().map(|c| c.0).min().unwrap(), cells.iter().map(|c| c.0).max().unwrap());
    let (x0, x1) =
        (cells.iter().map(|c| c.1).min().unwrap(), cells.iter().map(|c| c.1).max().unwrap());
    for inset in 0..3 {
        root.draw(&Rectangle::new(
            [(x0 * px + inset, y0 * px + inset), ((x1 + 1) * px - inset, (y1 + 1) * px - inset)],
            RGBColor(240, 120, 0),
        ))
        .map_err(err)?;
    }
    Ok(())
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
