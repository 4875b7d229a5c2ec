//! `cavity design --json`: the reports as types (printed through
//! `report_json`; fields in the alphabetical order of their keys).

use super::{LoopShapingReport, pdesign};
use anyhow::Result;
use cavity::workflow::pipelines::design::finite;
use cavity_control::lqg::{Actuator, LqgOptions};
use serde::Serialize;
use std::path::Path;

/// The actuator L(s) the design included.
#[derive(Serialize)]
struct ActuatorJson {
    k: f64,
    wn: f64,
    zeta: f64,
}

fn actuator(a: Option<Actuator>) -> Option<ActuatorJson> {
    a.map(|a| ActuatorJson {
        k: a.k,
        wn: a.wn,
        zeta: a.zeta,
    })
}

/// The balanced disk margin (null for a MIMO loop): alpha, and the gain
/// (dB) and phase (deg) changes it tolerates together, at its critical
/// frequency (cycles per time unit of dt).
#[derive(Serialize)]
struct DiskJson {
    alpha: f64,
    critical_freq: f64,
    /// Null when unbounded (alpha >= 2).
    lower_gain_db: Option<f64>,
    phase_deg: f64,
    upper_gain_db: Option<f64>,
}

fn disk(m: Option<&cavity_control::margins::Margins>) -> Option<DiskJson> {
    m.and_then(|m| m.disk.as_ref()).map(|d| DiskJson {
        alpha: d.alpha,
        critical_freq: d.critical_hz,
        lower_gain_db: finite(d.lower_gain_db),
        phase_deg: d.phase_deg,
        upper_gain_db: finite(d.upper_gain_db),
    })
}

/// An LQG design (margins null for a loop that is not SISO, or infinite).
#[derive(Serialize)]
pub(super) struct LqgJson<'a> {
    actuator: Option<ActuatorJson>,
    closed_loop_poles: Vec<[f64; 2]>,
    closed_loop_spectral_radius: f64,
    closed_loop_stable: bool,
    control_riccati_residual: f64,
    controller_states: usize,
    disk_margin: Option<DiskJson>,
    dt: f64,
    filter_riccati_residual: f64,
    gain_crossover_freqs: Option<&'a [f64]>,
    gain_margin_db: Option<f64>,
    lower_gain_margin_db: Option<f64>,
    model: String,
    noise_var: f64,
    open_loop_unstable_poles: usize,
    out: String,
    phase_crossover_freqs: Option<&'a [f64]>,
    phase_margin_deg: Option<f64>,
    phase_margin_freq: Option<f64>,
    plant_states: usize,
    process_var: f64,
    qu: f64,
    qx_output: Option<&'a [f64]>,
    /// The larger of the two Riccati residuals.
    riccati_residual: f64,
    upper_gain_margin_db: Option<f64>,
    wrote: Vec<String>,
}

impl<'a> LqgJson<'a> {
    pub(super) fn new(
        args: &super::Args,
        opt: &'a LqgOptions,
        d: &'a pdesign::Designed,
        out: &Path,
    ) -> Result<Self> {
        let (lqg, pm) = (&d.lqg, d.margins.as_ref());
        Ok(LqgJson {
            actuator: actuator(opt.actuator),
            closed_loop_poles: d.closed_loop_poles.iter().map(|p| [p.re, p.im]).collect(),
            closed_loop_spectral_radius: d.radius,
            closed_loop_stable: d.radius < 1.0,
            control_riccati_residual: lqg.control_residual,
            controller_states: lqg.controller.n_states(),
            disk_margin: disk(pm),
            dt: lqg.plant.dt,
            filter_riccati_residual: lqg.filter_residual,
            gain_crossover_freqs: pm.map(|m| m.gain_crossover_hz.as_slice()),
            gain_margin_db: pm.and_then(|m| finite(m.gain_margin_db)),
            lower_gain_margin_db: pm.and_then(|m| finite(m.lower_gain_margin_db)),
            model: args.model.display().to_string(),
            noise_var: opt.noise_var,
            open_loop_unstable_poles: unstable_poles(&lqg.plant)?,
            out: out.display().to_string(),
            phase_crossover_freqs: pm.map(|m| m.phase_crossover_hz.as_slice()),
            phase_margin_deg: pm.and_then(|m| finite(m.phase_margin_deg)),
            phase_margin_freq: pm.and_then(|m| m.phase_margin_hz),
            plant_states: lqg.plant.n_states(),
            process_var: opt.process_var,
            qu: opt.qu,
            qx_output: opt.qx_output.as_deref(),
            riccati_residual: lqg.control_residual.max(lqg.filter_residual),
            upper_gain_margin_db: pm.and_then(|m| finite(m.upper_gain_margin_db)),
            wrote: crate::cli::written(out, args.png.as_ref()),
        })
    }
}

