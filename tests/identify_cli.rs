//! End-to-end tests of `cavity identify` on records the tests generate.

mod common;
use cavity_control::TimeSeries;
use ndarray::Array2;
use std::path::Path;
use std::process::Command;

fn cavity(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Closed loop: unstable plant x+ = 1.1 x + u (plus a stable mode), y = x,
/// controller uf = 0.4 xc, xc+ = 0.3 xc + y; u = uw - uf.
fn closed_loop_record(n: usize) -> TimeSeries {
    let uw = cavity_control::signals::white_noise(n, 1.0, None, 0.01, 3);
    let nz = cavity_control::signals::white_noise(n, 0.01, None, 0.01, 4);
    let (mut x1, mut x2, mut xc) = (0.0, 0.0, 0.0);
    let mut y = Array2::zeros((n, 1));
    let mut uwm = Array2::zeros((n, 1));
    let mut ufm = Array2::zeros((n, 1));
    for k in 0..n {
        let yk = x1 + 0.3 * x2 + nz[k];
        let uf = 0.4 * xc;
        let u = uw[k] - uf;
        y[[k, 0]] = yk;
        uwm[[k, 0]] = uw[k];
        ufm[[k, 0]] = uf;
        xc = 0.3 * xc + yk;
        x1 = 1.1 * x1 + u;
        x2 = 0.5 * x2 + u;
    }
    TimeSeries::closed_loop(0.01, y, uwm, ufm).unwrap()
}

#[test]
fn ocid_finds_the_unstable_pole_and_writes_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("cl.h5");
    closed_loop_record(8000).write_h5(&data).unwrap();
    let model = dir.path().join("m.h5");
    let png = dir.path().join("hsv.png");
    let (ok, out, err) = cavity(&[
        "identify",
        data.to_str().unwrap(),
        "--order",
        "2",
        "--observer-order",
        "30",
        "--markov",
        "60",
        "--out",
        model.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(j["order"], 2);
    assert_eq!(j["method"], "ocid");
    assert!((j["dt"].as_f64().unwrap() - 0.01).abs() < 1e-15);
    let poles: Vec<(f64, f64)> = j["poles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
        .collect();
    let best = |z: f64| {
        poles
            .iter()
            .map(|p| ((p.0 - z).powi(2) + p.1.powi(2)).sqrt())
            .fold(f64::MAX, f64::min)
    };
    assert!(best(1.1) < 0.011 && best(0.5) < 0.005, "{poles:?}");
    assert!(j["hinf_bound"].as_f64().unwrap() >= 0.0);
    assert!(j["hankel_singular_values"].as_array().unwrap().len() > 2);
    let m = cavity_control::model_io::ModelFile::read(&model).unwrap();
    assert_eq!(m.sys.n_states(), 2);
    assert_eq!(m.markov.dim(), (61, 1, 1));
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
}

fn expect_error(dir: &Path, data: &Path, extra: &[&str], needle: &str) {
    let model = dir.join("never.h5");
    let mut args = vec![
        "identify",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let (ok, _, err) = cavity(&args);
    assert!(!ok, "should fail: {args:?}");
    assert!(err.contains(needle), "expected '{needle}' in: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(!model.exists(), "no output file may be left behind");
}

#[test]
fn bad_input_gets_a_clear_error_and_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let good = closed_loop_record(3000);

    let mut nan = good.clone();
    nan.y[[17, 0]] = f64::NAN;
    let p = d.join("nan.h5");
    // write_h5 does not validate, so a file with a NaN can be made.
    nan.write_h5(&p).unwrap();
    expect_error(d, &p, &["--order", "2"], "NaN");

    // Mismatched lengths: y shorter than u.
    let p = d.join("short_y.h5");
    {
        let f = hdf5::File::create(&p).unwrap();
        f.new_attr::<f64>()
            .create("dt")
            .unwrap()
            .write_scalar(&0.01)
            .unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::<f64>::zeros(100))
            .create("y")
            .unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::<f64>::ones(90))
            .create("u")
            .unwrap();
    }
    expect_error(d, &p, &["--order", "2"], "mismatched lengths");

    let p = d.join("short.h5");
    closed_loop_record(100).write_h5(&p).unwrap();
    expect_error(
        d,
        &p,
        &["--order", "2", "--observer-order", "60"],
        "too short",
    );

    let p = d.join("const.h5");
    let n = 500;
    TimeSeries::new(
        0.01,
        Array2::from_shape_fn((n, 1), |(k, _)| (k as f64).sin()),
        Array2::from_elem((n, 1), 1.5),
    )
    .unwrap()
    .write_h5(&p)
    .unwrap();
    expect_error(d, &p, &["--order", "2"], "constant");

    // Order above the numerical rank: a noise-free first-order system.
    let p = d.join("first.h5");
    let u = cavity_control::signals::white_noise(n, 1.0, None, 0.01, 9);
    let mut y = Array2::zeros((n, 1));
    let mut x = 0.0;
    for k in 0..n {
        y[[k, 0]] = x;
        x = 0.5 * x + u[k];
    }
    TimeSeries::new(0.01, y, Array2::from_shape_vec((n, 1), u).unwrap())
        .unwrap()
        .write_h5(&p)
        .unwrap();
    expect_error(
        d,
        &p,
        &["--order", "8", "--observer-order", "10", "--markov", "40"],
        "numerical rank",
    );

    let p = d.join("nodt.h5");
    {
        let f = hdf5::File::create(&p).unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::<f64>::zeros(10))
            .create("y")
            .unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::<f64>::ones(10))
            .create("u")
            .unwrap();
    }
    expect_error(d, &p, &["--order", "2"], "'dt'");
    let p = d.join("noy.h5");
    {
        let f = hdf5::File::create(&p).unwrap();
        f.new_attr::<f64>()
            .create("dt")
            .unwrap()
            .write_scalar(&0.01)
            .unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::Array1::<f64>::ones(10))
            .create("u")
            .unwrap();
    }
    expect_error(d, &p, &["--order", "2"], "'y'");

    let p = d.join("bad.csv");
    std::fs::write(&p, "time,pressure,u\n0,1,2\n1,2,3\n").unwrap();
    expect_error(d, &p, &["--order", "2"], "bad CSV header");

    let p = d.join("ok.h5");
    good.write_h5(&p).unwrap();
    expect_error(d, &p, &[], "--order");
    // The memory budget is checked on the part fitted, before the fit.
    expect_error(
        d,
        &p,
        &["--order", "2", "--max-memory", "1k"],
        "refused before allocating",
    );
}

