//! Sampled input-output records and their files (the project's data contract).
//!
//! HDF5: root attribute `dt` (f64); root datasets `time` (N), `y` (N x q),
//! `u` (N x p); closed-loop records also carry `uw` and `uf` (N x p) with
//! u = uw - uf. A 1-D dataset is one channel. The other root attributes
//! (units, case TOML, program version, noise, ...) are kept in `meta`
//! ([`RecordMeta`]).
//!
//! CSV: a header row naming the columns `time`, `u` (or `uw`, `uf`), `y`;
//! several channels are `y0, y1, ...`, `u0, u1, ...`.

use crate::columns::Columns;
use crate::daq::{self, loop_input_error};
use crate::error::{ControlError, Result};
use crate::h5io;
pub use crate::record_meta::RecordMeta;
use crate::sampling::{self, AxisCheck, Sampling};
use ndarray::{Array1, Array2};
use std::path::Path;

mod assemble;
mod read_csv;
mod read_h5;

/// The units of a signal whose record states none.
const NO_UNITS: &str = "not given";

#[derive(Debug, Clone, PartialEq)]
pub struct TimeSeries {
    /// Sampling interval (seconds, or nondimensional time for the cavity).
    pub dt: f64,
    pub time: Array1<f64>,
    /// Outputs, N x q.
    pub y: Array2<f64>,
    /// Plant input, N x p (u = uw - uf in closed loop).
    pub u: Array2<f64>,
    /// External forcing, N x p (closed-loop records only).
    pub uw: Option<Array2<f64>>,
    /// Feedback controller output, N x p (closed-loop records only).
    pub uf: Option<Array2<f64>>,
    /// The record's attributes (units, case, version, noise, ...) and its
    /// datasets' units.
    pub meta: RecordMeta,
}

impl TimeSeries {
    /// An open-loop record; time is k * dt.
    pub fn new(dt: f64, y: Array2<f64>, u: Array2<f64>) -> Result<Self> {
        let n = y.nrows();
        let ts = TimeSeries {
            dt,
            time: Array1::from_shape_fn(n, |k| k as f64 * dt),
            y,
            u,
            uw: None,
            uf: None,
            meta: RecordMeta::default(),
        };
        ts.validate()?;
        Ok(ts)
    }

    /// A closed-loop record: u is formed as uw - uf.
    pub fn closed_loop(dt: f64, y: Array2<f64>, uw: Array2<f64>, uf: Array2<f64>) -> Result<Self> {
        if uw.dim() != uf.dim() {
            return Err(ControlError::invalid(format!(
                "uw is {:?} but uf is {:?}: they must have the same shape",
                uw.dim(),
                uf.dim()
            )));
        }
        let u = &uw - &uf;
        let mut ts = TimeSeries::new(dt, y, u)?;
        ts.uw = Some(uw);
        ts.uf = Some(uf);
        ts.validate()?;
        Ok(ts)
    }

