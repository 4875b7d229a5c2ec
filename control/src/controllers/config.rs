//! The `[control]` table of a case file: what sits in the sampled-data loop
//! around the plant (measurement noise, actuator dynamics, forcing,
//! feedback), and the builder of that loop.
//!
//! ```toml
//! [control.noise]          # added to the sensor before the controller sees it
//! variance = 7.5e-7        # (plant output units)^2
//! seed = 1
//!
//! [control.actuator]       # L(s) = gain omega^2 / (s^2 + 2 zeta omega s + omega^2)
//! gain = 1.0               # plant input per unit u
//! omega = 6.28             # rad per plant time unit
//! zeta = 0.3
//!
//! [control.forcing]        # uw, see `forcing`
//! amplitude = 1.0
//! components = [{ kind = "white_noise", std = 1e-3, seed = 3, duration = 50.0 }]
//!
//! [control.feedback]       # uf, see `spec`
//! kind = "phase_shift"
//! gain = 0.5
//! delay = 3                # samples
//! t_on = 10.0              # plant time units
//! ```
//! Every table is optional; an empty `[control]` is the open loop with u = 0.
//! Times are in plant time units (D/a_inf for the cavity, s for the Rijke
//! tube), frequencies in cycles per time unit.

use super::actuator::ActuatorParams;
use super::{DiscreteActuator, FeedbackSpec, Forcing, ForcingSpec};
use crate::closed_loop::{Loop, MeasurementNoise};
use crate::error::{ControlError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields)]
pub struct ControlConfig {
    /// `[control.noise]` variance, seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<MeasurementNoise>,
    /// `[control.actuator]` gain, omega, zeta.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actuator: Option<ActuatorParams>,
    /// `[control.forcing]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forcing: Option<ForcingSpec>,
    /// `[control.feedback]`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feedback: Option<FeedbackSpec>,
}

/// Prefixes an error with the case key it came from.
fn at(key: &str) -> impl Fn(ControlError) -> ControlError + '_ {
    move |e| match e {
        ControlError::File { path, msg } => ControlError::File {
            path,
            msg: format!("[{key}]: {msg}"),
        },
        other => ControlError::invalid(format!("[{key}]: {other}")),
    }
}

impl ControlConfig {
    /// True if nothing is configured (the open loop with u = 0).
    pub fn is_empty(&self) -> bool {
        *self == ControlConfig::default()
    }

    /// The checks that need no file: noise, actuator and forcing parameters,
    /// and the feedback kinds other than `lti` (whose file is checked by
    /// [`ControlConfig::build_loop`]). For validating a case as it is read.
    pub fn validate(&self, sample_dt: f64, n_inputs: usize, n_outputs: usize) -> Result<()> {
        self.parts(sample_dt, n_inputs, n_outputs, None).map(|_| ())
    }

    /// Builds the loop for a plant with this sampling interval and channel
    /// counts, `n_samples` forcing samples; relative controller-file paths
    /// are taken from `case_dir`. Errors name the key and what was expected,
    /// e.g. a controller file whose dt differs from the plant's, or whose
    /// input/output sizes do not fit.
    pub fn build_loop(
        &self,
        sample_dt: f64,
        n_inputs: usize,
        n_outputs: usize,
        n_samples: usize,
        case_dir: &Path,
    ) -> Result<Loop> {
        let (forcing, feedback, noise, actuator) =
            self.parts(sample_dt, n_inputs, n_outputs, Some(case_dir))?;
        if let Some(spec) = &self.forcing
            && !spec.components.is_empty()
            && (0..n_samples.min(forcing.len()))
                .all(|k| forcing.value(k as u64)[spec.channel] == 0.0)
        {
            return Err(ControlError::invalid(format!(
                "[control.forcing]: every component is zero over the run's {n_samples} samples \
                 (t < {}); expected a forcing window that starts before the run ends",
                n_samples as f64 * sample_dt
            )));
        }
        let feedback = feedback.map(|f| f.expect("built with a case directory"));
        Loop::new(forcing, feedback, noise, actuator)
    }

