//! Riccati, LQG and loop-shaping design (the route of `cavity design`),
//! margins and the nu-gap.

use crate::convert::{SsIn, app_err, complex_out, dict, err, mat, ss_in, ss_out};
use crate::files::controller_dict;
use cavity::workflow::pipelines::design as pdesign;
use cavity_control::StateSpace;
use cavity_control::controller_io::ControllerFile;
use cavity_control::disk_margin::DiskMargin;
use cavity_control::loop_shaping::{LoopShapingOptions, parse_weight};
use cavity_control::lqg::{Actuator, LqgOptions};
use cavity_control::margins::Margins;
use cavity_control::model_io::{ModelFile, ModelMeta};
use cavity_control::{nugap as nugap_mod, riccati};
use ndarray::{Array1, Array3};
use numpy::{IntoPyArray, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// The stabilizing solution of the DARE.
#[pyfunction]
pub fn dare<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
    b: PyReadonlyArray2<'py, f64>,
    q: PyReadonlyArray2<'py, f64>,
    r: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (a, b, q, r) = (mat(&a), mat(&b), mat(&q), mat(&r));
    let s = py.detach(|| riccati::dare(&a, &b, &q, &r)).map_err(err)?;
    let d = dict(py);
    d.set_item("X", s.x.into_pyarray(py))?;
    d.set_item("K", s.k.into_pyarray(py))?;
    d.set_item("residual", s.residual)?;
    d.set_item("iterations", s.iterations)?;
    d.set_item("newton_steps", s.newton_steps)?;
    d.set_item("closed_loop_radius", s.closed_loop_radius)?;
    Ok(d)
}

fn margins_dict<'py>(py: Python<'py>, m: Option<&Margins>) -> PyResult<Option<Bound<'py, PyDict>>> {
    m.map(|m| {
        let d = dict(py);
        d.set_item("closed_loop_stable", m.closed_loop_stable)?;
        d.set_item("gain_margin_db", m.gain_margin_db)?;
        d.set_item("upper_gain_margin_db", m.upper_gain_margin_db)?;
        d.set_item("lower_gain_margin_db", m.lower_gain_margin_db)?;
        d.set_item("phase_margin_deg", m.phase_margin_deg)?;
        d.set_item("phase_margin_hz", m.phase_margin_hz)?;
        d.set_item("gain_crossover_hz", m.gain_crossover_hz.clone())?;
        d.set_item("phase_crossover_hz", m.phase_crossover_hz.clone())?;
        d.set_item("disk", disk_dict(py, m.disk.as_ref())?)?;
        Ok(d)
    })
    .transpose()
}

/// The balanced disk margin (None when the nominal loop is unstable).
fn disk_dict<'py>(py: Python<'py>, m: Option<&DiskMargin>) -> PyResult<Option<Bound<'py, PyDict>>> {
    m.map(|m| {
        let d = dict(py);
        d.set_item("alpha", m.alpha)?;
        d.set_item("lower_gain_db", m.lower_gain_db)?;
        d.set_item("upper_gain_db", m.upper_gain_db)?;
        d.set_item("phase_deg", m.phase_deg)?;
        d.set_item("critical_hz", m.critical_hz)?;
        Ok(d)
    })
    .transpose()
}

/// Gain and phase margins of the loop of a SISO controller and plant.
#[pyfunction]
pub fn margins<'py>(
    py: Python<'py>,
    controller: SsIn<'py>,
    plant: SsIn<'py>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let (c, p) = (ss_in(&controller)?, ss_in(&plant)?);
    let m = py
        .detach(|| cavity_control::margins::margins(&c, &p))
        .map_err(err)?;
    margins_dict(py, Some(&m))
}

/// The model a design starts from: its system, operating point (one
/// number per output) and name.
#[derive(FromPyObject)]
pub struct ModelIn<'py> {
    sys: SsIn<'py>,
    y_mean: Option<Vec<f64>>,
    source: String,
}

