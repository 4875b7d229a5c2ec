//! `cavity sweep CASE.toml --mach 0.4,0.5 | --key K --values V1,V2 ...`:
//! one `cavity run` per value, each in DIR/<key>=<value>/, J at a time, as
//! child processes of this executable; resumable; summary in DIR/summary.*.

mod plan;
mod slurm;
mod summary;

use crate::cli::spectrum::{Skip, parse_skip};
use anyhow::{Context, Result, bail};
use cavity::workflow::out_lock::{OutLock, command_line};
use cavity::workflow::pool::{self, Jobs, child_threads, record_status};
use cavity::workflow::signals;
use cavity::workflow::status::RunStatus;
use indicatif::{ProgressBar, ProgressStyle};
use plan::{Plan, Point};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::time::Duration;
use summary::Row;

#[derive(clap::Args)]
pub struct Args {
    /// Base case file (TOML).
    pub case: PathBuf,
    /// Mach numbers to sweep, e.g. 0.4,0.5,0.6 (shorthand for --key flow.mach --values ...).
    #[arg(long, value_name = "LIST", conflicts_with_all = ["key", "values"], required_unless_present = "key")]
    pub mach: Option<String>,
    /// Case key to sweep, e.g. geometry.l_over_d (with --values).
    #[arg(long, requires = "values")]
    pub key: Option<String>,
    /// Values of --key, comma-separated numbers, e.g. 1.5,2,2.5.
    #[arg(long, value_name = "LIST", requires = "key")]
    pub values: Option<String>,
    /// Points run at the same time (DNS children get RAYON_NUM_THREADS = cores / J).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Sweep directory (default: runs/<case name>-<key>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Solver steps per point (DNS: written into each point's case as
    /// time.t_end = N dt, so a restart runs to the same end).
    #[arg(long, value_name = "N")]
    pub steps: Option<u64>,
    /// Override a case key in every point, e.g. `--set grid.nx_cavity=48` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Transient discarded before the spectrum: a time (D/a_inf) or `auto`
    /// (the limit-cycle time as in `cavity spectrum --skip auto`; the first
    /// half of a record shorter than two --window windows).
    #[arg(long, default_value = "auto", value_parser = parse_skip)]
    pub skip: Skip,
    /// Moving-RMS window (D/a_inf) for --skip auto.
    #[arg(long, default_value_t = 20.0)]
    pub window: f64,
    /// Write a Slurm job-array script (DIR/sweep.sbatch, DIR/commands.txt,
    /// DIR/summarize.sh) and the points' case files instead of running.
    #[arg(long, value_name = "DIR")]
    pub emit_slurm: Option<PathBuf>,
    #[command(flatten)]
    pub slurm: crate::cli::SlurmArgs,
    /// Only (re)write the summary from the points' records; run nothing.
    #[arg(long)]
    pub summarize_only: bool,
}

/// What a point directory holds.
#[derive(Debug, Clone, PartialEq)]
enum State {
    Complete,
    /// A checkpoint to restart from.
    Restart(PathBuf),
    /// Nothing usable: run from the start (with the record's status, if any).
    Fresh(Option<RunStatus>),
}

fn state(p: &Point) -> State {
    let st = record_status(&p.dir);
    if st.as_ref().is_some_and(RunStatus::is_complete) {
        return State::Complete;
    }
    let ckpt = p.dir.join("checkpoint.h5");
    if ckpt.exists() {
        return State::Restart(ckpt);
    }
    State::Fresh(st)
}

/// Progress of finished points: a bar on a terminal, log lines otherwise.
struct Progress {
    bar: Option<ProgressBar>,
    done: usize,
    total: usize,
}

