//! Stage `envelope`: where a loop-shaping regulator holds along the length
//! sweep. At every length of `nugap_mm`, two models are identified in the
//! design LQG's loop, from independent forcing records (seeds 31 and 32);
//! their nu-gap, plain and weighted with the loop-shaping weight, is the
//! measured uncertainty there. A loop-shaping regulator designed on each
//! length's model (weight k, every k of `envelope_gains`) is certified at
//! a length when its loop with that model is stable and b(P W, Ks) exceeds
//! the uncertainty. The family is the fewest regulators whose certified
//! sets cover every certifiable length; each member is then switched on
//! from the limit cycle in the simulated tube at every length it claims.

use super::super::outcome::outcome;
use super::super::{Chain, controller_of, forcing_std};
use super::sweep::identify_at;
use crate::plot::heat_map;
use crate::workflow::chains::StageResult;
use anyhow::Result;
use cavity_control::StateSpace;
use cavity_control::certificate::{
    Certificate, Shaped, certified_set, certify, cover, least_spare, weighted_nu_gap,
};
use cavity_control::controller_io::ControllerFile;
use cavity_control::controllers::LtiController;
use cavity_control::loop_shaping::{LoopShaping, LoopShapingOptions, design, parse_weight};
use cavity_control::nugap::nu_gap;
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// The held-out record's forcing seed (the identification's is 31).
const HELD_OUT_SEED: u64 = 32;

/// A length's two models.
struct Point {
    length_mm: f64,
    model: StateSpace,
    held_out: StateSpace,
}

/// A loop-shaping regulator designed at one length, and its certificate at
/// every length.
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

fn options(w: &StateSpace) -> LoopShapingOptions {
    LoopShapingOptions {
        weight: Some(w.clone()),
        gamma_factor: GAMMA_FACTOR,
        actuator: None,
    }
}

/// gamma = 1.1 gamma_min, the cavity chain's default.
const GAMMA_FACTOR: f64 = 1.1;

/// The gains k of the weight tried: 10^-3 to 10^2, 4 per decade.
fn gains() -> Vec<f64> {
    (0..=20)
        .map(|i| 10f64.powf(-3.0 + 0.25 * i as f64))
        .collect()
}

/// Both models at every length, identified in the design LQG's loop.
fn points(ch: &Chain, dir: &Path) -> Result<Vec<Point>> {
    let k = controller_of(dir, ch.s.orders[1])?;
    let std = forcing_std(dir)?;
    ch.s.nugap_mm
        .par_iter()
        .map(|&l| {
            Ok(Point {
                length_mm: l,
                model: identify_at(ch, &k, std, l, 31)?,
                held_out: identify_at(ch, &k, std, l, HELD_OUT_SEED)?,
            })
        })
        .collect()
}

/// The best gain's design at length `at`: most lengths certified, then the
/// most margin to spare (None: no gain gave a loop that holds its model).
fn candidate(
    pts: &[Point],
    at: usize,
    weights: &[(f64, StateSpace, Vec<f64>)],
) -> Result<Option<Candidate>> {
    let mut best: Option<Candidate> = None;
    for (g, w, unc) in weights {
        let Ok(ls) = design(&pts[at].model, &options(w)) else {
            continue;
        };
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
        if !certs[at].stable {
            continue;
        }
        let c = Candidate {
            at,
            gain: *g,
            ls,
            certs,
        };
        if best
            .as_ref()
            .is_none_or(|b| (c.count(), c.spare()) > (b.count(), b.spare()))
        {
            best = Some(c);
        }
    }
    Ok(best)
}

/// Each gain's weight and the uncertainty it measures at every length.
fn weights(ch: &Chain, pts: &[Point]) -> Result<Vec<(f64, StateSpace, Vec<f64>)>> {
    let base = parse_weight("1", ch.dt())?;
    gains()
        .into_iter()
        .map(|g| -> Result<(f64, StateSpace, Vec<f64>)> {
            let w = base.scaled(g);
            let unc = pts
                .iter()
                .map(|p| Ok(weighted_nu_gap(&p.model, &p.held_out, &w)?.value))
                .collect::<Result<Vec<f64>>>()?;
            Ok((g, w, unc))
        })
        .collect()
}

