//! `cavity run` on the tiny case and `cavity spectrum` on records: the output
//! layout, its attributes, overrides, and clean failures on bad input.

use cavity_control::TimeSeries;
use ndarray::Array2;

mod common;
use common::{cavity, root, text};

#[test]
fn tiny_run_writes_the_probe_record() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let case = root().join("cases/tiny.toml");
    // 40 steps: 8 samples of 5 steps each after the one at t = 0.
    let out = cavity(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--steps",
        "40",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ts = TimeSeries::read(out_dir.join("probes.h5")).unwrap();
    let spp = {
        let c = cavity(&["check", "--json", case.to_str().unwrap()]);
        let v: serde_json::Value = serde_json::from_slice(&c.stdout).unwrap();
        v["derived"]["steps_per_sample"].as_u64().unwrap() as usize
    };
    assert_eq!(ts.len(), 40 / spp + 1);
    assert!((ts.dt - 0.05).abs() < 1e-15, "dt = {}", ts.dt);
    for (k, t) in ts.time.iter().enumerate() {
        assert!((t - k as f64 * 0.05).abs() < 1e-9, "time[{k}] = {t}");
    }
    assert!(ts.n_outputs() >= 1);
    assert_eq!(ts.n_inputs(), 1);
    assert!(ts.u.iter().all(|&u| u == 0.0));
    // The sensor starts at the ambient pressure 1/gamma and stays near it.
    for &p in ts.y.column(0) {
        assert!((p - 1.0 / 1.4).abs() < 0.05, "sensor pressure {p}");
    }
    assert!(ts.meta.units.as_deref().unwrap().contains("lengths by D"));
    assert!(ts.meta.case.as_deref().unwrap().contains("re_theta = 56.8"));
    assert!(ts.meta.program.as_deref().unwrap().starts_with("cavity "));
    assert_eq!(ts.meta.status.as_deref().unwrap(), "complete");
    // No [control] table: the open-loop layout, no uw / uf.
    assert!(!ts.is_closed_loop());
    // The effective case is written beside the record, and a checkpoint of
    // the final state.
    let case_text = std::fs::read_to_string(out_dir.join("case.toml")).unwrap();
    assert_eq!(case_text, std::fs::read_to_string(&case).unwrap());
    assert!(out_dir.join("checkpoint.h5").exists());
}

#[test]
fn set_is_applied_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let case = root().join("cases/tiny.toml");
    let out = cavity(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
        "--steps",
        "10",
        "--set",
        "time.sample_dt=0.02",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ts = TimeSeries::read(dir.path().join("probes.h5")).unwrap();
    assert!((ts.dt - 0.02).abs() < 1e-15, "dt = {}", ts.dt);
    let c = &ts.meta.case.as_deref().unwrap();
    assert!(
        c.contains("--set time.sample_dt=0.02") && c.contains("sample_dt = 0.02"),
        "{c}"
    );
}

