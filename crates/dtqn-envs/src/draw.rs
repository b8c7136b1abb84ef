//! Drawings of Gridverse states and observations (feature `draw`): the pictures of the paper's
//! Figure 3, on any plotters backend, and as an RGB array for Gymnasium's `rgb_array` mode.
//!
//! The figure itself (two tasks side by side, titled) is composed in `dtqn-train`; this module
//! draws one state or one observation into a drawing area it is given.

use crate::gridverse::{Gridverse, cell};
use plotters::prelude::*;

/// Colours of gym-gridverse's colour indices (none, red, green, blue, yellow).
pub const PALETTE: [RGBColor; 5] = [
    RGBColor(200, 200, 200),
    RGBColor(220, 50, 47),
    RGBColor(60, 170, 60),
    RGBColor(38, 110, 210),
    RGBColor(230, 190, 30),
];

/// Side of one grid cell in pixels.
pub const PX: i32 = 48;

/// A drawing that failed (the backend's message).
#[derive(Debug, thiserror::Error)]
#[error("drawing failed: {0}")]
pub struct DrawError(pub String);

fn err<E: std::fmt::Debug>(e: E) -> DrawError {
    DrawError(format!("{e:?}"))
}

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
/// 2 × 3 grid filling `area`, the agent a triangle in the middle of the bottom row.
pub fn draw_observation<DB: DrawingBackend>(
    obs: &[f64],
    area: &DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), DrawError> {
    let (w, h) = area.dim_in_pixel();
    let cell = ((w as i32) / 3).min((h as i32) / 2);
    let x0 = (w as i32 - 3 * cell) / 2;
    for (i, &v) in obs.iter().enumerate().take(6) {
        let (r, c) = ((i / 3) as i32, (i % 3) as i32);
        let rect = [(x0 + c * cell, r * cell), (x0 + (c + 1) * cell, (r + 1) * cell)];
        area.draw(&Rectangle::new(rect, observation_cell_color(v).filled())).map_err(err)?;
        area.draw(&Rectangle::new(rect, RGBColor(120, 120, 120))).map_err(err)?;
    }
    let (cx, cy, r) = (x0 + cell + cell / 2, cell + cell / 2, cell / 3);
    area.draw(&Polygon::new(
        vec![(cx, cy - r), (cx - r, cy + r), (cx + r, cy + r)],
        RGBColor(110, 40, 160).filled(),
    ))
    .map_err(err)
}

/// The size in pixels, `(width, height)`, of [`draw_state`]'s picture of `env`.
pub fn state_size(env: &Gridverse) -> (u32, u32) {
    let g = env.grid();
    ((g.width * PX) as u32, (g.height * PX) as u32)
}

/// Draws the state of `env` into `root`: the grid (walls dark, exits as coloured squares,
/// beacons as coloured discs), the agent as a triangle pointing where it faces, and its
/// 2 × 3 observation window outlined in orange. `root` should be [`state_size`] large.
pub fn draw_state<DB: DrawingBackend>(
    env: &Gridverse,
    root: &DrawingArea<DB, plotters::coord::Shift>,
) -> Result<(), DrawError> {
    let g = env.grid();
    let px = PX;
    let rect = |y: i32, x: i32, inset: i32| {
        [(x * px + inset, y * px + inset), ((x + 1) * px - inset, (y + 1) * px - inset)]
    };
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
    let (y0, y1) = (
        cells.iter().map(|c| c.0).min().unwrap_or(0),
        cells.iter().map(|c| c.0).max().unwrap_or(0),
    );
    let (x0, x1) = (
        cells.iter().map(|c| c.1).min().unwrap_or(0),
        cells.iter().map(|c| c.1).max().unwrap_or(0),
    );
    for inset in 0..3 {
        root.draw(&Rectangle::new(
            [(x0 * px + inset, y0 * px + inset), ((x1 + 1) * px - inset, (y1 + 1) * px - inset)],
            RGBColor(240, 120, 0),
        ))
        .map_err(err)?;
    }
    Ok(())
}

/// [`draw_state`] into memory: `(height, width, RGB bytes row by row)`.
pub fn state_rgb(env: &Gridverse) -> Result<(u32, u32, Vec<u8>), DrawError> {
    let (w, h) = state_size(env);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw_state(env, &root)?;
        root.present().map_err(err)?;
    }
    Ok((h, w, buf))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Environment;

    #[test]
    fn the_rgb_picture_shows_walls_the_agent_and_its_window() {
        let mut env = Gridverse::memory(5).unwrap();
        env.reset(Some(3));
        let (h, w, rgb) = state_rgb(&env).unwrap();
        assert_eq!((h, w), (5 * PX as u32, 5 * PX as u32));
        let at = |y: u32, x: u32| {
            let i = ((y * w + x) * 3) as usize;
            (rgb[i], rgb[i + 1], rgb[i + 2])
        };
        // The top-left cell is wall; the agent's cell (the centre, 2,2) holds its purple triangle.
        assert_eq!(at(PX as u32 / 2, PX as u32 / 2), (60, 60, 60));
        let c = (2 * PX + PX / 2) as u32;
        assert_eq!(at(c, c), (110, 40, 160));
        // A different state draws a different picture.
        env.step(4).unwrap();
        assert_ne!(state_rgb(&env).unwrap().2, rgb);
    }
}