/// Poles of `sys` outside the unit circle.
fn unstable_poles(sys: &cavity_control::StateSpace) -> Result<usize> {
    Ok(sys.poles()?.iter().filter(|p| p.norm() > 1.0).count())
}

/// The loop-shaping regulator against one further model.
#[derive(Serialize)]
struct NuGapRow {
    at_freq: f64,
    closed_loop_spectral_radius: f64,
    max_chordal: f64,
    model: String,
    nu_gap: f64,
    /// Of the model and of the design model.
    unstable_poles: [usize; 2],
    winding_condition: bool,
    within_margin: bool,
}

/// A loop-shaping design.
#[derive(Serialize)]
pub(super) struct LoopShapingJson<'a> {
    actuator: Option<ActuatorJson>,
    b: f64,
    b_max: f64,
    b_unshaped: f64,
    closed_loop_poles: Vec<[f64; 2]>,
    closed_loop_spectral_radius: f64,
    closed_loop_stable: bool,
    controller_states: usize,
    disk_margin: Option<DiskJson>,
    dt: f64,
    forced: bool,
    gain_margin_db: Option<f64>,
    gamma: f64,
    gamma_factor: f64,
    gamma_min: f64,
    /// None without further models.
    largest_nu_gap: Option<f64>,
    lower_gain_margin_db: Option<f64>,
    method: &'static str,
    model: String,
    nu_gaps: Vec<NuGapRow>,
    open_loop_unstable_poles: usize,
    out: String,
    phase_margin_deg: Option<f64>,
    phase_margin_freq: Option<f64>,
    plant_states: usize,
    riccati_residual: f64,
    upper_gain_margin_db: Option<f64>,
    weight: &'a str,
    weight_states: usize,
    wrote: Vec<String>,
}

impl<'a> LoopShapingReport<'a> {
    pub(super) fn json(&self) -> Result<LoopShapingJson<'a>> {
        let (r, ls) = (self.r, &self.r.ls);
        let m = r.margins.as_ref();
        let nu_gaps = r
            .others
            .iter()
            .map(|o| NuGapRow {
                at_freq: o.gap.at_hz,
                closed_loop_spectral_radius: o.radius,
                max_chordal: o.gap.max_chordal,
                model: o.name.clone(),
                nu_gap: o.gap.value,
                unstable_poles: [o.gap.unstable_poles_p1, o.gap.unstable_poles_p2],
                winding_condition: o.gap.winding_condition,
                within_margin: o.gap.value < ls.b,
            })
            .collect();
        Ok(LoopShapingJson {
            actuator: actuator(self.actuator),
            b: ls.b,
            b_max: ls.b_max(),
            b_unshaped: ls.b_unshaped,
            closed_loop_poles: r.closed_loop_poles.iter().map(|p| [p.re, p.im]).collect(),
            closed_loop_spectral_radius: r.radius,
            closed_loop_stable: r.radius < 1.0,
            controller_states: ls.controller.n_states(),
            disk_margin: disk(m),
            dt: ls.plant.dt,
            forced: self.forced,
            gain_margin_db: m.and_then(|m| finite(m.gain_margin_db)),
            gamma: ls.gamma,
            gamma_factor: self.gamma_factor,
            gamma_min: ls.gamma_min,
            largest_nu_gap: (!r.others.is_empty()).then(|| r.largest_gap()),
            lower_gain_margin_db: m.and_then(|m| finite(m.lower_gain_margin_db)),
            method: "loop_shaping",
            model: self.args.model.display().to_string(),
            nu_gaps,
            open_loop_unstable_poles: unstable_poles(&ls.plant)?,
            out: self.out.display().to_string(),
            phase_margin_deg: m.and_then(|m| finite(m.phase_margin_deg)),
            phase_margin_freq: m.and_then(|m| m.phase_margin_hz),
            plant_states: ls.plant.n_states(),
            riccati_residual: ls.riccati_residual,
            upper_gain_margin_db: m.and_then(|m| finite(m.upper_gain_margin_db)),
            weight: self.weight_text,
            weight_states: ls.weight.n_states(),
            wrote: crate::cli::written(self.out, self.args.png.as_ref()),
        })
    }
}
