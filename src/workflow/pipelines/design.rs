//! Model -> controller: the LQG regulator (Section 3.2) or the
//! H-infinity loop-shaping one (issue 13), its closed-loop poles, margins
//! and Riccati residuals, the controller file and the Bode data of
//! regulator, plant and loop gain. `cavity design` and both chains call
//! these.

use super::response::siso;
use anyhow::{Context, Result};
use cavity_control::StateSpace;
use cavity_control::controller_io::ControllerFile;
use cavity_control::loop_shaping::{self, LoopShaping, LoopShapingOptions};
use cavity_control::lqg::{self, Lqg, LqgOptions};
use cavity_control::margins::{self, Margins};
use cavity_control::model_io::ModelFile;
use cavity_control::nugap::{self, NuGap};
use num_complex::Complex64;

/// An LQG design and what is known of its loop.
pub struct Designed {
    pub lqg: Lqg,
    pub closed_loop_poles: Vec<Complex64>,
    /// Largest |pole| of the designed closed loop (< 1: stable).
    pub radius: f64,
    /// Gain and phase margins (single-input single-output loops only).
    pub margins: Option<Margins>,
}

impl Designed {
    /// The margins of a SISO loop (an error for a MIMO one).
    pub fn siso_margins(&self) -> Result<&Margins> {
        self.margins
            .as_ref()
            .context("margins: only computed for single-input single-output loops")
    }
}

/// The LQG regulator on `model`; `what` names the design in the error of
/// the Riccati step.
pub fn design(
    model: &StateSpace,
    opt: &LqgOptions,
    what: impl FnOnce() -> String,
) -> Result<Designed> {
    let lqg = lqg::design(model, opt).with_context(what)?;
    let poles = lqg.closed_loop_poles()?;
    let radius = poles.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let siso = lqg.plant.n_inputs() == 1 && lqg.plant.n_outputs() == 1;
    let margins = if siso {
        Some(margins::margins(&lqg.controller, &lqg.plant)?)
    } else {
        None
    };
    Ok(Designed {
        lqg,
        closed_loop_poles: poles,
        radius,
        margins,
    })
}

/// The controller file of a design on `model` (read from `source`): the
/// model's operating point `y_mean`, if it has one, becomes the
/// controller's `y_offset`, which the loop subtracts from the sensor before
/// the regulator sees it (the model was fitted to the fluctuations only).
pub fn controller_file(
    d: &Lqg,
    opt: &LqgOptions,
    source: impl Into<String>,
    model: &ModelFile,
) -> ControllerFile {
    let mut cf = ControllerFile::from_design(d, opt, source);
    cf.meta.y_offset = model.meta.y_mean.clone();
    cf
}

/// The controller file of a loop-shaping design (`weight` as the user gave
/// it), with the model's operating point as for the LQG.
pub fn robust_controller_file(
    d: &LoopShaping,
    opt: &LoopShapingOptions,
    weight: &str,
    source: impl Into<String>,
    model: &ModelFile,
) -> ControllerFile {
    let mut cf =
        ControllerFile::from_loop_shaping(d, opt.actuator, opt.gamma_factor, weight, source);
    cf.meta.y_offset = model.meta.y_mean.clone();
    cf
}

/// Frequency responses of the regulator C, the design plant P and the loop
/// gain CP at `f` (the data of a Bode plot such as the paper's Fig. 6).
pub fn bode_data(d: &Lqg, f: &[f64]) -> Result<[Vec<Complex64>; 3]> {
    loop_bode_data(&d.plant, &d.controller, f)
}

/// `bode_data` of any plant and regulator.
pub fn loop_bode_data(
    plant: &StateSpace,
    controller: &StateSpace,
    f: &[f64],
) -> Result<[Vec<Complex64>; 3]> {
    let lg = plant.series(controller)?;
    Ok([siso(controller, f)?, siso(plant, f)?, siso(&lg, f)?])
}

/// A loop-shaping design, its loop, and the nu-gaps from further models.
pub struct Robust {
    pub ls: LoopShaping,
    pub closed_loop_poles: Vec<Complex64>,
    pub radius: f64,
    pub margins: Option<Margins>,
    /// Each further plant, in the order given.
    pub others: Vec<OtherPlant>,
}

/// A further plant against a loop-shaping design.
pub struct OtherPlant {
    pub name: String,
    /// delta_nu(Gs, W1 G_i): below `ls.b`, the regulator stabilizes that
    /// plant for certain.
    pub gap: NuGap,
    /// Spectral radius of the regulator's loop with the plant (below 1: it
    /// holds that plant, whatever the nu-gap says).
    pub radius: f64,
}

impl Robust {
    /// The largest nu-gap to a further plant (0 with none).
    pub fn largest_gap(&self) -> f64 {
        self.others.iter().map(|o| o.gap.value).fold(0.0, f64::max)
    }
}

/// The loop-shaping regulator on `model`, and for each of `plants` (each
/// as the design plant is: with the actuator in front, if the design has
/// one) the nu-gap from it, with the weight in front, to the shaped design
/// plant, and the regulator's loop with it.
pub fn loop_shaping(
    model: &StateSpace,
    opt: &LoopShapingOptions,
    plants: &[(String, StateSpace)],
) -> Result<Robust> {
    let ls = loop_shaping::design(model, opt)?;
    let cl = ls.closed_loop()?;
    let poles = cl.poles()?;
    let radius = poles.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let siso = ls.plant.n_inputs() == 1 && ls.plant.n_outputs() == 1;
    let margins = if siso {
        Some(margins::margins(&ls.controller, &ls.plant)?)
    } else {
        None
    };
    let mut others = Vec::new();
    for (name, p) in plants {
        let shaped = ls
            .weight
            .series(p)
            .with_context(|| format!("{name}: does not fit the design model"))?;
        let gap =
            nugap::nu_gap(&ls.shaped, &shaped).with_context(|| format!("nu-gap to {name}"))?;
        let radius = p.feedback(&ls.controller, -1.0)?.spectral_radius()?;
        others.push(OtherPlant {
            name: name.clone(),
            gap,
            radius,
        });
    }
    Ok(Robust {
        ls,
        closed_loop_poles: poles,
        radius,
        margins,
        others,
    })
}

/// Vinnicombe's generalized stability margin of the loop (P, C) with
/// u = -C y (this crate's convention): 1 / ||[I; K](I - P K)^-1 [I, P]||_inf
/// with K = -C if the loop is stable, else 0 (`loop_shaping::stability_margin`;
/// SISO, min over frequency of |1 + P C| / sqrt((1 + |P|^2)(1 + |C|^2))).
/// A plant P1 with nu-gap(P, P1) < b is stabilized by C too.
pub fn stability_margin(p: &StateSpace, c: &StateSpace) -> Result<f64> {
    Ok(loop_shaping::stability_margin(p, &c.scaled(-1.0))?)
}

/// JSON has no infinity: an infinite margin (nothing to cross) becomes
/// None, which serializes as null.
pub fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
