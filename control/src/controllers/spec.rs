//! Feedback controllers as configured in a case file, and their builder.
//!
//! TOML, e.g.
//! ```toml
//! [control.feedback]
//! kind = "dynamic_phasor"
//! t_on = 20.0
//! modes = [{ freq = 0.2, gain = 0.5, phase_deg = -40.0 }]
//! ```
//! or `kind = "phase_shift"` with `gain` and `delay` (samples), or
//! `kind = "lti"` with `file` (a controller file written by `cavity design`,
//! relative paths taken from the case file's directory). `t_on` (plant time
//! units, default 0) is the switch-on time; `warm_start` (default false)
//! runs the controller before t_on with its output discarded.

use super::{
    Controller, DynamicPhasor, LtiController, PhaseShift, PhasorMode, SensorOffset, SwitchOn,
};
use crate::controller_io::ControllerFile;
use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A comma-separated list of numbers.

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FeedbackSpec {
    PhaseShift {
        gain: f64,
        /// Delay in samples (fractional allowed).
        delay: f64,
        /// Operating point subtracted from the sensors (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        y_offset: Option<Vec<f64>>,
        #[serde(default)]
        t_on: f64,
        #[serde(default)]
        warm_start: bool,
    },
    DynamicPhasor {
        modes: Vec<PhasorMode>,
        /// Operating point subtracted from the sensors (default none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        y_offset: Option<Vec<f64>>,
        #[serde(default)]
        t_on: f64,
        #[serde(default)]
        warm_start: bool,
    },
    Lti {
        file: PathBuf,
        /// "crc32:XXXXXXXX" of the file's bytes: the run refuses a file
        /// whose content differs (a case pins the regulator it was run with).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        checksum: Option<String>,
        /// Operating point subtracted from the sensors; default: the
        /// controller file's `y_offset` attribute (the identified model's
        /// mean), else zero.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        y_offset: Option<Vec<f64>>,
        /// Output limit |uf| <= u_max (units of u); default: the controller
        /// file's `u_max` attribute, else none.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        u_max: Option<f64>,
        #[serde(default)]
        t_on: f64,
        #[serde(default)]
        warm_start: bool,
    },
}

impl FeedbackSpec {
    pub fn t_on(&self) -> f64 {
        match self {
            FeedbackSpec::PhaseShift { t_on, .. }
            | FeedbackSpec::DynamicPhasor { t_on, .. }
            | FeedbackSpec::Lti { t_on, .. } => *t_on,
        }
    }

    fn warm_start(&self) -> bool {
        match self {
            FeedbackSpec::PhaseShift { warm_start, .. }
            | FeedbackSpec::DynamicPhasor { warm_start, .. }
            | FeedbackSpec::Lti { warm_start, .. } => *warm_start,
        }
    }

    /// Builds the controller for a plant sampled every `dt` with `n_inputs`
    /// actuators and `n_outputs` sensors; `base_dir` resolves a relative
    /// controller file. A controller file whose dt or sizes do not fit gets
    /// an error naming the file, before any run starts.
    pub fn build(
        &self,
        dt: f64,
        n_inputs: usize,
        n_outputs: usize,
        base_dir: &Path,
    ) -> Result<Box<dyn Controller>> {
        let t_on = self.t_on();
        if !t_on.is_finite() {
            return Err(ControlError::invalid(format!(
                "feedback t_on = {t_on}: it must be finite"
            )));
        }
        let inner: Box<dyn Controller> = match self {
            FeedbackSpec::PhaseShift {
                gain,
                delay,
                y_offset,
                ..
            } => {
                check_siso("phase-shift", n_inputs, n_outputs)?;
                offset_by(PhaseShift::new(*gain, *delay)?, y_offset)?
            }
            FeedbackSpec::DynamicPhasor {
                modes, y_offset, ..
            } => {
                check_siso("dynamic-phasor", n_inputs, n_outputs)?;
                offset_by(DynamicPhasor::new(modes.clone(), dt)?, y_offset)?
            }
            FeedbackSpec::Lti {
                file,
                y_offset,
                checksum,
                u_max,
                ..
            } => {
                let path = checked_lti_path(file, checksum.as_deref(), base_dir)?;
                let cf = ControllerFile::read(&path)?;
                let limit = u_max.or_else(|| cf.u_max());
                let sys = cf.controller;
                check_lti_fits(&path, &sys, dt, n_inputs, n_outputs)?;
                let offset = match y_offset {
                    Some(v) => v.clone(),
                    // ControllerFile::read checked it: finite, one per sensor.
                    None => cf
                        .meta
                        .y_offset
                        .clone()
                        .unwrap_or_else(|| vec![0.0; sys.n_inputs()]),
                };
                let ctrl = LtiController::new(sys)
                    .with_offset(&offset)
                    .and_then(|c| c.with_limit(limit))
                    .map_err(|e| ControlError::file(&path, e.to_string()))?;
                Box::new(ctrl)
            }
        };
        let mut s = SwitchOn::new(inner, t_on);
        s.warm_start = self.warm_start();
        Ok(Box::new(s))
    }
}

