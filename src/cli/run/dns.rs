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
use cavity::workflow::driver::{Observer, Outcome, Summary, drive};
use cavity::workflow::observers::record::FLUSH_EVERY;
use cavity::workflow::observers::{
    BlowUpGuard, Checkpointer, Record, Snapshots, StopSignal, every, snapshots,
};
use cavity::workflow::out_lock::OutLock;
use cavity::workflow::probe_file::{DatasetUnits, Layout, Meaning, ProbeFile, probe_position};
use cavity::workflow::status::RunStatus;
use cavity_control::closed_loop::{Loop, LoopState};
use cavity_control::plant::Plant;
use cavity_solver::case::Case;
use cavity_solver::case::UNITS;
use cavity_solver::checkpoint::{Checkpoint, same_physics};
use cavity_solver::solver::Solver;
use std::path::{Path, PathBuf};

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

/// A run with everything about its input checked and nothing written yet.
struct Setup {
    solver: Solver,
    lp: Loop,
    /// The checkpoint restarted from.
    ckpt: Option<Checkpoint>,
    /// `--initial`: the checkpoint whose flow the run starts from, and its time.
    initial: Option<(PathBuf, f64)>,
    start: u64,
    end: u64,
    layout: Layout,
    /// A restart's record, checked (rows and datasets), to continue.
    resumed: Option<ProbeFile>,
}

/// The checkpoint of `--restart`, checked against the case, restored into
/// the solver and the loop.
fn restore(p: &Path, case_text: &str, solver: &mut Solver, lp: &mut Loop) -> Result<Checkpoint> {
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
    sound(&ck, solver)?;
    lp.set_state(&st)
        .map_err(|e| anyhow!("{}: {e}", p.display()))?;
    Ok(ck)
}

/// The record a restart continues: DIR/probes.h5, or (restarting into
/// another directory) the one beside the checkpoint, which the first flush
/// copies along.
fn record_to_resume(ck: &Checkpoint, out: &Path, layout: Layout) -> Result<ProbeFile> {
    let dest = out.join("probes.h5");
    let src = if dest.exists() {
        dest.clone()
    } else {
        match ck.path.parent().map(|d| d.join("probes.h5")) {
            Some(s) if s.exists() => s,
            _ => bail!(
                "{}: no probe record to append to (expected {} or one beside the checkpoint)",
                ck.path.display(),
                dest.display()
            ),
        }
    };
    ProbeFile::resume(&src, &dest, layout, ck.meta.record_len as usize)
}

impl Setup {
    /// Everything that can be wrong with the input, found before any
    /// output is written: the loop (controller files), the checkpoints,
    /// the record a restart appends to, the step count.
    fn check(args: &Args, cf: &CaseFile, case: &Case, out: &Path) -> Result<Setup> {
        let (case_text, origin) = (&cf.text, &cf.origin);
        let derived = case.derived()?;
        let mut solver = Solver::new(case).context("cannot set up the solver")?;
        let spp = solver.steps_per_sample() as u64;
        let q = solver.n_outputs();
        let n_samples = (derived.steps_total / spp + 1) as usize;
        let mut lp = case
            .control
            .build_loop(Plant::sample_dt(&solver), 1, q, n_samples, &cf.dir)
            .map_err(|e| anyhow!("{origin}: {e}"))?;
        lp.check(&solver)
            .map_err(|e| anyhow!("{origin}: [control]: {e}"))?;
        let ckpt = match &args.restart {
            Some(p) => Some(restore(p, case_text, &mut solver, &mut lp)?),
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
        let layout = Layout::of(q, &case.control);
        let resumed = match &ckpt {
            Some(ck) => Some(record_to_resume(ck, out, layout)?),
            None => None,
        };
        Ok(Setup {
            solver,
            lp,
            ckpt,
            initial,
            start,
            end: start + total,
            layout,
            resumed,
        })
    }
}

/// What the record's attributes say about a DNS record.
fn meaning<'a>(solver: &Solver, case_text: &'a str) -> Meaning<'a> {
    Meaning {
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
    }
}

/// The record of a fresh run, after removing what an earlier run left in
/// `out` that could be mistaken for this one's.
fn fresh_record(setup: &Setup, case_text: &str, out: &Path) -> Result<ProbeFile> {
    let _ = std::fs::remove_file(out.join("checkpoint.h5"));
    let _ = std::fs::remove_file(out.join("fields.xdmf"));
    snapshots::existing(&out.join("snapshots"), None)?;
    let solver = &setup.solver;
    let meaning = meaning(solver, case_text);
    let mut meta = meaning.meta(setup.layout, setup.lp.noise());
    // The kernels' path: records of the FMA path differ from the
    // others' in the last bits (docs/performance.md).
    meta.extra.insert(
        "kernels".into(),
        cavity_solver::simd::kernel_isa().to_string(),
    );
    if let Some((p, t0)) = &setup.initial {
        meta.extra
            .insert("initial_state".into(), p.display().to_string());
        meta.initial_time = Some(*t0);
    }
    ProbeFile::create(
        &out.join("probes.h5"),
        Plant::sample_dt(solver),
        setup.layout,
        &meaning,
        &meta,
    )
}

