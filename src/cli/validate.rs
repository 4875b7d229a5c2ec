//! `cavity validate MODEL.h5 DATA`: the model's frequency response against
//! the spectral estimate of a record (`pipelines::spectra::tf_estimate`);
//! with `--resolution`, the Fig. 5 figures of the cavity chain
//! (`pipelines::fit`) in a band at that resolution.

use anyhow::{Context, Result, bail};
use cavity::workflow::pipelines::fit::{FitBand, estimate, figures};
use cavity::workflow::pipelines::record;
use cavity::workflow::pipelines::spectra::{tf_estimate, welch};
use cavity_control::model_io::ModelFile;
use cavity_control::sampling::round_sig;
use cavity_control::spectral::coherence_caveat;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Model HDF5 file written by `cavity identify`.
    pub model: PathBuf,
    /// Input-output record (.h5 or .csv).
    pub data: PathBuf,
    #[command(flatten)]
    pub columns: crate::cli::ColumnsArg,
    /// Bode plot of the model against the spectral estimate.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Welch segment length (samples). A coherence from fewer than 4
    /// segments is reported with a warning, never alone.
    #[arg(long, default_value_t = 1024)]
    pub segment: usize,
    /// Sensor column of `y` (0-based; a cavity record's sensor is column 0).
    #[arg(long, default_value_t = 0)]
    pub output: usize,
    /// Leave out the first T time units of the record.
    #[arg(long, value_name = "T")]
    pub skip: Option<f64>,
    /// Figures at this frequency resolution (on the axis of --scale): the
    /// Welch segment is 1 / resolution long, --segment is ignored. The
    /// cavity chain uses --resolution 0.02 --band 0.25,1.2 --scale L/(D M).
    #[arg(long)]
    pub resolution: Option<f64>,
    /// Band of the figures, on the axis of --scale.
    #[arg(long, value_delimiter = ',', value_name = "LO,HI")]
    pub band: Vec<f64>,
    /// Reported axis per unit of the record's frequency (St per a_inf/D is
    /// (L/D) / M for the cavity).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Coherence (uw-y and uw-u) from which a frequency counts as well measured.
    #[arg(long, default_value_t = 0.8)]
    pub min_coherence: f64,
    /// Samples ahead of the k-step prediction fit (NRMSE %, as `compare`).
    #[arg(long, default_value_t = 10)]
    pub horizon: usize,
    /// Lags of the residual correlation test (as `resid`).
    #[arg(long, default_value_t = 25)]
    pub lags: usize,
    #[command(flatten)]
    pub memory: crate::cli::MemoryArg,
}

pub fn run(args: Args) -> Result<()> {
    let (m, ts) = read_inputs(&args)?;
    let fig = band_figures(&args, &ts, &m.sys)?;
    if let (Some(v), false) = (&fig, args.json) {
        print_figures(v, args.min_coherence);
        if let Some(c) = v["estimate"]["coherence_caveat"].as_str() {
            eprintln!("warning: {}: --resolution: {c}", args.data.display());
        }
    }
    let td = time_domain(&m.sys, &ts, &args)?;
    let r = Response::of(&m.sys, &ts, args.segment)?;
    if let Some(p) = &args.png {
        r.bode(p)?;
    }
    if args.json {
        let report = ValidateJson {
            coherence: &r.coh,
            estimate_mag_db: &r.em,
            estimate_phase_deg: &r.ep,
            estimator: r.kind,
            figures: fig.as_ref(),
            frequencies: &r.f,
            model_mag_db: &r.mm,
            model_phase_deg: &r.mp,
            time_domain: &td,
            segments: r.segments,
            segment_samples: r.segment_samples,
            coherence_caveat: coherence_caveat(r.segments),
        };
        println!("{}", crate::cli::report_json(&report)?);
    } else {
        let good: Vec<usize> = (0..r.f.len()).filter(|&i| r.coh[i] > 0.5).collect();
        let rms = (good
            .iter()
            .map(|&i| (r.mm[i] - r.em[i]).powi(2))
            .sum::<f64>()
            / good.len().max(1) as f64)
            .sqrt();
        match coherence_caveat(r.segments) {
            None => println!(
                "{}: {} frequencies, {} with coherence > 0.5 ({} Welch segments); RMS magnitude \
                 difference there {rms:.2} dB",
                r.kind,
                r.f.len(),
                good.len(),
                r.segments
            ),
            Some(c) => {
                eprintln!("warning: {}: {c}", args.data.display());
                let all = (r.mm.iter().zip(&r.em).map(|(a, b)| (a - b).powi(2))).sum::<f64>()
                    / r.f.len().max(1) as f64;
                println!(
                    "{}: {} frequencies from {} Welch segment(s): too few for a coherence (see \
                     the warning); RMS magnitude difference over all of them {:.2} dB",
                    r.kind,
                    r.f.len(),
                    r.segments,
                    all.sqrt()
                );
            }
        }
        print_time_domain(&td, args.scale);
    }
    Ok(())
}

