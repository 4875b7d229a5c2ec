//! `cavity run CASE.toml [--out DIR] [--steps N] [--set key=value]...`:
//! run the DNS and write its probe record (the time-series HDF5 layout that
//! `cavity identify` reads), sampled at the control sampling interval.

use anyhow::{Context, Result, bail};
use cavity_control::TimeSeries;
use cavity_solver::solver::Solver;
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::Array2;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct Args {
    /// Case file (TOML).
    pub case: PathBuf,
    /// Output directory (default: runs/<case name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run exactly N solver steps, whatever the case's t_end.
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    /// Override a case key, e.g. `--set flow.mach=0.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

use super::caseload::load_case;

pub const UNITS: &str = "nondimensional: lengths by D, velocities by ambient sound speed, \
                         density by ambient density, time by D/a_inf";

/// Progress on stderr: a bar on a terminal, one log line per interval otherwise.
enum Progress {
    Bar(ProgressBar),
    Log {
        every: Duration,
        last: Instant,
        start: Instant,
        total: u64,
    },
}

impl Progress {
    fn new(total: u64) -> Progress {
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(total);
            bar.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{wide_bar}] step {pos}/{len} {per_sec} ETA {eta} {msg}",
                )
                .expect("the template is valid"),
            );
            Progress::Bar(bar)
        } else {
            let now = Instant::now();
            Progress::Log {
                every: Duration::from_secs(10),
                last: now,
                start: now,
                total,
            }
        }
    }

    fn update(&mut self, step: u64, t: f64, p: f64) {
        match self {
            Progress::Bar(bar) => {
                bar.set_position(step);
                bar.set_message(format!("t = {t:.3}  p_sensor = {p:.6}"));
            }
            Progress::Log {
                every,
                last,
                start,
                total,
            } => {
                if last.elapsed() >= *every || step == *total {
                    *last = Instant::now();
                    let el = start.elapsed().as_secs_f64();
                    let rate = step as f64 / el.max(1e-9);
                    let eta = (*total - step) as f64 / rate.max(1e-9);
                    eprintln!(
                        "run: step {step}/{total} t = {t:.4} p_sensor = {p:.6} {rate:.1} steps/s \
                         elapsed {el:.0} s ETA {eta:.0} s"
                    );
                }
            }
        }
    }

    fn finish(&self) {
        if let Progress::Bar(bar) = self {
            bar.finish();
        }
    }
}

fn out_dir(args: &Args) -> PathBuf {
    match &args.out {
        Some(d) => d.clone(),
        None => {
            let stem = args
                .case
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "case".into());
            PathBuf::from("runs").join(stem)
        }
    }
}

/// Open-loop run of the Rijke-tube model (SI units): the microphone record
/// with the loudspeaker at zero, one sample per control interval.
fn run_rijke(args: &Args, text: &str) -> Result<()> {
    use cavity_control::plant::Plant;
    use cavity_solver::rijke::{RijkeCase, RijkePlant};
    let origin = args.case.display().to_string();
    let text = if args.set.is_empty() {
        text.to_string()
    } else {
        let mut table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| anyhow::anyhow!("{origin}: {e}"))?;
        for s in &args.set {
            super::caseload::apply_set(&mut table, s)?;
        }
        format!(
            "# {origin} with --set {}\n{}",
            args.set.join(" --set "),
            toml::to_string(&table)?
        )
    };
    let case = RijkeCase::from_toml_str(&text, &origin)?;
    let mut plant = RijkePlant::new(&case)?;
    let n = args.steps.map_or(case.n_samples(), |s| s as usize);
    if n == 0 {
        bail!("--steps 0: expected at least one sample");
    }
    let out = out_dir(args);
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let mut progress = Progress::new(n as u64);
    let mut y = Array2::zeros((n, 1));
    for k in 0..n {
        y[[k, 0]] = plant.measure()[0];
        plant.advance(&[0.0])?;
        progress.update(k as u64 + 1, plant.time(), y[[k, 0]]);
    }
    progress.finish();
    let mut ts = TimeSeries::new(plant.sample_dt(), y, Array2::zeros((n, 1)))?;
    ts.attrs.insert(
        "units".into(),
        "SI: time in s, y = band-passed microphone pressure in Pa, u = loudspeaker voltage in V"
            .into(),
    );
    ts.attrs.insert("case".into(), text);
    ts.attrs.insert(
        "program".into(),
        format!("cavity {}", env!("CARGO_PKG_VERSION")),
    );
    let path = out.join("probes.h5");
    ts.write_h5(&path)?;
    eprintln!("run: {n} samples of the Rijke tube -> {}", path.display());
    Ok(())
}

