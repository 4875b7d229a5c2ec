//! The sweep's summary: per point, the two strongest Strouhal peaks (one
//! per resonance, as `cavity spectrum`'s) of the
//! sensor (probe 0) and their levels, and the sensor RMS, after the initial
//! transient; written as DIR/summary.json and DIR/summary.md.

use super::plan::Plan;
use anyhow::{Result, bail};
use cavity::workflow::case::PlantKind;
use cavity::workflow::pipelines::record::case_number;
use cavity::workflow::pipelines::spectra::{
    self, Skip, default_segment, from_time, limit_cycle_time, welch,
};
use cavity::workflow::pipelines::stats::mean_rms;
use cavity_control::TimeSeries;
use cavity_control::h5io;
use cavity_control::spectral::to_db;
use serde::Serialize;
use std::path::Path;

/// Peaks reported per point.
const PEAKS: usize = 2;

#[derive(Debug, Clone, Serialize)]
pub struct PeakRow {
    /// Frequency in a_inf/D (Hz for a Rijke case), refined between bins.
    pub freq: f64,
    /// St = f L / U (none for a Rijke case).
    pub strouhal: Option<f64>,
    /// Welch PSD level, dB re 1 (pressure in rho_inf a_inf^2 units).
    pub level_db: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Analysis {
    /// Time discarded from the start of the record.
    pub skip: f64,
    /// How `skip` was chosen.
    pub skip_rule: String,
    pub samples: usize,
    pub record_end: f64,
    pub mean: f64,
    pub rms: f64,
    pub freq_resolution: f64,
    pub peaks: Vec<PeakRow>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub label: String,
    pub value: f64,
    pub dir: String,
    /// "complete", "pending", "running", "failed: ..." or "incomplete: ...".
    pub status: String,
    /// What this invocation did: "ran", "restarted", "skipped (complete)", "not run".
    pub action: String,
    /// Wall time of this invocation's run of the point, s.
    pub wall_s: Option<f64>,
    pub analysis: Option<Analysis>,
    /// Why there is no analysis of a complete point (e.g. a short record).
    pub analysis_error: Option<String>,
}

/// Spectrum of channel 0 of a probe record after the transient. `Skip::Auto`
/// is `cavity spectrum --skip auto` (the limit-cycle time: the first moving-RMS
/// window of `window` time units reaching 90% of the last one's), but at
/// most half the record: a record shorter than two windows, or one still
/// growing at half its length, has its first half discarded instead.
pub fn analyze(path: &Path, skip: Skip, window: f64) -> Result<Analysis> {
    let ts = TimeSeries::read(path)?;
    let name = path.display();
    if ts.is_empty() || ts.n_outputs() == 0 {
        bail!("{name}: an empty record");
    }
    let st_per_f = strouhal_per_freq(&ts, path)?;
    let time = ts.time.as_slice().expect("contiguous");
    let all: Vec<f64> = ts.y.column(0).to_vec();
    let t_end = time[time.len() - 1];
    let (skip, rule) = skip_of(skip, window, time, &all, ts.dt);
    let t0 = time[0] + skip;
    let x = from_time(time, &all, t0, ts.dt);
    if x.len() < 32 {
        bail!(
            "{name}: {} samples after t = {t0:.4}; expected at least 32 for a spectrum",
            x.len()
        );
    }
    let (mean, rms) = mean_rms(&x);
    // One peak per resonance, as `cavity spectrum` with its defaults.
    let opt = welch(default_segment(x.len()));
    let found = spectra::resonances(&x, ts.dt, &opt, PEAKS, spectra::PROMINENCE_DB)?;
    let spec = &found.spectrum;
    let peaks = found
        .peaks
        .iter()
        .zip(&found.freq)
        .map(|(p, &f)| PeakRow {
            freq: f,
            strouhal: st_per_f.map(|k| k * f),
            level_db: to_db(p.value),
        })
        .collect();
    Ok(Analysis {
        skip,
        skip_rule: rule,
        samples: x.len(),
        record_end: t_end,
        mean,
        rms,
        freq_resolution: spec.freq.get(1).copied().unwrap_or(0.0),
        peaks,
    })
}

/// L / (D M): St per unit frequency of a cavity record; `None` for a Rijke
/// record (its frequencies stay in Hz).
fn strouhal_per_freq(ts: &TimeSeries, path: &Path) -> Result<Option<f64>> {
    let rijke = ts
        .meta
        .case
        .as_ref()
        .is_some_and(|c| PlantKind::of_text(c) == PlantKind::Rijke);
    if rijke {
        return Ok(None);
    }
    match (
        case_number(ts, "flow", "mach"),
        case_number(ts, "geometry", "l_over_d"),
    ) {
        (Some(m), Some(l)) if m > 0.0 && l > 0.0 => Ok(Some(l / m)),
        _ => bail!(
            "{}: the case attribute has no positive flow.mach and geometry.l_over_d",
            path.display()
        ),
    }
}

/// The time discarded from the start of the record `all` (at `time`), and
/// the rule that chose it.
fn skip_of(skip: Skip, window: f64, time: &[f64], all: &[f64], dt: f64) -> (f64, String) {
    let t_end = time[time.len() - 1];
    match skip {
        Skip::Time(t) => (t, format!("--skip {t}")),
        Skip::Auto => {
            let w = (window / dt).round() as usize;
            let half = 0.5 * (t_end - time[0]);
            match limit_cycle_time(time, all, w) {
                Some(t) if t - time[0] <= half => (
                    t - time[0],
                    format!(
                        "auto: from the limit cycle (moving RMS over {window} at 90% of the last)"
                    ),
                ),
                // A record still growing after half its length has no limit
                // cycle yet; its second half is the closest thing to one.
                Some(t) => (
                    half,
                    format!(
                        "auto: first half discarded (the moving RMS reaches 90% of the last only at \
                         t = {t:.2}: not saturated)"
                    ),
                ),
                None => (
                    0.5 * (t_end - time[0]),
                    format!(
                        "auto: first half discarded (record shorter than two {window} windows)"
                    ),
                ),
            }
        }
    }
}

fn fmt_peak(a: Option<&Analysis>, k: usize) -> (String, String) {
    match a.and_then(|a| a.peaks.get(k)) {
        Some(p) => (
            p.strouhal
                .map_or_else(|| format!("{:.2} Hz", p.freq), |s| format!("{s:.4}")),
            format!("{:.2}", p.level_db),
        ),
        None => ("-".into(), "-".into()),
    }
}

/// The markdown table (also printed at the end of a sweep).
pub fn markdown(plan: &Plan, rows: &[Row]) -> String {
    let (units, col) = if plan.rijke {
        ("f in Hz; levels are Welch PSD in dB re 1 Pa^2/Hz", "f")
    } else {
        (
            "St = f L / U; levels are Welch PSD in dB re 1 (pressure in rho_inf a_inf^2)",
            "St",
        )
    };
    let mut s = format!(
        "# Sweep of {} over {}\n\n\
         Sensor = probe 0. {units}; RMS of the sensor pressure about its mean, \
         both after the transient (skip).\n\n\
         | {} | status | {col} 1 | dB 1 | {col} 2 | dB 2 | probe RMS | skip | samples |\n\
         |---|---|---|---|---|---|---|---|---|\n",
        plan.key,
        plan.base.display(),
        plan.key
    );
    for r in rows {
        let a = r.analysis.as_ref();
        let (s1, d1) = fmt_peak(a, 0);
        let (s2, d2) = fmt_peak(a, 1);
        let (rms, skip, n) = a.map_or(("-".into(), "-".into(), "-".into()), |a| {
            (
                format!("{:.4e}", a.rms),
                format!("{:.3}", a.skip),
                a.samples.to_string(),
            )
        });
        let status = r.status.replace('|', "/");
        s.push_str(&format!(
            "| {} | {status} | {s1} | {d1} | {s2} | {d2} | {rms} | {skip} | {n} |\n",
            r.raw_value()
        ));
    }
    let rules: Vec<String> = rows
        .iter()
        .filter_map(|r| {
            r.analysis
                .as_ref()
                .map(|a| format!("- {}: skip {:.3}, {}", r.label, a.skip, a.skip_rule))
        })
        .collect();
    if !rules.is_empty() {
        s.push_str("\nTransient discarded:\n");
        s.push_str(&rules.join("\n"));
        s.push('\n');
    }
    let notes: Vec<String> = rows
        .iter()
        .filter_map(|r| {
            r.analysis_error
                .as_ref()
                .map(|e| format!("- {}: {e}", r.label))
        })
        .collect();
    if !notes.is_empty() {
        s.push_str("\nNo spectrum:\n");
        s.push_str(&notes.join("\n"));
        s.push('\n');
    }
    s
}

impl Row {
    fn raw_value(&self) -> &str {
        self.label
            .split_once('=')
            .map_or(self.label.as_str(), |(_, v)| v)
    }
}

/// DIR/summary.json.
#[derive(serde::Serialize)]
struct SummaryJson<'a> {
    case: String,
    /// The swept case key.
    key: &'a str,
    points: &'a [Row],
    program: String,
    sensor: &'static str,
    steps: Option<u64>,
}

/// Rewrites DIR/summary.json and DIR/summary.md, each atomically.
pub fn write(plan: &Plan, rows: &[Row], steps: Option<u64>) -> Result<()> {
    let v = crate::cli::report_json(&SummaryJson {
        case: plan.base.display().to_string(),
        key: &plan.key,
        points: rows,
        program: format!("cavity {}", env!("CARGO_PKG_VERSION")),
        sensor: "probe 0",
        steps,
    })?;
    h5io::write_bytes_atomic(
        &plan.out.join("summary.json"),
        serde_json::to_string_pretty(&v)?.as_bytes(),
    )?;
    h5io::write_text_atomic(&plan.out.join("summary.md"), &markdown(plan, rows))?;
    Ok(())
}