impl Progress {
    fn new(total: usize) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::new(total as u64);
            b.set_style(
                ProgressStyle::with_template(
                    "{elapsed_precise} [{wide_bar}] {pos}/{len} points ETA {eta} {msg}",
                )
                .expect("the template is valid"),
            );
            b
        });
        Progress {
            bar,
            done: 0,
            total,
        }
    }

    fn line(&self, msg: &str) {
        match &self.bar {
            Some(b) => b.println(msg),
            None => eprintln!("{msg}"),
        }
    }

    fn finished(&mut self, msg: &str) {
        self.done += 1;
        match &self.bar {
            Some(b) => {
                b.inc(1);
                b.println(format!("sweep: {msg}"));
            }
            None => eprintln!("sweep: [{}/{}] {msg}", self.done, self.total),
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

fn default_out(args: &Args, key: &str) -> PathBuf {
    if let Some(d) = &args.emit_slurm {
        return d.clone();
    }
    PathBuf::from("runs").join(format!("{}-{key}", crate::cli::stem(&args.case, "case")))
}

/// An absolute form of a path that may not exist yet.
fn absolute(p: &Path) -> Result<PathBuf> {
    std::path::absolute(p).with_context(|| format!("cannot resolve {}", p.display()))
}

fn spawn(
    exe: &Path,
    plan: &Plan,
    p: &Point,
    st: &State,
    steps: Option<u64>,
    threads: Option<&str>,
) -> Result<Child> {
    let mut cmd = pool::command(exe);
    cmd.arg("run")
        .arg(p.dir.join("case.toml"))
        .arg("--out")
        .arg(&p.dir);
    if let State::Restart(ck) = st {
        cmd.arg("--restart").arg(ck);
    }
    if let (true, Some(n)) = (plan.rijke, steps) {
        cmd.arg("--steps").arg(n.to_string());
    }
    pool::spawn_logged(cmd, &p.dir.join("log.txt"), "cavity sweep", threads, || {})
}

/// The row of a point from what its directory holds now.
fn row(p: &Point, plan: &Plan, args: &Args, action: &str, wall: Option<f64>) -> Row {
    let st = record_status(&p.dir);
    let status = match &st {
        Some(s) if s.is_complete() => "complete".to_string(),
        Some(s) => format!("incomplete: {s}"),
        None => "pending".to_string(),
    };
    let (analysis, analysis_error) = if status == "complete" {
        match summary::analyze(&p.dir.join("probes.h5"), args.skip, args.window) {
            Ok(a) => (Some(a), None),
            Err(e) => (None, Some(format!("{e:#}"))),
        }
    } else {
        (None, None)
    };
    Row {
        label: p.label.clone(),
        value: p.value,
        dir: p
            .dir
            .strip_prefix(&plan.out)
            .unwrap_or(&p.dir)
            .display()
            .to_string(),
        status,
        action: action.to_string(),
        wall_s: wall,
        analysis,
        analysis_error,
    }
}

/// The command that rebuilds the summary (for the Slurm route).
fn summarize_command(args: &Args, plan: &Plan, exe: &Path) -> String {
    use slurm::quote;
    let values: Vec<&str> = plan.points.iter().map(|p| p.raw.as_str()).collect();
    let mut c = format!(
        "{} sweep {} --key {} --values {} --out {}",
        quote(&exe.display().to_string()),
        quote(&plan.base.display().to_string()),
        quote(&plan.key),
        quote(&values.join(",")),
        quote(&plan.out.display().to_string())
    );
    if let Some(n) = args.steps {
        c.push_str(&format!(" --steps {n}"));
    }
    for s in &args.set {
        c.push_str(&format!(" --set {}", quote(s)));
    }
    match args.skip {
        Skip::Auto => c.push_str(&format!(" --window {}", args.window)),
        Skip::Time(t) => c.push_str(&format!(" --skip {t}")),
    }
    c.push_str(" --summarize-only");
    c
}

pub fn run(args: Args) -> Result<()> {
    let (key, plan) = checked_plan(&args)?;
    let exe = std::env::current_exe().context("cannot find this executable")?;
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("cannot create {}", plan.out.display()))?;
    let _lock = OutLock::acquire(&plan.out)?;
    if let Some(dir) = &args.emit_slurm {
        return emit_slurm(&args, dir, &plan, &exe, &key);
    }
    if args.summarize_only {
        return summarize_only(&args, &plan);
    }
    run_points(&args, &plan, &exe)
}

/// The swept key and the plan of its points, once the options and every
/// point's case are checked (before anything is written).
fn checked_plan(args: &Args) -> Result<(String, Plan)> {
    let (key, list, flag) = match (&args.mach, &args.key, &args.values) {
        (Some(m), None, None) => ("flow.mach".to_string(), m.clone(), "--mach"),
        (None, Some(k), Some(v)) => (k.clone(), v.clone(), "--values"),
        _ => bail!("give --mach LIST, or --key KEY with --values LIST"),
    };
    if args.jobs == 0 {
        bail!("--jobs 0: expected at least 1");
    }
    if !(args.window.is_finite() && args.window > 0.0) {
        bail!("--window {}: expected a positive time", args.window);
    }
    let values = plan::parse_values(flag, &list)?;
    let out = absolute(&args.out.clone().unwrap_or_else(|| default_out(args, &key)))?;
    // Everything is checked before anything is written.
    let plan = plan::build(&args.case, &key, &values, &args.set, args.steps, &out)?;
    Ok((key, plan))
}

/// `--emit-slurm DIR`: the points' cases and the job-array scripts, nothing run.
fn emit_slurm(args: &Args, dir: &Path, plan: &Plan, exe: &Path, key: &str) -> Result<()> {
    let opt = args.slurm.options(&args.case, &format!("-{key}"))?;
    slurm::check_fits(&opt)?;
    for p in &plan.points {
        plan::prepare(p)?;
    }
    let commands = slurm::run_commands(plan, exe, args.steps);
    let summarize = summarize_command(args, plan, exe);
    slurm::emit(dir, plan, &commands, &summarize, &opt)?;
    let dir = std::fs::canonicalize(dir)?;
    println!(
        "{} points of {key} prepared in {}\nsubmit:     sbatch {}\nafterwards: bash {}",
        plan.points.len(),
        plan.out.display(),
        dir.join("sweep.sbatch").display(),
        dir.join("summarize.sh").display()
    );
    Ok(())
}

/// `--summarize-only`: the summary from the records there are; an error
/// naming the array indices of the points not complete.
fn summarize_only(args: &Args, plan: &Plan) -> Result<()> {
    let rows: Vec<Row> = plan
        .points
        .iter()
        .map(|p| row(p, plan, args, "not run", None))
        .collect();
    std::fs::create_dir_all(&plan.out)
        .with_context(|| format!("cannot create {}", plan.out.display()))?;
    summary::write(plan, &rows, args.steps)?;
    print!("{}", summary::markdown(plan, &rows));
    let missing: Vec<String> = plan
        .points
        .iter()
        .zip(&rows)
        .enumerate()
        .filter(|(_, (_, r))| r.status != "complete")
        .map(|(i, _)| i.to_string())
        .collect();
    if !missing.is_empty() {
        bail!(
            "{} of {} points are not complete (array indices {}; rerun them with sbatch --array={} ...)",
            missing.len(),
            rows.len(),
            missing.join(","),
            missing.join(",")
        );
    }
    Ok(())
}

/// Runs the points that are not complete, `--jobs` at a time, the summary
/// rewritten as each ends.
fn run_points(args: &Args, plan: &Plan, exe: &Path) -> Result<()> {
    for p in &plan.points {
        plan::prepare(p)?;
    }
    let states: Vec<State> = plan.points.iter().map(state).collect();
    let rows: Vec<Row> = plan
        .points
        .iter()
        .zip(&states)
        .map(|(p, s)| {
            if *s == State::Complete {
                row(p, plan, args, "skipped (complete)", None)
            } else {
                let mut r = row(p, plan, args, "not run", None);
                r.status = "pending".into();
                r
            }
        })
        .collect();
    summary::write(plan, &rows, args.steps)?;
    let todo: Vec<usize> = (0..plan.points.len())
        .filter(|&i| states[i] != State::Complete)
        .collect();
    let progress = Progress::new(todo.len());
    for (p, s) in plan.points.iter().zip(&states) {
        if *s == State::Complete {
            progress.line(&format!("sweep: {} skipped (complete)", p.label));
        }
    }
    let threads = if plan.rijke {
        None
    } else {
        child_threads(args.jobs)
    };
    let mut runs = PointRuns {
        exe,
        plan,
        args,
        states: &states,
        threads,
        rows,
        progress,
        failed: Vec::new(),
        interrupted: Vec::new(),
    };
    // A last signal ends the sweep at once (its children get it too): the
    // terminal still says how to resume.
    let _last_words = signals::on_last_signal(|sig| {
        eprintln!(
            "sweep: ended by SIG{}; resume with the same command: {}",
            signals::name(sig),
            command_line()
        )
    });
    let pooled = pool::run(args.jobs, Duration::from_millis(50), todo, &mut runs);
    runs.progress.finish();
    print!("{}", summary::markdown(plan, &runs.rows));
    eprintln!(
        "sweep: summary in {} and {}",
        plan.out.join("summary.json").display(),
        plan.out.join("summary.md").display()
    );
    if let Err(e) = pooled {
        let Some(i) = e.downcast_ref::<pool::Interrupted>() else {
            return Err(e);
        };
        return Err(interrupted_error(i.signal, &runs.rows, &runs.interrupted));
    }
    if !runs.failed.is_empty() {
        bail!(
            "{} of {} points failed:\n  {}",
            runs.failed.len(),
            plan.points.len(),
            runs.failed.join("\n  ")
        );
    }
    Ok(())
}

/// The error of a sweep stopped by `signal`: which points stopped at a
/// checkpoint, which had not started, and how to resume.
fn interrupted_error(signal: i32, rows: &[Row], interrupted: &[String]) -> anyhow::Error {
    let pending: Vec<&str> = rows
        .iter()
        .filter(|r| r.status == "pending")
        .map(|r| r.label.as_str())
        .collect();
    anyhow::anyhow!(
        "sweep {} by SIG{}: {} stopped at a checkpoint{}; resume with: {}",
        "interrupted",
        signals::name(signal),
        if interrupted.is_empty() {
            "no point".to_string()
        } else {
            interrupted.join(", ")
        },
        if pending.is_empty() {
            String::new()
        } else {
            format!(" ({} not started)", pending.join(", "))
        },
        command_line()
    )
}

/// The pool's view of the sweep: starts each point's run and, when it
/// ends, rewrites its row and the summary.
struct PointRuns<'a> {
    exe: &'a Path,
    plan: &'a Plan,
    args: &'a Args,
    states: &'a [State],
    threads: Option<String>,
    rows: Vec<Row>,
    progress: Progress,
    failed: Vec<String>,
    /// Points whose run stopped on a stop request.
    interrupted: Vec<String>,
}

