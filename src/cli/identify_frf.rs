//! `cavity identify --frf FILE --dt DT --order N | --energy F`: a balanced
//! discrete model from measured frequency-response data
//! (`cavity_control::frf::fit`, McKelvey's frequency-domain subspace method
//! and ERA), written as the same model file as the time-domain route's.

use anyhow::{Context, Result, bail};
use cavity::workflow::pipelines::identify::continuous_poles;
use cavity_control::era::Order;
use cavity_control::frf::{FrfData, FrfFit, FrfOptions, fit};
use cavity_control::model_io::{ModelFile, ModelMeta};
use cavity_control::{StateSpace, frf_io, markov};
use std::path::{Path, PathBuf};

/// The FRF route's options of `cavity identify`.
#[derive(clap::Args, Clone, Debug)]
pub struct FrfArgs {
    /// Fit a frequency-response file instead of a record (no DATA then):
    /// CSV with a header `freq` (Hz), then `re,im` or `mag`|`mag_db` with
    /// `phase_deg`|`phase_rad` (channels `_<i>_<j>` for several), optional
    /// `coherence`; or HDF5 with datasets freq, re, im [coherence]. Needs
    /// --dt or --fs and --order or --energy (the fraction of the subspace
    /// singular values then). See docs/identification-frf.md.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["data", "markov", "observer_order", "skip", "outputs", "columns", "max_memory"])]
    pub frf: Option<PathBuf>,
    /// With --frf: block rows r of the subspace step [default: 2 n + 2
    /// for --order n, 30 with --energy; at most 2 M m / (m + q) - 1 for M
    /// frequencies of a q x m system].
    #[arg(long, value_name = "R", requires = "frf")]
    pub block_rows: Option<usize>,
}

impl FrfArgs {
    /// The model's sampling interval from --dt or --fs (the record options'
    /// flags, which mean the model's sampling interval (s) with --frf: the
    /// step of the controller that will run on it); refused without.
    fn dt(dt: Option<f64>, fs: Option<f64>) -> Result<f64> {
        let dt = match (dt, fs) {
            (Some(dt), _) => dt,
            (None, Some(fs)) if fs > 0.0 && fs.is_finite() => 1.0 / fs,
            (None, Some(fs)) => bail!("--fs {fs}: expected a positive sampling rate (Hz)"),
            (None, None) => bail!(
                "--frf needs the discrete model's sampling interval: give --dt DT (s) or --fs \
                 RATE (Hz), the step the controller will run at; an FRF carries none"
            ),
        };
        if !(dt > 0.0 && dt.is_finite()) {
            bail!("--dt {dt}: expected a positive sampling interval (s)");
        }
        Ok(dt)
    }
}

/// What `identify --frf` was asked for.
pub struct FrfRequest<'a> {
    pub file: &'a Path,
    pub frf: &'a FrfArgs,
    /// --dt and --fs (of [`crate::cli::ColumnsArg`]).
    pub dt: Option<f64>,
    pub fs: Option<f64>,
    pub order: Option<usize>,
    pub energy: Option<f64>,
    pub out: Option<PathBuf>,
    pub png: Option<PathBuf>,
    pub json: bool,
}

pub fn run(req: FrfRequest) -> Result<()> {
    let order = match (req.order, req.energy) {
        (Some(n), None) => Order::Fixed(n),
        (None, Some(f)) => Order::Energy(f),
        (Some(_), Some(_)) => bail!("give either --order or --energy, not both"),
        (None, None) => bail!("the model order is missing: give --order N (or --energy FRACTION)"),
    };
    let dt = FrfArgs::dt(req.dt, req.fs)?;
    let data = frf_io::read(req.file, dt)
        .with_context(|| format!("cannot read the FRF {}", req.file.display()))?;
    let opt = FrfOptions {
        order,
        block_rows: req.frf.block_rows,
    };
    let f = fit(&data, &opt).with_context(|| format!("FRF fit of {}", req.file.display()))?;
    if let Some(path) = &req.png {
        cavity::plot::bars_log(
            path,
            &format!("Hankel singular values (frf, order {})", f.sys.n_states()),
            f.hankel_singular_values.as_slice().unwrap_or(&[]),
        )?;
    }
    let out = req
        .out
        .clone()
        .unwrap_or_else(|| crate::cli::default_out(req.file, "model"));
    model_file(&f, req.file)
        .write(&out)
        .with_context(|| format!("cannot write the model {}", out.display()))?;
    let wrote = crate::cli::written(&out, req.png.as_ref());
    let report = Report::of(&data, &f, &out, wrote)?;
    if req.json {
        println!("{}", crate::cli::report_json(&report)?);
    } else {
        report.print();
    }
    Ok(())
}

/// The number of Markov parameters the model file carries: the fitted
/// model's own, as many as `frf::fit`'s balancing uses.
fn n_markov(n: usize) -> usize {
    (20 * n).max(200)
}

