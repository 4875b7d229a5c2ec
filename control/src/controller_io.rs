//! Controller HDF5 files (the data contract of issue 2):
//!
//! * datasets A, B, C, D: the regulator mapping the measurement y to uf,
//!   with the plant receiving u = uw - uf;
//! * datasets K (state-feedback gain), L (predictor gain), X (control
//!   Riccati solution), Y (filter Riccati solution);
//! * attributes: dt, qu, noise_var, process_var (f64), actuator_wn,
//!   actuator_zeta, actuator_k (f64, only with an actuator), model_file and
//!   sign_convention (strings), plus any further string attributes.

use crate::error::{ControlError, Result};
use crate::lqg::{Actuator, Lqg, LqgOptions};
use crate::lti::StateSpace;
use crate::timeseries::{atomic_write, read_str_attrs, write_str_attr};
use ndarray::Array2;
use std::collections::BTreeMap;
use std::path::Path;

pub const SIGN_CONVENTION: &str = "controller maps y to uf; plant input u = uw - uf";

#[derive(Debug, Clone)]
pub struct ControllerFile {
    /// y -> uf.
    pub controller: StateSpace,
    pub k: Array2<f64>,
    pub l: Array2<f64>,
    pub x: Array2<f64>,
    pub y: Array2<f64>,
    pub options: LqgOptions,
    /// The model file the design came from ("" if unknown).
    pub model_file: String,
    /// Further string attributes (e.g. residuals, program version).
    pub attrs: BTreeMap<String, String>,
}

impl ControllerFile {
    pub fn from_design(lqg: &Lqg, options: &LqgOptions, model_file: impl Into<String>) -> Self {
        let mut attrs = BTreeMap::new();
        attrs.insert(
            "control_riccati_residual".into(),
            format!("{:e}", lqg.control_residual),
        );
        attrs.insert(
            "filter_riccati_residual".into(),
            format!("{:e}", lqg.filter_residual),
        );
        ControllerFile {
            controller: lqg.controller.clone(),
            k: lqg.k.clone(),
            l: lqg.l.clone(),
            x: lqg.x.clone(),
            y: lqg.y.clone(),
            options: options.clone(),
            model_file: model_file.into(),
            attrs,
        }
    }

    /// Writes the file atomically: a failed write leaves no file behind.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        atomic_write(path.as_ref(), |tmp| {
            let f = hdf5::File::create(tmp)?;
            let scalar = |name: &str, v: f64| -> hdf5::Result<()> {
                f.new_attr::<f64>().create(name)?.write_scalar(&v)
            };
            scalar("dt", self.controller.dt)?;
            scalar("qu", self.options.qu)?;
            scalar("noise_var", self.options.noise_var)?;
            scalar("process_var", self.options.process_var)?;
            if let Some(act) = self.options.actuator {
                scalar("actuator_wn", act.wn)?;
                scalar("actuator_zeta", act.zeta)?;
                scalar("actuator_k", act.k)?;
            }
            write_str_attr(&f, "model_file", &self.model_file)?;
            write_str_attr(&f, "sign_convention", SIGN_CONVENTION)?;
            for (k, v) in &self.attrs {
                write_str_attr(&f, k, v)?;
            }
            for (name, m) in [
                ("A", &self.controller.a),
                ("B", &self.controller.b),
                ("C", &self.controller.c),
                ("D", &self.controller.d),
                ("K", &self.k),
                ("L", &self.l),
                ("X", &self.x),
                ("Y", &self.y),
            ] {
                // Designs can hand back transposed (column-major) views, which
                // hdf5 refuses: write them in row-major order.
                f.new_dataset_builder()
                    .with_data(&m.as_standard_layout())
                    .create(name)?;
            }
            Ok(())
        })
    }

    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let f = hdf5::File::open(path).map_err(|e| ControlError::file(path, e.to_string()))?;
        let scalar = |name: &str| -> Result<f64> {
            f.attr(name)
                .and_then(|a| a.read_scalar::<f64>())
                .map_err(|_| {
                    ControlError::file(path, format!("missing root attribute '{name}' (f64)"))
                })
        };
        let opt_scalar =
            |name: &str| -> Option<f64> { f.attr(name).and_then(|a| a.read_scalar::<f64>()).ok() };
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
        let dt = scalar("dt")?;
        let controller = StateSpace::new(mat("A")?, mat("B")?, mat("C")?, mat("D")?, dt)
            .map_err(|e| ControlError::file(path, e.to_string()))?;
        let actuator = match (
            opt_scalar("actuator_wn"),
            opt_scalar("actuator_zeta"),
            opt_scalar("actuator_k"),
        ) {
            (Some(wn), Some(zeta), Some(k)) => Some(Actuator { wn, zeta, k }),
            (None, None, None) => None,
            _ => {
                return Err(ControlError::file(
                    path,
                    "incomplete actuator attributes: need all of actuator_wn, actuator_zeta, actuator_k",
                ));
            }
        };
        let options = LqgOptions {
            qu: scalar("qu")?,
            noise_var: scalar("noise_var")?,
            process_var: scalar("process_var")?,
            actuator,
        };
        let mut attrs = read_str_attrs(&f);
        let model_file = attrs.remove("model_file").unwrap_or_default();
        attrs.remove("sign_convention");
        Ok(ControllerFile {
            controller,
            k: mat("K")?,
            l: mat("L")?,
            x: mat("X")?,
            y: mat("Y")?,
            options,
            model_file,
            attrs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqg::design;
    use ndarray::array;

    #[test]
    fn round_trip_with_and_without_actuator() {
        let plant = StateSpace::new(
            array![[1.01, 0.2], [-0.2, 0.9]],
            array![[1.0], [0.5]],
            array![[1.0, 0.0]],
            array![[0.0]],
            0.05,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        for act in [
            None,
            Some(Actuator {
                wn: 6.0,
                zeta: 0.3,
                k: 1.0,
            }),
        ] {
            let opt = LqgOptions {
                actuator: act,
                ..LqgOptions::new(0.5, 1e-3)
            };
            let lqg = design(&plant, &opt).unwrap();
            let cf = ControllerFile::from_design(&lqg, &opt, "model.h5");
            let p = dir.path().join("ctrl.h5");
            cf.write(&p).unwrap();
            let back = ControllerFile::read(&p).unwrap();
            assert_eq!(back.controller, cf.controller);
            assert_eq!(
                (&back.k, &back.l, &back.x, &back.y),
                (&cf.k, &cf.l, &cf.x, &cf.y)
            );
            assert_eq!(back.options, opt);
            assert_eq!(back.model_file, "model.h5");
            assert!(back.attrs.contains_key("control_riccati_residual"));
        }
        let e = ControllerFile::read(dir.path().join("missing.h5")).unwrap_err();
        assert!(e.to_string().contains("missing.h5"));
    }
}
