//! `cavity check`: the shipped cases validate, and every broken case in
//! tests/bad_cases/ fails with the message written in its `# expect:` line.

use std::path::Path;

mod common;
use common::{cavity, root, text};

#[test]
fn shipped_cases_are_valid() {
    for name in ["tiny", "default", "medium", "paper-m06"] {
        let p = root().join("cases").join(format!("{name}.toml"));
        let out = cavity(&["check", p.to_str().unwrap()]);
        assert!(out.status.success(), "{name}: {}", text(&out.stderr));
        let s = text(&out.stdout);
        for key in [
            "Re_D",
            "theta",
            "dt (D/a)",
            "points per theta",
            "x of the inflow plane",
            "steps per control sample",
            "memory estimate",
        ] {
            assert!(s.contains(key), "{name}: summary lacks {key}:\n{s}");
        }
    }
}

/// Every file in cases/ validates, whatever its plant (the Rijke cases were
/// refused with "unknown field" before `check` dispatched on the plant).
#[test]
fn every_file_in_cases_is_valid() {
    let mut n = 0;
    for e in std::fs::read_dir(root().join("cases")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        let out = cavity(&["check", p.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}: {}",
            p.display(),
            text(&out.stderr)
        );
        assert!(text(&out.stdout).contains("valid case"), "{}", p.display());
        n += 1;
    }
    assert!(n >= 9, "only {n} cases found");
}

