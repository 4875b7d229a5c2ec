//! The DNS run: the sampled-data loop around the solver, with checkpoints,
//! restart, snapshots, the probe record and clean stops.
//!
//! At each sampling instant (every `steps_per_sample` solver steps) the
//! sensor is read, the loop computes u = uw - uf (with noise on the
//! measurement), and the plant input is held over the next interval
//! (zero-order hold). With `[control.actuator]` the actuator is the loop's
//! `DiscreteActuator`, the exact ZOH discretization of L(s) at the sampling
//! interval: the body force over interval k is its output a[k]. We chose it
//! over a per-solver-step RK4 actuator because then the loop the DNS runs is
//! exactly the series model "actuator then plant" that `cavity design`
//! designs on with the actuator, and the actuator's state is part of the
//! loop state a checkpoint saves. (A finer actuator would vary the force
//! inside each interval, which the sampled-data models cannot see.)
//!
//! Order at a step boundary s: sample (if s is a sampling instant not yet
//! sampled), snapshot, checkpoint, stop checks, then the step. A checkpoint
//! at s holds the loop state after the sample at s, so a restart from it
//! does not sample s again and continues bit for bit.

use super::Args;
use super::probes::{Layout, ProbeFile};
use super::progress::Progress;
use anyhow::{Context, Result, anyhow, bail};
use cavity::workflow::case::load_case;
use cavity_control::closed_loop::LoopState;
use cavity_control::plant::Plant;
use cavity_solver::case::UNITS;
use cavity_solver::checkpoint::{Checkpoint, CheckpointMeta, same_physics};
use cavity_solver::snapshot::{SnapshotEntry, read_snapshot_stamp};
use cavity_solver::solver::Solver;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Probe records are also flushed at least this often (wall clock), so a
/// long checkpoint interval does not leave the record stale.
const FLUSH_EVERY: Duration = Duration::from_secs(60);

fn program() -> String {
    format!("cavity {}", env!("CARGO_PKG_VERSION"))
}

/// Steps between two events `interval` apart (at least 1).
fn every(interval: f64, dt: f64) -> u64 {
    ((interval / dt).round() as u64).max(1)
}

/// SIGINT / SIGTERM set the flag; the run stops at the next step boundary.
/// A second signal while the flag is set ends the process at once.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(sig, 130, Arc::clone(&flag))?;
        signal_hook::flag::register(sig, Arc::clone(&flag))?;
    }
    Ok(flag)
}

/// Existing snapshots of `dir` up to `max_step` (later ones are removed:
/// they belong to a run past the checkpoint and will be written again).
fn existing_snapshots(dir: &Path, max_step: Option<u64>) -> Result<Vec<SnapshotEntry>> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok(out);
    };
    for e in rd {
        let p = e?.path();
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !(name.starts_with("snap_") && name.ends_with(".h5")) {
            continue;
        }
        let keep = match max_step {
            Some(m) => {
                let (step, time) = read_snapshot_stamp(&p)?;
                (step <= m).then_some((step, time))
            }
            None => None,
        };
        match keep {
            Some((step, time)) => out.push(SnapshotEntry {
                step,
                time,
                file: format!("snapshots/{name}"),
            }),
            None => std::fs::remove_file(&p)
                .with_context(|| format!("cannot remove the stale snapshot {}", p.display()))?,
        }
    }
    out.sort_by_key(|e| e.step);
    Ok(out)
}