    /// The pieces of the loop; the feedback is built only with a directory
    /// (or when it needs no file).
    #[allow(clippy::type_complexity)]
    fn parts(
        &self,
        sample_dt: f64,
        n_inputs: usize,
        n_outputs: usize,
        case_dir: Option<&Path>,
    ) -> Result<(
        Forcing,
        Option<Option<Box<dyn super::Controller>>>,
        MeasurementNoise,
        Option<DiscreteActuator>,
    )> {
        if !(sample_dt.is_finite() && sample_dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "[control]: the plant's sampling interval is {sample_dt}; expected a positive number"
            )));
        }
        let noise = self.noise.unwrap_or_else(MeasurementNoise::none);
        if !(noise.variance.is_finite() && noise.variance >= 0.0) {
            return Err(ControlError::invalid(format!(
                "[control.noise]: variance = {}; expected a finite number >= 0 ((output units)^2)",
                noise.variance
            )));
        }
        let actuator = match &self.actuator {
            Some(p) => {
                if n_inputs != 1 {
                    return Err(ControlError::invalid(format!(
                        "[control.actuator]: the actuator model is single-input but the plant has \
                         {n_inputs} inputs"
                    )));
                }
                Some(DiscreteActuator::new(*p, sample_dt).map_err(at("control.actuator"))?)
            }
            None => None,
        };
        let forcing = match &self.forcing {
            Some(spec) => Forcing::new(spec, sample_dt, n_inputs).map_err(at("control.forcing"))?,
            None => Forcing::none(n_inputs),
        };
        let feedback = match (&self.feedback, case_dir) {
            (None, _) => None,
            (Some(FeedbackSpec::Lti { .. }), None) => Some(None),
            (Some(spec), dir) => Some(Some(
                spec.build(
                    sample_dt,
                    n_inputs,
                    n_outputs,
                    dir.unwrap_or(Path::new(".")),
                )
                .map_err(at("control.feedback"))?,
            )),
        };
        Ok((forcing, feedback, noise, actuator))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controller_io::ControllerFile;
    use crate::lqg::{self, LqgOptions};
    use crate::lti::StateSpace;
    use crate::lti_plant::LtiPlant;
    use ndarray::array;

    fn parse(text: &str) -> std::result::Result<ControlConfig, String> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Case {
            #[serde(default)]
            control: ControlConfig,
        }
        toml::from_str::<Case>(text)
            .map(|c| c.control)
            .map_err(|e| e.to_string())
    }

    const FULL: &str = r#"
