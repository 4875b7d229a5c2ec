//! End-to-end tests of `cavity export`: an LQG regulator of an 8-state
//! lightly damped plant, exported to C, compiled with `cc` and run on a
//! recorded input in double and single precision; and exported to JSON.

use cavity_control::StateSpace;
use cavity_control::controller_io::ControllerFile;
use cavity_control::lqg::{self, LqgOptions};
use ndarray::{Array2, array, s};
use std::path::Path;
use std::process::{Command, Output};

mod common;

fn cavity(args: &[&str]) -> Output {
    // The other test of this process may still hold an HDF5 lock while
    // writing its own file; the child only reads, so locking is not needed.
    common::cavity_env(args, &[("HDF5_USE_FILE_LOCKING", "FALSE")])
}

/// Four lightly damped modes, one growing (|z| = 1.005), like a resonance
/// sampled well above its frequency.
fn plant() -> StateSpace {
    let blk = |r: f64, w: f64| array![[r * w.cos(), -r * w.sin()], [r * w.sin(), r * w.cos()]];
    let mut a = Array2::zeros((8, 8));
    for (i, (r, w)) in [(1.005, 0.05), (0.998, 0.12), (0.995, 0.3), (0.99, 0.7)]
        .into_iter()
        .enumerate()
    {
        a.slice_mut(s![2 * i..2 * i + 2, 2 * i..2 * i + 2])
            .assign(&blk(r, w));
    }
    StateSpace::new(
        a,
        array![[1.0], [0.3], [0.5], [-0.2], [0.4], [0.1], [-0.3], [0.2]],
        array![[0.2, 1.0, 0.5, 0.3, -0.4, 0.2, 0.1, 0.3]],
        array![[0.0]],
        1e-3,
    )
    .unwrap()
}

fn write_controller(path: &Path) -> ControllerFile {
    let opt = LqgOptions::new(0.1, 1e-2);
    let lqg = lqg::design(&plant(), &opt).unwrap();
    let cf = ControllerFile::from_design(&lqg, &opt, "model.h5");
    cf.write(path).unwrap();
    cf
}

const DRIVER: &str = r#"
#include <stdio.h>
#include "ctrl.h"
int main(int argc, char **argv)
{
    FILE *in = fopen(argv[1], "r");
    rig_state_d sd; rig_state_f sf;
    double y, ufd; float yf, uff;
    if (!in || argc < 2) return 2;
    rig_init_d(&sd); rig_init_f(&sf);
    while (fscanf(in, "%lf", &y) == 1) {
        yf = (float)y;
        rig_step_d(&sd, &y, &ufd);
        rig_step_f(&sf, &yf, &uff);
        printf("%.17g %.9g\n", ufd, (double)uff);
    }
    fclose(in);
    return 0;
}
"#;

