//! The probe record `probes.h5`, written incrementally: extendable chunked
//! datasets that grow at each flush, so a killed run keeps its record up to
//! the last flush and a restart appends to it.
//!
//! Layout (the control crate's time-series contract, read by `cavity
//! identify`): root attribute `dt`; datasets `time` (N), `y` (N x q, the
//! measured probes: with the loop's measurement noise when one is set), `u`
//! (N x 1, u = uw - uf); with a `[control]` table also `uw`, `uf` (N x 1);
//! with noise `y_clean` (N x q, the probes without it); with an actuator
//! model `a` (N x 1, the body-force amplitude held over each interval).
//! String attributes: `units`, `case`, `program`, `probe_names`, `status`
//! and the meaning of the datasets; numeric ones: `measurement_noise_*`,
//! `initial_time`. Every dataset has a `units` attribute, and
//! `probe_position` (q x d, the probes in `probe_names`' order) says where
//! the probes are (its `axes` attribute names the coordinates).
//!
//! Rows are buffered in memory and written only at a flush, which replaces
//! the whole file atomically (see [`ProbeFile`]): readers never see a
//! partly written record.

use crate::workflow::status::RunStatus;
use anyhow::{Context, Result, bail};
use cavity_control::closed_loop::{MeasurementNoise, Sample};
use cavity_control::controllers::ControlConfig;
use cavity_control::h5io;
use cavity_control::timeseries::RecordMeta;
use ndarray::{Array1, Array2, s};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Which optional datasets a record has.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub q: usize,
    pub closed_loop: bool,
    pub noisy: bool,
    pub actuator: bool,
}

/// What a record's dataset holds, for its `units` attribute.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Signal {
    Time,
    Y,
    U,
}

impl Layout {
    /// The record's datasets in order: name, columns (None: the 1-D
    /// `time`) and what each holds. `create` makes them, `append` checks
    /// for them.
    fn datasets(&self) -> Vec<(&'static str, Option<usize>, Signal)> {
        let mut d = vec![
            ("time", None, Signal::Time),
            ("y", Some(self.q), Signal::Y),
            ("u", Some(1), Signal::U),
        ];
        if self.closed_loop {
            d.extend([("uw", Some(1), Signal::U), ("uf", Some(1), Signal::U)]);
        }
        if self.noisy {
            d.push(("y_clean", Some(self.q), Signal::Y));
        }
        if self.actuator {
            d.push(("a", Some(1), Signal::U));
        }
        d
    }

    /// The record of a run with `q` outputs in the loop `control` builds.
    pub fn of(q: usize, control: &ControlConfig) -> Layout {
        Layout {
            q,
            closed_loop: !control.is_empty(),
            noisy: control.noise.is_some_and(|n| n.variance > 0.0),
            actuator: control.actuator.is_some(),
        }
    }
}

/// What a record's datasets mean, for its attributes (the same keys for
/// every plant).
pub struct Meaning<'a> {
    pub units: &'a str,
    /// The `units` attributes of the datasets: of `time`, of `y` and
    /// `y_clean`, and of `u`, `uw`, `uf` and `a`.
    pub dataset_units: DatasetUnits<'a>,
    /// Each probe's coordinates (one row per probe, in `probe_names`'
    /// order).
    pub probe_position: Array2<f64>,
    /// The effective case text.
    pub case: &'a str,
    pub probe_names: String,
    pub y: &'a str,
    pub u: &'a str,
    /// Meaning of `y_clean` (written when the layout is noisy).
    pub y_clean: &'a str,
    /// Meaning of `a` (written when the layout has an actuator).
    pub a: &'a str,
}

/// The units of a record's datasets, and of its probes' coordinates.
#[derive(Debug, Clone, Copy)]
pub struct DatasetUnits<'a> {
    pub time: &'a str,
    pub y: &'a str,
    pub u: &'a str,
    pub position: &'a str,
    /// The names of `probe_position`'s columns.
    pub position_axes: &'a str,
}

impl DatasetUnits<'_> {
    fn of(&self, signal: Signal) -> &str {
        match signal {
            Signal::Time => self.time,
            Signal::Y => self.y,
            Signal::U => self.u,
        }
    }
}

impl Meaning<'_> {
    /// The attributes of a new record: units, case, program, probe names,
    /// the meaning of each dataset and the loop's measurement noise.
    pub fn meta(&self, layout: Layout, noise: &MeasurementNoise) -> RecordMeta {
        let mut extra = BTreeMap::new();
        let mut put = |k: &str, v: &str| extra.insert(k.to_string(), v.to_string());
        put("probe_names", &self.probe_names);
        put("y", self.y);
        put("u_meaning", self.u);
        if layout.noisy {
            put("y_clean", self.y_clean);
        }
        if layout.actuator {
            put("a", self.a);
        }
        RecordMeta {
            units: Some(self.units.to_string()),
            case: Some(self.case.to_string()),
            program: Some(crate::workflow::observers::program()),
            measurement_noise_variance: Some(noise.variance),
            measurement_noise_seed: Some(noise.seed),
            extra,
            ..RecordMeta::default()
        }
    }
}

