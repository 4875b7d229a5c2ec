//! Signals as batch tools send them, on the tiny case: `timeout -s INT`
//! (the child, then its group), two `kill -INT` back to back, SIGTERM to
//! the process group. Every run ends interrupted with a checkpoint and
//! the status saying so, and a restart gives the straight run's bits. A
//! signal two seconds after the first ends the run at once, and the
//! record still says it was interrupted. `CAVITY_SIGNAL_TRIALS` sets the
//! trials per kind (default 20).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{root, text};

fn trials() -> usize {
    std::env::var("CAVITY_SIGNAL_TRIALS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20)
}

/// The tiny case with a checkpoint every 5 steps (0.05) and `steps`
/// steps in all.
fn case(dir: &Path, steps: u64) -> PathBuf {
    let tiny = std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap();
    let base = tiny.split("[time]").next().unwrap().to_string();
    let t_end = steps as f64 * 0.01;
    let p = dir.join("case.toml");
    std::fs::write(
        &p,
        format!(
            "{base}[time]\nt_end = {t_end}\nsample_dt = 0.05\n\n[output]\ncheck_every = 10\n\
             checkpoint_dt = 0.05\n"
        ),
    )
    .unwrap();
    p
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cavity"));
    c.env("RAYON_NUM_THREADS", "1");
    c
}

/// The pause before every step of an interrupted run (ms): it sets a
/// floor on the run's length whatever the machine's speed. The pause
/// changes no result, so the straight run goes without it.
const PACE_MS: &str = "4";

fn status_of(dir: &Path) -> String {
    let f = cavity_control::h5io::open_verified(&dir.join("probes.h5")).unwrap();
    cavity_control::h5io::read_str_attrs(&f)
        .get("status")
        .cloned()
        .unwrap_or_default()
}

fn ckpt_step(dir: &Path) -> u64 {
    let f = hdf5::File::open(dir.join("checkpoint.h5")).unwrap();
    f.attr("step").unwrap().read_scalar::<u64>().unwrap()
}

/// Every dataset of a file as raw bits.
fn all_data(path: &Path) -> Vec<(String, Vec<u64>)> {
    let f = cavity_control::h5io::open_verified(path).unwrap();
    let mut out: Vec<(String, Vec<u64>)> = f
        .datasets()
        .unwrap()
        .iter()
        .map(|d| {
            let v: Vec<f64> = d.read_raw().unwrap();
            (d.name(), v.iter().map(|x| x.to_bits()).collect())
        })
        .collect();
    out.sort();
    out
}

/// Waits until the run has written its first checkpoint (it is past its
/// start-up), or `limit`.
fn wait_started(dir: &Path, limit: Duration) {
    let t0 = Instant::now();
    while !dir.join("checkpoint.h5").exists() && t0.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn kill(args: &[&str]) {
    assert!(Command::new("kill").args(args).status().unwrap().success());
}

#[derive(Clone, Copy, Debug)]
enum How {
    /// `timeout -s INT`: the child, then its group.
    Timeout,
    /// Two `kill -INT` back to back.
    Double,
    /// SIGTERM to the run's process group (a shell and the run in it).
    Group,
}

/// Starts a run into `dir` and interrupts it as `how` says, after a
/// seeded extra delay; returns the finished child's stderr.
fn interrupted_run(case: &Path, dir: &Path, how: How, delay_ms: u64) -> (bool, String) {
    let c = case.to_str().unwrap();
    let d = dir.to_str().unwrap();
    let spawn = |cmd: &mut Command| -> Child {
        cmd.stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .unwrap()
    };
    let child = match how {
        How::Timeout => {
            // timeout's clock starts now: the run's start-up (about 0.2 s
            // here) plus the delay.
            // --preserve-status: a signal that lands after the run's last
            // step would otherwise turn its success into timeout's 124.
            let secs = format!("{:.3}", 0.6 + delay_ms as f64 / 1000.0);
            let mut cmd = Command::new("timeout");
            cmd.args([
                "--preserve-status",
                "-s",
                "INT",
                &secs,
                env!("CARGO_BIN_EXE_cavity"),
            ])
            .args(["run", c, "--out", d])
            .env("RAYON_NUM_THREADS", "1")
            .env("CAVITY_STEP_DELAY_MS", PACE_MS);
            spawn(&mut cmd)
        }
        How::Double => {
            let child = spawn(
                bin()
                    .args(["run", c, "--out", d])
                    .env("CAVITY_STEP_DELAY_MS", PACE_MS),
            );
            wait_started(dir, Duration::from_secs(30));
            std::thread::sleep(Duration::from_millis(delay_ms));
            let pid = child.id().to_string();
            kill(&["-INT", &pid]);
            kill(&["-INT", &pid]);
            child
        }
        How::Group => {
            use std::os::unix::process::CommandExt;
            let mut cmd = Command::new("sh");
            cmd.arg("-c")
                .arg(format!(
                    "\"{}\" run \"{c}\" --out \"{d}\"; exit $?",
                    env!("CARGO_BIN_EXE_cavity")
                ))
                .env("RAYON_NUM_THREADS", "1")
                .env("CAVITY_STEP_DELAY_MS", PACE_MS)
                .process_group(0);
            let child = spawn(&mut cmd);
            wait_started(dir, Duration::from_secs(30));
            std::thread::sleep(Duration::from_millis(delay_ms));
            kill(&["-TERM", "--", &format!("-{}", child.id())]);
            child
        }
    };
    let out = child.wait_with_output().unwrap();
    (out.status.success(), text(&out.stderr))
}

/// The straight run of `case` into `dir`.
fn straight(case: &Path, dir: &Path) {
    let out = bin()
        .args([
            "run",
            case.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
}

#[test]
fn signals_arriving_together_are_one_request_and_the_run_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    // 300 steps of at least PACE_MS each: at least 1.2 s on any machine
    // (a fast CI core ran the unpaced 300 steps in under 0.4 s, and a
    // third of its signals came after the end); the signals come 0-0.4 s
    // after the first checkpoint (step 5), so all should land in the run.
    let case = case(dir.path(), 300);
    let one = dir.path().join("straight");
    straight(&case, &one);
    let want_probes = all_data(&one.join("probes.h5"));
    let want_ckpt = all_data(&one.join("checkpoint.h5"));
    let n = trials();
    let kinds = [How::Timeout, How::Double, How::Group];
    let jobs: Vec<(How, usize)> = kinds
        .iter()
        .flat_map(|&h| (0..n).map(move |i| (h, i)))
        .collect();
    let mut seed = 0x5151_u64;
    let mut delays = Vec::new();
    for _ in &jobs {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        delays.push(seed % 400);
    }
    let counts = std::sync::Mutex::new((0usize, 0usize));
    // Two trials at a time: each run is one thread.
    std::thread::scope(|s| {
        for chunk in jobs.chunks(jobs.len().div_ceil(2)) {
            let (case, dir, want_probes, want_ckpt, counts, delays, jobs) = (
                &case,
                dir.path(),
                &want_probes,
                &want_ckpt,
                &counts,
                &delays,
                &jobs,
            );
            s.spawn(move || {
                for &(how, i) in chunk {
                    let k = jobs
                        .iter()
                        .position(|j| j.0 as u8 == how as u8 && j.1 == i)
                        .unwrap();
                    let d = dir.join(format!("{how:?}-{i}"));
                    let (ok, err) = interrupted_run(case, &d, how, delays[k]);
                    if ok {
                        // The signal came after the end (a slow start): it
                        // must then be complete, and it is not counted.
                        assert_eq!(status_of(&d), "complete", "{how:?} {i}: {err}");
                        counts.lock().unwrap().1 += 1;
                        continue;
                    }
                    assert!(err.contains("interrupted at step"), "{how:?} {i}: {err}");
                    assert!(
                        err.contains("continue with: cavity run"),
                        "{how:?} {i}: {err}"
                    );
                    let step = ckpt_step(&d);
                    assert_eq!(
                        status_of(&d),
                        format!("interrupted at step {step}"),
                        "{how:?} {i}: {err}"
                    );
                    let ck = d.join("checkpoint.h5");
                    let out = bin()
                        .args(["run"])
                        .arg(d.join("case.toml"))
                        .arg("--out")
                        .arg(&d)
                        .arg("--restart")
                        .arg(&ck)
                        .output()
                        .unwrap();
                    assert!(out.status.success(), "{how:?} {i}: {}", text(&out.stderr));
                    assert!(
                        all_data(&d.join("probes.h5")) == *want_probes,
                        "{how:?} {i}"
                    );
                    assert!(all_data(&ck) == *want_ckpt, "{how:?} {i}");
                    assert_eq!(status_of(&d), "complete");
                    counts.lock().unwrap().0 += 1;
                    let _ = std::fs::remove_dir_all(&d);
                }
            });
        }
    });
    let (interrupted, late) = counts.into_inner().unwrap();
    eprintln!(
        "signals: {interrupted} of {} runs interrupted with a checkpoint and resumed bit for bit; \
         {late} ended before the signal",
        jobs.len()
    );
    // Every run lasts at least 1.2 s and every signal comes within about
    // 1 s of the start, so a late signal means a stalled machine, not a
    // lost interrupt; a lost interrupt would fail the status checks above.
    assert!(
        interrupted >= jobs.len() * 3 / 4,
        "{interrupted} of {}",
        jobs.len()
    );
}

#[test]
fn a_later_signal_ends_the_run_at_once_and_the_record_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let case = case(dir.path(), 1000);
    let d = dir.path().join("run");
    // Each step waits 10 s first (CAVITY_STEP_DELAY_MS): the run is inside
    // its first step when both signals come, so the first stays pending
    // and the second, 2.5 s later, ends the process.
    let child = bin()
        .args(["run", case.to_str().unwrap(), "--out", d.to_str().unwrap()])
        .env("CAVITY_STEP_DELAY_MS", "10000")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !d.join("probes.h5").exists() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    let pid = child.id().to_string();
    kill(&["-INT", &pid]);
    std::thread::sleep(Duration::from_millis(2500));
    kill(&["-INT", &pid]);
    let out = child.wait_with_output().unwrap();
    let err = text(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        t0.elapsed() < Duration::from_secs(9),
        "it waited for the step: {err}"
    );
    assert!(err.contains("ended at once by a second signal"), "{err}");
    assert_eq!(
        status_of(&d),
        "interrupted at step 0 without a checkpoint",
        "{err}"
    );
    assert!(!d.join(".cavity.lock").exists());
}
