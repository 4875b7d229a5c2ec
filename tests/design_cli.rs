//! End-to-end tests of `cavity design`: model file in, controller file and
//! JSON out; bad input gives a non-zero exit and leaves no output behind.

use cavity_control::StateSpace;
use cavity_control::controller_io::ControllerFile;
use ndarray::{Array1, Array2, array, s};
use std::path::Path;

mod common;
use common::cavity;

/// An open-loop unstable plant like the cavity's: a growing lightly damped
/// mode (|z| = 1.02) and a stable one.
fn unstable_plant() -> StateSpace {
    let blk = |r: f64, w: f64| array![[r * w.cos(), -r * w.sin()], [r * w.sin(), r * w.cos()]];
    let mut a = Array2::zeros((4, 4));
    a.slice_mut(s![..2, ..2]).assign(&blk(1.02, 0.4));
    a.slice_mut(s![2.., 2..]).assign(&blk(0.95, 1.1));
    StateSpace::new(
        a,
        array![[1.0], [0.2], [0.5], [-0.3]],
        array![[0.3, 1.0, 0.4, 0.1]],
        array![[0.0]],
        0.1,
    )
    .unwrap()
}

fn write_model(path: &Path, sys: StateSpace) {
    common::write_model(path, sys, Default::default());
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn design_writes_a_stabilizing_controller() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    let ctrl = dir.path().join("ctrl.h5");
    write_model(&model, unstable_plant());
    let out = cavity(&[
        "design",
        model.to_str().unwrap(),
        "--qu",
        "0.1",
        "--noise-var",
        "0.01",
        "--out",
        ctrl.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let poles = j["closed_loop_poles"].as_array().unwrap();
    assert_eq!(poles.len(), 8);
    for p in poles {
        let (re, im) = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
        assert!(re.hypot(im) < 1.0, "unstable closed-loop pole {re} {im}");
    }
    // Measured ~1e-16 for this 4-state plant.
    assert!(j["riccati_residual"].as_f64().unwrap() < 1e-10);
    // The plant has one unstable pair, so the gain can neither drop nor
    // rise without limit: both gain margins are finite.
    let gm = j["gain_margin_db"].as_f64().unwrap();
    let lower = j["lower_gain_margin_db"].as_f64().unwrap();
    let upper = j["upper_gain_margin_db"].as_f64().unwrap();
    assert!(gm > 0.0 && lower < 0.0 && upper > 0.0 && gm == upper.min(-lower));
    assert!(j["phase_margin_deg"].as_f64().unwrap() > 0.0);
    assert_eq!(j["open_loop_unstable_poles"], 2);

    // The file holds the same regulator; it stabilizes the plant with u = uw - uf.
    let cf = ControllerFile::read(&ctrl).unwrap();
    assert_eq!(cf.controller.n_states(), 4);
    assert_eq!(cf.lqg_options().unwrap().qu, 0.1);
    assert_eq!(cf.lqg_options().unwrap().process_var, 1.0);
    let cl = unstable_plant().feedback(&cf.controller, -1.0).unwrap();
    assert!(cl.is_stable().unwrap());
    assert_eq!(files_in(dir.path()), vec!["ctrl.h5", "model.h5"]);
}

#[test]
#[allow(clippy::approx_constant)] // 6.28 is the paper's wL, not 2 pi
fn design_with_the_paper_actuator() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    let ctrl = dir.path().join("ctrl.h5");
    let png = dir.path().join("loop.png");
    write_model(&model, unstable_plant());
    let out = cavity(&[
        "design",
        model.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
        "--qu",
        "2.5e-3",
        "--noise-var",
        "7.5e-7",
        "--actuator",
        "6.28,0.3,1.0",
        "--out",
        ctrl.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(j["controller_states"], 6);
    assert_eq!(j["closed_loop_poles"].as_array().unwrap().len(), 12);
    assert!(j["closed_loop_spectral_radius"].as_f64().unwrap() < 1.0);
    assert!(j["riccati_residual"].as_f64().unwrap() < 1e-10);
    // Fig. 6: Bode plot of C, P and CP.
    let png = std::fs::read(&png).unwrap();
    assert!(png.starts_with(b"\x89PNG") && png.len() > 10_000);
    let cf = ControllerFile::read(&ctrl).unwrap();
    let act = cf.lqg_options().unwrap().actuator.unwrap();
    assert_eq!((act.wn, act.zeta, act.k), (6.28, 0.3, 1.0));
    // The controller drives the actuator, which drives the plant.
    let plant = StateSpace::actuator(6.28, 0.3, 1.0, 0.1)
        .unwrap()
        .series(&unstable_plant())
        .unwrap();
    assert!(
        plant
            .feedback(&cf.controller, -1.0)
            .unwrap()
            .is_stable()
            .unwrap()
    );
}

#[test]
fn bad_inputs_fail_cleanly_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    let ctrl = dir.path().join("ctrl.h5");
    write_model(&model, unstable_plant());
    // Unstable mode the input cannot reach.
    let bad_model = dir.path().join("unstabilizable.h5");
    write_model(
        &bad_model,
        StateSpace::new(
            array![[1.5, 0.0], [0.0, 0.5]],
            array![[0.0], [1.0]],
            array![[1.0, 1.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap(),
    );
    let m = model.to_str().unwrap();
    let c = ctrl.to_str().unwrap();
    let missing = dir.path().join("nope.h5");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                m,
                "--qu",
                "1",
                "--noise-var",
                "0.1",
                "--actuator",
                "6.28,0.3",
            ],
            "three",
        ),
        (
            vec![
                m,
                "--qu",
                "1",
                "--noise-var",
                "0.1",
                "--actuator",
                "a,0.3,1",
            ],
            "WN",
        ),
        (
            vec![m, "--qu", "1", "--noise-var", "0.1", "--actuator=-1,0.3,1"],
            "positive",
        ),
        (vec![m, "--qu=-1", "--noise-var", "0.1"], "qu"),
        (vec![m, "--qu", "1", "--noise-var", "0"], "noise variance"),
        (
            vec![missing.to_str().unwrap(), "--qu", "1", "--noise-var", "0.1"],
            "nope.h5",
        ),
        (
            vec![
                bad_model.to_str().unwrap(),
                "--qu",
                "1",
                "--noise-var",
                "0.1",
            ],
            "not stabilizable",
        ),
    ];
    for (args, needle) in cases {
        let mut full = vec!["design"];
        full.extend(&args);
        full.extend(["--out", c, "--json"]);
        let out = cavity(&full);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} should fail");
        assert!(
            err.contains(needle),
            "{args:?}: stderr lacks '{needle}': {err}"
        );
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(out.stdout.is_empty(), "{args:?} printed output");
        assert_eq!(
            files_in(dir.path()),
            vec!["model.h5", "unstabilizable.h5"],
            "{args:?}"
        );
    }
}

#[test]
fn design_refuses_a_controller_and_export_a_model() {
    // Issue 14: `design` took a controller file as a model.
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    let ctrl = dir.path().join("ctrl.h5");
    write_model(&model, unstable_plant());
    let o = cavity(&[
        "design",
        model.to_str().unwrap(),
        "--qu",
        "0.1",
        "--noise-var",
        "0.01",
        "--out",
        ctrl.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Issue 14: the margin frequencies in the text output too.
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("(cycles per time unit of dt)")
            && text.contains("gain crossovers (|L| = 1) at f = ["),
        "{text}"
    );
    let again = dir.path().join("ctrl2.h5");
    let o = cavity(&[
        "design",
        ctrl.to_str().unwrap(),
        "--qu",
        "0.1",
        "--noise-var",
        "0.01",
        "--out",
        again.to_str().unwrap(),
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("ctrl.h5: is a cavity controller file (by its root attribute kind), not a cavity model file"),
        "{e}"
    );
    assert!(!again.exists());
    let o = cavity(&["export", model.to_str().unwrap(), "--format", "json"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("model.h5: is a cavity model file (by its root attribute kind), not a cavity controller file"),
        "{e}"
    );
    // A record is neither, and a model is not a record.
    let o = cavity(&["identify", model.to_str().unwrap(), "--order", "2"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("is a cavity model file (by its root attribute kind), not a cavity record file"),
        "{e}"
    );
    // Without a kind attribute (another program's file), the datasets tell.
    let bare = dir.path().join("bare.h5");
    {
        let f = hdf5::File::create(&bare).unwrap();
        let sys = unstable_plant();
        for (n, m) in [("A", &sys.a), ("B", &sys.b), ("C", &sys.c), ("D", &sys.d)] {
            f.new_dataset_builder().with_data(m).create(n).unwrap();
        }
        f.new_dataset_builder()
            .with_data(&sys.a)
            .create("K")
            .unwrap();
        f.new_dataset_builder()
            .with_data(&sys.a)
            .create("L")
            .unwrap();
        f.new_attr::<f64>()
            .create("dt")
            .unwrap()
            .write_scalar(&sys.dt)
            .unwrap();
    }
    let o = cavity(&[
        "design",
        bare.to_str().unwrap(),
        "--qu",
        "0.1",
        "--noise-var",
        "0.01",
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("is a cavity controller file (by its datasets), not a cavity model file"),
        "{e}"
    );
}

#[test]
fn without_out_identify_and_design_write_beside_the_cwd_and_say_so() {
    // Issue 14: both wrote nothing without --out, and said nothing.
    let dir = tempfile::tempdir().unwrap();
    let n = 400;
    let (u, y) = common::second_order(n);
    let ts = cavity_control::TimeSeries {
        dt: 0.01,
        time: Array1::from_shape_fn(n, |k| k as f64 * 0.01),
        y: Array2::from_shape_vec((n, 1), y).unwrap(),
        u: Array2::from_shape_vec((n, 1), u).unwrap(),
        uw: None,
        uf: None,
        meta: Default::default(),
    };
    ts.write_h5(dir.path().join("lab.h5")).unwrap();
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_cavity"))
            .current_dir(dir.path())
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["identify", "lab.h5", "--order", "2", "--markov", "30"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("wrote lab-model.h5"));
    assert!(dir.path().join("lab-model.h5").exists());
    let o = run(&[
        "design",
        "lab-model.h5",
        "--qu",
        "0.1",
        "--noise-var",
        "1e-4",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["wrote"], serde_json::json!(["lab-model-ctrl.h5"]));
    ControllerFile::read(dir.path().join("lab-model-ctrl.h5")).unwrap();
}

#[test]
fn qx_output_weights_scale_like_the_control_weight() {
    // Qx = C^T diag(w) C with one output and w = 2 at qu = 0.1 is the
    // problem of w = 1 at qu = 0.05: the same gains.
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    write_model(&model, unstable_plant());
    let m = model.to_str().unwrap();
    let a = dir.path().join("a.h5");
    let b = dir.path().join("b.h5");
    let run = |extra: &[&str], out: &Path| {
        let mut args = vec![
            "design",
            m,
            "--noise-var",
            "0.01",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = cavity(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["--qu", "0.1", "--qx-output", "2"], &a);
    run(&["--qu", "0.05"], &b);
    let (ca, cb) = (
        ControllerFile::read(&a).unwrap(),
        ControllerFile::read(&b).unwrap(),
    );
    assert_eq!(ca.lqg_options().unwrap().qx_output, Some(vec![2.0]));
    assert_eq!(cb.lqg_options().unwrap().qx_output, None);
    let diff = (&ca.controller.c - &cb.controller.c)
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    let scale = cb
        .controller
        .c
        .iter()
        .fold(0.0f64, |acc, v| acc.max(v.abs()));
    // Measured 1e-15 relative: the DAREs are the same up to round-off.
    assert!(diff < 1e-10 * scale, "{diff} of {scale}");
    // One weight per output, each >= 0, not all zero.
    for bad in ["1,2", "-1", "0"] {
        let flag = format!("--qx-output={bad}");
        let o = cavity(&[
            "design",
            m,
            "--qu",
            "0.1",
            "--noise-var",
            "0.01",
            &flag,
            "--out",
            dir.path().join("c.h5").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("qx_output"),
            "{bad}: {err}"
        );
        assert!(!dir.path().join("c.h5").exists());
    }
}

/// `--u-max` (issue 14, item 5) stores the output limit as the number
/// `u_max`, for either method; a limit that is not positive and finite is
/// refused and nothing is written.
#[test]
fn u_max_is_stored_for_both_methods_and_bad_limits_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    write_model(&model, unstable_plant());
    for (name, method) in [
        ("lqg.h5", ["--qu", "0.1", "--noise-var", "0.01"]),
        (
            "ls.h5",
            ["--method", "loop-shaping", "--gamma-factor", "1.2"],
        ),
    ] {
        let ctrl = dir.path().join(name);
        let mut args = vec!["design", model.to_str().unwrap()];
        args.extend(method);
        args.extend(["--u-max", "0.05", "--out", ctrl.to_str().unwrap()]);
        let out = cavity(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let cf = ControllerFile::read(&ctrl).unwrap();
        assert_eq!(cf.u_max(), Some(0.05), "{name}");
        let f = hdf5::File::open(&ctrl).unwrap();
        assert_eq!(f.attr("u_max").unwrap().read_scalar::<f64>().unwrap(), 0.05);
    }
    for bad in ["0", "-1", "nan", "inf"] {
        let ctrl = dir.path().join("bad.h5");
        let out = cavity(&[
            "design",
            model.to_str().unwrap(),
            "--qu",
            "0.1",
            "--noise-var",
            "0.01",
            &format!("--u-max={bad}"),
            "--out",
            ctrl.to_str().unwrap(),
        ]);
        assert!(!out.status.success(), "{bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("expected a positive finite limit on |uf|"),
            "{bad}: {err}"
        );
        assert!(!ctrl.exists());
    }
}

/// The disk margin in `design`'s output against a brute-force evaluation
/// of its definition on the written regulator: alpha = 2 / max over the
/// unit circle of |(1 - L) / (1 + L)| with L = K P, on 200,001 frequencies;
/// the gain and phase ranges (2 -+ alpha) / (2 +- alpha) and 2 atan(alpha /
/// 2) in closed form, inside the classic margins; the text has the line.
#[test]
fn design_reports_the_disk_margin_of_its_loop() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.h5");
    let ctrl = dir.path().join("ctrl.h5");
    write_model(&model, unstable_plant());
    let args = [
        "design",
        model.to_str().unwrap(),
        "--qu",
        "0.1",
        "--noise-var",
        "0.01",
        "--out",
        ctrl.to_str().unwrap(),
    ];
    let out = cavity(&[&args[..], &["--json"]].concat());
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let d = &j["disk_margin"];
    let num = |k: &str| d[k].as_f64().unwrap_or_else(|| panic!("{k}: {d}"));
    let alpha = num("alpha");
    let plant = unstable_plant();
    let k = ControllerFile::read(&ctrl).unwrap().controller;
    let n = 200_001;
    let f: Vec<f64> = (0..n)
        .map(|i| 0.5 / plant.dt * i as f64 / (n - 1) as f64)
        .collect();
    let (gp, gk) = (plant.freqresp(&f).unwrap(), k.freqresp(&f).unwrap());
    let (mut peak, mut at) = (0.0f64, 0.0);
    for i in 0..n {
        let l = gk[i][[0, 0]] * gp[i][[0, 0]];
        let v = ((1.0 - l) / (1.0 + l)).norm();
        if v > peak {
            (peak, at) = (v, f[i]);
        }
    }
    let brute = 2.0 / peak;
    // The grid can only miss the peak, so brute >= alpha; 1e-4 of it is
    // far inside a 200,001-point grid's step on this loop's peak.
    assert!(
        (alpha - brute).abs() < 1e-4 * brute,
        "alpha {alpha} vs brute force {brute}"
    );
    assert!(
        (num("critical_freq") - at).abs() < 1e-3 / plant.dt,
        "{d} vs {at}"
    );
    let db = |x: f64| 20.0 * x.log10();
    assert!((num("upper_gain_db") - db((2.0 + alpha) / (2.0 - alpha))).abs() < 1e-9);
    assert!((num("lower_gain_db") - db((2.0 - alpha) / (2.0 + alpha))).abs() < 1e-9);
    assert!((num("phase_deg") - 2.0 * (alpha / 2.0).atan().to_degrees()).abs() < 1e-9);
    // The disk's ranges lie inside the classic margins.
    let classic = |k: &str| j[k].as_f64().unwrap();
    assert!(
        num("upper_gain_db") <= classic("upper_gain_margin_db") + 1e-9,
        "{j}"
    );
    assert!(
        num("lower_gain_db") >= classic("lower_gain_margin_db") - 1e-9,
        "{j}"
    );
    assert!(
        num("phase_deg") <= classic("phase_margin_deg") + 1e-9,
        "{j}"
    );

    let out = cavity(&args);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!("disk margin alpha = {alpha:.3} (balanced)")),
        "{text}"
    );
}
