//! `_core.VectorEnv`: N environments of one domain stepped in one call, numpy arrays in and
//! out, with Gymnasium 1.x's default autoreset (`NEXT_STEP`): the step after a sub-environment's
//! episode ends resets it, ignores its action and returns the first observation of the new
//! episode with reward 0 and both flags false. The Gymnasium class `dtqn_envs.DtqnVectorEnv`
//! wraps it.

use crate::convert::{self, ObsKind};
use dtqn_envs::{EnvConfig, EnvSpec, Environment, make_env};
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::Mutex;

/// N environments of one domain.
#[pyclass(module = "dtqn_envs._core")]
pub struct VectorEnv {
    /// Behind a mutex only so that the class is `Sync` as PyO3 asks; `&mut self` methods reach
    /// it through `get_mut`, without locking.
    envs: Mutex<Vec<Box<dyn Environment>>>,
    num_envs: usize,
    /// Sub-environments whose last step ended their episode (reset on the next step).
    ended: Vec<bool>,
    /// Whether `reset` has been called.
    started: bool,
    /// The sub-environments' spec (they are all built from one config).
    spec: EnvSpec,
    kind: ObsKind,
    dim: usize,
    n_actions: usize,
}

/// The observation array of a batch in the dtype of its space: `int64[N]` for `Discrete`,
/// `int64[N, dim]` for `MultiDiscrete`, `float32[N, dim]` for `Box`; allocated by numpy and
/// filled through [`ObsArray::rows`].
enum ObsArray<'py> {
    Int1(Bound<'py, PyArray1<i64>>),
    Int2(Bound<'py, PyArray2<i64>>),
    Float2(Bound<'py, PyArray2<f32>>),
}

impl<'py> ObsArray<'py> {
    fn new(py: Python<'py>, kind: ObsKind, n: usize, dim: usize) -> Self {
        // SAFETY: every element is written (through `rows`) before Python sees the array.
        match kind {
            ObsKind::Discrete => Self::Int1(convert::new_array(py, n)),
            ObsKind::MultiDiscrete => Self::Int2(unsafe { PyArray2::new(py, [n, dim], false) }),
            ObsKind::Box => Self::Float2(unsafe { PyArray2::new(py, [n, dim], false) }),
        }
    }

    /// The array's memory, row after row.
    fn rows(&self) -> PyResult<Rows<'_>> {
        let err = |e: numpy::NotContiguousError| PyValueError::new_err(e.to_string());
        // SAFETY: a fresh contiguous array that nothing else refers to while the view lives.
        Ok(match self {
            Self::Int1(a) => Rows::Int(unsafe { a.as_slice_mut() }.map_err(err)?),
            Self::Int2(a) => Rows::Int(unsafe { a.as_slice_mut() }.map_err(err)?),
            Self::Float2(a) => Rows::Float(unsafe { a.as_slice_mut() }.map_err(err)?),
        })
    }

    fn into_any(self) -> Bound<'py, PyAny> {
        match self {
            Self::Int1(a) => a.into_any(),
            Self::Int2(a) => a.into_any(),
            Self::Float2(a) => a.into_any(),
        }
    }
}

/// The memory of a batch's observation array.
enum Rows<'a> {
    Int(&'a mut [i64]),
    Float(&'a mut [f32]),
}

impl Rows<'_> {
    /// Writes observation `i` (of `obs.len()` features).
    fn set(&mut self, i: usize, obs: &[f64]) {
        let d = obs.len();
        match self {
            Rows::Int(v) => {
                v[i * d..(i + 1) * d].iter_mut().zip(obs).for_each(|(o, &x)| *o = x as i64)
            }
            Rows::Float(v) => {
                v[i * d..(i + 1) * d].iter_mut().zip(obs).for_each(|(o, &x)| *o = x as f32)
            }
        }
    }
}

/// The memory of a fresh one-dimensional array (numpy's `as_slice_mut` has the same shape:
/// the array's memory is not Rust-borrowed through the handle).
#[allow(clippy::mut_from_ref)]
fn memory<'a, T: numpy::Element>(a: &'a Bound<'_, PyArray1<T>>) -> PyResult<&'a mut [T]> {
    // SAFETY: a fresh contiguous array that nothing else refers to while the view lives.
    unsafe { a.as_slice_mut() }.map_err(|e| PyValueError::new_err(e.to_string()))
}

