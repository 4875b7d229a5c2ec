//! Stages 4-5: identification (OCID + ERA, Fig. 11) and the LQG designs
//! (Fig. 12).

use super::super::{Chain, forcing_std, id_spec, lqg_options, stabilized};
use crate::plot::{Curve, bars_log, bode};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::{self as pdesign, bode_data, finite, stability_margin};
use crate::workflow::pipelines::identify::{self, identify};
use crate::workflow::pipelines::record::col;
use crate::workflow::pipelines::response::{bode_curves, log_freqs, siso, unwrap_deg};
use crate::workflow::pipelines::spectra::tf_estimate;
use crate::workflow::pipelines::stats::median;
use anyhow::Context;
use anyhow::Result;
use cavity_control::StateSpace;
use cavity_control::era::{EraResult, Order};
use cavity_control::model_io::ModelFile;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Stage 4.
pub(crate) fn identification(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let std = forcing_std(dir)?;
    let (mut p, mut c) = stabilized(ch)?;
    let forcing = ch.white(std, 21, ch.s.id_s)?;
    let mut ts = ch.record(&mut p, Some(&mut c), &forcing, ch.samples(ch.s.id_s))?;
    ch.write_ts(
        &mut ts,
        &dir.join("identification.h5"),
        "closed-loop forcing for identification",
    )?;
    let spec = id_spec(ch, "identification.h5", ch.s.observer_order, ch.s.orders[0]);
    let id = identify(&ts, &spec)?;
    let mut files = vec!["identification.h5".to_string()];
    let (models, hsv) = write_models(ch, dir, &id, &mut files)?;
    let fit = spectral_fit(ch, dir, &ts, &models)?;
    files.push("model_vs_spectral.png".into());
    let poles_small = pole_list(ch, &models[&ch.s.orders[1]].sys)?;
    let [big, small] = ch.s.orders;
    let rel = id.relative_residual;
    let summary = serde_json::to_value(IdentificationSummary {
        identification: Identification {
            orders: ch.s.orders,
            small_order: ch.s.small_order,
            hankel_singular_values: &hsv[..hsv.len().min(200)],
            hinf_bound: [big, small, ch.s.small_order]
                .into_iter()
                .map(|n| (n.to_string(), models[&n].hinf_bound))
                .collect(),
            record_s: ch.s.id_s,
            forcing_std_v: std,
            observer_order: ch.s.observer_order,
            n_markov: ch.s.n_markov,
            relative_residual: rel,
            fit_vs_spectral: &fit.errors,
            poles_8: &poles_small,
        },
    })?;
    let md = identification_markdown(ch, std, rel, &models, &fit, &poles_small);
    Ok(StageResult {
        summary,
        markdown: md,
        files,
    })
}

/// Stage 4's summary: `identification` (stage 3 adds its `linearity`).
#[derive(Serialize)]
struct IdentificationSummary<'a> {
    identification: Identification<'a>,
}

/// The OCID + ERA fit and how its models agree with the spectral estimate.
#[derive(Serialize)]
struct Identification<'a> {
    /// The validation and the design order.
    orders: [usize; 2],
    small_order: usize,
    /// The first 200 at most.
    hankel_singular_values: &'a [f64],
    /// By order (as text, a JSON key).
    hinf_bound: BTreeMap<String, f64>,
    record_s: f64,
    forcing_std_v: f64,
    observer_order: usize,
    n_markov: usize,
    relative_residual: f64,
    fit_vs_spectral: &'a BTreeMap<usize, OrderFit>,
    /// The design model's poles.
    poles_8: &'a [Pole],
}

/// ERA's models at the chain's two orders and the small one, each written
/// as `model-N.h5` (names pushed on `files`), and the Hankel singular
/// values plotted; returns the models by order and the singular values.
fn write_models(
    ch: &Chain,
    dir: &Path,
    id: &identify::Identified,
    files: &mut Vec<String>,
) -> Result<(BTreeMap<usize, EraResult>, Vec<f64>)> {
    let mut models = BTreeMap::new();
    let mut hsv = Vec::new();
    for n in [ch.s.orders[0], ch.s.orders[1], ch.s.small_order] {
        let r = id.at_order(Order::Fixed(n))?;
        hsv = r.hankel_singular_values.to_vec();
        let name = format!("model-{n}.h5");
        id.file_of(&r).write(dir.join(&name))?;
        files.push(name);
        models.insert(n, r);
    }
    let [big, small] = ch.s.orders;
    bars_log(
        &dir.join("hankel_singular_values.png"),
        &format!(
            "Hankel singular values; H-inf bound: {:.2e} at {big}, {:.2e} at {small} states",
            models[&big].hinf_bound, models[&small].hinf_bound
        ),
        &hsv[..hsv.len().min(200)],
    )?;
    files.push("hankel_singular_values.png".into());
    Ok((models, hsv))
}

