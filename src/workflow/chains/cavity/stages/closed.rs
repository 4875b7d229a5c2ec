//! Stages 6-8: the regulator switched on at the design point and at the
//! other Mach numbers, and the open- against closed-loop spectra.

use super::super::runs::{Run, Start};
use super::super::{Chain, mach_label, run_names};
use super::open::{OpenLoop, open_loop_record, shifted_time};
use super::results::keyed;
use crate::plot::{Curve, lines};
use crate::workflow::chains::StageResult;
use crate::workflow::pipelines::record::col;
use crate::workflow::pipelines::spectra;
use crate::workflow::pipelines::stats::{max_abs, moving_std, std_dev};
use anyhow::{Context, Result};
use cavity_control::spectral::{Spectrum, psd, psd_interval_db, to_db, welch_dof};
use cavity_control::{TimeSeries, h5io};
use serde::Serialize;
use std::path::Path;

/// What an LQG branch did at one Mach number.
#[derive(Debug, Clone, Serialize)]
pub(crate) struct Outcome {
    pub(crate) mach: f64,
    pub(crate) stable: bool,
    pub(crate) peak_reduction_db: f64,
    /// Time after switch-on to the noise level (None: never).
    pub(crate) time_to_noise: Option<f64>,
    /// Open-loop limit-cycle RMS and the final closed-loop RMS (measured).
    pub(crate) open_loop_rms: f64,
    pub(crate) final_rms: f64,
    pub(crate) final_rms_over_noise_std: f64,
    /// Strongest open-loop peak: St, level, and the closed-loop level there.
    pub(crate) peak_st: f64,
    pub(crate) open_loop_peak_db: f64,
    pub(crate) closed_loop_db: f64,
    /// The reduction at which the closed loop reads the sensor-noise floor:
    /// the open-loop peak over 2 sigma^2 dt, at the same resolution. A
    /// tone's PSD peak grows with the segment length, the floor does not. A
    /// loop with |S| < 1 at the tone reads below the floor (the measured
    /// y = n / (1 + PK) there), so the reduction can pass it.
    pub(crate) noise_floor_bound_db: f64,
    /// The 95% interval of the reduction from the closed-loop estimate's
    /// own scatter: that bin of a noise-level spectrum is chi-square with
    /// `closed_loop_dof` degrees of freedom (Welch segments, Hann, 50%
    /// overlap), so a reduction a fraction of a dB from a target is within
    /// the measurement's resolution. The open-loop tone is taken as exact.
    pub(crate) peak_reduction_ci95_db: [f64; 2],
    pub(crate) closed_loop_dof: f64,
    /// The Welch segment (samples) of both spectra: `segment`, or less
    /// where the open loop's record after its limit cycle is shorter.
    pub(crate) segment: usize,
    pub(crate) max_abs_u: f64,
    pub(crate) nu_gap: Option<f64>,
}

impl Outcome {
    /// The peak reduction and its 95% interval, for the tables.
    pub(crate) fn reduction_text(&self) -> String {
        let [lo, hi] = self.peak_reduction_ci95_db;
        format!("{:.1} ({lo:.1} to {hi:.1})", self.peak_reduction_db)
    }
}

