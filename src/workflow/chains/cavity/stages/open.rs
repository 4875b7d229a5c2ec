//! Stages 1-3: the open-loop runs to the limit cycle, the dynamic phasor
//! switched on, and the linearity check of the stabilized loop.

use super::super::cases::Shape;
use super::super::runs::{Run, Start};
use super::super::{Chain, Stabilizer, run_names, stabilized_start};
use super::results::{keyed, sorted_pretty};
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::record::col;
use crate::workflow::pipelines::spectra::{self, limit_cycle_time};
use crate::workflow::pipelines::stats::{moving_std, std_dev};
use anyhow::{Context, Result, bail};
use cavity_control::TimeSeries;
use cavity_control::controllers::ControlConfig;
use cavity_control::linearity;
use cavity_control::spectral::{Spectrum, to_db};
use serde::Serialize;
use std::path::Path;

pub(crate) struct Peaks {
    pub(crate) st: Vec<f64>,
    pub(crate) freq: Vec<f64>,
    pub(crate) levels_db: Vec<f64>,
    pub(crate) spectrum: Spectrum,
}

/// Welch spectrum of the sensor samples `x` and its two strongest peaks.
pub(crate) fn peaks(ch: &Chain, x: &[f64], mach: f64) -> Result<Peaks> {
    let p = spectra::peaks(x, ch.sample_dt, &ch.welch(), 2)?;
    Ok(Peaks {
        st: p.freq.iter().map(|f| f * ch.st(mach)).collect(),
        levels_db: p.levels_db(),
        freq: p.freq,
        spectrum: p.spectrum,
    })
}

/// The open-loop record of one Mach number after its limit-cycle time.
pub(crate) struct OpenLoop {
    pub(crate) ts: TimeSeries,
    /// Moving-RMS saturation time (None: not saturated).
    pub(crate) limit_cycle_t: Option<f64>,
    /// First sample of the analysed part.
    pub(crate) first: usize,
}

/// Where the open-loop records end: `open_record_t`, or `open_t` without one.
pub(crate) fn record_end(ch: &Chain) -> f64 {
    ch.s.open_record_t.unwrap_or(ch.s.open_t)
}

/// The open-loop run whose record the spectra read: the continuation to
/// `open_record_t` if there is one, else the run itself.
pub(crate) fn record_name(ch: &Chain, m: f64) -> String {
    if record_end(ch) > ch.s.open_t {
        format!("{}-record", run_names::open(m))
    } else {
        run_names::open(m)
    }
}

pub(crate) fn open_loop_record(ch: &Chain, dir: &Path, m: f64) -> Result<OpenLoop> {
    let ts = ch.record(dir, &record_name(ch, m))?;
    let y = col(&ts, "y");
    let time = ts.time.to_vec();
    let w = ch.samples(20.0).min(y.len() / 4).max(2);
    let lc = limit_cycle_time(&time, &y, w);
    // The analysed part: from the limit cycle, but at least the last
    // third of the run (a run still growing gives its last third).
    let last_third = 2 * y.len() / 3;
    let first = lc
        .map(|t| ((t / ch.sample_dt).round() as usize).min(last_third))
        .unwrap_or(last_third);
    Ok(OpenLoop {
        ts,
        limit_cycle_t: lc,
        first,
    })
}

/// The open-loop runs to `open_t` and their continuations for the spectra.
fn open_runs(ch: &Chain, dir: &Path) -> Result<()> {
    let runs =
        ch.s.machs
            .iter()
            .map(|&m| Run {
                name: run_names::open(m),
                case: ch.case_for(m, ch.s.open_t, None),
                start: Start::Fresh,
            })
            .collect();
    ch.run_all(dir, runs)?;
    // The continuations for the spectra, from each run's end (its
    // checkpoint, where the branches start, stays as it was).
    let more =
        ch.s.machs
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

/// One Mach number's open loop (summary.json's `open_loop.by_mach` rows).
#[derive(Debug, Clone, Serialize)]
pub(crate) struct OpenRow {
    pub(crate) mach: f64,
    pub(crate) limit_cycle_time: Option<f64>,
    pub(crate) analysed_from: f64,
    pub(crate) rms: f64,
    pub(crate) mean: f64,
    pub(crate) st_peaks: Vec<f64>,
    pub(crate) freq_peaks: Vec<f64>,
    pub(crate) levels_db: Vec<f64>,
}

/// summary.json's `open_loop`: the design point's peaks and every row.
#[derive(Debug, Clone, Serialize)]
struct OpenLoopSummary<'a> {
    mach: f64,
    st_peaks: &'a [f64],
    levels_db: &'a [f64],
    rms: f64,
    limit_cycle_time: Option<f64>,
    by_mach: &'a [OpenRow],
}

