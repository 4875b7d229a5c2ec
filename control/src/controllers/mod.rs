//! Controllers run once per sampling instant inside the sampled-data loop
//! (see `closed_loop`), and the forcing and actuator models that sit beside
//! them.
//!
//! Sign convention (the paper's Fig. 1): a feedback controller returns uf
//! and the plant gets u = uw - uf, uw being the forcing. A controller reads
//! the first [`Controller::n_inputs`] sensor channels of the plant.
//!
//! Every controller exports its full state as a `Vec<f64>` so a checkpoint
//! restores it bit for bit (integers such as counters are stored as f64,
//! exact below 2^53).

pub mod actuator;
pub mod config;
pub mod dynamic_phasor;
pub mod forcing;
pub mod lti_controller;
pub mod phase_shift;
pub mod spec;

pub use actuator::{ActuatorParams, DiscreteActuator};
pub use config::ControlConfig;
pub use dynamic_phasor::{DynamicPhasor, PhasorMode, Tracking};
pub use forcing::{Forcing, ForcingComponent, ForcingSpec};
pub use lti_controller::LtiController;
pub use phase_shift::{PhaseShift, PhaseShiftParams};
pub use spec::FeedbackSpec;

use crate::error::{ControlError, Result};

pub trait Controller {
    /// Number of sensor channels read (the first ones of the plant's outputs).
    fn n_inputs(&self) -> usize;
    /// Number of actuator channels driven.
    fn n_outputs(&self) -> usize;
    /// The sampling interval the controller was designed for, if it has one
    /// (a discrete model does; the loop refuses a plant sampled differently).
    fn sample_dt(&self) -> Option<f64> {
        None
    }
    /// uf at the sampling instant t, from the noisy measurement.
    /// Called exactly once per sampling instant, in order.
    fn output(&mut self, t: f64, y_measured: &[f64]) -> Vec<f64>;
    /// Back to the state at construction.
    fn reset(&mut self);
    /// Full internal state, for checkpoints.
    fn state(&self) -> Vec<f64>;
    /// Restores a state from [`Controller::state`].
    fn set_state(&mut self, s: &[f64]) -> Result<()>;
}

/// Checks a saved state's length; the message names the controller.
pub(crate) fn check_state_len(what: &str, s: &[f64], n: usize) -> Result<()> {
    if s.len() != n {
        return Err(ControlError::invalid(format!(
            "saved {what} state has {} values but {n} were expected (was it saved from a \
             differently configured controller?)",
            s.len()
        )));
    }
    Ok(())
}

/// A controller that sees y - offset: the sensor about its operating point.
/// The cavity's sensor reads the absolute pressure (about 1/gamma); fed to a
/// phase-shift controller that becomes a constant force, and a dynamic
/// phasor's low-pass lets a fraction of it through as one too (measured on
/// the tiny case: uf offset about -0.17 at gain 8). The offset is the mean
/// the loop should hold, e.g. the limit cycle's mean pressure.
pub struct SensorOffset<C> {
    pub inner: C,
    pub offset: Vec<f64>,
    shifted: Vec<f64>,
}

impl<C: Controller> SensorOffset<C> {
    pub fn new(inner: C, offset: Vec<f64>) -> Result<Self> {
        if offset.len() > inner.n_inputs() || offset.is_empty() {
            return Err(ControlError::invalid(format!(
                "y_offset has {} value(s) but the controller reads {} sensor(s)",
                offset.len(),
                inner.n_inputs()
            )));
        }
        if let Some(v) = offset.iter().find(|v| !v.is_finite()) {
            return Err(ControlError::invalid(format!(
                "y_offset = {v}: it must be finite"
            )));
        }
        Ok(SensorOffset {
            inner,
            offset,
            shifted: Vec::new(),
        })
    }
}

