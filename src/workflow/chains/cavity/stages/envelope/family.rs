//! Stage `envelope_family`: the certified family, from the models alone (no DNS result at
//! a test point enters the design).
//!
//! - Candidates: one loop-shaping regulator per point's model, with the
//!   stage `robust` weight at each gain of `envelope_gains`; a candidate counts
//!   only if its loop holds the point's large model too (as stage `robust`'s).
//! - Certificate (`cavity_control::certificate::certify`): at point i, the
//!   loop with the point's model is stable and b(P_i W, Ks) exceeds the
//!   measured uncertainty delta_nu(P_i W, P'_i W), P'_i the held-out model.
//! - Each candidate keeps the gain that certifies the most points (then the
//!   largest least margin over uncertainty); the family is the fewest
//!   candidates covering every certifiable point (exhaustive up to
//!   `envelope_max_regulators`, greedy beyond).
//! - Every grid Mach number is assigned a family regulator for the DNS
//!   check: the certifying one with the most margin to spare; where none
//!   certifies, the one with the largest margin on that model, or (no
//!   model) the one designed nearest.

use super::super::super::Chain;
use super::super::results::keyed;
use super::map::{Point, points};
use super::{FAMILY_JSON, grid, not_run, stage10_weight, write_json_file};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::robust_controller_file;
use anyhow::{Context, Result};
use cavity_control::StateSpace;
use cavity_control::certificate::{
    Certificate, Shaped, certified_set, certify, cover, least_spare, weighted_nu_gap,
};
use cavity_control::loop_shaping::{LoopShaping, LoopShapingOptions, design, parse_weight};
use cavity_control::model_io::ModelFile;
use serde::Serialize;
use std::path::Path;

/// envelope_family.json (stage `envelope_dns` reads its regulators back as
/// `results::FamilyFile`).
#[derive(Debug, Clone, Serialize)]
struct FamilyOut {
    regulators: Vec<MemberRow>,
    uncertifiable_machs: Vec<Uncertifiable>,
    candidates: Vec<CandidateRow>,
    cover_exact: bool,
    max_regulators: usize,
}

/// A family member: its file, design, certificates and DNS claims.
#[derive(Debug, Clone, Serialize)]
struct MemberRow {
    file: String,
    design_mach: f64,
    weight_gain: f64,
    b: f64,
    b_max: f64,
    gamma_min: f64,
    controller_states: usize,
    certified_machs: Vec<f64>,
    claims: Vec<f64>,
    by_mach: Vec<CertRow>,
}

/// A member's certificate at one point.
#[derive(Debug, Clone, Serialize)]
struct CertRow {
    mach: f64,
    stable: bool,
    closed_loop_spectral_radius: f64,
    b: f64,
    b_unshaped: f64,
    uncertainty: f64,
    certified: bool,
}

/// A candidate and the points it certifies.
#[derive(Debug, Clone, Serialize)]
struct CandidateRow {
    design_mach: f64,
    weight_gain: f64,
    b: f64,
    certified_machs: Vec<f64>,
}

/// A grid Mach number no candidate certifies, and why.
#[derive(Debug, Clone, Serialize)]
struct Uncertifiable {
    mach: f64,
    evidence: Evidence,
}

/// Why no candidate certifies a point: with a model, its unstable poles,
/// the least uncertainty any gain measures and the largest margin of any
/// candidate; without one, only the reason.
#[derive(Debug, Clone, Serialize)]
struct Evidence {
    #[serde(skip_serializing_if = "Option::is_none")]
    unstable_poles: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    least_uncertainty_over_gains: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    largest_margin_of_any_candidate: Option<f64>,
    why: &'static str,
}

/// One candidate: a design at one point and gain, certified where it is.
struct Candidate {
    at: usize,
    gain: f64,
    ls: LoopShaping,
    certs: Vec<Certificate>,
}

