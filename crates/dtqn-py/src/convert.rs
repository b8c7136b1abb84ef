//! Conversions between Python values and `dtqn_envs` ones: observations, actions, errors.

use crate::ResetNeeded;
use dtqn_envs::{EnvError, ObservationSpec};
use numpy::{Element, PyArray1, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// How observations of a space reach Python (the dtype of its Gymnasium space).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ObsKind {
    /// `Discrete`: a Python `int`.
    Discrete,
    /// `MultiDiscrete`: an `int64` array.
    MultiDiscrete,
    /// `Box`: a `float32` array (the original's declared dtype).
    Box,
}

impl ObsKind {
    /// The kind of `spec`.
    pub fn of(spec: &ObservationSpec) -> Self {
        match spec {
            ObservationSpec::Discrete { .. } => Self::Discrete,
            ObservationSpec::MultiDiscrete { .. } => Self::MultiDiscrete,
            ObservationSpec::Continuous { .. } => Self::Box,
        }
    }
}

/// One observation as Python sees it: `int`, `int64[dim]` or `float32[dim]`.
pub fn observation(py: Python<'_>, kind: ObsKind, obs: &[f64]) -> PyResult<Py<PyAny>> {
    Ok(match kind {
        // Discrete features hold exact small integers.
        ObsKind::Discrete => (obs[0] as i64).into_pyobject(py)?.into_any().unbind(),
        ObsKind::MultiDiscrete => filled(py, obs, |x| x as i64)?.into_any().unbind(),
        ObsKind::Box => filled(py, obs, |x| x as f32)?.into_any().unbind(),
    })
}

/// A new numpy array of `values` converted by `f` (numpy allocates it; cheaper than handing
/// over a Rust vector).
fn filled<'py, T: Element>(
    py: Python<'py>,
    values: &[f64],
    f: impl Fn(f64) -> T,
) -> PyResult<Bound<'py, PyArray1<T>>> {
    let array = new_array::<T>(py, values.len());
    // SAFETY: the array was just created here, is contiguous and nothing else refers to it.
    let out = unsafe { array.as_slice_mut() }.map_err(|e| PyValueError::new_err(e.to_string()))?;
    for (o, &v) in out.iter_mut().zip(values) {
        *o = f(v);
    }
    Ok(array)
}

/// A new, uninitialised, contiguous numpy array of `len` elements, for the caller to fill.
pub fn new_array<T: Element>(py: Python<'_>, len: usize) -> Bound<'_, PyArray1<T>> {
    // SAFETY: every caller writes each element before the array reaches Python.
    unsafe { PyArray1::<T>::new(py, [len], false) }
}

/// An action from Python (`int`, a numpy integer, a 0-d integer array), range-checked.
pub fn action(value: &Bound<'_, PyAny>, n_actions: usize) -> PyResult<usize> {
    let a: i64 = value.extract().map_err(|_| {
        let ty = value.get_type().name().map_or_else(|_| "?".to_string(), |n| n.to_string());
        PyTypeError::new_err(format!("an action is an integer in 0..{n_actions}, got {ty}"))
    })?;
    checked_action(a, n_actions)
}

/// `a` as an index into `0..n_actions`, or the error an out-of-range action gets.
pub fn checked_action(a: i64, n_actions: usize) -> PyResult<usize> {
    usize::try_from(a).ok().filter(|&a| a < n_actions).ok_or_else(|| {
        PyValueError::new_err(format!(
            "action {a} is out of range: this environment has {n_actions} actions (0..{n_actions})"
        ))
    })
}

/// The Python exception for an environment error: `ResetNeeded` (a `RuntimeError`) for a step
/// after the end, `ValueError` for everything else (bad actions, names, files, states).
pub fn error(e: EnvError) -> PyErr {
    match e {
        EnvError::NeedsReset => ResetNeeded::new_err(e.to_string()),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A seed from Python: a non-negative integer below 2^64.
pub fn seed(value: Option<i128>) -> PyResult<Option<u64>> {
    value
        .map(|s| {
            u64::try_from(s).map_err(|_| {
                PyValueError::new_err(format!("a seed is an integer in 0..2^64, got {s}"))
            })
        })
        .transpose()
}

/// The observation space as a dict for the Python side: `{"kind": "discrete", "n"}`,
/// `{"kind": "multi_discrete", "nvec"}` or `{"kind": "box", "dim", "low", "high"}`.
pub fn space<'py>(py: Python<'py>, spec: &ObservationSpec) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match spec {
        ObservationSpec::Discrete { n } => {
            d.set_item("kind", "discrete")?;
            d.set_item("n", n)?;
        }
        ObservationSpec::MultiDiscrete { nvec } => {
            d.set_item("kind", "multi_discrete")?;
            d.set_item("nvec", nvec.clone())?;
        }
        ObservationSpec::Continuous { dim, low, high, .. } => {
            d.set_item("kind", "box")?;
            d.set_item("dim", dim)?;
            let or_inf =
                |v: &Vec<f64>, inf: f64| if v.is_empty() { vec![inf; *dim] } else { v.clone() };
            d.set_item("low", or_inf(low, f64::NEG_INFINITY))?;
            d.set_item("high", or_inf(high, f64::INFINITY))?;
        }
    }
    Ok(d)
}