/// The model and the record's chosen output column, once they are known to
/// fit each other and the memory budget.
fn read_inputs(args: &Args) -> Result<(ModelFile, cavity_control::TimeSeries)> {
    let m = ModelFile::read(&args.model)
        .with_context(|| format!("cannot read the model {}", args.model.display()))?;
    let ts = args
        .columns
        .read(&args.data)
        .with_context(|| format!("cannot read the record {}", args.data.display()))?;
    if args.output >= ts.n_outputs() {
        bail!(
            "--output {}: {} has {} output column(s)",
            args.output,
            args.data.display(),
            ts.n_outputs()
        );
    }
    let first = record::first_row(args.skip, ts.dt, ts.y.nrows())?;
    let ts = record::slice(&ts, first, &[args.output]);
    let (n, seg) = (m.sys.n_states(), args.segment);
    let budget = args.memory.budget();
    cavity::workflow::budget::check_validate(ts.len(), n, seg, args.horizon, args.lags, &budget)?;
    if ts.n_inputs() != 1 || m.sys.n_inputs() != 1 || m.sys.n_outputs() != 1 {
        bail!("validate handles single-input single-output models and records only");
    }
    if (m.sys.dt - ts.dt).abs() > 1e-9 * ts.dt {
        bail!(
            "the model's dt = {} differs from the record's dt = {}",
            round_sig(m.sys.dt, 9),
            round_sig(ts.dt, 9)
        );
    }
    Ok((m, ts))
}

/// The Fig. 5 figures in `--band` at `--resolution`, when asked.
fn band_figures(
    args: &Args,
    ts: &cavity_control::TimeSeries,
    sys: &cavity_control::StateSpace,
) -> Result<Option<serde_json::Value>> {
    let Some(r) = args.resolution else {
        return Ok(None);
    };
    let [lo, hi] = args.band[..] else {
        bail!("--resolution needs --band LO,HI");
    };
    if !(r > 0.0 && lo < hi && args.scale > 0.0) {
        bail!(
            "--resolution {r} --band {lo},{hi} --scale {}: expected positive numbers and LO < HI",
            args.scale
        );
    }
    let fit = FitBand {
        lo,
        hi,
        resolution: r,
        scale: args.scale,
        min_coherence: args.min_coherence,
    };
    let fig = figures(&estimate(ts, &fit)?, &[("model".into(), sys)])?;
    Ok(Some(serde_json::to_value(fig)?))
}

fn print_figures(v: &serde_json::Value, min_coherence: f64) {
    let e = &v["estimate"];
    // Three significant digits in the text (the JSON keeps every digit).
    let r3 = |v: &serde_json::Value| {
        v.as_f64()
            .map_or("-".to_string(), |x| format!("{}", round_sig(x, 3)))
    };
    println!(
        "{} segments of {} samples, {} frequencies in {}: median coherence uw-y {}, uw-u {}, \
         {:.0}% at {} or more; model: median magnitude error {}, phase error {} deg",
        e["segments"],
        e["segment_samples"],
        e["n_frequencies"],
        e["band"],
        r3(&e["median_coherence_y"]),
        r3(&e["median_coherence_u"]),
        100.0 * e["fraction_coherent"].as_f64().unwrap_or(0.0),
        min_coherence,
        r3(&v["model"]["median_magnitude_error"]),
        r3(&v["model"]["median_phase_error_deg"]),
    );
}