    pub fn len(&self) -> usize {
        self.y.nrows()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn n_outputs(&self) -> usize {
        self.y.ncols()
    }
    pub fn n_inputs(&self) -> usize {
        self.u.ncols()
    }
    pub fn is_closed_loop(&self) -> bool {
        self.uw.is_some() && self.uf.is_some()
    }

    /// Checks shapes, finiteness and dt. Messages name the offending dataset.
    pub fn validate(&self) -> Result<()> {
        self.validate_with(&AxisCheck::default())
    }

    /// [`TimeSeries::validate`] with the time axis checked as `axis` says
    /// (a reader knows the rounding of its timestamps and where dt came from).
    pub fn validate_with(&self, axis: &AxisCheck) -> Result<()> {
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "dt = {} but it must be a positive finite number",
                self.dt
            )));
        }
        let n = self.len();
        if n == 0 {
            return Err(ControlError::invalid("the record has no samples"));
        }
        if self.time.len() != n {
            return Err(ControlError::invalid(format!(
                "mismatched lengths: time has {} samples but y has {n}",
                self.time.len()
            )));
        }
        let mut chans: Vec<(&str, &Array2<f64>)> = vec![("u", &self.u)];
        if let Some(uw) = &self.uw {
            chans.push(("uw", uw));
        }
        if let Some(uf) = &self.uf {
            chans.push(("uf", uf));
        }
        for (name, a) in &chans {
            if a.nrows() != n {
                return Err(ControlError::invalid(format!(
                    "mismatched lengths: {name} has {} samples but y has {n}",
                    a.nrows()
                )));
            }
            if a.ncols() != self.u.ncols() {
                return Err(ControlError::invalid(format!(
                    "{name} has {} channels but u has {}",
                    a.ncols(),
                    self.u.ncols()
                )));
            }
        }
        chans.push(("y", &self.y));
        for (name, a) in chans {
            if let Some((k, j)) = first_non_finite(a) {
                return Err(ControlError::invalid(format!(
                    "{name}[{k}, {j}] = {} : the data must be finite (no NaN or Inf)",
                    a[[k, j]]
                )));
            }
        }
        if let Some(k) = self.time.iter().position(|t| !t.is_finite()) {
            return Err(ControlError::invalid(format!(
                "time[{k}] = {} : the data must be finite (no NaN or Inf)",
                self.time[k]
            )));
        }
        sampling::check_time_axis(&self.time.to_vec(), self.dt, axis)
            .map_err(ControlError::invalid)?;
        if let (Some(uw), Some(uf)) = (&self.uw, &self.uf) {
            // u = uw - uf as the loop applied it: stored in f64 it is exact,
            // so anything past round-off is another signal. (A reader of
            // rounded data checks to its precision first, then forms u.)
            let slack = |k: usize, j: usize| {
                1e-12 * uw[[k, j]].abs().max(uf[[k, j]].abs()) + f64::MIN_POSITIVE
            };
            if let Some(msg) = loop_input_error(&self.u, uw, uf, &slack) {
                return Err(ControlError::invalid(msg));
            }
        }
        Ok(())
    }

    /// Reads .h5/.hdf5 or .csv, chosen by extension, and validates.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        Self::read_with(path, None)
    }

    /// Reads a record with its signals taken from the columns `cols`
    /// (`--columns`; None: the project's own names). `.mat` (MATLAB v7.3)
    /// is read as HDF5, its matrices transposed (MATLAB stores them
    /// column-major) and `dt` taken from a 1 x 1 dataset if there is no
    /// attribute.
    pub fn read_with(path: impl AsRef<Path>, cols: Option<&Columns>) -> Result<Self> {
        Self::read_opts(path, cols, &Sampling::default())
    }

    /// [`TimeSeries::read_with`] with the time axis taken as `sampling`
    /// says (time unit, `--dt`, tolerance of the sampling check).
    pub fn read_opts(
        path: impl AsRef<Path>,
        cols: Option<&Columns>,
        sampling: &Sampling,
    ) -> Result<Self> {
        let path = path.as_ref();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        // Each reader validates what it read.
        match ext.as_str() {
            "h5" | "hdf5" | "he5" => Self::read_h5_with(path, cols, false, sampling),
            "mat" => {
                daq::refuse_old_mat(path).map_err(|e| ControlError::file(path, e))?;
                Self::read_h5_with(path, cols, true, sampling)
            }
            "csv" => Self::read_csv_with(path, cols, sampling),
            _ => Err(ControlError::file(
                path,
                "unknown data format: expected a .h5, .mat (v7.3) or .csv file",
            )),
        }
    }

    pub fn read_h5(path: impl AsRef<Path>) -> Result<Self> {
        Self::read_h5_with(path.as_ref(), None, false, &Sampling::default())
    }

    /// Writes the record atomically: a temporary file beside the target,
    /// renamed into place, so a failure never leaves a half-written file.
    pub fn write_h5(&self, path: impl AsRef<Path>) -> Result<()> {
        h5io::write_h5_atomic(path.as_ref(), |f| {
            h5io::write_scalar_attr(f, "dt", self.dt)?;
            h5io::write_vector(f, "time", &self.time)?;
            h5io::write_matrix(f, "y", &self.y)?;
            h5io::write_matrix(f, "u", &self.u)?;
            if let Some(uw) = &self.uw {
                h5io::write_matrix(f, "uw", uw)?;
            }
            if let Some(uf) = &self.uf {
                h5io::write_matrix(f, "uf", uf)?;
            }
            let mut names = vec!["time", "y", "u"];
            names.extend(self.uw.as_ref().map(|_| "uw"));
            names.extend(self.uf.as_ref().map(|_| "uf"));
            for name in names {
                let ds = f.dataset(name)?;
                h5io::write_str_attr(&ds, "units", &self.units_of(name))?;
            }
            h5io::write_str_attr(f, "kind", h5io::kind::RECORD)?;
            self.meta.write(f)?;
            Ok(())
        })?;
        Ok(())
    }

    /// The units of dataset `name` (`time`, `y`, `u`, `uw`, `uf`): those of
    /// `meta.dataset_units` (what the record's dataset said, or what its
    /// writer set), `uw` and `uf` those of `u` when they have none, else
    /// "not given".
    pub fn units_of(&self, name: &str) -> String {
        let get = |n: &str| self.meta.dataset_units.get(n).cloned();
        get(name)
            .or_else(|| matches!(name, "uw" | "uf").then(|| get("u")).flatten())
            .unwrap_or_else(|| NO_UNITS.to_string())
    }

    pub fn read_csv(path: impl AsRef<Path>) -> Result<Self> {
        Self::read_csv_with(path.as_ref(), None, &Sampling::default())
    }

    pub fn write_csv(&self, path: impl AsRef<Path>) -> Result<()> {
        use std::fmt::Write as _;
        let chan = |base: &str, m: usize| -> Vec<String> {
            if m == 1 {
                vec![base.to_string()]
            } else {
                (0..m).map(|j| format!("{base}{j}")).collect()
            }
        };
        let mut header = vec!["time".to_string()];
        header.extend(chan("y", self.n_outputs()));
        let mut blocks: Vec<&Array2<f64>> = vec![&self.y];
        if let (Some(uw), Some(uf)) = (&self.uw, &self.uf) {
            header.extend(chan("uw", self.n_inputs()));
            header.extend(chan("uf", self.n_inputs()));
            blocks.push(uw);
            blocks.push(uf);
        } else {
            header.extend(chan("u", self.n_inputs()));
            blocks.push(&self.u);
        }
        let mut s = header.join(",");
        s.push('\n');
        for k in 0..self.len() {
            write!(s, "{:e}", self.time[k]).unwrap();
            for b in &blocks {
                for v in b.row(k) {
                    write!(s, ",{v:e}").unwrap();
                }
            }
            s.push('\n');
        }
        h5io::write_text_atomic(path.as_ref(), &s)?;
        Ok(())
    }
}

