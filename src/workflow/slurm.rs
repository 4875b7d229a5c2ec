//! Slurm scripts: the shell quoting and job options that `cavity sweep
//! --emit-slurm` uses, and a chain on a cluster (`cavity reproduce CASE --out DIR
//! --emit-slurm SDIR`): one batch job per stage, each after the one before
//! it has succeeded (`--dependency=afterok`), and a last job that writes the
//! summary.
//!
//! - A stage's job runs `cavity reproduce ... --until STAGE`: the stages
//!   before it are done (their markers are in DIR), so it runs that stage
//!   only, and a job run again resumes as a local rerun does.
//! - A stage with DNS runs asks for one task per run it starts at once
//!   ([`crate::workflow::chains::Stage::width`]) and `--cpus-per-task` cores each; the chain
//!   then starts each run as a job step of its own (`srun --exact`, through
//!   [`crate::workflow::pool::LAUNCHER_ENV`]), so the runs of one stage run
//!   in parallel, on as many nodes as Slurm gives.
//! - `submit.sh` submits the jobs in order; with `--kill-on-invalid-dep`, a
//!   failed stage cancels the jobs after it instead of leaving them pending.

use anyhow::{Context, Result};
use cavity_control::h5io;
use std::path::{Path, PathBuf};

/// What every job asks of Slurm.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    pub time: String,
    pub cpus: usize,
    pub partition: Option<String>,
    pub job_name: String,
}

/// POSIX single-quoting: the word survives the shell unchanged.
pub fn quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The nodes of a partition, as `sinfo` reports them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cluster {
    /// (CPUs of a node, nodes with that many), one per node group.
    pub groups: Vec<(usize, usize)>,
}

impl Cluster {
    /// Asks `sinfo` about `partition` (None: the default one). Err says why
    /// the cluster is unknown (no sinfo here, no controller, ...): the job
    /// sizes then follow the stages and `--jobs` only.
    pub fn query(partition: Option<&str>) -> std::result::Result<Cluster, String> {
        let mut cmd = std::process::Command::new("sinfo");
        cmd.args(["-h", "-e", "-o", "%c %D"]);
        if let Some(p) = partition {
            cmd.args(["-p", p]);
        }
        let out = cmd.output().map_err(|e| format!("cannot run sinfo: {e}"))?;
        let text = String::from_utf8_lossy(&out.stdout);
        if !out.status.success() {
            let err = String::from_utf8_lossy(&out.stderr);
            let last = err.lines().rev().find(|l| !l.trim().is_empty());
            return Err(format!(
                "sinfo failed: {}",
                last.unwrap_or("no message").trim()
            ));
        }
        Cluster::parse(&text)
    }

    /// `sinfo -h -e -o '%c %D'`: lines of CPUs and node count.
    pub fn parse(text: &str) -> std::result::Result<Cluster, String> {
        let num = |w: Option<&str>| {
            w.map(|w| w.trim_end_matches('+'))
                .and_then(|w| w.parse::<usize>().ok())
        };
        let groups = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| {
                let mut w = l.split_whitespace();
                match (num(w.next()), num(w.next())) {
                    (Some(c), Some(n)) => Ok((c, n)),
                    _ => Err(format!(
                        "sinfo printed '{l}', expected CPUs and a node count"
                    )),
                }
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        if groups.is_empty() {
            return Err("sinfo lists no nodes in the partition".into());
        }
        Ok(Cluster { groups })
    }

    /// Tasks of `cpus` cores each that the partition runs at once.
    pub fn slots(&self, cpus: usize) -> usize {
        self.groups
            .iter()
            .map(|&(c, n)| n * (c / cpus.max(1)))
            .sum()
    }

    /// The most CPUs of one node.
    pub fn largest(&self) -> usize {
        self.groups.iter().map(|&(c, _)| c).max().unwrap_or(0)
    }

    /// "1 node of 2 CPUs", "4 nodes of 64 CPUs + 1 node of 128 CPUs".
    pub fn describe(&self) -> String {
        let g: Vec<String> = self
            .groups
            .iter()
            .map(|&(c, n)| format!("{n} node{} of {c} CPUs", if n == 1 { "" } else { "s" }))
            .collect();
        g.join(" + ")
    }
}

/// Most tasks (DNS runs at once) a job of the chain asks for, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TaskCap {
    /// None: each stage's own width.
    pub cap: Option<usize>,
    /// What set the cap (or why the cluster is unknown), for the user.
    pub reason: String,
}

