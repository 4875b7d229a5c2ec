//! Stage 9: off-design identification in the LQG loop and the nu-gap to
//! the design model.

use super::super::cases::Shape;
use super::super::runs::{Run, Start};
use super::super::{Chain, Pass, forcing_std, lqg_options, mach_label, run_names};
use super::closed::{TABLE_HEAD, fmt_outcome_row, outcome};
use super::model::{plant_markov, write_model};
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::stability_margin;
use crate::workflow::pipelines::identify;
use crate::workflow::pipelines::record::{col, sensor_rows};
use anyhow::Result;
use cavity_control::StateSpace;
use cavity_control::era::Order;
use cavity_control::lqg;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;

/// The Strouhal numbers and growth rates (per D/a_inf) of a model's poles
/// outside the unit circle: which unstable modes a nu-gap compares.
fn unstable_st(sys: &StateSpace, st_per_freq: f64) -> Result<Vec<[f64; 2]>> {
    let dt = sys.dt;
    Ok(sys
        .poles()?
        .iter()
        .filter(|p| p.norm() > 1.0 && p.im >= 0.0)
        .map(|p| {
            [
                p.arg() / (2.0 * std::f64::consts::PI * dt) * st_per_freq,
                p.norm().ln() / dt,
            ]
        })
        .collect())
}

