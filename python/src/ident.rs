//! Markov parameters (OKID, OCID), ERA, and `identify`: the project's one
//! identification (`cavity::workflow::pipelines::identify::identify`, which
//! `cavity identify` calls) from a record to a balanced model and its file.

use crate::convert::{app_err, attrs_out, complex_out, dict, err, ss_out};
use crate::files::{RecordIn, record_in};
use cavity::workflow::pipelines::identify::{self as pid, ClosedLoop, IdentifySpec};
use cavity_control::era::{EraOptions, Order, era as era_fn};
use cavity_control::okid::{self as okid_mod, OkidOptions};
use numpy::{IntoPyArray, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

fn okid_options(n_markov: usize, observer_order: usize, remove_mean: bool) -> OkidOptions {
    OkidOptions {
        observer_order,
        n_markov,
        remove_mean,
    }
}

/// OKID: (markov, observer_markov, relative_residual).
#[pyfunction]
#[pyo3(signature = (u, y, n_markov, observer_order, remove_mean))]
pub fn okid<'py>(
    py: Python<'py>,
    u: PyReadonlyArray2<'py, f64>,
    y: PyReadonlyArray2<'py, f64>,
    n_markov: usize,
    observer_order: usize,
    remove_mean: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (u, y) = (u.as_array().to_owned(), y.as_array().to_owned());
    let o = okid_options(n_markov, observer_order, remove_mean);
    let r = py.detach(|| okid_mod::okid(&u, &y, &o)).map_err(err)?;
    let d = dict(py);
    d.set_item("markov", r.markov.into_pyarray(py))?;
    d.set_item("observer_markov", r.observer_markov.into_pyarray(py))?;
    d.set_item("relative_residual", r.relative_residual)?;
    Ok(d)
}

/// OCID, the direct or the indirect route.
#[pyfunction]
#[pyo3(signature = (y, uw, uf, n_markov, observer_order, remove_mean, route))]
// long: the Python keyword signature, one Rust argument per keyword (plus the
// GIL token); a struct would change the Python API
#[allow(clippy::too_many_arguments)]
pub fn ocid<'py>(
    py: Python<'py>,
    y: PyReadonlyArray2<'py, f64>,
    uw: PyReadonlyArray2<'py, f64>,
    uf: PyReadonlyArray2<'py, f64>,
    n_markov: usize,
    observer_order: usize,
    remove_mean: bool,
    route: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let direct = match route {
        "direct" => true,
        "indirect" => false,
        _ => {
            return Err(PyValueError::new_err(format!(
                "route = {route:?}: expected 'indirect' or 'direct'"
            )));
        }
    };
    let (y, uw, uf) = (
        y.as_array().to_owned(),
        uw.as_array().to_owned(),
        uf.as_array().to_owned(),
    );
    let o = okid_options(n_markov, observer_order, remove_mean);
    let r = py
        .detach(|| {
            if direct {
                okid_mod::ocid(&y, &uw, &uf, &o)
            } else {
                okid_mod::ocid_indirect(&y, &uw, &uf, &o)
            }
        })
        .map_err(err)?;
    let d = dict(py);
    d.set_item("markov", r.plant.markov.into_pyarray(py))?;
    d.set_item("observer_markov", r.plant.observer_markov.into_pyarray(py))?;
    d.set_item("relative_residual", r.plant.relative_residual)?;
    d.set_item("controller_markov", r.controller_markov.into_pyarray(py))?;
    Ok(d)
}

pub fn order_of(order: Option<usize>, energy: Option<f64>) -> PyResult<Order> {
    match (order, energy) {
        (Some(n), None) => Ok(Order::Fixed(n)),
        (None, Some(f)) => Ok(Order::Energy(f)),
        (Some(_), Some(_)) => Err(PyValueError::new_err(
            "give either order or energy, not both",
        )),
        (None, None) => Err(PyValueError::new_err(
            "the model order is missing: give order=N (or energy=FRACTION)",
        )),
    }
}

fn era_dict<'py>(
    py: Python<'py>,
    r: &cavity_control::era::EraResult,
) -> PyResult<Bound<'py, PyDict>> {
    let d = dict(py);
    d.set_item("sys", ss_out(py, &r.sys)?)?;
    d.set_item(
        "hankel_singular_values",
        r.hankel_singular_values.clone().into_pyarray(py),
    )?;
    d.set_item("hinf_bound", r.hinf_bound)?;
    d.set_item("rank", r.rank)?;
    Ok(d)
}

/// ERA on (K+1) x q x p Markov parameters.
#[pyfunction]
#[pyo3(signature = (markov, dt, order, energy, block_rows, block_cols))]
pub fn era<'py>(
    py: Python<'py>,
    markov: PyReadonlyArray3<'py, f64>,
    dt: f64,
    order: Option<usize>,
    energy: Option<f64>,
    block_rows: Option<usize>,
    block_cols: Option<usize>,
) -> PyResult<Bound<'py, PyDict>> {
    let opt = EraOptions {
        block_rows,
        block_cols,
        order: order_of(order, energy)?,
    };
    let m = markov.as_array().to_owned();
    let r = py.detach(|| era_fn(&m, dt, &opt)).map_err(err)?;
    era_dict(py, &r)
}

/// What `identify` is asked, as `cavity identify`'s options (None: the
/// default of `IdentifySpec`).
#[derive(FromPyObject)]
pub struct Spec {
    order: Option<usize>,
    energy: Option<f64>,
    markov: Option<usize>,
    observer_order: Option<usize>,
    outputs: Vec<usize>,
    ocid: String,
    skip: Option<f64>,
    out: Option<PathBuf>,
}