/// The cap on a job's tasks: `--jobs` if given, and the tasks of `cpus`
/// cores that `cluster` runs at once. Refuses `cpus` larger than every node
/// of a known cluster (such a job would pend for ever, reason
/// PartitionConfig).
pub fn task_cap(
    cpus: usize,
    jobs: Option<usize>,
    cluster: &std::result::Result<Cluster, String>,
) -> Result<TaskCap> {
    let mut why = Vec::new();
    let mut cap = jobs;
    if let Some(j) = jobs {
        why.push(format!("--jobs {j}"));
    }
    match cluster {
        Ok(c) => {
            let slots = c.slots(cpus);
            if slots == 0 {
                anyhow::bail!(
                    "--slurm-cpus {cpus}: no node of the partition has {cpus} CPUs (sinfo: {}); \
                     give --slurm-cpus {} or less",
                    c.describe(),
                    c.largest()
                );
            }
            cap = Some(cap.map_or(slots, |j| j.min(slots)));
            why.push(format!(
                "sinfo: {}, {slots} task(s) of {cpus} CPUs at once",
                c.describe()
            ));
        }
        Err(e) => why.push(format!("cluster unknown ({e})")),
    }
    Ok(TaskCap {
        cap,
        reason: why.join("; "),
    })
}

/// One job of the chain.
#[derive(Debug, Clone)]
pub struct ChainJob {
    /// File-safe name (the stage's).
    pub name: String,
    /// DNS runs the stage starts at once (0: none; the job is one task).
    pub width: usize,
    /// The shell command of the job (quoted words).
    pub command: String,
}

impl ChainJob {
    /// The job's `--ntasks`: its width within `cap`, at least 1.
    pub fn tasks(&self, cap: Option<usize>) -> usize {
        cap.map_or(self.width, |c| self.width.min(c)).max(1)
    }
}

/// Runs one DNS run as a job step: its log then names the step and its cores.
const STEP_SH: &str = r##"#!/bin/bash
# Generated by cavity reproduce --emit-slurm: the launcher of each DNS run
# (srun ... step.sh cavity run ...); the run's log names its job step.
echo "# slurm step ${SLURM_JOB_ID:-?}.${SLURM_STEP_ID:-?} on $(hostname -s): ${SLURM_STEP_NUM_TASKS:-?} task(s), ${SLURM_CPUS_PER_TASK:-?} CPUs per task, RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-?}"
exec "$@"
"##;

/// Prints the chain's state job by job (from the jobs' status files, and
/// squeue for the jobs still queued).
const STATUS_SH: &str = r#"#!/bin/bash
# Generated by cavity reproduce --emit-slurm: the chain's state, job by
# job, after bash submit.sh (its jobs.txt) and while or after they run.
set -uo pipefail
cd "$(dirname "$0")"
[ -f jobs.txt ] || { echo "status: not submitted (no jobs.txt; bash submit.sh)" >&2; exit 2; }
while read -r script id; do
  n="${script%.sbatch}"
  q="$(squeue -h -j "$id" -o '%T (%r)' 2>/dev/null || true)"
  st=""
  [ -f "status/$n" ] && grep -q "job $id\b" "status/$n" && st="$(cat "status/$n")"
  if [ -n "$q" ] && [ "${q%% *}" != COMPLETED ] && [ "${q%% *}" != FAILED ] && [ "${q%% *}" != CANCELLED ]; then
    echo "$n: ${q,,} in job $id"
  elif [ -n "$st" ]; then
    echo "$n: $st"
  else
    echo "$n: not run (job $id was cancelled: a job before it failed or was cancelled)"
  fi
done < jobs.txt
"#;