/// The model file of the fit: the format and attributes of `identify`'s
/// (A..D, Hankel singular values, Markov parameters, provenance), so
/// `design`, `validate`, `nugap` and `export` take it unchanged. An FRF
/// carries no operating point: no `y_mean` (a controller designed on the
/// model gets no sensor offset).
fn model_file(f: &FrfFit, source: &Path) -> ModelFile {
    let k = n_markov(f.sys.n_states());
    let mut extra = std::collections::BTreeMap::new();
    extra.insert(
        "frf_relative_error".to_string(),
        format!("{:e}", f.relative_error),
    );
    extra.insert("block_rows".to_string(), f.block_rows.to_string());
    ModelFile {
        sys: f.sys.clone(),
        hankel_singular_values: f.hankel_singular_values.clone(),
        markov: markov::of_system(&f.sys, k),
        meta: ModelMeta {
            method: Some("frf".into()),
            route: Some("frf subspace".into()),
            source: Some(source.display().to_string()),
            observer_order: None,
            n_markov: Some(k),
            hinf_bound: None,
            y_mean: None,
            outputs: Some((0..f.sys.n_outputs()).collect()),
            skip: None,
            units: Some(
                "those of the FRF's G (output per input); dt in seconds (the frequencies are in \
                 Hz)"
                .into(),
            ),
            program: Some(format!("cavity {}", env!("CARGO_PKG_VERSION"))),
            extra,
        },
    }
}

/// A continuous-time pole s = ln(z) / dt with Im z >= 0.
#[derive(serde::Serialize)]
struct ContinuousPole {
    freq_hz: f64,
    /// -Re s / |s|.
    damping: f64,
    /// Re s, per second.
    growth_rate: f64,
}

/// The report, on stdout or (`--json`) as one object.
#[derive(serde::Serialize)]
struct Report {
    method: &'static str,
    order: usize,
    dt: f64,
    frequencies: usize,
    freq_min_hz: f64,
    freq_max_hz: f64,
    weighted: bool,
    block_rows: usize,
    /// sqrt(sum w^2 |G_k - G(z_k)|^2 / sum w^2 |G_k|^2) over the data.
    relative_error: f64,
    subspace_singular_values: Vec<f64>,
    hankel_singular_values: Vec<f64>,
    /// Discrete-time, (re, im).
    poles: Vec<[f64; 2]>,
    continuous_poles: Vec<ContinuousPole>,
    out: String,
    wrote: Vec<String>,
}

impl Report {
    fn of(data: &FrfData, f: &FrfFit, out: &Path, wrote: Vec<String>) -> Result<Report> {
        let sys: &StateSpace = &f.sys;
        let poles = sys.poles().context("model poles")?;
        let continuous = continuous_poles(sys, sys.dt)?
            .into_iter()
            .map(|(freq_hz, growth_rate)| {
                let mag = growth_rate.hypot(std::f64::consts::TAU * freq_hz);
                ContinuousPole {
                    freq_hz,
                    damping: -growth_rate / mag,
                    growth_rate,
                }
            })
            .collect();
        Ok(Report {
            method: "frf",
            order: sys.n_states(),
            dt: sys.dt,
            frequencies: data.freqs_hz.len(),
            freq_min_hz: data.freqs_hz[0],
            freq_max_hz: data.freqs_hz[data.freqs_hz.len() - 1],
            weighted: data.weights.is_some(),
            block_rows: f.block_rows,
            relative_error: f.relative_error,
            subspace_singular_values: f.subspace_singular_values.clone(),
            hankel_singular_values: f.hankel_singular_values.to_vec(),
            poles: poles.iter().map(|z| [z.re, z.im]).collect(),
            continuous_poles: continuous,
            out: out.display().to_string(),
            wrote,
        })
    }

    fn print(&self) {
        let n = self.order;
        println!(
            "frf: {} frequencies, {:.6} to {:.6} Hz, dt = {:.6e}, {}, {} block rows",
            self.frequencies,
            self.freq_min_hz,
            self.freq_max_hz,
            self.dt,
            if self.weighted {
                "coherence weights"
            } else {
                "unweighted"
            },
            self.block_rows
        );
        println!(
            "order {n}, weighted relative FRF error on the data {:.3e}",
            self.relative_error
        );
        let list = |v: &[f64], k: usize| -> String {
            let s: Vec<String> = v.iter().take(k).map(|x| format!("{x:.4e}")).collect();
            s.join(" ")
        };
        println!(
            "subspace singular values: {}",
            list(&self.subspace_singular_values, n + 5)
        );
        println!(
            "Hankel singular values: {}",
            list(&self.hankel_singular_values, n)
        );
        for z in &self.poles {
            let m = z[0].hypot(z[1]);
            println!("pole {:+.6} {:+.6}i  |z| = {m:.6}", z[0], z[1]);
        }
        for p in &self.continuous_poles {
            println!(
                "continuous pole {:.4} Hz, damping {:.5}, growth rate {:+.4e} /s",
                p.freq_hz, p.damping, p.growth_rate
            );
        }
        for p in &self.wrote {
            println!("wrote {p}");
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    #[derive(clap::Parser)]
    struct Identify {
        #[command(flatten)]
        args: crate::cli::identify::Args,
    }

    /// clap checks duplicate flags only in debug builds, and the suite runs
    /// optimized: two `--dt` in `identify` (this route's and a record
    /// option's) would silently feed one of them. Fails when a flag is
    /// defined twice (checked by defining `--order` twice).
    #[test]
    fn the_flags_of_identify_are_unique() {
        let cmd = Identify::command();
        let mut longs: Vec<&str> = cmd.get_arguments().filter_map(|a| a.get_long()).collect();
        longs.sort_unstable();
        let twice: Vec<&&str> = longs
            .windows(2)
            .filter(|w| w[0] == w[1])
            .map(|w| &w[0])
            .collect();
        assert!(
            twice.is_empty(),
            "identify defines {twice:?} twice: if the record options gained --dt/--fs, the FRF \
             route reads those and FrfArgs drops its own"
        );
    }
}