/// `cavity export CTRL --format c --name rig` into `dir/ctrl.h`, the
/// header DRIVER includes; returns its path.
fn export_header(ctrl: &Path, dir: &Path) -> std::path::PathBuf {
    let header = dir.join("ctrl.h");
    let out = cavity(&[
        "export",
        ctrl.to_str().unwrap(),
        "--format",
        "c",
        "--name",
        "rig",
        "--out",
        header.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    header
}

/// Writes `raw` as the driver's input, compiles DRIVER against the header
/// `ctrl.h` in `dir` (strict C99) and runs it: (double, float) uf per sample.
fn run_driver(dir: &Path, raw: &[f64]) -> Vec<(f64, f64)> {
    let rec = dir.join("y.txt");
    let text: String = raw.iter().map(|v| format!("{v:.17e}\n")).collect();
    std::fs::write(&rec, text).unwrap();
    std::fs::write(dir.join("driver.c"), DRIVER).unwrap();
    let exe = dir.join("driver");
    let cc = Command::new("cc")
        .current_dir(dir)
        .args([
            "-std=c99",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
        ])
        .args(["-ffp-contract=off", "driver.c", "-o"])
        .arg(&exe)
        .output()
        .expect("cannot run cc");
    assert!(
        cc.status.success(),
        "{}",
        String::from_utf8_lossy(&cc.stderr)
    );
    let run = Command::new(&exe).arg(&rec).output().unwrap();
    assert!(run.status.success());
    String::from_utf8(run.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let mut it = l.split_whitespace().map(|v| v.parse::<f64>().unwrap());
            (it.next().unwrap(), it.next().unwrap())
        })
        .collect()
}

#[test]
fn c_header_compiles_and_tracks_in_double_and_float() {
    let dir = tempfile::tempdir().unwrap();
    // Issue 14: a path with `*/` ended the header's comment, and gcc read
    // the rest as code; and the step took the fluctuation, not the raw
    // sensor value, so a DSP fed raw pressures applied a constant force.
    let odd = dir.path().join("rig*");
    std::fs::create_dir(&odd).unwrap();
    let ctrl = odd.join("ctrl.h5");
    let mut cf = write_controller(&ctrl);
    const OFFSET: f64 = 0.714_286;
    cf.meta.y_offset = Some(vec![OFFSET]);
    cf.write(&ctrl).unwrap();
    let header = export_header(&ctrl, dir.path());
    let h = std::fs::read_to_string(&header).unwrap();
    assert!(h.contains("u = uw - uf") && h.contains("8 states"), "{h}");

    // The recorded input: a measurement like a noisy resonance.
    let n = 4000;
    // Seeded xorshift noise (the root package has no rand dependency).
    let mut state = 0x9e37_79b9_7f4a_7c15_u64;
    let mut noise = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let fluct: Vec<f64> = (0..n).map(|k| (0.05 * k as f64).sin() + noise()).collect();
    // What the sensor reads: the operating point plus the fluctuation.
    let raw: Vec<f64> = fluct.iter().map(|v| v + OFFSET).collect();
    let lines = run_driver(dir.path(), &raw);
    assert_eq!(lines.len(), n);

    assert!(h.contains("rig* /ctrl.h5") && !h.contains("rig*/"), "{h}");
    assert!(
        h.contains("rig_Y_OFFSET_d[1] = {7.1428599999999998e-1}"),
        "{h}"
    );
    // The Rust loop's LTI controller: e = y - y_offset, then the recursion.
    let e: Vec<f64> = raw.iter().map(|v| v - OFFSET).collect();
    let u = Array2::from_shape_vec((n, 1), e).unwrap();
    let want = cf.controller.simulate(&u, None).unwrap();
    let rms = |v: &mut dyn Iterator<Item = f64>| {
        let (s, c) = v.fold((0.0, 0), |(s, c), x| (s + x * x, c + 1));
        (s / c as f64).sqrt()
    };
    let out_rms = rms(&mut want.column(0).iter().copied());
    let err_d = rms(&mut lines.iter().zip(want.column(0)).map(|(l, w)| l.0 - w));
    let max_d = lines
        .iter()
        .zip(want.column(0))
        .map(|(l, w)| (l.0 - w).abs())
        .fold(0.0, f64::max);
    let err_f = rms(&mut lines.iter().map(|l| l.1 - l.0));
    let max_f = lines.iter().map(|l| (l.1 - l.0).abs()).fold(0.0, f64::max);
    eprintln!(
        "output rms {out_rms:.4e}; double vs Rust: rms {:.3e} max {:.3e}; float vs double: rms {:.3e} max {:.3e} (relative to output rms)",
        err_d / out_rms,
        max_d / out_rms,
        err_f / out_rms,
        max_f / out_rms
    );
    // Same recursion and coefficients; only the summation order of the
    // dot products differs (ndarray vs the C loop): round-off only.
    assert!(
        max_d / out_rms < 1e-12,
        "double C vs Rust {}",
        max_d / out_rms
    );
    // Float: TOLERANCE_F, see the comment at its definition.
    assert!(
        max_f / out_rms < TOLERANCE_F,
        "float vs double {} (rms {})",
        max_f / out_rms,
        err_f / out_rms
    );
}

/// Single precision vs double, max error over the record relative to the
/// output RMS. Measured 1.7e-6 (rms 3.8e-7) on this plant: float epsilon
/// 6e-8 amplified by the slow, lightly damped regulator poles that
/// integrate the rounding errors. 1e-5 leaves a factor ~6; a realization
/// that float could not track would be off by orders of magnitude more.
const TOLERANCE_F: f64 = 1e-5;

#[test]
fn json_round_trips_and_bad_input_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let ctrl = dir.path().join("ctrl.h5");
    let cf = write_controller(&ctrl);
    let js = dir.path().join("ctrl.json");
    let out = cavity(&[
        "export",
        ctrl.to_str().unwrap(),
        "--format",
        "json",
        "--out",
        js.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&js).unwrap()).unwrap();
    // serde_json writes shortest round-trip floats (ryu) and, with its
    // float_roundtrip feature (the workspace's), reads them back exactly.
    let back = cavity_control::export::from_json(&j).unwrap();
    let c = &cf.controller;
    assert_eq!(back.dt, c.dt);
    for (x, y) in [
        (&back.a, &c.a),
        (&back.b, &c.b),
        (&back.c, &c.c),
        (&back.d, &c.d),
    ] {
        assert_eq!(x, y);
    }
    assert_eq!(j["n_states"], 8);
    assert_eq!(j["design"]["qu"], 0.1);
    assert_eq!(j["design"]["model_file"], "model.h5");

    let bad = dir.path().join("bad.h");
    for (args, msg) in [
        (vec!["missing.h5", "--format", "c"], "missing.h5"),
        (
            vec![ctrl.to_str().unwrap(), "--format", "fortran"],
            "fortran",
        ),
        (
            vec![ctrl.to_str().unwrap(), "--format", "c", "--name", "1x"],
            "C identifier",
        ),
    ] {
        let mut a = vec!["export"];
        a.extend(&args);
        a.extend(["--out", bad.to_str().unwrap()]);
        let out = cavity(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(msg),
            "{args:?}: {err}"
        );
    }
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, vec!["ctrl.h5", "ctrl.json"]);
}