pub fn run(args: Args) -> Result<()> {
    // Rijke-tube cases say `plant = "rijke"`; everything else is a DNS case.
    if let Ok(text) = std::fs::read_to_string(&args.case)
        && cavity_solver::rijke::plant_of(&text).as_deref() == Some("rijke")
    {
        return run_rijke(&args, &text);
    }
    let (case, case_text) = load_case(&args.case, &args.set)?;
    let derived = case.derived()?;
    let out = out_dir(&args);
    let mut solver = Solver::new(&case).context("cannot set up the solver")?;
    let per_sample = solver.steps_per_sample() as u64;
    let total = args.steps.unwrap_or(derived.steps_total);
    if total == 0 {
        bail!("--steps 0: expected at least one step");
    }
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let names = solver.probe_names();
    let mut rows: Vec<Vec<f64>> = Vec::new();
    let mut times: Vec<f64> = Vec::new();
    solver.set_actuation(0.0);
    // The record holds the probes at every sampling instant, the first one at
    // the start (as the Plant trait measures before it advances).
    rows.push(solver.probe_values());
    times.push(solver.time());
    let mut progress = Progress::new(total);
    let started = Instant::now();
    let mut failure = None;
    let path = out.join("probes.h5");
    // The record so far, as a complete file (atomic rewrite): a killed run
    // keeps it up to the last flush, marked by its status attribute.
    let record = |rows: &[Vec<f64>], times: &[f64], status: Option<String>| -> Result<TimeSeries> {
        let n = rows.len();
        let y = Array2::from_shape_fn((n, names.len()), |(i, j)| rows[i][j]);
        let mut ts = TimeSeries::new(case.time.sample_dt, y, Array2::zeros((n, 1)))?;
        ts.time = ndarray::Array1::from(times.to_vec());
        ts.attrs.insert("units".into(), UNITS.into());
        ts.attrs.insert("case".into(), case_text.clone());
        ts.attrs.insert(
            "program".into(),
            format!("cavity {}", env!("CARGO_PKG_VERSION")),
        );
        ts.attrs.insert("probe_names".into(), names.join(","));
        ts.attrs.insert(
            "u_meaning".into(),
            "actuator amplitude a(t) of the body force rho a(t) g(x, y) in y-momentum".into(),
        );
        if let Some(st) = status {
            ts.attrs.insert("status".into(), st);
        }
        Ok(ts)
    };
    const FLUSH_EVERY: Duration = Duration::from_secs(60);
    let mut last_flush = Instant::now();
    for k in 1..=total {
        if let Err(e) = solver.step() {
            failure = Some(e);
            break;
        }
        if k % per_sample == 0 {
            let p = solver.probe_values();
            progress.update(k, solver.time(), p[0]);
            rows.push(p);
            times.push(solver.time());
            if last_flush.elapsed() >= FLUSH_EVERY {
                let st = format!("partial: running, flushed at step {k} of {total}");
                record(&rows, &times, Some(st))?.write_h5(&path)?;
                last_flush = Instant::now();
            }
        }
    }
    progress.finish();
    let wall = started.elapsed().as_secs_f64();
    let steps_done = solver.step_index();
    let (n, q) = (rows.len(), names.len());
    let status = failure
        .as_ref()
        .map(|e| format!("stopped at step {steps_done}: {e}"));
    let ts = record(&rows, &times, status)?;
    ts.write_h5(&path)?;
    let per_time = wall / (solver.time() - ts.time[0]).max(1e-300);
    eprintln!(
        "run: {steps_done} steps to t = {:.4} in {wall:.1} s ({:.1} steps/s, {per_time:.2} s per unit time); \
         {n} samples of {q} probes -> {}",
        solver.time(),
        steps_done as f64 / wall.max(1e-9),
        path.display()
    );
    if let Some(e) = failure {
        bail!(
            "the run stopped: {e} (the record up to the failure is in {})",
            path.display()
        );
    }
    Ok(())
}