/// Phase-shift and dynamic-phasor feedback drive one actuator from the
/// first sensor.
fn check_siso(what: &str, n_inputs: usize, n_outputs: usize) -> Result<()> {
    if n_inputs != 1 || n_outputs < 1 {
        return Err(ControlError::invalid(format!(
            "{what} feedback is single-input single-output, but the plant has \
             {n_inputs} input(s) and {n_outputs} output(s)"
        )));
    }
    Ok(())
}

/// `c`, reading the sensors less `y_offset` when one is given.
fn offset_by<C: Controller + 'static>(
    c: C,
    y_offset: &Option<Vec<f64>>,
) -> Result<Box<dyn Controller>> {
    Ok(match y_offset {
        Some(o) => Box::new(SensorOffset::new(c, o.clone())?),
        None => Box::new(c),
    })
}

/// The LTI feedback's controller file (a relative `file` taken from
/// `base_dir`), its bytes checked against the pinned `checksum` if any.
fn checked_lti_path(file: &Path, checksum: Option<&str>, base_dir: &Path) -> Result<PathBuf> {
    let path = if file.is_absolute() {
        file.to_path_buf()
    } else {
        base_dir.join(file)
    };
    if let Some(want) = checksum {
        let have = file_checksum(&path)?;
        if have != want {
            return Err(ControlError::file(
                &path,
                format!(
                    "[control.feedback] checksum = {want:?} but the file's is \
                     {have:?}: the controller file changed since the case was written"
                ),
            ));
        }
    }
    Ok(path)
}

/// A controller read from `path` fits the plant: the same sampling interval
/// `dt`, one output per plant input, no more inputs than plant outputs.
fn check_lti_fits(
    path: &Path,
    sys: &StateSpace,
    dt: f64,
    n_inputs: usize,
    n_outputs: usize,
) -> Result<()> {
    if (sys.dt - dt).abs() > 1e-9 * dt.abs() {
        return Err(ControlError::file(
            path,
            format!(
                "the controller was designed for sampling interval dt = {} but the \
                 case samples the plant every {dt}",
                sys.dt
            ),
        ));
    }
    if sys.n_outputs() != n_inputs || sys.n_inputs() > n_outputs {
        return Err(ControlError::file(
            path,
            format!(
                "the controller reads {} sensor(s) and drives {} actuator(s), but the \
                 plant has {n_outputs} output(s) and {n_inputs} input(s)",
                sys.n_inputs(),
                sys.n_outputs()
            ),
        ));
    }
    Ok(())
}