/// How the two models agree with the closed-loop spectral estimate.
struct SpectralFit {
    /// Per order: the median relative error and the frequencies it is over.
    errors: BTreeMap<usize, OrderFit>,
    /// Frequencies in the band where the estimate is trusted.
    trusted: usize,
}

/// A model's agreement with the spectral estimate where it is trusted.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct OrderFit {
    median_relative_error: f64,
    n_frequencies: usize,
}

/// A continuous-time pole: frequency (Hz) and growth rate (1/s).
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Pole {
    frequency_hz: f64,
    growth_rate_per_s: f64,
}

/// Fig. 11: the models of the chain's two orders against the closed-loop
/// spectral estimate S(y,uw)/S(u,uw), plotted to `model_vs_spectral.png`.
fn spectral_fit(
    ch: &Chain,
    dir: &Path,
    ts: &cavity_control::TimeSeries,
    models: &BTreeMap<usize, EraResult>,
) -> Result<SpectralFit> {
    let (est, _) = tf_estimate(
        &col(ts, "u"),
        &col(ts, "y"),
        Some(&col(ts, "uw")),
        ch.dt(),
        &ch.welch(),
    )?;
    let band: Vec<usize> = (0..est.freq.len())
        .filter(|&i| est.freq[i] >= 50.0 && est.freq[i] <= 2000.0)
        .collect();
    let fb: Vec<f64> = band.iter().map(|&i| est.freq[i]).collect();
    let hb: Vec<_> = band.iter().map(|&i| est.h[i]).collect();
    let mut mags = vec![Curve::new(
        "spectral estimate",
        fb.clone(),
        hb.iter().map(|h| 20.0 * h.norm().log10()).collect(),
    )];
    let mut phases = vec![Curve::new("spectral estimate", fb.clone(), unwrap_deg(&hb))];
    let mut fit = BTreeMap::new();
    // Agreement where the estimate is trustworthy: coherence above 0.9.
    let trusted: Vec<usize> = band
        .iter()
        .enumerate()
        .filter(|(_, i)| est.coherence[**i] > 0.9)
        .map(|(j, _)| j)
        .collect();
    for n in ch.s.orders {
        let g = siso(&models[&n].sys, &fb)?;
        let err: Vec<f64> = trusted
            .iter()
            .map(|&j| (g[j] - hb[j]).norm() / hb[j].norm())
            .collect();
        let med = median(&err);
        fit.insert(
            n,
            OrderFit {
                median_relative_error: med,
                n_frequencies: err.len(),
            },
        );
        let (mc, pc) = bode_curves(format!("{n}-state model"), &fb, &g);
        mags.push(mc);
        phases.push(pc);
    }
    bode(
        &dir.join("model_vs_spectral.png"),
        "Fig. 11: models against the closed-loop spectral estimate (V -> Pa)",
        "f (Hz)",
        &mags,
        &phases,
    )?;
    Ok(SpectralFit {
        errors: fit,
        trusted: trusted.len(),
    })
}

/// The continuous-time poles of `sys` (frequency in Hz, growth rate in 1/s).
fn pole_list(ch: &Chain, sys: &StateSpace) -> Result<Vec<Pole>> {
    Ok(identify::continuous_poles(sys, ch.dt())?
        .into_iter()
        .map(|(frequency_hz, growth_rate_per_s)| Pole {
            frequency_hz,
            growth_rate_per_s,
        })
        .collect())
}

fn identification_markdown(
    ch: &Chain,
    std: f64,
    rel: f64,
    models: &BTreeMap<usize, EraResult>,
    fit: &SpectralFit,
    poles_small: &[Pole],
) -> String {
    let [big, small] = ch.s.orders;
    let median_error = |n: usize| {
        fit.errors
            .get(&n)
            .map_or(f64::NAN, |f| f.median_relative_error)
    };
    format!(
        "{} s of white-noise forcing (std {std} V) with the phase-shift controller on; OCID \
         (observer order {}, {} Markov parameters, relative residual {rel:.3}), ERA at {big}, \
         {small} and {} states. H-infinity bounds (2 x discarded HSV): {:.3e} ({big}), {:.3e} \
         ({small}). Median relative error against the spectral estimate where coherence > 0.9 \
         ({} frequencies): {:.3} ({big} states), {:.3} ({small} states). Design-model poles: {}.\
         \n\nFiles: identification.h5, model-{big}.h5, model-{small}.h5, model-{}.h5, \
         hankel_singular_values.png, model_vs_spectral.png",
        ch.s.id_s,
        ch.s.observer_order,
        ch.s.n_markov,
        ch.s.small_order,
        models[&big].hinf_bound,
        models[&small].hinf_bound,
        fit.trusted,
        median_error(big),
        median_error(small),
        poles_small
            .iter()
            .map(|p| format!("{:.1} Hz ({:+.1} /s)", p.frequency_hz, p.growth_rate_per_s))
            .collect::<Vec<_>>()
            .join(", "),
        ch.s.small_order,
    )
}

