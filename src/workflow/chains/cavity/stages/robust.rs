//! Stage 10 (issue 13): the H-infinity loop-shaping regulator on the design
//! model with the actuator, its margin against the off-design models of
//! stage 9 in the nu-gap, and the regulator switched on at every Mach number
//! beside the LQG.

use super::super::runs::{Run, Start};
use super::super::{Chain, Pass, run_names};
use super::closed::{Outcome, outcome_of};
use super::results::{keyed, nothing};
use crate::plot::grid;
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::{Robust, loop_shaping, robust_controller_file};
use crate::workflow::pipelines::identify;
use anyhow::{Context, Result};
use cavity_control::StateSpace;
use cavity_control::era::Order;
use cavity_control::loop_shaping::LoopShapingOptions;
use cavity_control::lqg::Actuator;
use cavity_control::model_io::ModelFile;
use serde::Serialize;
use std::path::Path;

/// The design models tried: the chain's design model (order `n`) and, for
/// each other order of `robust_orders`, ERA on its Markov parameters at that
/// order. A model that keeps a stable resonance the off-design flows move
/// onto lowers the regulator's gain there (measured: docs/reproduce-section4.md).
fn design_models(ch: &Chain, model: &ModelFile, n: usize) -> Result<Vec<(usize, StateSpace)>> {
    let orders = if ch.s.robust_orders.is_empty() {
        vec![n]
    } else {
        ch.s.robust_orders.clone()
    };
    orders
        .into_iter()
        .map(|o| -> Result<(usize, StateSpace)> {
            if o == n {
                return Ok((o, model.sys.clone()));
            }
            let r = identify::model(&model.markov, ch.sample_dt, Order::Fixed(o))
                .with_context(|| format!("[reproduce] robust_orders: ERA at {o} states"))?;
            Ok((o, r.sys))
        })
        .collect()
}

/// The design options of weight gain k (the actuator in the design plant).
fn options(ch: &Chain, weight: &StateSpace, gain: f64) -> LoopShapingOptions {
    let [wn, zeta, k] = ch.s.actuator;
    LoopShapingOptions {
        weight: Some(weight.scaled(gain)),
        gamma_factor: ch.s.robust_gamma_factor,
        actuator: Some(Actuator { wn, zeta, k }),
    }
}

/// The chosen loop-shaping design and what it was chosen from.
struct Chosen {
    /// Its design model's order, the weight's gain, the design.
    order: usize,
    gain: f64,
    r: Robust,
    /// "model-8.h5" or "model-8.h5 reduced by ERA to 4 states".
    design_name: String,
    /// "k x (W)".
    weight_text: String,
    /// Each (order, gain) tried, with its b or error.
    scan: Vec<ScanRow>,
    /// The orders tried.
    orders: Vec<usize>,
    /// The Mach numbers of the off-design models compared (r.others' order).
    machs: Vec<f64>,
}

/// One (order, gain) of the scan: its margins, or why it gave no design.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
enum ScanRow {
    Designed {
        order: usize,
        gain: f64,
        b: f64,
        b_max: f64,
        largest_nu_gap: f64,
        /// Of the large model's loop with the regulator: < 1 holds it.
        large_model_spectral_radius: f64,
    },
    Failed {
        order: usize,
        gain: f64,
        error: String,
    },
}

/// Labelled plants ("M = 0.5", its model).
type Labelled = Vec<(String, StateSpace)>;

/// The off-design models (stage `nu_gap`'s, actuator + flow already, as
/// the design plant is) that exist in DIR, with their Mach numbers.
fn off_design_models(ch: &Chain, dir: &Path) -> Result<(Vec<f64>, Labelled)> {
    let (mut machs, mut others) = (Vec::new(), Vec::new());
    for &m in &ch.s.nugap_machs {
        let f = dir.join(ch.files.off_design_model(m));
        if f.is_file() {
            machs.push(m);
            others.push((format!("M = {m}"), ModelFile::read(&f)?.sys));
        }
    }
    Ok((machs, others))
}

