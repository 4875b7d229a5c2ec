//! `cavity spectrum` on a lab record (issue 14): no case, so no --mach, the
//! frequencies in Hz; one tone is one peak; a record too short for its
//! resolution gets a warning.

use cavity_control::TimeSeries;
use ndarray::{Array1, Array2};

mod common;
use common::{cavity, text};

/// A DAQ record at 5 kHz: a 300 Hz tone over seeded noise.
fn lab(n: usize, path: &std::path::Path) {
    let dt = 2e-4;
    let mut s = 0x1234_5678_9abc_def1_u64;
    let mut noise = || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let y: Vec<f64> = (0..n)
        .map(|k| (2.0 * std::f64::consts::PI * 300.0 * k as f64 * dt).sin() + 0.05 * noise())
        .collect();
    TimeSeries {
        dt,
        time: Array1::from_shape_fn(n, |k| k as f64 * dt),
        y: Array2::from_shape_vec((n, 1), y).unwrap(),
        u: Array2::zeros((n, 1)),
        uw: None,
        uf: None,
        attrs: Default::default(),
    }
    .write_h5(path)
    .unwrap();
}

#[test]
fn a_lab_record_is_analysed_in_hz_with_one_peak_per_tone() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("daq.h5");
    lab(20000, &p);
    let o = cavity(&["spectrum", p.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["freq_unit"], "Hz");
    assert!(j["mach"].is_null());
    let peaks = j["peaks"].as_array().unwrap();
    let f0 = peaks[0]["freq"].as_f64().unwrap();
    assert!((f0 - 300.0).abs() < 2.0, "{f0}");
    assert!(peaks[0]["strouhal"].is_null());
    // No second peak within 3 bins of the tone.
    let df = j["freq_resolution"].as_f64().unwrap();
    for q in &peaks[1..] {
        let f = q["freq"].as_f64().unwrap();
        assert!((f - f0).abs() > 3.0 * df, "{f} next to {f0} (bin {df})");
    }
    assert!(!text(&o.stderr).contains("warning"), "{}", text(&o.stderr));
    let o = cavity(&["spectrum", p.to_str().unwrap()]);
    let out = text(&o.stdout);
    assert!(out.contains("f in Hz") && out.contains("f (Hz)"), "{out}");

    // 61 samples: a "peak", with a warning about the resolution.
    let short = dir.path().join("short.h5");
    lab(61, &short);
    let o = cavity(&["spectrum", short.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let too_long = cavity(&["spectrum", short.to_str().unwrap(), "--segment", "128"]);
    assert!(!too_long.status.success());
    assert!(
        text(&too_long.stderr).contains("--segment 128: only 61 samples"),
        "{}",
        text(&too_long.stderr)
    );
    assert!(
        text(&o.stderr).contains("too short to resolve and average, so the peaks are uncertain"),
        "{}",
        text(&o.stderr)
    );
}