/// Files an earlier process of this directory left half-made (a killed
/// run's temporary files: `.NAME.tmp-PID`); the lock says none is running.
fn remove_stale_temporaries(out: &Path) {
    let Ok(rd) = std::fs::read_dir(out) else {
        return;
    };
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') && name.contains(".tmp-") {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// The case file and the record in `out` (the lock held): the first
/// writes of the run.
fn open_outputs(setup: &mut Setup, case_text: &str, out: &Path) -> Result<ProbeFile> {
    remove_stale_temporaries(out);
    let case_file = out.join("case.toml");
    if std::fs::read_to_string(&case_file).ok().as_deref() != Some(case_text) {
        cavity_control::h5io::write_text_atomic(&case_file, case_text)
            .with_context(|| format!("cannot write {}", case_file.display()))?;
    }
    match setup.resumed.take() {
        Some(mut pf) => {
            pf.flush(&RunStatus::Running)?;
            Ok(pf)
        }
        None => fresh_record(setup, case_text, out),
    }
}

/// The run's observers over the solver, from `start` to `end`.
fn step(
    setup: &mut Setup,
    case: &Case,
    text: &str,
    out: &Path,
    rec: &mut Record,
) -> Result<Summary> {
    let dt = setup.solver.dt();
    let snap_every = case.output.snapshot_dt.map(|s| every(s, dt));
    let resume_at = setup.ckpt.is_some().then_some(setup.start);
    let mut snaps = match snap_every {
        Some(se) => Some(Snapshots::new(out, se, text.to_string(), resume_at)?),
        None => None,
    };
    let mut checkpointer = Checkpointer {
        path: out.join("checkpoint.h5"),
        every: every(case.output.checkpoint_interval(case.time.t_end), dt),
        case: text.to_string(),
    };
    let mut stop = StopSignal::register(Some(rec.file().path().to_path_buf()))?;
    let mut progress = Progress::new(setup.end - setup.start);
    let mut guard = BlowUpGuard;
    let held = vec![setup.solver.actuation()];
    let mut observers: Vec<&mut dyn Observer<Solver>> = Vec::new();
    if let Some(s) = snaps.as_mut() {
        observers.push(s);
    }
    observers.extend([
        &mut checkpointer as &mut dyn Observer<Solver>,
        &mut guard,
        &mut stop,
        &mut progress,
        rec,
    ]);
    let (start, end) = (setup.start, setup.end);
    drive(
        &mut setup.solver,
        &mut setup.lp,
        start,
        end,
        held,
        &mut observers,
    )
}

/// The run's end, said on stderr; an interrupted or failed run is an error
/// that names its checkpoint and the command that continues it.
fn report(summary: &Summary, solver: &Solver, probes: &ProbeFile, out: &Path) -> Result<()> {
    eprintln!(
        "run: {} steps to step {} t = {:.4} in {:.1} s ({:.1} steps/s); {} samples of {} probes -> {}",
        summary.steps,
        solver.step_index(),
        solver.time(),
        summary.wall_s,
        summary.steps as f64 / summary.wall_s.max(1e-9),
        probes.len(),
        solver.n_outputs(),
        probes.path().display()
    );
    let ckpt_path = out.join("checkpoint.h5");
    match &summary.outcome {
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

pub fn run(args: &Args, cf: &CaseFile, case: &Case, out: &Path) -> Result<()> {
    let mut setup = Setup::check(args, cf, case, out)?;
    let created = !out.exists();
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create the output directory {}", out.display()))?;
    let lock = OutLock::acquire(out);
    let opened = lock.and_then(|l| Ok((l, open_outputs(&mut setup, &cf.text, out)?)));
    let (_lock, probes) = match opened {
        Ok(v) => v,
        Err(e) => {
            // Nothing of a refused run stays behind.
            if created {
                let _ = std::fs::remove_dir_all(out);
            }
            return Err(e);
        }
    };
    let mut record = Record::new(probes, FLUSH_EVERY);
    let summary = step(&mut setup, case, &cf.text, out, &mut record);
    let summary = match summary {
        Ok(s) => s,
        Err(e) => {
            // An I/O error of an observer: the record says so, not `running`.
            let st = RunStatus::failed(&format!("{e:#}"));
            let _ = record.file_mut().flush(&st);
            return Err(e);
        }
    };
    report(&summary, &setup.solver, record.file(), out)
}