/// Scans the weight's gain and the design model's order and keeps the
/// largest achieved margin b among the designs whose loop holds the large
/// model. Not b minus the largest gap: at a small weight gain both vanish
/// (the plants all look like zero), so that score peaked at the smallest
/// gain on the tiny chain, b = 0.001, a regulator that did not hold the DNS.
fn choose(ch: &Chain, dir: &Path, model: &ModelFile, weight: &StateSpace) -> Result<Chosen> {
    let n = ch.s.orders[1];
    let (machs, others) = off_design_models(ch, dir)?;
    // The large model of the same record, with the actuator: what each
    // candidate's loop must hold before its b counts.
    let large = ch
        .actuator()?
        .series(&ModelFile::read(dir.join(ch.files.large_model(Pass::Final)))?.sys)?;
    let candidates = design_models(ch, model, n)?;
    let mut best: Option<(usize, f64, Robust)> = None;
    let mut scan = Vec::new();
    for (order, sys) in &candidates {
        for &g in &ch.s.robust_gains {
            match loop_shaping(sys, &options(ch, weight, g), &others) {
                Ok(r) => {
                    let held = large.feedback(&r.ls.controller, -1.0)?.spectral_radius()?;
                    scan.push(ScanRow::Designed {
                        order: *order,
                        gain: g,
                        b: r.ls.b,
                        b_max: r.ls.b_max(),
                        largest_nu_gap: r.largest_gap(),
                        large_model_spectral_radius: held,
                    });
                    if held < 1.0 && best.as_ref().is_none_or(|(_, _, b)| r.ls.b > b.ls.b) {
                        best = Some((*order, g, r));
                    }
                }
                Err(e) => scan.push(ScanRow::Failed {
                    order: *order,
                    gain: g,
                    error: format!("{e:#}"),
                }),
            }
        }
    }
    let (order, gain, r) = best.context(
        "[reproduce] robust_gains, robust_orders: no loop-shaping design held the large model",
    )?;
    let model_name = ch.files.design_model(Pass::Final);
    let design_name = if order == n {
        model_name
    } else {
        format!("{model_name} reduced by ERA to {order} states")
    };
    Ok(Chosen {
        order,
        gain,
        r,
        design_name,
        weight_text: format!("{gain} x ({})", ch.s.robust_weight),
        scan,
        orders: candidates.iter().map(|(o, _)| *o).collect(),
        machs,
    })
}

/// The design's paragraph: the design and its nu-gaps to the off-design models.
fn design_md(ch: &Chain, c: &Chosen) -> String {
    let ls = &c.r.ls;
    let mut md = format!(
        "H-infinity loop shaping (normalized coprime factors, discrete time) on {} with \
         the actuator, weight {} (the gain k from {} values and the order from {:?}: the \
         largest achieved b whose loop holds model-{}.h5), gamma = {} gamma_min: gamma_min {:.3} \
         (b_max {:.3}), achieved b = {:.3} on the shaped plant ({:.3} unshaped); the \
         regulator has {} states.\n\n",
        c.design_name,
        c.weight_text,
        ch.s.robust_gains.len(),
        c.orders,
        ch.s.orders[0],
        ch.s.robust_gamma_factor,
        ls.gamma_min,
        ls.b_max(),
        ls.b,
        ls.b_unshaped,
        ls.controller.n_states()
    );
    for (m, o) in c.machs.iter().zip(&c.r.others) {
        let g = &o.gap;
        md.push_str(&format!(
            "- M = {m}: nu-gap {:.3} to the shaped design plant (largest chordal distance {:.3} \
             at St {:.3}; winding condition {}; unstable poles {} (design) and {} (M = {m})): {}; \
             the regulator's loop with that model has spectral radius {:.4}\n",
            g.value,
            g.max_chordal,
            g.at_hz * ch.st(*m),
            g.winding(),
            g.unstable_poles_p1,
            g.unstable_poles_p2,
            if g.value < ls.b {
                "within b, stabilized for certain"
            } else {
                "beyond b, not guaranteed"
            },
            o.radius
        ));
    }
    md
}

/// The robust regulator's branch at every Mach number, from the limit cycle.
fn run_branches(ch: &Chain, dir: &Path) -> Result<()> {
    let runs =
        ch.s.machs
            .iter()
            .map(|&m| -> Result<Run> {
                Ok(Run {
                    name: run_names::robust(m),
                    case: ch.case_for(
                        m,
                        ch.s.closed_t,
                        Some(ch.actuated_control(dir, &ch.files.robust(), ch.s.lqg_t_on)?),
                    ),
                    start: Start::Initial(ch.checkpoint(dir, &run_names::open(m))?),
                })
            })
            .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)
}

/// The table of both regulators at every Mach number and the figure of
/// their traces; the robust regulator's outcomes.
fn compare_md(ch: &Chain, dir: &Path, md: &mut String) -> Result<Vec<Outcome>> {
    let mut rows: Vec<Outcome> = Vec::new();
    let mut panels = Vec::new();
    md.push_str(
        "\n| M | robust: stable | peak reduction (dB, 95% interval) | time to noise | final RMS | LQG: stable | peak reduction (dB, 95% interval) |\n|---|---|---|---|---|---|---|\n",
    );
    for &m in &ch.s.machs {
        let (o, c) = outcome_of(ch, dir, m, &run_names::robust(m))?;
        let (l, lc) = outcome_of(ch, dir, m, &run_names::closed(m))?;
        md.push_str(&format!(
            "| {m} | {} | {} | {} | {:.3e} ({:.2} noise std) | {} | {} |\n",
            if o.stable { "yes" } else { "no" },
            o.reduction_text(),
            o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
            o.final_rms,
            o.final_rms_over_noise_std,
            if l.stable { "yes" } else { "no" },
            l.reduction_text(),
        ));
        let mut lqg = lc[0].1.clone();
        lqg.label = format!("LQG, M = {m}");
        let mut rob = c[0].1.clone();
        rob.label = format!("loop shaping, M = {m}");
        panels.push((format!("LQG at M = {m}"), vec![lqg]));
        panels.push((format!("loop shaping at M = {m}"), vec![rob]));
        rows.push(o);
    }
    grid(
        &dir.join("robust_vs_lqg.png"),
        2,
        "t (D/a_inf)",
        "measured p - mean",
        &panels,
    )?;
    Ok(rows)
}