/// Every length's member for the simulated check: the certifying member
/// with the most margin to spare, else the member designed nearest.
fn claims(pts: &[Point], cands: &[Candidate], family: &[usize]) -> Vec<Option<usize>> {
    (0..pts.len())
        .map(|i| {
            let spare = |c: usize| cands[c].certs[i].margin - cands[c].certs[i].uncertainty;
            let near = |c: usize| (pts[cands[c].at].length_mm - pts[i].length_mm).abs();
            family
                .iter()
                .copied()
                .filter(|&c| cands[c].certs[i].certified)
                .max_by(|&a, &b| spare(a).total_cmp(&spare(b)))
                .or_else(|| {
                    family
                        .iter()
                        .copied()
                        .min_by(|&a, &b| near(a).total_cmp(&near(b)))
                })
        })
        .collect()
}

/// A length's simulated check: the regulator that claims it (none: no
/// family member does), certified there or not, and how its loop did.
#[derive(Debug, Clone, Serialize)]
struct SimRow {
    length_mm: f64,
    regulator: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    certified: Option<bool>,
    #[serde(flatten)]
    check: Option<SimCheck>,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct SimCheck {
    stable: bool,
    rms_reduction_db: f64,
    time_to_noise: Option<f64>,
    max_voltage: f64,
}

/// A family member's row: its design, where it is certified and what it
/// claims, and its certificate at every length.
#[derive(Debug, Clone, Serialize)]
struct Member {
    file: String,
    design_mm: f64,
    weight_gain: f64,
    b: f64,
    gamma_min: f64,
    certified_mm: Vec<f64>,
    claims_mm: Vec<f64>,
    by_length: Vec<CertAt>,
}

#[derive(Debug, Clone, Copy, Serialize)]
struct CertAt {
    length_mm: f64,
    stable: bool,
    b: f64,
    b_unshaped: f64,
    uncertainty: f64,
    certified: bool,
}

/// The measured uncertainty at a length, plain and weighted with the first
/// family member's weight (none without a family).
#[derive(Debug, Clone, Copy, Serialize)]
struct LengthUncertainty {
    length_mm: f64,
    nu_gap: f64,
    weighted_nu_gap: Option<f64>,
    weight_gain: Option<f64>,
}

/// A length no family member certifies, and why.
#[derive(Debug, Clone, Serialize)]
struct Uncertifiable {
    length_mm: f64,
    evidence: Evidence,
}

/// Fields in alphabetical order, as the summary's text shows them.
#[derive(Debug, Clone, Serialize)]
struct Evidence {
    largest_margin_of_any_candidate: f64,
    least_uncertainty_over_gains: f64,
    why: &'static str,
}

/// A value as the summary's JSON writes it (890.0, [750.0], null), for the
/// tables.
fn js<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("a summary value serializes")
}

/// The family member `c` switched on from the limit cycle at length `l`.
fn check(ch: &Chain, c: &Candidate, l: f64) -> Result<SimCheck> {
    let mut p = ch.settled(l)?;
    let o = outcome(
        ch,
        &ch.switch_on(&mut p, LtiController::new(c.ls.controller.clone()))?,
    );
    Ok(SimCheck {
        stable: o.stable,
        rms_reduction_db: o.rms_reduction_db,
        time_to_noise: o.time_to_noise,
        max_voltage: o.max_voltage,
    })
}

fn regulator_file(l: f64) -> String {
    format!("envelope-regulator-{l:.0}mm.h5")
}

/// Each length's claiming member switched on in the simulation.
fn simulate(
    ch: &Chain,
    pts: &[Point],
    cands: &[Candidate],
    pick: &[Option<usize>],
) -> Result<Vec<SimRow>> {
    (0..pts.len())
        .into_par_iter()
        .map(|i| -> Result<SimRow> {
            let l = pts[i].length_mm;
            let Some(c) = pick[i] else {
                return Ok(SimRow {
                    length_mm: l,
                    regulator: None,
                    certified: None,
                    check: None,
                });
            };
            Ok(SimRow {
                length_mm: l,
                regulator: Some(regulator_file(pts[cands[c].at].length_mm)),
                certified: Some(cands[c].certs[i].certified),
                check: Some(check(ch, &cands[c], l)?),
            })
        })
        .collect()
}

