//! Stages 6-7: the LQG regulator switched on from the limit cycle at three
//! lengths, and the open- against closed-loop spectra.

use super::super::outcome::{Outcome, outcome, trace_png};
use super::super::{Chain, controller_of, three_lengths};
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::record::col;
use anyhow::Result;
use cavity_control::TimeSeries;
use cavity_control::controllers::{Forcing, LtiController};
use cavity_control::spectral::{self, WelchOptions};
use rayon::prelude::*;
use serde::Serialize;
use std::path::Path;

/// Stages 6 and 7's summary: one row per length of `closed_loop` each
/// (the runner merges their columns).
#[derive(Serialize)]
struct ClosedLoopSummary<R> {
    closed_loop: Vec<R>,
}

/// The LQG regulator switched on at one length (stage 6).
#[derive(Serialize)]
struct SwitchOnRow {
    length_mm: f64,
    stable: bool,
    time_to_noise: Option<f64>,
    limit_cycle_rms_pa: f64,
    controlled_rms_pa: f64,
    rms_reduction_db: f64,
    max_voltage: f64,
}

/// The spectral peak at one length, open and closed loop (stage 7).
#[derive(Serialize)]
struct SpectraRow {
    length_mm: f64,
    peak_reduction_db: f64,
    peak_hz: f64,
    open_db: f64,
    closed_db: f64,
}

/// Stage 6.
pub(crate) fn switch_on(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let k = controller_of(dir, ch.s.orders[1])?;
    let mut rows = Vec::new();
    let mut files = Vec::new();
    let mut md = String::from(
        "| length (mm) | stable | limit cycle (Pa rms) | controlled (Pa rms) | rms reduction (dB) | time to noise (s) | peak demanded voltage (V) |\n|---|---|---|---|---|---|---|\n",
    );
    let results: Vec<Result<(f64, TimeSeries, Outcome)>> = three_lengths(ch)
        .par_iter()
        .map(|&l| {
            let mut p = ch.settled(l)?;
            let ts = ch.switch_on(&mut p, LtiController::new(k.clone()))?;
            let o = outcome(ch, &ts);
            Ok((l, ts, o))
        })
        .collect();
    for r in results {
        let (l, mut ts, o) = r?;
        let name = format!("switch_on_{l:.0}");
        ch.write_ts(
            &mut ts,
            &dir.join(format!("{name}.h5")),
            "LQG switched on from the limit cycle",
        )?;
        trace_png(
            ch,
            &ts,
            &dir.join(format!("{name}.png")),
            &format!("LQG switched on at {} s, {l} mm", ch.s.t_on_s),
        )?;
        files.push(format!("{name}.h5"));
        files.push(format!("{name}.png"));
        md.push_str(&format!(
            "| {l:.0} | {} | {:.1} | {:.3} | {:.1} | {} | {:.2} |\n",
            o.stable,
            o.limit_cycle_rms,
            o.tail_rms,
            o.rms_reduction_db,
            o.time_to_noise
                .map_or("never".into(), |t| format!("{t:.3}")),
            o.max_voltage
        ));
        rows.push(SwitchOnRow {
            length_mm: l,
            stable: o.stable,
            time_to_noise: o.time_to_noise,
            limit_cycle_rms_pa: o.limit_cycle_rms,
            controlled_rms_pa: o.tail_rms,
            rms_reduction_db: o.rms_reduction_db,
            max_voltage: o.max_voltage,
        });
    }
    md.push_str(&format!(
        "\nTime to noise: first time after switch-on at which the 10 ms running rms is within 2x \
         the rms of the last 0.2 s.\n\nFiles: {}",
        files.join(", ")
    ));
    Ok(StageResult {
        summary: serde_json::to_value(ClosedLoopSummary { closed_loop: rows })?,
        markdown: md,
        files,
    })
}

/// Stage 7.
pub(crate) fn spectra(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut rows = Vec::new();
    let mut files = Vec::new();
    let mut curves = Vec::new();
    let mut md = String::from(
        "| length (mm) | peak (Hz) | open loop (dB) | closed loop (dB) | peak reduction (dB) |\n|---|---|---|---|---|\n",
    );
    let n_skip = ch.samples(ch.s.t_on_s + 0.25);
    for l in three_lengths(ch) {
        let open = if l == ch.design_mm() {
            let ts = TimeSeries::read(dir.join("open_loop.h5"))?;
            let y = col(&ts, "y");
            y[y.len() - ch.samples(ch.s.open_s)..].to_vec()
        } else {
            let mut p = ch.settled(l)?;
            col(
                &ch.record(&mut p, None, &Forcing::none(1), ch.samples(ch.s.open_s))?,
                "y",
            )
        };
        let closed_ts = TimeSeries::read(dir.join(format!("switch_on_{l:.0}.h5")))?;
        let closed = col(&closed_ts, "y")[n_skip..].to_vec();
        let pr = spectral::peak_reduction_db(&open, &closed, ch.dt(), &ch.welch())?;
        let seg = WelchOptions {
            segment_len: ch.s.segment.min(open.len()).min(closed.len()),
            ..ch.welch()
        };
        for (label, y) in [("open", &open), ("LQG", &closed)] {
            let sp = spectral::psd(y, ch.dt(), &seg)?;
            curves.push(Curve::new(
                format!("{l:.0} mm {label}"),
                sp.freq.clone(),
                sp.value.iter().map(|v| spectral::to_db(*v)).collect(),
            ));
        }
        md.push_str(&format!(
            "| {l:.0} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
            pr.freq, pr.open_db, pr.closed_db, pr.reduction_db
        ));
        rows.push(SpectraRow {
            length_mm: l,
            peak_reduction_db: pr.reduction_db,
            peak_hz: pr.freq,
            open_db: pr.open_db,
            closed_db: pr.closed_db,
        });
    }
    lines(
        &dir.join("spectra.png"),
        "Fig. 15: pressure spectra, open loop and LQG",
        "f (Hz)",
        "PSD (dB re 1 Pa^2/Hz)",
        false,
        false,
        &curves,
    )?;
    files.push("spectra.png".into());
    md.push_str(&format!(
        "\nWelch, Hann, {} samples per segment, 50 % overlap; open loop: {} s of limit cycle; \
         closed loop: from 0.25 s after switch-on to the end of the record.\n\nFiles: spectra.png",
        ch.s.segment, ch.s.open_s
    ));
    Ok(StageResult {
        summary: serde_json::to_value(ClosedLoopSummary { closed_loop: rows })?,
        markdown: md,
        files,
    })
}
