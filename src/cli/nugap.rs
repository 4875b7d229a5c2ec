//! `cavity nugap A.h5 B.h5 [--actuator WN,ZETA,K] [--png F] [--csv F]
//! [--json]`: Vinnicombe's nu-gap between two identified models (the same
//! inputs, outputs and dt), whether the winding condition holds, the
//! unstable poles of each, and the chordal distance against frequency,
//! whose supremum is the gap when the condition holds.

use anyhow::{Context, Result};
use cavity_control::StateSpace;
use cavity_control::model_io::ModelFile;
use cavity_control::nugap;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// First model (HDF5, written by `cavity identify`).
    pub a: PathBuf,
    /// Second model.
    pub b: PathBuf,
    /// Put the actuator L(s) (WN,ZETA,K) in front of both models, as a
    /// design does.
    #[arg(long)]
    pub actuator: Option<String>,
    /// The chordal distance against frequency, as a PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// The same curve as CSV (freq, kappa).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Points of the curve, uniform from 0 to Nyquist.
    #[arg(long, default_value_t = 2000)]
    pub points: usize,
    #[command(flatten)]
    pub memory: crate::cli::MemoryArg,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let (p1, p2) = read_models(&args)?;
    let g = nugap::nu_gap(&p1, &p2)?;
    let nyq = 0.5 / p1.dt;
    let f: Vec<f64> = (0..args.points)
        .map(|i| nyq * i as f64 / (args.points - 1) as f64)
        .collect();
    let k = nugap::chordal_distance(&p1, &p2, &f)?;
    let wrote = write_curve(&args, &g, p1.dt, &f, &k)?;
    if args.json {
        print_json(&args, &g, &wrote)?;
    } else {
        print_table(&args, &g, &wrote);
    }
    Ok(())
}

/// The two models, behind the actuator if one is given, once the options
/// and the memory budget are checked.
fn read_models(args: &Args) -> Result<(StateSpace, StateSpace)> {
    let actuator = args
        .actuator
        .as_deref()
        .map(super::design::parse_actuator)
        .transpose()?;
    if args.points < 2 {
        anyhow::bail!("--points {}: expected at least 2", args.points);
    }
    let read = |p: &PathBuf| -> Result<StateSpace> {
        let m = ModelFile::read(p).with_context(|| format!("cannot read {}", p.display()))?;
        Ok(match actuator {
            Some(a) => StateSpace::actuator(a.wn, a.zeta, a.k, m.sys.dt)?.series(&m.sys)?,
            None => m.sys,
        })
    };
    let (p1, p2) = (read(&args.a)?, read(&args.b)?);
    let io = (p1.n_outputs(), p1.n_inputs());
    let n = p1.n_states() + p2.n_states();
    cavity::workflow::budget::check_frequency("nu-gap", n, io, args.points, &args.memory.budget())?;
    Ok((p1, p2))
}

/// The chordal distance `k` at frequencies `f` as CSV and PNG where asked;
/// returns the paths written.
fn write_curve(
    args: &Args,
    g: &nugap::NuGap,
    dt: f64,
    f: &[f64],
    k: &[f64],
) -> Result<Vec<String>> {
    let mut wrote = Vec::new();
    if let Some(path) = &args.csv {
        let mut s = format!(
            "# chordal distance kappa between {} and {}; freq in cycles per time unit of dt = {}\nfreq,kappa\n",
            args.a.display(),
            args.b.display(),
            dt
        );
        for (f, k) in f.iter().zip(k) {
            s.push_str(&format!("{f:.9e},{k:.9e}\n"));
        }
        cavity_control::h5io::write_text_atomic(path, &s)?;
        wrote.push(path.display().to_string());
    }
    if let Some(path) = &args.png {
        cavity::plot::lines(
            path,
            &format!(
                "chordal distance: nu-gap {:.3} (winding condition {})",
                g.value,
                g.winding()
            ),
            "frequency (cycles per time unit of dt)",
            "kappa",
            false,
            false,
            &[cavity::plot::Curve::new("kappa", f.to_vec(), k.to_vec())],
        )?;
        wrote.push(path.display().to_string());
    }
    Ok(wrote)
}

/// `cavity nugap --json`.
#[derive(serde::Serialize)]
struct NuGapJson<'a> {
    a: String,
    at_freq: f64,
    b: String,
    max_chordal: f64,
    nu_gap: f64,
    /// Of A and of B.
    poles_on_circle: [usize; 2],
    unstable_poles: [usize; 2],
    winding_condition: bool,
    winding_number: i64,
    wrote: &'a [String],
}

fn print_json(args: &Args, g: &nugap::NuGap, wrote: &[String]) -> Result<()> {
    let v = crate::cli::report_json(&NuGapJson {
        a: args.a.display().to_string(),
        at_freq: g.at_hz,
        b: args.b.display().to_string(),
        max_chordal: g.max_chordal,
        nu_gap: g.value,
        poles_on_circle: [g.circle_poles_p1, g.circle_poles_p2],
        unstable_poles: [g.unstable_poles_p1, g.unstable_poles_p2],
        winding_condition: g.winding_condition,
        winding_number: g.winding_number,
        wrote,
    })?;
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}

fn print_table(args: &Args, g: &nugap::NuGap, wrote: &[String]) {
    println!(
        "nu-gap {:.6}: winding condition {} (winding number {}); largest chordal distance \
         {:.6} at f = {:.4e} (cycles per time unit of dt)",
        g.value,
        g.winding(),
        g.winding_number,
        g.max_chordal,
        g.at_hz
    );
    println!(
        "unstable poles: {} in {}, {} in {}",
        g.unstable_poles_p1,
        args.a.display(),
        g.unstable_poles_p2,
        args.b.display()
    );
    for w in wrote {
        println!("wrote {w}");
    }
}