/// `--outputs` picks the sensor column of a many-probe record and `--skip`
/// leaves out a start transient; the model records the mean it removed
/// (`y_mean`), and `cavity design` hands it on as the controller's
/// `y_offset`, which the loop subtracts (a cavity sensor reads the absolute
/// pressure, about 1/gamma).
#[test]
fn outputs_and_skip_select_the_fit_and_the_operating_point_reaches_the_controller() {
    let dir = tempfile::tempdir().unwrap();
    let base = closed_loop_record(8000);
    let n = base.y.nrows();
    let mut y = Array2::zeros((n, 2));
    for k in 0..n {
        // Column 0: a second probe (junk); column 1: the sensor + 0.7.
        y[[k, 0]] = (k as f64 * 0.37).sin();
        y[[k, 1]] = base.y[[k, 0]] + 0.7;
    }
    // A wild start the fit must not see.
    for k in 0..50 {
        y[[k, 1]] += 100.0;
    }
    let two = TimeSeries::closed_loop(0.01, y, base.uw.clone().unwrap(), base.uf.clone().unwrap())
        .unwrap();
    let data = dir.path().join("two.h5");
    two.write_h5(&data).unwrap();
    let model = dir.path().join("m.h5");
    let args = |extra: &[&str]| {
        let mut a = vec![
            "identify",
            data.to_str().unwrap(),
            "--order",
            "2",
            "--observer-order",
            "30",
            "--markov",
            "60",
            "--json",
        ];
        a.extend_from_slice(extra);
        a.iter().map(|s| s.to_string()).collect::<Vec<_>>()
    };
    let run = |extra: &[&str]| {
        let a = args(extra);
        let r: Vec<&str> = a.iter().map(String::as_str).collect();
        cavity(&r)
    };
    let (ok, out, err) = run(&[
        "--outputs",
        "1",
        "--skip",
        "0.5",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let near_unstable = j["poles"]
        .as_array()
        .unwrap()
        .iter()
        .any(|p| (p[0].as_f64().unwrap() - 1.1).abs() < 0.011);
    assert!(near_unstable, "{j}");
    let m = cavity_control::model_io::ModelFile::read(&model).unwrap();
    assert_eq!(m.sys.n_outputs(), 1);
    let y_mean: f64 = m.meta.y_mean.as_ref().unwrap()[0];
    let tail: Vec<f64> = (50..n).map(|k| base.y[[k, 0]] + 0.7).collect();
    let expect = tail.iter().sum::<f64>() / tail.len() as f64;
    assert!((y_mean - expect).abs() < 1e-12, "{y_mean} vs {expect}");
    // Without --skip the wild start ruins the fit's mean (the check can fail).
    let (ok, _, err) = run(&[
        "--outputs",
        "1",
        "--out",
        dir.path().join("m2.h5").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let m2 = cavity_control::model_io::ModelFile::read(dir.path().join("m2.h5")).unwrap();
    let y2: f64 = m2.meta.y_mean.as_ref().unwrap()[0];
    assert!((y2 - expect).abs() > 0.5, "{y2}");

    let ctrl = dir.path().join("c.h5");
    let out = Command::new(env!("CARGO_BIN_EXE_cavity"))
        .args([
            "design",
            model.to_str().unwrap(),
            "--qu",
            "0.1",
            "--noise-var",
            "0.01",
            "--out",
            ctrl.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cf = cavity_control::controller_io::ControllerFile::read(&ctrl).unwrap();
    let off: f64 = cf.meta.y_offset.as_ref().unwrap()[0];
    assert_eq!(off.to_bits(), y_mean.to_bits());

    // A column that does not exist.
    let (ok, _, err) = run(&["--outputs", "2"]);
    assert!(!ok);
    assert!(
        err.contains("--outputs") && err.contains("column 2"),
        "{err}"
    );
    let (ok, _, err) = run(&["--skip=-1"]);
    assert!(!ok);
    assert!(err.contains("--skip"), "{err}");
}

#[test]
fn a_diverged_record_is_refused_with_its_row() {
    // A loop that blew up records values the regressions cannot square
    // (seen: 1e294, and OCID failed with "SVD did not converge").
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("div.csv");
    let mut text = String::from("time,y,uw,uf\n");
    for k in 0..400 {
        let y = if k > 50 { 1e200 } else { 0.01 * k as f64 };
        let uw = if k % 3 == 0 { -1.0 } else { 1.0 };
        text.push_str(&format!("{},{y:e},{uw},0\n", k as f64 * 0.01));
    }
    std::fs::write(&csv, text).unwrap();
    let out = dir.path().join("m.h5");
    let o = common::cavity(&[
        "identify",
        csv.to_str().unwrap(),
        "--order",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("y reaches 1.000e200 at row 51: the recorded loop diverged"),
        "{err}"
    );
    assert!(!out.exists());
}

/// With no --observer-order the record chooses it (held-out prediction),
/// and the report says so: the horizons tried, the held-out figures. A
/// short observer given on a noisy record gets a warning.
#[test]
fn the_record_chooses_the_observer_order_and_the_report_validates() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("cl.h5");
    closed_loop_record(6000).write_h5(&data).unwrap();
    let model = dir.path().join("m.h5");
    let (ok, out, err) = cavity(&[
        "identify",
        data.to_str().unwrap(),
        "--order",
        "2",
        "--markov",
        "60",
        "--json",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["observer_order_rule"], "held-out prediction", "{out}");
    let tried: Vec<u64> = j["observer_order_candidates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["observer_order"].as_u64().unwrap())
        .collect();
    // From the deadbeat minimum 2 up to K = 60, K itself among them.
    assert_eq!(tried.first(), Some(&2), "{tried:?}");
    assert_eq!(tried.last(), Some(&60), "{tried:?}");
    assert!(tried.contains(&j["observer_order"].as_u64().unwrap()));
    let v = &j["validation"];
    assert_eq!(v["held_out_samples"], 1500, "{v}");
    // Sensor noise 0.01 on a closed loop whose y has std ~0.1-0.3: the
    // held-out one-step fits are high but not exact (measured 9x%).
    let fit = v["observer_one_step_fit_percent"].as_f64().unwrap();
    assert!(fit > 80.0 && fit < 99.9, "{v}");
    assert!(
        v["model_one_step_fit_percent"].as_f64().unwrap() > 80.0,
        "{v}"
    );
    assert!(j["warnings"].as_array().unwrap().is_empty(), "{out}");

    let (ok, _, err) = cavity(&[
        "identify",
        data.to_str().unwrap(),
        "--order",
        "2",
        "--markov",
        "60",
        "--observer-order",
        "5",
        "--out",
        model.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning: observer order 5 is short against K = 60 on a noisy record"),
        "{err}"
    );
}
