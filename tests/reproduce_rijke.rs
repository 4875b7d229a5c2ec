//! End-to-end test of `cavity reproduce` on the Rijke tube (`--quick`:
//! shorter records, a five-length sweep, nu-gap at three lengths): the
//! whole Section 5 chain runs, the LQG regulator designed on the identified
//! 8-state model stabilizes the tube at 890, 750 and 1030 mm from the limit
//! cycle, summary.json has the issue's keys, and a rerun skips every stage.

use serde_json::Value;
use std::path::Path;

mod common;
use common::cavity;

fn case(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(name)
        .display()
        .to_string()
}

fn num(v: &Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("{what} is not a number: {v}"))
}

#[test]
fn rijke_chain_stabilizes_all_three_lengths_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let out_s = out.display().to_string();
    let c890 = case("rijke-890.toml");
    let o = cavity(&["reproduce", &c890, "--out", &out_s, "--quick"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());

    // Stage 1: the calibrated limit cycle (226.95 Hz in the plant's table).
    let f = num(&s["open_loop"]["frequency_hz"], "open_loop.frequency_hz");
    assert!((f - 226.95).abs() < 1.0, "limit cycle at {f} Hz");
    assert!(
        s["open_loop"]["levels_db"]
            .as_array()
            .is_some_and(|v| !v.is_empty())
    );
    // Stages 3-5.
    assert_eq!(s["identification"]["orders"], serde_json::json!([150, 8]));
    assert!(
        s["identification"]["hankel_singular_values"]
            .as_array()
            .is_some_and(|v| v.len() >= 150)
    );
    let lin = &s["identification"]["linearity"];
    assert!(num(&lin["additivity_err"], "additivity_err") < 0.05);
    assert!(num(&lin["homogeneity_err"], "homogeneity_err") < 0.05);
    assert!(num(&s["design"]["gain_margin_db"], "gain_margin_db") > 0.0);
    assert!(num(&s["design"]["phase_margin_deg"], "phase_margin_deg") > 0.0);

    // Stages 6, 7, 9: the 890-mm design at the three lengths.
    let rows = s["closed_loop"].as_array().expect("closed_loop rows");
    let lengths: Vec<f64> = rows
        .iter()
        .map(|r| num(&r["length_mm"], "length_mm"))
        .collect();
    assert_eq!(lengths, vec![890.0, 750.0, 1030.0]);
    for r in rows {
        let l = num(&r["length_mm"], "length_mm");
        assert_eq!(r["stable"], Value::Bool(true), "{l} mm: {r}");
        // --quick measured 56.3, 67.8 and 38.5 dB (890, 750, 1030 mm; its
        // closed-loop window is 0.35 s long, and 1030 mm settles slowest);
        // the full run gives 58.6, 61.8 and 43.4 dB.
        let pr = num(&r["peak_reduction_db"], "peak_reduction_db");
        assert!(pr > 30.0, "{l} mm: peak reduction {pr} dB");
        // Measured 0.20, 0.19, 0.39 s.
        let ttn = num(&r["time_to_noise"], "time_to_noise");
        assert!(ttn < 0.6, "{l} mm: noise level after {ttn} s");
        let g = num(&r["nu_gap"], "nu_gap");
        assert!((0.0..=1.0).contains(&g), "{l} mm: nu-gap {g}");
    }
    // Stage 8.
    let sweep = s["length_sweep"].as_array().expect("length_sweep rows");
    assert_eq!(sweep.len(), 5);
    for r in sweep {
        assert_eq!(r["lqg_stable"], Value::Bool(true), "{r}");
        assert!(r["phase_shift_stable"].is_boolean(), "{r}");
    }
    check_envelope(&s, &out);
    for f in [
        "limit_cycle.png",
        "hankel_singular_values.png",
        "model_vs_spectral.png",
        "lqg_bode.png",
        "switch_on_890.png",
        "switch_on_750.png",
        "switch_on_1030.png",
        "spectra.png",
        "length_sweep.png",
        "nu_gap.png",
        "lqg-8.h5",
        "model-150.h5",
        "summary.md",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }

    // `cavity identify` on the chain's record, with the chain's settings
    // (--quick: observer order 155, K = 400, OCID's direct route), writes
    // the chain's model file.
    common::assert_cli_gives_the_chain_model(
        &out,
        "identification.h5",
        &[
            "--order",
            "150",
            "--observer-order",
            "155",
            "--markov",
            "400",
            "--ocid",
            "direct",
        ],
        "model-150.h5",
    );

    // A rerun skips every finished stage and gives the same summary.
    let o = cavity(&["reproduce", &c890, "--out", &out_s, "--quick"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert_eq!(stderr.matches("skipped").count(), 10, "{stderr}");
    let s2: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s2["closed_loop"], s["closed_loop"]);
    // The same directory with other settings is refused.
    let o = cavity(&["reproduce", &c890, "--out", &out_s]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("another case or with other settings"));
}

/// The envelope stage on the three quick lengths: two models per length,
/// certificates, a family of one to three loop-shaping regulators and the
/// simulated check of each length's member. The certificate rule is
/// checked on every row; the physics is the full run's (docs/rijke).
fn check_envelope(s: &Value, out: &std::path::Path) {
    use cavity_control::controller_io::ControllerFile;
    let e = &s["envelope"];
    assert_eq!(
        e["lengths_mm"],
        serde_json::json!([750.0, 890.0, 1030.0]),
        "{e}"
    );
    for u in e["uncertainty"].as_array().expect("envelope.uncertainty") {
        let g = num(&u["nu_gap"], "nu_gap");
        assert!((0.0..=1.0).contains(&g), "{u}");
    }
    let regs = e["regulators"].as_array().expect("envelope.regulators");
    assert!(!regs.is_empty() && regs.len() <= 3, "{e}");
    let mut claimed = Vec::new();
    for r in regs {
        let f = ControllerFile::read(out.join(r["file"].as_str().unwrap())).unwrap();
        assert!(f.controller.n_states() > 0);
        for row in r["by_length"].as_array().unwrap() {
            if row["certified"] == Value::Bool(true) {
                assert_eq!(row["stable"], Value::Bool(true), "{row}");
                assert!(
                    num(&row["b"], "b") > num(&row["uncertainty"], "uncertainty"),
                    "{row}"
                );
            }
        }
        claimed.extend(
            r["claims_mm"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| num(v, "claim")),
        );
    }
    claimed.sort_by(f64::total_cmp);
    assert_eq!(
        claimed,
        vec![750.0, 890.0, 1030.0],
        "every length claimed once: {e}"
    );
    let sim = e["simulation"].as_array().expect("envelope.simulation");
    assert_eq!(sim.len(), 3);
    for r in sim {
        assert!(
            r["stable"].is_boolean() && r["rms_reduction_db"].is_number(),
            "{r}"
        );
    }
    // The map: symmetric, zero on the diagonal, nu-gaps in [0, 1].
    for key in ["plain", "weighted"] {
        let m = &e["nu_gap"][key];
        for i in 0..3 {
            assert_eq!(num(&m[i][i], "diagonal"), 0.0, "{m}");
            for j in 0..3 {
                let v = num(&m[i][j], "nu-gap");
                assert!(
                    (0.0..=1.0).contains(&v) && v == num(&m[j][i], "nu-gap"),
                    "{m}"
                );
            }
        }
    }
    for f in ["envelope_nu_gap.png", "envelope_nu_gap_weighted.png"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    let certified: usize = regs
        .iter()
        .map(|r| r["certified_mm"].as_array().unwrap().len())
        .sum();
    let uncert = e["uncertifiable_mm"].as_array().unwrap().len();
    assert!(
        certified + uncert >= 3,
        "each length certified or explained: {e}"
    );
}

#[test]
fn a_dns_case_without_chain_settings_is_refused_with_a_clear_error() {
    // tiny.toml has no [reproduce] table, so the cavity chain has no
    // stabilizer to run; refused before anything is written.
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("d").display().to_string();
    let o = cavity(&["reproduce", &case("tiny.toml"), "--out", &out]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("tiny.toml") && e.contains("[reproduce]") && e.contains("phasor_modes"),
        "{e}"
    );
    assert!(!Path::new(&out).exists(), "no output for a refused case");
}