/// Writes SDIR/NN-<name>.sbatch for each job (the summary job last),
/// SDIR/submit.sh, SDIR/status.sh and SDIR/step.sh; each job asks for
/// [`ChainJob::tasks`] tasks within `cap`. Returns the paths written,
/// submit.sh first.
pub fn emit_chain(
    dir: &Path,
    what: &str,
    jobs: &[ChainJob],
    opt: &SlurmOptions,
    cap: Option<usize>,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create the Slurm directory {}", dir.display()))?;
    let dir = std::fs::canonicalize(dir)?;
    let step_sh = dir.join("step.sh");
    if step_sh.display().to_string().contains(char::is_whitespace) {
        // CAVITY_LAUNCHER is split at white space.
        anyhow::bail!(
            "--emit-slurm {}: expected a directory whose path has no spaces \
             (the DNS runs' launcher names step.sh in it)",
            dir.display()
        );
    }
    let chain = ChainScripts {
        dir: &dir,
        step_sh: &step_sh,
        what,
        jobs,
        opt,
        cap,
    };
    let mut scripts = Vec::new();
    for (i, j) in jobs.iter().enumerate() {
        let file = format!("{:02}-{}.sbatch", i + 1, j.name);
        let path = dir.join(&file);
        h5io::write_bytes_atomic(&path, chain.job_script(i + 1, j).as_bytes())?;
        scripts.push((file, path));
    }
    let files: Vec<&str> = scripts.iter().map(|(f, _)| f.as_str()).collect();
    let submit_path = dir.join("submit.sh");
    h5io::write_bytes_atomic(&submit_path, chain.submit_script(&files).as_bytes())?;
    let status_path = dir.join("status.sh");
    h5io::write_bytes_atomic(&status_path, STATUS_SH.as_bytes())?;
    h5io::write_bytes_atomic(&step_sh, STEP_SH.as_bytes())?;
    use std::os::unix::fs::PermissionsExt;
    let mut written = vec![submit_path, status_path, step_sh];
    written.extend(scripts.into_iter().map(|(_, p)| p));
    for p in &written {
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755))?;
    }
    Ok(written)
}

/// What the chain's scripts are made of: the Slurm directory (absolute),
/// its step.sh, what the chain reproduces, its jobs, options and task cap.
struct ChainScripts<'a> {
    dir: &'a Path,
    step_sh: &'a Path,
    what: &'a str,
    jobs: &'a [ChainJob],
    opt: &'a SlurmOptions,
    cap: Option<usize>,
}

