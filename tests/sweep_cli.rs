//! `cavity sweep` on the tiny case: points run as child processes, the
//! summary, resuming (skip complete, rerun unfinished), failures, bad input,
//! and a dry run of the emitted Slurm job array.

use cavity_control::TimeSeries;
use std::path::Path;
use std::process::{Command, Output};

mod common;
use common::{cavity, root, text};

fn tiny() -> String {
    root().join("cases/tiny.toml").display().to_string()
}

fn summary(dir: &Path) -> serde_json::Value {
    let s = std::fs::read_to_string(dir.join("summary.json")).unwrap();
    serde_json::from_str(&s).unwrap()
}

/// 200 steps sampled every 2 steps: 101 samples, about 1 s per point here.
const STEPS: &str = "200";
const SAMPLE: &str = "time.sample_dt=0.02";

fn sweep(out: &Path, extra: &[&str]) -> Output {
    let t = tiny();
    let mut a = vec![
        "sweep",
        t.as_str(),
        "--steps",
        STEPS,
        "--set",
        SAMPLE,
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    cavity(&a)
}

#[test]
fn mach_sweep_runs_summarizes_and_skips_on_rerun() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let r = sweep(&out, &["--mach", "0.5,0.6", "--jobs", "2"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let s = summary(&out);
    let pts = s["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    for (p, m) in pts.iter().zip([0.5, 0.6]) {
        assert_eq!(p["value"], m);
        assert_eq!(p["label"], format!("flow.mach={m}"));
        assert_eq!(p["status"], "complete", "{p}");
        assert_eq!(p["action"], "ran");
        let a = &p["analysis"];
        // 101 samples, the first half discarded (the record is shorter than
        // two 20-unit windows): 51 from t = 1.
        assert_eq!(a["samples"], 51, "{a}");
        assert!((a["skip"].as_f64().unwrap() - 1.0).abs() < 1e-9);
        assert!(a["rms"].as_f64().unwrap() > 0.0);
        let peaks = a["peaks"].as_array().unwrap();
        assert!(!peaks.is_empty());
        for k in peaks {
            // St = f L / U with L = 2 D, U = M.
            let (f, st) = (k["freq"].as_f64().unwrap(), k["strouhal"].as_f64().unwrap());
            assert!((st - f * 2.0 / m).abs() < 1e-9 * st, "{k}");
            assert!(k["level_db"].as_f64().unwrap().is_finite());
        }
    }
    // The summary's spectrum is `cavity spectrum` with the same skip.
    let a = &pts[1]["analysis"];
    let skip = a["skip"].as_f64().unwrap().to_string();
    let rec = out.join("flow.mach=0.6/probes.h5");
    let r = cavity(&[
        "spectrum",
        rec.to_str().unwrap(),
        "--json",
        "--peaks",
        "2",
        "--skip",
        &skip,
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let sp: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(sp["rms"], a["rms"]);
    assert_eq!(sp["samples"], a["samples"]);
    let (p1, p2) = (&sp["peaks"], &a["peaks"]);
    assert_eq!(p1.as_array().unwrap().len(), p2.as_array().unwrap().len());
    for (x, y) in p1.as_array().unwrap().iter().zip(p2.as_array().unwrap()) {
        assert_eq!(x["strouhal"], y["strouhal"]);
        assert_eq!(x["level_db"], y["level_db"]);
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("| 0.5 | complete |"), "{md}");
    assert!(md.contains("| 0.6 | complete |"), "{md}");

    // The point ran exactly the case a direct `cavity run` with the same
    // overrides runs: the records are bit-identical.
    let direct = dir.path().join("direct");
    let t = tiny();
    let r = cavity(&[
        "run",
        &t,
        "--set",
        "flow.mach=0.5",
        "--set",
        SAMPLE,
        "--steps",
        STEPS,
        "--out",
        direct.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let a = TimeSeries::read(direct.join("probes.h5")).unwrap();
    let b = TimeSeries::read(out.join("flow.mach=0.5/probes.h5")).unwrap();
    assert_eq!(a.len(), 101);
    assert_eq!(a.y, b.y);
    assert_eq!(a.time, b.time);
    let case = std::fs::read_to_string(out.join("flow.mach=0.5/case.toml")).unwrap();
    assert!(case.contains("mach = 0.5"), "{case}");
    assert!(case.contains("sample_dt = 0.02"), "{case}");

    // Rerun: both points are complete and skipped, their files untouched.
    let stamp = |p: &str| std::fs::metadata(out.join(p)).unwrap().modified().unwrap();
    let before = (
        stamp("flow.mach=0.5/probes.h5"),
        stamp("flow.mach=0.6/log.txt"),
    );
    let r = sweep(&out, &["--mach", "0.5,0.6"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let err = text(&r.stderr);
    assert_eq!(err.matches("skipped (complete)").count(), 2, "{err}");
    assert!(!err.contains("started"), "{err}");
    assert_eq!(
        before,
        (
            stamp("flow.mach=0.5/probes.h5"),
            stamp("flow.mach=0.6/log.txt")
        )
    );
    let s = summary(&out);
    for p in s["points"].as_array().unwrap() {
        assert_eq!(p["action"], "skipped (complete)");
        assert_eq!(p["status"], "complete");
        assert!(p["analysis"]["rms"].as_f64().unwrap() > 0.0);
    }

    // The same directory with a different case is refused.
    let r = cavity(&[
        "sweep",
        &t,
        "--mach",
        "0.5",
        "--steps",
        "100",
        "--set",
        SAMPLE,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    let err = text(&r.stderr);
    assert!(
        err.contains("holds a different case (time.t_end differs"),
        "{err}"
    );
}

#[test]
fn unfinished_point_runs_again_and_failed_point_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let r = sweep(&out, &["--key", "geometry.l_over_d", "--values", "2,2.5"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    // Point 2 marked unfinished (as a killed run leaves it), without a
    // checkpoint: it runs again from the start; point 2.5 is skipped.
    let p = out.join("geometry.l_over_d=2/probes.h5");
    let mut ts = TimeSeries::read(&p).unwrap();
    let full = ts.y.clone();
    ts.meta.status = Some("interrupted at step 100".into());
    ts.write_h5(&p).unwrap();
    let _ = std::fs::remove_file(out.join("geometry.l_over_d=2/checkpoint.h5"));
    // Point 3 fails: its record path is taken by a directory.
    std::fs::create_dir_all(out.join("geometry.l_over_d=3/probes.h5")).unwrap();
    let r = sweep(&out, &["--key", "geometry.l_over_d", "--values", "2,2.5,3"]);
    let err = text(&r.stderr);
    assert!(!r.status.success(), "{err}");
    assert!(err.contains("geometry.l_over_d=2 started again"), "{err}");
    assert!(
        err.contains("geometry.l_over_d=2.5 skipped (complete)"),
        "{err}"
    );
    assert!(err.contains("1 of 3 points failed"), "{err}");
    assert!(err.contains("geometry.l_over_d=3: failed"), "{err}");
    let ts = TimeSeries::read(&p).unwrap();
    assert_eq!(ts.y, full);
    let s = summary(&out);
    let pts = s["points"].as_array().unwrap();
    assert_eq!(pts[0]["status"], "complete");
    assert_eq!(pts[0]["action"], "ran");
    assert_eq!(pts[1]["action"], "skipped (complete)");
    assert!(
        pts[2]["status"].as_str().unwrap().starts_with("failed"),
        "{}",
        pts[2]
    );
    assert!(pts[2]["analysis"].is_null());
    // St scales with L/D at fixed frequency units: St = f L / M.
    let k = &pts[1]["analysis"]["peaks"][0];
    let st = k["strouhal"].as_f64().unwrap();
    assert!((st - k["freq"].as_f64().unwrap() * 2.5 / 0.6).abs() < 1e-9 * st);
}

#[test]
fn bad_input_is_refused_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let o = out.to_str().unwrap();
    let t = tiny();
    let cases: &[(&[&str], &str)] = &[
        (&["--key", "flow.mahc", "--values", "1,2"], "mahc"),
        (&["--key", "geometry", "--values", "1,2"], "is a table"),
        (&["--key", "flow.wall", "--values", "1,2"], "is a string"),
        (&["--mach", "0.4,abc"], "'abc' is not a finite number"),
        (&["--mach", ""], "expected a comma-separated list"),
        (&["--mach", "0.4,,0.5"], "an empty item"),
        (&["--mach", "0.4,0.40"], "repeats the value"),
        (&["--mach", "0.5,1.2"], "flow.mach"),
        (
            &["--mach", "0.5", "--key", "flow.re_theta"],
            "cannot be used with",
        ),
        (&["--key", "flow.re_theta"], "--values"),
        (&[], "--mach"),
        (&["--mach", "0.5", "--jobs", "0"], "--jobs 0"),
        (
            &["--mach", "0.5", "--set", "flow.mach=0.3"],
            "cannot also be set",
        ),
        (&["--mach", "0.5", "--steps", "0"], "--steps 0"),
    ];
    for (extra, want) in cases {
        let mut a = vec!["sweep", t.as_str(), "--out", o];
        a.extend_from_slice(extra);
        let r = cavity(&a);
        let err = text(&r.stderr);
        assert!(!r.status.success(), "{extra:?} succeeded");
        assert!(err.contains(want), "{extra:?}: expected '{want}' in: {err}");
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    let r = cavity(&[
        "sweep",
        "/nonexistent/case.toml",
        "--mach",
        "0.5",
        "--out",
        o,
    ]);
    assert!(!r.status.success());
    assert!(text(&r.stderr).contains("/nonexistent/case.toml"));
    assert!(!out.exists());
}

#[test]
fn emitted_slurm_array_runs_its_tasks_and_summarizes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let sl = dir.path().join("slurm");
    let r = sweep(
        &out,
        &[
            "--mach",
            "0.5,0.6",
            "--emit-slurm",
            sl.to_str().unwrap(),
            "--slurm-cpus",
            "4",
            "--slurm-time",
            "01:30:00",
        ],
    );
    assert!(r.status.success(), "{}", text(&r.stderr));
    let script = std::fs::read_to_string(sl.join("sweep.sbatch")).unwrap();
    for line in [
        "#SBATCH --array=0-1",
        "#SBATCH --cpus-per-task=4",
        "#SBATCH --time=01:30:00",
        "#SBATCH --job-name=cavity-tiny-flow.mach",
        "#SBATCH --output=",
    ] {
        assert!(script.contains(line), "{line} missing in:\n{script}");
    }
    let cmds = std::fs::read_to_string(sl.join("commands.txt")).unwrap();
    assert_eq!(cmds.lines().count(), 2);
    assert!(cmds.lines().all(|l| l.contains(" run ")), "{cmds}");
    // Prepared, not run.
    assert!(out.join("flow.mach=0.6/case.toml").exists());
    assert!(!out.join("flow.mach=0.6/probes.h5").exists());

    let task = |id: &str| {
        Command::new("bash")
            .arg(sl.join("sweep.sbatch"))
            .env("SLURM_ARRAY_TASK_ID", id)
            .env("SLURM_CPUS_PER_TASK", "1")
            .output()
            .unwrap()
    };
    let summarize = || {
        Command::new("bash")
            .arg(sl.join("summarize.sh"))
            .output()
            .unwrap()
    };
    let r = task("0");
    assert!(r.status.success(), "{}{}", text(&r.stdout), text(&r.stderr));
    // Before task 1 has run, the summary says which index is missing.
    let r = summarize();
    assert!(!r.status.success());
    assert!(
        text(&r.stderr).contains("array indices 1"),
        "{}",
        text(&r.stderr)
    );
    let r = task("1");
    assert!(r.status.success(), "{}{}", text(&r.stdout), text(&r.stderr));
    let r = task("2");
    assert!(!r.status.success());
    assert!(text(&r.stderr).contains("no command for array task 2"));
    let r = summarize();
    assert!(r.status.success(), "{}", text(&r.stderr));
    let s = summary(&out);
    let pts = s["points"].as_array().unwrap();
    assert_eq!(pts.len(), 2);
    assert!(pts.iter().all(|p| p["status"] == "complete"), "{s}");
    // The array task ran the same point as a local sweep would: 101 samples.
    let ts = TimeSeries::read(out.join("flow.mach=0.6/probes.h5")).unwrap();
    assert_eq!(ts.len(), 101);
    let log = std::fs::read_to_string(out.join("flow.mach=0.6/log.txt")).unwrap();
    assert!(log.contains("# slurm task 1:"), "{log}");
}

/// The children of a process (Linux /proc).
fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|s| s.parse().ok())
        .collect()
}

#[test]
fn a_killed_point_restarts_from_its_checkpoint_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sw");
    let t = tiny();
    // 1500 steps (about 5 s here), a checkpoint every 20 steps.
    let args = [
        "sweep",
        t.as_str(),
        "--mach",
        "0.6",
        "--steps",
        "1500",
        "--set",
        "output.checkpoint_dt=0.2",
        "--out",
        out.to_str().unwrap(),
    ];
    let sweep = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(args)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let point = out.join("flow.mach=0.6");
    let t0 = std::time::Instant::now();
    while !point.join("checkpoint.h5").exists() && t0.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    std::thread::sleep(std::time::Duration::from_millis(200));
    // Kill the point's run, not the sweep: the sweep reports it.
    let kids = children(sweep.id());
    assert_eq!(kids.len(), 1, "the sweep runs one child: {kids:?}");
    let kill = Command::new("kill")
        .args(["-TERM", &kids[0].to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let r = sweep.wait_with_output().unwrap();
    let err = text(&r.stderr);
    assert!(!r.status.success(), "{err}");
    assert!(err.contains("1 of 1 points failed"), "{err}");
    assert!(err.contains("interrupted at step"), "{err}");
    let s = summary(&out);
    let st = s["points"][0]["status"].as_str().unwrap().to_string();
    assert!(
        st.starts_with("failed") && st.contains("interrupted at step"),
        "{st}"
    );

    // The rerun restarts the point from its checkpoint and finishes it.
    let r = cavity(&args);
    let err = text(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(
        err.contains("flow.mach=0.6 restarted from its checkpoint"),
        "{err}"
    );
    let s = summary(&out);
    assert_eq!(s["points"][0]["status"], "complete");
    assert_eq!(s["points"][0]["action"], "restarted");
    let log = std::fs::read_to_string(point.join("log.txt")).unwrap();
    assert!(log.contains("--restart"), "{log}");

    // Killed + restarted equals one uninterrupted run of the same case.
    let direct = dir.path().join("direct");
    let r = cavity(&[
        "run",
        point.join("case.toml").to_str().unwrap(),
        "--out",
        direct.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let a = TimeSeries::read(direct.join("probes.h5")).unwrap();
    let b = TimeSeries::read(point.join("probes.h5")).unwrap();
    assert_eq!(a.len(), 1500 / 5 + 1);
    assert_eq!(a.y, b.y);
    assert_eq!(a.time, b.time);
}
