//! Stage `envelope_dns`: each family regulator switched on in the DNS at every grid
//! Mach number it claims, from the open-loop limit cycle as the closed-loop stages
//! (on at `lqg_t_on`, `closed_t` long, the actuator in the loop), judged
//! as they are (stable at the noise level, peak reduction and its 95%
//! interval). With `envelope_between` (the default), also at the Mach number
//! halfway between each two neighbouring grid points, with the regulator
//! that claims the lower one: no model there, so no certificate, only the
//! DNS.

use super::super::super::Chain;
use super::super::super::files::run_names;
use super::super::super::runs::{Run, Start};
use super::super::closed::outcome_of;
use super::super::results::keyed;
use super::results::{FamilyFile, read_as};
use super::{FAMILY_JSON, not_run};
use crate::workflow::chains::StageResult;
use anyhow::Result;
use serde::Serialize;
use std::path::Path;

/// Every claim of the family: (regulator file, its design Mach, the
/// claimed Mach, whether it is certified there).
fn claims(dir: &Path) -> Result<Vec<Claim>> {
    let fam: FamilyFile = read_as(dir, FAMILY_JSON)?;
    let mut todo: Vec<Claim> = Vec::new();
    for r in &fam.regulators {
        for &m in &r.claims {
            todo.push((
                r.file.clone(),
                r.design_mach,
                m,
                r.certified_machs.iter().any(|c| (c - m).abs() < 1e-9),
            ));
        }
    }
    Ok(todo)
}

type Claim = (String, f64, f64, bool);

/// One regulator's DNS run at one Mach number (summary.json's `envelope.dns`).
#[derive(Debug, Clone, Serialize)]
struct DnsRow {
    mach: f64,
    regulator: String,
    certified: bool,
    stable: bool,
    peak_reduction_db: f64,
    peak_reduction_ci95_db: [f64; 2],
    time_to_noise: Option<f64>,
    final_rms_over_noise_std: f64,
    between_grid_points: bool,
    run: String,
}

/// summary.json's `envelope` of this stage.
#[derive(Debug, Clone, Serialize)]
struct DnsSummary {
    dns: Vec<DnsRow>,
}

/// The Mach number halfway between each two neighbouring claims, with the
/// lower one's regulator (not certified: there is no model there).
fn between(todo: &[Claim]) -> Vec<Claim> {
    let mut sorted = todo.to_vec();
    sorted.sort_by(|a, b| a.2.total_cmp(&b.2));
    sorted
        .windows(2)
        .map(|w| {
            // Rounded to 1e-6 so that 0.425 is named M0.425.
            let mid = ((w[0].2 + w[1].2) * 0.5 * 1e6).round() / 1e6;
            (w[0].0.clone(), w[0].1, mid, false)
        })
        .collect()
}

pub(crate) fn envelope_dns(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.envelope || !ch.s.robust {
        return Ok(not_run());
    }
    let mut todo = claims(dir)?;
    let mids = if ch.s.envelope_between {
        between(&todo)
    } else {
        Vec::new()
    };
    // The limit cycle at each halfway Mach number, and its record for the
    // peak reduction (as at the grid points).
    let machs: Vec<f64> = mids.iter().map(|c| c.2).collect();
    super::models::open_runs(ch, dir, &machs)?;
    todo.extend(mids.iter().cloned());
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
        let mid = mids.iter().any(|c| c.2 == *m);
        md.push_str(&format!(
            "| {m} | {file} | {} | {} | {} | {} | {:.2} |\n",
            match (mid, *cert) {
                (true, _) => "between (no model)",
                (false, true) => "yes",
                (false, false) => "no",
            },
            if o.stable { "yes" } else { "no" },
            o.reduction_text(),
            o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
            o.final_rms_over_noise_std
        ));
        rows.push(DnsRow {
            mach: *m,
            regulator: file.clone(),
            certified: *cert,
            stable: o.stable,
            peak_reduction_db: o.peak_reduction_db,
            peak_reduction_ci95_db: o.peak_reduction_ci95_db,
            time_to_noise: o.time_to_noise,
            final_rms_over_noise_std: o.final_rms_over_noise_std,
            between_grid_points: mid,
            run: ch.files.record_name(&run),
        });
    }
    md.push_str(&format!(
        "\nEach on at t = {} of a branch from the open-loop limit cycle, {} long; the measures \
         of the closed-loop stages. The Mach numbers between grid points have their own \
         open-loop run and no model: the lower neighbour's regulator, checked in the DNS only.",
        ch.s.lqg_t_on, ch.s.closed_t
    ));
    Ok(StageResult {
        summary: keyed("envelope", DnsSummary { dns: rows })?,
        markdown: md,
        files: Vec::new(),
    })
}
