//! Lab records (issue 14): `cavity spectrum` with no case, so no --mach, the
//! frequencies in Hz, one tone one peak, a warning for a record too short;
//! and `--columns` on DAQ-style CSV, HDF5 and MATLAB v7.3 files.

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
        meta: Default::default(),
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

fn identify_json(args: &[&str]) -> serde_json::Value {
    let mut a = vec!["identify"];
    a.extend_from_slice(args);
    a.extend_from_slice(&["--order", "2", "--markov", "30", "--json"]);
    let o = cavity(&a);
    assert!(o.status.success(), "{:?}: {}", args, text(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn poles(j: &serde_json::Value) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = j["poles"]
        .as_array()
        .unwrap()
        .iter()
        .map(|z| (z[0].as_f64().unwrap(), z[1].as_f64().unwrap().abs()))
        .collect();
    p.sort_by(|a, b| a.partial_cmp(b).unwrap());
    p
}

#[test]
fn columns_map_daq_names_in_csv_hdf5_and_matlab_files() {
    // Issue 14: a `#` comment, an extra column and DAQ names were refused,
    // and MATLAB's row vectors too.
    let dir = tempfile::tempdir().unwrap();
    let n = 600;
    let dt = 1e-3;
    let (u, y) = common::second_order(n);
    let mut csv =
        String::from("# rig 3, 2026-12-18\n# mic in Pa, speaker in V\nt_s,temp_C,mic_Pa,spk_V\n");
    for k in 0..n {
        csv.push_str(&format!("{},{},{},{}\n", k as f64 * dt, 21.5, y[k], u[k]));
    }
    let p = dir.path().join("daq.csv");
    std::fs::write(&p, &csv).unwrap();
    let o = cavity(&["identify", p.to_str().unwrap(), "--order", "2"]);
    assert!(
        text(&o.stderr).contains("column 1 is 't_s'") && text(&o.stderr).contains("--columns"),
        "{}",
        text(&o.stderr)
    );
    let out = dir.path().join("m.h5");
    let by_name = identify_json(&[
        p.to_str().unwrap(),
        "--columns",
        "time=t_s,y=mic_Pa,u=spk_V",
        "--out",
        out.to_str().unwrap(),
    ]);
    let by_index = identify_json(&[
        p.to_str().unwrap(),
        "--columns",
        "time=0,y=2,u=3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(poles(&by_name), poles(&by_index));
    // The plant's poles: z^2 - 1.5 z + 0.7 = 0.
    let (re, im) = (0.75, (0.7f64 - 0.5625).sqrt());
    for (a, b) in poles(&by_name) {
        assert!((a - re).abs() < 1e-6 && (b - im).abs() < 1e-6, "{a} {b}");
    }
    let o = cavity(&[
        "identify",
        p.to_str().unwrap(),
        "--order",
        "2",
        "--columns",
        "time=t_s,y=mic,u=spk_V",
    ]);
    assert!(
        text(&o.stderr).contains("no column 'mic'; the header names t_s, temp_C, mic_Pa, spk_V"),
        "{}",
        text(&o.stderr)
    );

    // HDF5 with its own dataset names, and a MATLAB v7.3-style file: 1 x N
    // row vectors and dt as a 1 x 1 dataset.
    let h = dir.path().join("daq.h5");
    {
        let f = hdf5::File::create(&h).unwrap();
        f.new_attr::<f64>()
            .create("dt")
            .unwrap()
            .write_scalar(&dt)
            .unwrap();
        f.new_dataset_builder().with_data(&y).create("mic").unwrap();
        let row = ndarray::Array2::from_shape_vec((1, n), u.clone()).unwrap();
        f.new_dataset_builder()
            .with_data(&row)
            .create("spk")
            .unwrap();
    }
    let j = identify_json(&[
        h.to_str().unwrap(),
        "--columns",
        "y=mic,u=spk",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(poles(&j), poles(&by_name));
    let mat = dir.path().join("daq.mat");
    {
        let f = hdf5::File::create(&mat).unwrap();
        let col = |v: &[f64]| ndarray::Array2::from_shape_vec((1, n), v.to_vec()).unwrap();
        f.new_dataset_builder()
            .with_data(&col(&y))
            .create("y")
            .unwrap();
        f.new_dataset_builder()
            .with_data(&col(&u))
            .create("u")
            .unwrap();
        f.new_dataset_builder()
            .with_data(&ndarray::array![[dt]])
            .create("dt")
            .unwrap();
    }
    let j = identify_json(&[mat.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(poles(&j), poles(&by_name));
}
