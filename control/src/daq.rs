//! What a lab's file needs before it is a record: the loop input checked to
//! the precision the numbers were printed or stored with, each column used
//! for one signal only, and MATLAB's own format recognised.

use ndarray::Array2;
use std::path::Path;

/// The first entry where u is not uw - uf to within `slack(k, j)`, as a
/// message. The shapes must agree.
pub fn loop_input_error(
    u: &Array2<f64>,
    uw: &Array2<f64>,
    uf: &Array2<f64>,
    slack: &dyn Fn(usize, usize) -> f64,
) -> Option<String> {
    u.indexed_iter().find_map(|((k, j), &u)| {
        let want = uw[[k, j]] - uf[[k, j]];
        ((u - want).abs() > slack(k, j)).then(|| {
            format!(
                "u[{k}, {j}] = {u:e} but uw - uf = {want:e}: a closed-loop record must have \
                 u = uw - uf (the plant input), to the precision of the data"
            )
        })
    })
}

/// The plant input of a record that stores u beside uw and uf: u checked
/// against uw - uf to within `slack` (the data's rounding), then uw - uf
/// itself, so that the record's u = uw - uf holds exactly. Without uw and
/// uf, or with shapes that disagree (the record's check names them), u as
/// it is.
pub fn settle_loop_input(
    u: Array2<f64>,
    uw: Option<&Array2<f64>>,
    uf: Option<&Array2<f64>>,
    slack: &dyn Fn(usize, usize) -> f64,
) -> Result<Array2<f64>, String> {
    match (uw, uf) {
        (Some(uw), Some(uf)) if uw.dim() == u.dim() && uf.dim() == u.dim() => {
            match loop_input_error(&u, uw, uf, slack) {
                Some(e) => Err(e),
                None => Ok(uw - uf),
            }
        }
        _ => Ok(u),
    }
}

/// Refuses a column given to two signals (`u=` naming the time column, or
/// the same column as `y`): `used` lists (signal, column) pairs.
pub fn distinct_columns<C: PartialEq + std::fmt::Display>(
    used: &[(&str, C)],
) -> Result<(), String> {
    for (i, (a, ca)) in used.iter().enumerate() {
        if let Some((b, _)) = used[..i].iter().find(|(_, cb)| cb == ca) {
            return Err(format!(
                "--columns: {ca} is given as both {b} and {a}; each column can be one signal only"
            ));
        }
    }
    Ok(())
}

/// The signature every HDF5 file has at offset 0, 512, 1024, ... (a
/// MATLAB v7.3 file has it at 512, after its text header).
const HDF5_SIGNATURE: &[u8] = b"\x89HDF\r\n\x1a\n";

/// Refuses a `.mat` file that is not HDF5 (MATLAB's default v7 format, v6
/// and v5, scipy's `savemat`) with what to do about it.
pub fn refuse_old_mat(path: &Path) -> Result<(), String> {
    use std::io::Read;
    let mut head = vec![0u8; 520];
    let got = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(|e| e.to_string())?;
    head.truncate(got);
    let hdf5 = [0, 512]
        .iter()
        .any(|&o| head.get(o..o + 8) == Some(HDF5_SIGNATURE));
    if hdf5 {
        return Ok(());
    }
    let text = String::from_utf8_lossy(&head[..head.len().min(116)]);
    if text.starts_with("MATLAB 5.0 MAT-file") {
        return Err(
            "a MATLAB MAT-file of version 5, 6 or 7 (MATLAB's default, and scipy's savemat); \
             cavity reads MAT-files of version 7.3 (HDF5): save the variables with \
             save(FILE, ..., '-v7.3') (scipy: write HDF5 with h5py), or export a CSV"
                .to_string(),
        );
    }
    Err("not an HDF5 file: a .mat record must be a MATLAB v7.3 MAT-file (save with '-v7.3')".into())
}