impl<C: Controller> Controller for SensorOffset<C> {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn sample_dt(&self) -> Option<f64> {
        self.inner.sample_dt()
    }
    fn output(&mut self, t: f64, y: &[f64]) -> Vec<f64> {
        self.shifted.clear();
        self.shifted.extend(
            y.iter()
                .enumerate()
                .map(|(i, v)| v - self.offset.get(i).copied().unwrap_or(0.0)),
        );
        let shifted = std::mem::take(&mut self.shifted);
        let out = self.inner.output(t, &shifted);
        self.shifted = shifted;
        out
    }
    fn reset(&mut self) {
        self.inner.reset()
    }
    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        self.inner.set_state(s)
    }
}

/// A controller switched on at `t_on`: uf = 0 before it.
///
/// Before `t_on` the inner controller is not run unless `warm_start` is set,
/// so an observer-based controller starts from its reset state at t_on
/// rather than having estimated with inputs that were never applied. With
/// `warm_start` it runs and only its output is discarded (useful for a
/// phasor filter that should be settled when it switches on).
pub struct SwitchOn<C> {
    pub inner: C,
    pub t_on: f64,
    pub warm_start: bool,
}

impl<C: Controller> SwitchOn<C> {
    pub fn new(inner: C, t_on: f64) -> Self {
        SwitchOn {
            inner,
            t_on,
            warm_start: false,
        }
    }
    pub fn warm(mut self) -> Self {
        self.warm_start = true;
        self
    }
    /// On from the first sampling instant at or after t_on; the slack stops
    /// t = k dt landing a rounding error short of t_on.
    pub fn is_on(&self, t: f64) -> bool {
        t >= self.t_on - 1e-9 * self.t_on.abs().max(1.0)
    }
}

impl<C: Controller> Controller for SwitchOn<C> {
    fn n_inputs(&self) -> usize {
        self.inner.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.inner.n_outputs()
    }
    fn sample_dt(&self) -> Option<f64> {
        self.inner.sample_dt()
    }
    fn output(&mut self, t: f64, y: &[f64]) -> Vec<f64> {
        if self.is_on(t) {
            self.inner.output(t, y)
        } else {
            if self.warm_start {
                self.inner.output(t, y);
            }
            vec![0.0; self.inner.n_outputs()]
        }
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        self.inner.set_state(s)
    }
}

impl<C: Controller + ?Sized> Controller for Box<C> {
    fn n_inputs(&self) -> usize {
        (**self).n_inputs()
    }
    fn n_outputs(&self) -> usize {
        (**self).n_outputs()
    }
    fn sample_dt(&self) -> Option<f64> {
        (**self).sample_dt()
    }
    fn output(&mut self, t: f64, y: &[f64]) -> Vec<f64> {
        (**self).output(t, y)
    }
    fn reset(&mut self) {
        (**self).reset()
    }
    fn state(&self) -> Vec<f64> {
        (**self).state()
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        (**self).set_state(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn switch_on_gates_output_and_state() {
        let ps = PhaseShift::new(2.0, 0.0).unwrap();
        let mut c = SwitchOn::new(ps, 0.3);
        let dt = 0.1;
        let outs: Vec<f64> = (0..5).map(|k| c.output(k as f64 * dt, &[1.0])[0]).collect();
        // 3 * 0.1 = 0.30000000000000004 > 0.3 but 0.1 + 0.1 + 0.1 style
        // rounding could fall below: the slack makes k = 3 switch on.
        assert_eq!(outs, vec![0.0, 0.0, 0.0, 2.0, 2.0]);
        let mut warm = SwitchOn::new(PhaseShift::new(1.0, 1.0).unwrap(), 0.2).warm();
        warm.output(0.0, &[5.0]);
        warm.output(0.1, &[6.0]);
        // Warm start: the delay line holds y from before switch-on.
        assert_eq!(warm.output(0.2, &[7.0]), vec![6.0]);
        let mut cold = SwitchOn::new(PhaseShift::new(1.0, 1.0).unwrap(), 0.2);
        cold.output(0.0, &[5.0]);
        cold.output(0.1, &[6.0]);
        assert_eq!(cold.output(0.2, &[7.0]), vec![0.0]);
    }
}