impl Spec {
    /// The `IdentifySpec` of these options for the record named `source`,
    /// as `cavity identify` builds it from its arguments (no memory
    /// budget: the caller's process is not the CLI's).
    fn identify_spec(&self, source: String) -> PyResult<IdentifySpec> {
        let closed_loop = ClosedLoop::from_name(&self.ocid).ok_or_else(|| {
            PyValueError::new_err(format!(
                "ocid = {:?}: expected 'indirect' or 'direct'",
                self.ocid
            ))
        })?;
        let defaults = IdentifySpec::new(order_of(self.order, self.energy)?, source);
        Ok(IdentifySpec {
            observer_order: self.observer_order,
            n_markov: self.markov,
            closed_loop,
            skip: self.skip.unwrap_or(defaults.skip),
            outputs: (!self.outputs.is_empty()).then(|| self.outputs.clone()),
            validate: true,
            ..defaults
        })
    }
}

/// `cavity identify` as a function: the record (a path, read as the CLI
/// reads it, or arrays) through the same `identify` (route rule, defaults,
/// provenance), and the model file when `spec.out` is given, the one the
/// CLI writes.
#[pyfunction]
pub fn identify<'py>(
    py: Python<'py>,
    rec: RecordIn<'py>,
    spec: Spec,
) -> PyResult<Bound<'py, PyDict>> {
    let (ts, source) = record_in(rec)?;
    let id_spec = spec.identify_spec(source)?;
    let run = || -> anyhow::Result<_> {
        use anyhow::Context;
        let id = pid::identify(&ts, &id_spec)?;
        if let Some(out) = &spec.out {
            id.write(out)?;
        }
        let poles = id.model.sys.poles().context("model poles")?;
        Ok((id, poles))
    };
    let (id, poles) = py.detach(run).map_err(app_err)?;
    let d = era_dict(py, &id.model)?;
    d.set_item("markov", id.markov.into_pyarray(py))?;
    d.set_item("relative_residual", id.relative_residual)?;
    d.set_item("method", id.route.method())?;
    d.set_item("route", id.route.name())?;
    d.set_item(
        "controller_markov",
        id.controller_markov.map(|c| c.into_pyarray(py)),
    )?;
    d.set_item("observer_order", id.observer_order)?;
    d.set_item("n_markov", id.n_markov)?;
    d.set_item("poles", complex_out(py, poles))?;
    d.set_item("y_mean", id.meta.y_mean.clone().map(|y| y.into_pyarray(py)))?;
    d.set_item("attrs", attrs_out(py, id.meta.to_attrs())?)?;
    d.set_item("out", spec.out.map(|p| p.display().to_string()))?;
    d.set_item(
        "observer_order_rule",
        if id.observer_choice.is_some() {
            "held-out prediction"
        } else {
            "given"
        },
    )?;
    let cands = match &id.observer_choice {
        Some(c) => Some(
            c.candidates
                .iter()
                .map(|k| {
                    let e = dict(py);
                    e.set_item("observer_order", k.observer_order)?;
                    e.set_item("fit_percent", k.fit_percent)?;
                    e.set_item("scaled_sse", k.scaled_sse)?;
                    Ok(e)
                })
                .collect::<PyResult<Vec<_>>>()?,
        ),
        None => None,
    };
    d.set_item("observer_order_candidates", cands)?;
    let val = match &id.validation {
        Some(v) => {
            let e = dict(py);
            e.set_item("held_out_fraction", v.held_out_fraction)?;
            e.set_item("held_out_samples", v.held_out_samples)?;
            e.set_item(
                "observer_one_step_fit_percent",
                v.observer_one_step_fit_percent,
            )?;
            e.set_item("model_one_step_fit_percent", v.model_one_step_fit_percent)?;
            e.set_item(
                "model_simulation_fit_percent",
                v.model_simulation_fit_percent,
            )?;
            Some(e)
        }
        None => None,
    };
    d.set_item("validation", val)?;
    d.set_item("warnings", id.warnings.clone())?;
    Ok(d)
}

/// The model's Kalman-predictor fit to a SISO record (`cavity validate`'s
/// figures): NRMSE % one step and `horizon` steps ahead, and of the
/// simulation from zero state.
#[pyfunction]
pub fn predictive_fit<'py>(
    py: Python<'py>,
    sys: crate::convert::SsIn<'py>,
    u: numpy::PyReadonlyArray1<'py, f64>,
    y: numpy::PyReadonlyArray1<'py, f64>,
    horizon: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let s = crate::convert::ss_in(&sys)?;
    let (u, y) = (u.as_array().to_vec(), y.as_array().to_vec());
    let f = py
        .detach(|| cavity_control::validation::predictive_fit(&s, &u, &y, horizon))
        .map_err(err)?;
    let d = dict(py);
    d.set_item("ratio", f.ratio)?;
    d.set_item("one_step_fit", f.one_step_fit)?;
    d.set_item("horizon", f.horizon_fit.0)?;
    d.set_item("horizon_fit", f.horizon_fit.1)?;
    d.set_item("simulation_fit", f.simulation_fit)?;
    d.set_item("residuals", f.residuals.into_pyarray(py))?;
    d.set_item("predicted", f.predicted.into_pyarray(py))?;
    Ok(d)
}
