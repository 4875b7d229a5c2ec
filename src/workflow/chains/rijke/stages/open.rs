//! Stages 1-3: the limit cycle, its stabilization by the phase-shift
//! controller, and the linearity check of the stabilized loop.

use super::super::outcome::{outcome, trace_png};
use super::super::{Chain, fmt_time, stabilized, white_component};
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::record::col;
use crate::workflow::pipelines::stats::rms;
use anyhow::{Context, Result, bail};
use cavity_control::controllers::{Forcing, ForcingSpec};
use cavity_control::linearity;
use cavity_control::spectral;
use cavity_solver::rijke::{RijkePlant, linear_modes};
use serde::Serialize;
use std::path::Path;

/// Stage 1's summary: `open_loop`.
#[derive(Serialize)]
struct OpenLoopSummary {
    open_loop: OpenLoop,
}

/// The limit cycle at the design length and the linearization's first mode.
#[derive(Serialize)]
struct OpenLoop {
    length_mm: f64,
    /// From the zero crossings.
    frequency_hz: f64,
    peak_frequencies_hz: Vec<f64>,
    levels_db: Vec<f64>,
    rms_pa: f64,
    linear_frequency_hz: f64,
    linear_growth_rate_per_s: f64,
}

/// Stage 1.
pub(crate) fn limit_cycle(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut p = RijkePlant::new(&ch.case)?;
    let n_settle = ch.samples(ch.s.settle_s);
    let n_open = ch.samples(ch.s.open_s);
    let mut whole = ch.record(&mut p, None, &Forcing::none(1), n_settle + n_open)?;
    ch.write_ts(
        &mut whole,
        &dir.join("open_loop.h5"),
        "open loop from the initial state",
    )?;
    let y = col(&whole, "y");
    let lc = &y[n_settle..];
    let sp = spectral::psd(lc, ch.dt(), &ch.welch())?;
    let peaks = spectral::find_peaks(&sp.freq, &sp.value, 3);
    let modes = linear_modes(p.modal())?;
    let m1 = modes.first().context("no linear modes")?;
    limit_cycle_plots(ch, dir, &whole, &sp)?;
    let f_zc = zero_crossing_hz(lc, ch.dt());
    let rms_lc = rms(lc);
    let summary = serde_json::to_value(OpenLoopSummary {
        open_loop: OpenLoop {
            length_mm: ch.design_mm(),
            frequency_hz: f_zc,
            peak_frequencies_hz: peaks.iter().map(|p| p.freq).collect(),
            levels_db: peaks.iter().map(|p| spectral::to_db(p.value)).collect(),
            rms_pa: rms_lc,
            linear_frequency_hz: m1.frequency_hz(),
            linear_growth_rate_per_s: m1.growth_rate(),
        },
    })?;
    let md = format!(
        "At {} mm the tube grows from {} Pa at {:.2} /s (linearization: {:.2} Hz) to a limit \
         cycle of {rms_lc:.1} Pa rms at {f_zc:.2} Hz (zero crossings over {} s after {} s). \
         Strongest spectral peaks: {}.\n\nFiles: open_loop.h5, limit_cycle.png, \
         limit_cycle_voltage.png, limit_cycle_spectrum.png",
        ch.design_mm(),
        ch.case.initial_pressure_pa,
        m1.growth_rate(),
        m1.frequency_hz(),
        ch.s.open_s,
        ch.s.settle_s,
        peaks
            .iter()
            .map(|p| format!("{:.1} Hz ({:.1} dB)", p.freq, spectral::to_db(p.value)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files: vec![
            "open_loop.h5".into(),
            "limit_cycle.png".into(),
            "limit_cycle_spectrum.png".into(),
        ],
    })
}

/// The growth to the limit cycle (pressure and voltage) and the limit
/// cycle's spectrum `sp`, as PNGs in `dir`.
fn limit_cycle_plots(
    ch: &Chain,
    dir: &Path,
    whole: &cavity_control::TimeSeries,
    sp: &spectral::Spectrum,
) -> Result<()> {
    trace_png(
        ch,
        whole,
        &dir.join("limit_cycle.png"),
        &format!(
            "Rijke tube at {} mm: growth to the limit cycle",
            ch.design_mm()
        ),
    )?;
    lines(
        &dir.join("limit_cycle_spectrum.png"),
        &format!("Limit-cycle spectrum at {} mm", ch.design_mm()),
        "f (Hz)",
        "PSD (dB re 1 Pa^2/Hz)",
        false,
        false,
        &[Curve::new(
            "open loop",
            sp.freq.clone(),
            sp.value.iter().map(|v| spectral::to_db(*v)).collect(),
        )],
    )?;
    Ok(())
}

/// The zero-crossing frequency of `lc` over the record (finer than the
/// Welch bins); NaN with fewer than three upward crossings.
fn zero_crossing_hz(lc: &[f64], dt: f64) -> f64 {
    let crossings: Vec<usize> = (1..lc.len())
        .filter(|&k| lc[k - 1] < 0.0 && lc[k] >= 0.0)
        .collect();
    if crossings.len() > 2 {
        (crossings.len() - 1) as f64 / ((crossings[crossings.len() - 1] - crossings[0]) as f64 * dt)
    } else {
        f64::NAN
    }
}

/// Stage 2's summary: `stabilization`.
#[derive(Serialize)]
struct StabilizationSummary {
    stabilization: Stabilization,
}

/// The phase-shift controller and how its switch-on ended.
#[derive(Serialize)]
struct Stabilization {
    controller: &'static str,
    gain_v_per_pa: f64,
    delay_samples: f64,
    delay_ms: f64,
    stable: bool,
    rms_reduction_db: f64,
    time_to_noise: Option<f64>,
    max_voltage: f64,
}

/// Stage 2.
pub(crate) fn phase_shift(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut p = ch.settled(ch.design_mm())?;
    let mut ts = ch.switch_on(&mut p, ch.phase_shift()?)?;
    let o = outcome(ch, &ts);
    ch.write_ts(
        &mut ts,
        &dir.join("phase_shift.h5"),
        "phase-shift controller switched on",
    )?;
    trace_png(
        ch,
        &ts,
        &dir.join("phase_shift.png"),
        &format!(
            "Phase-shift controller switched on at {} mm",
            ch.design_mm()
        ),
    )?;
    if !o.stable {
        bail!(
            "the hand-tuned phase-shift controller (gain {} V/Pa, delay {} samples) does not \
             stabilize {} mm: {o:?}",
            ch.s.ps_gain_v_per_pa,
            ch.s.ps_delay_samples,
            ch.design_mm()
        );
    }
    let summary = serde_json::to_value(StabilizationSummary {
        stabilization: Stabilization {
            controller: "phase shift: uf = gain y(t - delay), u = -uf",
            gain_v_per_pa: ch.s.ps_gain_v_per_pa,
            delay_samples: ch.s.ps_delay_samples,
            delay_ms: ch.s.ps_delay_samples * ch.dt() * 1e3,
            stable: o.stable,
            rms_reduction_db: o.rms_reduction_db,
            time_to_noise: o.time_to_noise,
            max_voltage: o.max_voltage,
        },
    })?;
    let md = format!(
        "uf = {} V/Pa x y(t - {} samples = {:.2} ms), switched on at {} s: {:.1} Pa rms -> {:.3} \
         Pa rms ({:.1} dB), noise level after {}, peak demanded voltage {:.2} V.\n\nFiles: phase_shift.h5, \
         phase_shift.png, phase_shift_voltage.png",
        ch.s.ps_gain_v_per_pa,
        ch.s.ps_delay_samples,
        ch.s.ps_delay_samples * ch.dt() * 1e3,
        ch.s.t_on_s,
        o.limit_cycle_rms,
        o.tail_rms,
        o.rms_reduction_db,
        fmt_time(o.time_to_noise),
        o.max_voltage
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files: vec!["phase_shift.h5".into(), "phase_shift.png".into()],
    })
}

