//! `cavity spectrum` on a lab record: one peak per resonance on a noisy
//! estimate, the lab default segment, time in ms converted to seconds (Hz
//! on the table, the JSON and the figure), `--log-freq`, and the sampling
//! options refused when out of range.

use std::io::Write as _;

mod common;
use common::{cavity, text};

/// 20 s at 3 kHz of three noise-driven resonances (46, 126 and 269 Hz,
/// zeta 0.01 / 0.02 / 0.02, as a lab cavity's), written as a DAQ CSV with
/// its time in ms to 6 decimals.
fn write_lab_csv(path: &std::path::Path) {
    let (fs, n) = (3000.0, 60_000);
    let dt = 1.0 / fs;
    let e = cavity_control::signals::white_noise(n, 1.0, None, dt, 7);
    let mut x = vec![0.0; n];
    for (f, zeta, amp) in [(46.0, 0.01, 1.0), (126.0, 0.02, 0.5), (269.0, 0.02, 0.4)] {
        let w = std::f64::consts::TAU * f;
        let r = (-zeta * w * dt).exp();
        let th = w * (1.0f64 - zeta * zeta).sqrt() * dt;
        let (mut y1, mut y2) = (0.0, 0.0);
        for k in 0..n {
            let y = 2.0 * r * th.cos() * y1 - r * r * y2 + amp * e[k];
            x[k] += y;
            (y2, y1) = (y1, y);
        }
    }
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    writeln!(f, "time,y,u").unwrap();
    for k in 0..n {
        writeln!(f, "{:.6},{:.8e},{:.8e}", k as f64 * 1e3 * dt, x[k], e[k]).unwrap();
    }
}

#[test]
fn a_lab_record_in_ms_gives_one_peak_per_resonance_in_hz() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rig.csv");
    write_lab_csv(&p);
    let ps = p.to_str().unwrap();
    let o = cavity(&["spectrum", ps, "--time-unit", "ms", "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["freq_unit"], "Hz", "{j}");
    assert!(
        (j["dt"].as_f64().unwrap() - 1.0 / 3000.0).abs() < 1e-12,
        "{j}"
    );
    // The lab default: 8,192-sample segments, 13 of them in 60,000.
    assert_eq!(j["segment_len"], 8192, "{j}");
    assert_eq!(j["segments"], 13, "{j}");
    let mut f: Vec<f64> = j["peaks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["freq"].as_f64().unwrap())
        .collect();
    f.sort_by(f64::total_cmp);
    // --peaks 4 asks for four; the record has three resonances.
    assert_eq!(f.len(), 3, "{f:?}");
    // Each within its mode's half-power half-width zeta f (0.46, 2.5 and
    // 5.4 Hz): a noisy estimate's top may sit anywhere on the lobe's top.
    for (got, (want, zeta)) in f.iter().zip([(46.0, 0.01), (126.0, 0.02), (269.0, 0.02)]) {
        assert!((got - want).abs() < zeta * want, "{got} Hz vs {want} Hz");
    }

    // The table and the figure's axis say Hz; --log-freq draws a figure.
    let png = dir.path().join("psd.png");
    let o = cavity(&[
        "spectrum",
        ps,
        "--time-unit",
        "ms",
        "--png",
        png.to_str().unwrap(),
        "--log-freq",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(
        out.contains("f (Hz)") && out.contains("dt = 0.000333333333"),
        "{out}"
    );
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);

    // --fs in the record's unit (samples per ms) gives the same spectrum,
    // to the round-off of the time column's fitted step.
    let o = cavity(&["spectrum", ps, "--time-unit", "ms", "--fs", "3", "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let k: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let freqs = |v: &serde_json::Value| -> Vec<f64> {
        v["peaks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["freq"].as_f64().unwrap())
            .collect()
    };
    let (a, b) = (freqs(&k), freqs(&j));
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-9 * y, "{a:?} vs {b:?}");
    }
}

#[test]
fn sampling_options_out_of_range_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rig.csv");
    write_lab_csv(&p);
    let ps = p.to_str().unwrap();
    for (args, want) in [
        (
            vec!["--dt", "0"],
            "--dt 0: expected a positive sampling interval",
        ),
        (
            vec!["--fs=-3"],
            "--fs -3: expected a positive sampling rate",
        ),
        (vec!["--dt", "1", "--fs", "1"], "cannot be used with"),
        (vec!["--time-unit", "min"], "invalid value 'min'"),
        (
            vec!["--sampling-tolerance", "0.7"],
            "--sampling-tolerance 0.7: expected a fraction of a step in [0, 0.5)",
        ),
        (
            vec!["--prominence=-1"],
            "--prominence -1: expected a non-negative",
        ),
    ] {
        let mut a = vec!["spectrum", ps];
        a.extend(args.iter().copied());
        let o = cavity(&a);
        assert!(!o.status.success(), "{args:?}");
        assert!(
            text(&o.stderr).contains(want),
            "{args:?}: {}",
            text(&o.stderr)
        );
    }
}