/// summary.json's `phasor`: whether a stabilizer is used and what it did.
#[derive(Debug, Clone, Serialize)]
struct PhasorSummary {
    used: bool,
    #[serde(flatten)]
    measured: Option<PhasorMeasured>,
}

#[derive(Debug, Clone, Serialize)]
struct PhasorMeasured {
    limit_cycle_rms: f64,
    final_rms: f64,
    noise_std: f64,
    final_rms_over_noise_std: f64,
    time_to_noise: Option<f64>,
}

/// The open loop at Mach `m`: its row, its table line and its spectrum;
/// at the design point also the trace figure.
fn open_row(ch: &Chain, dir: &Path, m: f64) -> Result<(OpenRow, String, Curve)> {
    let ol = open_loop_record(ch, dir, m)?;
    let y = col(&ol.ts, "y");
    let x = &y[ol.first..];
    let mean = x.iter().sum::<f64>() / x.len() as f64;
    let r = std_dev(x);
    let p = peaks(ch, x, m)?;
    let cell =
        |v: &[f64], k: usize, prec: usize| v.get(k).map_or("-".into(), |x| format!("{x:.prec$}"));
    let md = format!(
        "| {m} | {} | {r:.3e} | {} | {} | {} | {} |\n",
        ol.limit_cycle_t
            .map_or("not saturated".into(), |t| format!("{t:.1}")),
        cell(&p.st, 0, 3),
        cell(&p.levels_db, 0, 1),
        cell(&p.st, 1, 3),
        cell(&p.levels_db, 1, 1),
    );
    let curve = Curve::new(
        format!("M = {m}"),
        p.spectrum.freq.iter().map(|f| f * ch.st(m)).collect(),
        p.spectrum.value.iter().map(|v| to_db(*v)).collect(),
    );
    if m == ch.design_mach {
        lines(
            &dir.join("open_loop_trace.png"),
            &format!("Uncontrolled sensor pressure, M = {m}"),
            "t (D/a_inf)",
            "p - mean at (L, -D/2) (rho_inf a_inf^2)",
            false,
            false,
            &[Curve::new(
                "p - mean",
                ol.ts.time.to_vec(),
                y.iter().map(|v| v - mean).collect(),
            )],
        )?;
    }
    let row = OpenRow {
        mach: m,
        limit_cycle_time: ol.limit_cycle_t,
        analysed_from: ol.first as f64 * ch.sample_dt,
        rms: r,
        mean,
        st_peaks: p.st,
        freq_peaks: p.freq,
        levels_db: p.levels_db,
    };
    Ok((row, md, curve))
}

/// Stage `open_loop`: the uncontrolled runs to the limit cycle at every
/// Mach number, their spectra and Strouhal peaks.
pub(crate) fn open_loop(ch: &Chain, dir: &Path) -> Result<StageResult> {
    open_runs(ch, dir)?;
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    let mut md = String::from(
        "| M | limit cycle at t | RMS | St 1 | dB 1 | St 2 | dB 2 |\n|---|---|---|---|---|---|---|\n",
    );
    for &m in &ch.s.machs {
        let (row, line, curve) = open_row(ch, dir, m)?;
        md.push_str(&line);
        curves.push(curve);
        rows.push(row);
    }
    lines(
        &dir.join("open_loop_spectra.png"),
        "Open-loop sensor spectra on the limit cycle",
        "St = f L / U",
        "PSD (dB re 1)",
        false,
        false,
        &curves,
    )?;
    md.push_str(&format!(
        "\nOpen-loop runs of {} time units from the case's initial state (records to {} for the \
         spectra); spectra (Welch, {} samples per segment) from the limit-cycle time (moving RMS over 20 at 90% of the last; \
         at most the last third of the run).\n\nFiles: open_loop_trace.png, \
         open_loop_spectra.png, runs/open-M*/probes.h5",
        ch.s.open_t,
        record_end(ch),
        ch.s.segment
    ));
    let design = rows
        .iter()
        .find(|r| r.mach == ch.design_mach)
        .context("the design Mach number is one of the open-loop runs")?;
    let summary = OpenLoopSummary {
        mach: ch.design_mach,
        st_peaks: &design.st_peaks,
        levels_db: &design.levels_db,
        rms: design.rms,
        limit_cycle_time: design.limit_cycle_time,
        by_mach: &rows,
    };
    Ok(StageResult {
        summary: keyed("open_loop", summary)?,
        markdown: md,
        files: vec!["open_loop_trace.png".into(), "open_loop_spectra.png".into()],
    })
}

