//! What the project emits for Slurm, run by a real one-node Slurm cluster
//! (`scripts/slurm-check`: Debian's slurm-wlm and munge, daemons started by
//! hand), each result against a local run of the same thing:
//! - the tiny Section 4 chain (`--emit-slurm` + submit.sh): its first job
//!   cancelled mid-run (scancel) cancels the rest; submitted again, the
//!   stage resumes from its runs' checkpoints; then the summary equals the
//!   local chain's (timings aside) and the model and controller files are
//!   the same bytes. Each DNS run is a job step of its own with the cores
//!   asked for (the run's log, written by the step); the linearity stage's
//!   five runs fit the node (as many tasks as it has cores) instead of
//!   pending for ever; a --slurm-cpus no node has is refused at emit time.
//! - the Rijke chain (`--quick`: the cheapest setting that runs every
//!   stage, 20 s here against 2 min for the full one), the same way; then a
//!   stage made to fail (its input model files garbage) fails its job,
//!   cancels the jobs after it, and status.sh names the stage and the error.
//! - a `cavity sweep --emit-slurm` array gives the local sweep's summary.
//!
//! Outside the cluster the test runs itself again under scripts/slurm-check,
//! which stops the daemons on every exit path.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::time::{Duration, Instant};

mod common;
use common::{cavity, root, text};

const TEST: &str = "emitted_jobs_run_on_a_real_slurm_cluster_as_locally";

/// Longest wait for the cluster's queue to drain (a stuck job fails the
/// test with the queue's state instead of hanging it).
const QUEUE_TIMEOUT: Duration = Duration::from_secs(3600);

fn cmd(prog: &str, args: &[&str]) -> Output {
    Command::new(prog)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{prog}: {e}"))
}