/// Probe coordinates as the q x d matrix of `Meaning::probe_position`.
pub fn probe_position<const D: usize>(coords: &[[f64; D]]) -> Array2<f64> {
    Array2::from_shape_fn((coords.len(), D), |(i, j)| coords[i][j])
}

/// The record, written incrementally and always whole: each flush copies
/// the record so far to a temporary file beside it, appends the buffered
/// rows there, sets `status`, seals it with its checksum
/// (`cavity_control::h5io::integrity`) and renames it over `probes.h5`. So
/// a reader at any moment (another process, h5py, a second `cavity
/// spectrum`) opens either the previous flush's file or the new one, each
/// complete and sealed, and a run killed at any moment (SIGKILL, a power
/// cut) leaves the last flush's file intact. Between flushes the file is
/// not open at all (no HDF5 lock is held).
pub struct ProbeFile {
    path: PathBuf,
    /// The file the rows so far are in: `path` after the first flush; for
    /// a restart into another directory, the record beside the checkpoint.
    base: PathBuf,
    layout: Layout,
    /// Rows of `base` that belong to this record (a restart keeps those of
    /// its checkpoint, and drops later ones at its first flush).
    written: usize,
    pending: Vec<Sample>,
    /// The status last written.
    status: RunStatus,
    /// This value has written `path` (a resumed record not yet flushed has
    /// not: dropping it must not write one).
    touched: bool,
}

const CHUNK_ROWS: usize = 512;

/// Held while a record is rewritten, so that the last-signal path
/// ([`mark_status`]) never races a flush of the main thread.
static WRITING: Mutex<()> = Mutex::new(());

impl ProbeFile {
    /// Creates the file (replacing an old one, atomically) with its
    /// attributes (root `meta`, and the datasets' units and probe positions
    /// of `meaning`), no rows and status `running`.
    pub fn create(
        path: &Path,
        dt: f64,
        layout: Layout,
        meaning: &Meaning,
        meta: &RecordMeta,
    ) -> Result<Self> {
        let _w = WRITING.lock().unwrap_or_else(|e| e.into_inner());
        h5io::write_h5_atomic(path, |file| {
            h5io::write_scalar_attr(file, "dt", dt)?;
            let du = &meaning.dataset_units;
            for (name, cols, signal) in layout.datasets() {
                let ds = match cols {
                    None => file
                        .new_dataset::<f64>()
                        .chunk(CHUNK_ROWS)
                        .shape(0..)
                        .create(name)?,
                    Some(c) => file
                        .new_dataset::<f64>()
                        .chunk((CHUNK_ROWS, c))
                        .shape((0.., c))
                        .create(name)?,
                };
                h5io::write_str_attr(&ds, "units", du.of(signal))?;
            }
            h5io::write_matrix(file, "probe_position", &meaning.probe_position)?;
            let pos = file.dataset("probe_position")?;
            h5io::write_str_attr(&pos, "units", du.position)?;
            h5io::write_str_attr(&pos, "axes", du.position_axes)?;
            h5io::write_str_attr(file, "kind", h5io::kind::RECORD)?;
            RecordMeta {
                status: None,
                ..meta.clone()
            }
            .write(file)?;
            h5io::write_str_attr(file, "status", &RunStatus::Running.to_string())?;
            Ok(())
        })
        .with_context(|| format!("{}: cannot create the probe record", path.display()))?;
        Ok(ProbeFile {
            path: path.to_path_buf(),
            base: path.to_path_buf(),
            layout,
            written: 0,
            pending: Vec::new(),
            status: RunStatus::Running,
            touched: true,
        })
    }