/// Time series of a branch shifted to the open-loop run's time axis.
pub(crate) fn shifted_time(ts: &TimeSeries) -> Vec<f64> {
    let t0 = ts.meta.initial_time.unwrap_or(0.0);
    ts.time.iter().map(|t| t + t0).collect()
}

pub(crate) fn phasor(ch: &Chain, dir: &Path) -> Result<StageResult> {
    if ch.s.stabilizer == Stabilizer::None {
        return Ok(StageResult {
            summary: keyed(
                "phasor",
                PhasorSummary {
                    used: false,
                    measured: None,
                },
            )?,
            markdown: "No stabilizer: the case is open-loop stable (`stabilizer = \"none\"`)."
                .into(),
            files: vec![],
        });
    }
    let m = ch.design_mach;
    ch.run_all(
        dir,
        vec![Run {
            name: "phasor".into(),
            case: ch.case_for(
                m,
                ch.s.phasor_t,
                Some(ch.stabilized_control(ch.s.phasor_t_on)),
            ),
            start: Start::Initial(ch.checkpoint(dir, &run_names::open(m))?),
        }],
    )?;
    let ts = ch.record(dir, "phasor")?;
    let y = col(&ts, "y");
    let n_on = ch.samples(ch.s.phasor_t_on).min(y.len());
    let w = ch.samples(ch.s.noise_window).min(y.len());
    let lc = std_dev(&y[..n_on.max(1)]);
    let tail = std_dev(&y[y.len() - w..]);
    let sigma = ch.noise_std();
    let mr = moving_std(&y, w);
    // mr[k] is the std over samples k .. k + w.
    let ttn = (n_on..mr.len())
        .find(|&k| mr[k] <= 1.5 * sigma)
        .map(|k| (k + w) as f64 * ch.sample_dt - ch.s.phasor_t_on);
    phasor_trace(ch, dir, &ts, lc)?;
    let ratio = tail / sigma;
    Ok(StageResult {
        summary: keyed(
            "phasor",
            PhasorSummary {
                used: true,
                measured: Some(PhasorMeasured {
                    limit_cycle_rms: lc,
                    final_rms: tail,
                    noise_std: sigma,
                    final_rms_over_noise_std: ratio,
                    time_to_noise: ttn,
                }),
            },
        )?,
        markdown: format!(
            "The dynamic phasor ({} modes) switched on at t = {} of its branch from the limit \
             cycle: the measured sensor RMS goes from {lc:.3e} to {tail:.3e} over the last {} \
             time units, {ratio:.2} x the noise std {sigma:.3e} (1 = the noise alone); at the \
             noise level (moving RMS <= 1.5 noise std) {} after switch-on.\n\nFiles: \
             phasor_trace.png, runs/phasor/probes.h5",
            ch.s.phasor_modes.len(),
            ch.s.phasor_t_on,
            ch.s.noise_window,
            ttn.map_or("never".into(), |t| format!("{t:.1} time units")),
        ),
        files: vec!["phasor_trace.png".into()],
    })
}

/// phasor_trace.png: the open-loop run and the phasor's branch after it,
/// about their mean, with the switch-on marked (`lc`: the limit cycle's
/// RMS, for the marker's height).
fn phasor_trace(ch: &Chain, dir: &Path, ts: &TimeSeries, lc: f64) -> Result<()> {
    let m = ch.design_mach;
    let ol = ch.record(dir, &run_names::open(m))?;
    let mut t_all = ol.time.to_vec();
    let mut y_all = col(&ol, "y");
    t_all.extend(shifted_time(ts));
    y_all.extend(col(ts, "y"));
    // Fluctuations about the limit cycle's mean (the sensor reads p).
    let p_mean = y_all.iter().sum::<f64>() / y_all.len() as f64;
    let y_all: Vec<f64> = y_all.iter().map(|v| v - p_mean).collect();
    let t_on_abs = ch.s.open_t + ch.s.phasor_t_on;
    lines(
        &dir.join("phasor_trace.png"),
        &format!("Dynamic phasor switched on at t = {t_on_abs} (M = {m})"),
        "t (D/a_inf)",
        "measured p - mean (rho_inf a_inf^2)",
        false,
        false,
        &[
            Curve::new("sensor", t_all, y_all),
            Curve::new(
                "switch-on",
                vec![t_on_abs, t_on_abs],
                vec![-3.0 * lc, 3.0 * lc],
            ),
        ],
    )?;
    Ok(())
}

