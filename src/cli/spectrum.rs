//! `cavity spectrum DATA.h5`: Welch PSD of the sensor signal and the Strouhal
//! numbers St = f L / U and levels of its strongest peaks.

use anyhow::{Context, Result, bail};
use cavity::plot;
use cavity::workflow::case::PlantKind;
use cavity::workflow::pipelines::record::case_number;
pub use cavity::workflow::pipelines::spectra::Skip;
use cavity::workflow::pipelines::spectra::{
    self, default_segment, from_time, lab_segment, limit_cycle_time, welch,
};
use cavity::workflow::pipelines::stats::mean_rms;
use cavity_control::TimeSeries;
use cavity_control::sampling::round_sig;
use cavity_control::spectral::to_db;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Probe record (.h5 or .csv).
    pub data: PathBuf,
    #[command(flatten)]
    pub columns: crate::cli::ColumnsArg,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Plot of the spectrum.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Discard the record before this time (the initial transient; units of
    /// D/a_inf), or `auto`: from the limit-cycle time (see --window).
    #[arg(long, default_value = "0", value_parser = parse_skip)]
    pub skip: Skip,
    /// Window (units of D/a_inf) of the moving RMS that dates the limit cycle:
    /// the first window whose RMS reaches 90% of the last window's.
    #[arg(long, default_value_t = 20.0)]
    pub window: f64,
    /// Output channel to analyse (0 = the sensor).
    #[arg(long, default_value_t = 0)]
    pub channel: usize,
    /// Free-stream Mach number (U = M); default: from the record's case attribute.
    #[arg(long)]
    pub mach: Option<f64>,
    /// Cavity length over depth; default: from the record's case attribute.
    #[arg(long)]
    pub l_over_d: Option<f64>,
    /// Welch segment length in samples (default: for a cavity or Rijke
    /// record, the largest power of two giving at least 3 half-overlapping
    /// segments, at most 8192 (a limit cycle is nearly periodic); for a lab
    /// record, the largest giving at least 8, 64 to 16,384 (broadband-driven
    /// modes need averages)).
    #[arg(long)]
    pub segment: Option<usize>,
    /// Number of peaks to report (one per resonance).
    #[arg(long, default_value_t = 4)]
    pub peaks: usize,
    /// A peak is a resonance if it stands this many dB above the background
    /// (the spectrum's median over +-1/16 of its bins outside the peak's
    /// lobe) and is
    /// parted from any stronger peak by a dip deeper than the estimate's
    /// noise makes (the 99% scatter of two bins at its degrees of freedom);
    /// lesser maxima are a lobe's or the floor's noise.
    #[arg(long, value_name = "DB", default_value_t = spectra::PROMINENCE_DB)]
    pub prominence: f64,
    /// Logarithmic frequency axis in the --png figure.
    #[arg(long)]
    pub log_freq: bool,
}

pub(crate) fn parse_skip(s: &str) -> std::result::Result<Skip, String> {
    if s == "auto" {
        return Ok(Skip::Auto);
    }
    match s.parse::<f64>() {
        Ok(t) if t >= 0.0 && t.is_finite() => Ok(Skip::Time(t)),
        _ => Err(format!("'{s}': expected a non-negative time or 'auto'")),
    }
}

pub fn run(args: Args) -> Result<()> {
    let ts = args.columns.read(&args.data)?;
    let name = args.data.display().to_string();
    if args.channel >= ts.n_outputs() {
        bail!(
            "{name}: --channel {}: the record has {} output channels",
            args.channel,
            ts.n_outputs()
        );
    }
    if !(args.prominence >= 0.0 && args.prominence.is_finite()) {
        bail!(
            "--prominence {}: expected a non-negative level in dB",
            args.prominence
        );
    }
    let scale = strouhal_scale(&args, &ts, &name)?;
    let sig = analysed_part(&args, &ts, &name)?;
    let a = analyse(
        &args,
        &sig,
        ts.dt,
        ts.meta.case.is_none() && scale.is_none(),
        &name,
    )?;
    // St = f L / U with f in a_inf/D, L in D and U = M a_inf.
    let st_per_f = scale.map(|(m, l)| l / m);
    let st = |f: f64| st_per_f.map(|k| f * k);
    if args.json {
        print_json(&ts, &name, scale, &sig, &a, &st)?;
    } else {
        print_table(&args, &ts, &name, scale, &sig, &a, &st);
    }
    if let Some(png) = &args.png {
        let spec = &a.found.spectrum;
        // A log axis has no room for f = 0.
        let from = usize::from(args.log_freq);
        let xs: Vec<f64> = spec.freq[from..]
            .iter()
            .map(|&f| st(f).unwrap_or(f))
            .collect();
        let db: Vec<f64> = spec.value[from..]
            .iter()
            .map(|&v| to_db(v.max(1e-300)))
            .collect();
        let freq_label = format!("f ({})", freq_unit(&ts));
        plot::lines(
            png,
            &format!("{} channel {}", name, args.channel),
            if scale.is_some() {
                "St = f L / U"
            } else {
                &freq_label
            },
            "PSD (dB re 1)",
            args.log_freq,
            false,
            &[plot::Curve::new("Welch PSD", xs, db)],
        )?;
    }
    Ok(())
}