pub(crate) fn envelope(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let pts = points(ch, dir)?;
    let ws = weights(ch, &pts)?;
    let cands: Vec<Candidate> = (0..pts.len())
        .map(|i| candidate(&pts, i, &ws))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    let sets: Vec<Vec<bool>> = cands.iter().map(Candidate::certified).collect();
    let score: Vec<f64> = cands.iter().map(Candidate::spare).collect();
    let fam = cover(&sets, &score, MAX_REGULATORS)?;
    let mut family = fam.chosen.clone();
    if family.is_empty() && !cands.is_empty() {
        // Nothing certifiable: the candidate certified most widely, so the
        // simulated check still runs a loop-shaping regulator everywhere.
        let rank = |c: usize| (cands[c].count(), score[c]);
        let best = (0..cands.len())
            .max_by(|&a, &b| {
                let ((na, sa), (nb, sb)) = (rank(a), rank(b));
                na.cmp(&nb).then(sa.total_cmp(&sb))
            })
            .unwrap_or(0);
        family.push(best);
    }
    let pick = claims(&pts, &cands, &family);
    let sim = simulate(ch, &pts, &cands, &pick)?;
    let regs = write_family(dir, &pts, &cands, &family, &pick)?;
    let unc = uncertainty(&pts, &ws, &cands, &family)?;
    let uncertifiable: Vec<Uncertifiable> = (0..pts.len())
        .filter(|&i| !family.iter().any(|&c| cands[c].certs[i].certified))
        .map(|i| evidence(&pts, i, &cands, &ws))
        .collect();
    let mut md = markdown(&pts, &regs, &unc, &uncertifiable, &sim, fam.exact);
    let mut files: Vec<String> = regs.iter().map(|r| r.file.clone()).collect();
    let gain = family.first().map_or(1.0, |&c| cands[c].gain);
    let map = nu_gap_map(dir, &pts, &ws, gain)?;
    files.extend([
        "envelope_nu_gap.png".into(),
        "envelope_nu_gap_weighted.png".into(),
    ]);
    md.push_str(&format!(
        "\nThe nu-gap between the lengths' models, plain (`envelope_nu_gap.png`) and of the \
         shaped models P W with the family's weight k = {gain:.3} \
         (`envelope_nu_gap_weighted.png`).\n\nFiles: {}",
        files.join(", ")
    ));
    Ok(StageResult {
        summary: serde_json::to_value(EnvelopeSummary {
            envelope: Envelope {
                lengths_mm: pts.iter().map(|p| p.length_mm).collect(),
                uncertainty: unc,
                regulators: regs,
                uncertifiable_mm: uncertifiable,
                candidates: cands.len(),
                cover_exact: fam.exact,
                simulation: sim,
                nu_gap: map,
            },
        })?,
        markdown: md,
        files,
    })
}

/// The stage's summary: `envelope`.
#[derive(Serialize)]
struct EnvelopeSummary {
    envelope: Envelope,
}

/// The measured uncertainty, the family and its simulated check.
#[derive(Serialize)]
struct Envelope {
    lengths_mm: Vec<f64>,
    uncertainty: Vec<LengthUncertainty>,
    regulators: Vec<Member>,
    uncertifiable_mm: Vec<Uncertifiable>,
    /// Regulators designed and certified.
    candidates: usize,
    /// The cover is the exhaustive search's (not the greedy one's).
    cover_exact: bool,
    simulation: Vec<SimRow>,
    nu_gap: NuGapMap,
}

/// The nu-gap of every pair of lengths' models (symmetric, zero diagonal),
/// plain and of the shaped models P W with the weight's gain.
#[derive(Serialize)]
struct NuGapMap {
    lengths_mm: Vec<f64>,
    plain: Vec<Vec<f64>>,
    weighted: Vec<Vec<f64>>,
    weight_gain: f64,
}

