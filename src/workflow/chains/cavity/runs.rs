//! The chain's DNS runs: each a child `cavity run` of this executable in
//! DIR/runs/<name>, through the pool that `cavity sweep` uses.

use super::Chain;
use crate::workflow::pool::{self, Jobs, record_status};
use crate::workflow::status::RunStatus;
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
    /// restarting unfinished ones from their checkpoints. When the runs to
    /// do do not fill the last round, the odd ones go first, alone with all
    /// the cores, and the rest in full rounds: a lone last run on its share
    /// of the cores would leave the others idle for a whole run (measured:
    /// two 1-thread runs side by side make 430 steps/s, one 2-thread run
    /// 370, so 5 equal runs take 2.58 rounds instead of 3).
    pub(super) fn run_all(&self, dir: &Path, runs: Vec<Run>) -> Result<()> {
        let (done, mut todo): (Vec<Run>, Vec<Run>) =
            runs.into_iter().partition(|r| self.is_done(dir, r));
        for r in &done {
            eprintln!("  run {}: complete before, skipped", r.name);
        }
        let mut failed = Vec::new();
        for (n, jobs) in batches(todo.len(), self.s.jobs) {
            let rest = todo.split_off(n);
            let batch = std::mem::replace(&mut todo, rest);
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
            pool::run(jobs, Duration::from_millis(200), batch, &mut handler)?;
            failed.append(&mut handler.failed);
        }
        if !failed.is_empty() {
            bail!("DNS run(s) failed: {}", failed.join("; "));
        }
        Ok(())
    }

    /// Whether run `r` finished before with the same case text.
    fn is_done(&self, dir: &Path, r: &Run) -> bool {
        let rd = self.files.run_dir(dir, &r.name);
        same_case(&rd, r) && record_status(&rd) == Some(RunStatus::Complete)
    }

    fn start(&self, dir: &Path, r: &Run, threads: &str) -> Result<Child> {
        let rd = self.files.run_dir(dir, &r.name);
        std::fs::create_dir_all(&rd).with_context(|| format!("cannot create {}", rd.display()))?;
        let case_path = rd.join("case.toml");
        let same = same_case(&rd, r);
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
        Ok(child)
    }

    pub(super) fn record(&self, dir: &Path, name: &str) -> Result<TimeSeries> {
        let p = self.files.record(dir, name);
        TimeSeries::read(&p).with_context(|| format!("cannot read {}", p.display()))
    }

    pub(super) fn checkpoint(&self, dir: &Path, name: &str) -> Result<PathBuf> {
        Ok(std::path::absolute(self.files.checkpoint(dir, name))?)
    }
}

/// Whether run directory `rd` holds `r`'s case text.
/// Whether run `r`'s directory holds its case: the same case, not the same
/// text, so that a newer program that writes defaults out or orders keys
/// otherwise keeps the runs of an older one.
fn same_case(rd: &Path, r: &Run) -> bool {
    std::fs::read_to_string(rd.join("case.toml"))
        .ok()
        .is_some_and(|old| cavity_solver::checkpoint::same_case(&old, &r.case))
}

/// How `n` runs to do go through `jobs` slots: (runs, children at a time)
/// per batch, the odd runs first so that every later round is full.
fn batches(n: usize, jobs: usize) -> Vec<(usize, usize)> {
    let jobs = jobs.min(n).max(1);
    let lone = n % jobs;
    [(lone, lone), (n - lone, jobs)]
        .into_iter()
        .filter(|&(n, _)| n > 0)
        .collect()
}

/// The pool's view of a list of chain runs (the finished ones left out):
/// starts each, reports each end and collects the failures.
struct ChainRuns<'a> {
    chain: &'a Chain,
    dir: &'a Path,
    threads: String,
    failed: Vec<String>,
}

impl Jobs for ChainRuns<'_> {
    type Job = Run;

    fn start(&mut self, r: &Run) -> Result<Option<Child>> {
        self.chain.start(self.dir, r, &self.threads).map(Some)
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

#[cfg(test)]
mod tests {
    use super::batches;

    #[test]
    fn odd_runs_go_first_and_alone() {
        assert_eq!(batches(5, 2), vec![(1, 1), (4, 2)]);
        assert_eq!(batches(4, 2), vec![(4, 2)]);
        assert_eq!(batches(1, 2), vec![(1, 1)]);
        assert_eq!(batches(7, 3), vec![(1, 1), (6, 3)]);
        assert_eq!(batches(8, 3), vec![(2, 2), (6, 3)]);
        assert_eq!(batches(3, 1), vec![(3, 1)]);
        assert!(batches(0, 2).is_empty());
    }
}
