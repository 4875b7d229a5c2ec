//! Model HDF5 files: datasets A, B, C, D, `hankel_singular_values` and
//! `markov` ((K+1) x q x p from Y_0); attribute `dt`; any string attributes.

use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use crate::timeseries::{atomic_write, read_str_attrs, write_str_attr};
use ndarray::{Array1, Array2, Array3};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone)]
pub struct ModelFile {
    pub sys: StateSpace,
    pub hankel_singular_values: Array1<f64>,
    /// Markov parameters Y_0 .. Y_K, shaped (K+1) x q x p.
    pub markov: Array3<f64>,
    pub attrs: BTreeMap<String, String>,
}

impl ModelFile {
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        atomic_write(path.as_ref(), |tmp| {
            let f = hdf5::File::create(tmp)?;
            f.new_attr::<f64>()
                .create("dt")?
                .write_scalar(&self.sys.dt)?;
            f.new_dataset_builder()
                .with_data(&self.sys.a.as_standard_layout())
                .create("A")?;
            f.new_dataset_builder()
                .with_data(&self.sys.b.as_standard_layout())
                .create("B")?;
            f.new_dataset_builder()
                .with_data(&self.sys.c.as_standard_layout())
                .create("C")?;
            f.new_dataset_builder()
                .with_data(&self.sys.d.as_standard_layout())
                .create("D")?;
            f.new_dataset_builder()
                .with_data(&self.hankel_singular_values)
                .create("hankel_singular_values")?;
            f.new_dataset_builder()
                .with_data(&self.markov)
                .create("markov")?;
            for (k, v) in &self.attrs {
                write_str_attr(&f, k, v)?;
            }
            Ok(())
        })
    }

    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let f = hdf5::File::open(path).map_err(|e| ControlError::file(path, e.to_string()))?;
        let dt = f
            .attr("dt")
            .and_then(|a| a.read_scalar::<f64>())
            .map_err(|_| ControlError::file(path, "missing root attribute 'dt' (f64)"))?;
        let mat = |name: &str| -> Result<Array2<f64>> {
            f.dataset(name)
                .and_then(|d| d.read_2d::<f64>())
                .map_err(|_| {
                    ControlError::file(
                        path,
                        format!("missing or malformed dataset '{name}' (2-D f64)"),
                    )
                })
        };
        let sys = StateSpace::new(mat("A")?, mat("B")?, mat("C")?, mat("D")?, dt)
            .map_err(|e| ControlError::file(path, e.to_string()))?;
        let hankel_singular_values = f
            .dataset("hankel_singular_values")
            .and_then(|d| d.read_1d::<f64>())
            .unwrap_or_else(|_| Array1::zeros(0));
        let markov = f
            .dataset("markov")
            .and_then(|d| d.read::<f64, ndarray::Ix3>())
            .unwrap_or_else(|_| Array3::zeros((0, sys.n_outputs(), sys.n_inputs())));
        let attrs = read_str_attrs(&f);
        Ok(ModelFile {
            sys,
            hankel_singular_values,
            markov,
            attrs,
        })
    }
}