#[test]
fn bad_input_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("out");
    let bad = root().join("tests/bad_cases/mach_supersonic.toml");
    let out = cavity(&[
        "run",
        bad.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("flow.mach"),
        "{}",
        text(&out.stderr)
    );
    assert!(!out_dir.exists(), "a failed run left {}", out_dir.display());
    let out = cavity(&[
        "run",
        root().join("cases/tiny.toml").to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--set",
        "grid.nx_cavity=3",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("grid.nx_cavity"),
        "{}",
        text(&out.stderr)
    );
    assert!(!out_dir.exists());
}

/// A synthetic sensor record with two tones and the case attribute.
fn synthetic(path: &std::path::Path, with_case: bool) -> (f64, f64) {
    let dt = 0.1;
    let n = 8192;
    // St = f L / U with L = 2, U = 0.6: St 0.40 -> f = 0.12, St 0.70 -> f = 0.21.
    let (f1, f2) = (0.12, 0.21);
    let y = Array2::from_shape_fn((n, 1), |(k, _)| {
        let t = k as f64 * dt;
        1.0 / 1.4
            + 1e-2 * (2.0 * std::f64::consts::PI * f1 * t).sin()
            + 3e-3 * (2.0 * std::f64::consts::PI * f2 * t + 0.3).sin()
    });
    let mut ts = TimeSeries::new(dt, y, Array2::zeros((n, 1))).unwrap();
    if with_case {
        ts.meta.case = Some("[flow]\nmach = 0.6\n[geometry]\nl_over_d = 2.0\n".into());
    }
    ts.write_h5(path).unwrap();
    (0.40, 0.70)
}

#[test]
fn spectrum_finds_the_two_tones() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rec.h5");
    let (st1, st2) = synthetic(&p, true);
    let png = dir.path().join("psd.png");
    let out = cavity(&[
        "spectrum",
        p.to_str().unwrap(),
        "--json",
        "--skip",
        "10",
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let res = v["strouhal_resolution"].as_f64().unwrap();
    let peaks = v["peaks"].as_array().unwrap();
    let st = |k: usize| peaks[k]["strouhal"].as_f64().unwrap();
    // Strongest first; the parabolic refinement puts each within a tenth of
    // a bin of the tone (measured with 2048-sample segments: 0.01 and 0.001
    // bins).
    assert!(
        (st(0) - st1).abs() <= 0.1 * res,
        "{} vs {st1} (bin {res})",
        st(0)
    );
    assert!(
        (st(1) - st2).abs() <= 0.1 * res,
        "{} vs {st2} (bin {res})",
        st(1)
    );
    // Amplitudes 1e-2 and 3e-3: the peaks differ by about 20 log10(10/3) = 10.5 dB
    // (same window for both; the tones fall at different places in their bins).
    let gap = peaks[0]["level_db"].as_f64().unwrap() - peaks[1]["level_db"].as_f64().unwrap();
    assert!((gap - 10.46).abs() < 2.0, "level gap {gap} dB");
    // RMS of the tones: sqrt((1e-4 + 9e-6) / 2)
    let rms = v["rms"].as_f64().unwrap();
    assert!((rms - (1.09e-4f64 / 2.0).sqrt()).abs() < 1e-4, "{rms}");
    assert_eq!(v["samples"].as_u64().unwrap(), 8192 - 100);
    assert!(
        std::fs::metadata(&png).unwrap().len() > 1000,
        "no plot written"
    );
}

#[test]
fn spectrum_without_a_case_is_in_hz_unless_mach_and_length_are_given() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rec.h5");
    synthetic(&p, false);
    // Issue 14: a record without a case (a lab's) needed --mach; now its
    // frequencies are in Hz.
    let out = cavity(&["spectrum", p.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["freq_unit"], "Hz");
    let out = cavity(&["spectrum", p.to_str().unwrap(), "--mach", "0.6"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("pass --l-over-d"),
        "{}",
        text(&out.stderr)
    );
    let out = cavity(&[
        "spectrum",
        p.to_str().unwrap(),
        "--mach",
        "0.6",
        "--l-over-d",
        "2",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("St = fL/U"));
    let out = cavity(&[
        "spectrum",
        p.to_str().unwrap(),
        "--mach",
        "0.6",
        "--l-over-d",
        "2",
        "--skip",
        "1e6",
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("--skip"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn spectrum_dates_the_limit_cycle() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("growth.h5");
    let dt = 0.1;
    let n = 6000;
    // Amplitude ramps linearly to saturation at t = 300, then holds.
    let y = Array2::from_shape_fn((n, 1), |(k, _)| {
        let t = k as f64 * dt;
        (t / 300.0).min(1.0) * (2.0 * std::f64::consts::PI * 0.12 * t).sin()
    });
    let mut ts = TimeSeries::new(dt, y, Array2::zeros((n, 1))).unwrap();
    ts.meta.case = Some("[flow]\nmach = 0.6\n[geometry]\nl_over_d = 2.0\n".into());
    ts.write_h5(&p).unwrap();
    let out = cavity(&["spectrum", p.to_str().unwrap(), "--json", "--skip", "auto"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // A 20-unit window ending at t has mean amplitude (t - 10)/300, which
    // reaches 0.9 at t = 280; the 2-unit search stride and the sine's
    // partial periods in the window move it by a few units.
    let t_lc = v["t_limit_cycle"].as_f64().unwrap();
    assert!((t_lc - 280.0).abs() < 6.0, "t_lc = {t_lc}");
    assert_eq!(v["skip"].as_f64().unwrap(), t_lc);
    // After the skip the record is the saturated sine: rms = 1/sqrt 2 (to
    // within the last 10% of the ramp kept in the window).
    let rms = v["rms"].as_f64().unwrap();
    assert!((rms - 0.5f64.sqrt()).abs() < 0.02, "{rms}");
}

#[test]
fn rijke_case_runs_the_tube_and_reports_hz() {
    let dir = tempfile::tempdir().unwrap();
    let case = root().join("cases/rijke-890.toml");
    let out = cavity(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        dir.path().to_str().unwrap(),
        "--steps",
        "4000",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let p = dir.path().join("probes.h5");
    let ts = TimeSeries::read(&p).unwrap();
    // One sample per step, at every step boundary 0..=4000 (the DNS's
    // convention: a sample at the start and at the end).
    assert_eq!(ts.len(), 4001);
    assert!(ts.meta.units.as_deref().unwrap().starts_with("SI"));
    assert!(
        ts.meta
            .case
            .as_deref()
            .unwrap()
            .contains("plant = \"rijke\"")
    );
    let out = cavity(&["spectrum", p.to_str().unwrap(), "--json", "--skip", "0.3"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["peaks"][0]["strouhal"].is_null());
    // The 890 mm tube's limit cycle is at 226.95 Hz (solver/src/rijke/mod.rs
    // table); the refined Welch peak is well inside one 4.9 Hz bin of it.
    let f = v["peaks"][0]["freq"].as_f64().unwrap();
    let res = v["freq_resolution"].as_f64().unwrap();
    assert!((f - 226.95).abs() < 0.5 * res, "f = {f}, bin {res}");
}

/// The Rijke tube in the same `[control]` loop as the DNS: the hand-tuned
/// phase shift of the Section 5 chain (0.02 V/Pa, 2 samples), switched on at
/// t = 1 s on the 890 mm tube's limit cycle, brings it down to the noise.
#[test]
fn rijke_case_runs_a_phase_shift_feedback_and_is_stabilized() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(root().join("cases/rijke-890.toml")).unwrap();
    let case = dir.path().join("ps.toml");
    std::fs::write(
        &case,
        format!(
            "{}\n[control.feedback]\nkind = \"phase_shift\"\ngain = 0.02\ndelay = 2.0\nt_on = 1.0\n",
            base.replace("t_end = 1.0 ", "t_end = 2.0 ")
        ),
    )
    .unwrap();
    let out_dir = dir.path().join("out");
    let out = cavity(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let ts = TimeSeries::read(out_dir.join("probes.h5")).unwrap();
    assert!(ts.is_closed_loop());
    assert_eq!(ts.len(), 10001);
    let rms = |t0: f64, t1: f64| {
        let v: Vec<f64> = (0..ts.len())
            .filter(|&k| ts.time[k] >= t0 && ts.time[k] < t1)
            .map(|k| ts.y[[k, 0]])
            .collect();
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    };
    let (limit_cycle, controlled) = (rms(0.5, 1.0), rms(1.5, 2.0));
    eprintln!("rms limit cycle {limit_cycle:.4e} Pa, controlled {controlled:.4e} Pa");
    // The feedback acts: uf is zero before t_on and not after.
    let uf = ts.uf.as_ref().expect("a closed-loop record has uf");
    let uf_on = (0..ts.len())
        .filter(|&k| ts.time[k] >= 1.0)
        .any(|k| uf[[k, 0]] != 0.0);
    let uf_off = (0..ts.len())
        .filter(|&k| ts.time[k] < 1.0)
        .all(|k| uf[[k, 0]] == 0.0);
    assert!(uf_on && uf_off);
    // Measured: 132 Pa -> 0.246 Pa rms (ratio 1.9e-3, 54.6 dB); without the
    // feedback the ratio is about 1. 1e-2 (40 dB) leaves room for round-off.
    assert!(
        controlled < 1e-2 * limit_cycle,
        "limit cycle {limit_cycle:e} Pa rms, controlled {controlled:e}"
    );
}

/// Issue 14, item 10: a record can be read while its run is writing it
/// (the run holds libhdf5's write lock; the project's readers do not ask
/// for one). `cavity spectrum` and the library reader both take the rows
/// flushed so far (at each checkpoint), and the run goes on unharmed.
#[test]
fn spectrum_reads_the_record_of_a_running_case() {
    use std::process::{Command, Stdio};
    use std::time::{Duration, Instant};
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("live");
    let case = root().join("cases/tiny.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args([
            "run",
            case.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--set",
            "time.t_end=1e5",
            "--set",
            "output.checkpoint_dt=2.0",
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let rec = out_dir.join("probes.h5");
    // Wait for a few flushed checkpoints' worth of rows (the tiny case runs
    // about 500 steps/s, a checkpoint every 190 steps).
    let t0 = Instant::now();
    let rows = loop {
        let n = TimeSeries::read(&rec).map(|ts| ts.len()).unwrap_or(0);
        if n >= 200 || t0.elapsed() > Duration::from_secs(120) {
            break n;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let out = cavity(&["spectrum", rec.to_str().unwrap(), "--json"]);
    let still_running = child.try_wait().unwrap().is_none();
    // SIGTERM: the run checkpoints, flushes and seals its record.
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let _ = child.wait();
    assert!(rows >= 200, "only {rows} rows flushed in 120 s");
    assert!(still_running, "the run ended before the live read");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["samples"].as_u64().unwrap() >= rows as u64, "{v}");
    // The run, read under it, stopped cleanly and its record is whole.
    let ts = TimeSeries::read(&rec).unwrap();
    assert!(
        ts.meta
            .status
            .as_deref()
            .unwrap()
            .starts_with("interrupted at step"),
        "{:?}",
        ts.meta.status.as_deref().unwrap()
    );
    assert!(ts.len() >= rows);
}
