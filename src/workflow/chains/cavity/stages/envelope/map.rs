//! Stage `envelope_map`: the nu-gap map of the envelope's models (plain and weighted
//! with the stage `robust` weight), the margin b(P_i, K) of the chain's
//! regulators with every model, and the measured uncertainty per point.

use super::super::super::Chain;
use super::super::super::files::Pass;
use super::super::results::keyed;
use super::results::{ChainMargins, MarginAt, ModelsFile, Uncertainty, read_as};
use super::{MODELS_JSON, not_run, stage10_weight};
use crate::plot::heat_map;
use crate::workflow::chains::StageResult;
use anyhow::{Context, Result};
use cavity_control::StateSpace;
use cavity_control::certificate::{margin, weighted_nu_gap};
use cavity_control::controller_io::ControllerFile;
use cavity_control::loop_shaping::parse_weight;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap::nu_gap;
use serde::Serialize;
use std::path::Path;

/// summary.json's `envelope` of this stage.
#[derive(Debug, Clone, Serialize)]
struct MapSummary<'a> {
    nu_gap: NuGapMap<'a>,
    uncertainty: Vec<Uncertainty>,
    chain_regulators: Vec<ChainMargins>,
}

/// The nu-gap of every pair of the models, plain and weighted.
#[derive(Debug, Clone, Serialize)]
struct NuGapMap<'a> {
    machs: Vec<f64>,
    plain: Vec<Vec<f64>>,
    weighted: Vec<Vec<f64>>,
    weight: &'a str,
    unstable_poles: Vec<usize>,
}

/// One identified point of the grid.
pub(crate) struct Point {
    pub(crate) mach: f64,
    pub(crate) model: StateSpace,
    pub(crate) held_out: StateSpace,
    pub(crate) large: StateSpace,
    pub(crate) model_file: String,
    pub(crate) unstable: usize,
}

/// The identified points of stage `envelope_models` (those with a model).
pub(crate) fn points(dir: &Path) -> Result<Vec<Point>> {
    let j: ModelsFile = read_as(dir, MODELS_JSON)?;
    let mut out = Vec::new();
    for r in &j.models {
        let Some(f) = &r.fit else { continue };
        let model = ModelFile::read(dir.join(&f.model_file))?.sys;
        out.push(Point {
            mach: r.mach,
            unstable: model.poles()?.iter().filter(|p| p.norm() > 1.0).count(),
            held_out: ModelFile::read(dir.join(&f.held_out_model_file))?.sys,
            large: ModelFile::read(dir.join(&f.large_model_file))?.sys,
            model,
            model_file: f.model_file.clone(),
        });
    }
    Ok(out)
}

/// The stage `robust` weight at its chosen gain, at the chain's dt.
pub(crate) fn weight(ch: &Chain, dir: &Path) -> Result<(StateSpace, String)> {
    let (gain, text) = stage10_weight(ch, dir)?;
    let w = parse_weight(&text, ch.sample_dt).context("[reproduce] robust_weight")?;
    Ok((w.scaled(gain), format!("{gain} x ({text})")))
}

/// The symmetric matrix of `gap` over every pair (0 on the diagonal).
fn matrix(pts: &[Point], gap: impl Fn(&Point, &Point) -> Result<f64>) -> Result<Vec<Vec<f64>>> {
    let n = pts.len();
    let mut m = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in i + 1..n {
            let g = gap(&pts[i], &pts[j])?;
            m[i][j] = g;
            m[j][i] = g;
        }
    }
    Ok(m)
}

fn md_matrix(labels: &[String], m: &[Vec<f64>]) -> String {
    let mut s = format!(
        "| | {} |\n|---|{}\n",
        labels.join(" | "),
        "---|".repeat(labels.len())
    );
    for (l, row) in labels.iter().zip(m) {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:.3}")).collect();
        s.push_str(&format!("| {l} | {} |\n", cells.join(" | ")));
    }
    s
}