pub fn run(args: &Args, out: &Path) -> Result<()> {
    let (case, case_text) = load_case(&args.case, &args.set)?;
    let origin = args.case.display().to_string();
    let derived = case.derived()?;
    let mut solver = Solver::new(&case).context("cannot set up the solver")?;
    let spp = solver.steps_per_sample() as u64;
    let dt = solver.dt();
    let q = solver.n_outputs();
    let case_dir = args
        .case
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    let n_samples = (derived.steps_total / spp + 1) as usize;
    // Everything that can be wrong with the input is found before any
    // output is written: the loop (controller files), the checkpoint.
    let mut lp = case
        .control
        .build_loop(Plant::sample_dt(&solver), 1, q, n_samples, &case_dir)
        .map_err(|e| anyhow!("{origin}: {e}"))?;
    lp.check(&solver)
        .map_err(|e| anyhow!("{origin}: [control]: {e}"))?;
    let ckpt = match &args.restart {
        Some(p) => {
            let ck = Checkpoint::read(p)?;
            same_physics(&ck.meta.case, &case_text).map_err(|e| anyhow!("{}: {e}", p.display()))?;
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
            lp.set_state(&st)
                .map_err(|e| anyhow!("{}: {e}", p.display()))?;
            Some(ck)
        }
        None => None,
    };
    let initial = match &args.initial {
        Some(p) => {
            let ck = Checkpoint::read(p)?;
            cavity_solver::checkpoint::same_flow(&ck.meta.case, &case_text)
                .map_err(|e| anyhow!("{}: {e}", p.display()))?;
            solver.restore_initial(&ck)?;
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
    let layout = Layout {
        q,
        closed_loop: !case.control.is_empty(),
        noisy: case.control.noise.is_some_and(|n| n.variance > 0.0),
        actuator: case.control.actuator.is_some(),
    };

    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let case_file = out.join("case.toml");
    if std::fs::read_to_string(&case_file).ok().as_deref() != Some(case_text.as_str()) {
        let tmp = cavity_control::timeseries::tmp_path(&case_file);
        std::fs::write(&tmp, &case_text)
            .and_then(|_| std::fs::rename(&tmp, &case_file))
            .with_context(|| format!("cannot write {}", case_file.display()))?;
    }
    let probes_path = out.join("probes.h5");
    let ckpt_path = out.join("checkpoint.h5");
    let snap_dir = out.join("snapshots");
    let xdmf = out.join("fields.xdmf");
    let mut probes = match &ckpt {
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
            existing_snapshots(&snap_dir, None)?;
            let noise = lp.noise();
            let mut attrs = vec![
                ("units", UNITS.to_string()),
                ("case", case_text.clone()),
                ("program", program()),
                ("probe_names", solver.probe_names().join(",")),
                (
                    "y",
                    "measured probe pressures (with the loop's measurement noise, as the \
                     controller saw them)"
                        .into(),
                ),
                (
                    "u_meaning",
                    "u = uw - uf, the control signal: the amplitude a(t) of the body force \
                     rho a(t) g(x, y) in y-momentum (through the actuator model when one is set)"
                        .into(),
                ),
                (
                    "measurement_noise_variance",
                    format!("{:e}", noise.variance),
                ),
                ("measurement_noise_seed", noise.seed.to_string()),
            ];
            if let Some((p, t0)) = &initial {
                attrs.push(("initial_state", p.display().to_string()));
                attrs.push(("initial_time", format!("{t0:e}")));
            }
            if layout.noisy {
                attrs.push((
                    "y_clean",
                    "probe pressures without the measurement noise".into(),
                ));
            }
            if layout.actuator {
                attrs.push((
                    "a",
                    "actuator output: the body-force amplitude held over each sampling interval"
                        .into(),
                ));
            }
            ProbeFile::create(&probes_path, Plant::sample_dt(&solver), layout, &attrs)?
        }
    };
    let snap_every = case.output.snapshot_dt.map(|s| every(s, dt));
    let mut snaps = if ckpt.is_some() && snap_every.is_some() {
        existing_snapshots(&snap_dir, Some(start))?
    } else {
        Vec::new()
    };
    if snap_every.is_some() {
        std::fs::create_dir_all(&snap_dir)
            .with_context(|| format!("cannot create {}", snap_dir.display()))?;
    }
    let ckpt_every = every(case.output.checkpoint_interval(case.time.t_end), dt);
    let stop = stop_flag()?;

    let mut progress = Progress::new(total);
    let started = Instant::now();
    let mut last_flush = Instant::now();
    let mut p_sensor = solver.probe_values()[0];
    let checkpoint = |solver: &Solver,
                      probes: &mut ProbeFile,
                      lp: &cavity_control::closed_loop::Loop,
                      status: &str|
     -> Result<()> {
        probes.flush(status)?;
        let meta = CheckpointMeta {
            case: case_text.clone(),
            program: program(),
            loop_state: serde_json::to_string(&lp.state())?,
            record_len: probes.len() as u64,
        };
        solver.write_checkpoint(&ckpt_path, &meta)?;
        Ok(())
    };
    let outcome: Result<(), String> = loop {
        let s = solver.step_index();
        if s % spp == 0 && lp.sample_index() == s / spp {
            let y = solver.probe_values();
            let smp = lp.compute(solver.time(), y);
            p_sensor = smp.y_measured[0];
            solver.set_actuation(smp.plant_input[0]);
        }
        let resumed_here = ckpt.is_some() && s == start;
        if let Some(se) = snap_every
            && s % se == 0
            && !resumed_here
        {
            let name = format!("snap_{s}.h5");
            solver.write_snapshot(&snap_dir.join(&name), &case_text, &program())?;
            snaps.push(SnapshotEntry {
                step: s,
                time: solver.time(),
                file: format!("snapshots/{name}"),
            });
            solver.write_xdmf(&xdmf, &snaps, &program())?;
        }
        if s % ckpt_every == 0 && s != start {
            // Only a sound state is kept as the last good checkpoint.
            if let Err(e) = solver.check() {
                break Err(e.to_string());
            }
            probes.push(lp.take_record().samples);
            checkpoint(&solver, &mut probes, &lp, "running")?;
            last_flush = Instant::now();
        }
        if s == end {
            break Ok(());
        }
        if stop.load(Ordering::SeqCst) {
            break Err(format!("interrupted at step {s}"));
        }
        if let Err(e) = solver.step() {
            break Err(format!("failed: {e}"));
        }
        progress.update(
            solver.step_index() - start,
            solver.step_index(),
            solver.time(),
            p_sensor,
        );
        if last_flush.elapsed() >= FLUSH_EVERY {
            probes.push(lp.take_record().samples);
            probes.flush("running")?;
            last_flush = Instant::now();
        }
    };
    progress.finish();
    probes.push(lp.take_record().samples);
    let wall = started.elapsed().as_secs_f64();
    let done = solver.step_index() - start;
    eprintln!(
        "run: {done} steps to step {} t = {:.4} in {wall:.1} s ({:.1} steps/s); {} samples of {q} probes -> {}",
        solver.step_index(),
        solver.time(),
        done as f64 / wall.max(1e-9),
        probes.len(),
        probes.path().display()
    );
    match outcome {
        Ok(()) => {
            checkpoint(&solver, &mut probes, &lp, "complete")?;
            Ok(())
        }
        Err(msg) if msg.starts_with("interrupted") => {
            checkpoint(&solver, &mut probes, &lp, &msg)?;
            bail!(
                "{msg}: checkpoint written to {}; continue with --restart {}",
                ckpt_path.display(),
                ckpt_path.display()
            )
        }
        Err(msg) => {
            // The last good checkpoint stays as it is.
            let msg = if msg.starts_with("failed") {
                msg
            } else {
                format!("failed: {msg}")
            };
            probes.flush(&msg)?;
            bail!(
                "the run {msg} (the record up to here is in {}; the last good checkpoint, if any, \
                 is {})",
                probes.path().display(),
                ckpt_path.display()
            )
        }
    }
}