[control.noise]
variance = 1e-4
seed = 7
[control.actuator]
gain = 1.0
omega = 6.28
zeta = 0.3
[control.forcing]
amplitude = 0.5
components = [{ kind = "impulse", amplitude = 1.0, t_start = 0.2 }]
[control.feedback]
kind = "phase_shift"
gain = 0.4
delay = 2
t_on = 0.5
"#;

    // 6.28 is the paper's printed actuator frequency, not 2 pi.
    #[allow(clippy::approx_constant)]
    #[test]
    fn parses_the_documented_schema_and_builds() {
        let c = parse(FULL).unwrap();
        assert_eq!(c.noise.unwrap().seed, 7);
        assert_eq!(c.actuator.unwrap().omega, 6.28);
        assert!(matches!(
            c.feedback,
            Some(FeedbackSpec::PhaseShift { t_on: 0.5, .. })
        ));
        assert!(!c.is_empty());
        assert!(parse("").unwrap().is_empty());
        c.validate(0.1, 1, 2).unwrap();
        let lp = c.build_loop(0.1, 1, 2, 100, Path::new(".")).unwrap();
        assert_eq!(lp.noise().variance, 1e-4);
        // The state has 2 actuator states and the phase-shift delay line.
        let st = lp.state();
        assert_eq!(st.actuator.len(), 2);
        assert!(!st.controller.is_empty());
    }

    #[test]
    fn the_loop_runs_forcing_feedback_noise_and_actuator() {
        // A stable first-order plant; the impulse at sample 2 (t = 0.2)
        // through the actuator appears in u at k = 2 and in the plant input
        // one sample later (the ZOH actuator's output is its state).
        let c = parse(FULL).unwrap();
        let mut plant = LtiPlant::new(
            StateSpace::new(
                array![[0.9]],
                array![[1.0]],
                array![[1.0], [0.5]],
                array![[0.0], [0.0]],
                0.1,
            )
            .unwrap(),
        )
        .unwrap();
        let mut lp = c.build_loop(0.1, 1, 2, 100, Path::new(".")).unwrap();
        lp.check(&plant).unwrap();
        for _ in 0..10 {
            lp.step(&mut plant).unwrap();
        }
        let r = lp.record();
        assert_eq!(r.samples[2].uw, vec![0.5]);
        assert_eq!(r.samples[1].plant_input, vec![0.0]);
        assert_eq!(r.samples[2].plant_input, vec![0.0]);
        assert!(r.samples[3].plant_input[0] > 0.0);
        // Feedback off before t_on = 0.5, on from sample 5.
        assert!(r.samples[..5].iter().all(|s| s.uf == vec![0.0]));
        assert!(r.samples[5..].iter().any(|s| s.uf[0] != 0.0));
        // Noise is added to both channels.
        assert!(r.samples.iter().all(|s| s.y_measured[1] != s.y[1]));
    }

    #[test]
    fn bad_values_name_the_key() {
        let err =
            |text: &str| parse(text).and_then(|c| c.validate(0.1, 1, 1).map_err(|e| e.to_string()));
        let e = err("[control.noise]\nvariance = -1.0\nseed = 1\n").unwrap_err();
        assert!(
            e.contains("[control.noise]") && e.contains("variance"),
            "{e}"
        );
        let e = err("[control.actuator]\ngain = 1.0\nomega = -6.0\nzeta = 0.3\n").unwrap_err();
        assert!(
            e.contains("[control.actuator]") && e.contains("omega"),
            "{e}"
        );
        let e = err("[control.feedback]\nkind = \"phase_shift\"\ngain = 1.0\ndelay = -2\n")
            .unwrap_err();
        assert!(e.contains("[control.feedback]"), "{e}");
        let e = err("[control.forcing]\ncomponents = [{ kind = \"chirp_linear\", amplitude = 1.0, f0 = 0.1, f1 = 0.2, duration = 0.0 }]\n").unwrap_err();
        assert!(
            e.contains("[control.forcing]") && e.contains("duration"),
            "{e}"
        );
        let e = parse("[control]\nnoise_level = 3\n").unwrap_err();
        assert!(e.contains("noise_level"), "{e}");
        let e = parse("[control.noise]\nvariance = \"big\"\nseed = 1\n").unwrap_err();
        assert!(e.contains("variance"), "{e}");
        // A forcing that starts after the run ends does nothing: refused.
        let c = parse("[control.forcing]\ncomponents = [{ kind = \"impulse\", amplitude = 1.0, t_start = 50.0 }]\n").unwrap();
        c.validate(0.1, 1, 1).unwrap();
        let e = c
            .build_loop(0.1, 1, 1, 100, Path::new("."))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("[control.forcing]") && e.contains("100 samples"),
            "{e}"
        );
        c.build_loop(0.1, 1, 1, 1000, Path::new(".")).unwrap();
    }

    #[test]
    fn controller_files_must_fit_the_plant() {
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
        let c =
            parse("[control.feedback]\nkind = \"lti\"\nfile = \"ctrl.h5\"\nt_on = 1.0\n").unwrap();
        // Without a directory the file is not looked at.
        c.validate(0.05, 1, 1).unwrap();
        c.build_loop(0.1, 1, 1, 10, dir.path()).unwrap();
        let msg = |r: Result<Loop>| r.err().expect("must fail").to_string();
        let e = msg(c.build_loop(0.05, 1, 1, 10, dir.path()));
        assert!(
            e.contains("ctrl.h5") && e.contains("[control.feedback]") && e.contains("dt = 0.1"),
            "{e}"
        );
        let e = msg(c.build_loop(0.1, 2, 1, 10, dir.path()));
        assert!(e.contains("ctrl.h5") && e.contains("2 input(s)"), "{e}");
        let e = msg(c.build_loop(0.1, 1, 1, 10, Path::new("/nonexistent")));
        assert!(e.contains("ctrl.h5"), "{e}");
    }
}
