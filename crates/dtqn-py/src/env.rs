//! `_core.Env`: one environment of the registry (or a conformance replay of one), stepped from
//! Python. The Gymnasium class `dtqn_envs.DtqnEnv` wraps it.

use crate::convert::{self, ObsKind};
use dtqn_envs::conformance::RecordedEnv;
use dtqn_envs::{EnvConfig, Environment, TimeLimit, make_env};
use numpy::{IntoPyArray, PyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::{Mutex, MutexGuard};

/// What the core steps: a registry environment, or a recorded-episode replay (with the time
/// limit the recording states) for the conformance tests.
enum Inner {
    Registry(Box<dyn Environment>),
    Recorded(TimeLimit<RecordedEnv>),
    RecordedUnlimited(RecordedEnv),
}

impl Inner {
    fn env(&self) -> &dyn Environment {
        match self {
            Inner::Registry(e) => e,
            Inner::Recorded(e) => e,
            Inner::RecordedUnlimited(e) => e,
        }
    }

    fn env_mut(&mut self) -> &mut dyn Environment {
        match self {
            Inner::Registry(e) => e,
            Inner::Recorded(e) => e,
            Inner::RecordedUnlimited(e) => e,
        }
    }

    fn recorded(&mut self) -> PyResult<&mut RecordedEnv> {
        match self {
            Inner::Recorded(e) => Ok(e.inner_mut()),
            Inner::RecordedUnlimited(e) => Ok(e),
            Inner::Registry(_) => {
                Err(PyValueError::new_err("only an environment built by Env.recorded replays"))
            }
        }
    }
}

/// One environment. `Env(name, time_limit=None)` builds a registry name or alias (or
/// `pomdp:PATH`); `time_limit` `None` keeps the domain's default, `0` removes it.
#[pyclass(module = "dtqn_envs._core")]
pub struct Env {
    /// Behind a mutex only so that the class is `Sync` as PyO3 asks; `&mut self` methods reach
    /// it through `get_mut`, without locking.
    inner: Mutex<Inner>,
    kind: ObsKind,
    n_actions: usize,
}

impl Env {
    fn from_inner(inner: Inner) -> Self {
        let spec = inner.env().spec();
        let (kind, n_actions) = (ObsKind::of(&spec.observation), spec.n_actions);
        Self { kind, n_actions, inner: Mutex::new(inner) }
    }

    fn shared(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn exclusive(&mut self) -> &mut Inner {
        self.inner.get_mut().unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (name, time_limit=None))]
    fn new(name: &str, time_limit: Option<u32>) -> PyResult<Self> {
        let env = make_env(&EnvConfig { name: name.into(), time_limit }).map_err(convert::error)?;
        Ok(Self::from_inner(Inner::Registry(env)))
    }

    /// A replay of the domain a recorded episode (one line of a conformance `.jsonl` file, as
    /// JSON text) was recorded on, with the recording's time limit.
    #[staticmethod]
    fn recorded(episode_json: &str) -> PyResult<Self> {
        let episode: serde_json::Value = serde_json::from_str(episode_json)
            .map_err(|e| PyValueError::new_err(format!("not a recorded episode: {e}")))?;
        let env =
            RecordedEnv::for_episode(&episode).map_err(|e| PyValueError::new_err(e.to_string()))?;
        let inner = match episode["max_episode_steps"].as_u64() {
            Some(limit) => {
                let limit = u32::try_from(limit)
                    .map_err(|_| PyValueError::new_err("max_episode_steps is too large"))?;
                Inner::Recorded(TimeLimit::new(env, limit).map_err(convert::error)?)
            }
            None => Inner::RecordedUnlimited(env),
        };
        Ok(Self::from_inner(inner))
    }

    /// The environment's name (canonical, or `pomdp:PATH`).
    #[getter]
    fn name(&self) -> String {
        self.shared().env().spec().name.clone()
    }

    /// Number of discrete actions.
    #[getter]
    fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The time limit in steps (`None`: episodes end only when the domain ends them).
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        self.shared().env().spec().max_episode_steps
    }

    /// The observation space: `{"kind": "discrete", "n"}`, `{"kind": "multi_discrete",
    /// "nvec"}` or `{"kind": "box", "dim", "low", "high"}`.
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        convert::space(py, &self.shared().env().spec().observation)
    }

    /// Starts an episode (`seed` reseeds the environment's generator; `None` continues it) and
    /// returns its first observation.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<i128>) -> PyResult<Py<PyAny>> {
        let seed = convert::seed(seed)?;
        let obs = self.exclusive().env_mut().reset(seed);
        convert::observation(py, self.kind, &obs)
    }

    /// One step: `(observation, reward, terminated, truncated, info)`, `info["is_success"]`
    /// where the domain sets it.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let a = convert::action(action, self.n_actions)?;
        let step = self.exclusive().env_mut().step(a).map_err(convert::error)?;
        let info = PyDict::new(py);
        if let Some(success) = step.success {
            info.set_item("is_success", success)?;
        }
        let obs = convert::observation(py, self.kind, &step.observation)?;
        (obs, step.reward, step.terminated, step.truncated, info).into_pyobject(py)
    }

    /// The current state as text (Gymnasium's `ansi` mode).
    fn render(&self) -> String {
        self.shared().env().render()
    }

    /// The current state as a `uint8[height, width, 3]` picture (Gridverse: the paper's
    /// Figure 3 drawing), `None` for domains without one.
    fn render_rgb<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArray3<u8>>>> {
        let Some((h, w, rgb)) = self.shared().env().render_rgb() else { return Ok(None) };
        let array = numpy::ndarray::Array3::from_shape_vec((h as usize, w as usize, 3), rgb)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(Some(array.into_pyarray(py)))
    }

    /// Whether `render_rgb` draws this domain.
    #[getter]
    fn has_rgb(&self) -> bool {
        self.shared().env().render_rgb().is_some()
    }

    /// The whole dynamic state (random generator included) as JSON text.
    fn get_state(&self) -> String {
        self.shared().env().save_state().to_string()
    }

    /// Restores a state written by `get_state`.
    fn set_state(&mut self, state_json: &str) -> PyResult<()> {
        let state: serde_json::Value = serde_json::from_str(state_json)
            .map_err(|e| PyValueError::new_err(format!("not a saved state: {e}")))?;
        self.exclusive().env_mut().load_state(&state).map_err(convert::error)
    }

    /// Replays only: starts an episode in a recorded start state (`init.state`, JSON text) and
    /// returns its observation.
    fn restore_recorded(&mut self, py: Python<'_>, state_json: &str) -> PyResult<Py<PyAny>> {
        let state: serde_json::Value = serde_json::from_str(state_json)
            .map_err(|e| PyValueError::new_err(format!("not a recorded state: {e}")))?;
        // A reset first, so that the time limit counts from this episode's start.
        self.exclusive().env_mut().reset(None);
        let obs = self.exclusive().recorded()?.restore(&state).map_err(convert::error)?;
        convert::observation(py, self.kind, &obs)
    }

    /// Replays only: the record (JSON text) of the next step, whose random outcome it takes.
    fn expect_step(&mut self, record_json: &str) -> PyResult<()> {
        let record: serde_json::Value = serde_json::from_str(record_json)
            .map_err(|e| PyValueError::new_err(format!("not a recorded step: {e}")))?;
        self.exclusive().recorded()?.expect_step(record);
        Ok(())
    }
}