/// The scale of the homogeneity run (u1 against `SCALE` u1).
const SCALE: f64 = 2.0;

/// One forcing std tried by the linearity check, and its errors.
#[derive(Debug, Clone, Copy, Serialize)]
pub(crate) struct LinearityTry {
    pub(crate) forcing_std: f64,
    pub(crate) additivity_err: f64,
    pub(crate) homogeneity_err: f64,
}

/// What the linearity runs found at the forcing std they settled on.
pub(crate) struct LinearityCheck {
    pub(crate) lin: linearity::Linearity,
    pub(crate) std: f64,
    pub(crate) tried: Vec<LinearityTry>,
}

/// summary.json's `identification.linearity`.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct LinearitySummary {
    pub(crate) additivity_err: f64,
    pub(crate) homogeneity_err: f64,
    pub(crate) forcing_std: f64,
    pub(crate) scale: f64,
    pub(crate) tolerance: f64,
    pub(crate) record_t: f64,
    pub(crate) tried: Vec<LinearityTry>,
    /// "pilot regulator" for stage 5's check (none: the stabilizer's loop).
    #[serde(rename = "loop", skip_serializing_if = "Option::is_none")]
    pub(crate) loop_name: Option<&'static str>,
}

/// The linearity stage's file: the forcing std it settled on (what the
/// later stages read) and every std tried.
#[derive(Debug, Clone, Serialize)]
struct LinearityFile<'a> {
    forcing_std: f64,
    tried: &'a [LinearityTry],
}

impl LinearityCheck {
    /// The `identification.linearity` summary entry.
    pub(crate) fn summary(&self, ch: &Chain) -> LinearitySummary {
        LinearitySummary {
            additivity_err: self.lin.additivity_err,
            homogeneity_err: self.lin.homogeneity_err,
            forcing_std: self.std,
            scale: SCALE,
            tolerance: ch.s.lin_tol,
            record_t: ch.s.lin_t,
            tried: self.tried.clone(),
            loop_name: None,
        }
    }
}

/// Runs of one linearity check: unforced, u1, u2, their sum, u1 scaled.
pub(crate) const LINEARITY_RUNS: usize = 5;

/// The forcing of a linearity check: the first std tried (halved on
/// failure), its shape, and the window its components are generated over
/// (the record the first run is continued into).
pub(crate) struct LinForcing<'a> {
    pub(crate) start_std: f64,
    pub(crate) shape: Shape<'a>,
    pub(crate) window: f64,
}

/// The linearity runs (zero, u1, u2, u1 + u2, 2 u1, each `lin_t` long)
/// of the loop `control` from the checkpoint `from`, named `prefix-...`;
/// forcing windows `window` long so that u1 can be continued into a
/// record. Halves the std (up to `lin_tries` times when `retry`) until
/// both errors are under `lin_tol`; errors if they never are.
pub(crate) fn linearity_runs(
    ch: &Chain,
    dir: &Path,
    control: &ControlConfig,
    from: &Path,
    prefix: &str,
    retry: bool,
    forcing: LinForcing,
) -> Result<LinearityCheck> {
    let runs = LinRuns {
        control,
        from,
        prefix,
        forcing: &forcing,
    };
    let mut std = forcing.start_std;
    let mut tried = Vec::new();
    let (lin, std) = loop {
        let l = runs.check_at(ch, dir, std)?;
        tried.push(LinearityTry {
            forcing_std: std,
            additivity_err: l.additivity_err,
            homogeneity_err: l.homogeneity_err,
        });
        if l.additivity_err.max(l.homogeneity_err) < ch.s.lin_tol
            || !retry
            || tried.len() > ch.s.lin_tries
        {
            break (l, std);
        }
        std /= 2.0;
    };
    if lin.additivity_err.max(lin.homogeneity_err) >= ch.s.lin_tol {
        bail!(
            "the linearity check of {prefix} does not hold at a forcing std of {std:e}: \
             {} (tolerance {})",
            serde_json::to_string(&tried)?,
            ch.s.lin_tol
        );
    }
    Ok(LinearityCheck { lin, std, tried })
}

