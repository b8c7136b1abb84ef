//! The gym-gridverse Memory tasks (`gv_memory.{5x5,7x7,9x9}.yaml`, `gv_memory_four_rooms.7x7.yaml`).
//!
//! A grid of cells, each a type and a colour, and an agent pose (position and orientation). Only
//! the agent moves. Actions (config order): 0 move forward, 1 move backward, 2 move left, 3 move
//! right (sideways steps keeping the orientation), 4 turn left, 5 turn right; moves into walls
//! leave the agent in place. Reward per step `(0 + e) + (−0.05)`, with `e` = +5 standing on the
//! exit of the beacon's colour, −5 on another exit; standing on any exit terminates.
//!
//! The observation is the 2 × 3 window in front of the agent seen from its point of view —
//! front-left, front, front-right, left, own cell, right — each cell encoded as type index +
//! colour index (2 floor, 3 wall, 5–8 exits, 11–14 beacons; 1 hidden outside the grid).

use crate::env::{
    EnvError, EnvRng, EnvSpec, Environment, Observation, ObservationSpec, Step, check_action,
    from_state, rng_from_seed, to_state,
};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

/// gym-gridverse type indices used here.
pub mod cell {
    /// Outside the grid.
    pub const HIDDEN: u8 = 1;
    /// Walkable floor.
    pub const FLOOR: u8 = 2;
    /// Wall.
    pub const WALL: u8 = 3;
    /// Exit (coloured).
    pub const EXIT: u8 = 4;
    /// Beacon (coloured).
    pub const BEACON: u8 = 10;
}

/// Colours 1..=4 (RED, GREEN, BLUE, YELLOW); 0 is none.
const COLOURS: [u8; 4] = [1, 2, 3, 4];

/// Orientation: 0 F (up), 1 B (down), 2 L (left), 3 R (right) — gym-gridverse's numbering.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Pose {
    /// Row from the top.
    pub y: i32,
    /// Column from the left.
    pub x: i32,
    /// Orientation 0..4.
    pub orientation: u8,
}

impl Pose {
    /// `(dy, dx)` of the facing direction and of the agent's right.
    pub fn axes(self) -> ((i32, i32), (i32, i32)) {
        match self.orientation {
            0 => ((-1, 0), (0, 1)),
            1 => ((1, 0), (0, -1)),
            2 => ((0, -1), (-1, 0)),
            _ => ((0, 1), (1, 0)),
        }
    }
}

/// Turning left: F → L → B → R → F.
fn turn_left(o: u8) -> u8 {
    [2, 3, 1, 0][o as usize]
}

/// Turning right: F → R → B → L → F.
fn turn_right(o: u8) -> u8 {
    [3, 2, 0, 1][o as usize]
}

/// A grid: `height × width` cells of (type, colour), row-major.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// Rows.
    pub height: i32,
    /// Columns.
    pub width: i32,
    /// Type index per cell.
    pub types: Vec<u8>,
    /// Colour index per cell.
    pub colours: Vec<u8>,
}

impl Grid {
    fn filled(height: i32, width: i32, t: u8) -> Self {
        let n = (height * width) as usize;
        Self { height, width, types: vec![t; n], colours: vec![0; n] }
    }

    fn idx(&self, y: i32, x: i32) -> Option<usize> {
        (0 <= y && y < self.height && 0 <= x && x < self.width)
            .then(|| (y * self.width + x) as usize)
    }

    /// `(type, colour)` at `(y, x)`; hidden outside the grid.
    pub fn get(&self, y: i32, x: i32) -> (u8, u8) {
        self.idx(y, x).map_or((cell::HIDDEN, 0), |i| (self.types[i], self.colours[i]))
    }

    fn set(&mut self, y: i32, x: i32, t: u8, c: u8) {
        let i = self.idx(y, x).expect("inside the grid");
        self.types[i] = t;
        self.colours[i] = c;
    }

    /// Whether the agent can stand on `(y, x)`.
    pub fn walkable(&self, y: i32, x: i32) -> bool {
        matches!(self.get(y, x).0, cell::FLOOR | cell::EXIT | cell::BEACON)
    }
}