#[test]
fn rijke_case_check_reports_the_tube_and_its_loop() {
    let p = root().join("cases/rijke-890.toml");
    let out = cavity(&["check", "--json", p.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["plant"], "rijke");
    assert_eq!(v["derived"]["samples"], 5001);
    assert_eq!(v["derived"]["closed_loop"], false);
    // The 890 mm tube's unstable mode (solver/src/rijke/mod.rs: 227 Hz).
    let m0 = &v["derived"]["modes"][0];
    assert!(
        (m0["freq_hz"].as_f64().unwrap() - 227.0).abs() < 1.0,
        "{m0}"
    );
    assert!(m0["growth_per_s"].as_f64().unwrap() > 0.0, "{m0}");
    // A [control] table is checked as `cavity run` builds it.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text_ = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &bad,
        format!("{text_}\n[control.feedback]\nkind = \"lti\"\nfile = \"none.h5\"\n"),
    )
    .unwrap();
    let out = cavity(&["check", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let e = text(&out.stderr);
    assert!(e.contains("none.h5"), "{e}");
}

/// `[reproduce]` is typed and checked by `check` as by `reproduce`.
#[test]
fn check_refuses_a_bad_reproduce_table() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = std::fs::read_to_string(root().join("cases/tiny.toml")).unwrap();
    for (table, expect) in [
        (
            "id_t = { a = 1 }",
            "[reproduce]: invalid type: map, expected f64",
        ),
        (
            "ocid = \"both\"",
            "[reproduce]: unknown variant `both`, expected `indirect` or `direct` in `ocid`",
        ),
        ("jobs = 0", "[reproduce]: bad value of jobs"),
        ("zz_unknown = 1", "[reproduce]: unknown field `zz_unknown`"),
        (
            "forcing_extra = [[0.3, 0.2, 1.0]]",
            "[reproduce]: bad value of forcing_extra",
        ),
        (
            "fit_st_band = [1.2, 0.25]",
            "[reproduce]: bad value of fit_st_band",
        ),
        (
            "fit_min_coherence = 1.5",
            "[reproduce]: bad value of fit_min_coherence",
        ),
        (
            "refine = true\nrefine_t = 30.0",
            "[reproduce]: bad value of refine_t",
        ),
        (
            "refine_forcing = \"psd\"",
            "[reproduce]: unknown variant `psd`, expected `bands` or `snr` in `refine_forcing`",
        ),
        (
            "stabilizer = \"lqg\"",
            "unknown variant `lqg`, expected `dynamic_phasor` or `none` in `stabilizer`",
        ),
        (
            "small_model = \"pod\"",
            "unknown variant `pod`, expected `era` or `band` in `small_model`",
        ),
        (
            "phasor_modes = [{ freq = 0.2 }]",
            "missing field `gain` in `phasor_modes`",
        ),
        // "snr" designs over forcing_band, which tiny.toml's chain has not.
        (
            "refine_forcing = \"snr\"",
            "[reproduce]: bad value of refine_forcing",
        ),
        (
            "refine_forcing_std = -1.0",
            "[reproduce]: bad value of refine_forcing_std",
        ),
        ("observer_orders = [0, 60]", "bad value of observer_orders"),
    ] {
        let p = dir.path().join("case.toml");
        std::fs::write(&p, format!("{tiny}\n[reproduce]\n{table}\n")).unwrap();
        let out = cavity(&["check", p.to_str().unwrap()]);
        let e = text(&out.stderr);
        assert!(!out.status.success(), "{table}: {e}");
        assert!(e.contains(expect), "{table}: {e}");
    }
}

#[test]
fn paper_case_has_the_paper_numbers() {
    let p = root().join("cases/paper-m06.toml");
    let out = cavity(&["check", "--json", p.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let d = &v["derived"];
    // theta = L / (L/theta) = 2 / 52.8 and Re_D = Re_theta / theta.
    assert!((d["theta"].as_f64().unwrap() - 2.0 / 52.8).abs() < 1e-12);
    assert!((d["re_d"].as_f64().unwrap() - 56.8 * 52.8 / 2.0).abs() < 1e-9);
    // The paper's grid: 1008 x 384 above the cavity, 240 x 96 inside.
    assert_eq!(v["grid"]["upper"], serde_json::json!([1008, 384]));
    assert_eq!(v["grid"]["cavity"], serde_json::json!([240, 96]));
    let spp = d["steps_per_sample"].as_u64().unwrap() as f64;
    assert!((d["dt"].as_f64().unwrap() * spp - 0.1).abs() < 1e-12);
}

#[test]
fn set_overrides_a_key_and_is_validated() {
    let p = root().join("cases/tiny.toml");
    let p = p.to_str().unwrap();
    let out = cavity(&["check", "--json", p, "--set", "flow.re_theta=113.6"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // doubling Re_theta doubles Re_D
    assert!((v["derived"]["re_d"].as_f64().unwrap() - 2.0 * 56.8 * 52.8 / 2.0).abs() < 1e-9);
    let out = cavity(&["check", p, "--set", "flow.mach=1.5"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("flow.mach"),
        "{}",
        text(&out.stderr)
    );
    let out = cavity(&["check", p, "--set", "flow.no_such_key=1"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("no_such_key"),
        "{}",
        text(&out.stderr)
    );
    let out = cavity(&["check", p, "--set", "flow.mach"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("KEY=VALUE"),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn missing_file_is_named() {
    let out = cavity(&["check", "no/such/case.toml"]);
    assert!(!out.status.success());
    let e = text(&out.stderr);
    assert!(e.contains("no/such/case.toml"), "{e}");
}

/// The expected-message alternatives are `|`-separated; all must appear.
fn expectations(p: &Path) -> Vec<String> {
    let s = std::fs::read_to_string(p).unwrap();
    let line = s
        .lines()
        .find_map(|l| l.strip_prefix("# expect:"))
        .unwrap_or_else(|| panic!("{} has no '# expect:' line", p.display()));
    line.split('|').map(|t| t.trim().to_string()).collect()
}

#[test]
fn every_bad_case_fails_with_its_message() {
    let dir = root().join("tests/bad_cases");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            let out = cavity(&["check", p.to_str().unwrap()]);
            let e = text(&out.stderr);
            assert!(!out.status.success(), "{} was accepted", p.display());
            assert!(out.stdout.is_empty(), "{}: printed a summary", p.display());
            let fname = p.file_name().unwrap().to_str().unwrap();
            assert!(
                e.contains(fname),
                "{fname}: the message does not name the file: {e}"
            );
            for want in expectations(&p) {
                assert!(e.contains(&want), "{fname}: message {e:?} lacks {want:?}");
            }
            names.push(p.file_stem().unwrap().to_str().unwrap().to_string());
        }
    }
    // The list of broken cases, each present.
    for want in [
        "unknown_key",
        "wrong_type",
        "mach_supersonic",
        "negative_re",
        "grid_too_small",
        "sponge_too_wide",
        "sample_dt_too_short",
        // issue 15: derived quantities out of range, integers beyond TOML's
        // range, non-finite floats (cavity and Rijke cases).
        "l_over_theta_huge",
        "re_theta_huge",
        "mach_tiny",
        "sample_dt_huge",
        "t_end_huge",
        "y_top_beyond_toml_integer",
        "x_out_beyond_toml_integer",
        "re_theta_beyond_toml_integer",
        "strength_beyond_toml_integer",
        "check_every_beyond_toml_integer",
        "strength_nan",
        "grid_too_large",
        "grid_count_negative",
        "rijke_sample_dt_tiny",
        "rijke_t_end_huge",
        "rijke_t_end_no_sample",
        "rijke_delay_huge",
        "rijke_seed_beyond_toml_integer",
        "rijke_initial_pressure_inf",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "tests/bad_cases/{want}.toml is missing"
        );
    }
}

/// `--set` goes through a parsed TOML value: the same number checks apply.
#[test]
fn set_values_are_checked_finite() {
    let p = root().join("cases/tiny.toml");
    let p = p.to_str().unwrap();
    let out = cavity(&["check", p, "--set", "flow.re_theta=nan"]);
    assert!(!out.status.success());
    let e = text(&out.stderr);
    assert!(
        e.contains("flow.re_theta = NaN: expected a finite number"),
        "{e}"
    );
}