impl ChainScripts<'_> {
    /// The batch script of job `k` (1-based), `j`.
    fn job_script(&self, k: usize, j: &ChainJob) -> String {
        let (dir, opt) = (self.dir, self.opt);
        let partition = opt
            .partition
            .as_ref()
            .map_or(String::new(), |p| format!("#SBATCH --partition={p}\n"));
        let tasks = j.tasks(self.cap);
        let (launcher, jobs_arg) = if j.width > 0 {
            (
                format!(
                    "# Each DNS run of the stage is a job step of its own ({} runs, \
                     {tasks} at a time).\n\
                     export CAVITY_LAUNCHER=\"srun --exact --nodes=1 --ntasks=1 \
                     --cpus-per-task=$RAYON_NUM_THREADS {}\"\n",
                    j.width,
                    self.step_sh.display()
                ),
                " --jobs \"${SLURM_NTASKS:-1}\"",
            )
        } else {
            (String::new(), "")
        };
        format!(
            r##"#!/bin/bash
# Generated by cavity reproduce --emit-slurm: job {k} of {n} ({name}) of
# {what}. Submit the whole chain with: bash {submit}
#SBATCH --job-name={job}-{k:02}-{name}
#SBATCH --ntasks={tasks}
#SBATCH --cpus-per-task={cpus}
#SBATCH --time={time}
#SBATCH --output={out}/slurm-%j-{k:02}-{name}.out
{partition}set -uo pipefail
export RAYON_NUM_THREADS="${{SLURM_CPUS_PER_TASK:-1}}"
# The job's state for status.sh: running, done, failed (with the error) or
# cancelled.
status={qout}/status/{k:02}-{name}
mkdir -p {qout}/status
echo "running in job ${{SLURM_JOB_ID:-?}}" > "$status"
trap 'echo "cancelled in job ${{SLURM_JOB_ID:-?}}" > "$status"; exit 143' TERM
{launcher}{cmd}{jobs_arg}
rc=$?
if [ "$rc" -eq 0 ]; then
  echo "done in job ${{SLURM_JOB_ID:-?}}" > "$status"
else
  {{ echo "failed in job ${{SLURM_JOB_ID:-?}} (exit $rc):"
    grep -E '^(error|Error): ' {qout}/slurm-"${{SLURM_JOB_ID:-?}}"-{k:02}-{name}.out | tail -n 5
  }} > "$status"
fi
exit "$rc"
"##,
            n = self.jobs.len(),
            what = self.what,
            name = j.name,
            submit = quote(&dir.join("submit.sh").display().to_string()),
            job = opt.job_name,
            cpus = opt.cpus,
            time = opt.time,
            out = dir.display(),
            qout = quote(&dir.display().to_string()),
            cmd = j.command,
        )
    }

    /// submit.sh: submits the job scripts `files` in order, each after the
    /// one before it, once sinfo says the largest job fits.
    fn submit_script(&self, files: &[&str]) -> String {
        let list: Vec<String> = files.iter().map(|f| format!("  {f}")).collect();
        let max_tasks = self
            .jobs
            .iter()
            .map(|j| j.tasks(self.cap))
            .max()
            .unwrap_or(1);
        let part_flag = self
            .opt
            .partition
            .as_ref()
            .map_or(String::new(), |p| format!(" -p {}", quote(p)));
        format!(
            r##"#!/bin/bash
# Generated by cavity reproduce --emit-slurm: submits the {n} jobs of
# {what}, each after the one before it has succeeded; a failed job
# cancels the ones after it. A job submitted again resumes its stage.
# bash status.sh prints the chain's state, job by job.
set -euo pipefail
cd {dir}
# A chain whose jobs do not fit the cluster would pend for ever.
if info="$(sinfo -h -e -o '%c %D'{part_flag} 2>/dev/null)" && [ -n "$info" ]; then
  slots="$(awk -v c={cpus} '{{s += $2 * int($1 / c)}} END {{print s + 0}}' <<< "$info")"
  if [ "$slots" -lt {max_tasks} ]; then
    echo "submit.sh: refused: a job asks for {max_tasks} task(s) of {cpus} CPUs, the partition runs $slots at once (sinfo: $(tr '\n' ' ' <<< "$info")); emit the chain again here (it sizes the jobs by sinfo), or with --jobs or --slurm-cpus" >&2
    exit 1
  fi
fi
: > jobs.txt
dep=()
for s in \
{list}
do
  id="$(sbatch --parsable --kill-on-invalid-dep=yes ${{dep[@]+"${{dep[@]}}"}} "$s")"
  id="${{id%%;*}}"
  echo "$s $id" >> jobs.txt
  echo "$s: job $id"
  dep=(--dependency=afterok:"$id")
done
"##,
            n = self.jobs.len(),
            what = self.what,
            dir = quote(&self.dir.display().to_string()),
            list = list.join(" \\\n"),
            cpus = self.opt.cpus,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn job_sizes_follow_jobs_and_sinfo() {
        let two = Cluster::parse("2 1\n").unwrap();
        assert_eq!(two.describe(), "1 node of 2 CPUs");
        let mixed = Cluster::parse("64 4\n128+ 1\n").unwrap();
        assert_eq!(mixed.groups, vec![(64, 4), (128, 1)]);
        assert_eq!(mixed.slots(4), 4 * 16 + 32);
        assert!(Cluster::parse("").is_err());
        assert!(Cluster::parse("two 1").unwrap_err().contains("'two 1'"));
        // A stage of 5 runs on one 2-core node: 2 tasks of 1 CPU.
        let job = ChainJob {
            name: "linearity".into(),
            width: 5,
            command: String::new(),
        };
        let cap = task_cap(1, None, &Ok(two.clone())).unwrap();
        assert_eq!((cap.cap, job.tasks(cap.cap)), (Some(2), 2));
        assert!(cap.reason.contains("1 node of 2 CPUs"), "{}", cap.reason);
        // --jobs caps further; an unknown cluster leaves the width or --jobs.
        assert_eq!(task_cap(1, Some(1), &Ok(two.clone())).unwrap().cap, Some(1));
        let unknown = Err("no sinfo".to_string());
        assert_eq!(job.tasks(task_cap(1, None, &unknown).unwrap().cap), 5);
        assert_eq!(job.tasks(task_cap(1, Some(3), &unknown).unwrap().cap), 3);
        // No node has 4 CPUs: refused, with what sinfo said.
        let e = task_cap(4, None, &Ok(two)).unwrap_err().to_string();
        assert!(
            e.contains("--slurm-cpus 4") && e.contains("2 or less"),
            "{e}"
        );
        let one = ChainJob { width: 0, ..job };
        assert_eq!(one.tasks(Some(2)), 1);
    }

    #[test]
    fn quoting_survives_the_shell() {
        assert_eq!(quote("/a/flow.mach=0.4"), "/a/flow.mach=0.4");
        assert_eq!(quote("a b"), "'a b'");
        assert_eq!(quote("it's"), r"'it'\''s'");
        let out = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!("printf %s {}", quote("x 'y' $z")))
            .output()
            .unwrap();
        assert_eq!(String::from_utf8_lossy(&out.stdout), "x 'y' $z");
    }
}
