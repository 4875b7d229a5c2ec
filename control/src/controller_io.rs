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
//!   actuator), model_file and sign_convention (strings), the attributes
//!   of [`ControllerMeta`] (`y_offset`, `u_max`, the Riccati residuals:
//!   numbers), plus any further string attributes.

use crate::error::Result;
use crate::h5io::{self, H5Reader};
use crate::loop_shaping::LoopShaping;
use crate::lqg::{Actuator, Lqg, LqgOptions};
use crate::lti::StateSpace;
use crate::model_io::{check_operating_point, read_state_space};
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
    pub meta: ControllerMeta,
}

/// The controller file's root attributes beside the design's: each under
/// its own name with its own type, all optional.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct ControllerMeta {
    /// `y_offset` (f64, one per sensor): the operating point the loop
    /// subtracts from the sensor before the regulator sees it (the model's
    /// `y_mean`).
    pub y_offset: Option<Vec<f64>>,
    /// `u_max` (f64): the output limit |uf| <= u_max, in units of u.
    pub u_max: Option<f64>,
    /// `control_riccati_residual` (f64): an LQG's regulator Riccati residual.
    pub control_riccati_residual: Option<f64>,
    /// `filter_riccati_residual` (f64): an LQG's estimator Riccati residual.
    pub filter_riccati_residual: Option<f64>,
    /// `riccati_residual` (f64): a loop-shaping design's Riccati residual.
    pub riccati_residual: Option<f64>,
    /// Further string attributes, carried through as given.
    pub extra: BTreeMap<String, String>,
}

/// The attributes of a controller file that are not extras: the design's
/// and [`ControllerMeta`]'s.
const KNOWN: [&str; 22] = [
    "kind",
    "dt",
    "method",
    "weight",
    "model_file",
    "sign_convention",
    "qu",
    "noise_var",
    "process_var",
    "gamma_factor",
    "gamma_min",
    "gamma",
    "b",
    "b_unshaped",
    "actuator_wn",
    "actuator_zeta",
    "actuator_k",
    "y_offset",
    "u_max",
    "control_riccati_residual",
    "filter_riccati_residual",
    "riccati_residual",
];

impl ControllerMeta {
    /// The residual attributes that are set, by name.
    pub fn residuals(&self) -> Vec<(&'static str, f64)> {
        [
            ("control_riccati_residual", self.control_riccati_residual),
            ("filter_riccati_residual", self.filter_riccati_residual),
            ("riccati_residual", self.riccati_residual),
        ]
        .into_iter()
        .filter_map(|(n, v)| v.map(|v| (n, v)))
        .collect()
    }

    /// The attributes that are set and the extras, by name, each with
    /// the type the file stores it with.
    pub fn to_attrs(&self) -> BTreeMap<String, h5io::AttrValue> {
        use h5io::AttrValue as V;
        let mut attrs: BTreeMap<String, V> = self
            .extra
            .iter()
            .filter(|(k, _)| !KNOWN.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), V::Str(v.clone())))
            .collect();
        if let Some(y) = &self.y_offset {
            attrs.insert("y_offset".into(), V::F64s(y.clone()));
        }
        if let Some(u) = self.u_max {
            attrs.insert("u_max".into(), V::F64(u));
        }
        for (name, v) in self.residuals() {
            attrs.insert(name.into(), V::F64(v));
        }
        attrs
    }

    /// Writes the attributes that are set and the extras, by name.
    fn write(&self, f: &hdf5::File) -> hdf5::Result<()> {
        h5io::write_sorted_attrs(f, self.to_attrs())
    }

    /// Reads and checks the attributes for a regulator reading `n_sensors`.
    fn read(r: &H5Reader, n_sensors: usize) -> Result<Self> {
        let f = r.file();
        let number =
            |name: &str| h5io::read_number_attr::<f64>(f, name, "a number").map_err(|e| r.error(e));
        let y_offset = h5io::read_list_attr::<f64>(f, "y_offset", "comma-separated numbers")
            .map_err(|e| r.error(e))?;
        if let Some(y) = &y_offset {
            check_operating_point(y, n_sensors)
                .map_err(|e| r.error(format!("attribute y_offset: {e}")))?;
        }
        let u_max =
            h5io::read_number_attr::<f64>(f, "u_max", U_MAX_EXPECTED).map_err(|e| r.error(e))?;
        if let Some(u) = u_max.filter(|u| !valid_u_max(*u)) {
            return Err(r
                .error(format!("attribute u_max: {u}: {U_MAX_EXPECTED}"))
                .into());
        }
        let mut extra = r.str_attrs();
        extra.retain(|k, _| !KNOWN.contains(&k.as_str()));
        Ok(ControllerMeta {
            y_offset,
            u_max,
            control_riccati_residual: number("control_riccati_residual")?,
            filter_riccati_residual: number("filter_riccati_residual")?,
            riccati_residual: number("riccati_residual")?,
            extra,
        })
    }
}

/// What an output limit must be, for every message that refuses one.
pub const U_MAX_EXPECTED: &str = "expected a positive finite limit on |uf|";

