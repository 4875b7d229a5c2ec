//! Controller HDF5 files (the data contract of issue 2):
//!
//! * datasets A, B, C, D: the regulator mapping the measurement y to uf,
//!   with the plant receiving u = uw - uf;
//! * attribute `method`: "lqg" (also when absent: files from before the
//!   loop-shaping design) or "loop_shaping";
//! * an LQG: datasets K (state-feedback gain), L (predictor gain), X
//!   (control Riccati solution), Y (filter Riccati solution), qx_output
//!   (1 x outputs, only when given: Qx = C^T diag(w) C); attributes qu,
//!   noise_var, process_var (f64);
//! * a loop-shaping design: attributes gamma_factor, gamma_min, gamma, b
//!   (the margin b(Gs, Ks) of the shaped loop), b_unshaped (f64) and
//!   weight (the shaping weight as given, text);
//! * both: actuator_wn, actuator_zeta, actuator_k (f64, only with an
//!   actuator), model_file and sign_convention (strings), plus any further
//!   string attributes.

use crate::error::Result;
use crate::h5io::{self, H5Reader};
use crate::loop_shaping::LoopShaping;
use crate::lqg::{Actuator, Lqg, LqgOptions};
use crate::lti::StateSpace;
use crate::model_io::{parse_operating_point, read_state_space};
use ndarray::Array2;
use std::collections::BTreeMap;
use std::path::Path;

pub const SIGN_CONVENTION: &str = "controller maps y to uf; plant input u = uw - uf";

/// How the regulator was designed, and what the design kept.
// One per controller file: the size difference of the variants costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum DesignRecord {
    Lqg {
        k: Array2<f64>,
        l: Array2<f64>,
        x: Array2<f64>,
        y: Array2<f64>,
        options: LqgOptions,
    },
    LoopShaping(LoopShapingRecord),
}

/// The figures of a loop-shaping design (see `loop_shaping`).
#[derive(Debug, Clone, PartialEq)]
pub struct LoopShapingRecord {
    pub actuator: Option<Actuator>,
    /// The weight as the user gave it (its text, or "1").
    pub weight: String,
    pub gamma_factor: f64,
    pub gamma_min: f64,
    pub gamma: f64,
    /// b(Gs, Ks).
    pub b: f64,
    /// b(G, K).
    pub b_unshaped: f64,
}

impl DesignRecord {
    /// "lqg" or "loop_shaping", as in the file's `method` attribute.
    pub fn method(&self) -> &'static str {
        match self {
            DesignRecord::Lqg { .. } => "lqg",
            DesignRecord::LoopShaping(_) => "loop_shaping",
        }
    }
    pub fn actuator(&self) -> Option<Actuator> {
        match self {
            DesignRecord::Lqg { options, .. } => options.actuator,
            DesignRecord::LoopShaping(r) => r.actuator,
        }
    }
    /// The numeric design attributes, in file order (actuator excluded).
    pub fn numeric_attrs(&self) -> Vec<(&'static str, f64)> {
        match self {
            DesignRecord::Lqg { options: o, .. } => vec![
                ("qu", o.qu),
                ("noise_var", o.noise_var),
                ("process_var", o.process_var),
            ],
            DesignRecord::LoopShaping(r) => vec![
                ("gamma_factor", r.gamma_factor),
                ("gamma_min", r.gamma_min),
                ("gamma", r.gamma),
                ("b", r.b),
                ("b_unshaped", r.b_unshaped),
            ],
        }
    }
}

#[derive(Debug, Clone)]
pub struct ControllerFile {
    /// y -> uf.
    pub controller: StateSpace,
    pub design: DesignRecord,
    /// The model file the design came from ("" if unknown).
    pub model_file: String,
    /// Further string attributes (e.g. residuals, program version).
    pub attrs: BTreeMap<String, String>,
}

/// What an output limit must be, for every message that refuses one.
pub const U_MAX_EXPECTED: &str = "expected a positive finite limit on |uf|";

/// Whether `u` can be an output limit: positive and finite.
pub fn valid_u_max(u: f64) -> bool {
    u.is_finite() && u > 0.0
}