/// One forcing std tried by the linearity check, and its errors.
#[derive(Debug, Serialize)]
struct LinearityTry {
    additivity_err: f64,
    homogeneity_err: f64,
    std_v: f64,
}

/// `linearity.json`: the forcing std the check settled on and every try.
/// Fields in the alphabetical order the file has always had.
#[derive(Serialize)]
struct LinearityFile<'a> {
    std_v: f64,
    tried: &'a [LinearityTry],
}

/// Stage 3's summary: `identification.linearity`.
#[derive(Serialize)]
struct LinearitySummary<'a> {
    identification: LinearityEntry<'a>,
}

#[derive(Serialize)]
struct LinearityEntry<'a> {
    linearity: Linearity<'a>,
}

/// The check at the forcing std it settled on.
#[derive(Serialize)]
struct Linearity<'a> {
    additivity_err: f64,
    homogeneity_err: f64,
    forcing_std_v: f64,
    scale: f64,
    tolerance: f64,
    tried: &'a [LinearityTry],
}

/// Stage 3.
pub(crate) fn linearity(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let (p0, c0) = stabilized(ch)?;
    let n = ch.samples(ch.s.lin_s);
    let respond = |f: &Forcing| -> Result<Vec<f64>> {
        let (mut p, mut c) = (p0.clone(), c0.clone());
        Ok(col(&ch.record(&mut p, Some(&mut c), f, n)?, "y"))
    };
    // Same plant state and noise seeds in every run: y(0) holds the noise
    // and the decaying start, so y(u) - y(0) is the forced response.
    let y0 = respond(&Forcing::none(1))?;
    let mut std = ch.s.lin_std_v;
    let mut tried = Vec::new();
    let a = 2.0;
    let (lin, std) = loop {
        let forced = |f: Forcing| -> Result<Vec<f64>> {
            Ok(respond(&f)?.iter().zip(&y0).map(|(y, z)| y - z).collect())
        };
        let w1 = ch.white(std, 11, ch.s.lin_s)?;
        let w2 = ch.white(std, 12, ch.s.lin_s)?;
        let sum = Forcing::new(
            &ForcingSpec {
                amplitude: 1.0,
                channel: 0,
                components: vec![
                    white_component(std, 11, ch.s.lin_s),
                    white_component(std, 12, ch.s.lin_s),
                ],
            },
            ch.dt(),
            1,
        )?;
        let scaled = ch.white(a * std, 11, ch.s.lin_s)?;
        let (y1, y2, y12, ya) = (forced(w1)?, forced(w2)?, forced(sum)?, forced(scaled)?);
        let l = linearity::check(&y1, &y2, &y12, &ya, a)?;
        tried.push(LinearityTry {
            std_v: std,
            additivity_err: l.additivity_err,
            homogeneity_err: l.homogeneity_err,
        });
        if l.additivity_err.max(l.homogeneity_err) < ch.s.lin_tol || tried.len() >= 6 {
            break (l, std);
        }
        std /= 2.0;
    };
    let holds = lin.additivity_err.max(lin.homogeneity_err) < ch.s.lin_tol;
    if !holds {
        bail!("the linearity check does not hold down to a forcing std of {std} V: {tried:?}");
    }
    std::fs::write(
        dir.join("linearity.json"),
        serde_json::to_string_pretty(&LinearityFile {
            std_v: std,
            tried: &tried,
        })?,
    )?;
    let summary = serde_json::to_value(LinearitySummary {
        identification: LinearityEntry {
            linearity: Linearity {
                additivity_err: lin.additivity_err,
                homogeneity_err: lin.homogeneity_err,
                forcing_std_v: std,
                scale: a,
                tolerance: ch.s.lin_tol,
                tried: &tried,
            },
        },
    })?;
    let md = format!(
        "White-noise forcing uw (std {std} V) of the phase-shift-stabilized tube, from one \
         stabilized state with the same noise seeds, responses y(u) - y(0) over {} s: \
         additivity error {:.2e}, homogeneity error (a = {a}) {:.2e}, tolerance {}.\n\nFiles: \
         linearity.json",
        ch.s.lin_s, lin.additivity_err, lin.homogeneity_err, ch.s.lin_tol
    );
    Ok(StageResult {
        summary,
        markdown: md,
        files: vec!["linearity.json".into()],
    })
}
