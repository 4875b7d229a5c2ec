//! End-to-end test of `cavity reproduce` on the cavity DNS (issue 5): the
//! whole Section 4 chain on the tiny case (cases/tiny-reproduce.toml, about
//! 1300 grid points, M = 0.6 design point and M = 0.5 off design). The
//! dynamic phasor stabilizes the tiny limit cycle, OCID + ERA identify the
//! stabilized loop, and the LQG regulator designed on the small model is
//! switched on at the limit cycle: the test asserts that this closed loop is
//! stable in the DNS (at both Mach numbers), that summary.json has the
//! issue's keys (with the off-design nu-gap at M = 0.5), and that a rerun
//! skips every stage. The tiny case runs with 100 x less measurement noise
//! than the paper (its [reproduce] table says why). A second test checks
//! that bad cases are refused before anything runs.

use cavity_control::TimeSeries;
use serde_json::Value;
use std::path::Path;
use std::time::Instant;

mod common;
use common::{cavity, root, text};

fn case(name: &str) -> String {
    root().join("cases").join(name).display().to_string()
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

/// The standard deviation: the sensor reads the absolute pressure, so its
/// RMS would be the mean pressure.
fn std_dev(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
}

/// The tiny case's measurement-noise std: sqrt(7.5e-9), 100 x below the
/// paper's variance (cases/tiny-reproduce.toml says why).
const NOISE_STD: f64 = 8.660_254e-5;

#[test]
fn tiny_chain_ocid_era_lqg_stabilizes_the_dns_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let out_s = out.display().to_string();
    let tiny = case("tiny-reproduce.toml");
    let t0 = Instant::now();
    let o = cavity(&["reproduce", &tiny, "--out", &out_s]);
    let stderr = text(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    eprintln!("chain: {:.0} s\n{stderr}", t0.elapsed().as_secs_f64());
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());

    // Every key of the issue.
    for (obj, keys) in [
        (&s["open_loop"], &["st_peaks", "levels_db"][..]),
        (
            &s["identification"],
            &["orders", "hankel_singular_values", "linearity"][..],
        ),
        (
            &s["identification"]["linearity"],
            &["additivity_err", "homogeneity_err"][..],
        ),
        (&s["design"], &["gain_margin_db", "phase_margin_deg"][..]),
    ] {
        for k in keys {
            assert!(obj.get(k).is_some(), "{k} missing from {obj}");
        }
    }
    let rows = s["closed_loop"].as_array().expect("closed_loop rows");
    for r in rows {
        for k in [
            "mach",
            "stable",
            "peak_reduction_db",
            "time_to_noise",
            "nu_gap",
            "noise_floor_bound_db",
        ] {
            assert!(r.get(k).is_some(), "{k} missing from closed_loop row {r}");
        }
    }

    // Stage `open_loop`'s records go on past the branch point (open_record_t = 115)
    // in runs of their own, from the start: the branches start at 100.
    for m in ["M0.5", "M0.6"] {
        let rec = TimeSeries::read(out.join(format!("runs/open-{m}-record/probes.h5"))).unwrap();
        let (t0, t1) = (rec.time[0], rec.time[rec.time.len() - 1]);
        assert!(t0 < 1.0 && (t1 - 115.0).abs() < 1e-6, "{m}: {t0} .. {t1}");
    }
    for r in rows {
        let seg = r["segment"].as_u64().unwrap_or(0);
        assert!(seg > 16 && seg <= 128, "segment {seg} in {r}");
    }

    // Stage `open_loop`: the tiny limit cycle's two peaks (St 0.40 and 0.72 measured).
    let st = s["open_loop"]["st_peaks"].as_array().expect("st_peaks");
    assert_eq!(st.len(), 2, "{st:?}");
    let ol_rms = num(&s["open_loop"]["rms"], "open_loop.rms");
    assert!(ol_rms > 10.0 * NOISE_STD, "open-loop RMS {ol_rms}");

    // Stage 2: the phasor holds the unstable flow near the noise level, so
    // the identification below is of a stabilized unstable flow. Measured:
    // limit cycle 1.19e-2, last 10 time units 2.06e-4 (2.4 noise std).
    assert_eq!(s["phasor"]["used"], Value::Bool(true));
    let lc = num(&s["phasor"]["limit_cycle_rms"], "phasor.limit_cycle_rms");
    let ph = num(&s["phasor"]["final_rms"], "phasor.final_rms");
    assert!(ph < 0.05 * lc, "phasor: {} against {lc}", s["phasor"]);

    // Stages 3-4: linear, two ERA orders, OCID (the phasor in the loop).
    let id = &s["identification"];
    assert_eq!(id["orders"], serde_json::json!([20, 12]));
    assert_eq!(id["method"], "ocid");
    let hsv = id["hankel_singular_values"].as_array().expect("hsv");
    assert!(hsv.len() >= 20, "{} Hankel singular values", hsv.len());
    // Fig. 5 figures: the estimate at the stated resolution and both
    // models' errors against it (refine = false: no held-out record).
    let fit = &id["fit_vs_spectral"];
    assert_eq!(fit["estimate"]["resolution"], 0.02, "{fit}");
    assert!(fit["estimate"]["segments"].as_u64().unwrap() >= 1, "{fit}");
    // A coherence from fewer than 4 segments is biased to 1: the summary
    // carries the caveat and summary.md prints no coherence figure.
    let segments = fit["estimate"]["segments"].as_u64().unwrap();
    assert_eq!(
        fit["estimate"]["coherence_caveat"].is_string(),
        segments < 4,
        "{fit}"
    );
    if segments < 4 {
        let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
        assert!(md.contains("n/a (< 4 segments)"), "{md}");
    }
    for n in ["20", "12"] {
        assert!(fit[n]["median_magnitude_error"].is_number(), "{n}: {fit}");
        assert!(fit[n]["median_phase_error_deg"].is_number(), "{n}: {fit}");
    }
    assert_eq!(fit["peaks"].as_array().map(|v| v.len()), Some(3), "{fit}");
    assert!(id["validation"].is_null());
    let lin = &id["linearity"];
    let tol = num(&lin["tolerance"], "linearity.tolerance");
    assert!(num(&lin["additivity_err"], "additivity_err") < tol);
    assert!(num(&lin["homogeneity_err"], "homogeneity_err") < tol);

    // Stage `design`: the LQG design on the 12-state model is stable with margins
    // (measured: radius 0.975, 5.2 dB, 39 deg).
    let d = &s["design"];
    let radius = num(
        &d["closed_loop_spectral_radius"],
        "closed_loop_spectral_radius",
    );
    assert!(radius < 1.0, "design closed-loop spectral radius {radius}");
    assert!(num(&d["gain_margin_db"], "gain_margin_db") > 0.0, "{d}");
    assert!(num(&d["phase_margin_deg"], "phase_margin_deg") > 0.0, "{d}");

    // Stage 6: the regulator holds the DNS at the noise level at M = 0.6.
    let machs: Vec<f64> = rows.iter().map(|r| num(&r["mach"], "mach")).collect();
    assert_eq!(machs, vec![0.5, 0.6]);
    let r = &rows[1];
    assert_eq!(r["stable"], Value::Bool(true), "M = 0.6: {r}");
    assert!(r["time_to_noise"].is_number(), "M = 0.6: {r}");
    // Measured: final RMS 7.37e-5 = 0.0057 x the open-loop 1.29e-2 (0.85
    // noise std, at the noise level after 130 time units); the noise std
    // itself is 0.0067 x, so 0.02 is 3 noise std: held down, not drifting.
    let fin = num(&r["final_rms"], "final_rms");
    assert!(
        fin < 0.02 * ol_rms,
        "final RMS {fin} against open loop {ol_rms}"
    );
    // Measured 39.5 dB at M = 0.6 (27.8 dB at 0.5).
    assert!(
        num(&r["peak_reduction_db"], "peak_reduction_db") > 20.0,
        "M = 0.6: {r}"
    );
    assert_eq!(rows[0]["stable"], Value::Bool(true), "M = 0.5: {}", rows[0]);

    // The closed-loop record itself: the measured sensor's std over the
    // last noise window (10 time units) is at the noise level.
    let ts = TimeSeries::read(out.join("runs/closed-M0.6/probes.h5")).unwrap();
    let y: Vec<f64> = ts.y.column(0).to_vec();
    let w = (10.0 / ts.dt).round() as usize;
    let tail = std_dev(&y[y.len() - w..]);
    assert!(tail < 1.5 * NOISE_STD, "closed-loop sensor std {tail}");

    // Stage `nu_gap`: the M = 0.5 model identified in the LQG loop against the
    // design model (measured nu-gap 0.713, winding condition holding); the
    // design point has no nu-gap of its own.
    let g = num(&rows[0]["nu_gap"], "M = 0.5 nu_gap");
    assert!(g > 0.0 && g < 1.0, "M = 0.5: nu-gap {g}");
    assert!(rows[1]["nu_gap"].is_null(), "{}", rows[1]);
    assert!(out.join("model-M0.5-10.h5").exists());
    let pairs = s["nu_gap"]["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 1, "{pairs:?}");
    assert!((num(&pairs[0]["nu_gap"], "pair nu_gap") - g).abs() < 1e-9);
    let m5 = &s["nu_gap"]["models"][0];
    assert_eq!(
        m5["unstable_poles"].as_array().map(|v| v.len()),
        Some(2),
        "{m5}"
    );

    // Stage `robust`: the loop-shaping regulator, its gain scan and its runs at
    // both Mach numbers. Measured: b = 0.417 of b_max 0.452 at weight gain
    // 7.9; the design point is held (1.27 noise std), M = 0.5 is not
    // (20 noise std), and the nu-gap 0.928 to the M = 0.5 model is beyond b.
    let rd = &s["robust"]["design"];
    let (b, bmax) = (num(&rd["b"], "robust b"), num(&rd["b_max"], "robust b_max"));
    assert!(b > 0.2 && b <= bmax, "{rd}");
    // 41 gains at each of robust_orders = [6, 12]; the design keeps the
    // largest b among the designs whose loop holds the 20-state model.
    let scan = rd["gain_scan"].as_array().unwrap();
    assert_eq!(scan.len(), 82);
    for o in [6, 12] {
        assert_eq!(scan.iter().filter(|r| r["order"] == o).count(), 41, "{o}");
    }
    let held = |r: &&Value| {
        r["large_model_spectral_radius"]
            .as_f64()
            .is_some_and(|x| x < 1.0)
    };
    let gmax = scan
        .iter()
        .filter(held)
        .filter_map(|r| r["b"].as_f64())
        .fold(0.0, f64::max);
    assert_eq!(
        gmax, b,
        "the scan keeps the largest b that holds the large model"
    );
    let chosen = scan.iter().find(|r| r["b"].as_f64() == Some(b)).unwrap();
    assert_eq!(rd["design_order"], chosen["order"], "{rd}");
    assert_eq!(rd["weight_gain"], chosen["gain"], "{rd}");
    let rc = s["robust"]["closed_loop"].as_array().unwrap();
    assert_eq!(rc.len(), 2);
    assert_eq!(rc[1]["mach"], 0.6);
    assert_eq!(rc[1]["stable"], Value::Bool(true), "{}", rc[1]);
    assert!(out.join("robust-12.h5").exists() && out.join("robust_vs_lqg.png").exists());
    for f in [
        "open_loop_spectra.png",
        "phasor_trace.png",
        "hankel_singular_values.png",
        "model_vs_spectral.png",
        "lqg_bode.png",
        "closed_loop_design.png",
        "closed_loop_mach.png",
        "spectra-M0.6.png",
        "nu_gap_chordal.png",
        "model-20.h5",
        "model-12.h5",
        "lqg-12.h5",
        "summary.md",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }

    // `cavity identify` on the chain's record, with the chain's settings
    // (cases/tiny-reproduce.toml: the sensor, ocid = "direct", K = 200, the
    // observer order the stage chose), writes the chain's model file.
    let p = s["identification"]["observer_order"].to_string();
    common::assert_cli_gives_the_chain_model(
        &out,
        "runs/identification/probes.h5",
        &[
            "--order",
            "20",
            "--observer-order",
            &p,
            "--markov",
            "200",
            "--ocid",
            "direct",
            "--outputs",
            "0",
            "--skip",
            "0",
        ],
        "model-20.h5",
    );

    check_envelope(&s, &out);

    // A rerun skips every stage (no DNS run) and gives the same summary.
    let t1 = Instant::now();
    let o = cavity(&["reproduce", &tiny, "--out", &out_s]);
    let secs = t1.elapsed().as_secs_f64();
    let stderr = text(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert_eq!(
        stderr.matches("done before, skipped").count(),
        15,
        "{stderr}"
    );
    // Measured well under a second; a DNS run would take tens of seconds.
    assert!(secs < 15.0, "rerun took {secs:.1} s");
    let s2: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s2["closed_loop"], s["closed_loop"]);

    // A regulator designed again on another model (here the 20-state one
    // put in the 12-state one's place) reruns the branches it drives: its
    // file's checksum is in their cases, so the old records are not taken
    // as complete.
    std::fs::copy(out.join("model-20.h5"), out.join("model-12.h5")).unwrap();
    // (--until: the later stages, the envelope's DNS among them, are not
    // what this checks.)
    let o = cavity(&[
        "reproduce",
        &tiny,
        "--out",
        &out_s,
        "--redo",
        "design",
        "--until",
        "closed_loop_design",
    ]);
    let stderr = text(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("run closed-M0.6: started from a checkpoint")
            && !stderr.contains("closed-M0.6: complete before"),
        "{stderr}"
    );
    let s3: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s3["design"]["controller_states"], 22, "{}", s3["design"]);
    assert_ne!(s3["closed_loop"], s["closed_loop"]);
}

