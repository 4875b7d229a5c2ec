//! End-to-end tests of `cavity design --method loop-shaping` (issue 13):
//! the regulator file it writes, the nu-gap to further models and the
//! refusal beyond the margin, `cavity nugap`, and the file taken unchanged by
//! `cavity export`.

use cavity_control::StateSpace;
use cavity_control::controller_io::{ControllerFile, DesignRecord};
use ndarray::{Array2, array, s};
use serde_json::Value;
use std::path::Path;

mod common;
use common::{cavity, text};

/// A growing lightly damped mode (|z| = r) and a stable one, dt = 0.1.
fn plant(r: f64, w: f64, gain: f64) -> StateSpace {
    let blk = |r: f64, w: f64| array![[r * w.cos(), -r * w.sin()], [r * w.sin(), r * w.cos()]];
    let mut a = Array2::zeros((4, 4));
    a.slice_mut(s![..2, ..2]).assign(&blk(r, w));
    a.slice_mut(s![2.., 2..]).assign(&blk(0.95, 1.1));
    StateSpace::new(
        a,
        array![[1.0], [0.2], [0.5], [-0.3]],
        array![[0.3, 1.0, 0.4, 0.1]] * gain,
        array![[0.0]],
        0.1,
    )
    .unwrap()
}

fn write_model(path: &Path, sys: StateSpace) {
    common::write_model(
        path,
        sys,
        cavity_control::model_io::ModelMeta {
            y_mean: Some(vec![0.7]),
            ..Default::default()
        },
    );
}

