//! Between Python and the crates: errors to exceptions, numpy arrays to
//! ndarray, state-space tuples to `StateSpace` and back, the files' typed
//! attributes to dicts and back.

use cavity_control::h5io::AttrValue;
use cavity_control::{ControlError, StateSpace};
use ndarray::Array2;
use num_complex::Complex64;
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::exceptions::{PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};
use std::collections::BTreeMap;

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

/// A file's typed attributes (`ModelMeta::to_attrs` and the like) as a
/// Python dict: text as str, numbers as float or int, lists as lists.
pub fn attrs_out<'py>(
    py: Python<'py>,
    attrs: BTreeMap<String, AttrValue>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = dict(py);
    for (k, v) in attrs {
        match v {
            AttrValue::Str(s) => d.set_item(k, s)?,
            AttrValue::F64(x) => d.set_item(k, x)?,
            AttrValue::U64(x) => d.set_item(k, x)?,
            AttrValue::F64s(x) => d.set_item(k, x)?,
            AttrValue::U64s(x) => d.set_item(k, x)?,
        }
    }
    Ok(d)
}

/// One attribute value from Python: str as text, a non-negative int as an
/// integer, a float as a number, a sequence of them (a list, a tuple, a
/// numpy array) as a list (of integers if all are).
fn attr_in(name: &str, v: &Bound<'_, PyAny>) -> PyResult<AttrValue> {
    if let Ok(s) = v.extract::<String>() {
        return Ok(AttrValue::Str(s));
    }
    if v.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "attrs[{name:?}]: a bool is not an attribute value; expected str, a number or a list of numbers"
        )));
    }
    if let Ok(x) = v.extract::<u64>() {
        return Ok(AttrValue::U64(x));
    }
    if let Ok(x) = v.extract::<f64>() {
        return Ok(AttrValue::F64(x));
    }
    if let Ok(x) = v.extract::<Vec<u64>>() {
        return Ok(AttrValue::U64s(x));
    }
    if let Ok(x) = v.extract::<Vec<f64>>() {
        return Ok(AttrValue::F64s(x));
    }
    Err(PyTypeError::new_err(format!(
        "attrs[{name:?}]: {} is not an attribute value; expected str, a number or a list of numbers",
        v.get_type().name()?
    )))
}

/// A dict of attributes from Python, for `ModelMeta::from_attrs` and the
/// like.
pub fn attrs_in(d: &Bound<'_, PyDict>) -> PyResult<BTreeMap<String, AttrValue>> {
    d.iter()
        .map(|(k, v)| {
            let k: String = k.extract().map_err(|_| {
                PyTypeError::new_err("attrs: the keys must be str (attribute names)")
            })?;
            let v = attr_in(&k, &v)?;
            Ok((k, v))
        })
        .collect()
}