pub(crate) fn nu_gap(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let std = forcing_std(ch, dir)?;
    let design = ModelFile::read(dir.join(ch.files.design_model(Pass::Final)))?;
    let design_la = ch.actuator()?.series(&design.sys)?;
    let d = lqg::design(&design.sys, &lqg_options(ch))?;
    let b = stability_margin(&d.plant, &d.controller)?;
    // Identify where the regulator held the loop (OCID needs a stabilizer).
    let mut ok = Vec::new();
    let mut skipped = Vec::new();
    for &m in ch.s.nugap_machs.iter().filter(|m| ch.s.machs.contains(m)) {
        let (o, _) = outcome(ch, dir, m)?;
        if o.stable {
            ok.push(m)
        } else {
            skipped.push(m)
        }
    }
    let runs = ok
        .iter()
        .map(|&m| -> Result<Run> {
            let mut c = ch.lqg_control(dir, ch.s.nugap_lqg_t_on)?;
            c.insert(
                "forcing".into(),
                toml::Value::Table(ch.forcing(&[(std, 31)], ch.s.nugap_t, Shape::Bands)),
            );
            Ok(Run {
                name: format!("nugap-{}", mach_label(m)),
                case: ch.case_for(m, ch.s.nugap_t, Some(c)),
                start: Start::Initial(ch.checkpoint(dir, &run_names::closed(m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)?;
    let mut gaps = BTreeMap::new();
    let mut md = String::new();
    let mut detail = Vec::new();
    let mut models: Vec<(f64, StateSpace)> = Vec::new();
    let mut failed: Vec<Value> = Vec::new();
    for &m in &ok {
        let name = format!("nugap-{}", mach_label(m));
        let ts = ch.record(dir, &name)?;
        let fit = sensor_rows(&ts, ch.samples(ch.s.id_skip));
        let y_mean = col(&fit, "y").iter().sum::<f64>() / fit.y.nrows() as f64;
        // A short off-design record may not identify (OCID's Markov recursion
        // can diverge on it): that Mach number is reported without a model
        // and the chain goes on, as for one the regulator does not hold.
        let identified = plant_markov(ch, &fit, ch.s.observer_order, ch.s.n_markov).and_then(
            |(markov, rel, method)| {
                let r = identify::model(&markov, ch.sample_dt, Order::Fixed(ch.s.nugap_order))?;
                Ok((markov, rel, method, r))
            },
        );
        let file = ch.files.off_design_model(m);
        let (markov, rel, method, r) = match identified {
            Ok(v) => v,
            Err(e) => {
                // A model of an earlier pass must not stand in for this one:
                // stage 11 takes every model file it finds.
                let _ = std::fs::remove_file(dir.join(&file));
                md.push_str(&format!(
                    "M = {m}: not identified: OCID + ERA failed on its {} time units of record \
                     ({e:#}).\n\n",
                    ch.s.nugap_t
                ));
                failed.push(json!({"mach": m, "error": format!("{e:#}")}));
                continue;
            }
        };
        write_model(
            &dir.join(&file),
            &r,
            &markov,
            method,
            &ch.files.record_name(&name),
            y_mean,
            ch.s.observer_order,
        )?;
        let g = nugap::nu_gap(&r.sys, &design_la)?;
        gaps.insert(format!("{m}"), g.value);
        // The regulator with the off-design model: the loop the DNS ran.
        let rho = r.sys.feedback(&d.controller, -1.0)?.spectral_radius()?;
        md.push_str(&format!(
            "M = {m}: {method} in the LQG loop ({} time units, forcing std {std:e}, relative \
             residual {rel:.3}), ERA at {} states (actuator and flow): nu-gap to the design \
             model with the actuator {:.3} (largest chordal distance {:.3} at St {:.3}, winding \
             condition {}; unstable poles {} at M = {m} and {} in the design model); the \
             regulator's loop with this model has spectral radius {rho:.4}.\n\n",
            ch.s.nugap_t,
            ch.s.nugap_order,
            g.value,
            g.max_chordal,
            g.at_hz * ch.st(m),
            g.winding(),
            g.unstable_poles_p1,
            g.unstable_poles_p2,
        ));
        detail.push(
            json!({"mach": m, "nu_gap": g.value, "max_chordal": g.max_chordal,
            "at_st": g.at_hz * ch.st(m), "winding_condition": g.winding_condition,
            "winding_number": g.winding_number,
            "unstable_poles": [g.unstable_poles_p1, g.unstable_poles_p2],
            "lqg_closed_loop_spectral_radius": rho,
            "unstable_pole_st": unstable_st(&r.sys, ch.st(m))?,
            "model_file": file}),
        );
        models.push((m, r.sys.clone()));
    }
    // Every pair (design model with the actuator included), and the chordal
    // distance of each model to the design model against frequency.
    let mut all = vec![(ch.design_mach, design_la.clone())];
    all.extend(models.iter().cloned());
    let mut pairs = Vec::new();
    for i in 0..all.len() {
        for j in i + 1..all.len() {
            let g = nugap::nu_gap(&all[i].1, &all[j].1)?;
            pairs.push(json!({"machs": [all[i].0, all[j].0], "nu_gap": g.value,
                "max_chordal": g.max_chordal, "winding_condition": g.winding_condition}));
            md.push_str(&format!(
                "- nu-gap between the M = {} and M = {} models: {:.3} (largest chordal distance \
                 {:.3}, winding condition {})\n",
                all[i].0,
                all[j].0,
                g.value,
                g.max_chordal,
                g.winding()
            ));
        }
    }
    if !pairs.is_empty() {
        md.push('\n');
    }
    let mut files = Vec::new();
    if !models.is_empty() {
        let nyq = 0.5 / ch.sample_dt;
        let f: Vec<f64> = (1..=1500).map(|i| nyq * i as f64 / 1500.0).collect();
        let mut curves = Vec::new();
        for (m, sys) in &models {
            let k = nugap::chordal_distance(sys, &design_la, &f)?;
            let st = ch.st(*m);
            curves.push(Curve::new(
                format!("M = {m} against the design model"),
                f.iter().map(|v| v * st).collect(),
                k,
            ));
        }
        lines(
            &dir.join("nu_gap_chordal.png"),
            "chordal distance to the design model (actuator included)",
            "St = f L / U (of each model's Mach number)",
            "kappa",
            true,
            false,
            &curves,
        )?;
        files.push("nu_gap_chordal.png".to_string());
    }
    for m in &skipped {
        md.push_str(&format!(
            "M = {m}: not identified: the regulator does not stabilize this Mach number (stage \
             7), and OCID needs a stabilized loop.\n\n"
        ));
    }
    md.push_str(&format!(
        "Generalized stability margin of the design loop b = {b:.3}: a plant within nu-gap b of \
         the design model is stabilized by the regulator for certain.\n\n"
    ));
    let rows: Vec<Value> =
        ch.s.machs
            .iter()
            .map(|m| json!({"nu_gap": gaps.get(&format!("{m}"))}))
            .collect();
    let mut table = String::from(TABLE_HEAD);
    for &m in &ch.s.machs {
        let (mut o, _) = outcome(ch, dir, m)?;
        o.nu_gap = gaps.get(&format!("{m}")).copied();
        table.push_str(&fmt_outcome_row(&o));
    }
    md.push_str(&table);
    Ok(StageResult {
        summary: json!({"closed_loop": rows, "nu_gap": {"stability_margin_b": b, "models": detail, "pairs": pairs, "not_identified": skipped, "identification_failed": failed}}),
        markdown: md,
        files: detail
            .iter()
            .filter_map(|d| d["model_file"].as_str().map(str::to_string))
            .chain(files)
            .collect(),
    })
}