fn json(out: &std::process::Output) -> Value {
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn loop_shaping_design_writes_a_robust_regulator() {
    let dir = tempfile::tempdir().unwrap();
    let d = |f: &str| dir.path().join(f).to_str().unwrap().to_string();
    write_model(&dir.path().join("m.h5"), plant(1.02, 0.4, 1.0));
    write_model(&dir.path().join("near.h5"), plant(1.02, 0.41, 1.1));
    let j = json(&cavity(&[
        "design",
        &d("m.h5"),
        "--method",
        "loop-shaping",
        "--actuator",
        "6,0.3,1",
        "--weight",
        "gain=1; zeros=-0.5; poles=-0.05",
        "--models",
        &d("near.h5"),
        "--out",
        &d("ls.h5"),
        "--json",
    ]));
    let (b, bmax) = (j["b"].as_f64().unwrap(), j["b_max"].as_f64().unwrap());
    assert!(b > 0.0 && b <= bmax, "{j}");
    assert!((j["gamma"].as_f64().unwrap() - 1.1 * j["gamma_min"].as_f64().unwrap()).abs() < 1e-12);
    assert_eq!(j["closed_loop_stable"], true);
    // 4 plant + 2 actuator + 1 weight states in Gs, plus the weight again.
    assert_eq!(j["controller_states"], 8);
    let gap = &j["nu_gaps"][0];
    assert_eq!(gap["winding_condition"], true);
    assert!(gap["nu_gap"].as_f64().unwrap() < b, "{j}");
    assert_eq!(gap["within_margin"], true);
    assert!(
        gap["closed_loop_spectral_radius"].as_f64().unwrap() < 1.0,
        "{j}"
    );

    // The file: the loop-shaping record, the operating point, and the loop
    // with the design plant (actuator in front) stable.
    let cf = ControllerFile::read(dir.path().join("ls.h5")).unwrap();
    let DesignRecord::LoopShaping(rec) = &cf.design else {
        panic!("not a loop-shaping record: {:?}", cf.design)
    };
    assert_eq!(rec.b, b);
    assert_eq!(rec.weight, "gain=1; zeros=-0.5; poles=-0.05");
    assert_eq!(cf.meta.y_offset, Some(vec![0.7]));
    let act = StateSpace::actuator(6.0, 0.3, 1.0, 0.1).unwrap();
    let p = act.series(&plant(1.02, 0.4, 1.0)).unwrap();
    assert!(
        p.feedback(&cf.controller, -1.0)
            .unwrap()
            .spectral_radius()
            .unwrap()
            < 1.0
    );
    // The near model is stabilized too, as the theorem promises.
    let pn = act.series(&plant(1.02, 0.41, 1.1)).unwrap();
    assert!(
        pn.feedback(&cf.controller, -1.0)
            .unwrap()
            .spectral_radius()
            .unwrap()
            < 1.0
    );

    // `cavity export` takes the file unchanged and names the method.
    let o = cavity(&["export", &d("ls.h5"), "--format", "json"]);
    let e = json(&o);
    assert_eq!(e["design"]["method"], "loop_shaping", "{e}");
    assert_eq!(e["design"]["b"], b);
}

#[test]
fn a_model_beyond_the_margin_is_refused_unless_forced() {
    let dir = tempfile::tempdir().unwrap();
    let d = |f: &str| dir.path().join(f).to_str().unwrap().to_string();
    write_model(&dir.path().join("m.h5"), plant(1.02, 0.4, 1.0));
    // The resonance moved by 25% and the gain doubled: far in the nu-gap.
    write_model(&dir.path().join("far.h5"), plant(1.03, 0.5, 2.0));
    let args = |extra: &[&str]| {
        let mut v: Vec<String> = vec![
            "design".into(),
            d("m.h5"),
            "--method".into(),
            "loop-shaping".into(),
            "--models".into(),
            d("far.h5"),
            "--out".into(),
            d("ls.h5"),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let run = |extra: &[&str]| {
        let a = args(extra);
        cavity(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let o = run(&[]);
    let err = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("not below the achieved margin b")
            && err.contains("far.h5")
            && err.contains("--force"),
        "{err}"
    );
    assert!(!dir.path().join("ls.h5").exists());
    let j = json(&run(&["--force", "--json"]));
    assert_eq!(j["forced"], true);
    assert!(j["nu_gaps"][0]["nu_gap"].as_f64().unwrap() >= j["b"].as_f64().unwrap());
    assert!(dir.path().join("ls.h5").exists());
}

#[test]
fn bad_loop_shaping_inputs_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let m = dir.path().join("m.h5");
    write_model(&m, plant(1.02, 0.4, 1.0));
    let other_dt = dir.path().join("dt.h5");
    let mut p = plant(1.02, 0.4, 1.0);
    p.dt = 0.2;
    write_model(&other_dt, p);
    let m = m.to_str().unwrap();
    let c = dir.path().join("c.h5");
    let c = c.to_str().unwrap();
    let ls = ["--method", "loop-shaping"];
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            [&ls[..], &["--qu", "1"]].concat(),
            "--qu applies to --method lqg only",
        ),
        (
            vec!["--weight", "1"],
            "--weight applies to --method loop-shaping only",
        ),
        (
            vec!["--noise-var", "1"],
            "--qu is required with --method lqg",
        ),
        (
            [&ls[..], &["--weight", "gain=1; zeros=1,2"]].concat(),
            "the weight must be proper",
        ),
        (
            [&ls[..], &["--weight", "gain=1; poles=x"]].concat(),
            "\"x\" is not a number",
        ),
        (
            [&ls[..], &["--gamma-factor", "0.9"]].concat(),
            "must be a finite number above 1",
        ),
        (
            [&ls[..], &["--models", other_dt.to_str().unwrap()]].concat(),
            "sampling intervals",
        ),
        (
            [&ls[..], &["--weight", "missing.h5"]].concat(),
            "missing.h5",
        ),
    ];
    for (args, needle) in cases {
        let mut full = vec!["design", m];
        full.extend(&args);
        full.extend(["--out", c, "--json"]);
        let o = cavity(&full);
        let err = text(&o.stderr);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(
            err.contains(needle),
            "{args:?}: stderr lacks '{needle}': {err}"
        );
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(o.stdout.is_empty(), "{args:?} printed output");
        assert!(!Path::new(c).exists(), "{args:?} wrote a file");
    }
}

#[test]
fn nugap_subcommand_reports_the_pair_and_its_curve() {
    let dir = tempfile::tempdir().unwrap();
    let d = |f: &str| dir.path().join(f).to_str().unwrap().to_string();
    write_model(&dir.path().join("a.h5"), plant(1.02, 0.4, 1.0));
    write_model(&dir.path().join("b.h5"), plant(1.02, 0.41, 1.1));
    let j = json(&cavity(&[
        "nugap",
        &d("a.h5"),
        &d("b.h5"),
        "--png",
        &d("k.png"),
        "--csv",
        &d("k.csv"),
        "--json",
    ]));
    let g = j["nu_gap"].as_f64().unwrap();
    assert!(g > 0.0 && g < 1.0 && j["winding_condition"] == true, "{j}");
    assert_eq!(j["unstable_poles"], serde_json::json!([2, 2]));
    // Symmetric.
    let back = json(&cavity(&["nugap", &d("b.h5"), &d("a.h5"), "--json"]));
    assert!((back["nu_gap"].as_f64().unwrap() - g).abs() < 1e-9);
    // The curve: its largest value is at most the refined supremum.
    let csv = std::fs::read_to_string(d("k.csv")).unwrap();
    let kmax = csv
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("freq"))
        .map(|l| l.split(',').nth(1).unwrap().parse::<f64>().unwrap())
        .fold(0.0, f64::max);
    assert!(kmax <= j["max_chordal"].as_f64().unwrap() + 1e-12 && kmax > 0.9 * g);
    assert!(std::fs::metadata(d("k.png")).unwrap().len() > 1000);
    // A model against a copy of itself with the actuator in both: zero.
    let j = json(&cavity(&[
        "nugap",
        &d("a.h5"),
        &d("a.h5"),
        "--actuator",
        "6,0.3,1",
        "--json",
    ]));
    assert!(j["nu_gap"].as_f64().unwrap() < 1e-9, "{j}");
}