/// The nu-gap of every pair of lengths' models, plain and weighted with
/// the gain `gain`, as a table and as heat maps.
fn nu_gap_map(
    dir: &Path,
    pts: &[Point],
    ws: &[(f64, StateSpace, Vec<f64>)],
    gain: f64,
) -> Result<NuGapMap> {
    let w = &ws
        .iter()
        .find(|x| x.0 == gain)
        .map_or_else(|| ws[0].1.clone(), |x| x.1.clone());
    let n = pts.len();
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
        .collect();
    let gaps: Vec<(f64, f64)> = pairs
        .par_iter()
        .map(|&(i, j)| -> Result<(f64, f64)> {
            let (a, b) = (&pts[i].model, &pts[j].model);
            Ok((nu_gap(a, b)?.value, weighted_nu_gap(a, b, w)?.value))
        })
        .collect::<Result<_>>()?;
    let (mut plain, mut weighted) = (vec![vec![0.0; n]; n], vec![vec![0.0; n]; n]);
    for (&(i, j), &(g, gw)) in pairs.iter().zip(&gaps) {
        (plain[i][j], plain[j][i]) = (g, g);
        (weighted[i][j], weighted[j][i]) = (gw, gw);
    }
    let labels: Vec<String> = pts.iter().map(|p| format!("{:.0}", p.length_mm)).collect();
    heat_map(
        &dir.join("envelope_nu_gap.png"),
        "nu-gap between the lengths' models (mm)",
        &labels,
        &plain,
    )?;
    heat_map(
        &dir.join("envelope_nu_gap_weighted.png"),
        &format!("nu-gap of the shaped models P W, W = {gain:.3} (mm)"),
        &labels,
        &weighted,
    )?;
    Ok(NuGapMap {
        lengths_mm: pts.iter().map(|p| p.length_mm).collect(),
        plain,
        weighted,
        weight_gain: gain,
    })
}

/// The most regulators the cover searches exhaustively (greedy beyond).
const MAX_REGULATORS: usize = 3;

/// Writes the family's regulator files; their summary rows.
fn write_family(
    dir: &Path,
    pts: &[Point],
    cands: &[Candidate],
    family: &[usize],
    pick: &[Option<usize>],
) -> Result<Vec<Member>> {
    let mut regs = Vec::new();
    for &c in family {
        let cand = &cands[c];
        let l = pts[cand.at].length_mm;
        let file = regulator_file(l);
        let text = format!("{} x (1)", cand.gain);
        ControllerFile::from_loop_shaping(
            &cand.ls,
            None,
            GAMMA_FACTOR,
            &text,
            format!("the envelope's model at {l:.0} mm"),
        )
        .write(dir.join(&file))?;
        let at = |f: &dyn Fn(usize) -> bool| -> Vec<f64> {
            (0..pts.len())
                .filter(|&i| f(i))
                .map(|i| pts[i].length_mm)
                .collect()
        };
        regs.push(Member {
            file,
            design_mm: l,
            weight_gain: cand.gain,
            b: cand.ls.b,
            gamma_min: cand.ls.gamma_min,
            certified_mm: at(&|i| cand.certs[i].certified),
            claims_mm: at(&|i| pick[i] == Some(c)),
            by_length: pts
                .iter()
                .zip(&cand.certs)
                .map(|(p, x)| CertAt {
                    length_mm: p.length_mm,
                    stable: x.stable,
                    b: x.margin,
                    b_unshaped: x.margin_unshaped,
                    uncertainty: x.uncertainty,
                    certified: x.certified,
                })
                .collect(),
        });
    }
    Ok(regs)
}

/// The measured uncertainty at each length: plain, and weighted with the
/// first family member's weight.
fn uncertainty(
    pts: &[Point],
    ws: &[(f64, StateSpace, Vec<f64>)],
    cands: &[Candidate],
    family: &[usize],
) -> Result<Vec<LengthUncertainty>> {
    let g = family.first().map(|&c| cands[c].gain);
    let w = g.and_then(|g| ws.iter().find(|x| x.0 == g));
    pts.iter()
        .enumerate()
        .map(|(i, p)| -> Result<LengthUncertainty> {
            Ok(LengthUncertainty {
                length_mm: p.length_mm,
                nu_gap: nu_gap(&p.model, &p.held_out)?.value,
                weighted_nu_gap: w.map(|w| w.2[i]),
                weight_gain: g,
            })
        })
        .collect()
}