fn ok(o: &Output, what: &str) -> String {
    assert!(
        o.status.success(),
        "{what}: {}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn json(p: &Path) -> Value {
    serde_json::from_str(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A chain's summary without its timings.
fn figures(out: &Path) -> Value {
    let mut s = json(&out.join("summary.json"));
    s.as_object_mut().unwrap().remove("stages");
    s
}

/// A local run in the background (on the cores the cluster leaves idle).
fn local(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(c: Child, what: &str) {
    let o = c.wait_with_output().unwrap();
    ok(&o, what);
}

/// The queue's job ids.
fn queue() -> Vec<String> {
    ok(&cmd("squeue", &["-h", "-o", "%i"]), "squeue")
        .lines()
        .map(str::to_string)
        .collect()
}

fn wait_queue_empty(what: &str) {
    let t0 = Instant::now();
    while !queue().is_empty() {
        if t0.elapsed() > QUEUE_TIMEOUT {
            let q = cmd("squeue", &["-o", "%i %j %T %r"]);
            panic!("{what}: the queue did not drain:\n{}", text(&q.stdout));
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// JobState and Reason of a job (the controller keeps finished jobs).
fn job_state(id: &str) -> (String, String) {
    let o = ok(&cmd("scontrol", &["-o", "show", "job", id]), "scontrol");
    let field = |k: &str| {
        o.split_whitespace()
            .find_map(|w| w.strip_prefix(k))
            .unwrap_or("")
            .to_string()
    };
    (field("JobState="), field("Reason="))
}

/// (script, job id) of each job of a submitted chain (SDIR/jobs.txt).
fn jobs(sdir: &Path) -> Vec<(String, String)> {
    read(&sdir.join("jobs.txt"))
        .lines()
        .map(|l| {
            let (s, id) = l.split_once(' ').unwrap();
            (s.to_string(), id.to_string())
        })
        .collect()
}

fn submit(sdir: &Path) -> Vec<(String, String)> {
    let o = Command::new("bash")
        .arg(sdir.join("submit.sh"))
        .env_remove("RAYON_NUM_THREADS")
        .env_remove("CAVITY_LAUNCHER")
        .output()
        .unwrap();
    ok(&o, "submit.sh");
    jobs(sdir)
}

fn status(sdir: &Path) -> String {
    let o = Command::new("bash")
        .arg(sdir.join("status.sh"))
        .output()
        .unwrap();
    ok(&o, "status.sh")
}

/// Byte-for-byte equal .h5 files at the top of two chain directories (the
/// models, controllers and records the stages write); returns their count.
fn same_h5_files(a: &Path, b: &Path) -> usize {
    let mut names: Vec<PathBuf> = std::fs::read_dir(a)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "h5"))
        .collect();
    names.sort();
    for p in &names {
        let other = b.join(p.file_name().unwrap());
        assert!(
            std::fs::read(p).unwrap() == std::fs::read(&other).unwrap(),
            "{} and {} differ",
            p.display(),
            other.display()
        );
    }
    names.len()
}

fn chain_emit(case: &str, out: &Path, sdir: &Path, extra: &[&str]) -> Output {
    let mut a = vec![
        "reproduce",
        case,
        "--out",
        out.to_str().unwrap(),
        "--emit-slurm",
        sdir.to_str().unwrap(),
        "--slurm-time",
        "02:00:00",
    ];
    a.extend_from_slice(extra);
    cavity(&a)
}

#[test]
fn emitted_jobs_run_on_a_real_slurm_cluster_as_locally() {
    if std::env::var_os("SLURM_CHECK_DIR").is_none() {
        let st = Command::new(root().join("scripts").join("slurm-check"))
            .arg(std::env::current_exe().unwrap())
            .args(["--exact", TEST, "--nocapture"])
            .status()
            .expect("scripts/slurm-check runs");
        assert!(st.success(), "scripts/slurm-check: {st}");
        return;
    }
    let t0 = Instant::now();
    let tmp = tempfile::tempdir().unwrap();
    let p = |n: &str| tmp.path().join(n);
    let s = |n: &str| tmp.path().join(n).display().to_string();
    let cores: usize = ok(&cmd("sinfo", &["-h", "-o", "%c"]), "sinfo")
        .trim()
        .trim_end_matches('+')
        .parse()
        .unwrap();
    let tiny = root()
        .join("cases/tiny-reproduce.toml")
        .display()
        .to_string();
    let rijke = root().join("cases/rijke-890.toml").display().to_string();

    // A DNS run of more cores than the node has is refused before anything
    // is written.
    let more = (cores + 1).to_string();
    let o = chain_emit(&tiny, &p("never"), &p("sl-never"), &["--slurm-cpus", &more]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains(&format!("--slurm-cpus {more}: no node")) && e.contains("sinfo: 1 node of"),
        "{e}"
    );
    assert!(!p("sl-never").exists() && !p("never").exists());

    let local_tiny = local(&["reproduce", &tiny, "--out", &s("tiny-local")]);

    // The tiny chain: one core per DNS run, the linearity stage's five runs
    // as many at a time as the node has cores.
    let o = chain_emit(
        &tiny,
        &p("tiny-slurm"),
        &p("sl-tiny"),
        &["--slurm-cpus", "1"],
    );
    let out = ok(&o, "emit tiny");
    let lin_tasks = 5.min(cores);
    assert!(
        out.contains(&format!("linearity {lin_tasks}")) && out.contains("sinfo: 1 node of"),
        "{out}"
    );
    let lin = read(&p("sl-tiny").join("03-linearity.sbatch"));
    assert!(
        lin.contains(&format!("#SBATCH --ntasks={lin_tasks}\n")),
        "{lin}"
    );

    // The first job cancelled once its runs have written a checkpoint.
    let ids = submit(&p("sl-tiny"));
    assert_eq!(ids.len(), 16);
    let ckpt = p("tiny-slurm").join("runs/open-M0.6/checkpoint.h5");
    let t_wait = Instant::now();
    while !ckpt.exists() {
        assert!(
            t_wait.elapsed() < QUEUE_TIMEOUT,
            "no checkpoint: {:?}",
            queue()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    assert_eq!(
        job_state(&ids[0].1).0,
        "RUNNING",
        "stage 1's job ended before it could be cancelled"
    );
    ok(&cmd("scancel", &[&ids[0].1]), "scancel");
    wait_queue_empty("tiny chain, cancelled");
    let st = status(&p("sl-tiny"));
    let lines: Vec<&str> = st.lines().collect();
    assert!(
        lines[0].starts_with("01-open_loop: cancelled in job"),
        "{st}"
    );
    assert!(
        lines[1..].iter().all(|l| l.contains(": not run (job ")),
        "{st}"
    );
    let (state, reason) = job_state(&ids[1].1);
    assert_eq!(state, "CANCELLED", "{reason}");
    assert!(!p("tiny-slurm").join("stages/01-open_loop.json").exists());

    // Submitted again: stage 1 resumes from its checkpoints.
    let ids = submit(&p("sl-tiny"));
    let local_rijke = local(&["reproduce", &rijke, "--out", &s("rijke-local"), "--quick"]);
    wait_queue_empty("tiny chain");
    let st = status(&p("sl-tiny"));
    assert!(st.lines().all(|l| l.contains(": done in job")), "{st}");
    assert!(ids.iter().all(|(_, id)| job_state(id).0 == "COMPLETED"));
    let job1 = read(&p("sl-tiny").join(format!("slurm-{}-01-open_loop.out", ids[0].1)));
    assert!(
        job1.contains("run open-M0.6: restarted from its checkpoint"),
        "{job1}"
    );
    finish(local_tiny, "local tiny chain");
    assert_eq!(figures(&p("tiny-slurm")), figures(&p("tiny-local")));
    let n = same_h5_files(&p("tiny-local"), &p("tiny-slurm"));
    assert!(n >= 6, "{n} .h5 files");

    // Each DNS run was a job step of its own, of one task of 1 CPU, the
    // linearity runs steps of one job.
    let mut steps = Vec::new();
    for e in std::fs::read_dir(p("tiny-slurm").join("runs")).unwrap() {
        let dir = e.unwrap().path();
        let log = read(&dir.join("log.txt"));
        let mine: Vec<&str> = log
            .lines()
            .filter(|l| l.starts_with("# slurm step "))
            .collect();
        assert!(!mine.is_empty(), "{}: no job step\n{log}", dir.display());
        for l in mine {
            assert!(l.contains(": 1 task(s), 1 CPUs per task"), "{l}");
            let id = l.split_whitespace().nth(3).unwrap().to_string();
            let name = dir.file_name().unwrap().to_string_lossy().to_string();
            steps.push((id, name));
        }
    }
    let mut uniq: Vec<&String> = steps.iter().map(|(id, _)| id).collect();
    uniq.sort();
    uniq.dedup();
    assert_eq!(uniq.len(), steps.len(), "one step per run: {steps:?}");
    let lin_jobs: Vec<&str> = steps
        .iter()
        .filter(|(_, n)| n.starts_with("lin-"))
        .map(|(id, _)| id.split('.').next().unwrap())
        .collect();
    assert_eq!(lin_jobs.len(), 5, "{steps:?}");
    assert!(lin_jobs.iter().all(|j| *j == ids[2].1), "{steps:?}");

    // The Rijke chain.
    let o = chain_emit(
        &rijke,
        &p("rijke-slurm"),
        &p("sl-rijke"),
        &["--quick", "--slurm-cpus", "1"],
    );
    ok(&o, "emit rijke");
    let ids = submit(&p("sl-rijke"));
    wait_queue_empty("rijke chain");
    assert!(
        ids.iter().all(|(_, id)| job_state(id).0 == "COMPLETED"),
        "{}",
        status(&p("sl-rijke"))
    );
    finish(local_rijke, "local rijke chain");
    assert_eq!(figures(&p("rijke-slurm")), figures(&p("rijke-local")));
    let n = same_h5_files(&p("rijke-local"), &p("rijke-slurm"));
    assert!(n >= 6, "{n} .h5 files");

    // A stage that fails: its input models garbage, design run again.
    for e in std::fs::read_dir(p("rijke-slurm")).unwrap() {
        let f = e.unwrap().path();
        let name = f.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with("model-") && name.ends_with(".h5") {
            std::fs::write(&f, b"not a model").unwrap();
        }
    }
    let o = chain_emit(
        &rijke,
        &p("rijke-slurm"),
        &p("sl-rijke-fail"),
        &["--quick", "--slurm-cpus", "1", "--redo", "design"],
    );
    ok(&o, "emit rijke --redo design");
    let ids = submit(&p("sl-rijke-fail"));
    wait_queue_empty("failing rijke chain");
    let st = status(&p("sl-rijke-fail"));
    let lines: Vec<&str> = st.lines().collect();
    let design = lines
        .iter()
        .position(|l| l.contains("-design: failed in job"))
        .unwrap_or_else(|| panic!("{st}"));
    assert!(st.contains("error: stage 5 (design)"), "{st}");
    assert!(st.contains("model-"), "the error names the file: {st}");
    assert!(
        lines[..design].iter().all(|l| l.contains(": done in job")),
        "{st}"
    );
    let after: Vec<&str> = lines[design..]
        .iter()
        .filter(|l| l.contains("-design: failed") || l.starts_with(char::is_numeric))
        .copied()
        .collect();
    assert!(
        after.iter().skip(1).all(|l| l.contains(": not run (job ")),
        "{st}"
    );
    assert_eq!(job_state(&ids[design].1).0, "FAILED");
    assert!(
        ids[design + 1..]
            .iter()
            .all(|(_, id)| job_state(id).0 == "CANCELLED"),
        "{st}"
    );

    // A sweep as an array job and locally.
    let tiny_case = root().join("cases/tiny.toml").display().to_string();
    let sweep = |out: &str, extra: &[&str]| {
        let mut a = vec![
            "sweep",
            tiny_case.as_str(),
            "--mach",
            "0.5,0.6",
            "--steps",
            "200",
            "--set",
            "time.sample_dt=0.02",
            "--out",
            out,
        ];
        a.extend_from_slice(extra);
        cavity(&a)
    };
    let sw_local = s("sweep-local");
    ok(&sweep(&sw_local, &[]), "local sweep");
    let sl_sweep = s("sl-sweep");
    let o = sweep(
        &s("sweep-slurm"),
        &["--emit-slurm", &sl_sweep, "--slurm-cpus", "1"],
    );
    ok(&o, "emit sweep");
    let o = cmd(
        "sbatch",
        &[
            "--parsable",
            &p("sl-sweep").join("sweep.sbatch").display().to_string(),
        ],
    );
    let id = ok(&o, "sbatch sweep");
    wait_queue_empty("sweep");
    let id = id.trim().split(';').next().unwrap();
    assert_eq!(job_state(id).0, "COMPLETED");
    let o = Command::new("bash")
        .arg(p("sl-sweep").join("summarize.sh"))
        .output()
        .unwrap();
    ok(&o, "summarize.sh");
    let points = |out: &str| -> Vec<Value> {
        let s = json(&Path::new(out).join("summary.json"));
        s["points"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let mut p = p.clone();
                let o = p.as_object_mut().unwrap();
                // Where and how this invocation ran it, not what it found.
                for k in ["dir", "action", "wall_s"] {
                    o.remove(k);
                }
                p
            })
            .collect()
    };
    let (a, b) = (points(&sw_local), points(&s("sweep-slurm")));
    assert_eq!(a.len(), 2);
    assert!(a.iter().all(|p| p["status"] == "complete"), "{a:?}");
    assert_eq!(a, b);
    eprintln!(
        "slurm check: {:.0} s inside the cluster",
        t0.elapsed().as_secs_f64()
    );
}