    /// The record `from` (checked: its checksum, this layout's datasets, at
    /// least `keep` rows), to be continued at `path` with its first `keep`
    /// rows (those of the checkpoint restarted from). Nothing is written
    /// until the first [`flush`](Self::flush), so a refused restart leaves
    /// no file behind.
    pub fn resume(from: &Path, path: &Path, layout: Layout, keep: usize) -> Result<Self> {
        let err = || format!("{}: cannot open the probe record to append", from.display());
        let file = h5io::open_verified(from).with_context(err)?;
        for (name, cols, _) in layout.datasets() {
            let ds = file.dataset(name).with_context(|| {
                format!(
                    "{}: no dataset '{name}': the record was not written by this case's run",
                    from.display()
                )
            })?;
            let shape = ds.shape();
            if shape[0] < keep {
                bail!(
                    "{}: dataset '{name}' has {} rows but the checkpoint needs {keep}",
                    from.display(),
                    shape[0]
                );
            }
            if cols.is_some_and(|c| shape.get(1) != Some(&c)) {
                bail!(
                    "{}: dataset '{name}' has shape {shape:?}: expected {} columns",
                    from.display(),
                    cols.unwrap_or(0)
                );
            }
        }
        Ok(ProbeFile {
            path: path.to_path_buf(),
            base: from.to_path_buf(),
            layout,
            written: keep,
            pending: Vec::new(),
            status: RunStatus::Running,
            touched: false,
        })
    }

    pub fn push(&mut self, samples: Vec<Sample>) {
        self.pending.extend(samples);
    }

    /// Rows written or buffered.
    pub fn len(&self) -> usize {
        self.written + self.pending.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the buffered rows and `status`: a new sealed file renamed
    /// over the record (see [`ProbeFile`]).
    pub fn flush(&mut self, status: &RunStatus) -> Result<()> {
        let _w = WRITING.lock().unwrap_or_else(|e| e.into_inner());
        let n = self.written + self.pending.len();
        let base = self.base.clone();
        h5io::write_atomic(&self.path, |tmp| {
            std::fs::copy(&base, tmp)?;
            h5io::integrity::unseal(tmp)?;
            let file = hdf5::File::open_rw(tmp)?;
            self.append_rows(&file)?;
            h5io::replace_str_attr(&file, "status", &status.to_string())?;
            file.close()?;
            h5io::integrity::seal(tmp)?;
            Ok(())
        })
        .with_context(|| format!("{}: cannot write the probe record", self.path.display()))?;
        self.base = self.path.clone();
        self.written = n;
        self.pending.clear();
        self.status = status.clone();
        self.touched = true;
        Ok(())
    }

    /// Sets every dataset of `file` to `written` + pending rows, the
    /// pending ones written after the first `written`.
    fn append_rows(&self, file: &hdf5::File) -> hdf5::Result<()> {
        let (n0, m) = (self.written, self.pending.len());
        let n = n0 + m;
        let p = &self.pending;
        let q = self.layout.q;
        let grow = |name: &str, cols: usize, f: &dyn Fn(&Sample, usize) -> f64| {
            let ds = file.dataset(name)?;
            ds.resize((n, cols))?;
            let a = Array2::from_shape_fn((m, cols), |(k, j)| f(&p[k], j));
            ds.write_slice(&a, s![n0..n, ..])
        };
        let ds = file.dataset("time")?;
        ds.resize(n)?;
        ds.write_slice(&Array1::from_iter(p.iter().map(|s| s.t)), s![n0..n])?;
        grow("y", q, &|s, j| s.y_measured[j])?;
        grow("u", 1, &|s, _| s.u[0])?;
        if self.layout.closed_loop {
            grow("uw", 1, &|s, _| s.uw[0])?;
            grow("uf", 1, &|s, _| s.uf[0])?;
        }
        if self.layout.noisy {
            grow("y_clean", q, &|s, j| s.y[j])?;
        }
        if self.layout.actuator {
            grow("a", 1, &|s, _| s.plant_input[0])?;
        }
        Ok(())
    }
}

/// Rewrites the status of the record at `path` (rows as they are), by the
/// same whole-file replacement as a flush, and returns without releasing
/// the write lock when `hold` (the last-signal path, which ends the
/// process next: no flush may follow).
pub fn mark_status(path: &Path, status: &RunStatus, hold: bool) -> Result<()> {
    let w = WRITING.lock().unwrap_or_else(|e| e.into_inner());
    let res = h5io::write_atomic(path, |tmp| {
        std::fs::copy(path, tmp)?;
        h5io::integrity::unseal(tmp)?;
        let file = hdf5::File::open_rw(tmp)?;
        h5io::replace_str_attr(&file, "status", &status.to_string())?;
        file.close()?;
        h5io::integrity::seal(tmp)?;
        Ok(())
    })
    .with_context(|| format!("{}: cannot write the record's status", path.display()));
    if hold {
        std::mem::forget(w);
    }
    res
}

impl Drop for ProbeFile {
    fn drop(&mut self) {
        // A run that lets go of its record still running ended on an error
        // that returned early (an I/O error of another output, say): the
        // record says it failed, not `running`. Nothing here may panic.
        if self.touched && self.status == RunStatus::Running {
            let _ = self.flush(&RunStatus::failed(
                "the run stopped on an error before its end (its log or terminal says which)",
            ));
        }
    }
}
