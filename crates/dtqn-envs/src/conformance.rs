//! Replays episodes recorded from the original Python environments (see the conformance data's
//! README) and checks every observation, reward, flag and the success criterion.
//!
//! Each line of a `.jsonl` file is one episode: its recorded start state, and per step the
//! action, the random outcome where the domain is stochastic, and what the environment returned.
//! The replay restores the start state, applies each action with the recorded outcome (after
//! checking that outcome is possible) and compares everything else exactly.

use crate::car_flag::{CarFlag, CarFlagState};
use crate::env::{EnvError, EnvSpec, Environment, Observation, Step};
use crate::gridverse::{Grid, Gridverse, Pose};
use crate::memory_cards::MemoryCards;
use crate::pomdp::{HALLWAY, HEAVENHELL_3, PomdpEnv, parse_pomdp};
use serde_json::Value;
use std::sync::Arc;

/// The outcome of replaying one file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FileReport {
    /// Episodes in the file.
    pub episodes: usize,
    /// Episodes that matched in every field.
    pub passed: usize,
    /// The first mismatch: episode, step and field.
    pub first_failure: Option<String>,
}

impl FileReport {
    /// Episodes that did not match.
    pub fn failed(&self) -> usize {
        self.episodes - self.passed
    }
}

/// Errors that stop a replay before any comparison (unreadable data, unknown domain).
#[derive(Debug, thiserror::Error)]
pub enum ConformanceError {
    /// A line is not valid JSON or lacks a field.
    #[error("line {line}: {message}")]
    Malformed {
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The file's `env` names no domain this crate can replay.
    #[error("no conformance replay for environment `{0}`")]
    UnknownEnv(String),
    /// The environment rejected a recorded state.
    #[error(transparent)]
    Env(#[from] EnvError),
}

enum Replayer {
    Grid(Gridverse),
    Car(CarFlag),
    Cards(MemoryCards),
    Pomdp(PomdpEnv),
}

/// A domain that replays recorded episodes, usable wherever an [`Environment`] is (wrapped in a
/// [`crate::TimeLimit`], behind the Python API): [`RecordedEnv::restore`] puts it in an episode's
/// recorded start state, and a step after [`RecordedEnv::expect_step`] takes that step's recorded
/// random outcome (after checking it is possible) and checks the recorded hidden state (the
/// Gridverse agent's pose, the POMDP state). Without a record a step is the domain's own.
pub struct RecordedEnv {
    replayer: Replayer,
    record: Option<Value>,
}

impl RecordedEnv {
    /// The domain an episode of a conformance file was recorded on (its `env` key, and the
    /// header fields that size it: `num_actions`, `init.state.height`).
    pub fn for_episode(episode: &Value) -> Result<Self, ConformanceError> {
        let key = episode["env"].as_str().ok_or_else(|| ConformanceError::Malformed {
            line: 1,
            message: "`env` missing".into(),
        })?;
        Ok(Self { replayer: Replayer::for_key(key, episode)?, record: None })
    }

    /// Puts the domain in a recorded start state (`init.state`) and returns its observation.
    pub fn restore(&mut self, state: &Value) -> Result<Observation, EnvError> {
        self.record = None;
        self.replayer.restore(state).map_err(EnvError::BadState)
    }

    /// The record of the next step (`{"a", "obs", "state", …}` as the file holds it).
    pub fn expect_step(&mut self, record: Value) {
        self.record = Some(record);
    }

    /// Whether `step` counts as a success event the way the recording defines it.
    pub fn success_event(&self, step: &Step) -> bool {
        self.replayer.success_event(step)
    }

    fn env(&self) -> &dyn Environment {
        match &self.replayer {
            Replayer::Grid(e) => e,
            Replayer::Car(e) => e,
            Replayer::Cards(e) => e,
            Replayer::Pomdp(e) => e,
        }
    }

    fn env_mut(&mut self) -> &mut dyn Environment {
        match &mut self.replayer {
            Replayer::Grid(e) => e,
            Replayer::Car(e) => e,
            Replayer::Cards(e) => e,
            Replayer::Pomdp(e) => e,
        }
    }
}

impl Environment for RecordedEnv {
    fn spec(&self) -> &EnvSpec {
        self.env().spec()
    }
    fn reset(&mut self, seed: Option<u64>) -> Observation {
        self.record = None;
        self.env_mut().reset(seed)
    }
    fn step(&mut self, action: usize) -> Result<Step, EnvError> {
        match self.record.take() {
            Some(rec) => self.replayer.step(action, &rec),
            None => self.env_mut().step(action),
        }
    }
    fn save_state(&self) -> Value {
        self.env().save_state()
    }
    fn load_state(&mut self, state: &Value) -> Result<(), EnvError> {
        self.env_mut().load_state(state)
    }
    fn render(&self) -> String {
        self.env().render()
    }
    fn render_rgb(&self) -> Option<(u32, u32, Vec<u8>)> {
        self.env().render_rgb()
    }
}

impl Replayer {
    fn for_key(key: &str, episode: &Value) -> Result<Self, ConformanceError> {
        Ok(match key {
            k if k.starts_with("memory_cards_") => {
                let n = episode["num_actions"].as_u64().unwrap_or(10) as usize;
                Replayer::Cards(MemoryCards::new(n / 2)?)
            }
            "car_flag" => Replayer::Car(CarFlag::new()),
            "gv_memory_four_rooms_7x7" => Replayer::Grid(Gridverse::four_rooms()),
            k if k.starts_with("gv_memory_") => {
                let size = episode["init"]["state"]["height"].as_i64().unwrap_or(5) as i32;
                Replayer::Grid(Gridverse::memory(size)?)
            }
            "heavenhell_3" => Replayer::Pomdp(PomdpEnv::new(
                "heavenhell",
                Arc::new(parse_pomdp(HEAVENHELL_3).map_err(EnvError::from)?),
            )),
            "hallway" => Replayer::Pomdp(PomdpEnv::new(
                "hallway",
                Arc::new(parse_pomdp(HALLWAY).map_err(EnvError::from)?),
            )),
            other => return Err(ConformanceError::UnknownEnv(other.into())),
        })
    }

    fn restore(&mut self, state: &Value) -> Result<Vec<f64>, String> {
        match self {
            Replayer::Grid(env) => {
                let rows = |k: &str| -> Result<Vec<u8>, String> {
                    let v: Vec<Vec<u8>> = serde_json::from_value(state[k].clone())
                        .map_err(|e| format!("init.state.{k}: {e}"))?;
                    Ok(v.concat())
                };
                let h = state["height"].as_i64().ok_or("init.state.height missing")? as i32;
                let w = state["width"].as_i64().ok_or("init.state.width missing")? as i32;
                let grid = Grid {
                    height: h,
                    width: w,
                    types: rows("grid_type")?,
                    colours: rows("grid_color")?,
                };
                let pose = pose_of(&state["agent"])?;
                let beacon =
                    state["beacon_color"].as_u64().ok_or("init.state.beacon_color missing")?;
                env.restore(grid, pose, beacon as u8).map_err(|e| e.to_string())
            }
            Replayer::Car(env) => {
                let f = |k: &str| state[k].as_f64().ok_or(format!("init.state.{k} missing"));
                let car = CarFlagState {
                    pos: f("pos")?,
                    vel: f("vel")?,
                    dir: f("dir")?,
                    heaven: f("heaven")?,
                };
                env.restore(car).map_err(|e| e.to_string())
            }
            Replayer::Cards(env) => {
                let cards: Vec<u8> = serde_json::from_value(state["cards"].clone())
                    .map_err(|e| format!("init.state.cards: {e}"))?;
                let current = state["current"].as_u64().ok_or("init.state.current missing")?;
                env.restore(&cards, current as usize).map_err(|e| e.to_string())
            }
            Replayer::Pomdp(env) => {
                let s = state["s"].as_u64().ok_or("init.state.s missing")?;
                env.restore(s as usize).map_err(|e| e.to_string())
            }
        }
    }

    fn step(&mut self, action: usize, rec: &Value) -> Result<Step, EnvError> {
        let bad = EnvError::BadState;
        match self {
            Replayer::Grid(env) => {
                let step = env.step(action)?;
                let expect = pose_of(&rec["state"]["agent"]).map_err(bad)?;
                if env.agent() != expect {
                    let got = env.agent();
                    return Err(bad(format!("state.agent: expected {expect:?}, got {got:?}")));
                }
                Ok(step)
            }
            Replayer::Car(env) => env.step(action),
            Replayer::Cards(env) => {
                let next =
                    rec["state"]["current"].as_u64().ok_or(bad("state.current missing".into()))?;
                env.step_with(action, next as usize)
            }
            Replayer::Pomdp(env) => {
                let s2 = rec["state"]["s_sampled"]
                    .as_u64()
                    .ok_or(bad("state.s_sampled missing".into()))?;
                let o = rec["obs"].as_u64().ok_or(bad("obs is not an integer".into()))?;
                let step = env.step_with(action, s2 as usize, o as usize)?;
                let expect_s = rec["state"]["s"].as_i64().ok_or(bad("state.s missing".into()))?;
                let got_s = env.current_state().map_or(-1, |s| s as i64);
                if expect_s != got_s {
                    return Err(bad(format!("state.s: expected {expect_s}, got {got_s}")));
                }
                Ok(step)
            }
        }
    }

    /// The per-step success event as the recording defines it.
    fn success_event(&self, step: &Step) -> bool {
        match self {
            Replayer::Cards(_) | Replayer::Car(_) => step.success == Some(true),
            Replayer::Pomdp(_) | Replayer::Grid(_) => step.reward > 0.0,
        }
    }
}

fn pose_of(v: &Value) -> Result<Pose, String> {
    let a: [i64; 3] = serde_json::from_value(v.clone()).map_err(|e| format!("agent pose: {e}"))?;
    Ok(Pose { y: a[0] as i32, x: a[1] as i32, orientation: a[2] as u8 })
}

fn obs_of(v: &Value) -> Option<Vec<f64>> {
    match v {
        Value::Array(a) => a.iter().map(Value::as_f64).collect(),
        Value::Number(n) => n.as_f64().map(|x| vec![x]),
        _ => None,
    }
}

/// Replays one episode; `Err` names the first differing step and field.
pub fn replay_episode(episode: &Value) -> Result<(), String> {
    let mut env = RecordedEnv::for_episode(episode).map_err(|e| e.to_string())?;
    replay_with(&mut env, episode)
}

/// Replays one episode on `env` (whose state the episode's start state replaces).
fn replay_with(env: &mut RecordedEnv, episode: &Value) -> Result<(), String> {
    let limit = episode["max_episode_steps"].as_u64();
    let first = env.restore(&episode["init"]["state"]).map_err(|e| e.to_string())?;
    let expected = obs_of(&episode["init"]["obs"]).ok_or("init.obs missing")?;
    if first != expected {
        return Err(format!("init.obs: expected {expected:?}, got {first:?}"));
    }
    let steps = episode["steps"].as_array().ok_or("`steps` missing")?;
    let mut ret = 0.0f64;
    let mut last_info = None;
    for (i, rec) in steps.iter().enumerate() {
        let at = |field: &str, e: &dyn std::fmt::Debug, g: &dyn std::fmt::Debug| {
            format!("step {i}: {field}: expected {e:?}, got {g:?}")
        };
        let action = rec["a"].as_u64().ok_or_else(|| format!("step {i}: `a` missing"))? as usize;
        env.expect_step(rec.clone());
        let mut step = env.step(action).map_err(|e| format!("step {i}: {e}"))?;
        if let Some(limit) = limit {
            step.truncated = (i as u64 + 1) >= limit && !step.terminated;
        }
        let exp_obs = obs_of(&rec["obs"]).ok_or_else(|| format!("step {i}: obs missing"))?;
        if step.observation != exp_obs {
            return Err(at("obs", &exp_obs, &step.observation));
        }
        let checks: [(&str, Value, Value); 6] = [
            ("r", rec["r"].clone(), Value::from(step.reward)),
            ("terminal", rec["terminal"].clone(), Value::from(step.terminated)),
            ("truncated", rec["truncated"].clone(), Value::from(step.truncated)),
            ("done", rec["done"].clone(), Value::from(step.done())),
            (
                "info_success",
                rec["info_success"].clone(),
                step.success.map_or(Value::Null, Value::from),
            ),
            ("success", rec["success"].clone(), Value::from(env.success_event(&step))),
        ];
        for (field, e, g) in checks {
            let equal = match (e.as_f64(), g.as_f64()) {
                (Some(x), Some(y)) => x == y,
                _ => e == g,
            };
            if !equal {
                return Err(format!("step {i}: {field}: expected {e}, got {g}"));
            }
        }
        ret += step.reward;
        last_info = step.success;
        if step.done() && i + 1 != steps.len() {
            return Err(format!("step {i}: episode ended but the recording goes on"));
        }
    }
    let summary = &episode["summary"];
    let exp_ret = summary["return"].as_f64().ok_or("summary.return missing")?;
    if ret != exp_ret {
        return Err(format!("summary.return: expected {exp_ret:?}, got {ret:?}"));
    }
    let success = last_info == Some(true) || ret > 0.0;
    if summary["dtqn_success"].as_bool() != Some(success) {
        return Err(format!(
            "summary.dtqn_success: expected {}, got {success}",
            summary["dtqn_success"]
        ));
    }
    if summary["length"].as_u64() != Some(steps.len() as u64) {
        return Err("summary.length differs from the number of steps".into());
    }
    Ok(())
}

/// Replays every episode of a `.jsonl` text.
pub fn replay_jsonl(text: &str) -> Result<FileReport, ConformanceError> {
    let mut report = FileReport::default();
    // One replayer per environment key (building a POMDP one parses its model file).
    let mut replayers: std::collections::HashMap<String, RecordedEnv> = Default::default();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let episode: Value = serde_json::from_str(line)
            .map_err(|e| ConformanceError::Malformed { line: i + 1, message: e.to_string() })?;
        let key = episode["env"].as_str().ok_or_else(|| ConformanceError::Malformed {
            line: i + 1,
            message: "`env` missing".into(),
        })?;
        let cache_key = format!("{key}/{}", episode["num_actions"]);
        let env = match replayers.entry(cache_key) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            // Fails fast on domains we cannot replay at all.
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(RecordedEnv::for_episode(&episode)?)
            }
        };
        report.episodes += 1;
        match replay_with(env, &episode) {
            Ok(()) => report.passed += 1,
            Err(e) if report.first_failure.is_none() => {
                let n = episode["episode"].as_u64().unwrap_or(i as u64);
                report.first_failure = Some(format!("episode {n}, {e}"));
            }
            Err(_) => {}
        }
    }
    Ok(report)
}
