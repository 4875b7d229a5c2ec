//! End-to-end tests of `cavity identify --frf` on frequency-response files
//! the tests write from a seeded 6-state system: the poles from noise-free
//! data, the Fig.-5 comparison on noisy data against the truth and against
//! the time-domain route on the same system, the model file taken by
//! `design` and `nugap`, and bad files refused by name.

mod common;
use cavity_control::model_io::ModelFile;
use cavity_control::signals::white_noise;
use cavity_control::{StateSpace, TimeSeries};
use ndarray::Array2;
use num_complex::Complex64;
use std::fmt::Write as _;
use std::path::Path;

const DT: f64 = 0.01;

fn run(args: &[&str]) -> (bool, String, String) {
    let out = common::cavity(args);
    (
        out.status.success(),
        common::text(&out.stdout),
        common::text(&out.stderr),
    )
}

/// Three modes (|z| 0.995 at 4.8 Hz, 0.98 at 14.3 Hz, 0.93 at 31.8 Hz, dt
/// 0.01), B and C drawn from seed 11.
fn truth() -> StateSpace {
    let modes: [(f64, f64); 3] = [(0.995, 0.3), (0.98, 0.9), (0.93, 2.0)];
    let mut a = Array2::zeros((6, 6));
    for (i, &(r, th)) in modes.iter().enumerate() {
        let (sn, cs) = th.sin_cos();
        a[[2 * i, 2 * i]] = r * cs;
        a[[2 * i, 2 * i + 1]] = -r * sn;
        a[[2 * i + 1, 2 * i]] = r * sn;
        a[[2 * i + 1, 2 * i + 1]] = r * cs;
    }
    let bc = white_noise(12, 0.5, None, DT, 11);
    let b = Array2::from_shape_vec((6, 1), bc[..6].to_vec()).unwrap();
    let c = Array2::from_shape_vec((1, 6), bc[6..].to_vec()).unwrap();
    StateSpace::new(a, b, c, Array2::from_elem((1, 1), 0.05), DT).unwrap()
}

fn response(sys: &StateSpace, freqs: &[f64]) -> Vec<Complex64> {
    sys.freqresp(freqs)
        .unwrap()
        .iter()
        .map(|g| g[[0, 0]])
        .collect()
}

