//! Stage `envelope_dns`: each family regulator switched on in the DNS at every grid
//! Mach number it claims, from the open-loop limit cycle as the closed-loop stages
//! (on at `lqg_t_on`, `closed_t` long, the actuator in the loop), judged
//! as they are (stable at the noise level, peak reduction and its 95%
//! interval).

use super::super::super::Chain;
use super::super::super::files::run_names;
use super::super::super::runs::{Run, Start};
use super::super::closed::outcome_of;
use super::{FAMILY_JSON, not_run, read_json_file};
use crate::workflow::chains::StageResult;
use anyhow::{Context, Result};
use serde_json::{Value, json};
use std::path::Path;

/// Every claim of the family: (regulator file, its design Mach, the
/// claimed Mach, whether it is certified there).
fn claims(dir: &Path) -> Result<Vec<Claim>> {
    let fam = read_json_file(dir, FAMILY_JSON)?;
    let regs = fam["regulators"]
        .as_array()
        .context("envelope_family.json: regulators")?;
    let mut todo: Vec<Claim> = Vec::new();
    for r in regs {
        let file = r["file"].as_str().context("a regulator without a file")?;
        let design = r["design_mach"]
            .as_f64()
            .context("a regulator without a design_mach")?;
        let certified: Vec<f64> = r["certified_machs"]
            .as_array()
            .map(|v| v.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        for m in r["claims"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(Value::as_f64)
        {
            todo.push((
                file.to_string(),
                design,
                m,
                certified.iter().any(|c| (c - m).abs() < 1e-9),
            ));
        }
    }
    Ok(todo)
}

type Claim = (String, f64, f64, bool);

pub(crate) fn envelope_dns(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.envelope || !ch.s.robust {
        return Ok(not_run());
    }
    let todo = claims(dir)?;
    let runs = todo
        .iter()
        .map(|(file, design, m, _)| -> Result<Run> {
            Ok(Run {
                name: run_names::envelope_check(*design, *m),
                case: ch.case_for(
                    *m,
                    ch.s.closed_t,
                    Some(ch.actuated_control(dir, file, ch.s.lqg_t_on)?),
                ),
                start: Start::Initial(ch.checkpoint(dir, &run_names::open(*m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)?;
    let mut rows = Vec::new();
    let mut md = String::from(
        "| M | regulator | certified | stable | peak reduction (dB, 95% interval) | time to noise | final RMS / noise std |\n|---|---|---|---|---|---|---|\n",
    );
    let mut sorted = todo.clone();
    sorted.sort_by(|a, b| a.2.total_cmp(&b.2));
    for (file, design, m, cert) in &sorted {
        let run = run_names::envelope_check(*design, *m);
        let (o, _) = outcome_of(ch, dir, *m, &run)?;
        md.push_str(&format!(
            "| {m} | {file} | {} | {} | {} | {} | {:.2} |\n",
            if *cert { "yes" } else { "no" },
            if o.stable { "yes" } else { "no" },
            o.reduction_text(),
            o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
            o.final_rms_over_noise_std
        ));
        rows.push(
            json!({"mach": m, "regulator": file, "certified": cert, "stable": o.stable,
            "peak_reduction_db": o.peak_reduction_db,
            "peak_reduction_ci95_db": o.peak_reduction_ci95_db,
            "time_to_noise": o.time_to_noise,
            "final_rms_over_noise_std": o.final_rms_over_noise_std,
            "run": ch.files.record_name(&run)}),
        );
    }
    md.push_str(&format!(
        "\nEach on at t = {} of a branch from the open-loop limit cycle, {} long; the measures \
         of the closed-loop stages.",
        ch.s.lqg_t_on, ch.s.closed_t
    ));
    Ok(StageResult {
        summary: json!({"envelope": {"dns": rows}}),
        markdown: md,
        files: Vec::new(),
    })
}
