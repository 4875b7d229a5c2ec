//! Welch spectra, coherence and the H1 transfer-function estimate, as the
//! crate computes them (Hann window, one-sided densities).

use crate::convert::{dict, err};
use cavity_control::spectral::{self, WelchOptions};
use numpy::{IntoPyArray, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn options(segment_len: usize, overlap: f64, remove_mean: bool) -> WelchOptions {
    WelchOptions {
        segment_len,
        overlap,
        remove_mean,
    }
}

/// (freq, psd).
#[pyfunction]
pub fn welch<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    dt: f64,
    segment_len: usize,
    overlap: f64,
    remove_mean: bool,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let x = x.as_array().to_vec();
    let o = options(segment_len, overlap, remove_mean);
    let s = py.detach(|| spectral::psd(&x, dt, &o)).map_err(err)?;
    Ok((
        s.freq.into_pyarray(py).into_any(),
        s.value.into_pyarray(py).into_any(),
    ))
}

/// (freq, magnitude-squared coherence).
#[pyfunction]
pub fn coherence<'py>(
    py: Python<'py>,
    x: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    dt: f64,
    segment_len: usize,
    overlap: f64,
    remove_mean: bool,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let (x, y) = (x.as_array().to_vec(), y.as_array().to_vec());
    let o = options(segment_len, overlap, remove_mean);
    let s = py
        .detach(|| spectral::coherence(&x, &y, dt, &o))
        .map_err(err)?;
    Ok((
        s.freq.into_pyarray(py).into_any(),
        s.value.into_pyarray(py).into_any(),
    ))
}

/// H1 = Puy / Puu with the coherence of u and y.
#[pyfunction]
pub fn tfestimate<'py>(
    py: Python<'py>,
    u: PyReadonlyArray1<'py, f64>,
    y: PyReadonlyArray1<'py, f64>,
    dt: f64,
    segment_len: usize,
    overlap: f64,
    remove_mean: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (u, y) = (u.as_array().to_vec(), y.as_array().to_vec());
    let o = options(segment_len, overlap, remove_mean);
    let t = py.detach(|| spectral::tf_h1(&u, &y, dt, &o)).map_err(err)?;
    let d = dict(py);
    d.set_item("freq", t.freq.into_pyarray(py))?;
    d.set_item("h", t.h.into_pyarray(py))?;
    d.set_item("coherence", t.coherence.into_pyarray(py))?;
    d.set_item("segments", t.segments)?;
    Ok(d)
}
