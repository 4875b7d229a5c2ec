//! SIGKILL at seeded random times: a run, a sweep and the tiny chain's
//! first stage are killed and resumed by the same command (a run with
//! `--restart` when it left a checkpoint). Every resume completes, the
//! results equal an uninterrupted run's bit for bit, every file left
//! passes its checksum, no temporary file or lock stays behind, and a
//! killed sweep or chain leaves no child running (its children get
//! SIGTERM from the kernel when it dies, and stop with a checkpoint).
//!
//! `CAVITY_KILL_TRIALS=run,sweep,chain` sets the trials of each (default
//! 8,3,3 in the suite, to keep its cost to about a minute on a quiet
//! machine; scripts/fuzz runs 30,10,10, the 50 trials, at a new seed per
//! round); `CAVITY_KILL_SEED` the seed.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{root, text};

struct Rng(u64);

impl Rng {
    fn below(&mut self, n: u64) -> u64 {
        // xorshift64*: the same times on every machine for one seed.
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) % n.max(1)
    }
}

fn trials() -> [usize; 3] {
    let v: Vec<usize> = std::env::var("CAVITY_KILL_TRIALS")
        .unwrap_or_else(|_| "8,3,3".into())
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    [v[0], v[1], v[2]]
}

fn rng() -> Rng {
    let s: u64 = std::env::var("CAVITY_KILL_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x9e37_79b9);
    Rng(s | 1)
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cavity"));
    c.env("RAYON_NUM_THREADS", "1").stdout(Stdio::null());
    c
}

fn ok(cmd: &mut Command) {
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "{cmd:?}: {}", text(&out.stderr));
}

/// Starts `cmd`, SIGKILLs it after `ms` (if it still runs) and waits.
fn kill_after(cmd: &mut Command, ms: u64) -> bool {
    let mut child = cmd.stderr(Stdio::null()).spawn().unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(ms) {
        if child.try_wait().unwrap().is_some() {
            return false;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    true
}

/// The tiny case with `steps` steps, a checkpoint every 5.
fn case(dir: &Path, steps: u64) -> PathBuf {
    let tiny = std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap();
    let base = tiny.split("[time]").next().unwrap().to_string();
    let p = dir.join("case.toml");
    std::fs::write(
        &p,
        format!(
            "{base}[time]\nt_end = {}\nsample_dt = 0.05\n\n[output]\ncheck_every = 10\n\
             checkpoint_dt = 0.05\n",
            steps as f64 * 0.01
        ),
    )
    .unwrap();
    p
}

/// A file's datasets as (name, the bits of its values).
type DatasetBits = Vec<(String, Vec<u64>)>;

/// Every HDF5 file under `dir` as (relative path, dataset bits), each
/// checked against its checksum first; and no temporary file or lock.
fn tree(dir: &Path) -> Vec<(String, DatasetBits)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            assert!(
                !name.contains(".tmp-"),
                "a temporary file is left: {}",
                p.display()
            );
            assert!(name != ".cavity.lock", "a lock is left: {}", p.display());
            if p.is_dir() {
                stack.push(p);
            } else if name.ends_with(".h5") {
                let f = cavity_control::h5io::open_verified(&p)
                    .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                let mut data: Vec<(String, Vec<u64>)> = Vec::new();
                let root: hdf5::Group = (*f).clone();
                for g in std::iter::once(root).chain(f.groups().unwrap()) {
                    for ds in g.datasets().unwrap() {
                        let v: Vec<f64> = ds.read_raw().unwrap_or_default();
                        data.push((ds.name(), v.iter().map(|x| x.to_bits()).collect()));
                    }
                }
                data.sort();
                let rel = p.strip_prefix(dir).unwrap().display().to_string();
                out.push((rel, data));
            }
        }
    }
    out.sort();
    out
}

/// Processes whose command line mentions `dir` (children left running).
fn running_in(dir: &Path) -> Vec<String> {
    let needle = dir.display().to_string();
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        // A zombie (state Z) has exited; only its parent has not reaped it.
        let zombie = stat.split(") ").nth(1).is_some_and(|s| s.starts_with('Z'));
        if cmd.contains(&needle) && !zombie {
            found.push(cmd);
        }
    }
    found
}

