//! Reads of a record while its run flushes it every 3 steps: 1,000 reads
//! through the library's reader, `cavity spectrum` and `cavity validate`
//! (as processes), and the h5py recipe of the user guide when h5py is
//! installed. Every read succeeds and sees datasets of one length, never
//! shorter than the read before (the record is replaced whole at each
//! flush).

use cavity_control::TimeSeries;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{root, text};

/// The tiny case with noise forcing (so that a model can be identified),
/// a checkpoint, and so a flush, every 3 steps.
fn case(dir: &Path) -> std::path::PathBuf {
    let tiny = std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap();
    let base = tiny.split("[time]").next().unwrap().to_string();
    let p = dir.join("case.toml");
    std::fs::write(
        &p,
        format!(
            "{base}[time]\nt_end = 4.0\nsample_dt = 0.03\n\n[output]\ncheck_every = 10\n\
             checkpoint_dt = 0.03\n\n[control.forcing]\namplitude = 1.0\ncomponents = \
             [{{ kind = \"white_noise\", std = 0.005, seed = 5, duration = 100.0 }}]\n"
        ),
    )
    .unwrap();
    p
}

fn cavity() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cavity"));
    c.env("RAYON_NUM_THREADS", "1");
    c
}

/// The h5py recipe of docs/user-guide.md, `n` reads, printing each read's
/// dataset lengths (or the error) one line per read.
const H5PY: &str = r#"
import sys, h5py
path, n = sys.argv[1], int(sys.argv[2])
for _ in range(n):
    try:
        with h5py.File(path, "r", locking=False) as f:
            lengths = {k: f[k].shape[0] for k in ("time", "y", "u", "uw", "uf")}
            status = f.attrs["status"]
        print(" ".join(str(v) for v in lengths.values()))
    except Exception as e:
        print("ERROR", repr(e))
"#;

fn h5py() -> Option<String> {
    for py in [
        root().join("target/python-example-venv/bin/python"),
        "python3".into(),
    ] {
        let ok = Command::new(&py)
            .args(["-c", "import h5py"])
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if ok {
            return Some(py.display().to_string());
        }
    }
    None
}

#[test]
fn reads_of_a_running_record_are_whole() {
    let dir = tempfile::tempdir().unwrap();
    let case = case(dir.path());
    // A model of this flow for `validate` (from a straight run).
    let first = dir.path().join("first");
    let out = cavity()
        .arg("run")
        .arg(&case)
        .arg("--out")
        .arg(&first)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let model = dir.path().join("m.h5");
    let out = cavity()
        .arg("identify")
        .arg(first.join("probes.h5"))
        .args([
            "--order",
            "4",
            "--observer-order",
            "10",
            "--markov",
            "30",
            "--out",
        ])
        .arg(&model)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));

    let live = dir.path().join("live");
    let rec = live.join("probes.h5");
    let mut child = cavity()
        .arg("run")
        .arg(&case)
        .arg("--out")
        .arg(&live)
        .args(["--steps", "100000000"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    // 200 rows before the first read: `validate`'s whiteness test refuses a
    // record of fewer residuals than 4 x its 25 lags (on a quiet machine the
    // reads began at 100 rows and validate refused 91 and 98 residuals: a
    // refusal of a short record, not a torn one).
    while TimeSeries::read(&rec).map_or(0, |t| t.len()) < 200 {
        assert!(t0.elapsed() < Duration::from_secs(60), "no rows after 60 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut errors = Vec::new();
    let mut last = 0;
    let mut lengths = std::collections::BTreeSet::new();
    for i in 0..1000 {
        match TimeSeries::read(&rec) {
            Ok(ts) => {
                let n = ts.time.len();
                let cols = [ts.y.nrows(), ts.u.nrows()];
                let loops = [
                    ts.uw.as_ref().map(|a| a.nrows()),
                    ts.uf.as_ref().map(|a| a.nrows()),
                ];
                if cols.iter().any(|&c| c != n) || loops.iter().any(|c| *c != Some(n)) {
                    errors.push(format!("read {i}: lengths {n} {cols:?} {loops:?}"));
                }
                if n < last {
                    errors.push(format!("read {i}: {n} rows after {last}"));
                }
                last = n;
                lengths.insert(n);
            }
            Err(e) => errors.push(format!("read {i}: {e:#}")),
        }
        if i % 10 == 0 {
            let mut c = cavity();
            c.arg("spectrum").arg(&rec).args(["--json", "--skip", "0"]);
            if i % 20 == 0 {
                c = cavity();
                c.arg("validate")
                    .arg(&model)
                    .arg(&rec)
                    .args(["--segment", "32"]);
            }
            let out = c.output().unwrap();
            if !out.status.success() {
                errors.push(format!("{c:?}: {}", text(&out.stderr)));
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let h5py_errors = match h5py() {
        Some(py) => {
            let out = Command::new(py)
                .args(["-c", H5PY])
                .arg(&rec)
                .arg("1000")
                .output()
                .unwrap();
            assert!(out.status.success(), "{}", text(&out.stderr));
            let lines = text(&out.stdout);
            let bad: Vec<&str> = lines
                .lines()
                .filter(|l| {
                    let v: Vec<&str> = l.split(' ').collect();
                    l.starts_with("ERROR") || v.iter().any(|x| *x != v[0])
                })
                .collect();
            assert_eq!(lines.lines().count(), 1000);
            Some(bad.len())
        }
        None => {
            eprintln!(
                "live reads: h5py is not installed (python3 -c 'import h5py' fails, and there is \
                 no target/python-example-venv): the h5py part is skipped"
            );
            None
        }
    };
    let still_running = child.try_wait().unwrap().is_none();
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let _ = child.wait();
    assert!(still_running, "the run ended before the reads did");
    eprintln!(
        "live reads: 1000 library reads ({} distinct lengths, up to {last} rows), 50 spectrum and \
         50 validate runs: {} errors; h5py: {}",
        lengths.len(),
        errors.len(),
        h5py_errors.map_or("skipped".into(), |n| format!(
            "1000 reads, {n} torn or failed"
        ))
    );
    assert!(errors.is_empty(), "{errors:#?}");
    assert_eq!(h5py_errors.unwrap_or(0), 0);
    assert!(
        lengths.len() > 3,
        "the record grew during the reads: {lengths:?}"
    );
}
