//! Stage 10 (issue 13): the H-infinity loop-shaping regulator on the design
//! model with the actuator, its margin against the off-design models of
//! stage 9 in the nu-gap, and the regulator switched on at every Mach number
//! beside the LQG.

use super::super::runs::{Run, Start};
use super::super::{Chain, closed_name, mach_label, open_name};
use super::closed::{Outcome, outcome_of};
use crate::plot::grid;
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::robust_controller_file;
use anyhow::{Context, Result};
use cavity_control::StateSpace;
use cavity_control::loop_shaping::{self, LoopShaping, LoopShapingOptions};
use cavity_control::lqg::Actuator;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap::{self, NuGap};
use serde_json::{Value, json};
use std::path::Path;

pub(crate) fn robust_file(ch: &Chain) -> String {
    format!("robust-{}.h5", ch.s.orders[1])
}

fn robust_name(m: f64) -> String {
    format!("robust-{}", mach_label(m))
}

/// One trial weight gain: the design and its gaps to the off-design models
/// (each already actuator + flow, as identified in the actuated loop).
struct Trial {
    gain: f64,
    ls: LoopShaping,
    gaps: Vec<(f64, NuGap)>,
}

impl Trial {
    fn largest_gap(&self) -> f64 {
        self.gaps.iter().map(|(_, g)| g.value).fold(0.0, f64::max)
    }
    /// What the scan maximizes: the achieved margin b. Not b minus the
    /// largest gap: at a small weight gain both vanish (the plants all look
    /// like zero), so that score peaked at the smallest gain on the tiny
    /// chain, b = 0.001, a regulator that did not hold the DNS.
    fn score(&self) -> f64 {
        self.ls.b
    }
}

fn trial(
    model: &StateSpace,
    weight: &StateSpace,
    gain: f64,
    ch: &Chain,
    others: &[(f64, StateSpace)],
) -> Result<Trial> {
    let [wn, zeta, k] = ch.s.actuator;
    let opt = LoopShapingOptions {
        weight: Some(weight.scaled(gain)),
        gamma_factor: ch.s.robust_gamma_factor,
        actuator: Some(Actuator { wn, zeta, k }),
    };
    let ls = loop_shaping::design(model, &opt)?;
    let mut gaps = Vec::new();
    for (m, p) in others {
        let shaped = ls.weight.series(p)?;
        gaps.push((*m, nugap::nu_gap(&ls.shaped, &shaped)?));
    }
    Ok(Trial { gain, ls, gaps })
}

/// The spectral radius of `controller`'s loop (u = uw - uf) with the
/// stage-9 model at Mach number m (actuator + flow).
fn radius_with(controller: &StateSpace, others: &[(f64, StateSpace)], m: f64) -> Result<f64> {
    let (_, p) = others
        .iter()
        .find(|(mm, _)| *mm == m)
        .context("no stage-9 model at that Mach number")?;
    Ok(p.feedback(controller, -1.0)?.spectral_radius()?)
}