impl Candidate {
    fn certified(&self) -> Vec<bool> {
        certified_set(&self.certs)
    }
    fn count(&self) -> usize {
        self.certs.iter().filter(|c| c.certified).count()
    }
    fn spare(&self) -> f64 {
        least_spare(&self.certs)
    }
}

fn options(w: &StateSpace, gamma_factor: f64) -> LoopShapingOptions {
    LoopShapingOptions {
        weight: Some(w.clone()),
        gamma_factor,
        actuator: None,
    }
}

/// The best gain's design at point `at` (None: no gain gave a design that
/// holds the large model).
fn candidate(
    ch: &Chain,
    pts: &[Point],
    at: usize,
    gains: &[(f64, StateSpace, Vec<f64>)],
) -> Result<Option<Candidate>> {
    let mut best: Option<Candidate> = None;
    for (g, w, unc) in gains {
        let Ok(ls) = design(&pts[at].model, &options(w, ch.s.robust_gamma_factor)) else {
            continue;
        };
        if pts[at]
            .large
            .feedback(&ls.controller, -1.0)?
            .spectral_radius()?
            >= 1.0
        {
            continue;
        }
        let k = Shaped {
            regulator: ls.controller.clone(),
            weight: ls.weight.clone(),
            shaped_controller: ls.shaped_controller.clone(),
        };
        let certs = pts
            .iter()
            .zip(unc)
            .map(|(p, &u)| certify(&p.model, &k, u))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let c = Candidate {
            at,
            gain: *g,
            ls,
            certs,
        };
        let better = best
            .as_ref()
            .is_none_or(|b| (c.count(), c.spare()) > (b.count(), b.spare()));
        if better {
            best = Some(c);
        }
    }
    Ok(best)
}

/// The DNS assignment of every grid Mach number: the certifying family
/// member with the most margin to spare; where none certifies, a member
/// whose loop with the model is stable (largest margin), else the candidate
/// with the largest margin there joins the family; with no model, the
/// member designed nearest. Returns the family (candidate indices), each
/// member's claims, and the uncertifiable points with their evidence.
fn assign(
    ch: &Chain,
    pts: &[Point],
    cands: &[Candidate],
    gains: &[(f64, StateSpace, Vec<f64>)],
    mut family: Vec<usize>,
) -> (Vec<usize>, Vec<Vec<f64>>, Vec<Uncertifiable>) {
    let mut pick_of = Vec::new();
    let mut uncertifiable = Vec::new();
    for &m in &grid(ch) {
        let Some(i) = pts.iter().position(|p| (p.mach - m).abs() < 1e-9) else {
            uncertifiable.push(Uncertifiable {
                mach: m,
                evidence: Evidence {
                    unstable_poles: None,
                    least_uncertainty_over_gains: None,
                    largest_margin_of_any_candidate: None,
                    why: "no model at this Mach number (stage `envelope_models`)",
                },
            });
            pick_of.push((m, None));
            continue;
        };
        let spare = |c: usize| cands[c].certs[i].margin - cands[c].certs[i].uncertainty;
        let b = |c: usize| cands[c].certs[i].margin;
        if let Some(c) = family
            .iter()
            .copied()
            .filter(|&c| cands[c].certs[i].certified)
            .max_by(|&a, &c| spare(a).total_cmp(&spare(c)))
        {
            pick_of.push((m, Some(c)));
            continue;
        }
        uncertifiable.push(Uncertifiable {
            mach: m,
            evidence: evidence(pts, i, cands, gains),
        });
        let stable_member = family
            .iter()
            .copied()
            .filter(|&c| cands[c].certs[i].stable)
            .max_by(|&a, &c| b(a).total_cmp(&b(c)));
        let c = stable_member.or_else(|| {
            (0..cands.len())
                .filter(|&c| cands[c].certs[i].stable)
                .max_by(|&a, &c| b(a).total_cmp(&b(c)))
        });
        if let Some(c) = c
            && !family.contains(&c)
        {
            family.push(c);
        }
        pick_of.push((m, c));
    }
    fill_nearest(pts, cands, &mut family, &mut pick_of);
    let claims = family
        .iter()
        .map(|&c| {
            pick_of
                .iter()
                .filter(|(_, p)| *p == Some(c))
                .map(|(m, _)| *m)
                .collect()
        })
        .collect();
    (family, claims, uncertifiable)
}

