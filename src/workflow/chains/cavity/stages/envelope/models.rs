//! Stage `envelope_models`: a model at every grid Mach number, identified in the loop of a
//! regulator that holds it, with a held-out record; the unstable modes of
//! each model against the growth of the same tones from rest in the DNS.
//!
//! Per Mach number (resumable: every run is a chain run):
//! 1. the open-loop run to the limit cycle (stage `open_loop`'s where it is the same);
//! 2. the stage `robust` loop-shaping regulator switched on there (stage `robust`'s run
//!    at the design points); where it does not reach the noise level, the
//!    stage `design` LQG (stage `closed_loop_mach`'s run);
//! 3. from the end of the holding run, the identification record (seed 21)
//!    and a held-out one (`validation_seed`, else 41), the holder on (from
//!    `nugap_lqg_t_on`, as stage `nu_gap`'s), with
//!    the final identification's forcing (stage `reidentification`'s designed table with
//!    `refine_forcing = "snr"`, else the bands), `envelope_t` long;
//! 4. OCID + ERA at `orders[0]` and `envelope_order` states on the first,
//!    ERA at `envelope_order` on the held-out one: the Fig. 5 figures of
//!    both models against both records' spectral estimates.

use super::super::super::cases::Shape;
use super::super::super::files::{Pass, run_names};
use super::super::super::runs::{Run, Start};
use super::super::super::settings::RefineForcing;
use super::super::super::{Chain, forcing_std};
use super::super::closed::{closed_runs, outcome_of};
use super::super::model::id_spec;
use super::super::open::{record_end, record_name};
use super::results::{
    Fig5, FiguresOr, Held, HoldEvidence, MachFit, Mode, ModelRow, ModelsFile, Rate, ToneGrowth,
    read_as,
};
use super::{MODELS_JSON, grid, not_run, order, record_t, release_t, write_json_file};
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::fit::{FitBand, estimate, figures};
use crate::workflow::pipelines::identify::{self, identify};
use crate::workflow::pipelines::record::{col, sensor_rows};
use anyhow::Result;
use cavity_control::era::Order;
use cavity_control::growth::{GrowthOptions, tone_growth};
use cavity_control::nugap::nu_gap;
use cavity_control::{StateSpace, TimeSeries};
use std::path::Path;

