//! Between Python and the crates: errors to exceptions, numpy arrays to
//! ndarray, state-space tuples to `StateSpace` and back.

use cavity_control::{ControlError, StateSpace};
use ndarray::Array2;
use num_complex::Complex64;
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A crate error as the exception Python users expect: a file that cannot
/// be read or written is an OSError, everything else a ValueError, both
/// with the crate's message.
pub fn err(e: ControlError) -> PyErr {
    match e {
        ControlError::File { .. } => PyOSError::new_err(e.to_string()),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A pipeline error (anyhow, with context): OSError when a file error is
/// in its chain, else ValueError; the message is the whole chain.
pub fn app_err(e: anyhow::Error) -> PyErr {
    let file = e.chain().any(|c| {
        matches!(
            c.downcast_ref::<ControlError>(),
            Some(ControlError::File { .. })
        ) || c.downcast_ref::<std::io::Error>().is_some()
    });
    let msg = format!("{e:#}");
    if file {
        PyOSError::new_err(msg)
    } else {
        PyValueError::new_err(msg)
    }
}

/// A state space as Python passes it: (A, B, C, D, dt), float64 C-ordered
/// (the Python layer converts).
pub type SsIn<'py> = (
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    f64,
);

pub fn ss_in(s: &SsIn<'_>) -> PyResult<StateSpace> {
    StateSpace::new(
        s.0.as_array().to_owned(),
        s.1.as_array().to_owned(),
        s.2.as_array().to_owned(),
        s.3.as_array().to_owned(),
        s.4,
    )
    .map_err(err)
}

pub fn mat(m: &PyReadonlyArray2<'_, f64>) -> Array2<f64> {
    m.as_array().to_owned()
}

/// A state space to Python: (A, B, C, D, dt).
pub fn ss_out<'py>(py: Python<'py>, s: &StateSpace) -> PyResult<Bound<'py, PyAny>> {
    let t = (
        s.a.clone().into_pyarray(py),
        s.b.clone().into_pyarray(py),
        s.c.clone().into_pyarray(py),
        s.d.clone().into_pyarray(py),
        s.dt,
    );
    Ok(t.into_pyobject(py)?.into_any())
}

pub fn complex_out<'py>(py: Python<'py>, v: Vec<Complex64>) -> Bound<'py, PyAny> {
    v.into_pyarray(py).into_any()
}

/// A fresh dict for a result.
pub fn dict(py: Python<'_>) -> Bound<'_, PyDict> {
    PyDict::new(py)
}