fn first_non_finite(a: &Array2<f64>) -> Option<(usize, usize)> {
    a.indexed_iter()
        .find(|(_, v)| !v.is_finite())
        .map(|(ij, _)| ij)
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// A 1-input record at dt = 0.5 with `time` and, optionally, uw / uf.
    fn lab(time: Vec<f64>, dt: f64) -> TimeSeries {
        let n = time.len();
        TimeSeries {
            dt,
            time: Array1::from(time),
            y: Array2::from_shape_fn((n, 1), |(k, _)| k as f64),
            u: Array2::from_shape_fn((n, 1), |(k, _)| (k % 3) as f64),
            uw: None,
            uf: None,
            meta: RecordMeta::default(),
        }
    }

    #[test]
    fn the_time_axis_and_the_loop_input_are_checked() {
        // Issue 14: each of these was accepted in silence.
        let good: Vec<f64> = (0..8).map(|k| k as f64 * 0.5).collect();
        assert!(lab(good.clone(), 0.5).validate().is_ok());
        let e = lab(good.clone(), 0.05).validate().unwrap_err().to_string();
        assert!(
            e.contains(
                "the dt attribute is wrong: dt = 0.05 but the time column is uniformly \
                        sampled at a step of 0.5 (10 x dt)"
            ),
            "{e}"
        );
        let mut skew = good.clone();
        skew[5] += 0.01;
        let e = lab(skew, 0.5).validate().unwrap_err().to_string();
        assert!(
            e.contains("not uniformly sampled: row 5 (time 2.51) is 0.51 after row 4"),
            "{e}"
        );
        // Uniform at another step than dt: dt is what is wrong.
        let drift: Vec<f64> = (0..8).map(|k| k as f64 * 0.5002).collect();
        let e = lab(drift, 0.5).validate().unwrap_err().to_string();
        assert!(e.contains("step of 0.5002 (1.0004 x dt)"), "{e}");
        let mut cl = lab(good, 0.5);
        let n = cl.len();
        let uw = Array2::from_shape_fn((n, 1), |(k, _)| k as f64 * 0.1);
        let uf = Array2::from_shape_fn((n, 1), |(k, _)| k as f64 * 0.01);
        cl.u = &uw - &uf;
        cl.uw = Some(uw);
        cl.uf = Some(uf);
        assert!(cl.validate().is_ok());
        cl.u[[3, 0]] += 8.9;
        let e = cl.validate().unwrap_err().to_string();
        assert!(e.contains("u[3, 0] = 9.17e0 but uw - uf = 2.7e-1"), "{e}");
    }

    #[test]
    fn a_dt_stored_as_text_is_called_not_a_number() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("lab.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            h5io::write_str_attr(&f, "dt", "0.001").unwrap();
            h5io::write_vector(&f, "y", &[1.0, 2.0][..]).unwrap();
            h5io::write_vector(&f, "u", &[0.0, 1.0][..]).unwrap();
        }
        let e = TimeSeries::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("root attribute 'dt' must be a number, but it is the string \"0.001\""),
            "{e}"
        );
    }

    fn sample() -> TimeSeries {
        let y = array![[0.0, 1.0], [0.5, 2.0], [1.0, 3.0]];
        let uw = array![[1.0], [0.0], [0.0]];
        let uf = array![[0.1], [0.2], [0.3]];
        let mut ts = TimeSeries::closed_loop(0.01, y, uw, uf).unwrap();
        ts.meta.units = Some("test".into());
        ts.meta.measurement_noise_variance = Some(7.5e-9);
        ts.meta.measurement_noise_seed = Some(7);
        ts.meta.extra.insert("y".into(), "measured".into());
        ts
    }

    #[test]
    fn h5_round_trip_keeps_everything() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.h5");
        let ts = sample();
        ts.write_h5(&p).unwrap();
        let back = TimeSeries::read(&p).unwrap();
        assert_eq!(back, ts);
        assert!(
            (&back.u - &array![[0.9], [-0.2], [-0.3]])
                .iter()
                .all(|v| v.abs() < 1e-15)
        );
    }

    /// A transposed (column-major) y is written in row-major order and
    /// reads back as the same matrix (hdf5 alone refuses such arrays).
    #[test]
    fn h5_writes_transposed_arrays() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.h5");
        let mut ts = sample();
        ts.y = array![[0.0, 0.5, 1.0], [1.0, 2.0, 3.0]].reversed_axes();
        assert!(!ts.y.is_standard_layout());
        ts.write_h5(&p).unwrap();
        let back = TimeSeries::read(&p).unwrap();
        assert_eq!(back.y, sample().y);
    }

    /// A probe record written by `cavity run` at d525b47 (before `h5io`)
    /// reads, and rewriting it gives the same record back.
    #[test]
    fn a_reference_probe_record_still_reads() {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/reference/tiny-loop/probes.h5"
        );
        let ts = TimeSeries::read(p).unwrap();
        assert!(ts.is_closed_loop() && ts.len() > 1);
        assert_eq!(ts.meta.status.as_deref(), Some("complete"));
        let dir = tempfile::tempdir().unwrap();
        let q = dir.path().join("again.h5");
        ts.write_h5(&q).unwrap();
        assert_eq!(TimeSeries::read(&q).unwrap(), ts);
    }

    #[test]
    fn csv_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.csv");
        let mut ts = sample();
        ts.meta = RecordMeta::default();
        ts.write_csv(&p).unwrap();
        let back = TimeSeries::read(&p).unwrap();
        assert_eq!(back.y, ts.y);
        assert_eq!(back.uf, ts.uf);
        assert!((back.dt - ts.dt).abs() < 1e-15);
    }

    #[test]
    fn bad_csv_header_names_the_column() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.csv");
        std::fs::write(&p, "time,pressure,u\n0,1,2\n1,2,3\n").unwrap();
        let e = TimeSeries::read(&p).unwrap_err().to_string();
        assert!(
            e.contains("bad CSV header") && e.contains("pressure"),
            "{e}"
        );
    }

    #[test]
    fn nan_and_length_mismatch_are_rejected() {
        let e = TimeSeries::new(0.1, array![[0.0], [f64::NAN]], array![[1.0], [0.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("y[1, 0]") && e.contains("NaN"), "{e}");
        let e = TimeSeries::new(0.1, array![[0.0], [1.0]], array![[1.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("mismatched lengths"), "{e}");
    }

    #[test]
    fn missing_dt_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("nodt.h5");
        {
            let f = hdf5::File::create(&p).unwrap();
            f.new_dataset_builder()
                .with_data(&array![1.0, 2.0])
                .create("y")
                .unwrap();
            f.new_dataset_builder()
                .with_data(&array![1.0, 2.0])
                .create("u")
                .unwrap();
        }
        let e = TimeSeries::read(&p).unwrap_err().to_string();
        assert!(e.contains("'dt'"), "{e}");
    }
}