/// "crc32:XXXXXXXX" of a file's bytes (the `checksum` of an LTI feedback).
pub fn file_checksum(path: &std::path::Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| ControlError::file(path, e.to_string()))?;
    Ok(format!("crc32:{:08x}", crc32fast::hash(&bytes)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lqg::{self, LqgOptions};
    use crate::lti::StateSpace;
    use ndarray::array;

    #[test]
    fn builds_each_kind_and_checks_the_file() {
        let spec: FeedbackSpec = serde_json::from_str(
            r#"{"kind": "dynamic_phasor", "t_on": 1.0,
                "modes": [{"freq": 0.5, "gain": 1.0, "phase_deg": 10.0}]}"#,
        )
        .unwrap();
        let mut c = spec.build(0.1, 1, 1, Path::new(".")).unwrap();
        assert_eq!(c.output(0.5, &[1.0]), vec![0.0], "off before t_on");
        assert!(c.output(1.0, &[1.0])[0] != 0.0);
        let spec: FeedbackSpec =
            serde_json::from_str(r#"{"kind": "phase_shift", "gain": 2.0, "delay": 0}"#).unwrap();
        let mut c = spec.build(0.1, 1, 3, Path::new(".")).unwrap();
        assert_eq!(c.output(0.0, &[1.5, 9.0, 9.0]), vec![3.0]);
        assert!(spec.build(0.1, 2, 1, Path::new(".")).is_err());
        let e = serde_json::from_str::<FeedbackSpec>(r#"{"kind": "pid", "gain": 1}"#)
            .unwrap_err()
            .to_string();
        assert!(e.contains("pid"), "{e}");

        // An LQG controller file at dt = 0.1 against a case at dt = 0.05.
        let dir = tempfile::tempdir().unwrap();
        let model = StateSpace::new(
            array![[0.9, 0.3], [-0.3, 0.9]],
            array![[0.0], [1.0]],
            array![[1.0, 0.0]],
            array![[0.0]],
            0.1,
        )
        .unwrap();
        let opt = LqgOptions::new(1e-2, 1e-3);
        let design = lqg::design(&model, &opt).unwrap();
        ControllerFile::from_design(&design, &opt, "model.h5")
            .write(dir.path().join("ctrl.h5"))
            .unwrap();
        let spec: FeedbackSpec =
            serde_json::from_str(r#"{"kind": "lti", "file": "ctrl.h5", "t_on": 76.0}"#).unwrap();
        let c = spec.build(0.1, 1, 1, dir.path()).unwrap();
        assert_eq!(c.sample_dt(), Some(0.1));
        let err = |r: Result<Box<dyn Controller>>| r.err().expect("must fail").to_string();
        let e = err(spec.build(0.05, 1, 1, dir.path()));
        assert!(e.contains("ctrl.h5") && e.contains("dt = 0.1"), "{e}");
        let e = err(spec.build(0.1, 2, 1, dir.path()));
        assert!(e.contains("ctrl.h5") && e.contains("2 input(s)"), "{e}");
        // A checksum pins the file: its own passes, another is refused.
        let sum = file_checksum(&dir.path().join("ctrl.h5")).unwrap();
        assert!(sum.starts_with("crc32:") && sum.len() == 14, "{sum}");
        let pinned = |s: &str| -> FeedbackSpec {
            serde_json::from_str(&format!(
                r#"{{"kind": "lti", "file": "ctrl.h5", "checksum": "{s}"}}"#
            ))
            .unwrap()
        };
        assert!(pinned(&sum).build(0.1, 1, 1, dir.path()).is_ok());
        let e = err(pinned("crc32:00000000").build(0.1, 1, 1, dir.path()));
        assert!(
            e.contains("ctrl.h5") && e.contains("checksum") && e.contains(&sum),
            "{e}"
        );

        // y_offset on a phase shift: at the operating point it does nothing,
        // and a step of 0.1 above it gives gain x 0.1.
        let spec: FeedbackSpec = serde_json::from_str(
            r#"{"kind": "phase_shift", "gain": 2.0, "delay": 0, "y_offset": [0.7]}"#,
        )
        .unwrap();
        let mut c = spec.build(0.1, 1, 1, Path::new(".")).unwrap();
        assert_eq!(c.output(0.0, &[0.7]), vec![0.0]);
        assert!((c.output(0.1, &[0.8])[0] - 0.2).abs() < 1e-12);
        let spec: FeedbackSpec = serde_json::from_str(
            r#"{"kind": "dynamic_phasor", "y_offset": [0.7, 0.1],
                "modes": [{"freq": 0.5, "gain": 1.0, "phase_deg": 10.0}]}"#,
        )
        .unwrap();
        let e = err(spec.build(0.1, 1, 1, Path::new(".")));
        assert!(e.contains("y_offset"), "{e}");
        // A phasor fed a constant reading at its offset stays at zero; without
        // the offset the constant leaks through its low-pass.
        let run = |json: &str| {
            let spec: FeedbackSpec = serde_json::from_str(json).unwrap();
            let mut c = spec.build(0.1, 1, 1, Path::new(".")).unwrap();
            (0..400)
                .map(|k| c.output(0.1 * k as f64, &[0.7])[0])
                .last()
                .unwrap()
        };
        let with = run(r#"{"kind": "dynamic_phasor", "y_offset": [0.7],
            "modes": [{"freq": 0.2, "gain": 6.0, "phase_deg": 0.0}]}"#);
        let without = run(r#"{"kind": "dynamic_phasor",
            "modes": [{"freq": 0.2, "gain": 6.0, "phase_deg": 0.0}]}"#);
        assert_eq!(with, 0.0);
        assert!(without.abs() > 1e-3, "{without}");

        // The operating point: the file's y_offset, unless the case gives one.
        let mut cf = ControllerFile::from_design(&design, &opt, "model.h5");
        cf.meta.y_offset = Some(vec![0.7]);
        cf.write(dir.path().join("off.h5")).unwrap();
        let first = |json: &str, y: f64| {
            let spec: FeedbackSpec = serde_json::from_str(json).unwrap();
            let mut c = spec.build(0.1, 1, 1, dir.path()).unwrap();
            // The regulator starts at rest: uf = D (y - offset) = 0 for a
            // strictly proper LQG, so look at the second output.
            c.output(0.0, &[y]);
            c.output(0.1, &[y])[0]
        };
        let plain = first(r#"{"kind": "lti", "file": "ctrl.h5"}"#, 0.3);
        assert!(plain != 0.0);
        let shifted = first(r#"{"kind": "lti", "file": "off.h5"}"#, 1.0);
        assert!(
            (shifted - plain).abs() < 1e-12 * plain.abs(),
            "{shifted} vs {plain}"
        );
        let over = first(
            r#"{"kind": "lti", "file": "off.h5", "y_offset": [0.5]}"#,
            0.8,
        );
        assert!(
            (over - plain).abs() < 1e-12 * plain.abs(),
            "{over} vs {plain}"
        );
        let cf = ControllerFile::from_design(&design, &opt, "model.h5");
        cf.write(dir.path().join("bad.h5")).unwrap();
        // As another tool might write it (no seal): text that is not numbers.
        crate::h5io::integrity::unseal(&dir.path().join("bad.h5")).unwrap();
        {
            let f = hdf5::File::open_rw(dir.path().join("bad.h5")).unwrap();
            crate::h5io::write_str_attr(&f, "y_offset", "0.7, x").unwrap();
        }
        let spec: FeedbackSpec =
            serde_json::from_str(r#"{"kind": "lti", "file": "bad.h5"}"#).unwrap();
        let e = err(spec.build(0.1, 1, 1, dir.path()));
        assert!(e.contains("bad.h5") && e.contains("y_offset"), "{e}");
    }
}