/// `freq,re,im` (or `freq,mag_db,phase_deg`) with an optional coherence.
fn write_csv(path: &Path, f: &[f64], g: &[Complex64], polar: bool, coh: Option<&[f64]>) {
    let mut s = String::from("# written by tests/identify_frf.rs\n");
    s += if polar {
        "freq,mag_db,phase_deg"
    } else {
        "freq,re,im"
    };
    s += if coh.is_some() { ",coherence\n" } else { "\n" };
    for (k, (f, g)) in f.iter().zip(g).enumerate() {
        let (a, b) = if polar {
            (20.0 * g.norm().log10(), g.arg().to_degrees())
        } else {
            (g.re, g.im)
        };
        write!(s, "{f:e},{a:e},{b:e}").unwrap();
        if let Some(c) = coh {
            write!(s, ",{:e}", c[k]).unwrap();
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

fn sorted(mut p: Vec<Complex64>) -> Vec<Complex64> {
    p.sort_by(|x, y| (x.im, x.re).partial_cmp(&(y.im, y.re)).unwrap());
    p
}

fn json_poles(j: &serde_json::Value) -> Vec<Complex64> {
    let p = j["poles"].as_array().unwrap().iter();
    p.map(|z| Complex64::new(z[0].as_f64().unwrap(), z[1].as_f64().unwrap()))
        .collect()
}

fn max_pole_error(a: Vec<Complex64>, b: Vec<Complex64>) -> f64 {
    assert_eq!(a.len(), b.len());
    sorted(a)
        .iter()
        .zip(&sorted(b))
        .map(|(x, y)| (x - y).norm())
        .fold(0.0, f64::max)
}

fn identify_frf(file: &Path, out: &Path, extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "identify",
        "--frf",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    args.extend(extra);
    let (ok, stdout, err) = run(&args);
    assert!(ok, "{err}");
    serde_json::from_str(stdout.trim()).unwrap()
}

#[test]
fn noise_free_re_im_and_mag_db_files_give_the_poles_to_1e_6() {
    let dir = tempfile::tempdir().unwrap();
    let sys = truth();
    // 200 log-spaced frequencies from 0.1 Hz to just below Nyquist (50 Hz).
    let f: Vec<f64> = (0..200)
        .map(|i| 0.1 * 499f64.powf(i as f64 / 199.0))
        .collect();
    let g = response(&sys, &f);
    let truth_poles = sys.poles().unwrap();
    for polar in [false, true] {
        let file = dir.path().join(format!("frf-{polar}.csv"));
        write_csv(&file, &f, &g, polar, None);
        let out = dir.path().join(format!("m-{polar}.h5"));
        let j = identify_frf(&file, &out, &["--dt", "0.01", "--order", "6"]);
        let err = max_pole_error(json_poles(&j), truth_poles.clone());
        eprintln!(
            "polar {polar}: pole error {err:.3e}, fit error {}",
            j["relative_error"]
        );
        // Measured: 1.2e-15 (re/im) and 9.3e-16 (mag_db/phase_deg), fit
        // errors 1.8e-13 and 5.8e-14; the target is 1e-6.
        assert!(err < 1e-6, "polar {polar}: pole error {err:.3e}");
        assert_eq!(j["order"], 6);
        assert_eq!(j["weighted"], false);
        assert!(j["relative_error"].as_f64().unwrap() < 1e-8, "{j}");
        assert_eq!(j["continuous_poles"].as_array().unwrap().len(), 3);
        // The file is a model file like identify's.
        let m = ModelFile::read(&out).unwrap();
        assert_eq!(m.sys.n_states(), 6);
        assert_eq!(m.meta.method.as_deref(), Some("frf"));
        assert_eq!(m.hankel_singular_values.len(), 6);
        assert!((m.sys.dt - DT).abs() < 1e-15);
    }
    // --fs is 1 / --dt; the energy rule finds the order from the drop.
    let file = dir.path().join("frf-false.csv");
    let j = identify_frf(
        &file,
        &dir.path().join("e.h5"),
        &["--fs", "100", "--energy", "0.999999"],
    );
    assert_eq!(j["order"], 6);
    // The text report names the figures.
    let (ok, out, err) = run(&[
        "identify",
        "--frf",
        file.to_str().unwrap(),
        "--dt",
        "0.01",
        "--order",
        "6",
        "--out",
        dir.path().join("t.h5").to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    for needle in [
        "order 6, weighted relative FRF error",
        "Hankel singular values:",
        "continuous pole 4.77",
        "wrote ",
    ] {
        assert!(out.contains(needle), "{needle}: {out}");
    }
}

/// Median over the band of ||G| - |H|| / |H| and of |arg(G / H)| in
/// degrees: the figures of the paper's Fig. 5 comparison.
fn fig5(g: &StateSpace, h: &StateSpace, band: &[f64]) -> (f64, f64) {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let pairs: Vec<(Complex64, Complex64)> = response(g, band)
        .into_iter()
        .zip(response(h, band))
        .collect();
    (
        median(
            pairs
                .iter()
                .map(|(x, y)| (x.norm() - y.norm()).abs() / y.norm())
                .collect(),
        ),
        median(
            pairs
                .iter()
                .map(|(x, y)| (x / y).arg().abs().to_degrees())
                .collect(),
        ),
    )
}

/// A noisy FRF of the truth: complex noise of relative standard deviation
/// 1% at the lowest frequency rising to 3% at the highest, with the
/// coherence an H1 estimate of one average would report for it
/// (relative standard deviation sqrt((1 - c) / (2 c))).
fn noisy_frf(sys: &StateSpace, f: &[f64]) -> (Vec<Complex64>, Vec<f64>) {
    let n = f.len();
    let (er, ei) = (
        white_noise(n, 1.0, None, DT, 21),
        white_noise(n, 1.0, None, DT, 22),
    );
    let mut coh = Vec::with_capacity(n);
    let g = response(sys, f)
        .into_iter()
        .enumerate()
        .map(|(k, g)| {
            let sigma = 0.01 + 0.02 * k as f64 / (n - 1) as f64;
            coh.push(1.0 / (1.0 + 2.0 * sigma * sigma));
            g * (Complex64::new(1.0, 0.0) + Complex64::new(er[k], ei[k]) * (sigma / 2f64.sqrt()))
        })
        .collect();
    (g, coh)
}

/// A seeded record of the truth: 8,000 samples of white input, output
/// noise at 40 dB SNR.
fn noisy_record(sys: &StateSpace) -> TimeSeries {
    let n = 8000;
    let u = Array2::from_shape_vec((n, 1), white_noise(n, 1.0, None, DT, 31)).unwrap();
    let mut y = sys.simulate(&u, None).unwrap();
    let std = y.std(0.0);
    let e = white_noise(n, 0.01 * std, None, DT, 32);
    y.iter_mut().zip(&e).for_each(|(v, e)| *v += e);
    TimeSeries::new(DT, y, u).unwrap()
}

#[test]
fn noisy_frf_against_the_truth_and_the_time_domain_route() {
    let dir = tempfile::tempdir().unwrap();
    let sys = truth();
    let f: Vec<f64> = (1..=400).map(|i| 49.9 * i as f64 / 400.0).collect();
    let (g, coh) = noisy_frf(&sys, &f);
    let file = dir.path().join("noisy.csv");
    write_csv(&file, &f, &g, false, Some(&coh));
    let frf_model = dir.path().join("frf.h5");
    let j = identify_frf(&file, &frf_model, &["--dt", "0.01", "--order", "6"]);
    assert_eq!(j["weighted"], true);
    let rec = dir.path().join("rec.h5");
    noisy_record(&sys).write_h5(&rec).unwrap();
    let time_model = dir.path().join("time.h5");
    let (ok, _, err) = run(&[
        "identify",
        rec.to_str().unwrap(),
        "--order",
        "6",
        "--observer-order",
        "60",
        "--markov",
        "120",
        "--out",
        time_model.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let fm = ModelFile::read(&frf_model).unwrap().sys;
    let tm = ModelFile::read(&time_model).unwrap().sys;
    // The same FRF without its coherence column: an unweighted fit.
    let plain = dir.path().join("plain.csv");
    write_csv(&plain, &f, &g, false, None);
    let plain_model = dir.path().join("plain.h5");
    identify_frf(&plain, &plain_model, &["--dt", "0.01", "--order", "6"]);
    let pm = ModelFile::read(&plain_model).unwrap().sys;
    let band: Vec<f64> = (1..=200).map(|i| 45.0 * i as f64 / 200.0).collect();
    let (mag, phase) = fig5(&fm, &sys, &band);
    let (pmag, pphase) = fig5(&pm, &sys, &band);
    let (tmag, tphase) = fig5(&tm, &sys, &band);
    let pole_err = max_pole_error(fm.poles().unwrap(), sys.poles().unwrap());
    eprintln!(
        "FRF route {mag:.5} / {phase:.4} deg, poles {pole_err:.3e}; unweighted {pmag:.5} / \
         {pphase:.4} deg; time route {tmag:.5} / {tphase:.4} deg"
    );
    // Measured (these seeds): the FRF route 0.00061 / 0.062 deg against the
    // truth, poles within 6.2e-4; unweighted 0.0022 / 0.110 deg; the time
    // route on the 40 dB record 0.00029 / 0.023 deg, so the FRF route is
    // 2.1x / 2.7x the time route's error (its 400 points of 1-3% noise
    // carry less information than 8,000 samples at 1% noise). Bounds: 2x
    // the measures, and the time route's factor at 4.
    assert!(
        mag < 0.0012 && phase < 0.12,
        "FRF route {mag:.5} / {phase:.4} deg"
    );
    assert!(pole_err < 1.2e-3, "pole error {pole_err:.3e}");
    assert!(
        mag < 0.5 * pmag && phase < pphase,
        "the coherence weights do not help: {mag:.5} / {phase:.4} deg against {pmag:.5} / \
         {pphase:.4} deg unweighted"
    );
    assert!(
        mag < 4.0 * tmag && phase < 4.0 * tphase,
        "FRF route {mag:.5} / {phase:.4} deg against the time route {tmag:.5} / {tphase:.4} deg"
    );
    // The two models are one plant to the nu-gap, and design takes the
    // FRF model as it takes identify's.
    let (ok, out, err) = run(&[
        "nugap",
        frf_model.to_str().unwrap(),
        time_model.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    let gap: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    // Measured: 0.0029.
    let gap = gap["nu_gap"].as_f64().unwrap();
    assert!(gap < 0.01, "nu-gap {gap:.4}");
    let ctrl = dir.path().join("c.h5");
    let (ok, _, err) = run(&[
        "design",
        frf_model.to_str().unwrap(),
        "--qu",
        "0.1",
        "--noise-var",
        "0.01",
        "--out",
        ctrl.to_str().unwrap(),
        "--json",
    ]);
    assert!(ok, "{err}");
    assert!(ctrl.exists());
}

#[test]
fn bad_files_and_options_are_refused_with_nothing_written() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &[&str], &str); 6] = [
        (
            "freq,mag,phase\n1,1,0\n2,1,0\n",
            &["--dt", "0.01", "--order", "1"],
            "column 'phase': the phase's unit is not stated; expected phase_deg",
        ),
        (
            "\u{feff}freq,re,imag\n1,1,0\n2,1,0\n",
            &["--dt", "0.01", "--order", "1"],
            "column 'imag': expected re and im",
        ),
        (
            "freq,re,im\n1,1,0\n1,1,0\n",
            &["--dt", "0.01", "--order", "1"],
            "frequency 1 Hz (data row 1) appears twice",
        ),
        (
            "freq,re,im\n1,1,0\n50,1,0\n",
            &["--dt", "0.01", "--order", "1"],
            "at or above the Nyquist frequency 50 Hz",
        ),
        (
            "freq,re,im\n1,1,0\n2,NaN,0\n",
            &["--dt", "0.01", "--order", "1"],
            "line 3, column 're': 'NaN' is not a finite number",
        ),
        (
            "freq,re,im\n1,1,0\n2,1,0\n",
            &["--order", "1"],
            "give --dt DT (s) or --fs RATE (Hz)",
        ),
    ];
    for (i, (text, opts, needle)) in cases.iter().enumerate() {
        let file = dir.path().join(format!("bad{i}.csv"));
        std::fs::write(&file, text).unwrap();
        let out = dir.path().join(format!("m{i}.h5"));
        let mut args = vec![
            "identify",
            "--frf",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(*opts);
        let (ok, stdout, err) = run(&args);
        assert!(!ok, "{text:?} should fail");
        assert!(
            err.contains(needle),
            "{text:?}: stderr lacks '{needle}': {err}"
        );
        if needle.contains("column") || needle.contains("frequency") {
            assert!(err.contains(&format!("bad{i}.csv")), "{err}");
        }
        assert!(stdout.is_empty() && !out.exists(), "{text:?} wrote output");
        assert!(!err.contains("panicked"), "{err}");
    }
    // Options of the time-domain route are refused with --frf.
    let file = dir.path().join("bad0.csv");
    let (ok, _, err) = run(&[
        "identify",
        "--frf",
        file.to_str().unwrap(),
        "--dt",
        "0.01",
        "--order",
        "1",
        "--markov",
        "20",
    ]);
    assert!(!ok && err.contains("--markov"), "{err}");
}