/// (M, L/D) of a cavity record or of --mach and --l-over-d; `None` for a
/// record whose frequencies stay in Hz.
fn strouhal_scale(args: &Args, ts: &TimeSeries, name: &str) -> Result<Option<(f64, f64)>> {
    // Only a cavity record (or --mach) has a Strouhal number: a Rijke record
    // and a lab record without a case keep their frequencies in Hz (the
    // record's time taken in seconds).
    let cavity_case = ts
        .meta
        .case
        .as_ref()
        .is_some_and(|c| PlantKind::of_text(c) == PlantKind::Cavity);
    let lab = args.mach.is_none() && args.l_over_d.is_none() && !cavity_case;
    if lab {
        return Ok(None);
    }
    let mach = args
        .mach
        .or_else(|| case_number(ts, "flow", "mach"))
        .with_context(|| format!("{name}: no case attribute with flow.mach; pass --mach"))?;
    let l_over_d = args
        .l_over_d
        .or_else(|| case_number(ts, "geometry", "l_over_d"))
        .with_context(|| {
            format!("{name}: no case attribute with geometry.l_over_d; pass --l-over-d")
        })?;
    if !(mach > 0.0 && l_over_d > 0.0) {
        bail!("M = {mach} and L/D = {l_over_d}: expected positive numbers");
    }
    Ok(Some((mach, l_over_d)))
}

/// The part of the channel that is analysed: from `t0` = start + `skip`.
struct Analysed {
    skip: f64,
    /// When the limit cycle starts, if the record is long enough to say.
    t_lc: Option<f64>,
    t0: f64,
    x: Vec<f64>,
    /// The record's last time.
    end: f64,
}

fn analysed_part(args: &Args, ts: &TimeSeries, name: &str) -> Result<Analysed> {
    let all: Vec<f64> = ts.y.column(args.channel).to_vec();
    let window = (args.window / ts.dt).round() as usize;
    let t_lc = limit_cycle_time(ts.time.as_slice().expect("contiguous"), &all, window);
    let skip = match args.skip {
        Skip::Time(t) => t,
        Skip::Auto => t_lc.map(|t| t - ts.time[0]).with_context(|| {
            format!(
                "{name}: --skip auto: the record ({} samples) is shorter than two --window {} windows",
                all.len(),
                args.window
            )
        })?,
    };
    let t0 = ts.time[0] + skip;
    let x = from_time(ts.time.as_slice().expect("contiguous"), &all, t0, ts.dt);
    let end = ts.time[ts.len() - 1];
    if x.len() < 32 {
        bail!(
            "{name}: {} samples after --skip {}: expected at least 32 (the record ends at t = {})",
            x.len(),
            round_sig(skip, 9),
            round_sig(end, 9)
        );
    }
    Ok(Analysed {
        skip,
        t_lc,
        t0,
        x,
        end,
    })
}

/// What the spectrum of the analysed part shows.
struct Analysis {
    mean: f64,
    rms: f64,
    segment_len: usize,
    segments: usize,
    found: spectra::Peaks,
    peaks: Vec<cavity_control::spectral::Peak>,
    /// The peaks' interpolated frequencies.
    fpk: Vec<f64>,
    /// The frequency resolution.
    df: f64,
}

/// `lab`: a record without a case or a Strouhal scale (its default segment
/// is [`lab_segment`]).
fn analyse(args: &Args, sig: &Analysed, dt: f64, lab: bool, name: &str) -> Result<Analysis> {
    let (x, skip) = (&sig.x, sig.skip);
    let (mean, rms) = mean_rms(x);
    if let Some(seg) = args.segment
        && seg > x.len()
    {
        bail!(
            "{name}: --segment {seg}: only {} samples after --skip {}; expected a segment \
             no longer than the record",
            x.len(),
            round_sig(skip, 9)
        );
    }
    let opt = welch(args.segment.unwrap_or_else(|| {
        if lab {
            lab_segment(x.len())
        } else {
            default_segment(x.len())
        }
    }));
    let found = spectra::resonances(x, dt, &opt, args.peaks, args.prominence)?;
    let (peaks, fpk) = (found.peaks.clone(), found.freq.clone());
    let spec = &found.spectrum;
    let segments = welch_segments(x.len(), opt.segment_len);
    // Fewer than 3 segments is a noisy estimate; under 64 samples a segment
    // resolves so few bins that neighbouring modes merge.
    if segments < 3 || opt.segment_len < spectra::MIN_RESOLVING_SEGMENT {
        eprintln!(
            "warning: {name}: {} samples make {segments} Welch segment(s) of {} (resolution {:.4e}): \
             too short to resolve and average, so the peaks are uncertain; give a longer record \
             (or another --segment)",
            x.len(),
            opt.segment_len,
            spec.freq.get(1).copied().unwrap_or(0.0)
        );
    }
    let df = spec.freq.get(1).copied().unwrap_or(0.0);
    Ok(Analysis {
        mean,
        rms,
        segment_len: opt.segment_len,
        segments,
        found,
        peaks,
        fpk,
        df,
    })
}

