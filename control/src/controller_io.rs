//! Controller HDF5 files (the data contract of issue 2):
//!
//! * datasets A, B, C, D: the regulator mapping the measurement y to uf,
//!   with the plant receiving u = uw - uf;
//! * datasets K (state-feedback gain), L (predictor gain), X (control
//!   Riccati solution), Y (filter Riccati solution);
//! * attributes: dt, qu, noise_var, process_var (f64), actuator_wn,
//!   actuator_zeta, actuator_k (f64, only with an actuator), model_file and
//!   sign_convention (strings), plus any further string attributes.

use crate::error::Result;
use crate::h5io::{self, H5Reader};
use crate::lqg::{Actuator, Lqg, LqgOptions};
use crate::lti::StateSpace;
use crate::model_io::read_state_space;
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
        h5io::write_h5_atomic(path.as_ref(), |f| {
            h5io::write_scalar_attr(f, "dt", self.controller.dt)?;
            h5io::write_scalar_attr(f, "qu", self.options.qu)?;
            h5io::write_scalar_attr(f, "noise_var", self.options.noise_var)?;
            h5io::write_scalar_attr(f, "process_var", self.options.process_var)?;
            if let Some(act) = self.options.actuator {
                h5io::write_scalar_attr(f, "actuator_wn", act.wn)?;
                h5io::write_scalar_attr(f, "actuator_zeta", act.zeta)?;
                h5io::write_scalar_attr(f, "actuator_k", act.k)?;
            }
            h5io::write_str_attr(f, "model_file", &self.model_file)?;
            h5io::write_str_attr(f, "sign_convention", SIGN_CONVENTION)?;
            for (k, v) in &self.attrs {
                h5io::write_str_attr(f, k, v)?;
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
                // Designs can hand back transposed (column-major) views:
                // write_matrix stores them row-major as the matrix they show.
                h5io::write_matrix(f, name, m)?;
            }
            Ok(())
        })?;
        Ok(())
    }

    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let r = H5Reader::open(path.as_ref())?;
        let controller = read_state_space(&r)?;
        let actuator = match (
            r.opt_f64_attr("actuator_wn"),
            r.opt_f64_attr("actuator_zeta"),
            r.opt_f64_attr("actuator_k"),
        ) {
            (Some(wn), Some(zeta), Some(k)) => Some(Actuator { wn, zeta, k }),
            (None, None, None) => None,
            _ => {
                return Err(r
                    .error(
                        "incomplete actuator attributes: need all of actuator_wn, actuator_zeta, actuator_k",
                    )
                    .into());
            }
        };
        let options = LqgOptions {
            qu: r.f64_attr("qu")?,
            noise_var: r.f64_attr("noise_var")?,
            process_var: r.f64_attr("process_var")?,
            actuator,
        };
        let mut attrs = r.str_attrs();
        let model_file = attrs.remove("model_file").unwrap_or_default();
        attrs.remove("sign_convention");
        Ok(ControllerFile {
            controller,
            k: r.matrix("K")?,
            l: r.matrix("L")?,
            x: r.matrix("X")?,
            y: r.matrix("Y")?,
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
