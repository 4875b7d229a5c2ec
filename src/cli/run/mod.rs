//! `cavity run CASE.toml [--out DIR] [--restart CKPT] [--steps N] [--set key=value]...`:
//! run the DNS with its control loop (see `dns`) and write its probe record
//! (the time-series HDF5 layout that `cavity identify` reads, see `probes`),
//! checkpoints and snapshots; or run the Rijke-tube model for a case with
//! `plant = "rijke"`.

use anyhow::{Context, Result, anyhow, bail};
use cavity::workflow::case::{CaseFile, CaseKind, load};
use cavity::workflow::driver::{Outcome, drive};
use cavity::workflow::observers::record::FLUSH_EVERY;
use cavity::workflow::observers::{Record, StopSignal};
use cavity::workflow::probe_file::{DatasetUnits, Layout, Meaning, ProbeFile, probe_position};
use cavity_control::plant::Plant;
use cavity_solver::rijke::{RijkeCase, RijkePlant};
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

mod progress;

use progress::Progress;

fn out_dir(args: &Args) -> PathBuf {
    match &args.out {
        Some(d) => d.clone(),
        None => PathBuf::from("runs").join(crate::cli::stem(&args.case, "case")),
    }
}

/// The Rijke-tube model (SI units) in the sampled-data driver with its
/// `[control]` loop: one sample per step (the tube integrates its own
/// substeps), the record, stop signals and progress; no checkpoints (a run
/// takes seconds).
fn run_rijke(args: &Args, cf: &CaseFile, case: &RijkeCase) -> Result<()> {
    if args.restart.is_some() || args.initial.is_some() {
        bail!("--restart/--initial: the Rijke-tube model runs in seconds and has no checkpoints");
    }
    let mut plant = RijkePlant::new(case)
        .map_err(|e| anyhow::anyhow!("{}: the tube model cannot be built: {e}", cf.origin))?;
    let end = args.steps.unwrap_or(case.n_samples() as u64);
    if end == 0 {
        bail!("--steps 0: expected at least one sample");
    }
    let origin = &cf.origin;
    let dt = plant.sample_dt();
    let mut lp = case
        .control
        .build_loop(dt, 1, 1, end as usize + 1, &cf.dir)
        .map_err(|e| anyhow!("{origin}: {e}"))?;
    lp.check(&plant)
        .map_err(|e| anyhow!("{origin}: [control]: {e}"))?;
    let out = out_dir(args);
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let _lock = cavity::workflow::out_lock::OutLock::acquire(&out)?;
    let layout = Layout::of(1, &case.control);
    let meaning = Meaning {
        units: "SI: time in s, y = band-passed microphone pressure in Pa, u = loudspeaker voltage in V",
        dataset_units: DatasetUnits {
            time: "s",
            y: "Pa",
            u: "V",
            position: "mm",
            position_axes: "height above the tube's lower end",
        },
        probe_position: probe_position(&[[case.mic_mm]]),
        case: &cf.text,
        probe_names: "microphone".into(),
        y: "measured microphone pressure: band-passed, with the tube's sensor noise and the \
            loop's measurement noise, as the controller saw it",
        u: "u = uw - uf, the loudspeaker voltage (through the actuator model when one is set; \
            the tube clips it at saturation_v)",
        y_clean: "microphone pressure without the loop's measurement noise",
        a: "actuator output: the voltage held over each sampling interval",
    };
    let meta = meaning.meta(layout, lp.noise());
    let path = out.join("probes.h5");
    let probes = ProbeFile::create(&path, dt, layout, &meaning, &meta)?;
    let mut record = Record::new(probes, FLUSH_EVERY);
    let mut stop = StopSignal::register(Some(path.clone()))?;
    let mut progress = Progress::new(end);
    let summary = drive(
        &mut plant,
        &mut lp,
        0,
        end,
        vec![0.0],
        &mut [&mut stop, &mut progress, &mut record],
    )?;
    eprintln!(
        "run: {} samples of the Rijke tube -> {}",
        record.file().len(),
        path.display()
    );
    match summary.outcome {
        Outcome::Complete => Ok(()),
        Outcome::Interrupted(msg) | Outcome::Failed(msg) => {
            bail!(
                "the run {msg} (the record up to here is in {})",
                path.display()
            )
        }
    }
}

pub fn run(args: Args) -> Result<()> {
    let cf = load(&args.case, &args.set)?;
    match &cf.case {
        CaseKind::Rijke(case) => run_rijke(&args, &cf, case),
        CaseKind::Cavity(case) => dns::run(&args, &cf, case, &out_dir(&args)),
    }
}