/// Whether `u` can be an output limit: positive and finite.
pub fn valid_u_max(u: f64) -> bool {
    u.is_finite() && u > 0.0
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
        let meta = ControllerMeta {
            control_riccati_residual: Some(lqg.control_residual),
            filter_riccati_residual: Some(lqg.filter_residual),
            ..ControllerMeta::default()
        };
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
            meta,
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
        let meta = ControllerMeta {
            riccati_residual: Some(d.riccati_residual),
            ..ControllerMeta::default()
        };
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
            meta,
        }
    }

    /// The output limit |uf| <= u_max (units of u), if the file has one
    /// (checked by [`ControllerFile::read`]).
    pub fn u_max(&self) -> Option<f64> {
        self.meta.u_max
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
            h5io::write_str_attr(f, "kind", h5io::kind::CONTROLLER)?;
            self.meta.write(f)?;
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
        let actuator = read_actuator(&r)?;
        let mut attrs = r.str_attrs();
        let method = attrs.remove("method").unwrap_or_else(|| "lqg".into());
        let meta = ControllerMeta::read(&r, controller.n_inputs())?;
        let nonneg = |name: &str| nonneg_attr(&r, name);
        let design = match method.as_str() {
            "lqg" => DesignRecord::Lqg {
                options: LqgOptions {
                    qx_output: read_qx_output(&r, controller.n_inputs())?,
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
        let model_file = attrs.remove("model_file").unwrap_or_default();
        Ok(ControllerFile {
            controller,
            design,
            model_file,
            meta,
        })
    }
}

/// The actuator of a controller file: all three attributes, each positive
/// and finite, or none of them.
fn read_actuator(r: &H5Reader) -> Result<Option<Actuator>> {
    let actuator = match (
        r.opt_f64_attr("actuator_wn"),
        r.opt_f64_attr("actuator_zeta"),
        r.opt_f64_attr("actuator_k"),
    ) {
        (Some(wn), Some(zeta), Some(k)) => Actuator { wn, zeta, k },
        (None, None, None) => return Ok(None),
        _ => {
            return Err(r
                .error(
                    "incomplete actuator attributes: need all of actuator_wn, actuator_zeta, actuator_k",
                )
                .into());
        }
    };
    for (name, v) in [
        ("actuator_wn", actuator.wn),
        ("actuator_zeta", actuator.zeta),
        ("actuator_k", actuator.k),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(r
                .error(format!(
                    "attribute {name} = {v}: expected a positive finite number"
                ))
                .into());
        }
    }
    Ok(Some(actuator))
}

/// The f64 attribute `name`, which must be finite and >= 0.
fn nonneg_attr(r: &H5Reader, name: &str) -> Result<f64> {
    let v = r.f64_attr(name)?;
    if !(v.is_finite() && v >= 0.0) {
        return Err(r
            .error(format!(
                "attribute {name} = {v}: expected a finite number >= 0"
            ))
            .into());
    }
    Ok(v)
}

/// The LQG's output weights (dataset qx_output, 1 x `n_inputs` finite
/// weights >= 0), when the file has them.
fn read_qx_output(r: &H5Reader, n_inputs: usize) -> Result<Option<Vec<f64>>> {
    if !r.has("qx_output") {
        return Ok(None);
    }
    let w = r.matrix("qx_output")?;
    if w.nrows() != 1 || w.ncols() != n_inputs || w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(r
            .error(format!(
                "dataset qx_output {:?}: expected 1 x {} finite weights >= 0",
                w.dim(),
                n_inputs
            ))
            .into());
    }
    Ok(Some(w.row(0).to_vec()))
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
            assert_eq!(back.meta, cf.meta);
            assert!(back.meta.control_riccati_residual.is_some());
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
        // As another tool (or an older cavity) writes it: text.
        let refused_text = |text: &str| -> String {
            controller().write(&p).unwrap();
            // Another tool's file carries no seal.
            h5io::integrity::unseal(&p).unwrap();
            {
                let f = hdf5::File::open_rw(&p).unwrap();
                h5io::replace_str_attr(&f, "y_offset", text).unwrap();
            }
            ControllerFile::read(&p).unwrap_err().to_string()
        };
        for (text, msg) in [
            (
                "abc",
                r#"attribute y_offset = "abc": expected comma-separated numbers"#,
            ),
            ("nan", "attribute y_offset: NaN: expected finite numbers"),
            ("inf", "attribute y_offset: inf: expected finite numbers"),
            (
                "1,2,3",
                "attribute y_offset: 1,2,3: 3 value(s), expected 1 (one per sensor)",
            ),
        ] {
            let e = refused_text(text);
            assert!(e.contains("ctrl.h5") && e.contains(msg), "{text}: {e}");
        }
        let mut cf = controller();
        cf.meta.y_offset = Some(vec![f64::NAN]);
        assert!(refused(&cf).contains("attribute y_offset: NaN: expected finite numbers"));
        cf.meta.y_offset = Some(vec![7.08e-1]);
        cf.meta.u_max = Some(-1.0);
        assert!(refused(&cf).contains("attribute u_max: -1: expected a positive finite limit"));
        cf.meta.u_max = Some(0.5);
        cf.write(&p).unwrap();
        let back = ControllerFile::read(&p).unwrap();
        assert_eq!(back.meta, cf.meta);
        {
            use hdf5::types::{FloatSize, TypeDescriptor as T};
            let f = hdf5::File::open(&p).unwrap();
            for n in ["y_offset", "u_max", "control_riccati_residual"] {
                let d = f.attr(n).unwrap().dtype().unwrap().to_descriptor().unwrap();
                assert_eq!(d, T::Float(FloatSize::U8), "{n}");
            }
        }
        // A text y_offset from an older file (unsealed) reads as its numbers.
        h5io::integrity::unseal(&p).unwrap();
        {
            let f = hdf5::File::open_rw(&p).unwrap();
            h5io::replace_str_attr(&f, "y_offset", "7.08e-1").unwrap();
        }
        assert_eq!(
            ControllerFile::read(&p).unwrap().meta.y_offset,
            Some(vec![0.708])
        );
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
        m.meta.y_mean = Some(vec![f64::NAN]);
        m.write(&p).unwrap();
        let e = crate::model_io::ModelFile::read(&p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("attribute y_mean: NaN: expected finite numbers"),
            "{e}"
        );
    }
}