/// `cavity spectrum --json`.
#[derive(serde::Serialize)]
struct SpectrumJson<'a> {
    dt: f64,
    file: &'a str,
    freq_resolution: f64,
    freq_unit: String,
    l_over_d: Option<f64>,
    mach: Option<f64>,
    mean: f64,
    peaks: Vec<PeakJson>,
    record_end: f64,
    rms: f64,
    samples: usize,
    segment_len: usize,
    segments: usize,
    skip: f64,
    strouhal_resolution: Option<f64>,
    t_limit_cycle: Option<f64>,
}

/// A spectral peak: its interpolated frequency and its bin's.
#[derive(serde::Serialize)]
struct PeakJson {
    freq: f64,
    freq_bin: f64,
    level_db: f64,
    psd: f64,
    strouhal: Option<f64>,
}

fn print_json(
    ts: &TimeSeries,
    name: &str,
    scale: Option<(f64, f64)>,
    sig: &Analysed,
    a: &Analysis,
    st: &dyn Fn(f64) -> Option<f64>,
) -> Result<()> {
    let v = crate::cli::report_json(&SpectrumJson {
        dt: ts.dt,
        file: name,
        freq_resolution: a.df,
        freq_unit: if scale.is_some() {
            "a_inf/D".to_string()
        } else {
            freq_unit(ts)
        },
        l_over_d: scale.map(|s| s.1),
        mach: scale.map(|s| s.0),
        mean: a.mean,
        peaks: a
            .peaks
            .iter()
            .zip(&a.fpk)
            .map(|(p, &f)| PeakJson {
                freq: f,
                freq_bin: p.freq,
                level_db: to_db(p.value),
                psd: p.value,
                strouhal: st(f),
            })
            .collect(),
        record_end: sig.end,
        rms: a.rms,
        samples: sig.x.len(),
        segment_len: a.segment_len,
        segments: a.segments,
        skip: sig.skip,
        strouhal_resolution: st(a.df),
        t_limit_cycle: sig.t_lc,
    })?;
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}

fn print_table(
    args: &Args,
    ts: &TimeSeries,
    name: &str,
    scale: Option<(f64, f64)>,
    sig: &Analysed,
    a: &Analysis,
    st: &dyn Fn(f64) -> Option<f64>,
) {
    let flow = match scale {
        Some((m, l)) => format!("M = {m}, L/D = {l}"),
        None if ts.meta.case.is_some() => "Rijke tube (SI: f in Hz)".into(),
        None => format!("no case: f in {}", freq_unit(ts)),
    };
    println!(
        "{name}: channel {}, {} samples after t = {}, dt = {}, {flow}",
        args.channel,
        sig.x.len(),
        round_sig(sig.t0, 9),
        round_sig(ts.dt, 9)
    );
    match sig.t_lc {
        Some(t) => {
            println!("  limit cycle (moving RMS at 90% of the last window's) from t = {t:.2}")
        }
        None => println!("  limit cycle: record shorter than two --window windows"),
    }
    let df = a.df;
    println!(
        "  mean {:.6e}, rms {:.6e}; Welch segments of {} samples (resolution {df:.4e}{})",
        a.mean,
        a.rms,
        a.segment_len,
        st(df).map_or(String::new(), |r| format!(", St {r:.4}"))
    );
    let funit = if scale.is_some() {
        "f (a/D)".to_string()
    } else {
        format!("f ({})", freq_unit(ts))
    };
    println!(
        "  {:>4} {:>10} {:>10} {:>14}",
        "peak", funit, "St = fL/U", "PSD (dB re 1)"
    );
    for (k, (p, f)) in a.peaks.iter().zip(&a.fpk).enumerate() {
        let stv = st(*f).map_or("-".to_string(), |v| format!("{v:.4}"));
        println!(
            "  {:>4} {:>10.5} {:>10} {:>14.2}",
            k + 1,
            f,
            stv,
            to_db(p.value)
        );
    }
}

/// The unit of a record's frequencies when it has no Strouhal scale: Hz
/// when its time is in seconds (or states no unit, and is taken as
/// seconds), else cycles per its time unit.
fn freq_unit(ts: &TimeSeries) -> String {
    match ts.units_of("time").as_str() {
        "s" | "not given" => "Hz".to_string(),
        u => format!("1/{u}"),
    }
}

/// Half-overlapping Welch segments of `seg` samples in `n`.
fn welch_segments(n: usize, seg: usize) -> usize {
    if n < seg || seg < 2 {
        return usize::from(n >= seg);
    }
    (n - seg) / (seg / 2) + 1
}