/// Why no candidate certifies point `i`: its unstable poles, the least
/// uncertainty any gain measures, the largest margin of any candidate.
fn evidence(
    pts: &[Point],
    i: usize,
    cands: &[Candidate],
    gains: &[(f64, StateSpace, Vec<f64>)],
) -> Evidence {
    let best_b = cands.iter().map(|c| c.certs[i].margin).fold(0.0, f64::max);
    Evidence {
        unstable_poles: Some(pts[i].unstable),
        least_uncertainty_over_gains: Some(gains.iter().map(|g| g.2[i]).fold(1.0, f64::min)),
        largest_margin_of_any_candidate: Some(best_b),
        why: if best_b <= 0.0 {
            "no candidate's loop with this model is stable"
        } else {
            "the margin b(P W, Ks) of every candidate is at most the measured uncertainty"
        },
    }
}

/// Points with no model, or no stable loop anywhere, get the member
/// designed nearest (a candidate designed nearest if the family is still
/// empty), which joins the family.
fn fill_nearest(
    pts: &[Point],
    cands: &[Candidate],
    family: &mut Vec<usize>,
    pick_of: &mut [(f64, Option<usize>)],
) {
    for (m, pick) in pick_of.iter_mut() {
        if pick.is_none() {
            let pool: Vec<usize> = if family.is_empty() {
                (0..cands.len()).collect()
            } else {
                family.clone()
            };
            let d = |c: usize| (pts[cands[c].at].mach - *m).abs();
            *pick = pool.into_iter().min_by(|&a, &c| d(a).total_cmp(&d(c)));
            if let Some(c) = *pick
                && !family.contains(&c)
            {
                family.push(c);
            }
        }
    }
}

/// Each gain's weight and the uncertainty it measures at every point.
fn gain_weights(
    ch: &Chain,
    pts: &[Point],
    base: &StateSpace,
) -> Result<Vec<(f64, StateSpace, Vec<f64>)>> {
    ch.s.envelope_gains
        .iter()
        .map(|&g| -> Result<(f64, StateSpace, Vec<f64>)> {
            let w = base.scaled(g);
            let unc = pts
                .iter()
                .map(|p| Ok(weighted_nu_gap(&p.model, &p.held_out, &w)?.value))
                .collect::<Result<Vec<f64>>>()?;
            Ok((g, w, unc))
        })
        .collect()
}

/// Writes a family member's regulator file; its summary row and table row.
fn write_member(
    ch: &Chain,
    dir: &Path,
    pts: &[Point],
    c: &Candidate,
    claims: &[f64],
    (base, wtext): (&StateSpace, &str),
) -> Result<(MemberRow, String, String)> {
    let p = &pts[c.at];
    let file = ch.files.envelope_regulator(p.mach);
    let model = ModelFile::read(dir.join(&p.model_file))?;
    let w = base.scaled(c.gain);
    robust_controller_file(
        &c.ls,
        &options(&w, ch.s.robust_gamma_factor),
        &format!("{} x ({wtext})", c.gain),
        p.model_file.clone(),
        &model,
    )
    .write(dir.join(&file))?;
    let certified: Vec<f64> = pts
        .iter()
        .zip(&c.certs)
        .filter(|(_, x)| x.certified)
        .map(|(p, _)| p.mach)
        .collect();
    let md = format!(
        "| {} | {:.3} | {:.3} | {:?} | {:?} |\n",
        p.mach, c.gain, c.ls.b, certified, claims
    );
    let row = MemberRow {
        file: file.clone(),
        design_mach: p.mach,
        weight_gain: c.gain,
        b: c.ls.b,
        b_max: c.ls.b_max(),
        gamma_min: c.ls.gamma_min,
        controller_states: c.ls.controller.n_states(),
        certified_machs: certified,
        claims: claims.to_vec(),
        by_mach: pts
            .iter()
            .zip(&c.certs)
            .map(|(p, x)| cert_row(p, x))
            .collect(),
    };
    Ok((row, md, file))
}