/// Which reset the task uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Layout {
    /// `memory`: a T-shaped corridor, exits at the top corners, beacons at the bottom corners.
    Memory,
    /// `memory_rooms` with a 2 × 2 layout, one beacon and two exits (7 × 7 only).
    FourRooms,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
struct State {
    rng: EnvRng,
    grid: Grid,
    agent: Pose,
    beacon_colour: u8,
    ended: bool,
}

/// A Gridverse memory task.
pub struct Gridverse {
    spec: EnvSpec,
    layout: Layout,
    size: i32,
    state: State,
}

impl Gridverse {
    /// The `memory` task on a `size × size` grid (5, 7 or 9 in the paper; odd, ≥ 5).
    pub fn memory(size: i32) -> Result<Self, EnvError> {
        if size < 5 || size % 2 == 0 || size > 99 {
            return Err(EnvError::BadConfig(format!(
                "gridverse memory needs an odd size 5..99, got {size}"
            )));
        }
        Ok(Self::new(format!("gv-memory-{size}x{size}"), Layout::Memory, size))
    }

    /// The four-rooms memory task on 7 × 7.
    pub fn four_rooms() -> Self {
        Self::new("gv-memory-four-rooms-7x7".into(), Layout::FourRooms, 7)
    }

    fn new(name: String, layout: Layout, size: i32) -> Self {
        Self {
            spec: EnvSpec {
                name,
                observation: ObservationSpec::MultiDiscrete { nvec: vec![21; 6] },
                n_actions: 6,
                max_episode_steps: None,
            },
            layout,
            size,
            state: State {
                rng: rng_from_seed(0),
                grid: Grid::filled(size, size, cell::WALL),
                agent: Pose { y: 0, x: 0, orientation: 0 },
                beacon_colour: 1,
                ended: true,
            },
        }
    }

    /// The grid of the current episode.
    pub fn grid(&self) -> &Grid {
        &self.state.grid
    }

    /// The beacon's colour (the good exit's colour).
    pub fn beacon_colour(&self) -> u8 {
        self.state.beacon_colour
    }

    /// The agent's pose.
    pub fn agent(&self) -> Pose {
        self.state.agent
    }

    /// The observation of the current state.
    pub fn observe(&self) -> Observation {
        let s = &self.state;
        let a = s.agent;
        let ((fy, fx), (ry, rx)) = a.axes();
        let cells =
            [(fy - ry, fx - rx), (fy, fx), (fy + ry, fx + rx), (-ry, -rx), (0, 0), (ry, rx)];
        cells
            .iter()
            .map(|&(dy, dx)| {
                let (t, c) = s.grid.get(a.y + dy, a.x + dx);
                f64::from(t + c)
            })
            .collect()
    }

    /// Puts the task in a recorded state and returns its observation.
    pub fn restore(
        &mut self,
        grid: Grid,
        agent: Pose,
        beacon_colour: u8,
    ) -> Result<Observation, EnvError> {
        let n = (grid.height * grid.width) as usize;
        if grid.types.len() != n
            || grid.colours.len() != n
            || !grid.walkable(agent.y, agent.x)
            || agent.orientation > 3
        {
            return Err(EnvError::BadState("gridverse: inconsistent grid or agent pose".into()));
        }
        self.state.grid = grid;
        self.state.agent = agent;
        self.state.beacon_colour = beacon_colour;
        self.state.ended = false;
        Ok(self.observe())
    }

