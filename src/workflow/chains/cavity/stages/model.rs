//! Stages 4-5: identification (OCID/OKID + ERA, Fig. 5) and the LQG
//! design with the actuator (Fig. 6).

use super::super::runs::{Run, Start};
use super::super::{Chain, forcing_std, lin_name, lqg_options};
use crate::plot::{Curve, bars_log, bode};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::design::{self as pdesign, bode_data, finite, stability_margin};
use crate::workflow::pipelines::identify::{self, IdentifyOptions, Route, model_attrs};
use crate::workflow::pipelines::record::{col, sensor_rows};
use crate::workflow::pipelines::response::{bode_curves, log_freqs, siso, unwrap_deg};
use crate::workflow::pipelines::spectra::{tf_estimate, welch};
use crate::workflow::pipelines::stats::median;
use anyhow::Result;
use cavity_control::era::{EraResult, Order};
use cavity_control::model_io::ModelFile;
use cavity_control::{StateSpace, TimeSeries};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::path::Path;

/// Plant Markov parameters of a record: OCID with a feedback in the loop,
/// OKID from u without one.
pub(crate) fn plant_markov(
    ch: &Chain,
    ts: &TimeSeries,
    p: usize,
    k: usize,
) -> Result<(ndarray::Array3<f64>, f64, &'static str)> {
    let closed = ts
        .uf
        .as_ref()
        .is_some_and(|uf| uf.iter().any(|v| *v != 0.0));
    let route = if closed {
        Route::ocid(&ch.s.ocid)
    } else {
        Route::Okid
    };
    let m = identify::markov(
        ts,
        &IdentifyOptions {
            observer_order: p,
            n_markov: k,
            route,
        },
    )?;
    Ok((m.markov, m.relative_residual, m.method))
}

pub(crate) fn write_model(
    path: &Path,
    r: &EraResult,
    markov: &ndarray::Array3<f64>,
    method: &str,
    source: &str,
    y_mean: f64,
    p: usize,
) -> Result<()> {
    let mut attrs = model_attrs(method, source, p, r);
    attrs.insert("y_mean".into(), format!("{y_mean:e}"));
    attrs.insert(
        "units".into(),
        "u: body-force amplitude, y: sensor pressure in rho_inf a_inf^2, dt in D/a_inf".into(),
    );
    identify::write_model(path, r, markov, attrs)
}