#[test]
fn a_controller_file_with_a_flipped_byte_is_refused_without_a_crash() {
    // Issue 15: one flipped byte crashed `export` inside libhdf5 (SIGSEGV in
    // H5HG_read / H5T__conv_vlen, reading the string attributes). Every
    // byte after the userblock is covered by its CRC-32 now.
    let dir = tempfile::tempdir().unwrap();
    let ctrl = dir.path().join("ctrl.h5");
    write_controller(&ctrl);
    let good = std::fs::read(&ctrl).unwrap();
    let bad = dir.path().join("bad.h5");
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    for k in 0..16 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        // Past the userblock (its checksum and parts table).
        let ub = cavity_control::h5io::integrity::USERBLOCK;
        let i = (ub + x % (good.len() as u64 - ub)) as usize;
        let mut b = good.clone();
        b[i] ^= 1 << (k % 8);
        std::fs::write(&bad, &b).unwrap();
        let o = cavity(&["export", bad.to_str().unwrap(), "--format", "json"]);
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            o.status.code().is_some(),
            "byte {i}: killed by a signal: {e}"
        );
        assert!(!o.status.success(), "byte {i}: accepted");
        assert!(
            e.contains("bad.h5") && e.contains("fails its CRC-32 check"),
            "byte {i}: {e}"
        );
    }
}

/// Issue 14, item 5: a design with an output limit (`cavity design
/// --u-max`) is exported with it. The C step clips uf exactly as the run's
/// LTI controller does (fed the same raw values: the same clipped outputs to
/// round-off), and the JSON carries `u_max`.
#[test]
fn an_output_limit_is_exported_and_clipped_as_the_loop_clips_it() {
    use cavity_control::controllers::{Controller, LtiController};
    let dir = tempfile::tempdir().unwrap();
    let ctrl = dir.path().join("ctrl.h5");
    let mut cf = write_controller(&ctrl);
    const OFFSET: f64 = 0.7;
    let n = 3000;
    let raw: Vec<f64> = (0..n)
        .map(|k| OFFSET + (0.05 * k as f64).sin() + 0.3 * (0.31 * k as f64).cos())
        .collect();
    // The limit: 40% of the largest unclipped |uf|, so it bites often.
    let mut free = LtiController::new(cf.controller.clone())
        .with_offset(&[OFFSET])
        .unwrap();
    let peak = raw
        .iter()
        .map(|&y| free.output(0.0, &[y])[0].abs())
        .fold(0.0, f64::max);
    let u_max: f64 = format!("{:.3e}", 0.4 * peak).parse().unwrap();
    cf.meta.y_offset = Some(vec![OFFSET]);
    cf.meta.u_max = Some(u_max);
    cf.write(&ctrl).unwrap();
    assert_eq!(ControllerFile::read(&ctrl).unwrap().u_max(), Some(u_max));
    export_header(&ctrl, dir.path());
    let c_out: Vec<f64> = run_driver(dir.path(), &raw).iter().map(|l| l.0).collect();
    // The run's controller, built as a case's [control.feedback] builds it.
    let mut loop_ctrl = LtiController::new(cf.controller.clone())
        .with_offset(&[OFFSET])
        .unwrap()
        .with_limit(cf.u_max())
        .unwrap();
    let rust: Vec<f64> = raw
        .iter()
        .map(|&y| loop_ctrl.output(0.0, &[y])[0])
        .collect();
    let clipped = rust.iter().filter(|v| v.abs() == u_max).count();
    assert!(
        clipped > n / 10,
        "the limit bit only {clipped} times of {n}"
    );
    assert!(rust.iter().all(|v| v.abs() <= u_max));
    let max = c_out
        .iter()
        .zip(&rust)
        .map(|(c, r)| (c - r).abs())
        .fold(0.0, f64::max);
    assert!(max < 1e-12, "C vs the loop's controller: {max:e}");
    let json = dir.path().join("ctrl.json");
    let out = cavity(&[
        "export",
        ctrl.to_str().unwrap(),
        "--format",
        "json",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(j["u_max"], serde_json::json!(u_max));
    // The numeric design attributes are numbers in the JSON too.
    assert!(
        j["design"]["control_riccati_residual"].is_f64(),
        "{}",
        j["design"]
    );
}