    fn reset_memory(&mut self) {
        let (h, w) = (self.size, self.size);
        let s = &mut self.state;
        let mut g = Grid::filled(h, w, cell::WALL);
        for x in 2..=w - 3 {
            g.set(1, x, cell::FLOOR, 0);
            g.set(h - 2, x, cell::FLOOR, 0);
        }
        for y in 2..=h - 3 {
            g.set(y, w / 2, cell::FLOOR, 0);
        }
        let mut colours = COLOURS;
        colours.shuffle(&mut s.rng);
        let (good, bad) = (colours[0], colours[1]);
        let good_left = s.rng.random::<bool>();
        let (gl, gr) = if good_left { (good, bad) } else { (bad, good) };
        g.set(1, 1, cell::EXIT, gl);
        g.set(1, w - 2, cell::EXIT, gr);
        g.set(h - 2, 1, cell::BEACON, good);
        g.set(h - 2, w - 2, cell::BEACON, good);
        s.grid = g;
        s.beacon_colour = good;
        s.agent = Pose { y: h / 2, x: w / 2, orientation: 0 };
    }

    fn reset_four_rooms(&mut self) {
        let s = &mut self.state;
        let mut g = Grid::filled(7, 7, cell::WALL);
        for y in 1..6 {
            for x in 1..6 {
                if y != 3 && x != 3 {
                    g.set(y, x, cell::FLOOR, 0);
                }
            }
        }
        let pick = |rng: &mut EnvRng, a: i32, b: i32| if rng.random::<bool>() { a } else { b };
        let openings = [
            (3, pick(&mut s.rng, 1, 2)),
            (3, pick(&mut s.rng, 4, 5)),
            (pick(&mut s.rng, 1, 2), 3),
            (pick(&mut s.rng, 4, 5), 3),
        ];
        for (y, x) in openings {
            g.set(y, x, cell::FLOOR, 0);
        }
        let mut floor: Vec<(i32, i32)> = (0..7)
            .flat_map(|y| (0..7).map(move |x| (y, x)))
            .filter(|&(y, x)| g.get(y, x).0 == cell::FLOOR)
            .collect();
        floor.shuffle(&mut s.rng);
        let (agent, beacon, good_exit, bad_exit) = (floor[0], floor[1], floor[2], floor[3]);
        let mut colours = COLOURS;
        colours.shuffle(&mut s.rng);
        let (good, bad) = (colours[0], colours[1]);
        g.set(beacon.0, beacon.1, cell::BEACON, good);
        g.set(good_exit.0, good_exit.1, cell::EXIT, good);
        g.set(bad_exit.0, bad_exit.1, cell::EXIT, bad);
        s.grid = g;
        s.beacon_colour = good;
        s.agent = Pose { y: agent.0, x: agent.1, orientation: s.rng.random_range(0..4) };
    }
}