fn cert_row(p: &Point, c: &Certificate) -> CertRow {
    CertRow {
        mach: p.mach,
        stable: c.stable,
        closed_loop_spectral_radius: c.spectral_radius,
        b: c.margin,
        b_unshaped: c.margin_unshaped,
        uncertainty: c.uncertainty,
        certified: c.certified,
    }
}

pub(crate) fn envelope_family(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.envelope || !ch.s.robust {
        return Ok(not_run());
    }
    let pts = points(dir)?;
    let (_, wtext) = stage10_weight(ch, dir)?;
    let base = parse_weight(&wtext, ch.sample_dt).context("[reproduce] robust_weight")?;
    let gains = gain_weights(ch, &pts, &base)?;
    let cands: Vec<Candidate> = (0..pts.len())
        .map(|i| candidate(ch, &pts, i, &gains))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    let sets: Vec<Vec<bool>> = cands.iter().map(Candidate::certified).collect();
    let score: Vec<f64> = cands.iter().map(Candidate::spare).collect();
    let fam = cover(&sets, &score, ch.s.envelope_max_regulators)?;
    let (chosen, claims, uncertifiable) = assign(ch, &pts, &cands, &gains, fam.chosen.clone());
    let family: Vec<&Candidate> = chosen.iter().map(|&c| &cands[c]).collect();

    let mut regs = Vec::new();
    let mut files = vec![FAMILY_JSON.to_string()];
    let mut md = format!(
        "Candidates: a loop-shaping regulator on each point's model (weight k x ({wtext}), k from \
         {} values, gamma = {} gamma_min), certified at a point when its loop with the point's \
         model is stable and b(P W, Ks) exceeds the weighted nu-gap between the model and the \
         held-out record's. Family: the fewest candidates covering every certifiable point ({}).\n\n\
         | design M | k | b (own) | certified at | DNS claims |\n|---|---|---|---|---|\n",
        ch.s.envelope_gains.len(),
        ch.s.robust_gamma_factor,
        if fam.exact { "exhaustive" } else { "greedy" }
    );
    for (c, cl) in family.iter().zip(&claims) {
        let (row, line, file) = write_member(ch, dir, &pts, c, cl, (&base, &wtext))?;
        md.push_str(&line);
        regs.push(row);
        files.push(file);
    }
    if !uncertifiable.is_empty() {
        md.push_str("\nUncertifiable:\n\n");
        for u in &uncertifiable {
            // As JSON with sorted keys, as the file has it.
            let evidence = serde_json::to_value(&u.evidence)?;
            md.push_str(&format!("- M = {}: {evidence}\n", u.mach));
        }
    }
    let candidates = cands
        .iter()
        .map(|c| CandidateRow {
            design_mach: pts[c.at].mach,
            weight_gain: c.gain,
            b: c.ls.b,
            certified_machs: pts
                .iter()
                .zip(&c.certs)
                .filter(|(_, x)| x.certified)
                .map(|(p, _)| p.mach)
                .collect(),
        })
        .collect();
    let out = serde_json::to_value(FamilyOut {
        regulators: regs,
        uncertifiable_machs: uncertifiable,
        candidates,
        cover_exact: fam.exact,
        max_regulators: ch.s.envelope_max_regulators,
    })?;
    write_json_file(dir, FAMILY_JSON, &out)?;
    md.push_str(&format!("\nFiles: {}", files.join(", ")));
    Ok(StageResult {
        summary: keyed("envelope", &out)?,
        markdown: md,
        files,
    })
}
