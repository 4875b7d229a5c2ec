//! End-to-end tests of `cavity validate MODEL DATA [--png FILE] [--json]` on
//! records simulated from a known system.

use cavity_control::TimeSeries;
use cavity_control::lti::StateSpace;
use cavity_control::markov::of_system;
use cavity_control::model_io::ModelFile;
use cavity_control::signals::white_noise;
use ndarray::{Array1, Array2, array};
use std::path::Path;
mod common;

const DT: f64 = 0.01;

fn cavity(args: &[&str]) -> (bool, String, String) {
    // Tests run in parallel threads; HDF5 file locks would collide.
    let out = common::cavity_env(args, &[("HDF5_USE_FILE_LOCKING", "FALSE")]);
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Two lightly damped modes (poles 0.97 e^{+-i 0.3}, 0.9 e^{+-i 1.2}), SISO.
fn plant(r1: f64) -> StateSpace {
    let (s1, c1) = 0.3f64.sin_cos();
    let (s2, c2) = 1.2f64.sin_cos();
    let r2 = 0.9;
    let a = array![
        [r1 * c1, -r1 * s1, 0.0, 0.0],
        [r1 * s1, r1 * c1, 0.0, 0.0],
        [0.0, 0.0, r2 * c2, -r2 * s2],
        [0.0, 0.0, r2 * s2, r2 * c2]
    ];
    let b = array![[1.0], [0.0], [1.0], [0.0]];
    let c = array![[0.1, 0.05, 0.3, 0.2]];
    StateSpace::new(a, b, c, array![[0.0]], DT).unwrap()
}

fn write_model(sys: &StateSpace, path: &Path) {
    ModelFile {
        sys: sys.clone(),
        hankel_singular_values: Array1::zeros(sys.n_states()),
        markov: of_system(sys, 20),
        meta: Default::default(),
    }
    .write(path)
    .unwrap();
}

fn open_loop_record(sys: &StateSpace, n: usize) -> TimeSeries {
    let u = Array2::from_shape_vec((n, 1), white_noise(n, 1.0, None, DT, 5)).unwrap();
    let y = sys.simulate(&u, None).unwrap();
    TimeSeries::new(DT, y, u).unwrap()
}

/// u = uw - uf with uf = 0.5 (y + noise): the fed-back noise correlates u
/// with the output noise, which biases H1; validate must use S(y,uw)/S(u,uw).
fn closed_loop_record(sys: &StateSpace, n: usize) -> TimeSeries {
    let uw = white_noise(n, 1.0, None, DT, 7);
    let nz = white_noise(n, 0.3, None, DT, 8);
    let mut x = Array1::<f64>::zeros(sys.n_states());
    let (mut y, mut uwm, mut ufm) = (
        Array2::zeros((n, 1)),
        Array2::zeros((n, 1)),
        Array2::zeros((n, 1)),
    );
    for k in 0..n {
        let yk = sys.c.row(0).dot(&x) + nz[k];
        let uf = 0.5 * yk;
        x = sys.a.dot(&x) + &(&sys.b.column(0) * (uw[k] - uf));
        y[[k, 0]] = yk;
        uwm[[k, 0]] = uw[k];
        ufm[[k, 0]] = uf;
    }
    TimeSeries::closed_loop(DT, y, uwm, ufm).unwrap()
}

struct Cmp {
    f: Vec<f64>,
    model: Vec<f64>,
    est: Vec<f64>,
    coh: Vec<f64>,
    model_ph: Vec<f64>,
    est_ph: Vec<f64>,
}

fn run_json(model: &Path, data: &Path) -> Cmp {
    let (ok, out, err) = cavity(&[
        "validate",
        model.to_str().unwrap(),
        data.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "validate failed: {err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    let get = |k: &str| -> Vec<f64> {
        v[k].as_array()
            .unwrap_or_else(|| panic!("no {k} in {out}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let c = Cmp {
        f: get("frequencies"),
        model: get("model_mag_db"),
        est: get("estimate_mag_db"),
        coh: get("coherence"),
        model_ph: get("model_phase_deg"),
        est_ph: get("estimate_phase_deg"),
    };
    assert_eq!(c.f.len(), c.model.len());
    assert_eq!(c.f.len(), c.est.len());
    assert_eq!(c.f.len(), c.coh.len());
    assert!(get("model_phase_deg").len() == c.f.len());
    assert!(get("estimate_phase_deg").len() == c.f.len());
    c
}

/// Largest |model - estimate| in dB over frequencies with coherence > 0.9,
/// and how many such frequencies there are.
fn max_err_db(c: &Cmp) -> (f64, usize) {
    let idx: Vec<usize> = (0..c.f.len()).filter(|&i| c.coh[i] > 0.9).collect();
    let e = idx
        .iter()
        .map(|&i| (c.model[i] - c.est[i]).abs())
        .fold(0.0, f64::max);
    (e, idx.len())
}

/// Largest wrapped |model - estimate| phase difference (degrees) where
/// coherence > 0.9.
fn max_phase_err_deg(c: &Cmp) -> f64 {
    (0..c.f.len())
        .filter(|&i| c.coh[i] > 0.9)
        .map(|i| {
            let d = (c.model_ph[i] - c.est_ph[i]).rem_euclid(360.0);
            d.min(360.0 - d)
        })
        .fold(0.0, f64::max)
}

#[test]
fn open_loop_true_model_agrees_and_wrong_model_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let sys = plant(0.97);
    let data = dir.path().join("ol.h5");
    open_loop_record(&sys, 40_000).write_h5(&data).unwrap();
    let good = dir.path().join("good.h5");
    write_model(&sys, &good);
    let c = run_json(&good, &data);
    let (e, n) = max_err_db(&c);
    eprintln!("open loop, true model: max |dB error| {e:.3} over {n} coherent frequencies");
    // Noise-free data: the only errors are Welch leakage at the resonance
    // (segment 1024 vs a 1/(1-0.97) ~ 33-sample decay) and the start-up
    // transient; measured 0.12 dB over 512 frequencies (seed 5), so 0.5 dB.
    assert!(n > 100, "only {n} frequencies with coherence > 0.9");
    assert!(e < 0.5, "true model off by {e} dB");
    let ph = max_phase_err_deg(&c);
    eprintln!("open loop, true model: max phase error {ph:.3} deg");
    // Measured 0.92 degrees (leakage at the resonance), so 3 degrees.
    assert!(ph < 3.0, "true model's phase off by {ph} degrees");

    // Shift the first resonance's pole radius 0.97 -> 0.92: the peak drops.
    let wrong = dir.path().join("wrong.h5");
    write_model(&plant(0.92), &wrong);
    let cw = run_json(&wrong, &data);
    let (ew, _) = max_err_db(&cw);
    eprintln!("open loop, wrong model: max |dB error| {ew:.3}");
    // Measured 6.2 dB; the true model's error is 0.12, so 3 dB separates them.
    assert!(ew > 3.0, "the wrong model only differs by {ew} dB");
}

#[test]
fn closed_loop_record_uses_the_uw_estimator_and_png_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let sys = plant(0.97);
    let data = dir.path().join("cl.h5");
    closed_loop_record(&sys, 80_000).write_h5(&data).unwrap();
    let good = dir.path().join("good.h5");
    write_model(&sys, &good);
    let c = run_json(&good, &data);
    let (e, n) = max_err_db(&c);
    eprintln!("closed loop, true model: max |dB error| {e:.3} over {n} coherent frequencies");
    // Output noise 0.3 lowers coherence away from the peaks; measured 0.48 dB
    // over 93 coherent frequencies (seeds 7, 8), so 1 dB.
    assert!(n > 20, "only {n} frequencies with coherence > 0.9");
    assert!(e < 1.0, "true model off by {e} dB in closed loop");

    let png = dir.path().join("bode.png");
    let (ok, out, err) = cavity(&[
        "validate",
        good.to_str().unwrap(),
        data.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    assert!(out.contains("closed-loop"), "{out}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn bad_inputs_fail_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let sys = plant(0.97);
    let data = dir.path().join("ol.h5");
    open_loop_record(&sys, 4000).write_h5(&data).unwrap();
    let png = dir.path().join("out.png");
    let p = png.to_str().unwrap();
    let check = |model: &Path, data: &Path, what: &str| {
        let (ok, out, err) = cavity(&[
            "validate",
            model.to_str().unwrap(),
            data.to_str().unwrap(),
            "--png",
            p,
            "--json",
        ]);
        assert!(!ok, "{what}: validate succeeded");
        assert!(out.trim().is_empty(), "{what}: printed {out}");
        assert!(!err.trim().is_empty(), "{what}: no error message");
        assert!(!err.contains("panicked"), "{what}: {err}");
        assert!(!png.exists(), "{what}: left {p} behind");
        err
    };
    let good = dir.path().join("good.h5");
    write_model(&sys, &good);

    check(&dir.path().join("none.h5"), &data, "missing model");
    check(&good, &dir.path().join("none.h5"), "missing record");

    let slow = dir.path().join("slow.h5");
    let mut s2 = sys.clone();
    s2.dt = 2.0 * DT;
    write_model(&s2, &slow);
    let err = check(&slow, &data, "dt mismatch");
    assert!(err.contains("dt"), "{err}");

    // A two-output record: column 0 by default (a cavity record's sensor,
    // the other probes after it); a column it does not have is refused.
    let u = Array2::from_shape_vec((4000, 1), white_noise(4000, 1.0, None, DT, 9)).unwrap();
    let y1 = sys.simulate(&u, None).unwrap();
    // write_h5 wants standard layout; concatenate along axis 1 is not.
    let y = ndarray::concatenate![ndarray::Axis(1), y1, y1]
        .as_standard_layout()
        .to_owned();
    let wide = dir.path().join("wide.h5");
    TimeSeries::new(DT, y, u).unwrap().write_h5(&wide).unwrap();
    let (ok, _, err) = cavity(&["validate", good.to_str().unwrap(), wide.to_str().unwrap()]);
    assert!(ok, "column 0 of a two-output record: {err}");
    let (ok, _, err) = cavity(&[
        "validate",
        good.to_str().unwrap(),
        wide.to_str().unwrap(),
        "--output",
        "2",
    ]);
    assert!(
        !ok && err.contains("--output 2") && err.contains("2 output column"),
        "{err}"
    );
}

/// `--resolution --band`: the chain's Fig. 5 figures of a closed-loop record,
/// small for the true plant and not for a wrong one; the segment follows the
/// resolution; a resolution without a band is refused.
#[test]
fn figures_at_a_resolution_tell_the_true_model_from_a_wrong_one() {
    let dir = tempfile::tempdir().unwrap();
    let sys = plant(0.97);
    let data = dir.path().join("cl.h5");
    closed_loop_record(&sys, 80_000).write_h5(&data).unwrap();
    let (good, bad) = (dir.path().join("good.h5"), dir.path().join("bad.h5"));
    write_model(&sys, &good);
    let mut wrong = sys.clone();
    wrong.c *= 1.3;
    write_model(&wrong, &bad);
    let figures = |model: &Path| -> serde_json::Value {
        let (ok, out, err) = cavity(&[
            "validate",
            model.to_str().unwrap(),
            data.to_str().unwrap(),
            "--resolution",
            "0.5",
            "--band",
            "2,25",
            "--json",
        ]);
        assert!(ok, "{err}");
        let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
        v["figures"].clone()
    };
    let g = figures(&good);
    // Segments of 1 / (0.5 dt) = 200 samples, half overlapping, in 80,000.
    assert_eq!(g["estimate"]["segment_samples"], 200, "{g}");
    assert_eq!(g["estimate"]["segments"], (80_000 - 200) / 100 + 1, "{g}");
    let (eg, pg) = (
        g["model"]["median_magnitude_error"].as_f64().unwrap(),
        g["model"]["median_phase_error_deg"].as_f64().unwrap(),
    );
    let eb = figures(&bad)["model"]["median_magnitude_error"]
        .as_f64()
        .unwrap();
    eprintln!("true model: {eg:.4} / {pg:.2} deg; wrong model: {eb:.4}");
    // Measured: 0.0116 / 0.66 deg (true, the estimator's variance at 799
    // segments) against 0.30 (wrong: the gain 1.3 x).
    assert!(eg < 0.04 && pg < 2.0, "true model: {eg} / {pg} deg");
    assert!(eb > 0.2, "wrong model: {eb}");
    let (ok, _, err) = cavity(&[
        "validate",
        good.to_str().unwrap(),
        data.to_str().unwrap(),
        "--resolution",
        "0.5",
    ]);
    assert!(!ok && err.contains("--band"), "{err}");
}

/// `cavity validate`'s time-domain figures (issue 14 item 7) on the
/// closed-loop record: the true model predicts it closely and leaves white
/// residuals; the wrong one does neither as well; the pole table holds the
/// true model's two pairs.
#[test]
fn time_domain_fit_residual_test_and_pole_table() {
    let dir = tempfile::tempdir().unwrap();
    let sys = plant(0.97);
    let data = dir.path().join("cl.h5");
    closed_loop_record(&sys, 20_000).write_h5(&data).unwrap();
    let (good, wrong) = (dir.path().join("good.h5"), dir.path().join("wrong.h5"));
    write_model(&sys, &good);
    write_model(&plant(0.92), &wrong);
    let td = |m: &Path| -> serde_json::Value {
        let (ok, out, err) = cavity(&[
            "validate",
            m.to_str().unwrap(),
            data.to_str().unwrap(),
            "--json",
        ]);
        assert!(ok, "{err}");
        serde_json::from_str::<serde_json::Value>(out.trim()).unwrap()["time_domain"].clone()
    };
    let (g, w) = (td(&good), td(&wrong));
    let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
    eprintln!(
        "true: {:.1} / {:.1} / {:?}; wrong: {:.1} / {:.1}",
        f(&g, "one_step_fit_pct"),
        f(&g, "horizon_fit_pct"),
        g["simulation_fit_pct"],
        f(&w, "one_step_fit_pct"),
        f(&w, "horizon_fit_pct")
    );
    // The record is the true model's with sensor noise (std 0.3, fed back):
    // the residuals are that noise, white.
    assert_eq!(g["whiteness"]["white"], true, "{}", g["whiteness"]);
    assert_eq!(w["whiteness"]["white"], false, "{}", w["whiteness"]);
    // Measured 62.0% against 59.6%: the noise (std 0.3) bounds both fits;
    // the residual test is what tells the models apart.
    assert!(
        f(&g, "horizon_fit_pct") > f(&w, "horizon_fit_pct") + 1.0,
        "{g} {w}"
    );
    // In closed loop the residuals correlate with u at lag 0 through the
    // feedback (u = uw - 0.5 (y + noise)): not "uncorrelated with u".
    assert_eq!(g["whiteness"]["white_and_uncorrelated_with_u"], false);
    assert!(
        g["simulation_fit_pct"].is_number(),
        "stable model: a simulation fit"
    );
    let poles = g["poles"].as_array().unwrap();
    assert_eq!(poles.len(), 2);
    let mags: Vec<f64> = poles.iter().map(|p| f(p, "magnitude")).collect();
    assert!(
        (mags[0] - 0.97).abs() < 1e-12 && (mags[1] - 0.9).abs() < 1e-12,
        "{mags:?}"
    );
}

/// A record of about one segment (1,001 samples, the default segment
/// 1,024): its coherence is 1 by construction, so validate warns, prints
/// no count of coherent bins, and its JSON (and the `--resolution`
/// figures') carries the caveat; 4 or more segments carry none.
#[test]
fn coherence_from_fewer_than_four_segments_carries_a_caveat() {
    let dir = tempfile::tempdir().unwrap();
    let sys = plant(0.97);
    let (short, long) = (dir.path().join("short.h5"), dir.path().join("long.h5"));
    closed_loop_record(&sys, 1001).write_h5(&short).unwrap();
    closed_loop_record(&sys, 20_000).write_h5(&long).unwrap();
    let model = dir.path().join("m.h5");
    write_model(&sys, &model);
    let (m, s) = (model.to_str().unwrap(), short.to_str().unwrap());
    let (ok, out, err) = cavity(&["validate", m, s]);
    assert!(ok, "{err}");
    assert!(
        err.contains("warning") && err.contains("1 Welch segment(s)"),
        "{err}"
    );
    assert!(out.contains("too few for a coherence"), "{out}");
    assert!(!out.contains("with coherence > 0.5"), "{out}");
    let (ok, out, err) = cavity(&[
        "validate",
        m,
        s,
        "--json",
        "--resolution",
        "0.5",
        "--band",
        "2,25",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["segments"], 1, "{v}");
    assert_eq!(v["segment_samples"], 1001, "{v}");
    assert!(
        v["coherence_caveat"]
            .as_str()
            .unwrap()
            .contains("fewer than 4")
    );
    // 1,001 samples make 9 segments of 200 at this resolution: no caveat.
    assert_eq!(v["figures"]["estimate"]["segments"], 9, "{v}");
    assert!(
        v["figures"]["estimate"].get("coherence_caveat").is_none(),
        "{v}"
    );
    let (ok, out, err) = cavity(&[
        "validate",
        m,
        s,
        "--json",
        "--resolution",
        "0.1",
        "--band",
        "2,25",
    ]);
    assert!(ok, "{err}");
    // Segments of 1,000 samples: one.
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(v["figures"]["estimate"]["segments"], 1, "{v}");
    assert!(
        v["figures"]["estimate"]["coherence_caveat"].is_string(),
        "{v}"
    );
    let (ok, out, err) = cavity(&["validate", m, long.to_str().unwrap(), "--json"]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(v["segments"].as_u64().unwrap() >= 4, "{v}");
    assert!(v["coherence_caveat"].is_null(), "{v}");
    // Text figures rounded to 3 significant digits.
    let (ok, out, err) = cavity(&[
        "validate",
        m,
        long.to_str().unwrap(),
        "--resolution",
        "0.5",
        "--band",
        "2,25",
    ]);
    assert!(ok, "{err}");
    let line = out
        .lines()
        .find(|l| l.contains("median coherence"))
        .unwrap();
    let coh: &str = line
        .split("uw-y ")
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap();
    assert!(coh.len() <= 5, "{line}");
}
