//! The project's files: records (.h5, .mat, .csv), models and controllers,
//! read and written by the crate's own readers and writers.

use crate::convert::{SsIn, attrs_in, attrs_out, dict, err, ss_in, ss_out};
use cavity_control::TimeSeries;
use cavity_control::controller_io::{ControllerFile, DesignRecord};
use cavity_control::lqg::Actuator;
use cavity_control::model_io::{ModelFile, ModelMeta};
use cavity_control::timeseries::RecordMeta;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// A record's arrays as Python passes them: dt, time, y, u, uw, uf, the
/// attributes (typed, as `RecordMeta::to_attrs` names them) and the name
/// the record goes by in messages.
pub type RecordArrays<'py> = (
    f64,
    PyReadonlyArray1<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    PyReadonlyArray2<'py, f64>,
    Option<PyReadonlyArray2<'py, f64>>,
    Option<PyReadonlyArray2<'py, f64>>,
    Bound<'py, PyDict>,
    String,
);

/// A record given as a path or as arrays.
#[derive(FromPyObject)]
pub enum RecordIn<'py> {
    Path(PathBuf),
    Arrays(RecordArrays<'py>),
}

/// The record and its name for messages (the path as given, as the CLI
/// prints it).
pub fn record_in(r: RecordIn<'_>) -> PyResult<(TimeSeries, String)> {
    match r {
        RecordIn::Path(p) => {
            let ts = TimeSeries::read(&p).map_err(err)?;
            Ok((ts, p.display().to_string()))
        }
        RecordIn::Arrays((dt, time, y, u, uw, uf, attrs, source)) => {
            let meta = RecordMeta::from_attrs(&attrs_in(&attrs)?)
                .map_err(|e| PyValueError::new_err(format!("record.attrs: {e}")))?;
            let ts = TimeSeries {
                dt,
                time: time.as_array().to_owned(),
                y: y.as_array().to_owned(),
                u: u.as_array().to_owned(),
                uw: uw.map(|a| a.as_array().to_owned()),
                uf: uf.map(|a| a.as_array().to_owned()),
                meta,
            };
            ts.validate().map_err(err)?;
            Ok((ts, source))
        }
    }
}

#[pyfunction]
pub fn read_record<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let ts = py.detach(|| TimeSeries::read(&path)).map_err(err)?;
    let d = dict(py);
    d.set_item("dt", ts.dt)?;
    d.set_item("time", ts.time.into_pyarray(py))?;
    d.set_item("y", ts.y.into_pyarray(py))?;
    d.set_item("u", ts.u.into_pyarray(py))?;
    d.set_item("uw", ts.uw.map(|a| a.into_pyarray(py)))?;
    d.set_item("uf", ts.uf.map(|a| a.into_pyarray(py)))?;
    d.set_item("attrs", attrs_out(py, ts.meta.to_attrs())?)?;
    Ok(d)
}

/// Writes a record as .h5 or .csv (by the extension).
#[pyfunction]
pub fn write_record(py: Python<'_>, rec: RecordArrays<'_>, path: PathBuf) -> PyResult<()> {
    let (ts, _) = record_in(RecordIn::Arrays(rec))?;
    let csv = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    py.detach(|| {
        if csv {
            ts.write_csv(&path)
        } else {
            ts.write_h5(&path)
        }
    })
    .map_err(err)
}

#[pyfunction]
pub fn read_model<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let m = py.detach(|| ModelFile::read(&path)).map_err(err)?;
    let d = dict(py);
    d.set_item("sys", ss_out(py, &m.sys)?)?;
    d.set_item(
        "hankel_singular_values",
        m.hankel_singular_values.into_pyarray(py),
    )?;
    d.set_item("markov", m.markov.into_pyarray(py))?;
    d.set_item("attrs", attrs_out(py, m.meta.to_attrs())?)?;
    Ok(d)
}

#[pyfunction]
pub fn write_model(
    py: Python<'_>,
    sys: SsIn<'_>,
    hankel_singular_values: PyReadonlyArray1<'_, f64>,
    markov: PyReadonlyArray3<'_, f64>,
    attrs: Bound<'_, PyDict>,
    path: PathBuf,
) -> PyResult<()> {
    let meta = ModelMeta::from_attrs(&attrs_in(&attrs)?)
        .map_err(|e| PyValueError::new_err(format!("model.attrs: {e}")))?;
    let m = ModelFile {
        sys: ss_in(&sys)?,
        hankel_singular_values: hankel_singular_values.as_array().to_owned(),
        markov: markov.as_array().to_owned(),
        meta,
    };
    py.detach(|| m.write(&path)).map_err(err)
}

/// A controller file as the crate holds it, so that `write_controller`
/// writes exactly what was designed or read.
#[pyclass(name = "ControllerFile", module = "cavity._cavity", frozen)]
pub struct PyControllerFile(pub ControllerFile);

fn actuator_dict<'py>(
    py: Python<'py>,
    a: Option<Actuator>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    a.map(|a| {
        let d = dict(py);
        d.set_item("wn", a.wn)?;
        d.set_item("zeta", a.zeta)?;
        d.set_item("k", a.k)?;
        Ok(d)
    })
    .transpose()
}

/// A controller file's contents as a dict, with its handle.
pub fn controller_dict<'py>(py: Python<'py>, cf: ControllerFile) -> PyResult<Bound<'py, PyDict>> {
    let d = dict(py);
    d.set_item("sys", ss_out(py, &cf.controller)?)?;
    d.set_item("method", cf.design.method())?;
    d.set_item("model_file", &cf.model_file)?;
    d.set_item("u_max", cf.u_max())?;
    d.set_item("actuator", actuator_dict(py, cf.design.actuator())?)?;
    for (name, v) in cf.design.numeric_attrs() {
        d.set_item(name, v)?;
    }
    match &cf.design {
        DesignRecord::Lqg {
            k,
            l,
            x,
            y,
            options,
        } => {
            d.set_item("K", k.clone().into_pyarray(py))?;
            d.set_item("L", l.clone().into_pyarray(py))?;
            d.set_item("X", x.clone().into_pyarray(py))?;
            d.set_item("Y", y.clone().into_pyarray(py))?;
            d.set_item("qx_output", options.qx_output.clone())?;
        }
        DesignRecord::LoopShaping(r) => d.set_item("weight", &r.weight)?,
    }
    d.set_item("attrs", attrs_out(py, cf.meta.to_attrs())?)?;
    d.set_item("handle", PyControllerFile(cf))?;
    Ok(d)
}

#[pyfunction]
pub fn read_controller<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let cf = py.detach(|| ControllerFile::read(&path)).map_err(err)?;
    controller_dict(py, cf)
}

#[pyfunction]
pub fn write_controller(py: Python<'_>, handle: &PyControllerFile, path: PathBuf) -> PyResult<()> {
    py.detach(|| handle.0.write(&path)).map_err(err)
}
