//! The paper's domains from Python: the extension module `dtqn_envs._core`, a thin PyO3 layer
//! over `dtqn-envs` that the `dtqn_envs` Gymnasium package (`python/dtqn_envs/`) wraps.
//!
//! Invariant: no logic of a domain lives here. This crate converts between Python and
//! `dtqn_envs` (observations to numpy, actions and seeds from Python, errors to exceptions) and
//! loops over sub-environments for the vector form; everything an environment does is
//! `dtqn_envs::Environment`'s, time limits included.

mod convert;
mod env;
mod vector;

use pyo3::prelude::*;
use pyo3::types::PyDict;

pyo3::create_exception!(
    _core,
    ResetNeeded,
    pyo3::exceptions::PyRuntimeError,
    "`step` was called on an episode that has ended (or was never reset): call `reset` first."
);

/// Every registered domain: a list of dicts with `name`, `gymnasium_id`, `aliases`,
/// `description`, `title`, `max_episode_steps` and `observation` (the space's description).
#[pyfunction]
fn list_envs(py: Python<'_>) -> PyResult<Vec<Bound<'_, PyDict>>> {
    dtqn_envs::list_envs()
        .into_iter()
        .map(|info| {
            let d = PyDict::new(py);
            d.set_item("name", info.name)?;
            d.set_item("gymnasium_id", info.gymnasium_id)?;
            d.set_item("aliases", info.aliases.to_vec())?;
            d.set_item("description", info.description)?;
            d.set_item("title", info.title)?;
            d.set_item("max_episode_steps", info.spec.max_episode_steps)?;
            d.set_item("observation", info.spec.observation.describe())?;
            d.set_item("n_actions", info.spec.n_actions)?;
            Ok(d)
        })
        .collect()
}

/// The Python module `dtqn_envs._core`.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<env::Env>()?;
    m.add_class::<vector::VectorEnv>()?;
    m.add_function(wrap_pyfunction!(list_envs, m)?)?;
    m.add("ResetNeeded", m.py().get_type::<ResetNeeded>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