/// Stage 5's summary: `design`.
#[derive(Serialize)]
struct DesignSummary {
    design: Design,
}

/// The LQG design on the design-order model, the one on the small model,
/// and the weights both use.
#[derive(Serialize)]
struct Design {
    #[serde(flatten)]
    design_order: DesignEntry,
    /// Absent when the small order is the design order.
    #[serde(skip_serializing_if = "Option::is_none")]
    small_order: Option<DesignEntry>,
    qu: f64,
    noise_var: f64,
    process_var: f64,
}

/// One LQG regulator's margins (null: infinite, nothing to cross) and file.
#[derive(Clone, Serialize)]
struct DesignEntry {
    gain_margin_db: Option<f64>,
    upper_gain_margin_db: Option<f64>,
    lower_gain_margin_db: Option<f64>,
    phase_margin_deg: Option<f64>,
    phase_margin_hz: Option<f64>,
    closed_loop_spectral_radius: f64,
    stability_margin_b: f64,
    controller_file: String,
}

/// Stage 5.
pub(crate) fn design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let (mut design_order, mut small_order) = (None, None);
    let mut md = String::new();
    let mut files = Vec::new();
    let opt = lqg_options(ch);
    for n in [ch.s.orders[1], ch.s.small_order] {
        let model = ModelFile::read(dir.join(format!("model-{n}.h5")))?;
        let designed = pdesign::design(&model.sys, &opt, || format!("LQG on the {n}-state model"))?;
        let radius = designed.radius;
        let m = designed.siso_margins()?;
        let d = &designed.lqg;
        let name = format!("lqg-{n}.h5");
        pdesign::controller_file(d, &opt, format!("model-{n}.h5"), &model)
            .write(dir.join(&name))?;
        files.push(name.clone());
        let b = stability_margin(&d.plant, &d.controller)?;
        let entry = DesignEntry {
            gain_margin_db: finite(m.gain_margin_db),
            upper_gain_margin_db: finite(m.upper_gain_margin_db),
            lower_gain_margin_db: finite(m.lower_gain_margin_db),
            phase_margin_deg: finite(m.phase_margin_deg),
            phase_margin_hz: m.phase_margin_hz,
            closed_loop_spectral_radius: radius,
            stability_margin_b: b,
            controller_file: name,
        };
        md.push_str(&format!(
            "{n}-state model: LQG with Qx = C^T C, qu = {:e}, sensor noise variance {:e} Pa^2, \
             input process noise variance {:e} V^2 -> closed-loop spectral radius {radius:.6}, \
             gain margin {:.2} dB (down {:.2} dB, up {:.2} dB), phase margin {:.1} deg at {} Hz, \
             generalized stability margin b = {:.3}.\n\n",
            opt.qu,
            opt.noise_var,
            opt.process_var,
            m.gain_margin_db,
            m.lower_gain_margin_db,
            m.upper_gain_margin_db,
            m.phase_margin_deg,
            m.phase_margin_hz.map_or("-".into(), |f| format!("{f:.1}")),
            b,
        ));
        if n == ch.s.orders[1] {
            design_order = Some(entry);
            lqg_bode_png(ch, dir, n, d)?;
            files.push("lqg_bode.png".into());
        } else {
            small_order = Some(entry);
        }
    }
    let summary = serde_json::to_value(DesignSummary {
        design: Design {
            design_order: design_order.context("no design at the design order")?,
            small_order,
            qu: opt.qu,
            noise_var: opt.noise_var,
            process_var: opt.process_var,
        },
    })?;
    md.push_str(&format!("Files: {}", files.join(", ")));
    Ok(StageResult {
        summary,
        markdown: md,
        files,
    })
}

/// Fig. 12: the `n`-state design's regulator, plant and loop gain, to
/// `lqg_bode.png`.
fn lqg_bode_png(ch: &Chain, dir: &Path, n: usize, d: &cavity_control::lqg::Lqg) -> Result<()> {
    let f = log_freqs(5.0, 0.5 * ch.fs() * 0.999, 600);
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    for (label, g) in ["C (regulator)", "P (plant model)", "CP (loop gain)"]
        .into_iter()
        .zip(bode_data(d, &f)?)
    {
        let (m, p) = bode_curves(label, &f, &g);
        mags.push(m);
        phases.push(p);
    }
    bode(
        &dir.join("lqg_bode.png"),
        &format!("Fig. 12: LQG regulator C, plant P and loop gain CP ({n} states)"),
        "f (Hz)",
        &mags,
        &phases,
    )?;
    Ok(())
}