/// Whether dataset `name` of `g` holds float32 numbers (read as f64, they
/// carry float32's rounding).
pub fn is_float32(g: &hdf5::Group, name: &str) -> bool {
    use hdf5::types::{FloatSize, TypeDescriptor};
    g.dataset(name)
        .and_then(|d| d.dtype())
        .and_then(|t| t.to_descriptor())
        .is_ok_and(|t| t == TypeDescriptor::Float(FloatSize::U4))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    #[test]
    fn a_column_used_twice_is_refused() {
        distinct_columns(&[("time", 0), ("y", 1), ("u", 2)]).unwrap();
        let e = distinct_columns(&[("time", 0), ("y", 1), ("u", 0)]).unwrap_err();
        assert!(e.contains("0 is given as both time and u"), "{e}");
    }

    #[test]
    fn the_loop_input_is_checked_to_the_slack_then_formed() {
        let uw = array![[1.0], [2.0]];
        let uf = array![[0.25], [0.5]];
        let printed = array![[0.7500001], [1.5]];
        let u = settle_loop_input(printed.clone(), Some(&uw), Some(&uf), &|_, _| 1e-6).unwrap();
        assert_eq!(u, array![[0.75], [1.5]]);
        let e = settle_loop_input(printed, Some(&uw), Some(&uf), &|_, _| 1e-9).unwrap_err();
        assert!(
            e.contains("u[0, 0] = 7.500001e-1 but uw - uf = 7.5e-1"),
            "{e}"
        );
    }

    #[test]
    fn an_old_mat_file_is_told_to_save_with_v73() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v5.mat");
        let mut head = b"MATLAB 5.0 MAT-file, Platform: GLNXA64, Created on: Fri Jan  1".to_vec();
        head.resize(116, b' ');
        head.extend([0u8; 8]);
        head.extend([0x00, 0x01, b'I', b'M']);
        std::fs::write(&p, &head).unwrap();
        let e = refuse_old_mat(&p).unwrap_err();
        assert!(e.contains("save(FILE, ..., '-v7.3')"), "{e}");
        std::fs::write(&p, b"hello").unwrap();
        assert!(refuse_old_mat(&p).unwrap_err().contains("not an HDF5 file"));
    }

    /// Lab files as they come, read through the record readers.
    mod files {
        use crate::TimeSeries;
        use crate::columns::Columns;
        use crate::h5io;
        use crate::sampling::{Sampling, TimeUnit};
        use std::path::Path;

        fn read(p: &Path, cols: Option<&str>, s: Sampling) -> crate::Result<TimeSeries> {
            let c = cols.map(|c| Columns::parse(c).unwrap());
            TimeSeries::read_opts(p, c.as_ref(), &s)
        }

        /// time, y, uw, uf, u at 3 kHz; the signals printed to 8
        /// significant digits, the time to 6 decimals.
        fn daq_csv(n: usize, jitter: f64, decimals: usize) -> String {
            let mut s = String::from("time,y,u,uw,uf\n");
            for k in 0..n {
                let t = k as f64 / 3000.0 + jitter * ((k * 7919 % 13) as f64 / 6.0 - 1.0);
                let uw = (0.37 * k as f64).sin() * 1.234567;
                let uf = (0.11 * k as f64).cos() * 0.0987654321;
                let y = (0.05 * k as f64).sin();
                s.push_str(&format!(
                    "{t:.decimals$},{y:.7e},{:.7e},{uw:.7e},{uf:.7e}\n",
                    uw - uf
                ));
            }
            s
        }

        #[test]
        fn a_daq_csv_at_printed_precision_reads() {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("daq.csv");
            std::fs::write(&p, daq_csv(3000, 0.0, 6)).unwrap();
            let ts = read(&p, None, Sampling::default()).unwrap();
            assert!((ts.dt * 3000.0 - 1.0).abs() < 1e-9, "{}", ts.dt);
            let (uw, uf) = (ts.uw.as_ref().unwrap(), ts.uf.as_ref().unwrap());
            assert_eq!(ts.u, uw - uf);
            // A u that is off by more than its printed digits is refused.
            let text = daq_csv(50, 0.0, 6);
            let mut lines: Vec<String> = text.lines().map(String::from).collect();
            let f: Vec<String> = lines[10].split(',').map(String::from).collect();
            let u: f64 = f[2].parse::<f64>().unwrap() + 1e-3;
            lines[10] = format!("{},{},{u:.7e},{},{}", f[0], f[1], f[3], f[4]);
            std::fs::write(&p, lines.join("\n")).unwrap();
            let e = read(&p, None, Sampling::default()).unwrap_err().to_string();
            assert!(
                e.contains("u[9, 0] =") && e.contains("to the precision of the data"),
                "{e}"
            );
        }

        #[test]
        fn jittered_timestamps_and_a_bom_read() {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("bom.csv");
            std::fs::write(&p, format!("\u{feff}{}", daq_csv(500, 1e-7, 9))).unwrap();
            let ts = read(&p, None, Sampling::default()).unwrap();
            assert_eq!(ts.len(), 500);
            // The same jitter at a tolerance of 1e-4 of a step is refused.
            let strict = Sampling {
                tolerance: 1e-4,
                ..Sampling::default()
            };
            let e = read(&p, None, strict).unwrap_err().to_string();
            assert!(e.contains("not uniformly sampled"), "{e}");
        }

        #[test]
        fn dt_overrides_the_time_column_or_replaces_it() {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("gap.csv");
            // One dropped sample at row 3.
            std::fs::write(&p, "t,p,v\n0,1,0\n1,2,1\n2,3,0\n4,4,1\n5,5,0\n").unwrap();
            let e = read(&p, Some("time=t,y=p,u=v"), Sampling::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains("row 3 (time 4) is 2 after row 2"), "{e}");
            let given = Sampling {
                dt: Some(1.0),
                ..Sampling::default()
            };
            let ts = read(&p, Some("time=t,y=p,u=v"), given).unwrap();
            assert_eq!(ts.time.to_vec(), vec![0.0, 1.0, 2.0, 3.0, 4.0]);
            let ts = read(&p, Some("y=p,u=v"), given).unwrap();
            assert_eq!(ts.dt, 1.0);
            let e = read(&p, Some("y=p,u=v"), Sampling::default())
                .unwrap_err()
                .to_string();
            assert!(e.contains("or the sampling interval as --dt"), "{e}");
        }

        #[test]
        fn a_column_used_twice_names_both_signals() {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("twice.csv");
            std::fs::write(&p, "t,p,v\n0,1,0\n1,2,1\n2,3,0\n").unwrap();
            for (spec, msg) in [
                ("time=t,y=p,u=t", "'t' is given as both time and u"),
                ("time=t,y=p,u=1", "'p' is given as both u and y"),
            ] {
                let e = read(&p, Some(spec), Sampling::default())
                    .unwrap_err()
                    .to_string();
                assert!(e.contains(msg), "{spec}: {e}");
            }
        }

        #[test]
        fn time_in_ms_is_converted_to_seconds() {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("ms.csv");
            std::fs::write(&p, "time,y,u\n0,1,0\n0.5,2,1\n1.0,3,0\n1.5,3,0\n").unwrap();
            let ms = Sampling {
                time_unit: Some(TimeUnit::Ms),
                ..Sampling::default()
            };
            let ts = read(&p, None, ms).unwrap();
            assert!((ts.dt - 5e-4).abs() < 1e-15, "{}", ts.dt);
            assert_eq!(ts.units_of("time"), "s");
        }

        fn h5_record(p: &Path, dt: Option<f64>, time32: Option<Vec<f32>>, n: usize) {
            let f = hdf5::File::create(p).unwrap();
            if let Some(dt) = dt {
                h5io::write_scalar_attr(&f, "dt", dt).unwrap();
            }
            if let Some(t) = time32 {
                f.new_dataset_builder()
                    .with_data(&t)
                    .create("time")
                    .unwrap();
            }
            let y: Vec<f64> = (0..n).map(|k| (k as f64 * 0.1).sin()).collect();
            let u: Vec<f64> = (0..n).map(|k| (k as f64 * 0.3).cos()).collect();
            h5io::write_vector(&f, "y", &y[..]).unwrap();
            h5io::write_vector(&f, "u", &u[..]).unwrap();
        }

        #[test]
        fn a_float32_time_dataset_is_the_default_time() {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("f32.h5");
            // 30,000 samples at 3 kHz from t = 5 s: float32 rounds them by
            // up to 4.8e-7 s, 0.14% of a step.
            let n = 30_000;
            let t: Vec<f32> = (0..n).map(|k| (5.0 + k as f64 / 3000.0) as f32).collect();
            h5_record(&p, None, Some(t.clone()), n);
            let ts = read(&p, None, Sampling::default()).unwrap();
            assert!((ts.dt * 3000.0 - 1.0).abs() < 1e-6, "{}", ts.dt);
            // With a dt attribute ten times off, dt is named as wrong.
            h5_record(&p, Some(1.0 / 300.0), Some(t), n);
            let e = read(&p, None, Sampling::default()).unwrap_err().to_string();
            assert!(
                e.contains("the dt attribute is wrong: dt = 0.00333333"),
                "{e}"
            );
        }
    }
}
