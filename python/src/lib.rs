//! `irlab._native`: the irlab library behind the Python package. Everything here is a thin
//! translation — Python values into the representation the library already reads (a sweep
//! file's `[params]` table, CSV rows) and back — so that parameters, checks, messages, engines
//! and columns are the library's own and grow with it.

mod convert;
mod entry;
mod env;
mod experiment;
mod signals;
mod table;

use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

/// An error of the library as the Python exception a user expects: bad input is a
/// `ValueError` with the library's message, an interruption a `KeyboardInterrupt`.
pub(crate) fn py_error(err: anyhow::Error) -> PyErr {
    let message = format!("{err:#}");
    if err.downcast_ref::<irlab::cli::InputError>().is_some() {
        PyValueError::new_err(message)
    } else if err.downcast_ref::<irlab::cli::Interrupted>().is_some() {
        PyKeyboardInterrupt::new_err(message)
    } else {
        PyRuntimeError::new_err(message)
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    m.add("DEFAULT_MAX_STEPS", irlab::params::defaults::MAX_STEPS)?;
    experiment::register(m)?;
    env::register(m)?;
    entry::register(m)?;
    table::register(m)?;
    Ok(())
}