impl Jobs for PointRuns<'_> {
    type Job = usize;

    fn start(&mut self, &i: &usize) -> Result<Option<Child>> {
        let p = &self.plan.points[i];
        let child = spawn(
            self.exe,
            self.plan,
            p,
            &self.states[i],
            self.args.steps,
            self.threads.as_deref(),
        )?;
        let what = match &self.states[i] {
            State::Restart(_) => "restarted from its checkpoint",
            State::Fresh(Some(_)) => "started again (no checkpoint)",
            _ => "started",
        };
        self.progress.line(&format!("sweep: {} {what}", p.label));
        self.rows[i].status = "running".into();
        Ok(Some(child))
    }

    fn finished(&mut self, i: usize, exit: ExitStatus, wall: f64) -> Result<()> {
        let (plan, args) = (self.plan, self.args);
        let p = &plan.points[i];
        let action = match self.states[i] {
            State::Restart(_) => "restarted",
            _ => "ran",
        };
        let stopped = match record_status(&p.dir) {
            Some(st @ RunStatus::Interrupted { .. }) => Some(st),
            _ => None,
        };
        let mut r = row(p, plan, args, action, Some(wall));
        // A zero exit with a record that is not complete is a failure too.
        let ok = exit.success() && r.status == "complete";
        if let (false, Some(st)) = (ok, &stopped) {
            // Stopped by the sweep's own request, or by a signal of its own
            // (then it is a point that did not finish, below).
            if signals::requested().is_some() {
                self.interrupted.push(p.label.clone());
                r.status = format!("{st} (resumable)");
            } else {
                r.status = format!("failed ({exit}): {st}");
            }
        } else if !ok {
            r.status = format!(
                "failed ({exit}): {}",
                match r.status.strip_prefix("incomplete: ") {
                    Some(s) if !s.is_empty() => s.to_string(),
                    _ => pool::last_log_line(&p.dir.join("log.txt")),
                }
            );
            r.analysis = None;
            r.analysis_error = None;
        }
        let msg = format!(
            "{} {} in {wall:.1} s{}",
            p.label,
            match (ok, &stopped) {
                (true, _) => "finished",
                (false, Some(_)) => "interrupted",
                (false, None) => "FAILED",
            },
            r.analysis.as_ref().map_or(String::new(), |a| {
                let st: Vec<String> = a
                    .peaks
                    .iter()
                    .map(|k| {
                        k.strouhal
                            .map_or(format!("{:.2} Hz", k.freq), |s| format!("St {s:.3}"))
                    })
                    .collect();
                format!(" ({}; rms {:.3e})", st.join(", "), a.rms)
            })
        );
        if !ok && !self.interrupted.contains(&p.label) {
            self.failed.push(format!(
                "{}: {} (log: {})",
                p.label,
                r.status,
                p.dir.join("log.txt").display()
            ));
        }
        self.rows[i] = r;
        summary::write(plan, &self.rows, args.steps)?;
        self.progress.finished(&msg);
        Ok(())
    }
}