/// An output limit given as text.
pub fn parse_u_max(text: &str) -> std::result::Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(u) if valid_u_max(u) => Ok(u),
        _ => Err(format!("{text:?}: {U_MAX_EXPECTED}")),
    }
}

/// The `units` attribute of each dataset of a controller file: in the
/// units of the model's y and u (the file's `units` and its model's say
/// which those are), over one sample of `dt`.
fn dataset_units(name: &str) -> &'static str {
    match name {
        "A" => "1: controller state one sample (dt) later per controller state",
        "B" => "controller state per unit of y (the sensor minus y_offset)",
        "C" => "units of u (uf, the controller's output) per controller state",
        "D" => "units of u per unit of y",
        "K" => "units of u per state of the design plant (the LQR gain)",
        "L" => "design-plant state per unit of y (the Kalman gain)",
        "X" => "the regulator's Riccati solution: cost per (design-plant state)^2",
        "Y" => "the estimator's Riccati solution: (design-plant state)^2, an error covariance",
        "qx_output" => "weight per (unit of y)^2 in the LQR cost, one per sensor",
        _ => "not given",
    }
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
            design: DesignRecord::Lqg {
                k: lqg.k.clone(),
                l: lqg.l.clone(),
                x: lqg.x.clone(),
                y: lqg.y.clone(),
                options: options.clone(),
            },
            model_file: model_file.into(),
            attrs,
        }
    }

    /// A loop-shaping regulator; `weight` is the weight's text as given.
    pub fn from_loop_shaping(
        d: &LoopShaping,
        actuator: Option<Actuator>,
        gamma_factor: f64,
        weight: &str,
        model_file: impl Into<String>,
    ) -> Self {
        let mut attrs = BTreeMap::new();
        attrs.insert(
            "riccati_residual".into(),
            format!("{:e}", d.riccati_residual),
        );
        ControllerFile {
            controller: d.controller.clone(),
            design: DesignRecord::LoopShaping(LoopShapingRecord {
                actuator,
                weight: weight.into(),
                gamma_factor,
                gamma_min: d.gamma_min,
                gamma: d.gamma,
                b: d.b,
                b_unshaped: d.b_unshaped,
            }),
            model_file: model_file.into(),
            attrs,
        }
    }

    /// The output limit |uf| <= u_max (units of u), if the file has one
    /// (checked by [`ControllerFile::read`]).
    pub fn u_max(&self) -> Option<f64> {
        self.attrs.get("u_max").and_then(|t| parse_u_max(t).ok())
    }

    /// The LQG options, if the regulator is an LQG.
    pub fn lqg_options(&self) -> Option<&LqgOptions> {
        match &self.design {
            DesignRecord::Lqg { options, .. } => Some(options),
            DesignRecord::LoopShaping(_) => None,
        }
    }

    /// Writes the file atomically: a failed write leaves no file behind.
    pub fn write(&self, path: impl AsRef<Path>) -> Result<()> {
        h5io::write_h5_atomic(path.as_ref(), |f| {
            h5io::write_scalar_attr(f, "dt", self.controller.dt)?;
            h5io::write_str_attr(f, "method", self.design.method())?;
            for (name, v) in self.design.numeric_attrs() {
                h5io::write_scalar_attr(f, name, v)?;
            }
            if let Some(act) = self.design.actuator() {
                h5io::write_scalar_attr(f, "actuator_wn", act.wn)?;
                h5io::write_scalar_attr(f, "actuator_zeta", act.zeta)?;
                h5io::write_scalar_attr(f, "actuator_k", act.k)?;
            }
            if let DesignRecord::LoopShaping(r) = &self.design {
                h5io::write_str_attr(f, "weight", &r.weight)?;
            }
            h5io::write_str_attr(f, "model_file", &self.model_file)?;
            h5io::write_str_attr(f, "sign_convention", SIGN_CONVENTION)?;
            h5io::write_kind_and_str_attrs(f, h5io::kind::CONTROLLER, &self.attrs)?;
            let c = &self.controller;
            let mut mats = vec![("A", &c.a), ("B", &c.b), ("C", &c.c), ("D", &c.d)];
            let qx;
            if let DesignRecord::Lqg {
                k,
                l,
                x,
                y,
                options,
            } = &self.design
            {
                mats.extend([("K", k), ("L", l), ("X", x), ("Y", y)]);
                if let Some(w) = &options.qx_output {
                    qx = Array2::from_shape_vec((1, w.len()), w.clone())
                        .expect("a 1 x n matrix holds n values");
                    mats.push(("qx_output", &qx));
                }
            }
            for (name, m) in mats {
                // Designs can hand back transposed (column-major) views:
                // write_matrix stores them row-major as the matrix they show.
                h5io::write_matrix(f, name, m)?;
                let ds = f.dataset(name)?;
                h5io::write_str_attr(&ds, "units", dataset_units(name))?;
            }
            Ok(())
        })?;
        Ok(())
    }

    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let r = H5Reader::open(path.as_ref())?;
        r.expect_kind(h5io::kind::CONTROLLER)?;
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
        if let Some(a) = &actuator {
            for (name, v) in [
                ("actuator_wn", a.wn),
                ("actuator_zeta", a.zeta),
                ("actuator_k", a.k),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(r
                        .error(format!(
                            "attribute {name} = {v}: expected a positive finite number"
                        ))
                        .into());
                }
            }
        }
        let mut attrs = r.str_attrs();
        let method = attrs.remove("method").unwrap_or_else(|| "lqg".into());
        let nonneg = |name: &str| -> Result<f64> {
            let v = r.f64_attr(name)?;
            if !(v.is_finite() && v >= 0.0) {
                return Err(r
                    .error(format!(
                        "attribute {name} = {v}: expected a finite number >= 0"
                    ))
                    .into());
            }
            Ok(v)
        };
        let design = match method.as_str() {
            "lqg" => DesignRecord::Lqg {
                options: LqgOptions {
                    qx_output: if r.has("qx_output") {
                        let w = r.matrix("qx_output")?;
                        if w.nrows() != 1
                            || w.ncols() != controller.n_inputs()
                            || w.iter().any(|v| !(v.is_finite() && *v >= 0.0))
                        {
                            return Err(r
                                .error(format!(
                                    "dataset qx_output {:?}: expected 1 x {} finite weights >= 0",
                                    w.dim(),
                                    controller.n_inputs()
                                ))
                                .into());
                        }
                        Some(w.row(0).to_vec())
                    } else {
                        None
                    },
                    qu: nonneg("qu")?,
                    noise_var: nonneg("noise_var")?,
                    process_var: nonneg("process_var")?,
                    actuator,
                },
                k: r.matrix("K")?,
                l: r.matrix("L")?,
                x: r.matrix("X")?,
                y: r.matrix("Y")?,
            },
            "loop_shaping" => DesignRecord::LoopShaping(LoopShapingRecord {
                actuator,
                weight: attrs.remove("weight").unwrap_or_default(),
                gamma_factor: nonneg("gamma_factor")?,
                gamma_min: nonneg("gamma_min")?,
                gamma: nonneg("gamma")?,
                b: nonneg("b")?,
                b_unshaped: nonneg("b_unshaped")?,
            }),
            other => {
                return Err(r
                    .error(format!(
                        "attribute method = {other:?}: expected \"lqg\" or \"loop_shaping\""
                    ))
                    .into());
            }
        };
        if let Some(y) = attrs.get("y_offset") {
            parse_operating_point(y, controller.n_inputs())
                .map_err(|e| r.error(format!("attribute y_offset: {e}")))?;
        }
        if let Some(u) = attrs.get("u_max") {
            parse_u_max(u).map_err(|e| r.error(format!("attribute u_max: {e}")))?;
        }
        let model_file = attrs.remove("model_file").unwrap_or_default();
        attrs.remove("sign_convention");
        Ok(ControllerFile {
            controller,
            design,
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
            assert_eq!(back.design, cf.design);
            assert_eq!(back.lqg_options(), Some(&opt));
            assert_eq!(back.model_file, "model.h5");
            assert!(back.attrs.contains_key("control_riccati_residual"));
        }
        let e = ControllerFile::read(dir.path().join("missing.h5")).unwrap_err();
        assert!(e.to_string().contains("missing.h5"));
    }

    fn controller() -> ControllerFile {
        let plant = StateSpace::new(
            array![[1.01, 0.2], [-0.2, 0.9]],
            array![[1.0], [0.5]],
            array![[1.0, 0.0]],
            array![[0.0]],
            0.05,
        )
        .unwrap();
        let opt = LqgOptions {
            actuator: Some(Actuator {
                wn: 6.0,
                zeta: 0.3,
                k: 1.0,
            }),
            ..LqgOptions::new(0.5, 1e-3)
        };
        ControllerFile::from_design(&design(&plant, &opt).unwrap(), &opt, "model.h5")
    }

    #[test]
    fn unsound_operating_points_actuators_and_weights_are_refused() {
        // Issue 15: each of these was copied into a controller or exported.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("ctrl.h5");
        let refused = |cf: &ControllerFile| -> String {
            cf.write(&p).unwrap();
            ControllerFile::read(&p).unwrap_err().to_string()
        };
        for (text, msg) in [
            (
                "abc",
                r#"attribute y_offset: "abc": expected comma-separated numbers"#,
            ),
            (
                "nan",
                r#"attribute y_offset: "nan": expected finite numbers"#,
            ),
            (
                "inf",
                r#"attribute y_offset: "inf": expected finite numbers"#,
            ),
            (
                "1,2,3",
                r#"attribute y_offset: "1,2,3": 3 value(s), expected 1 (one per sensor)"#,
            ),
        ] {
            let mut cf = controller();
            cf.attrs.insert("y_offset".into(), text.into());
            let e = refused(&cf);
            assert!(e.contains("ctrl.h5") && e.contains(msg), "{text}: {e}");
        }
        let mut cf = controller();
        cf.attrs.insert("y_offset".into(), "7.08e-1".into());
        cf.write(&p).unwrap();
        assert!(ControllerFile::read(&p).is_ok());
        for (wn, zeta, msg) in [
            (
                f64::NAN,
                0.3,
                "attribute actuator_wn = NaN: expected a positive finite number",
            ),
            (
                -6.0,
                0.3,
                "attribute actuator_wn = -6: expected a positive finite number",
            ),
            (
                6.0,
                f64::INFINITY,
                "attribute actuator_zeta = inf: expected a positive",
            ),
        ] {
            let mut cf = controller();
            if let DesignRecord::Lqg { options, .. } = &mut cf.design {
                options.actuator = Some(Actuator { wn, zeta, k: 1.0 });
            }
            let e = refused(&cf);
            assert!(e.contains(msg), "{e}");
        }
        let mut cf = controller();
        if let DesignRecord::Lqg { options, .. } = &mut cf.design {
            options.qu = f64::NAN;
        }
        assert!(refused(&cf).contains("attribute qu = NaN: expected a finite number >= 0"));
    }

    #[test]
    fn empty_systems_and_a_vanishing_dt_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.h5");
        let write = |a: Array2<f64>, b: Array2<f64>, c: Array2<f64>, d: Array2<f64>, dt: f64| {
            h5io::write_h5_atomic(&p, |f| {
                h5io::write_scalar_attr(f, "dt", dt)?;
                for (n, m) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
                    h5io::write_matrix(f, n, m)?;
                }
                Ok(())
            })
            .unwrap();
            crate::model_io::ModelFile::read(&p)
                .err()
                .map(|e| e.to_string())
                .unwrap_or_default()
        };
        let z = |r: usize, c: usize| Array2::<f64>::zeros((r, c));
        let e = write(z(2, 2), z(2, 0), z(0, 2), z(0, 0), 0.1);
        assert!(
            e.contains("2 state(s), 0 input(s) and 0 output(s); expected at least one of each"),
            "{e}"
        );
        let e = write(z(1, 1), z(1, 1), z(1, 1), z(1, 1), 5e-324);
        assert!(e.contains("not so small that 1/dt overflows"), "{e}");
        let e = write(z(1, 1), z(1, 1), z(1, 1), z(1, 1), 0.1);
        assert_eq!(e, "", "a sound 1-state model reads");
        let mut m = crate::model_io::ModelFile::read(&p).unwrap();
        m.attrs.insert("y_mean".into(), "nan".into());
        m.write(&p).unwrap();
        let e = crate::model_io::ModelFile::read(&p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(r#"attribute y_mean: "nan": expected finite numbers"#),
            "{e}"
        );
    }
}
