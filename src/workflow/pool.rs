//! One pool of child processes (`cavity run` of this executable), serving
//! `cavity sweep` and the cavity chain's DNS runs: at most `jobs` children
//! at a time, each logging to its own file, with the resume state of a run
//! directory read from its record.
//!
//! A stop request ([`signals`]) is passed on to every running child (the
//! same signal), no further child starts, and the pool waits for the
//! running ones to checkpoint and exit, then returns [`Interrupted`]. Every
//! child gets SIGTERM if this process dies ([`signals::die_with_parent`]).

use crate::workflow::signals;
use crate::workflow::status::RunStatus;
use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The `status` root attribute of DIR/probes.h5, or None if the file is
/// missing; [`RunStatus::Unstated`] if it has no status (a record from
/// before the attribute: complete when present); a failure if the file
/// does not pass its checks.
pub fn record_status(dir: &Path) -> Option<RunStatus> {
    let path = dir.join("probes.h5");
    if !path.exists() {
        return None;
    }
    // Opened and closed here, in the one thread that spawns children, so no
    // child inherits an open HDF5 file (and its lock).
    // Verified first (a damaged file must not crash libhdf5 here), and
    // without the lock, which a running child holds.
    let f = match cavity_control::h5io::open_verified(&path) {
        Ok(f) => f,
        Err(e) => return Some(RunStatus::failed(&format!("unreadable record: {e}"))),
    };
    let attrs = cavity_control::h5io::read_str_attrs(&f);
    Some(RunStatus::parse(
        attrs.get("status").map_or("", String::as_str),
    ))
}

/// Threads per DNS child: the cores shared by the `jobs` children, unless
/// the user chose RAYON_NUM_THREADS (None: the children inherit it; results
/// do not depend on it).
pub fn child_threads(jobs: usize) -> Option<String> {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return None;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    Some((cores / jobs).max(1).to_string())
}

/// The environment variable whose words go before each child's executable:
/// inside a Slurm allocation, `srun --exact --ntasks=1 --cpus-per-task=4`
/// makes every DNS run a job step of its own, so the `jobs` runs of a stage
/// spread over the allocation's nodes (`cavity reproduce --emit-slurm`).
pub const LAUNCHER_ENV: &str = "CAVITY_LAUNCHER";

/// A command running `exe`, through the launcher of [`LAUNCHER_ENV`] if it
/// is set and not blank.
pub fn command(exe: &Path) -> Command {
    let launcher = std::env::var(LAUNCHER_ENV).unwrap_or_default();
    let mut words = launcher.split_whitespace();
    match words.next() {
        Some(first) => {
            let mut c = Command::new(first);
            c.args(words).arg(exe);
            c
        }
        None => Command::new(exe),
    }
}

/// The last non-empty line of a log file (a failed child's error).
pub fn last_log_line(path: &Path) -> String {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(str::to_string)
        })
        .unwrap_or_default()
}

/// Starts `cmd` with its stdout and stderr appended to `log_path`, after a
/// line `# {who}: {cmd:?}` there; `threads` sets the child's
/// RAYON_NUM_THREADS; `announce` runs just before the child starts.
pub fn spawn_logged(
    mut cmd: Command,
    log_path: &Path,
    who: &str,
    threads: Option<&str>,
    announce: impl FnOnce(),
) -> Result<Child> {
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log_path)
        .with_context(|| format!("cannot open {}", log_path.display()))?;
    writeln!(log, "# {who}: {cmd:?}")?;
    if let Some(t) = threads {
        cmd.env("RAYON_NUM_THREADS", t);
    }
    let exe = cmd.get_program().to_owned();
    signals::die_with_parent(&mut cmd);
    announce();
    cmd.stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("cannot start {}", Path::new(&exe).display()))
}

/// What the pool runs: how a job starts and what happens when it ends.
pub trait Jobs {
    type Job;
    /// Starts the job's child, or None when there is nothing to run (then
    /// the job takes no slot and is done).
    fn start(&mut self, job: &Self::Job) -> Result<Option<Child>>;
    /// The job's child exited after `wall_s` seconds.
    fn finished(&mut self, job: Self::Job, exit: ExitStatus, wall_s: f64) -> Result<()>;
}

/// The pool stopped on a stop request: the running children were passed
/// the signal and have exited; the jobs not yet started were not.
#[derive(Debug, thiserror::Error)]
#[error("interrupted by SIG{}", signals::name(*.signal))]
pub struct Interrupted {
    pub signal: i32,
}

/// Runs the queue, `jobs` children at a time, polling every `poll`, in
/// queue order; returns when every child has exited, with [`Interrupted`]
/// after a stop request (see the module's text).
pub fn run<J: Jobs>(
    jobs: usize,
    poll: Duration,
    queue: impl IntoIterator<Item = J::Job>,
    handler: &mut J,
) -> Result<()> {
    let _polling = signals::Polling::start()?;
    let mut queue = queue.into_iter();
    let mut active: Vec<(J::Job, Child, Instant)> = Vec::new();
    let mut forwarded = None;
    let res = (|| -> Result<()> {
        loop {
            if forwarded.is_none()
                && let Some(sig) = signals::requested()
            {
                for (_, c, _) in &active {
                    signals::send(c.id(), sig);
                }
                forwarded = Some(sig);
            }
            while forwarded.is_none() && active.len() < jobs {
                let Some(job) = queue.next() else { break };
                if let Some(child) = handler.start(&job)? {
                    signals::add_child(child.id());
                    active.push((job, child, Instant::now()));
                }
            }
            if active.is_empty() {
                break;
            }
            std::thread::sleep(poll);
            let mut i = 0;
            while i < active.len() {
                let Some(exit) = active[i].1.try_wait()? else {
                    i += 1;
                    continue;
                };
                let (job, c, t0) = active.swap_remove(i);
                signals::remove_child(c.id());
                handler.finished(job, exit, t0.elapsed().as_secs_f64())?;
            }
        }
        Ok(())
    })();
    // On an error of the handler, the running children are stopped as on a
    // request (they checkpoint) and waited for: none is left alone.
    if res.is_err() {
        for (_, c, _) in &mut active {
            signals::send(c.id(), libc::SIGTERM);
            let _ = c.wait();
            signals::remove_child(c.id());
        }
    }
    res?;
    match forwarded {
        Some(signal) => Err(Interrupted { signal }.into()),
        None => Ok(()),
    }
}