#[pymethods]
impl VectorEnv {
    #[new]
    #[pyo3(signature = (name, num_envs, time_limit=None))]
    fn new(name: &str, num_envs: usize, time_limit: Option<u32>) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(PyValueError::new_err("num_envs must be at least 1"));
        }
        let config = EnvConfig { name: name.into(), time_limit };
        let envs = (0..num_envs)
            .map(|_| make_env(&config).map_err(convert::error))
            .collect::<PyResult<Vec<_>>>()?;
        let spec = envs[0].spec();
        Ok(Self {
            kind: ObsKind::of(&spec.observation),
            dim: spec.observation.dim(),
            n_actions: spec.n_actions,
            ended: vec![false; num_envs],
            started: false,
            spec: spec.clone(),
            num_envs,
            envs: Mutex::new(envs),
        })
    }

    /// Number of discrete actions of each sub-environment.
    #[getter]
    fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The time limit of each sub-environment (`None`: none).
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        self.spec.max_episode_steps
    }

    /// The observation space of one sub-environment (as `Env.observation_space`).
    fn observation_space<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        convert::space(py, &self.spec.observation)
    }

    /// Number of sub-environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Resets every sub-environment (`seeds[i]` reseeds sub-environment `i`, `None` continues
    /// its generator) and returns the batch of first observations.
    fn reset(&mut self, py: Python<'_>, seeds: Vec<Option<i128>>) -> PyResult<Py<PyAny>> {
        if seeds.len() != self.num_envs {
            return Err(PyValueError::new_err(format!(
                "{} seeds for {} environments",
                seeds.len(),
                self.num_envs
            )));
        }
        let seeds = seeds.into_iter().map(convert::seed).collect::<PyResult<Vec<_>>>()?;
        let array = ObsArray::new(py, self.kind, self.num_envs, self.dim);
        let mut rows = array.rows()?;
        let envs = self.envs.get_mut().unwrap_or_else(|poisoned| poisoned.into_inner());
        for (i, (env, seed)) in envs.iter_mut().zip(seeds).enumerate() {
            rows.set(i, &env.reset(seed));
        }
        self.ended.fill(false);
        self.started = true;
        Ok(array.into_any().unbind())
    }

    /// One step of every sub-environment: `(observations, rewards, terminated, truncated,
    /// success, has_success)`; `success[i]` is `info["is_success"]` where `has_success[i]`.
    /// Every action is checked before any sub-environment moves.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        if !self.started {
            return Err(crate::ResetNeeded::new_err("step called before reset: call reset first"));
        }
        let actions = actions.as_slice()?;
        let n = self.num_envs;
        if actions.len() != n {
            return Err(PyValueError::new_err(format!(
                "{} actions for {n} environments",
                actions.len()
            )));
        }
        for (i, &a) in actions.iter().enumerate() {
            if !self.ended[i] {
                convert::checked_action(a, self.n_actions).map_err(|e| {
                    PyValueError::new_err(format!("environment {i}: {}", e.value(py)))
                })?;
            }
        }
        let obs = ObsArray::new(py, self.kind, n, self.dim);
        let mut rows = obs.rows()?;
        let reward = convert::new_array::<f64>(py, n);
        let [terminated, truncated, success, has_success] =
            [(); 4].map(|()| convert::new_array::<bool>(py, n));
        let rewards = memory(&reward)?;
        let (terms, truncs) = (memory(&terminated)?, memory(&truncated)?);
        let (successes, has) = (memory(&success)?, memory(&has_success)?);
        let envs = self.envs.get_mut().unwrap_or_else(|poisoned| poisoned.into_inner());
        let ended = &mut self.ended;
        py.detach(|| -> Result<(), dtqn_envs::EnvError> {
            for (i, env) in envs.iter_mut().enumerate() {
                if ended[i] {
                    rows.set(i, &env.reset(None));
                    ended[i] = false;
                    (rewards[i], terms[i], truncs[i], successes[i], has[i]) =
                        (0.0, false, false, false, false);
                    continue;
                }
                let step = env.step(actions[i] as usize)?;
                rows.set(i, &step.observation);
                (rewards[i], terms[i], truncs[i]) = (step.reward, step.terminated, step.truncated);
                (successes[i], has[i]) = (step.success == Some(true), step.success.is_some());
                ended[i] = step.done();
            }
            Ok(())
        })
        .map_err(convert::error)?;
        (obs.into_any(), reward, terminated, truncated, success, has_success).into_pyobject(py)
    }

    /// The text rendering of sub-environment `index`.
    fn render(&self, index: usize) -> PyResult<String> {
        let envs = self.envs.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        envs.get(index)
            .map(|e| e.render())
            .ok_or_else(|| PyValueError::new_err(format!("no environment {index}")))
    }
}