/// One linearity check's runs: the loop, the state they start from, their
/// names' prefix and their forcing.
struct LinRuns<'a> {
    control: &'a ControlConfig,
    from: &'a Path,
    prefix: &'a str,
    forcing: &'a LinForcing<'a>,
}

impl LinRuns<'_> {
    /// Runs the five runs at forcing std `std` and checks their responses
    /// y(u) - y(0) over `lin_t`.
    fn check_at(&self, ch: &Chain, dir: &Path, std: f64) -> Result<linearity::Linearity> {
        let (a, prefix) = (SCALE, self.prefix);
        let specs: [(&str, Vec<(f64, u64)>); LINEARITY_RUNS] = [
            ("zero", vec![]),
            ("u1", vec![(std, 21)]),
            ("u2", vec![(std, 22)]),
            ("sum", vec![(std, 21), (std, 22)]),
            ("scaled", vec![(a * std, 21)]),
        ];
        ch.run_all(
            dir,
            specs
                .iter()
                .map(|(w, c)| self.run(ch, run_names::linearity(prefix, std, w), c))
                .collect(),
        )?;
        let n = ch.samples(ch.s.lin_t);
        let y = |w: &str| -> Result<Vec<f64>> {
            let name = run_names::linearity(prefix, std, w);
            let v = col(&ch.record(dir, &name)?, "y");
            if v.len() < n {
                bail!("{name}: {} samples, expected {n}", v.len());
            }
            Ok(v[..n].to_vec())
        };
        let y0 = y("zero")?;
        let forced = |w: &str| -> Result<Vec<f64>> {
            Ok(y(w)?.iter().zip(&y0).map(|(a, b)| a - b).collect())
        };
        Ok(linearity::check(
            &forced("u1")?,
            &forced("u2")?,
            &forced("sum")?,
            &forced("scaled")?,
            a,
        )?)
    }

    /// The run `name` forced by `comps` (none: unforced), `lin_t` long.
    fn run(&self, ch: &Chain, name: String, comps: &[(f64, u64)]) -> Run {
        let LinForcing { shape, window, .. } = *self.forcing;
        Run {
            name,
            case: ch.case_for(
                ch.design_mach,
                ch.s.lin_t,
                Some(ControlConfig {
                    forcing: (!comps.is_empty()).then(|| ch.forcing(comps, window, shape)),
                    ..self.control.clone()
                }),
            ),
            start: Start::Initial(self.from.to_path_buf()),
        }
    }
}

pub(crate) fn linearity(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let m = ch.design_mach;
    let a = SCALE;
    let from = stabilized_start(ch, dir)?;
    let check = linearity_runs(
        ch,
        dir,
        &ch.forcing_control(dir)?,
        &from,
        "lin",
        true,
        LinForcing {
            start_std: ch.s.forcing_std,
            shape: Shape::Bands,
            window: ch.s.id_t,
        },
    )?;
    let LinearityCheck { lin, std, tried } = &check;
    std::fs::write(
        dir.join(ch.files.linearity()),
        sorted_pretty(&LinearityFile {
            forcing_std: *std,
            tried,
        })?,
    )?;
    Ok(StageResult {
        summary: keyed("identification", keyed("linearity", check.summary(ch))?)?,
        markdown: format!(
            "White-noise forcing uw (std {std:e}, band {} a_inf/D) of the \
             stabilized loop at M = {m}, every run from the same stabilized state with the same \
             noise seed; responses y(u) - y(0) over {} time units: additivity error {:.2e} \
             (u1, u2 of seeds 21, 22 and their sum), homogeneity error {:.2e} (u1 and {a} u1), \
             tolerance {}. Tried: {}.\n\nFiles: linearity.json, runs/lin-*",
            ch.s.forcing_band
                .map_or("up to Nyquist".to_string(), |b| format!("{b:?}")),
            ch.s.lin_t,
            lin.additivity_err,
            lin.homogeneity_err,
            ch.s.lin_tol,
            tried
                .iter()
                .map(|t| format!(
                    "std {:e}: {:.2e} / {:.2e}",
                    t.forcing_std, t.additivity_err, t.homogeneity_err
                ))
                .collect::<Vec<_>>()
                .join("; ")
        ),
        files: vec![ch.files.linearity()],
    })
}
