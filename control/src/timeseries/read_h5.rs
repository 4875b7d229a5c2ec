//! Reading a record from HDF5 (and MATLAB v7.3, which is HDF5).

use super::{NO_UNITS, TimeSeries};
use crate::columns::{Col, Columns};
use crate::daq;
use crate::error::{ControlError, Result};
use crate::h5io::{self, H5Reader};
use crate::record_meta::RecordMeta;
use crate::sampling::{self, ResolvedAxis, Sampling};
use ndarray::{Array2, ArrayD, Axis, Ix1, Ix2};
use std::path::Path;

/// The datasets `--columns` picked for each of the loop signals, as
/// (the project's name, the picked columns; None without `--columns`).
fn picks(cols: Option<&Columns>) -> [(&'static str, Option<&[Col]>); 4] {
    [
        ("y", cols.map(|c| c.y.as_slice())),
        ("u", cols.map(|c| c.u.as_slice())),
        ("uw", cols.map(|c| c.uw.as_slice())),
        ("uf", cols.map(|c| c.uf.as_slice())),
    ]
}

impl TimeSeries {
    pub(super) fn read_h5_with(
        path: &Path,
        cols: Option<&Columns>,
        matlab: bool,
        smp: &Sampling,
    ) -> Result<Self> {
        let r = H5Reader::open(path)?;
        r.expect_kind(h5io::kind::RECORD)?;
        if let Some(c) = cols {
            check_distinct(&r, c)?;
        }
        let [(_, py), (_, pu), (_, pw), (_, pf)] = picks(cols);
        let y = read_signal(&r, "y", py, matlab)?
            .ok_or_else(|| r.error("missing dataset 'y' (N x q)"))?;
        let u = read_signal(&r, "u", pu, matlab)?;
        let uw = read_signal(&r, "uw", pw, matlab)?;
        let uf = read_signal(&r, "uf", pf, matlab)?;
        let time_name = time_dataset(&r, cols)?;
        let axis = time_axis(&r, time_name.as_deref(), matlab, y.nrows(), smp)?;
        let u = loop_input(path, &r, cols, u, &uw, &uf)?;
        let mut meta = RecordMeta::read(&r)?;
        signal_units(&r, cols, time_name, &mut meta);
        TimeSeries::on_axis(path, axis, y, u, uw, uf, meta)
    }
}

/// `--columns` names no dataset twice.
fn check_distinct(r: &H5Reader, c: &Columns) -> Result<()> {
    let used: Vec<(&str, &Col)> = c
        .time
        .iter()
        .map(|t| ("time", t))
        .chain(
            [("y", &c.y), ("u", &c.u), ("uw", &c.uw), ("uf", &c.uf)]
                .into_iter()
                .flat_map(|(s, l)| l.iter().map(move |c| (s, c))),
        )
        .collect();
    daq::distinct_columns(&used).map_err(|e| r.error(e))?;
    Ok(())
}

/// A signal: the named datasets side by side (--columns), or the
/// project's own dataset of that name.
fn read_signal(
    r: &H5Reader,
    own: &str,
    picked: Option<&[Col]>,
    matlab: bool,
) -> Result<Option<Array2<f64>>> {
    let names: Vec<String> = match picked {
        None => vec![own.to_string()],
        Some([]) => return Ok(None),
        Some(c) => c
            .iter()
            .map(|c| match c {
                Col::Name(n) => Ok(n.clone()),
                Col::Index(i) => Err(r.error(format!(
                    "--columns: column {i}: an HDF5 file's signals are chosen by dataset \
                     name"
                ))),
            })
            .collect::<std::result::Result<_, _>>()?,
    };
    let mut parts = Vec::new();
    for n in &names {
        match read_channels(r, n, matlab)? {
            Some(a) => parts.push(a),
            None if picked.is_some() => {
                return Err(r.error(format!("--columns: no dataset '{n}'")).into());
            }
            None => return Ok(None),
        }
    }
    let views: Vec<_> = parts.iter().map(|a| a.view()).collect();
    ndarray::concatenate(Axis(1), &views)
        .map(Some)
        .map_err(|_| {
            r.error(format!("--columns: datasets {names:?} differ in length"))
                .into()
        })
}

/// The dataset holding the time axis: `--columns`' time=, else `time` if
/// the file has one.
fn time_dataset(r: &H5Reader, cols: Option<&Columns>) -> Result<Option<String>> {
    Ok(match cols.and_then(|c| c.time.clone()) {
        Some(Col::Name(t)) => Some(t),
        Some(Col::Index(i)) => {
            return Err(r
                .error(format!(
                    "--columns: time={i}: an HDF5 file's signals are chosen by dataset name"
                ))
                .into());
        }
        None => r.has("time").then(|| "time".to_string()),
    })
}

/// The record's time axis for `n` samples, from the dataset `time_name`,
/// the `dt` the file stores and what `smp` says.
fn time_axis(
    r: &H5Reader,
    time_name: Option<&str>,
    matlab: bool,
    n: usize,
    smp: &Sampling,
) -> Result<ResolvedAxis> {
    let time = match time_name {
        Some(t) => Some(
            read_channels(r, t, matlab)?
                .ok_or_else(|| r.error(format!("--columns: no dataset '{t}'")))?
                .column(0)
                .to_owned(),
        ),
        None => None,
    };
    // dt: the attribute; in a MATLAB file, a 1 x 1 dataset; else the
    // time dataset's mean step (or --dt).
    let stored_dt = if r.file().attr("dt").is_ok() {
        Some(r.f64_attr("dt")?)
    } else if matlab && r.has("dt") {
        Some(
            read_channels(r, "dt", true)?
                .and_then(|a| a.iter().next().copied())
                .ok_or_else(|| r.error("dataset 'dt' is empty"))?,
        )
    } else {
        None
    };
    let time_f32 = time_name.is_some_and(|t| daq::is_float32(r.file(), t));
    let resolution = match &time {
        Some(t) if time_f32 => sampling::f32_resolution(t.iter().copied()),
        _ => 0.0,
    };
    let time_units = time_name.and_then(|t| h5io::dataset_units(r.file(), t));
    sampling::resolve_axis(
        time.map(|t| t.to_vec()),
        stored_dt,
        n,
        smp,
        resolution,
        time_units.as_deref(),
    )
    .map_err(|e| r.error(e).into())
}

/// The plant input: dataset u, else uw - uf; with float32 loop signals,
/// u = uw - uf to float32's rounding.
fn loop_input(
    path: &Path,
    r: &H5Reader,
    cols: Option<&Columns>,
    u: Option<Array2<f64>>,
    uw: &Option<Array2<f64>>,
    uf: &Option<Array2<f64>>,
) -> Result<Array2<f64>> {
    let u = match (u, uw, uf) {
        (Some(u), _, _) => u,
        (None, Some(uw), Some(uf)) if uw.dim() == uf.dim() => uw - uf,
        _ => {
            return Err(ControlError::file(
                path,
                "missing dataset 'u' (N x p), or 'uw' and 'uf'",
            ));
        }
    };
    if uw.is_some() != uf.is_some() {
        return Err(ControlError::file(
            path,
            "a closed-loop record needs both 'uw' and 'uf'",
        ));
    }
    // float32 loop signals carry float32's rounding: u = uw - uf to it.
    let stored_f32 = |own: &str, picked: Option<&[Col]>| match picked {
        None => daq::is_float32(r.file(), own),
        Some(c) => c
            .iter()
            .any(|c| matches!(c, Col::Name(n) if daq::is_float32(r.file(), n))),
    };
    let loop_f32 = picks(cols)[1..]
        .iter()
        .any(|&(own, picked)| stored_f32(own, picked));
    Ok(match (uw, uf) {
        (Some(w), Some(f)) if loop_f32 => {
            let eps = f32::EPSILON as f64;
            daq::settle_loop_input(u, Some(w), Some(f), &|k, j| {
                eps * (w[[k, j]].abs() + f[[k, j]].abs()) + f64::MIN_POSITIVE
            })
            .map_err(|e| r.error(e))?
        }
        _ => u,
    })
}

/// Each signal's units into `meta`, from the first dataset it was read
/// from.
fn signal_units(
    r: &H5Reader,
    cols: Option<&Columns>,
    time_name: Option<String>,
    meta: &mut RecordMeta,
) {
    let first = |own: &str, picked: Option<&[Col]>| match picked {
        None => Some(own.to_string()),
        Some([Col::Name(n), ..]) => Some(n.clone()),
        Some(_) => None,
    };
    let sources = std::iter::once(("time", time_name))
        .chain(picks(cols).map(|(own, picked)| (own, first(own, picked))));
    for (signal, source) in sources {
        // "not given" is what `units_of` says of a signal without any.
        if let Some(units) = source
            .and_then(|n| h5io::dataset_units(r.file(), &n))
            .filter(|u| u != NO_UNITS)
        {
            meta.dataset_units.insert(signal.to_string(), units);
        }
    }
}

/// Reads a root dataset as N x m; a 1-D dataset is one channel. None if absent.
/// A dataset as N x channels: N, N x 1, or 1 x N (a row vector, as MATLAB
/// and some DAQs write a channel); `matlab`: every 2-D dataset transposed
/// (MATLAB stores matrices column-major, so its N x k is k x N in HDF5).
fn read_channels(r: &H5Reader, name: &str, matlab: bool) -> Result<Option<Array2<f64>>> {
    if !r.has(name) {
        return Ok(None);
    }
    let a: ArrayD<f64> = h5io::bounded_dataset(r.file(), name)
        .and_then(|d| d.read_dyn::<f64>())
        .map_err(|e| r.error(format!("dataset '{name}': {e}")))?;
    match a.ndim() {
        1 => {
            let a = a.into_dimensionality::<Ix1>().expect("ndim checked");
            Ok(Some(a.insert_axis(Axis(1))))
        }
        2 => {
            let a = a.into_dimensionality::<Ix2>().expect("ndim checked");
            if matlab || (a.nrows() == 1 && a.ncols() > 1) {
                Ok(Some(a.reversed_axes().as_standard_layout().to_owned()))
            } else {
                Ok(Some(a))
            }
        }
        d => Err(r
            .error(format!(
                "dataset '{name}' has {d} dimensions; expected N, N x channels or 1 x N"
            ))
            .into()),
    }
}
