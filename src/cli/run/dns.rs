//! The DNS run: the solver in the sampled-data driver
//! (`cavity::workflow::driver`) with the record, checkpoint, snapshot,
//! blow-up guard, stop-signal and progress observers.
//!
//! With `[control.actuator]` the actuator is the loop's `DiscreteActuator`,
//! the exact ZOH discretization of L(s) at the sampling interval: the body
//! force over interval k is its output a[k]. We chose it over a
//! per-solver-step RK4 actuator because then the loop the DNS runs is
//! exactly the series model "actuator then plant" that `cavity design`
//! designs on with the actuator, and the actuator's state is part of the
//! loop state a checkpoint saves. (A finer actuator would vary the force
//! inside each interval, which the sampled-data models cannot see.)

use super::Args;
use super::progress::Progress;
use anyhow::{Context, Result, anyhow, bail};
use cavity::workflow::case::CaseFile;
use cavity::workflow::driver::{Observer, Outcome, drive};
use cavity::workflow::observers::record::FLUSH_EVERY;
use cavity::workflow::observers::{
    BlowUpGuard, Checkpointer, Record, Snapshots, StopSignal, every, snapshots,
};
use cavity::workflow::probe_file::{DatasetUnits, Layout, Meaning, ProbeFile, probe_position};
use cavity_control::closed_loop::LoopState;
use cavity_control::plant::Plant;
use cavity_solver::case::Case;
use cavity_solver::case::UNITS;
use cavity_solver::checkpoint::{Checkpoint, same_physics};
use cavity_solver::solver::Solver;
use std::path::Path;

/// A restarted or initial state is checked before the first step (and
/// before any output): finite fields with positive density and pressure,
/// a finite time and held input.
fn sound(ck: &Checkpoint, solver: &Solver) -> Result<()> {
    let path = ck.path.display();
    if !(ck.time.is_finite() && ck.time >= 0.0) {
        bail!("{path}: time = {}: expected a finite time >= 0", ck.time);
    }
    if !ck.actuation.is_finite() {
        bail!(
            "{path}: actuation = {}: expected a finite number",
            ck.actuation
        );
    }
    solver
        .check()
        .map_err(|e| anyhow!("{path}: the checkpoint's state is unsound: {e}"))
}