/// Why no candidate certifies length `i`.
fn evidence(
    pts: &[Point],
    i: usize,
    cands: &[Candidate],
    ws: &[(f64, StateSpace, Vec<f64>)],
) -> Uncertifiable {
    let best_b = cands.iter().map(|c| c.certs[i].margin).fold(0.0, f64::max);
    Uncertifiable {
        length_mm: pts[i].length_mm,
        evidence: Evidence {
            largest_margin_of_any_candidate: best_b,
            least_uncertainty_over_gains: ws.iter().map(|g| g.2[i]).fold(1.0, f64::min),
            why: if best_b <= 0.0 {
                "no candidate's loop with this model is stable"
            } else {
                "the margin b(P W, Ks) of every candidate is at most the measured uncertainty"
            },
        },
    }
}

fn markdown(
    pts: &[Point],
    regs: &[Member],
    unc: &[LengthUncertainty],
    uncertifiable: &[Uncertifiable],
    sim: &[SimRow],
    exact: bool,
) -> String {
    let cell = |v: Option<f64>| {
        v.filter(|x| x.is_finite())
            .map_or("-".into(), |x| format!("{x:.3}"))
    };
    let mut md = format!(
        "Two models at each length, identified in the design LQG's loop from independent \
         forcing records (seeds 31 and {HELD_OUT_SEED}); a loop-shaping regulator on each \
         length's model (weight k, k from 10^-3 to 10^2), certified at a length when its loop \
         with that model is stable and b(P W, Ks) exceeds the weighted nu-gap between the two \
         models there. Family: the fewest regulators covering every certifiable length ({}).\
         \n\n| regulator | design (mm) | k | b | certified at (mm) | claims (mm) |\n|---|---|---|---|---|---|\n",
        if exact { "exhaustive" } else { "greedy" }
    );
    for r in regs {
        md.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            r.file,
            js(&r.design_mm),
            cell(Some(r.weight_gain)),
            cell(Some(r.b)),
            js(&r.certified_mm),
            js(&r.claims_mm)
        ));
    }
    md.push_str(
        "\n| length (mm) | uncertainty nu-gap (plain / weighted) | regulator | certified | stable in the simulation | rms reduction (dB) |\n|---|---|---|---|---|---|\n",
    );
    for ((p, u), s) in pts.iter().zip(unc).zip(sim) {
        md.push_str(&format!(
            "| {:.0} | {} / {} | {} | {} | {} | {} |\n",
            p.length_mm,
            cell(Some(u.nu_gap)),
            cell(u.weighted_nu_gap),
            s.regulator.as_deref().unwrap_or("none"),
            js(&s.certified),
            js(&s.check.map(|c| c.stable)),
            s.check
                .map(|c| c.rms_reduction_db)
                .filter(|x| x.is_finite())
                .map_or("-".into(), |x| format!("{x:.1}"))
        ));
    }
    if !uncertifiable.is_empty() {
        md.push_str("\nUncertifiable:\n\n");
        for u in uncertifiable {
            md.push_str(&format!("- {} mm: {}\n", js(&u.length_mm), js(&u.evidence)));
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{Value, json};

    /// A length no member claims is its length and a null regulator only;
    /// a claimed one carries its certificate and the simulation's figures
    /// flat beside them, as the summary's readers expect.
    #[test]
    fn simulation_rows_serialize_flat() {
        let none = SimRow {
            length_mm: 750.0,
            regulator: None,
            certified: None,
            check: None,
        };
        assert_eq!(js(&none), r#"{"length_mm":750.0,"regulator":null}"#);
        let some = SimRow {
            length_mm: 890.0,
            regulator: Some("r.h5".into()),
            certified: Some(true),
            check: Some(SimCheck {
                stable: true,
                rms_reduction_db: 55.0,
                time_to_noise: None,
                max_voltage: 0.5,
            }),
        };
        let v: Value = serde_json::to_value(&some).unwrap();
        assert_eq!(v["stable"], json!(true), "{v}");
        assert_eq!(v["certified"], json!(true), "{v}");
        assert_eq!(v["time_to_noise"], Value::Null, "{v}");
        let e = Evidence {
            largest_margin_of_any_candidate: 0.1,
            least_uncertainty_over_gains: 0.2,
            why: "w",
        };
        // The text of the summary's list: keys in the order JSON sorts them.
        assert_eq!(
            js(&e),
            serde_json::to_value(&e).unwrap().to_string(),
            "alphabetical fields"
        );
    }
}
