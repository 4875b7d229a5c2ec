//! Stage 9: off-design identification in the LQG loop and the nu-gap to
//! the design model.

use super::super::cases::Shape;
use super::super::runs::{Run, Start};
use super::super::{Chain, Pass, forcing_std, lqg_options, mach_label, run_names};
use super::closed::{TABLE_HEAD, fmt_outcome_row, outcome};
use super::model::id_spec;
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::stability_margin;
use crate::workflow::pipelines::identify::identify;
use anyhow::Result;
use cavity_control::StateSpace;
use cavity_control::lqg;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap;
use serde::Serialize;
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

/// The forcing runs in the LQG loop at the off-design Mach numbers where
/// it held (OCID needs a stabilizer): (run, not held).
fn forcing_runs(ch: &Chain, dir: &Path, std: f64) -> Result<(Vec<f64>, Vec<f64>)> {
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
            c.forcing = Some(ch.forcing(&[(std, 31)], ch.s.nugap_t, Shape::Bands));
            Ok(Run {
                name: run_name(m),
                case: ch.case_for(m, ch.s.nugap_t, Some(c)),
                start: Start::Initial(ch.checkpoint(dir, &run_names::closed(m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)?;
    Ok((ok, skipped))
}

fn run_name(m: f64) -> String {
    format!("nugap-{}", mach_label(m))
}

/// The design loop: the design model with the actuator, and the LQG.
struct DesignLoop {
    plant: StateSpace,
    controller: StateSpace,
}

/// An off-design model, identified and compared with the design model.
struct OffDesign {
    mach: f64,
    sys: StateSpace,
    file: String,
    gap: OffDesignGap,
    md: String,
}

/// How far an off-design model is from the design model (the summary's
/// `nu_gap.models` entry).
#[derive(Debug, Clone, Serialize)]
struct OffDesignGap {
    mach: f64,
    nu_gap: f64,
    max_chordal: f64,
    at_st: f64,
    winding_condition: bool,
    winding_number: i64,
    /// Unstable poles of (the off-design model, the design model).
    unstable_poles: [usize; 2],
    lqg_closed_loop_spectral_radius: f64,
    /// (St, growth rate) of each unstable pole of the off-design model.
    unstable_pole_st: Vec<[f64; 2]>,
    model_file: String,
}

/// The nu-gap between two of the models (the summary's `nu_gap.pairs`).
#[derive(Debug, Clone, Serialize)]
struct Pair {
    machs: [f64; 2],
    nu_gap: f64,
    max_chordal: f64,
    winding_condition: bool,
}

/// A Mach number whose record did not identify, and why.
#[derive(Debug, Clone, Serialize)]
struct Failed {
    mach: f64,
    error: String,
}

/// Stage `nu_gap`'s column of summary.json's `closed_loop` rows.
#[derive(Debug, Clone, Serialize)]
struct GapRow {
    nu_gap: Option<f64>,
}

/// summary.json's `nu_gap`.
#[derive(Debug, Clone, Serialize)]
struct NuGapSummary<'a> {
    stability_margin_b: f64,
    models: Vec<&'a OffDesignGap>,
    pairs: Vec<Pair>,
    not_identified: Vec<f64>,
    identification_failed: Vec<Failed>,
}

/// Stage `nu_gap`'s summary fragment.
#[derive(Debug, Clone, Serialize)]
struct Summary<'a> {
    closed_loop: Vec<GapRow>,
    nu_gap: NuGapSummary<'a>,
}

/// Identifies the off-design model at `m` from its forcing record and
/// compares it with the design loop. A short off-design record may not
/// identify (OCID's Markov recursion can diverge on it): then the error,
/// and the chain goes on, as for a Mach number the regulator does not hold.
fn off_design(
    ch: &Chain,
    dir: &Path,
    m: f64,
    std: f64,
    dl: &DesignLoop,
) -> Result<std::result::Result<OffDesign, String>> {
    let name = run_name(m);
    let ts = ch.record(dir, &name)?;
    let source = ch.files.record_name(&name);
    let spec = id_spec(
        ch,
        &source,
        ch.s.id_skip,
        ch.s.observer_order,
        ch.s.nugap_order,
    );
    let file = ch.files.off_design_model(m);
    let id = match identify(&ts, &spec) {
        Ok(v) => v,
        Err(e) => {
            // A model of an earlier pass must not stand in for this one:
            // stage `robust` takes every model file it finds.
            let _ = std::fs::remove_file(dir.join(&file));
            return Ok(Err(format!("{e:#}")));
        }
    };
    id.write(&dir.join(&file))?;
    let (r, rel, method) = (id.model, id.relative_residual, id.route.method());
    let g = nugap::nu_gap(&r.sys, &dl.plant)?;
    // The regulator with the off-design model: the loop the DNS ran.
    let rho = r.sys.feedback(&dl.controller, -1.0)?.spectral_radius()?;
    let md = format!(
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
    );
    let gap = OffDesignGap {
        mach: m,
        nu_gap: g.value,
        max_chordal: g.max_chordal,
        at_st: g.at_hz * ch.st(m),
        winding_condition: g.winding_condition,
        winding_number: g.winding_number,
        unstable_poles: [g.unstable_poles_p1, g.unstable_poles_p2],
        lqg_closed_loop_spectral_radius: rho,
        unstable_pole_st: unstable_st(&r.sys, ch.st(m))?,
        model_file: file.clone(),
    };
    Ok(Ok(OffDesign {
        mach: m,
        sys: r.sys,
        file,
        gap,
        md,
    }))
}

/// The nu-gap of every pair of models (the design model with the actuator
/// first), as summary rows and markdown lines.
fn pairs(all: &[(f64, StateSpace)], md: &mut String) -> Result<Vec<Pair>> {
    let mut pairs = Vec::new();
    for i in 0..all.len() {
        for j in i + 1..all.len() {
            let g = nugap::nu_gap(&all[i].1, &all[j].1)?;
            pairs.push(Pair {
                machs: [all[i].0, all[j].0],
                nu_gap: g.value,
                max_chordal: g.max_chordal,
                winding_condition: g.winding_condition,
            });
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
    Ok(pairs)
}

/// The chordal distance of each model to the design model against
/// frequency (nu_gap_chordal.png).
fn chordal_figure(
    ch: &Chain,
    dir: &Path,
    models: &[OffDesign],
    design_la: &StateSpace,
) -> Result<String> {
    let nyq = 0.5 / ch.sample_dt;
    let f: Vec<f64> = (1..=1500).map(|i| nyq * i as f64 / 1500.0).collect();
    let mut curves = Vec::new();
    for o in models {
        let k = nugap::chordal_distance(&o.sys, design_la, &f)?;
        let st = ch.st(o.mach);
        curves.push(Curve::new(
            format!("M = {} against the design model", o.mach),
            f.iter().map(|v| v * st).collect(),
            k,
        ));
    }
    let name = "nu_gap_chordal.png".to_string();
    lines(
        &dir.join(&name),
        "chordal distance to the design model (actuator included)",
        "St = f L / U (of each model's Mach number)",
        "kappa",
        true,
        false,
        &curves,
    )?;
    Ok(name)
}

/// Stage `nu_gap`: off-design identification in the LQG loop and the
/// nu-gap of each model to the design model.
pub(crate) fn nu_gap(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let std = forcing_std(ch, dir)?;
    let design = ModelFile::read(dir.join(ch.files.design_model(Pass::Final)))?;
    let d = lqg::design(&design.sys, &lqg_options(ch))?;
    let b = stability_margin(&d.plant, &d.controller)?;
    let dl = DesignLoop {
        plant: ch.actuator()?.series(&design.sys)?,
        controller: d.controller,
    };
    let (ok, skipped) = forcing_runs(ch, dir, std)?;
    let mut md = String::new();
    let mut models: Vec<OffDesign> = Vec::new();
    let mut failed: Vec<Failed> = Vec::new();
    for &m in &ok {
        match off_design(ch, dir, m, std, &dl)? {
            Ok(o) => {
                md.push_str(&o.md);
                models.push(o);
            }
            Err(e) => {
                md.push_str(&format!(
                    "M = {m}: not identified: OCID + ERA failed on its {} time units of record \
                     ({e}).\n\n",
                    ch.s.nugap_t
                ));
                failed.push(Failed { mach: m, error: e });
            }
        }
    }
    let mut all = vec![(ch.design_mach, dl.plant.clone())];
    all.extend(models.iter().map(|o| (o.mach, o.sys.clone())));
    let pairs = pairs(&all, &mut md)?;
    let mut files: Vec<String> = models.iter().map(|o| o.file.clone()).collect();
    if !models.is_empty() {
        files.push(chordal_figure(ch, dir, &models, &dl.plant)?);
    }
    for m in &skipped {
        md.push_str(&format!(
            "M = {m}: not identified: the regulator does not stabilize this Mach number (stage \
             `closed_loop_mach`), and OCID needs a stabilized loop.\n\n"
        ));
    }
    md.push_str(&format!(
        "Generalized stability margin of the design loop b = {b:.3}: a plant within nu-gap b of \
         the design model is stabilized by the regulator for certain.\n\n"
    ));
    let gap_at = |m: f64| models.iter().find(|o| o.mach == m).map(|o| o.gap.nu_gap);
    let rows: Vec<GapRow> =
        ch.s.machs
            .iter()
            .map(|&m| GapRow { nu_gap: gap_at(m) })
            .collect();
    let mut table = String::from(TABLE_HEAD);
    for &m in &ch.s.machs {
        let (mut o, _) = outcome(ch, dir, m)?;
        o.nu_gap = gap_at(m);
        table.push_str(&fmt_outcome_row(&o));
    }
    md.push_str(&table);
    let summary = Summary {
        closed_loop: rows,
        nu_gap: NuGapSummary {
            stability_margin_b: b,
            models: models.iter().map(|o| &o.gap).collect(),
            pairs,
            not_identified: skipped,
            identification_failed: failed,
        },
    };
    Ok(StageResult {
        summary: serde_json::to_value(summary)?,
        markdown: md,
        files,
    })
}
