//! `cavity run CASE.toml [--out DIR] [--restart CKPT] [--steps N] [--set key=value]...`:
//! run the DNS with its control loop (see `dns`) and write its probe record
//! (the time-series HDF5 layout that `cavity identify` reads, see `probes`),
//! checkpoints and snapshots; or run the Rijke-tube model for a case with
//! `plant = "rijke"`.

use anyhow::{Context, Result, bail};
use cavity_control::TimeSeries;
use ndarray::Array2;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Case file (TOML).
    pub case: PathBuf,
    /// Output directory (default: runs/<case name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue from a checkpoint (DIR/checkpoint.h5 of an earlier run of
    /// the same case), bit for bit, appending to DIR/probes.h5.
    #[arg(long, value_name = "CKPT")]
    pub restart: Option<PathBuf>,
    /// Start a new run (t = 0, a fresh loop and record) from the flow of a
    /// checkpoint of a case with the same flow, geometry, grid and sponges:
    /// e.g. a controller switched on at the limit cycle of an open-loop run.
    #[arg(long, value_name = "CKPT", conflicts_with = "restart")]
    pub initial: Option<PathBuf>,
    /// Run exactly N solver steps from the start or the restart point,
    /// whatever the case's t_end.
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    /// Override a case key, e.g. `--set flow.mach=0.5` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

mod dns;
mod probes;
mod progress;

use progress::Progress;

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
            cavity::workflow::case::apply_set(&mut table, s)?;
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
        progress.update(k as u64 + 1, k as u64 + 1, plant.time(), y[[k, 0]]);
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
        if args.restart.is_some() || args.initial.is_some() {
            bail!(
                "--restart/--initial: the Rijke-tube model runs in seconds and has no checkpoints"
            );
        }
        return run_rijke(&args, &text);
    }
    dns::run(&args, &out_dir(&args))
}