/// The model as `pdesign::controller_file` wants it: only the
/// metadata the controller file takes over (`y_mean`), checked as a
/// model file's is.
fn model_file(m: &ModelIn<'_>) -> PyResult<ModelFile> {
    let sys = ss_in(&m.sys)?;
    let (q, p) = (sys.n_outputs(), sys.n_inputs());
    if let Some(y) = &m.y_mean {
        cavity_control::model_io::check_operating_point(y, q)
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(format!("model y_mean: {e}")))?;
    }
    Ok(ModelFile {
        sys,
        hankel_singular_values: Array1::zeros(0),
        markov: Array3::zeros((0, q, p)),
        meta: ModelMeta {
            y_mean: m.y_mean.clone(),
            ..ModelMeta::default()
        },
    })
}

/// Where a design goes: the file (if any) and its output limit.
#[derive(FromPyObject)]
pub struct Out {
    path: Option<PathBuf>,
    u_max: Option<f64>,
}

fn write(mut cf: ControllerFile, out: &Out) -> PyResult<ControllerFile> {
    if let Some(u) = out.u_max {
        if !cavity_control::controller_io::valid_u_max(u) {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "u_max = {u}: {}",
                cavity_control::controller_io::U_MAX_EXPECTED
            )));
        }
        cf.meta.u_max = Some(u);
    }
    if let Some(p) = &out.path {
        cf.write(p).map_err(err)?;
    }
    Ok(cf)
}

fn poles_radius<'py>(
    py: Python<'py>,
    d: &Bound<'py, PyDict>,
    poles: Vec<num_complex::Complex64>,
    radius: f64,
) -> PyResult<()> {
    d.set_item("closed_loop_poles", complex_out(py, poles))?;
    d.set_item("closed_loop_spectral_radius", radius)?;
    Ok(())
}

/// The LQG regulator on a model, as `cavity design --method lqg`.
#[pyfunction]
#[pyo3(signature = (model, qu, noise_var, process_var, qx_output, actuator, out))]
// long: the Python keyword signature, one Rust argument per keyword (plus the
// GIL token); a struct would change the Python API
#[allow(clippy::too_many_arguments)]
pub fn lqg<'py>(
    py: Python<'py>,
    model: ModelIn<'py>,
    qu: f64,
    noise_var: f64,
    process_var: f64,
    qx_output: Option<Vec<f64>>,
    actuator: Option<(f64, f64, f64)>,
    out: Out,
) -> PyResult<Bound<'py, PyDict>> {
    let opt = LqgOptions {
        qu,
        noise_var,
        process_var,
        actuator: actuator.map(|(wn, zeta, k)| Actuator { wn, zeta, k }),
        qx_output,
    };
    let mf = model_file(&model)?;
    let source = model.source.clone();
    let dsg = py
        .detach(|| {
            pdesign::design(&mf.sys, &opt, || {
                format!("cannot design an LQG regulator for {source}")
            })
        })
        .map_err(app_err)?;
    let cf = pdesign::controller_file(&dsg.lqg, &opt, model.source.clone(), &mf);
    let cf = py.detach(|| write(cf, &out))?;
    let d = controller_dict(py, cf)?;
    let l = &dsg.lqg;
    d.set_item("plant", ss_out(py, &l.plant)?)?;
    d.set_item("control_residual", l.control_residual)?;
    d.set_item("filter_residual", l.filter_residual)?;
    poles_radius(py, &d, dsg.closed_loop_poles.clone(), dsg.radius)?;
    d.set_item("margins", margins_dict(py, dsg.margins.as_ref())?)?;
    Ok(d)
}

/// A loop-shaping weight: text ("gain=K; zeros=...; poles=...") or a system.
#[derive(FromPyObject)]
pub enum WeightIn<'py> {
    Text(String),
    Sys(SsIn<'py>),
}

