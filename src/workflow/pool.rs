//! One pool of child processes (`cavity run` of this executable), serving
//! `cavity sweep` and the cavity chain's DNS runs: at most `jobs` children
//! at a time, each logging to its own file, with the resume state of a run
//! directory read from its record.

use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The `status` root attribute of DIR/probes.h5, or None if the file is
/// missing; Some("") if it has no status: a Rijke record (written once, at
/// the end of its run) or a DNS record from before the status attribute,
/// both complete when present.
pub fn record_status(dir: &Path) -> Option<String> {
    let path = dir.join("probes.h5");
    if !path.exists() {
        return None;
    }
    // Opened and closed here, in the one thread that spawns children, so no
    // child inherits an open HDF5 file (and its lock).
    // Verified first (a damaged file must not crash libhdf5 here), and
    // without the lock, which a running child holds.
    let f = cavity_control::h5io::open_verified(&path).ok()?;
    let attrs = cavity_control::h5io::read_str_attrs(&f);
    Some(attrs.get("status").cloned().unwrap_or_default())
}

/// A record status that means the run finished.
pub fn is_complete(status: &str) -> bool {
    status == "complete" || status.is_empty()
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

/// Runs the queue, `jobs` children at a time, polling every `poll`, in
/// queue order; returns when every child has exited.
pub fn run<J: Jobs>(
    jobs: usize,
    poll: Duration,
    queue: impl IntoIterator<Item = J::Job>,
    handler: &mut J,
) -> Result<()> {
    let mut queue = queue.into_iter();
    let mut active: Vec<(J::Job, Child, Instant)> = Vec::new();
    loop {
        while active.len() < jobs {
            let Some(job) = queue.next() else { break };
            if let Some(child) = handler.start(&job)? {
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
            let (job, _, t0) = active.swap_remove(i);
            handler.finished(job, exit, t0.elapsed().as_secs_f64())?;
        }
    }
    Ok(())
}