pub(crate) fn identification(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let m = ch.design_mach;
    let std = forcing_std(dir)?;
    let first = lin_name(std, "u1");
    // The first linearity run, continued to id_t (same case but t_end).
    let mut control = ch.stabilized_control(ch.s.forcing_phasor_t_on);
    control.insert(
        "forcing".into(),
        toml::Value::Table(ch.forcing(&[(std, 21)], ch.s.id_t)),
    );
    ch.run_all(
        dir,
        vec![Run {
            name: "identification".into(),
            case: ch.case_for(m, ch.s.id_t, Some(control)),
            start: Start::Continue(ch.checkpoint(dir, &first)?),
        }],
    )?;
    let ts = ch.record(dir, "identification")?;
    let skip = ch.samples(ch.s.id_skip);
    let fit = sensor_rows(&ts, skip);
    let y_mean = col(&fit, "y").iter().sum::<f64>() / fit.y.nrows() as f64;
    let (markov, rel, method) = plant_markov(ch, &fit, ch.s.observer_order, ch.s.n_markov)?;
    let [big, small] = ch.s.orders;
    let mut models = BTreeMap::new();
    let mut hsv = Vec::new();
    let mut files = Vec::new();
    for n in [big, small] {
        let r = identify::model(&markov, ch.sample_dt, Order::Fixed(n))?;
        hsv = r.hankel_singular_values.to_vec();
        let name = format!("model-{n}.h5");
        write_model(
            &dir.join(&name),
            &r,
            &markov,
            method,
            "runs/identification/probes.h5",
            y_mean,
            ch.s.observer_order,
        )?;
        files.push(name);
        models.insert(n, r);
    }
    let shown = hsv.len().min(2 * big).min(300);
    bars_log(
        &dir.join("hankel_singular_values.png"),
        &format!(
            "Hankel singular values; H-inf bound {:.2e} at {big}, {:.2e} at {small} states",
            models[&big].hinf_bound, models[&small].hinf_bound
        ),
        &hsv[..shown],
    )?;
    files.push("hankel_singular_values.png".into());
    // Fig. 5: the models against the closed-loop spectral estimate, with
    // segments twice the chain's (finer frequency bins; ~10 segments).
    let welch = welch(2 * ch.s.segment);
    let uw = (method == "ocid").then(|| col(&fit, "uw"));
    let (est, _) = tf_estimate(
        &col(&fit, "u"),
        &col(&fit, "y"),
        uw.as_deref(),
        ch.sample_dt,
        &welch,
    )?;
    let band: Vec<usize> = (1..est.freq.len())
        .filter(|&i| est.freq[i] >= ch.s.fit_band[0] && est.freq[i] <= ch.s.fit_band[1])
        .collect();
    let fb: Vec<f64> = band.iter().map(|&i| est.freq[i]).collect();
    let hb: Vec<_> = band.iter().map(|&i| est.h[i]).collect();
    let st = ch.st(m);
    let fst: Vec<f64> = fb.iter().map(|f| f * st).collect();
    let fine = log_freqs(ch.s.fit_band[0], ch.s.fit_band[1], 400);
    let fine_st: Vec<f64> = fine.iter().map(|f| f * st).collect();
    let mut mags = vec![Curve::new(
        "spectral estimate",
        fst.clone(),
        hb.iter().map(|h| 20.0 * h.norm().log10()).collect(),
    )];
    // Phases unwrapped from different first frequencies can differ by
    // whole turns: put the estimate's on the large model's branch.
    let mut est_phase = unwrap_deg(&hb);
    if let (Some(e0), Some(g0)) = (
        est_phase.first().copied(),
        unwrap_deg(&siso(&models[&big].sys, &fb)?).first().copied(),
    ) {
        let turns = ((g0 - e0) / 360.0).round() * 360.0;
        est_phase.iter_mut().for_each(|p| *p += turns);
    }
    let mut phases = vec![Curve::new("spectral estimate", fst.clone(), est_phase)];
    // Where the estimate is trustworthy: coherence of (uw, y) above 0.2
    // (the measurement noise and the stabilizer's feedback of it keep it
    // below 0.5 almost everywhere at this forcing level: measured 0.0-0.4).
    let trusted: Vec<usize> = band
        .iter()
        .enumerate()
        .filter(|(_, i)| est.coherence[**i] > 0.2)
        .map(|(j, _)| j)
        .collect();
    let mut fitq = serde_json::Map::new();
    for n in [big, small] {
        let g = siso(&models[&n].sys, &fb)?;
        let rel = |j: usize| (g[j] - hb[j]).norm() / hb[j].norm();
        let err: Vec<f64> = trusted.iter().map(|&j| rel(j)).collect();
        let all: Vec<f64> = (0..fb.len()).map(rel).collect();
        fitq.insert(
            format!("{n}"),
            json!({"median_relative_error": median(&err), "n_frequencies": err.len(),
                   "median_relative_error_all": median(&all), "n_all": all.len()}),
        );
        let (mc, pc) = bode_curves(
            format!("{n}-state model"),
            &fine_st,
            &siso(&models[&n].sys, &fine)?,
        );
        mags.push(mc);
        phases.push(pc);
    }
    bode(
        &dir.join("model_vs_spectral.png"),
        &format!("Fig. 5: models against the spectral estimate (u -> p, M = {m})"),
        "St = f L / U",
        &mags,
        &phases,
    )?;
    files.push("model_vs_spectral.png".into());
    let pole_list = |sys: &StateSpace| -> Result<Vec<Value>> {
        Ok(identify::continuous_poles(sys, ch.sample_dt)?
            .into_iter()
            .map(|(f, g)| json!({"st": f * st, "growth_rate": g}))
            .collect())
    };
    let poles = pole_list(&models[&small].sys)?;
    let med = |n: usize| {
        fitq[&format!("{n}")]["median_relative_error"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    let md = format!(
        "{} time units of white-noise forcing (std {std:e}) of the stabilized loop at M = {m}, \
         the first {} left out; {} (observer order {}, {} Markov parameters, relative residual \
         {rel:.3}), ERA at {big} and {small} states. H-infinity error bounds (2 x the sum of \
         the discarded Hankel singular values): {:.3e} ({big}), {:.3e} ({small}). Median \
         relative error against the spectral estimate where the coherence exceeds 0.2 ({} \
         frequencies in the band {:?} a_inf/D): {:.3} ({big} states), {:.3} ({small} states). \
         Design-model poles (St, growth rate per D/a_inf): {}.\n\nFiles: model-{big}.h5, \
         model-{small}.h5, hankel_singular_values.png, model_vs_spectral.png, \
         runs/identification/probes.h5",
        ch.s.id_t,
        ch.s.id_skip,
        method.to_uppercase(),
        ch.s.observer_order,
        ch.s.n_markov,
        models[&big].hinf_bound,
        models[&small].hinf_bound,
        trusted.len(),
        ch.s.fit_band,
        med(big),
        med(small),
        poles
            .iter()
            .map(|p| format!(
                "{:.3} ({:+.4})",
                p["st"].as_f64().unwrap_or(0.0),
                p["growth_rate"].as_f64().unwrap_or(0.0)
            ))
            .collect::<Vec<_>>()
            .join(", "),
    );
    Ok(StageResult {
        summary: json!({"identification": {
            "orders": [big, small],
            "method": method,
            "hankel_singular_values": &hsv[..shown],
            "hinf_bound": {format!("{big}"): models[&big].hinf_bound, format!("{small}"): models[&small].hinf_bound},
            "record_t": ch.s.id_t,
            "forcing_std": std,
            "observer_order": ch.s.observer_order,
            "n_markov": ch.s.n_markov,
            "relative_residual": rel,
            "fit_vs_spectral": fitq,
            "design_model_poles": poles,
            "y_mean": y_mean,
        }}),
        markdown: md,
        files,
    })
}

pub(crate) fn design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let n = ch.s.orders[1];
    let model = ModelFile::read(dir.join(format!("model-{n}.h5")))?;
    let opt = lqg_options(ch);
    let designed = pdesign::design(&model.sys, &opt, || format!("LQG on the {n}-state model"))?;
    let radius = designed.radius;
    let mg = designed.siso_margins()?;
    let d = &designed.lqg;
    pdesign::controller_file(d, &opt, format!("model-{n}.h5"), &model)
        .write(dir.join(ch.lqg_file()))?;
    let b = stability_margin(&d.plant, &d.controller)?;
    let st = ch.st(ch.design_mach);
    let f = log_freqs(0.01, 0.5 / ch.sample_dt * 0.999, 600);
    let fst: Vec<f64> = f.iter().map(|v| v * st).collect();
    let mut mags = Vec::new();
    let mut phases = Vec::new();
    for (label, g) in [
        "C (regulator)",
        "LP (actuator and plant model)",
        "CLP (loop gain)",
    ]
    .into_iter()
    .zip(bode_data(d, &f)?)
    {
        let (m, p) = bode_curves(label, &fst, &g);
        mags.push(m);
        phases.push(p);
    }
    bode(
        &dir.join("lqg_bode.png"),
        &format!("Fig. 6: LQG regulator C, plant LP and loop gain CLP ({n} states)"),
        "St = f L / U",
        &mags,
        &phases,
    )?;
    let fin = finite;
    let [wn, zeta, k] = ch.s.actuator;
    Ok(StageResult {
        summary: json!({"design": {
            "gain_margin_db": fin(mg.gain_margin_db),
            "upper_gain_margin_db": fin(mg.upper_gain_margin_db),
            "lower_gain_margin_db": fin(mg.lower_gain_margin_db),
            "phase_margin_deg": fin(mg.phase_margin_deg),
            "phase_margin_st": mg.phase_margin_hz.map(|f| f * st),
            "closed_loop_spectral_radius": radius,
            "stability_margin_b": b,
            "qu": opt.qu,
            "noise_var": opt.noise_var,
            "process_var": opt.process_var,
            "actuator": {"omega": wn, "zeta": zeta, "gain": k},
            "controller_states": d.controller.n_states(),
            "controller_file": ch.lqg_file(),
        }}),
        markdown: format!(
            "{n}-state model with the actuator L(s) (omega {wn}, zeta {zeta}, gain {k}): LQG \
             with Qx = C^T C, qu = {:e}, sensor noise variance {:e}, input process noise \
             variance {:e}: a {}-state regulator; closed-loop spectral radius {radius:.6}; gain \
             margin {:.2} dB (down {:.2} dB, up {:.2} dB), phase margin {:.1} deg{}; generalized \
             stability margin b = {b:.3}. The regulator subtracts the identified operating point \
             (sensor mean {}) from the sensor.\n\nFiles: {}, lqg_bode.png",
            opt.qu,
            opt.noise_var,
            opt.process_var,
            d.controller.n_states(),
            mg.gain_margin_db,
            mg.lower_gain_margin_db,
            mg.upper_gain_margin_db,
            mg.phase_margin_deg,
            mg.phase_margin_hz
                .map_or(String::new(), |f| format!(" at St {:.3}", f * st)),
            model.attrs.get("y_mean").map_or("0", |s| s.as_str()),
            ch.lqg_file(),
        ),
        files: vec![ch.lqg_file(), "lqg_bode.png".into()],
    })
}
