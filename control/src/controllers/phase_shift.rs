//! Phase-shift feedback, the trial-and-error stabilizer of the paper's
//! Section 3.1: uf[k] = gain * y(t_k - delay), SISO (sensor channel 0).
//!
//! The delay is in samples and may be fractional: y between samples is
//! linear interpolation, y(k - m - f) = (1 - f) y[k-m] + f y[k-m-1]. Before
//! enough history exists the missing samples are zero (the state at reset).
//! At a frequency w the controller is a gain with phase lag w * delay * dt,
//! which is what one tunes by trial and error.

use super::{Controller, check_state_len};
use crate::error::{ControlError, Result};
use serde::Deserialize;
use std::collections::VecDeque;

/// Configuration (case TOML): `gain`, `delay` in samples (>= 0).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseShiftParams {
    pub gain: f64,
    pub delay: f64,
}

#[derive(Debug, Clone)]
pub struct PhaseShift {
    gain: f64,
    whole: usize,
    frac: f64,
    /// y[k], y[k-1], ... (newest first), whole + 2 long.
    hist: VecDeque<f64>,
}

impl PhaseShift {
    pub fn new(gain: f64, delay_samples: f64) -> Result<Self> {
        if !gain.is_finite() {
            return Err(ControlError::invalid(format!(
                "phase-shift gain = {gain}: it must be finite"
            )));
        }
        if !(delay_samples.is_finite() && delay_samples >= 0.0) {
            return Err(ControlError::invalid(format!(
                "phase-shift delay = {delay_samples} samples: it must be finite and >= 0"
            )));
        }
        let whole = delay_samples.floor() as usize;
        Ok(PhaseShift {
            gain,
            whole,
            frac: delay_samples - whole as f64,
            hist: VecDeque::from(vec![0.0; whole + 2]),
        })
    }

    pub fn from_params(p: &PhaseShiftParams) -> Result<Self> {
        Self::new(p.gain, p.delay)
    }

    /// The delay given as time; `dt` is the sampling interval.
    pub fn with_time_delay(gain: f64, delay_time: f64, dt: f64) -> Result<Self> {
        Self::new(gain, delay_time / dt)
    }
}

impl Controller for PhaseShift {
    fn n_inputs(&self) -> usize {
        1
    }
    fn n_outputs(&self) -> usize {
        1
    }
    fn output(&mut self, _t: f64, y: &[f64]) -> Vec<f64> {
        self.hist.pop_back();
        self.hist.push_front(y[0]);
        let m = self.whole;
        let yd = (1.0 - self.frac) * self.hist[m] + self.frac * self.hist[m + 1];
        vec![self.gain * yd]
    }
    fn reset(&mut self) {
        self.hist.iter_mut().for_each(|v| *v = 0.0);
    }
    fn state(&self) -> Vec<f64> {
        self.hist.iter().copied().collect()
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        check_state_len("phase-shift", s, self.hist.len())?;
        self.hist = s.iter().copied().collect();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_and_fractional_delay() {
        let mut c = PhaseShift::new(-2.0, 2.0).unwrap();
        let out: Vec<f64> = (0..5)
            .map(|k| c.output(0.0, &[k as f64 + 1.0])[0])
            .collect();
        assert_eq!(out, vec![0.0, 0.0, -2.0, -4.0, -6.0]);
        // A ramp delayed by 1.25 samples is the ramp shifted by 1.25 exactly.
        let mut c = PhaseShift::new(1.0, 1.25).unwrap();
        let mut last = 0.0;
        for k in 0..6 {
            last = c.output(0.0, &[k as f64])[0];
        }
        assert!((last - (5.0 - 1.25)).abs() < 1e-14, "{last}");
    }

    #[test]
    fn phase_lag_of_a_sinusoid() {
        // A sinusoid at w delayed by d samples lags by w d dt; with linear
        // interpolation the error is O((w dt)^2), here w dt = 2 pi / 50.
        let dt = 0.01;
        let w = 2.0 * std::f64::consts::PI * 2.0;
        let d = 3.4;
        let mut c = PhaseShift::new(1.0, d).unwrap();
        let mut err = 0.0f64;
        for k in 0..200 {
            let t = k as f64 * dt;
            let o = c.output(t, &[(w * t).sin()])[0];
            if k > 10 {
                err = err.max((o - (w * (t - d * dt)).sin()).abs());
            }
        }
        // Interpolation error bound (w dt)^2 / 8 = 2.0e-3; measured 1.9e-3.
        eprintln!("phase-shift interpolation error {err:e}");
        assert!(err < 2.1e-3, "{err}");
    }

    #[test]
    fn state_round_trip_and_bad_input() {
        let mut a = PhaseShift::new(1.5, 2.5).unwrap();
        for k in 0..3 {
            a.output(0.0, &[k as f64]);
        }
        let mut b = PhaseShift::new(1.5, 2.5).unwrap();
        b.set_state(&a.state()).unwrap();
        assert_eq!(a.output(0.0, &[9.0]), b.output(0.0, &[9.0]));
        assert!(b.set_state(&[1.0]).is_err());
        assert!(PhaseShift::new(1.0, -1.0).is_err());
    }
}