impl Environment for Gridverse {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: Option<u64>) -> Observation {
        if let Some(seed) = seed {
            self.state.rng = rng_from_seed(seed);
        }
        match self.layout {
            Layout::Memory => self.reset_memory(),
            Layout::FourRooms => self.reset_four_rooms(),
        }
        self.state.ended = false;
        self.observe()
    }

    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        check_action(action, self.spec.n_actions)?;
        if self.state.ended {
            return Err(EnvError::NeedsReset);
        }
        let s = &mut self.state;
        let a = s.agent;
        let ((fy, fx), (ry, rx)) = a.axes();
        let target = match action {
            0 => Some((a.y + fy, a.x + fx)),
            1 => Some((a.y - fy, a.x - fx)),
            2 => Some((a.y - ry, a.x - rx)),
            3 => Some((a.y + ry, a.x + rx)),
            _ => None,
        };
        match (action, target) {
            (_, Some((y, x))) if s.grid.walkable(y, x) => {
                s.agent.y = y;
                s.agent.x = x;
            }
            (4, _) => s.agent.orientation = turn_left(a.orientation),
            (5, _) => s.agent.orientation = turn_right(a.orientation),
            _ => {}
        }
        let (t, c) = s.grid.get(s.agent.y, s.agent.x);
        let on_exit = t == cell::EXIT;
        let e = if !on_exit {
            0.0
        } else if c == s.beacon_colour {
            5.0
        } else {
            -5.0
        };
        let reward = (0.0 + e) + (-0.05);
        s.ended = on_exit;
        Ok(Step {
            observation: self.observe(),
            reward,
            terminated: on_exit,
            truncated: false,
            success: None,
        })
    }

    fn save_state(&self) -> serde_json::Value {
        to_state(&self.state)
    }

    fn load_state(&mut self, state: &serde_json::Value) -> Result<(), EnvError> {
        self.state = from_state(state)?;
        Ok(())
    }

    #[cfg(feature = "draw")]
    fn render_rgb(&self) -> Option<(u32, u32, Vec<u8>)> {
        crate::draw::state_rgb(self).ok()
    }

    fn render(&self) -> String {
        let s = &self.state;
        let mut out = String::new();
        for y in 0..s.grid.height {
            for x in 0..s.grid.width {
                let ch = if (y, x) == (s.agent.y, s.agent.x) {
                    ['^', 'v', '<', '>'][s.agent.orientation as usize]
                } else {
                    match s.grid.get(y, x) {
                        (cell::WALL, _) => '#',
                        (cell::FLOOR, _) => '.',
                        (cell::EXIT, c) => ['E', 'r', 'g', 'b', 'y'][c as usize],
                        (cell::BEACON, c) => ['B', 'R', 'G', 'B', 'Y'][c as usize],
                        _ => '?',
                    }
                };
                out.push(ch);
            }
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_5x5_optimal_route_returns_4_8() {
        let mut env = Gridverse::memory(5).unwrap();
        for seed in 0..10 {
            env.reset(Some(seed));
            let good_left = env.grid().get(1, 1).1 == env.state.beacon_colour;
            // forward, then sideways onto the good exit: 2 steps; or via beacon first: 4 steps.
            let side = if good_left { 2 } else { 3 };
            let mut ret = 0.0;
            let r1 = env.step(0).unwrap();
            ret += r1.reward;
            let r2 = env.step(side).unwrap();
            ret += r2.reward;
            assert!(r2.terminated && r2.reward > 0.0);
            assert!((ret - 4.9).abs() < 1e-12);
        }
    }

    #[test]
    fn turning_four_times_is_the_identity_and_walls_block() {
        let mut env = Gridverse::memory(7).unwrap();
        env.reset(Some(1));
        let start = env.agent();
        for a in [4, 4, 4, 4, 5, 5, 5, 5] {
            env.step(a).unwrap();
        }
        assert_eq!(env.agent(), start);
        env.step(2).unwrap(); // left of the corridor is wall
        assert_eq!(env.agent(), start);
    }

    #[test]
    fn four_rooms_reset_places_distinct_objects() {
        let mut env = Gridverse::four_rooms();
        for seed in 0..50 {
            env.reset(Some(seed));
            let g = env.grid();
            let count = |t: u8| g.types.iter().filter(|&&x| x == t).count();
            assert_eq!((count(cell::EXIT), count(cell::BEACON)), (2, 1));
            assert!(g.walkable(env.agent().y, env.agent().x));
        }
    }

    /// As gym-gridverse's `memory_rooms`: the agent, the beacon and the exits are drawn from
    /// every floor cell, the doorways in the inner walls (row 3 or column 3) included, so an
    /// exit can close the way to the beacon's room.
    #[test]
    fn four_rooms_draws_objects_on_doorways_too() {
        let mut env = Gridverse::four_rooms();
        let (mut exits, mut beacons, mut agents) = (0, 0, 0);
        for seed in 0..500 {
            env.reset(Some(seed));
            let g = env.grid();
            let on_door = |y: i32, x: i32| y == 3 || x == 3;
            for y in 0..7 {
                for x in 0..7 {
                    let t = g.get(y, x).0;
                    exits += usize::from(on_door(y, x) && t == cell::EXIT);
                    beacons += usize::from(on_door(y, x) && t == cell::BEACON);
                }
            }
            agents += usize::from(on_door(env.agent().y, env.agent().x));
        }
        // 4 doorways among 20 floor cells: each object lands on one about a fifth of the time.
        assert!((150..250).contains(&exits), "exits on doorways: {exits} of 1000");
        assert!((60..140).contains(&beacons), "beacons on doorways: {beacons} of 500");
        assert!((60..140).contains(&agents), "agents on doorways: {agents} of 500");
    }
}