/// The model's frequency response beside the record's spectral estimate
/// (magnitudes in dB, phases in degrees), zero frequency left out.
struct Response {
    kind: &'static str,
    f: Vec<f64>,
    mm: Vec<f64>,
    mp: Vec<f64>,
    em: Vec<f64>,
    ep: Vec<f64>,
    coh: Vec<f64>,
    /// Welch segments averaged, and their length.
    segments: usize,
    segment_samples: usize,
}

impl Response {
    fn of(
        sys: &cavity_control::StateSpace,
        ts: &cavity_control::TimeSeries,
        segment: usize,
    ) -> Result<Self> {
        let opt = welch(segment);
        let y = ts.y.column(0).to_vec();
        let u = ts.u.column(0).to_vec();
        let uw = ts.uw.as_ref().map(|uw| uw.column(0).to_vec());
        let (est, kind) = tf_estimate(&u, &y, uw.as_deref(), ts.dt, &opt)?;
        let f: Vec<f64> = est.freq[1..].to_vec();
        let g = sys.freqresp(&f)?;
        let db = |c: num_complex::Complex64| 20.0 * c.norm().log10();
        let deg = |c: num_complex::Complex64| c.arg().to_degrees();
        Ok(Self {
            kind,
            mm: g.iter().map(|x| db(x[[0, 0]])).collect(),
            mp: g.iter().map(|x| deg(x[[0, 0]])).collect(),
            em: est.h[1..].iter().map(|&c| db(c)).collect(),
            ep: est.h[1..].iter().map(|&c| deg(c)).collect(),
            coh: est.coherence[1..].to_vec(),
            segments: est.segments,
            segment_samples: opt.segment_len.min(y.len()),
            f,
        })
    }

    fn bode(&self, p: &std::path::Path) -> Result<()> {
        use cavity::plot::{Curve, bode};
        let f = &self.f;
        bode(
            p,
            &format!("model vs {}", self.kind),
            "frequency",
            &[
                Curve::new("model", f.clone(), self.mm.clone()),
                Curve::new("estimate", f.clone(), self.em.clone()),
            ],
            &[
                Curve::new("model", f.clone(), self.mp.clone()),
                Curve::new("estimate", f.clone(), self.ep.clone()),
            ],
        )?;
        Ok(())
    }
}

/// `cavity validate --json`.
#[derive(serde::Serialize)]
struct ValidateJson<'a> {
    coherence: &'a [f64],
    estimate_mag_db: &'a [f64],
    estimate_phase_deg: &'a [f64],
    estimator: &'static str,
    /// The Fig. 5 figures, with `--resolution`.
    figures: Option<&'a serde_json::Value>,
    frequencies: &'a [f64],
    model_mag_db: &'a [f64],
    model_phase_deg: &'a [f64],
    time_domain: &'a TimeDomain,
    /// Welch segments of the estimate, and their length.
    segments: usize,
    segment_samples: usize,
    /// Why the coherence means little (fewer than 4 segments), if it does.
    coherence_caveat: Option<String>,
}

/// The time-domain figures (fits in percent, NRMSE).
#[derive(serde::Serialize)]
struct TimeDomain {
    /// The scale of the poles' frequencies.
    freq_scale: f64,
    horizon: usize,
    horizon_fit_pct: f64,
    noise_ratio: f64,
    one_step_fit_pct: f64,
    poles: Vec<PoleJson>,
    /// None: the model is unstable.
    simulation_fit_pct: Option<f64>,
    whiteness: WhitenessJson,
}

/// The residuals' correlation tests.
#[derive(serde::Serialize)]
struct WhitenessJson {
    auto_outside: usize,
    autocorrelation: Vec<f64>,
    bound_99: f64,
    cross_correlation: Vec<f64>,
    cross_outside: usize,
    cross_q: f64,
    cross_q_limit_99: f64,
    lags: usize,
    ljung_box_q: f64,
    ljung_box_q_limit_99: f64,
    white: bool,
    white_and_uncorrelated_with_u: bool,
}

/// A pole of the pair table: z as (re, im).
#[derive(serde::Serialize)]
struct PoleJson {
    damping: f64,
    freq: f64,
    growth_rate: f64,
    magnitude: f64,
    z: [f64; 2],
}