pub(crate) fn closed_runs(ch: &Chain, dir: &Path, machs: &[f64]) -> Result<()> {
    let runs = machs
        .iter()
        .map(|&m| -> Result<Run> {
            Ok(Run {
                name: run_names::closed(m),
                case: ch.case_for(m, ch.s.closed_t, Some(ch.lqg_control(dir, ch.s.lqg_t_on)?)),
                start: Start::Initial(ch.checkpoint(dir, &run_names::open(m))?),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    ch.run_all(dir, runs)
}

/// The open-loop spectrum (and its peaks), the closed-loop one and the bin
/// of the open loop's strongest peak, both on one frequency grid: Welch
/// segments of `segment` samples, or fewer for both where a record is
/// shorter. With a segment of its own, a shorter open-loop record put its
/// tone's bin at another frequency of the closed loop's grid (at M = 0.5 of
/// the chain of 2026-12-22: 762 samples after the limit cycle, the tone at
/// f 0.105 against the closed loop's bin at 0.078).
fn tone_spectra(
    open: &[f64],
    closed: &[f64],
    segment: usize,
    dt: f64,
) -> Result<(usize, spectra::Peaks, Spectrum, usize)> {
    let segment = segment.min(open.len()).min(closed.len());
    let welch = spectra::welch(segment);
    let po = spectra::peaks(open, dt, &welch, 2)?;
    let pc = psd(closed, dt, &welch)?;
    let i = po
        .spectrum
        .value
        .iter()
        .enumerate()
        .skip(1)
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(1, |(i, _)| i);
    Ok((segment, po, pc, i))
}

pub(crate) fn outcome(ch: &Chain, dir: &Path, m: f64) -> Result<(Outcome, Vec<(String, Curve)>)> {
    outcome_of(ch, dir, m, &run_names::closed(m))
}

/// `outcome` of the closed-loop run `run` at Mach number m (switched on at
/// `lqg_t_on` of its branch from the open-loop limit cycle), with its curves:
/// the trace, and the open- and closed-loop spectra against St.
pub(crate) fn outcome_of(
    ch: &Chain,
    dir: &Path,
    m: f64,
    run: &str,
) -> Result<(Outcome, Vec<(String, Curve)>)> {
    let ol = open_loop_record(ch, dir, m)?;
    let yo = col(&ol.ts, "y");
    let xo = &yo[ol.first..];
    let ts = ch.record(dir, run)?;
    let y = col(&ts, "y");
    let (time_to_noise, fin, stable) = settling(ch, &y);
    let settled = &y[ch.samples(ch.s.lqg_t_on + ch.s.settle_t).min(y.len() - 32)..];
    let (segment, po, pc, i) = tone_spectra(xo, settled, ch.s.segment, ch.sample_dt)?;
    let welch = spectra::welch(segment);
    let (lo, lc) = (to_db(po.spectrum.value[i]), to_db(pc.value[i]));
    let dof = welch_dof(settled.len(), &welch).unwrap_or(2.0);
    let (ci_lo, ci_hi) = psd_interval_db(dof);
    let out = Outcome {
        mach: m,
        stable,
        peak_reduction_db: lo - lc,
        time_to_noise,
        open_loop_rms: std_dev(xo),
        final_rms: fin,
        final_rms_over_noise_std: fin / ch.noise_std(),
        peak_st: po.spectrum.freq[i] * ch.st(m),
        segment,
        open_loop_peak_db: lo,
        closed_loop_db: lc,
        noise_floor_bound_db: lo - noise_floor_db(ch),
        peak_reduction_ci95_db: [lo - lc - ci_hi, lo - lc - ci_lo],
        closed_loop_dof: dof,
        max_abs_u: max_abs(&col(&ts, "u")),
        nu_gap: None,
    };
    let st = ch.st(m);
    let curves = vec![
        ("trace".to_string(), trace(ch, m, &ol, &ts)),
        (
            "open".to_string(),
            psd_curve(format!("open loop M = {m}"), &po.spectrum, st),
        ),
        (
            "closed".to_string(),
            psd_curve(format!("closed loop M = {m}"), &pc, st),
        ),
    ];
    Ok((out, curves))
}

/// How the closed loop `y` comes down: the time after switch-on to the
/// noise level (a moving RMS over `noise_window` at most 1.5 noise std;
/// none if never), the final RMS over that window, and whether it is at
/// the noise level.
fn settling(ch: &Chain, y: &[f64]) -> (Option<f64>, f64, bool) {
    let sigma = ch.noise_std();
    let w = ch.samples(ch.s.noise_window).min(y.len());
    let n_on = ch.samples(ch.s.lqg_t_on);
    let mr = moving_std(y, w);
    // mr[k] is the std over samples k .. k + w.
    let ttn = (n_on..mr.len())
        .find(|&k| mr[k] <= 1.5 * sigma)
        .map(|k| (k + w) as f64 * ch.sample_dt - ch.s.lqg_t_on);
    let fin = std_dev(&y[y.len() - w..]);
    (ttn, fin, fin <= 1.5 * sigma)
}

/// The sensor trace: the open loop up to the branch point, then the branch
/// `ts`, as fluctuations about the open-loop limit cycle's mean (the sensor
/// reads p).
fn trace(ch: &Chain, m: f64, ol: &OpenLoop, ts: &TimeSeries) -> Curve {
    let yo = col(&ol.ts, "y");
    let xo = &yo[ol.first..];
    let n_branch = ol
        .ts
        .time
        .iter()
        .take_while(|&&t| t <= ch.s.open_t + 1e-9)
        .count();
    let mut t_all: Vec<f64> = ol.ts.time.iter().take(n_branch).copied().collect();
    let mut y_all = yo[..n_branch].to_vec();
    t_all.extend(shifted_time(ts));
    y_all.extend(col(ts, "y"));
    let p_mean = xo.iter().sum::<f64>() / xo.len() as f64;
    let y_all: Vec<f64> = y_all.iter().map(|v| v - p_mean).collect();
    Curve::new(format!("M = {m}"), t_all, y_all)
}

/// A PSD in dB against St (`st` per unit frequency).
fn psd_curve(label: String, s: &Spectrum, st: f64) -> Curve {
    Curve::new(
        label,
        s.freq.iter().map(|f| f * st).collect(),
        s.value.iter().map(|v| to_db(*v)).collect(),
    )
}

/// The measurement noise floor of a PSD: 2 sigma^2 dt, dB re 1.
pub(crate) fn noise_floor_db(ch: &Chain) -> f64 {
    to_db(2.0 * ch.s.noise_var * ch.sample_dt)
}

pub(crate) fn fmt_outcome_row(o: &Outcome) -> String {
    format!(
        "| {} | {} | {} | {} | {:.3e} | {:.3e} ({:.2} noise std) | {} |\n",
        o.mach,
        if o.stable { "yes" } else { "no" },
        o.reduction_text(),
        o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
        o.open_loop_rms,
        o.final_rms,
        o.final_rms_over_noise_std,
        o.nu_gap.map_or("-".into(), |g| format!("{g:.3}")),
    )
}

pub(crate) const TABLE_HEAD: &str = "| M | stable | peak reduction (dB, 95% interval) | time to noise | open-loop RMS | final RMS | nu-gap |\n|---|---|---|---|---|---|---|\n";

pub(crate) fn closed_design(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let m = ch.design_mach;
    closed_runs(ch, dir, &[m])?;
    let (o, curves) = outcome(ch, dir, m)?;
    let t_on = ch.s.open_t + ch.s.lqg_t_on;
    let trace = curves[0].1.clone();
    lines(
        &dir.join("closed_loop_design.png"),
        &format!("Fig. 7: LQG switched on at t = {t_on}, M = {m}"),
        "t (D/a_inf)",
        "measured p - mean (rho_inf a_inf^2)",
        false,
        false,
        &[trace],
    )?;
    Ok(StageResult {
        summary: keyed("closed_loop", [&o])?,
        markdown: format!(
            "{TABLE_HEAD}{}\nThe regulator switched on at t = {t_on} on the limit cycle \
             (branch time {}); noise level = moving RMS over {} at most 1.5 noise std ({:.3e}); \
             largest |u| {:.3e}.\n\nFiles: closed_loop_design.png, runs/{}/probes.h5",
            fmt_outcome_row(&o),
            ch.s.lqg_t_on,
            ch.s.noise_window,
            1.5 * ch.noise_std(),
            o.max_abs_u,
            run_names::closed(m)
        ),
        files: vec!["closed_loop_design.png".into()],
    })
}

pub(crate) fn closed_mach(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let others: Vec<f64> =
        ch.s.machs
            .iter()
            .copied()
            .filter(|&m| m != ch.design_mach)
            .collect();
    closed_runs(ch, dir, &others)?;
    let mut rows = Vec::new();
    let mut traces = Vec::new();
    let mut files = vec!["closed_loop_mach.png".to_string()];
    let mut md = String::from(TABLE_HEAD);
    let t_on = ch.s.open_t + ch.s.lqg_t_on;
    for &m in &ch.s.machs {
        let (o, c) = outcome(ch, dir, m)?;
        md.push_str(&fmt_outcome_row(&o));
        // One panel per Mach number too: the levels differ by 10x.
        let name = ch.files.mach_png("closed_loop", m);
        lines(
            &dir.join(&name),
            &format!(
                "Fig. 8: the M = {} regulator at M = {m}, on at t = {t_on}",
                ch.design_mach
            ),
            "t (D/a_inf)",
            "measured p - mean (rho_inf a_inf^2)",
            false,
            false,
            &[c[0].1.clone()],
        )?;
        files.push(name);
        traces.push(c[0].1.clone());
        rows.push(o);
    }
    lines(
        &dir.join("closed_loop_mach.png"),
        &format!(
            "Fig. 8: the M = {} regulator switched on at t = {}",
            ch.design_mach,
            ch.s.open_t + ch.s.lqg_t_on
        ),
        "t (D/a_inf)",
        "measured p - mean (rho_inf a_inf^2)",
        false,
        false,
        &traces,
    )?;
    md.push_str(&format!(
        "\nFiles: {}, runs/closed-M*/probes.h5",
        files.join(", ")
    ));
    Ok(StageResult {
        summary: keyed("closed_loop", &rows)?,
        markdown: md,
        files,
    })
}

/// Stage `spectra`'s columns of summary.json's `closed_loop` rows.
#[derive(Debug, Clone, Serialize)]
struct SpectraRow {
    mach: f64,
    open_loop_peak_db: f64,
    closed_loop_db: f64,
    peak_st: f64,
    noise_floor_bound_db: f64,
    segment: usize,
}

/// Stage `spectra`'s summary fragment.
#[derive(Debug, Clone, Serialize)]
struct SpectraSummary {
    closed_loop: Vec<SpectraRow>,
    noise_floor_db: f64,
}

const SPECTRA_HEAD: &str = "| M | strongest open-loop peak St | open loop (dB) | closed loop there (dB) | reduction (dB) | bound (dB) | Welch segment | stable | time to noise |\n|---|---|---|---|---|---|---|---|---|\n";

pub(crate) fn spectra(ch: &Chain, dir: &Path) -> Result<StageResult> {
    let mut files = Vec::new();
    let mut md = String::from(SPECTRA_HEAD);
    let floor = noise_floor_db(ch);
    let mut rows = Vec::new();
    // The spectra as data too: one group per Mach number.
    let h5_path = dir.join("spectra.h5");
    h5io::write_h5_atomic(&h5_path, |h5| {
        for &m in &ch.s.machs {
            let (o, c) = outcome(ch, dir, m)?;
            put_spectra(&h5.create_group(&mach_label(m))?, &h5_path, &c)?;
            files.push(spectra_png(ch, dir, m, &c, floor)?);
            md.push_str(&format!(
                "| {m} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} | {} | {} | {} |\n",
                o.peak_st,
                o.open_loop_peak_db,
                o.closed_loop_db,
                o.peak_reduction_db,
                o.noise_floor_bound_db,
                o.segment,
                if o.stable { "yes" } else { "no" },
                o.time_to_noise.map_or("-".into(), |t| format!("{t:.1}")),
            ));
            rows.push(SpectraRow {
                mach: m,
                open_loop_peak_db: o.open_loop_peak_db,
                closed_loop_db: o.closed_loop_db,
                peak_st: o.peak_st,
                noise_floor_bound_db: o.noise_floor_bound_db,
                segment: o.segment,
            });
        }
        h5io::write_str_attr(
            h5,
            "units",
            "St = f L / U; PSD of the measured sensor pressure (rho_inf a_inf^2), dB re 1, Welch",
        )?;
        Ok(())
    })?;
    files.push("spectra.h5".into());
    md.push_str(&format!(
        "\nWelch PSD with {} samples per segment, or fewer for both where the open loop's \
         record after its limit cycle is shorter (the segment column), so that both are on one \
         frequency grid (open loop from the limit cycle, closed loop from {} after switch-on); \
         the measurement noise floor is {floor:.1} dB; the bound is \
         the open-loop peak over that floor: the reduction of a loop that reads the floor at the \
         tone (one with |S| < 1 there reads below it, the measured y being n / (1 + PK)). \
         The paper: 41 dB at M = 0.6, 44 dB at 0.5, 37 dB at 0.7; stable for 0.4 <= M <= 0.7, only \
         slightly reduced at 0.8.\n\nFiles: {}",
        ch.s.segment,
        ch.s.settle_t,
        files.join(", ")
    ));
    Ok(StageResult {
        summary: serde_json::to_value(SpectraSummary {
            closed_loop: rows,
            noise_floor_db: floor,
        })?,
        markdown: md,
        files,
    })
}

/// One Mach number's open- and closed-loop spectra (`outcome`'s curves 1
/// and 2) into its group of spectra.h5, each with its units.
fn put_spectra(g: &hdf5::Group, h5_path: &Path, c: &[(String, Curve)]) -> Result<()> {
    let put = |name: &str, v: &[f64]| -> Result<()> {
        let ds = g
            .new_dataset_builder()
            .with_data(v)
            .create(name)
            .with_context(|| format!("{}: cannot write {name}", h5_path.display()))?;
        let units = if name.starts_with("st_") {
            "1 (St = f L / U)"
        } else {
            "dB re 1 (rho_inf a_inf^2)^2 per unit of f in a_inf/D"
        };
        h5io::write_str_attr(&ds, "units", units)?;
        Ok(())
    };
    put("st_open", &c[1].1.x)?;
    put("psd_open_db", &c[1].1.y)?;
    put("st_closed", &c[2].1.x)?;
    put("psd_closed_db", &c[2].1.y)
}

/// Fig. 9 at Mach number m: both spectra and the noise floor; its file name.
fn spectra_png(
    ch: &Chain,
    dir: &Path,
    m: f64,
    c: &[(String, Curve)],
    floor: f64,
) -> Result<String> {
    let name = ch.files.mach_png("spectra", m);
    let fl = &c[1].1.x;
    let n = fl.len();
    lines(
        &dir.join(&name),
        &format!("Fig. 9: open- and closed-loop sensor spectra, M = {m}"),
        "St = f L / U",
        "PSD (dB re 1)",
        false,
        false,
        &[
            c[1].1.clone(),
            c[2].1.clone(),
            Curve::new(
                "noise floor 2 sigma^2 dt",
                vec![fl[0], fl[n - 1]],
                vec![floor, floor],
            ),
        ],
    )?;
    Ok(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tone at f0 over white noise, n samples at dt.
    fn tone(n: usize, f0: f64, amp: f64, noise: f64, seed: u64) -> Vec<f64> {
        let w = cavity_control::signals::white_noise(n, noise, None, 0.1, seed);
        (0..n)
            .map(|k| amp * (2.0 * std::f64::consts::PI * f0 * k as f64 * 0.1).sin() + w[k])
            .collect()
    }

    #[test]
    fn a_short_open_loop_record_is_compared_at_its_tone() {
        // The chain's M = 0.5 case: 762 open-loop samples, 2,051 closed-loop
        // ones, segments of 1,024; the closed loop keeps the tone 40 dB down.
        let (f0, noise) = (0.105, 1e-4);
        let open = tone(762, f0, 1e-2, noise, 1);
        let closed = tone(2051, f0, 1e-4, noise, 2);
        let (seg, po, pc, i) = tone_spectra(&open, &closed, 1024, 0.1).unwrap();
        assert_eq!(seg, 762);
        assert_eq!(po.spectrum.freq[i], pc.freq[i], "one frequency grid");
        assert!(
            (po.spectrum.freq[i] - f0).abs() < 10.0 / 762.0,
            "{}",
            po.spectrum.freq[i]
        );
        // Measured: 40.5 dB (the tone's 40 dB, give or take the closed loop's
        // noise in that bin); the closed loop on a grid of its own, as
        // before, gave 63.1: the noise at another frequency.
        let red = to_db(po.spectrum.value[i]) - to_db(pc.value[i]);
        assert!((38.0..42.0).contains(&red), "{red}");
        // A full-length open loop keeps the chain's segment.
        let open = tone(1500, f0, 1e-2, noise, 1);
        assert_eq!(tone_spectra(&open, &closed, 1024, 0.1).unwrap().0, 1024);
    }
}