/// The open-loop runs of the grid, and their continuations for the spectra
/// (named as stage `open_loop`'s, so its runs are reused).
pub(super) fn open_runs(ch: &Chain, dir: &Path, machs: &[f64]) -> Result<()> {
    let runs = machs
        .iter()
        .map(|&m| Run {
            name: run_names::open(m),
            case: ch.case_for(m, ch.s.open_t, None),
            start: Start::Fresh,
        })
        .collect();
    ch.run_all(dir, runs)?;
    let more = machs
        .iter()
        .filter(|&&m| record_name(ch, m) != run_names::open(m))
        .map(|&m| -> Result<Run> {
            Ok(Run {
                name: record_name(ch, m),
                case: ch.case_for(m, record_end(ch), None),
                start: Start::Continue(ch.checkpoint(dir, &run_names::open(m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, more)
}

/// The regulator that holds a Mach number (file, holding run) or None,
/// with the evidence (final RMS over the noise std of each tried).
type Holder = (Option<(String, String)>, HoldEvidence);

/// Which regulator holds each Mach number.
fn holders(ch: &Chain, dir: &Path, machs: &[f64]) -> Result<Vec<Holder>> {
    let runs = machs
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
    ch.run_all(dir, runs)?;
    let mut robust = Vec::new();
    for &m in machs {
        robust.push(outcome_of(ch, dir, m, &run_names::robust(m))?.0);
    }
    let lost: Vec<f64> = machs
        .iter()
        .zip(&robust)
        .filter(|(_, o)| !o.stable)
        .map(|(m, _)| *m)
        .collect();
    closed_runs(ch, dir, &lost)?;
    let mut out = Vec::new();
    for (&m, o) in machs.iter().zip(&robust) {
        let mut ev = HoldEvidence {
            loop_shaping: Held {
                stable: o.stable,
                final_rms_over_noise_std: o.final_rms_over_noise_std,
            },
            lqg: None,
        };
        if o.stable {
            out.push((Some((ch.files.robust(), run_names::robust(m))), ev));
            continue;
        }
        let l = outcome_of(ch, dir, m, &run_names::closed(m))?.0;
        ev.lqg = Some(Held {
            stable: l.stable,
            final_rms_over_noise_std: l.final_rms_over_noise_std,
        });
        let h = l
            .stable
            .then(|| (ch.files.lqg(Pass::Final), run_names::closed(m)));
        out.push((h, ev));
    }
    Ok(out)
}

/// Each held Mach number's flow released from its regulator: open loop
/// from the holding run's end, `envelope_release_t` long.
fn release_runs(ch: &Chain, dir: &Path, machs: &[f64], held: &[Holder]) -> Result<()> {
    let mut runs = Vec::new();
    for (&m, (h, _)) in machs.iter().zip(held) {
        let Some((_, from)) = h else { continue };
        runs.push(Run {
            name: run_names::envelope_release(m),
            case: ch.case_for(m, release_t(ch), None),
            start: Start::Initial(ch.checkpoint(dir, from)?),
        });
    }
    ch.run_all(dir, runs)
}

/// The final identification's forcing: stage `reidentification`'s designed table and std
/// (refine_forcing = "snr"), else the bands at stage `linearity`'s std.
fn forcing_shape(ch: &Chain, dir: &Path) -> Result<(Vec<(f64, f64)>, f64)> {
    let name = ch.files.forcing_design();
    let p = dir.join(&name);
    if ch.s.refine && ch.s.refine_forcing == RefineForcing::Snr && p.is_file() {
        #[derive(serde::Deserialize)]
        struct Table {
            f: Vec<f64>,
            amplitude: Vec<f64>,
        }
        #[derive(serde::Deserialize)]
        struct Summary {
            identification: Identification,
        }
        #[derive(serde::Deserialize)]
        struct Identification {
            forcing_design: Design,
        }
        #[derive(serde::Deserialize)]
        struct Design {
            std: f64,
        }
        let d: Table = read_as(dir, &name)?;
        let table = d.f.into_iter().zip(d.amplitude).collect();
        let s: Summary = read_as(dir, "summary.json")?;
        return Ok((table, s.identification.forcing_design.std));
    }
    Ok((Vec::new(), forcing_std(ch, dir)?))
}

/// The Fig. 5 band at Mach m, at the chain's resolution or the finest the
/// record allows (a segment at most half the record).
fn band_at(ch: &Chain, m: f64, record: f64) -> FitBand {
    let scale = ch.st(m);
    let finest = 2.0 * scale / record;
    FitBand {
        lo: ch.s.fit_st_band[0],
        hi: ch.s.fit_st_band[1],
        resolution: ch.s.fit_st_resolution.max(finest),
        scale,
        min_coherence: ch.s.fit_min_coherence,
    }
}

/// The unstable poles of a model.
fn unstable_modes(sys: &StateSpace, ch: &Chain, m: f64) -> Result<Vec<Mode>> {
    Ok(identify::continuous_poles(sys, ch.sample_dt)?
        .into_iter()
        .filter(|&(_, g)| g > 0.0)
        .map(|(freq, growth_rate)| Mode {
            freq,
            st: freq * ch.st(m),
            growth_rate,
        })
        .collect())
}

/// The growth of the tone at `f` in `y` (none when the record has no
/// exponential stretch), averaged over a window that keeps the other
/// unstable tones out (3 / spacing) and over 4 periods at least. After a
/// release (`skip_window`), the first window is left out: there the held
/// state's stable parts still decay.
fn tone_rate(
    y: &[f64],
    dt: f64,
    f: f64,
    modes: &[Mode],
    skip_window: bool,
) -> Result<Option<Rate>> {
    let spacing = modes
        .iter()
        .map(|o| (o.freq - f).abs())
        .filter(|d| *d > 1e-12)
        .fold(f64::INFINITY, f64::min);
    let window = (4.0 / f).max(3.0 / spacing).min(y.len() as f64 * dt / 4.0);
    let skip = if skip_window {
        ((window / dt).round() as usize).min(y.len())
    } else {
        0
    };
    let opt = GrowthOptions {
        window: Some(window),
        ..GrowthOptions::default()
    };
    Ok(tone_growth(&y[skip..], dt, f, &opt)?.map(|r| Rate {
        rate: r.rate,
        r2: r.r2,
        span: [r.span[0] + skip as f64 * dt, r.span[1] + skip as f64 * dt],
        saturated_amplitude: r.saturated_amplitude,
    }))
}

/// The unstable modes' tones in the DNS at Mach `m`: from rest in the
/// open-loop run, and after the holding regulator is switched off.
fn dns_growth(ch: &Chain, dir: &Path, m: f64, modes: &[Mode]) -> Result<Vec<ToneGrowth>> {
    let open = col(&ch.record(dir, &run_names::open(m))?, "y");
    let released = col(&ch.record(dir, &run_names::envelope_release(m))?, "y");
    modes
        .iter()
        .map(|md| -> Result<ToneGrowth> {
            let rest = tone_rate(&open, ch.sample_dt, md.freq, modes, false)?;
            let release = tone_rate(&released, ch.sample_dt, md.freq, modes, true)?;
            // The release starts near the noise level, far below saturation:
            // its exponential stretch is the longer and cleaner one.
            let best = release.as_ref().or(rest.as_ref()).map(|r| r.rate);
            Ok(ToneGrowth {
                st: md.st,
                freq: md.freq,
                model_growth_rate: md.growth_rate,
                dns_growth_rate: best,
                after_release: release,
                from_rest: rest,
            })
        })
        .collect()
}

/// Identifies one Mach number from its two records.
fn identify_mach(ch: &Chain, dir: &Path, m: f64, std: f64) -> Result<MachFit> {
    let (t, skip) = record_t(ch);
    let [big, _] = ch.s.orders;
    let small = order(ch);
    let p = ch.s.observer_order;
    let record = |held: bool| ch.record(dir, &run_names::envelope_record(m, held));
    let src = |h| ch.files.record_name(&run_names::envelope_record(m, h));
    let (fit_rec, held_rec) = (record(false)?, record(true)?);
    let id = identify(&fit_rec, &id_spec(ch, &src(false), skip, p, big))?;
    let hid = identify(&held_rec, &id_spec(ch, &src(true), skip, p, small))?;
    let (large, model, held_model) = (
        id.model.clone(),
        id.at_order(Order::Fixed(small))?,
        hid.model.clone(),
    );
    id.write(&dir.join(ch.files.envelope_model(m, big, "model")))?;
    id.file_of(&model)
        .write(dir.join(ch.files.envelope_model(m, small, "model")))?;
    hid.write(&dir.join(ch.files.envelope_model(m, small, "heldout")))?;
    let (rel, hrel, method) = (
        id.relative_residual,
        hid.relative_residual,
        id.route.method(),
    );
    // The Fig. 5 estimates on the fitted part of each record.
    let fit = sensor_rows(&fit_rec, ch.samples(skip));
    let held = sensor_rows(&held_rec, ch.samples(skip));
    let band = band_at(ch, m, t - skip);
    let labelled = [
        (format!("{big}"), &large.sys),
        (format!("{small}"), &model.sys),
    ];
    let fig = |ts: &TimeSeries| -> FiguresOr {
        estimate(ts, &band)
            .and_then(|e| figures(&e, &labelled))
            .map_or_else(
                |e| FiguresOr::Error {
                    error: format!("{e:#}"),
                },
                FiguresOr::Figures,
            )
    };
    let modes = unstable_modes(&model.sys, ch, m)?;
    let dns = dns_growth(ch, dir, m, &modes)?;
    let gap = nu_gap(&model.sys, &held_model.sys)?;
    Ok(MachFit {
        method: method.into(),
        relative_residual: rel,
        held_out_relative_residual: hrel,
        record_t: t,
        skip_t: skip,
        forcing_std: std,
        model_file: ch.files.envelope_model(m, small, "model"),
        large_model_file: ch.files.envelope_model(m, big, "model"),
        held_out_model_file: ch.files.envelope_model(m, small, "heldout"),
        fig5: Fig5 {
            identification: fig(&fit),
            held_out: fig(&held),
        },
        unstable_modes: modes,
        dns_growth: dns,
        uncertainty_nu_gap: gap.value,
        uncertainty_winding_condition: gap.winding_condition,
    })
}

/// The identification and held-out records of every held Mach number, in
/// its holder's loop, with the final identification's forcing.
fn forcing_runs(
    ch: &Chain,
    dir: &Path,
    machs: &[f64],
    held: &[Holder],
    forcing: (&[(f64, f64)], f64),
) -> Result<()> {
    let (table, std) = forcing;
    let shape = if table.is_empty() {
        Shape::Bands
    } else {
        Shape::Table(table)
    };
    let (t, _) = record_t(ch);
    let mut runs = Vec::new();
    for (&m, (h, _)) in machs.iter().zip(held) {
        let Some((file, from)) = h else { continue };
        for (held_out, s) in [(false, 21), (true, held_out_seed(ch))] {
            // On at `nugap_lqg_t_on`, as stage `nu_gap`'s forcing runs (an
            // open stretch first: on the tiny case OCID on a regulator-held
            // loop alone overflowed).
            let mut c = ch.actuated_control(dir, file, ch.s.nugap_lqg_t_on)?;
            c.forcing = Some(ch.forcing(&[(std, s)], t, shape));
            runs.push(Run {
                name: run_names::envelope_record(m, held_out),
                case: ch.case_for(m, t, Some(c)),
                start: Start::Initial(ch.checkpoint(dir, from)?),
            });
        }
    }
    ch.run_all(dir, runs)
}

/// The held-out record's forcing seed: `validation_seed`, else 41.
fn held_out_seed(ch: &Chain) -> u64 {
    if ch.s.validation_seed != 0 {
        ch.s.validation_seed
    } else {
        41
    }
}

/// The growth rates of every unstable mode of the rows, by Mach number:
/// (Mach, model, after release, from rest); NaN where the DNS gave none.
fn growth_points(rows: &[ModelRow]) -> Vec<[f64; 4]> {
    let rate = |r: &Option<Rate>| r.as_ref().map_or(f64::NAN, |r| r.rate);
    rows.iter()
        .filter_map(|r| r.fit.as_ref().map(|f| (r.mach, f)))
        .flat_map(|(m, f)| {
            f.dns_growth.iter().map(move |d| {
                [
                    m,
                    d.model_growth_rate,
                    rate(&d.after_release),
                    rate(&d.from_rest),
                ]
            })
        })
        .collect()
}

/// `envelope_growth.png`: the models' unstable poles against the DNS.
fn growth_figure(dir: &Path, rows: &[ModelRow]) -> Result<bool> {
    let g = growth_points(rows);
    if g.is_empty() {
        return Ok(false);
    }
    let curve = |label: &str, k: usize| {
        let (x, y): (Vec<f64>, Vec<f64>) = g
            .iter()
            .filter(|p| p[k].is_finite())
            .map(|p| (p[0], p[k]))
            .unzip();
        Curve::new(label, x, y)
    };
    lines(
        &dir.join("envelope_growth.png"),
        "Unstable modes: growth rate of the models' poles and of the tones in the DNS",
        "M",
        "growth rate (per D/a_inf)",
        false,
        false,
        &[
            curve("model poles", 1),
            curve("DNS, after release", 2),
            curve("DNS, from rest", 3),
        ],
    )?;
    Ok(true)
}

/// One Mach number's row of the stage's table.
fn md_row(ch: &Chain, row: &ModelRow) -> String {
    let cell = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.2}"));
    let rate = |r: &Option<Rate>| r.as_ref().map_or("-".into(), |r| format!("{:.4}", r.rate));
    let fit = row.fit.as_ref();
    let modes: Vec<String> = fit
        .into_iter()
        .flat_map(|f| &f.dns_growth)
        .map(|d| {
            format!(
                "{} ({:.4} / {}, {})",
                cell(Some(d.st)),
                d.model_growth_rate,
                rate(&d.after_release),
                rate(&d.from_rest)
            )
        })
        .collect();
    let coherent = |f: Option<&FiguresOr>| {
        cell(
            f.and_then(FiguresOr::figures)
                .map(|f| f.estimate.fraction_coherent),
        )
    };
    let held_err = fit
        .and_then(|f| f.fig5.held_out.figures())
        .map(|f| f.magnitude_error(&format!("{}", order(ch))))
        .filter(|e| e.is_finite());
    format!(
        "| {} | {} | {} | {} / {} | {} | {} | {} |\n",
        row.mach,
        row.held_by.as_deref().unwrap_or("none"),
        fit.map_or("-".into(), |f| format!("{:.3}", f.relative_residual)),
        coherent(fit.map(|f| &f.fig5.identification)),
        coherent(fit.map(|f| &f.fig5.held_out)),
        cell(held_err),
        if modes.is_empty() {
            "none".into()
        } else {
            modes.join("; ")
        },
        cell(fit.map(|f| f.uncertainty_nu_gap)),
    )
}

/// The stage's text: what was done, the table, how the figures are made.
fn markdown(
    ch: &Chain,
    rows: &[ModelRow],
    forcing: (&[(f64, f64)], f64),
    files: &[String],
) -> String {
    let (table, std) = forcing;
    let (t, _) = record_t(ch);
    let mut md = format!(
        "Models at every grid Mach number, identified in the loop of a regulator that holds it \
         (the loop-shaping regulator {}, else the LQG {}), records of {t} time units (seed 21 \
         and {}), forcing std {std:e} ({}); OCID + ERA at {} and {} states (actuator and \
         flow).\n\n| M | held by | OCID residual | Fig. 5 coherent (id / held-out) | {}-state error (held-out) | unstable modes: St (model growth / DNS growth after release, from rest) | uncertainty nu-gap |\n|---|---|---|---|---|---|---|\n",
        ch.files.robust(),
        ch.files.lqg(Pass::Final),
        held_out_seed(ch),
        if table.is_empty() {
            "the bands"
        } else {
            "stage `reidentification`'s designed table"
        },
        ch.s.orders[0],
        order(ch),
        order(ch),
    );
    for row in rows {
        md.push_str(&md_row(ch, row));
    }
    md.push_str(&format!(
        "\nThe uncertainty is the nu-gap between the model and the one identified from the \
         held-out record at the same Mach number. DNS growth: the tone's Hann-weighted complex \
         envelope (4 periods, or 3 over the spacing to the next unstable tone), ln|envelope| \
         fitted from 0.3% to 10% of its saturated level (the whole record when it ends before \
         saturation), after the release (the flow held by its regulator, then {} time units \
         open loop, the first window left out) and from rest (the open-loop run from the \
         initial flow).\n\nFiles: {}",
        release_t(ch),
        files.join(", ")
    ));
    md
}

pub(crate) fn envelope_models(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if !ch.s.envelope || !ch.s.robust {
        return Ok(not_run());
    }
    let machs = grid(ch);
    open_runs(ch, dir, &machs)?;
    let held = holders(ch, dir, &machs)?;
    release_runs(ch, dir, &machs, &held)?;
    let (table, std) = forcing_shape(ch, dir)?;
    forcing_runs(ch, dir, &machs, &held, (&table, std))?;
    let mut rows = Vec::new();
    let mut files = vec![MODELS_JSON.to_string()];
    for (&m, (h, ev)) in machs.iter().zip(&held) {
        let (fit, error) = match h {
            None => (
                None,
                Some(
                    "no regulator of the chain holds this Mach number; OCID needs a stabilized loop"
                        .to_string(),
                ),
            ),
            Some(_) => match identify_mach(ch, dir, m, std) {
                Ok(f) => (Some(f), None),
                Err(e) => (None, Some(format!("{e:#}"))),
            },
        };
        if let Some(f) = &fit {
            files.extend([
                f.model_file.clone(),
                f.large_model_file.clone(),
                f.held_out_model_file.clone(),
            ]);
        }
        rows.push(ModelRow {
            mach: m,
            held_by: h.as_ref().map(|(f, _)| f.clone()),
            hold_evidence: ev.clone(),
            error,
            fit,
        });
    }
    if growth_figure(dir, &rows)? {
        files.push("envelope_growth.png".into());
    }
    let md = markdown(ch, &rows, (&table, std), &files);
    let out = serde_json::to_value(ModelsFile {
        machs,
        models: rows,
    })?;
    write_json_file(dir, MODELS_JSON, &out)?;
    Ok(StageResult {
        summary: super::super::results::keyed("envelope", &out)?,
        markdown: md,
        files,
    })
}
