//! The chain's DNS runs: each a child `cavity run` of this executable in
//! DIR/runs/<name>, through the pool that `cavity sweep` uses.

use super::Chain;
use crate::workflow::pool::{self, Jobs, is_complete, record_status};
use anyhow::{Context, Result, bail};
use cavity_control::TimeSeries;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus};
use std::time::Duration;

/// How a DNS run of the chain starts.
pub(crate) enum Start {
    Fresh,
    /// `--initial CKPT`: a new run from that flow.
    Initial(PathBuf),
    /// `--restart CKPT` of another directory: continue that run (same case
    /// but t_end), its record copied.
    Continue(PathBuf),
}

pub(crate) struct Run {
    pub(crate) name: String,
    pub(crate) case: String,
    pub(crate) start: Start,
}

impl Chain {
    /// Runs the DNS runs (`jobs` at a time), skipping finished ones and
    /// restarting unfinished ones from their checkpoints.
    pub(super) fn run_all(&self, dir: &Path, runs: Vec<Run>) -> Result<()> {
        let jobs = self.s.jobs.min(runs.len()).max(1);
        // Always set for the children: the message names the count.
        let threads = pool::child_threads(jobs)
            .or_else(|| std::env::var("RAYON_NUM_THREADS").ok())
            .unwrap_or_else(|| "1".into());
        let mut handler = ChainRuns {
            chain: self,
            dir,
            threads,
            failed: Vec::new(),
        };
        pool::run(jobs, Duration::from_millis(200), runs, &mut handler)?;
        if !handler.failed.is_empty() {
            bail!("DNS run(s) failed: {}", handler.failed.join("; "));
        }
        Ok(())
    }

    pub(super) fn start(&self, dir: &Path, r: &Run, threads: &str) -> Result<Option<Child>> {
        let rd = dir.join("runs").join(&r.name);
        std::fs::create_dir_all(&rd).with_context(|| format!("cannot create {}", rd.display()))?;
        let case_path = rd.join("case.toml");
        let same = std::fs::read_to_string(&case_path).ok().as_deref() == Some(r.case.as_str());
        if same && record_status(&rd).is_some_and(|s| !s.is_empty() && is_complete(&s)) {
            eprintln!("  run {}: complete before, skipped", r.name);
            return Ok(None);
        }
        let own = rd.join("checkpoint.h5");
        // A run of the same case but a later t_end (a longer setting) is
        // continued from its checkpoint, not run again.
        let extend = !same
            && own.exists()
            && std::fs::read_to_string(&case_path)
                .ok()
                .is_some_and(|old| cavity_solver::checkpoint::same_physics(&old, &r.case).is_ok());
        if !same {
            cavity_control::h5io::write_text_atomic(&case_path, &r.case)?;
        }
        let log_path = rd.join("log.txt");
        let mut cmd = pool::command(&self.exe);
        cmd.arg("run").arg(&case_path).arg("--out").arg(&rd);
        let how = if (same || extend) && own.exists() {
            cmd.arg("--restart").arg(&own);
            if extend {
                "extended from its checkpoint"
            } else {
                "restarted from its checkpoint"
            }
        } else {
            match &r.start {
                Start::Fresh => "started",
                Start::Initial(p) => {
                    cmd.arg("--initial").arg(p);
                    "started from a checkpoint"
                }
                Start::Continue(p) => {
                    // A fresh directory: the record comes along from beside p.
                    let _ = std::fs::remove_file(rd.join("probes.h5"));
                    cmd.arg("--restart").arg(p);
                    "continued from another run"
                }
            }
        };
        let child = pool::spawn_logged(cmd, &log_path, "cavity reproduce", Some(threads), || {
            eprintln!("  run {}: {how} ({threads} thread(s))", r.name)
        })?;
        Ok(Some(child))
    }

    pub(super) fn record(&self, dir: &Path, name: &str) -> Result<TimeSeries> {
        let p = dir.join("runs").join(name).join("probes.h5");
        TimeSeries::read(&p).with_context(|| format!("cannot read {}", p.display()))
    }

    pub(super) fn checkpoint(&self, dir: &Path, name: &str) -> Result<PathBuf> {
        Ok(std::path::absolute(
            dir.join("runs").join(name).join("checkpoint.h5"),
        )?)
    }
}

/// The pool's view of a list of chain runs: starts each (or skips it),
/// reports each end and collects the failures.
struct ChainRuns<'a> {
    chain: &'a Chain,
    dir: &'a Path,
    threads: String,
    failed: Vec<String>,
}

impl Jobs for ChainRuns<'_> {
    type Job = Run;

    fn start(&mut self, r: &Run) -> Result<Option<Child>> {
        self.chain.start(self.dir, r, &self.threads)
    }

    fn finished(&mut self, r: Run, exit: ExitStatus, wall_s: f64) -> Result<()> {
        let name = r.name;
        let log = self.dir.join("runs").join(&name).join("log.txt");
        if exit.success() {
            eprintln!("  run {name}: done in {wall_s:.0} s");
        } else {
            let last = pool::last_log_line(&log);
            eprintln!("  run {name}: FAILED ({last})");
            self.failed
                .push(format!("{name} ({}: {last})", log.display()));
        }
        Ok(())
    }
}