pub(crate) fn envelope_map(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.envelope || !ch.s.robust {
        return Ok(not_run());
    }
    let pts = points(dir)?;
    let (w, wtext) = weight(ch, dir)?;
    let labels: Vec<String> = pts.iter().map(|p| format!("M {}", p.mach)).collect();
    let plain = matrix(&pts, |a, b| Ok(nu_gap(&a.model, &b.model)?.value))?;
    let weighted = matrix(&pts, |a, b| {
        Ok(weighted_nu_gap(&a.model, &b.model, &w)?.value)
    })?;
    let mut files = Vec::new();
    if !pts.is_empty() {
        heat_map(
            &dir.join("envelope_nu_gap.png"),
            "nu-gap between the envelope's models",
            &labels,
            &plain,
        )?;
        heat_map(
            &dir.join("envelope_nu_gap_weighted.png"),
            &format!("nu-gap of the shaped models P W, W = {wtext}"),
            &labels,
            &weighted,
        )?;
        files.extend([
            "envelope_nu_gap.png".to_string(),
            "envelope_nu_gap_weighted.png".to_string(),
        ]);
    }
    let unc = uncertainty(&pts, &w)?;
    let margins = chain_margins(ch, dir, &pts)?;
    let mut md = format!(
        "nu-gap of every pair of the envelope's models (`envelope_nu_gap.png`), and of the \
         shaped models P W with the stage `robust` weight W = {wtext} (`envelope_nu_gap_weighted.png`): \
         the loop sees the plant only through P W Ks, so that is the distance the margin b(P W, \
         Ks) is compared with.\n\nPlain:\n\n{}\nWeighted:\n\n{}\n",
        md_matrix(&labels, &plain),
        md_matrix(&labels, &weighted)
    );
    md.push_str(&margins_md(&pts, &unc, &margins));
    md.push_str(&format!("\nFiles: {}", files.join(", ")));
    Ok(StageResult {
        summary: keyed(
            "envelope",
            MapSummary {
                nu_gap: NuGapMap {
                    machs: pts.iter().map(|p| p.mach).collect(),
                    plain,
                    weighted,
                    weight: &wtext,
                    unstable_poles: pts.iter().map(|p| p.unstable).collect(),
                },
                uncertainty: unc,
                chain_regulators: margins,
            },
        )?,
        markdown: md,
        files,
    })
}

/// The measured uncertainty at each point: the nu-gap, plain and weighted,
/// between its model and its held-out record's.
fn uncertainty(pts: &[Point], w: &StateSpace) -> Result<Vec<Uncertainty>> {
    pts.iter()
        .map(|p| -> Result<Uncertainty> {
            let g = nu_gap(&p.model, &p.held_out)?;
            let gw = weighted_nu_gap(&p.model, &p.held_out, w)?;
            Ok(Uncertainty {
                mach: p.mach,
                nu_gap: g.value,
                weighted_nu_gap: gw.value,
                winding_condition: g.winding_condition,
                weighted_winding_condition: gw.winding_condition,
                unstable_poles: p.unstable,
            })
        })
        .collect()
}

/// b(P_i, K) of the chain's regulators (loop shaping, LQG) with every model.
fn chain_margins(ch: &Chain, dir: &Path, pts: &[Point]) -> Result<Vec<ChainMargins>> {
    let mut margins = Vec::new();
    for file in [ch.files.robust(), ch.files.lqg(Pass::Final)] {
        let k = ControllerFile::read(dir.join(&file))?.controller;
        let by_mach = pts
            .iter()
            .map(|p| -> Result<MarginAt> {
                Ok(MarginAt {
                    mach: p.mach,
                    b: margin(&p.model, &k)?,
                    closed_loop_spectral_radius: p.model.feedback(&k, -1.0)?.spectral_radius()?,
                })
            })
            .collect::<Result<_>>()?;
        margins.push(ChainMargins {
            regulator: file,
            by_mach,
        });
    }
    Ok(margins)
}

/// The table of unstable poles, uncertainty and margins per point.
fn margins_md(pts: &[Point], unc: &[Uncertainty], margins: &[ChainMargins]) -> String {
    let mut md = String::from("| M | unstable poles | uncertainty nu-gap (plain / weighted) |");
    for m in margins {
        md.push_str(&format!(" b with {} |", m.regulator));
    }
    md.push_str(&format!(
        "\n|---|---|---|{}\n",
        "---|".repeat(margins.len())
    ));
    for (i, p) in pts.iter().enumerate() {
        md.push_str(&format!(
            "| {} | {} | {:.3} / {:.3} |",
            p.mach, p.unstable, unc[i].nu_gap, unc[i].weighted_nu_gap
        ));
        for m in margins {
            md.push_str(&format!(" {:.3} |", m.by_mach[i].b));
        }
        md.push('\n');
    }
    md
}