/// The time-domain figures of `validation`: NRMSE fits of the model's
/// Kalman predictor (one step, `--horizon` steps, and the simulation when
/// the model is stable), the residual correlation test and the pole table.
fn time_domain(
    sys: &cavity_control::StateSpace,
    ts: &cavity_control::TimeSeries,
    args: &Args,
) -> Result<TimeDomain> {
    use cavity_control::validation::{pole_table, predictive_fit, whiteness};
    let u = ts.u.column(0).to_vec();
    let y = ts.y.column(0).to_vec();
    // The model was fitted to fluctuations about the record's mean.
    let um = u.iter().sum::<f64>() / u.len() as f64;
    let ym = y.iter().sum::<f64>() / y.len() as f64;
    let u: Vec<f64> = u.iter().map(|v| v - um).collect();
    let y: Vec<f64> = y.iter().map(|v| v - ym).collect();
    let f = predictive_fit(sys, &u, &y, args.horizon).context("time-domain fit")?;
    let w = whiteness(&f.residuals, &u[u.len() - f.residuals.len()..], args.lags)?;
    let poles = pole_table(sys)?
        .iter()
        .map(|p| PoleJson {
            damping: p.damping,
            freq: p.freq * args.scale,
            growth_rate: p.growth_rate,
            magnitude: p.magnitude,
            z: [p.z.re, p.z.im],
        })
        .collect();
    let (white, passes) = (w.auto_white(), w.passes());
    Ok(TimeDomain {
        freq_scale: args.scale,
        horizon: f.horizon_fit.0,
        horizon_fit_pct: f.horizon_fit.1,
        noise_ratio: f.ratio,
        one_step_fit_pct: f.one_step_fit,
        poles,
        simulation_fit_pct: f.simulation_fit,
        whiteness: WhitenessJson {
            auto_outside: w.auto_outside,
            autocorrelation: w.autocorrelation,
            bound_99: w.bound,
            cross_correlation: w.cross_correlation,
            cross_outside: w.cross_outside,
            cross_q: w.cross_q,
            cross_q_limit_99: w.cross_q_limit,
            lags: w.lags,
            ljung_box_q: w.auto_q,
            ljung_box_q_limit_99: w.auto_q_limit,
            white,
            white_and_uncorrelated_with_u: passes,
        },
    })
}

fn print_time_domain(td: &TimeDomain, scale: f64) {
    // As the JSON has them: a non-finite figure is null there, "-" here.
    let pct = |x: f64| match x.is_finite() {
        true => format!("{x:.1}%"),
        false => "-".into(),
    };
    let num = |x: f64| if x.is_finite() { x } else { f64::NAN };
    println!(
        "time-domain fit (NRMSE, Kalman predictor of noise ratio {:.3e}): one step {}, {} steps \
         ahead {}, simulation {}",
        num(td.noise_ratio),
        pct(td.one_step_fit_pct),
        td.horizon,
        pct(td.horizon_fit_pct),
        match td.simulation_fit_pct.filter(|x| x.is_finite()) {
            None => "- (the model is unstable)".to_string(),
            Some(x) => pct(x),
        }
    );
    let w = &td.whiteness;
    println!(
        "residuals: Ljung-Box Q = {:.1} (99% limit {:.1}, {}), {} of {} lags outside +-{:.4}; \
         cross-correlation with u: {:.1} (limit {:.1}), {} lags outside",
        num(w.ljung_box_q),
        num(w.ljung_box_q_limit_99),
        if w.white { "white" } else { "not white" },
        w.auto_outside,
        w.lags,
        num(w.bound_99),
        num(w.cross_q),
        num(w.cross_q_limit_99),
        w.cross_outside,
    );
    let axis = if scale == 1.0 { "freq" } else { "freq x scale" };
    println!("poles (one per pair): |z|, {axis}, damping ratio, growth rate per time unit");
    for p in &td.poles {
        println!(
            "  {:.6}  {:.4}  {:+.4}  {:+.4e}",
            num(p.magnitude),
            num(p.freq),
            num(p.damping),
            num(p.growth_rate)
        );
    }
}