/// The envelope stages on the envelope grid [0.5, 0.6]: a model at each Mach
/// number in the loop of a regulator that held it, the nu-gap map, the
/// certified family and its DNS check. The physics of the tiny case is not
/// asserted (its loop-shaping regulator does not hold M = 0.5); the
/// structure is, and the certificates are recomputed from the files.
fn check_envelope(s: &Value, out: &Path) {
    use cavity_control::certificate::margin;
    use cavity_control::controller_io::ControllerFile;
    use cavity_control::model_io::ModelFile;
    let e = &s["envelope"];
    assert_eq!(e["machs"], serde_json::json!([0.5, 0.6]), "{e}");
    let models = e["models"].as_array().expect("envelope.models");
    assert_eq!(models.len(), 2);
    for r in models {
        let held = r["held_by"]
            .as_str()
            .unwrap_or_else(|| panic!("not held: {r}"));
        // The loop-shaping regulator holds it, or it did not and the LQG does.
        let ls = &r["hold_evidence"]["loop_shaping"];
        assert_eq!(ls["stable"].as_bool(), Some(held == "robust-12.h5"), "{r}");
        if held != "robust-12.h5" {
            assert_eq!(held, "lqg-12.h5", "{r}");
            assert_eq!(
                r["hold_evidence"]["lqg"]["stable"],
                Value::Bool(true),
                "{r}"
            );
        }
        let fig = &r["fig5"]["held_out"];
        let frac = num(&fig["estimate"]["fraction_coherent"], "fraction_coherent");
        assert!((0.0..=1.0).contains(&frac), "{r}");
        assert!(fig["10"]["median_magnitude_error"].is_number(), "{r}");
        let modes = r["unstable_modes"].as_array().unwrap();
        assert_eq!(
            r["dns_growth"].as_array().unwrap().len(),
            modes.len(),
            "{r}"
        );
        for m in modes {
            assert!(num(&m["growth_rate"], "growth_rate") > 0.0, "{r}");
        }
        let u = num(&r["uncertainty_nu_gap"], "uncertainty");
        assert!((0.0..=1.0).contains(&u), "{r}");
        for k in ["model_file", "large_model_file", "held_out_model_file"] {
            assert!(out.join(r[k].as_str().unwrap()).exists(), "{k}: {r}");
        }
        // Every held point's flow was released from its regulator.
        let m = num(&r["mach"], "mach");
        assert!(
            out.join(format!("runs/envelope-release-M{m}/probes.h5"))
                .exists(),
            "{r}"
        );
        for d in r["dns_growth"].as_array().unwrap() {
            for k in ["after_release", "from_rest"] {
                let g = &d[k];
                assert!(
                    g.is_null() || num(&g["rate"], "rate").is_finite(),
                    "{k}: {d}"
                );
            }
        }
    }
    // The map: symmetric, zero on the diagonal, nu-gaps in [0, 1].
    for key in ["plain", "weighted"] {
        let m = &e["nu_gap"][key];
        for i in 0..2 {
            assert_eq!(num(&m[i][i], "diagonal"), 0.0);
            for j in 0..2 {
                let v = num(&m[i][j], "nu-gap");
                assert!(
                    (0.0..=1.0).contains(&v) && v == num(&m[j][i], "nu-gap"),
                    "{m}"
                );
            }
        }
    }
    assert_eq!(e["uncertainty"].as_array().map(Vec::len), Some(2));
    assert_eq!(e["chain_regulators"].as_array().map(Vec::len), Some(2));
    // The family: one to three regulators; each certificate implies a stable
    // loop with that model, recomputed here from the files.
    let regs = e["regulators"].as_array().expect("envelope.regulators");
    assert!(!regs.is_empty() && regs.len() <= 3, "{e}");
    let mut claimed = Vec::new();
    for r in regs {
        let k = ControllerFile::read(out.join(r["file"].as_str().unwrap()))
            .unwrap()
            .controller;
        for row in r["by_mach"].as_array().unwrap() {
            let m = num(&row["mach"], "mach");
            let file = models.iter().find(|x| x["mach"] == row["mach"]).unwrap()["model_file"]
                .as_str()
                .unwrap();
            let p = ModelFile::read(out.join(file)).unwrap().sys;
            let rho = p.feedback(&k, -1.0).unwrap().spectral_radius().unwrap();
            let b = margin(&p, &k).unwrap();
            assert!(
                (b - num(&row["b_unshaped"], "b_unshaped")).abs() < 1e-9,
                "M = {m}: {row}"
            );
            if row["certified"] == Value::Bool(true) {
                assert!(
                    rho < 1.0 && b > 0.0,
                    "certified at M = {m} but rho {rho}: {row}"
                );
                assert!(
                    num(&row["b"], "b") > num(&row["uncertainty"], "uncertainty"),
                    "{row}"
                );
            }
        }
        claimed.extend(
            r["claims"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| num(v, "claim")),
        );
    }
    claimed.sort_by(f64::total_cmp);
    assert_eq!(
        claimed,
        vec![0.5, 0.6],
        "every grid Mach number is claimed once"
    );
    // The DNS check: one row per claim and one halfway between the two,
    // with the closed-loop stages' measures.
    let dns = e["dns"].as_array().expect("envelope.dns");
    assert_eq!(dns.len(), 3, "{dns:?}");
    let mid: Vec<&Value> = dns
        .iter()
        .filter(|r| r["between_grid_points"] == Value::Bool(true))
        .collect();
    assert_eq!(mid.len(), 1, "{dns:?}");
    assert_eq!(num(&mid[0]["mach"], "mach"), 0.55);
    assert_eq!(mid[0]["certified"], Value::Bool(false));
    assert!(out.join("runs/open-M0.55/probes.h5").exists());
    for r in dns {
        assert!(
            r["stable"].is_boolean() && r["peak_reduction_db"].is_number(),
            "{r}"
        );
        assert_eq!(
            r["peak_reduction_ci95_db"].as_array().map(Vec::len),
            Some(2),
            "{r}"
        );
    }
    let uncert = e["uncertifiable_machs"].as_array().unwrap();
    let certified: usize = regs
        .iter()
        .map(|r| r["certified_machs"].as_array().unwrap().len())
        .sum();
    assert!(
        certified + uncert.len() >= 2,
        "each Mach number certified or explained"
    );
    for f in [
        "envelope_nu_gap.png",
        "envelope_nu_gap_weighted.png",
        "envelope_models.json",
        "envelope_family.json",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

/// Writes `text` as a case file in `dir`.
fn write_case(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

#[test]
fn bad_reproduce_cases_are_refused_before_anything_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let tiny = std::fs::read_to_string(case("tiny-reproduce.toml")).unwrap();
    let refused = |name: &str, body: &str, expect: &[&str]| {
        let c = write_case(tmp.path(), name, body);
        let out = tmp.path().join(format!("out-{name}"));
        let o = cavity(&["reproduce", &c, "--out", &out.display().to_string()]);
        let e = text(&o.stderr);
        assert!(!o.status.success(), "{name}: accepted");
        for x in expect {
            assert!(e.contains(x), "{name}: {x:?} not in {e}");
        }
        assert!(!out.exists(), "{name}: output written for a refused case");
    };
    // The chain builds every stage's loop itself.
    refused(
        "control.toml",
        &format!("{tiny}\n[control]\nnoise = {{ variance = 1e-6 }}\n"),
        &["[control]", "without a [control] table"],
    );
    // A misspelt key is named, not ignored.
    refused(
        "key.toml",
        &tiny.replace("segment = ", "segmnt = "),
        &["[reproduce]", "unknown field `segmnt`"],
    );
    // orders = [large, small].
    refused(
        "orders.toml",
        &tiny.replace("orders = [20, 12]", "orders = [4, 12]"),
        &["bad value of orders"],
    );
    // The robust stage's weight and gamma factor are checked before any run.
    refused(
        "weight.toml",
        &tiny.replace(
            "segment = 128",
            "segment = 128\nrobust_weight = \"gain=1; zeros=-1\"",
        ),
        &["robust_weight", "the weight must be proper"],
    );
    refused(
        "gamma.toml",
        &tiny.replace("segment = 128", "segment = 128\nrobust_gamma_factor = 1.0"),
        &["bad value of robust_gamma_factor"],
    );
}