fn no_orphans(dir: &Path) {
    let t0 = Instant::now();
    loop {
        let left = running_in(dir);
        if left.is_empty() {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "children of a killed parent still run: {left:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn runs_killed_at_random_resume_to_the_straight_runs_bits() {
    let n = trials()[0];
    let dir = tempfile::tempdir().unwrap();
    let case = case(dir.path(), 400);
    let straight = dir.path().join("straight");
    ok(bin().arg("run").arg(&case).arg("--out").arg(&straight));
    let want = tree(&straight);
    let mut rng = rng();
    let mut killed = 0;
    for i in 0..n {
        let d = dir.path().join(format!("k{i}"));
        let ms = 50 + rng.below(900);
        killed += kill_after(bin().arg("run").arg(&case).arg("--out").arg(&d), ms) as usize;
        // The same command resumes: from the checkpoint if there is one.
        let ck = d.join("checkpoint.h5");
        let mut again = bin();
        again.arg("run").arg(&case).arg("--out").arg(&d);
        if ck.exists() {
            again.arg("--restart").arg(&ck);
        }
        ok(&mut again);
        assert!(tree(&d) == want, "trial {i} (killed after {ms} ms)");
        std::fs::remove_dir_all(&d).unwrap();
    }
    eprintln!("kill -9: {killed} of {n} runs killed, every one resumed to the straight run's bits");
}

#[test]
fn sweeps_killed_at_random_leave_no_child_and_resume_to_the_straight_bits() {
    let n = trials()[1];
    let dir = tempfile::tempdir().unwrap();
    let case = case(dir.path(), 300);
    let sweep = |out: &Path| {
        let mut c = bin();
        c.arg("sweep")
            .arg(&case)
            .args(["--mach", "0.5,0.6", "--jobs", "2", "--out"])
            .arg(out);
        c
    };
    let straight = dir.path().join("straight");
    ok(&mut sweep(&straight));
    let points = |d: &Path| {
        let mut t = tree(d);
        t.retain(|(p, _)| p.ends_with("probes.h5") || p.ends_with("checkpoint.h5"));
        t
    };
    let want = points(&straight);
    assert_eq!(want.len(), 4);
    let mut rng = rng();
    let mut killed = 0;
    for i in 0..n {
        let d = dir.path().join(format!("s{i}"));
        let ms = 100 + rng.below(900);
        killed += kill_after(&mut sweep(&d), ms) as usize;
        no_orphans(&d);
        ok(&mut sweep(&d));
        assert!(points(&d) == want, "trial {i} (killed after {ms} ms)");
        std::fs::remove_dir_all(&d).unwrap();
    }
    eprintln!(
        "kill -9: {killed} of {n} sweeps killed, no child left, every one resumed to the same bits"
    );
}

#[test]
fn chains_killed_at_random_leave_no_child_and_resume_to_the_straight_bits() {
    let n = trials()[2];
    let dir = tempfile::tempdir().unwrap();
    let tiny = root().join("cases/tiny-reproduce.toml");
    // The chain's first stage (its DNS runs), shortened.
    let chain = |out: &Path| {
        let mut c = bin();
        c.arg("reproduce")
            .arg(&tiny)
            .args([
                "--until",
                "open_loop",
                "--set",
                "reproduce.open_t=2",
                "--set",
                "reproduce.open_record_t=3",
                "--jobs",
                "2",
                "--out",
            ])
            .arg(out);
        c
    };
    let straight = dir.path().join("straight");
    ok(&mut chain(&straight));
    let runs = |d: &Path| {
        let mut t = tree(d);
        t.retain(|(p, _)| p.starts_with("runs/"));
        t
    };
    let want = runs(&straight);
    assert!(
        want.len() >= 4,
        "{:?}",
        want.iter().map(|w| &w.0).collect::<Vec<_>>()
    );
    let mut rng = rng();
    let mut killed = 0;
    for i in 0..n {
        let d = dir.path().join(format!("c{i}"));
        let ms = 100 + rng.below(1500);
        killed += kill_after(&mut chain(&d), ms) as usize;
        no_orphans(&d);
        ok(&mut chain(&d));
        assert!(runs(&d) == want, "trial {i} (killed after {ms} ms)");
        std::fs::remove_dir_all(&d).unwrap();
    }
    eprintln!(
        "kill -9: {killed} of {n} chains killed, no child left, every one resumed to the same bits"
    );
}