/// summary.json's `robust`: the design and the regulator at every Mach number.
#[derive(Debug, Clone, Serialize)]
struct RobustSummary<'a> {
    design: DesignSummary<'a>,
    closed_loop: Vec<ClosedRow>,
}

#[derive(Debug, Clone, Serialize)]
struct DesignSummary<'a> {
    b_max: f64,
    b: f64,
    b_unshaped: f64,
    gamma: f64,
    gamma_min: f64,
    weight_gain: f64,
    design_order: usize,
    weight: &'a str,
    nu_gaps: Vec<GapTo>,
    gain_scan: &'a [ScanRow],
    controller_states: usize,
}

/// The nu-gap of an off-design model to the shaped design plant.
#[derive(Debug, Clone, Serialize)]
struct GapTo {
    mach: f64,
    nu_gap: f64,
    max_chordal: f64,
    closed_loop_spectral_radius: f64,
    at_st: f64,
    winding_condition: bool,
    /// Unstable poles of (the design plant, the off-design model).
    unstable_poles: [usize; 2],
}

/// The robust regulator's run at one Mach number.
#[derive(Debug, Clone, Serialize)]
struct ClosedRow {
    mach: f64,
    stable: bool,
    peak_reduction_db: f64,
    time_to_noise: Option<f64>,
    final_rms: f64,
    noise_floor_bound_db: f64,
    peak_reduction_ci95_db: [f64; 2],
    closed_loop_dof: f64,
    segment: usize,
    max_abs_u: f64,
}

/// summary.json's `robust` object.
fn summary<'a>(ch: &'a Chain, c: &'a Chosen, rows: &[Outcome]) -> RobustSummary<'a> {
    let ls = &c.r.ls;
    let nu_gaps = c
        .machs
        .iter()
        .zip(&c.r.others)
        .map(|(&m, o)| {
            let g = &o.gap;
            GapTo {
                mach: m,
                nu_gap: g.value,
                max_chordal: g.max_chordal,
                closed_loop_spectral_radius: o.radius,
                at_st: g.at_hz * ch.st(m),
                winding_condition: g.winding_condition,
                unstable_poles: [g.unstable_poles_p1, g.unstable_poles_p2],
            }
        })
        .collect();
    let closed_loop = rows
        .iter()
        .map(|o| ClosedRow {
            mach: o.mach,
            stable: o.stable,
            peak_reduction_db: o.peak_reduction_db,
            time_to_noise: o.time_to_noise,
            final_rms: o.final_rms,
            noise_floor_bound_db: o.noise_floor_bound_db,
            peak_reduction_ci95_db: o.peak_reduction_ci95_db,
            closed_loop_dof: o.closed_loop_dof,
            segment: o.segment,
            max_abs_u: o.max_abs_u,
        })
        .collect();
    RobustSummary {
        design: DesignSummary {
            b_max: ls.b_max(),
            b: ls.b,
            b_unshaped: ls.b_unshaped,
            gamma: ls.gamma,
            gamma_min: ls.gamma_min,
            weight_gain: c.gain,
            design_order: c.order,
            weight: ch.s.robust_weight.as_str(),
            nu_gaps,
            gain_scan: &c.scan,
            controller_states: ls.controller.n_states(),
        },
        closed_loop,
    }
}

/// Stage `robust`: the loop-shaping regulator designed on the design model
/// with the actuator, switched on at every Mach number beside the LQG.
pub(crate) fn robust(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.robust {
        return Ok(StageResult {
            summary: nothing(),
            markdown: "Not run: `robust = false` in `[reproduce]`.".into(),
            files: Vec::new(),
        });
    }
    let model = ModelFile::read(dir.join(ch.files.design_model(Pass::Final)))?;
    let weight =
        ch.s.robust_weight
            .system(ch.sample_dt)
            .context("[reproduce] robust_weight")?;
    let c = choose(ch, dir, &model, &weight)?;
    robust_controller_file(
        &c.r.ls,
        &options(ch, &weight, c.gain),
        &c.weight_text,
        c.design_name.clone(),
        &model,
    )
    .write(dir.join(ch.files.robust()))?;
    run_branches(ch, dir)?;
    let mut md = design_md(ch, &c);
    let rows = compare_md(ch, dir, &mut md)?;
    md.push_str(&format!(
        "\nBoth regulators switched on at t = {} on the limit cycle; the same measures as \
         the stages `closed_loop_design`, `closed_loop_mach` and `spectra`.\n\nFiles: {}, \
         robust_vs_lqg.png, runs/robust-M*/probes.h5",
        ch.s.open_t + ch.s.lqg_t_on,
        ch.files.robust()
    ));
    Ok(StageResult {
        summary: keyed("robust", summary(ch, &c, &rows))?,
        markdown: md,
        files: vec![ch.files.robust(), "robust_vs_lqg.png".into()],
    })
}