pub(crate) fn robust(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.robust {
        return Ok(StageResult {
            summary: json!({}),
            markdown: "Not run: `robust = false` in `[reproduce]`.".into(),
            files: Vec::new(),
        });
    }
    let n = ch.s.orders[1];
    let model_name = format!("model-{n}.h5");
    let model = ModelFile::read(dir.join(&model_name))?;
    let weight = loop_shaping::parse_weight(&ch.s.robust_weight, ch.sample_dt)
        .context("[reproduce] robust_weight")?;
    let mut others = Vec::new();
    for &m in &ch.s.nugap_machs {
        let f = dir.join(format!("model-{}-{}.h5", mach_label(m), ch.s.nugap_order));
        if f.is_file() {
            others.push((m, ModelFile::read(&f)?.sys));
        }
    }
    // The weight's gain: the largest achieved margin b.
    let mut best: Option<Trial> = None;
    let mut scan = Vec::new();
    for &g in &ch.s.robust_gains {
        match trial(&model.sys, &weight, g, ch, &others) {
            Ok(t) => {
                scan.push(json!({"gain": g, "b": t.ls.b, "b_max": t.ls.b_max(), "largest_nu_gap": t.largest_gap()}));
                if best.as_ref().is_none_or(|b| t.score() > b.score()) {
                    best = Some(t);
                }
            }
            Err(e) => scan.push(json!({"gain": g, "error": e.to_string()})),
        }
    }
    let t = best.context("[reproduce] robust_gains: no gain gave a loop-shaping design")?;
    let [wn, zeta, k] = ch.s.actuator;
    let opt = LoopShapingOptions {
        weight: Some(t.ls.weight.clone()),
        gamma_factor: ch.s.robust_gamma_factor,
        actuator: Some(Actuator { wn, zeta, k }),
    };
    let weight_text = format!("{} x ({})", t.gain, ch.s.robust_weight);
    robust_controller_file(&t.ls, &opt, &weight_text, model_name.clone(), &model)
        .write(dir.join(robust_file(ch)))?;

    let runs =
        ch.s.machs
            .iter()
            .map(|&m| -> Result<Run> {
                Ok(Run {
                    name: robust_name(m),
                    case: ch.case_for(
                        m,
                        ch.s.closed_t,
                        Some(ch.actuated_control(dir, &robust_file(ch), ch.s.lqg_t_on)?),
                    ),
                    start: Start::Initial(ch.checkpoint(dir, &open_name(m))?),
                })
            })
            .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)?;

    let mut rows: Vec<Outcome> = Vec::new();
    let mut panels = Vec::new();
    let mut md = format!(
        "H-infinity loop shaping (normalized coprime factors, discrete time) on {model_name} with \
         the actuator, weight {weight_text} (the gain k chosen from {} values for the largest \
         achieved b), gamma = {} gamma_min: gamma_min {:.3} \
         (b_max {:.3}), achieved b = {:.3} on the shaped plant ({:.3} unshaped); a \
         {}-state regulator.\n\n",
        ch.s.robust_gains.len(),
        ch.s.robust_gamma_factor,
        t.ls.gamma_min,
        t.ls.b_max(),
        t.ls.b,
        t.ls.b_unshaped,
        t.ls.controller.n_states()
    );
    for (m, g) in &t.gaps {
        md.push_str(&format!(
            "- M = {m}: nu-gap {:.3} to the shaped design plant (largest chordal distance {:.3} \
             at St {:.3}; winding condition {}; unstable poles {} (design) and {} (M = {m})): {}; \
             the regulator's loop with that model has spectral radius {:.4}\n",
            g.value,
            g.max_chordal,
            g.at_hz * ch.st(*m),
            if g.winding_condition {
                "holds"
            } else {
                "fails"
            },
            g.unstable_poles_p1,
            g.unstable_poles_p2,
            if g.value < t.ls.b {
                "within b, stabilized for certain"
            } else {
                "beyond b, not guaranteed"
            },
            radius_with(&t.ls.controller, &others, *m)?
        ));
    }
    md.push_str(
        "\n| M | robust: stable | peak reduction (dB) | time to noise | final RMS | LQG: stable | peak reduction (dB) |\n|---|---|---|---|---|---|---|\n",
    );
    for &m in &ch.s.machs {
        let (o, c) = outcome_of(ch, dir, m, &robust_name(m))?;
        let (l, lc) = outcome_of(ch, dir, m, &closed_name(m))?;
        md.push_str(&format!(
            "| {m} | {} | {:.1} | {} | {:.3e} ({:.2} noise std) | {} | {:.1} |\n",
            if o.stable { "yes" } else { "no" },
            o.peak_reduction_db,
            o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
            o.final_rms,
            o.final_rms_over_noise_std,
            if l.stable { "yes" } else { "no" },
            l.peak_reduction_db,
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
    md.push_str(&format!(
        "\nBoth regulators switched on at t = {} on the limit cycle; the same measures as \
         stages 6-8.\n\nFiles: {}, robust_vs_lqg.png, runs/robust-M*/probes.h5",
        ch.s.open_t + ch.s.lqg_t_on,
        robust_file(ch)
    ));
    let gaps: Vec<Value> = t
        .gaps
        .iter()
        .map(|(m, g)| -> Result<Value> {
            Ok(
                json!({"mach": m, "nu_gap": g.value, "max_chordal": g.max_chordal,
                   "closed_loop_spectral_radius": radius_with(&t.ls.controller, &others, *m)?,
                   "at_st": g.at_hz * ch.st(*m), "winding_condition": g.winding_condition,
                   "unstable_poles": [g.unstable_poles_p1, g.unstable_poles_p2]}),
            )
        })
        .collect::<Result<_>>()?;
    let closed: Vec<Value> = rows
        .iter()
        .map(|o| {
            json!({"mach": o.mach, "stable": o.stable, "peak_reduction_db": o.peak_reduction_db,
                   "time_to_noise": o.time_to_noise, "final_rms": o.final_rms,
                   "noise_floor_bound_db": o.noise_floor_bound_db, "max_abs_u": o.max_abs_u})
        })
        .collect();
    Ok(StageResult {
        summary: json!({"robust": {
            "design": {"b_max": t.ls.b_max(), "b": t.ls.b, "b_unshaped": t.ls.b_unshaped,
                       "gamma": t.ls.gamma, "gamma_min": t.ls.gamma_min, "weight_gain": t.gain,
                       "weight": ch.s.robust_weight, "nu_gaps": gaps, "gain_scan": scan,
                       "controller_states": t.ls.controller.n_states()},
            "closed_loop": closed,
        }}),
        markdown: md,
        files: vec![robust_file(ch), "robust_vs_lqg.png".into()],
    })
}