/// The loop-shaping regulator, as `cavity design --method loop-shaping`.
#[pyfunction]
#[pyo3(signature = (model, weight, weight_text, gamma_factor, actuator, out))]
pub fn loop_shaping<'py>(
    py: Python<'py>,
    model: ModelIn<'py>,
    weight: WeightIn<'py>,
    weight_text: String,
    gamma_factor: f64,
    actuator: Option<(f64, f64, f64)>,
    out: Out,
) -> PyResult<Bound<'py, PyDict>> {
    let mf = model_file(&model)?;
    let w = match &weight {
        WeightIn::Text(t) => parse_weight(t, mf.sys.dt).map_err(err)?,
        WeightIn::Sys(s) => ss_in(s)?,
    };
    let opt = LoopShapingOptions {
        weight: Some(w),
        gamma_factor,
        actuator: actuator.map(|(wn, zeta, k)| Actuator { wn, zeta, k }),
    };
    let source = model.source.clone();
    let r = py
        .detach(|| {
            use anyhow::Context;
            pdesign::loop_shaping(&mf.sys, &opt, &[])
                .with_context(|| format!("cannot design a loop-shaping regulator for {source}"))
        })
        .map_err(app_err)?;
    let cf = pdesign::robust_controller_file(&r.ls, &opt, &weight_text, model.source.clone(), &mf);
    let cf = py.detach(|| write(cf, &out))?;
    let d = controller_dict(py, cf)?;
    let ls = &r.ls;
    d.set_item("plant", ss_out(py, &ls.plant)?)?;
    d.set_item("shaped_plant", ss_out(py, &ls.shaped)?)?;
    d.set_item("weight_sys", ss_out(py, &ls.weight)?)?;
    d.set_item("shaped_controller", ss_out(py, &ls.shaped_controller)?)?;
    d.set_item("b_max", ls.b_max())?;
    d.set_item("riccati_residual", ls.riccati_residual)?;
    poles_radius(py, &d, r.closed_loop_poles.clone(), r.radius)?;
    d.set_item("margins", margins_dict(py, r.margins.as_ref())?)?;
    Ok(d)
}

/// Vinnicombe's nu-gap and the chordal distance on `freqs` (cycles per
/// time unit of dt).
#[pyfunction]
pub fn nugap<'py>(
    py: Python<'py>,
    sys1: SsIn<'py>,
    sys2: SsIn<'py>,
    freqs: Vec<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (p1, p2): (StateSpace, StateSpace) = (ss_in(&sys1)?, ss_in(&sys2)?);
    let (g, k) = py
        .detach(|| -> cavity_control::Result<_> {
            Ok((
                nugap_mod::nu_gap(&p1, &p2)?,
                nugap_mod::chordal_distance(&p1, &p2, &freqs)?,
            ))
        })
        .map_err(err)?;
    let d = dict(py);
    d.set_item("value", g.value)?;
    d.set_item("max_chordal", g.max_chordal)?;
    d.set_item("at_hz", g.at_hz)?;
    d.set_item("winding_condition", g.winding_condition)?;
    d.set_item("winding_number", g.winding_number)?;
    d.set_item("unstable_poles", (g.unstable_poles_p1, g.unstable_poles_p2))?;
    d.set_item("circle_poles", (g.circle_poles_p1, g.circle_poles_p2))?;
    d.set_item("min_det", g.min_det)?;
    d.set_item("chordal", k.into_pyarray(py))?;
    Ok(d)
}

/// Vinnicombe's generalized stability margin b(P, C) for u = uw - uf.
#[pyfunction]
pub fn stability_margin(py: Python<'_>, plant: SsIn<'_>, controller: SsIn<'_>) -> PyResult<f64> {
    let (p, c) = (ss_in(&plant)?, ss_in(&controller)?);
    py.detach(|| pdesign::stability_margin(&p, &c))
        .map_err(app_err)
}