pub fn run(args: &Args, cf: &CaseFile, case: &Case, out: &Path) -> Result<()> {
    let (case_text, origin, case_dir) = (&cf.text, &cf.origin, &cf.dir);
    let derived = case.derived()?;
    let mut solver = Solver::new(case).context("cannot set up the solver")?;
    let spp = solver.steps_per_sample() as u64;
    let dt = solver.dt();
    let q = solver.n_outputs();
    let n_samples = (derived.steps_total / spp + 1) as usize;
    // Everything that can be wrong with the input is found before any
    // output is written: the loop (controller files), the checkpoint.
    let mut lp = case
        .control
        .build_loop(Plant::sample_dt(&solver), 1, q, n_samples, case_dir)
        .map_err(|e| anyhow!("{origin}: {e}"))?;
    lp.check(&solver)
        .map_err(|e| anyhow!("{origin}: [control]: {e}"))?;
    let ckpt = match &args.restart {
        Some(p) => {
            let ck = Checkpoint::read(p)?;
            same_physics(&ck.meta.case, case_text).map_err(|e| anyhow!("{}: {e}", p.display()))?;
            let st: LoopState = serde_json::from_str(&ck.meta.loop_state)
                .with_context(|| format!("{}: the loop state does not parse", p.display()))?;
            if st.sample != ck.meta.record_len {
                bail!(
                    "{}: inconsistent checkpoint: {} samples in the loop state but record_len = {}",
                    p.display(),
                    st.sample,
                    ck.meta.record_len
                );
            }
            solver.restore(&ck)?;
            sound(&ck, &solver)?;
            lp.set_state(&st)
                .map_err(|e| anyhow!("{}: {e}", p.display()))?;
            Some(ck)
        }
        None => None,
    };
    let initial = match &args.initial {
        Some(p) => {
            let ck = Checkpoint::read(p)?;
            cavity_solver::checkpoint::same_flow(&ck.meta.case, case_text)
                .map_err(|e| anyhow!("{}: {e}", p.display()))?;
            solver.restore_initial(&ck)?;
            sound(&ck, &solver)?;
            Some((p.clone(), ck.time))
        }
        None => None,
    };
    let start = solver.step_index();
    let total = match args.steps {
        Some(0) if ckpt.is_none() => bail!("--steps 0: expected at least one step"),
        Some(n) => n,
        None => derived.steps_total.saturating_sub(start),
    };
    let end = start + total;
    let layout = Layout::of(q, &case.control);

    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let case_file = out.join("case.toml");
    if std::fs::read_to_string(&case_file).ok().as_deref() != Some(case_text.as_str()) {
        cavity_control::h5io::write_text_atomic(&case_file, case_text)
            .with_context(|| format!("cannot write {}", case_file.display()))?;
    }
    let probes_path = out.join("probes.h5");
    let ckpt_path = out.join("checkpoint.h5");
    let snap_dir = out.join("snapshots");
    let xdmf = out.join("fields.xdmf");
    let probes = match &ckpt {
        Some(ck) => {
            if !probes_path.exists() {
                // Restarting into another directory: take the record along.
                let src = ck.path.parent().map(|d| d.join("probes.h5"));
                match src.filter(|s| s.exists()) {
                    Some(s) => {
                        std::fs::copy(&s, &probes_path).with_context(|| {
                            format!("cannot copy {} to {}", s.display(), probes_path.display())
                        })?;
                    }
                    None => bail!(
                        "{}: no probe record to append to (expected {} or one beside the checkpoint)",
                        ck.path.display(),
                        probes_path.display()
                    ),
                }
            }
            ProbeFile::append(&probes_path, layout, ck.meta.record_len as usize)?
        }
        None => {
            // A fresh run: nothing of an earlier run in this directory may
            // be mistaken for this one's.
            let _ = std::fs::remove_file(&ckpt_path);
            let _ = std::fs::remove_file(&xdmf);
            snapshots::existing(&snap_dir, None)?;
            let meaning = Meaning {
                units: UNITS,
                dataset_units: DatasetUnits {
                    time: "D/a_inf",
                    y: "rho_inf a_inf^2 (pressure)",
                    u: "a_inf^2/D (the body-force amplitude a(t): the force per unit volume is \
                        rho a(t) g(x, y), with g of peak 1)",
                    position: "D",
                    position_axes: "x (streamwise, from the cavity's upstream edge), y (up, \
                                    from the cavity's lip)",
                },
                probe_position: probe_position(&solver.probe_coords()),
                case: case_text,
                probe_names: solver.probe_names().join(","),
                y: "measured probe pressures (with the loop's measurement noise, as the \
                    controller saw them)",
                u: "u = uw - uf, the control signal: the amplitude a(t) of the body force \
                    rho a(t) g(x, y) in y-momentum (through the actuator model when one is set)",
                y_clean: "probe pressures without the measurement noise",
                a: "actuator output: the body-force amplitude held over each sampling interval",
            };
            let mut attrs = meaning.attrs(layout, lp.noise());
            // The kernels' path: records of the FMA path differ from the
            // others' in the last bits (docs/performance.md).
            attrs.push(("kernels", cavity_solver::simd::kernel_isa().to_string()));
            if let Some((p, t0)) = &initial {
                attrs.push(("initial_state", p.display().to_string()));
                attrs.push(("initial_time", format!("{t0:e}")));
            }
            ProbeFile::create(
                &probes_path,
                Plant::sample_dt(&solver),
                layout,
                &meaning,
                &attrs,
            )?
        }
    };
    let snap_every = case.output.snapshot_dt.map(|s| every(s, dt));
    let mut snaps = match snap_every {
        Some(se) => Some(Snapshots::new(
            out,
            se,
            case_text.clone(),
            ckpt.is_some().then_some(start),
        )?),
        None => None,
    };
    let mut checkpointer = Checkpointer {
        path: ckpt_path.clone(),
        every: every(case.output.checkpoint_interval(case.time.t_end), dt),
        case: case_text.clone(),
    };
    let mut stop = StopSignal::register()?;
    let mut record = Record::new(probes, FLUSH_EVERY);
    let mut progress = Progress::new(total);
    let mut guard = BlowUpGuard;
    let held = vec![solver.actuation()];
    let summary = {
        let mut observers: Vec<&mut dyn Observer<Solver>> = Vec::new();
        if let Some(s) = snaps.as_mut() {
            observers.push(s);
        }
        observers.extend([
            &mut checkpointer as &mut dyn Observer<Solver>,
            &mut guard,
            &mut stop,
            &mut progress,
            &mut record,
        ]);
        drive(&mut solver, &mut lp, start, end, held, &mut observers)?
    };
    let probes = record.file();
    eprintln!(
        "run: {} steps to step {} t = {:.4} in {:.1} s ({:.1} steps/s); {} samples of {q} probes -> {}",
        summary.steps,
        solver.step_index(),
        solver.time(),
        summary.wall_s,
        summary.steps as f64 / summary.wall_s.max(1e-9),
        probes.len(),
        probes.path().display()
    );
    match summary.outcome {
        Outcome::Complete => Ok(()),
        Outcome::Interrupted(msg) => {
            // The whole command, --out included (without it a restart wrote
            // into runs/<case>), on the run's own case.toml: the effective
            // case, --set overrides and all.
            let q = |p: &Path| cavity::workflow::slurm::quote(&p.display().to_string());
            bail!(
                "{msg}: checkpoint written to {}; continue with: cavity run {} --out {} --restart {}",
                ckpt_path.display(),
                q(&out.join("case.toml")),
                q(out),
                q(&ckpt_path)
            )
        }
        Outcome::Failed(msg) => bail!(
            "the run {msg} (the record up to here is in {}; the last good checkpoint, if any, \
             is {})",
            probes.path().display(),
            ckpt_path.display()
        ),
    }
}
