//! The last step of reading a record, shared by the CSV and HDF5 readers.

use super::TimeSeries;
use crate::error::{ControlError, Result};
use crate::record_meta::RecordMeta;
use crate::sampling::ResolvedAxis;
use ndarray::{Array1, Array2};
use std::path::Path;

impl TimeSeries {
    /// The record read from `path`: its signals on the resolved time axis
    /// (seconds: a converted unit is recorded as `s` in the metadata),
    /// checked with the axis's rules; an error names the file.
    pub(super) fn on_axis(
        path: &Path,
        axis: ResolvedAxis,
        y: Array2<f64>,
        u: Array2<f64>,
        uw: Option<Array2<f64>>,
        uf: Option<Array2<f64>>,
        mut meta: RecordMeta,
    ) -> Result<Self> {
        if axis.unit.is_some() {
            meta.dataset_units.insert("time".into(), "s".into());
        }
        let ts = TimeSeries {
            dt: axis.dt,
            time: Array1::from(axis.time),
            y,
            u,
            uw,
            uf,
            meta,
        };
        ts.validate_with(&axis.check)
            .map_err(|e| ControlError::file(path, e.to_string()))?;
        Ok(ts)
    }
}
