//! Actuator dynamics between the loop's u and the plant input (the body
//! force): L(s) = kL wL^2 / (s^2 + 2 zL wL s + wL^2), the paper's Section 4.2
//! (kL = 1, wL = 6.28, zL = 0.3).
//!
//! State x = (a, da/dt) with a the actuator output:
//!   da/dt = v,  dv/dt = -wL^2 a - 2 zL wL v + kL wL^2 u.
//!
//! Two forms of the same model:
//! - [`Actuator`]: continuous, advanced by classical RK4 over any step h with
//!   u held, so a DNS can call it every solver step (it is linear, so RK4's
//!   error is O((wL h)^4) per unit time and tiny at solver steps).
//! - [`DiscreteActuator`]: exact zero-order-hold discretization at the
//!   control sampling interval, for loops that run at the sample rate. The
//!   plant input over interval k is a[k] = C x[k] (the actuator output at the
//!   sampling instant, held), so the loop sees exactly the series model
//!   `DiscreteActuator::state_space()` then P(z), the model a design "with
//!   the actuator" should use.

use super::check_state_len;
use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use ndarray::{Array1, Array2, array};
use serde::Deserialize;

/// L(s) parameters (case TOML keys `gain`, `omega`, `zeta`). `omega` is in
/// radians per plant time unit.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    pub gain: f64,
    pub omega: f64,
    pub zeta: f64,
}

impl ActuatorParams {
    /// The paper's actuator: kL = 1, wL = 6.28, zL = 0.3.
    // 6.28 is the paper's printed value, not 2 pi.
    #[allow(clippy::approx_constant)]
    pub fn paper() -> Self {
        ActuatorParams {
            gain: 1.0,
            omega: 6.28,
            zeta: 0.3,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if !self.gain.is_finite() {
            return Err(ControlError::invalid(format!(
                "actuator gain = {}: it must be finite",
                self.gain
            )));
        }
        if !(self.omega.is_finite() && self.omega > 0.0) {
            return Err(ControlError::invalid(format!(
                "actuator omega = {}: it must be positive (rad per time unit)",
                self.omega
            )));
        }
        if !(self.zeta.is_finite() && self.zeta >= 0.0) {
            return Err(ControlError::invalid(format!(
                "actuator zeta = {}: it must be >= 0",
                self.zeta
            )));
        }
        Ok(())
    }

    /// Continuous (A, B, C).
    pub fn continuous(&self) -> (Array2<f64>, Array2<f64>, Array2<f64>) {
        let w = self.omega;
        (
            array![[0.0, 1.0], [-w * w, -2.0 * self.zeta * w]],
            array![[0.0], [self.gain * w * w]],
            array![[1.0, 0.0]],
        )
    }
}

/// Continuous actuator advanced with a fine step.
#[derive(Debug, Clone, PartialEq)]
pub struct Actuator {
    params: ActuatorParams,
    x: [f64; 2],
}

impl Actuator {
    pub fn new(params: ActuatorParams) -> Result<Self> {
        params.validate()?;
        Ok(Actuator {
            params,
            x: [0.0; 2],
        })
    }
    pub fn params(&self) -> ActuatorParams {
        self.params
    }
    /// The actuator output a (the force the plant gets).
    pub fn output(&self) -> f64 {
        self.x[0]
    }
    fn rhs(&self, x: [f64; 2], u: f64) -> [f64; 2] {
        let (k, w, z) = (self.params.gain, self.params.omega, self.params.zeta);
        [x[1], -w * w * x[0] - 2.0 * z * w * x[1] + k * w * w * u]
    }
    /// One RK4 step of length h with u held.
    pub fn advance(&mut self, u: f64, h: f64) {
        let x = self.x;
        let add = |a: [f64; 2], b: [f64; 2], c: f64| [a[0] + c * b[0], a[1] + c * b[1]];
        let k1 = self.rhs(x, u);
        let k2 = self.rhs(add(x, k1, 0.5 * h), u);
        let k3 = self.rhs(add(x, k2, 0.5 * h), u);
        let k4 = self.rhs(add(x, k3, h), u);
        for i in 0..2 {
            self.x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
    /// `n_sub` RK4 steps covering `dt`.
    pub fn advance_for(&mut self, u: f64, dt: f64, n_sub: usize) {
        let h = dt / n_sub.max(1) as f64;
        for _ in 0..n_sub.max(1) {
            self.advance(u, h);
        }
    }
    pub fn reset(&mut self) {
        self.x = [0.0; 2];
    }
    pub fn state(&self) -> Vec<f64> {
        self.x.to_vec()
    }
    pub fn set_state(&mut self, s: &[f64]) -> Result<()> {
        check_state_len("actuator", s, 2)?;
        self.x = [s[0], s[1]];
        Ok(())
    }
}

/// The actuator discretized exactly (ZOH) at the sampling interval
/// (`StateSpace::actuator`, states (a, da/dt)).
#[derive(Debug, Clone, PartialEq)]
pub struct DiscreteActuator {
    params: ActuatorParams,
    sys: StateSpace,
    x: Array1<f64>,
}

impl DiscreteActuator {
    pub fn new(params: ActuatorParams, dt: f64) -> Result<Self> {
        params.validate()?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "actuator sampling interval = {dt}: it must be positive"
            )));
        }
        // The same discretization as `lqg::design` uses for a design with
        // the actuator, so the loop runs exactly the model designed on.
        let sys = StateSpace::actuator(params.omega, params.zeta, params.gain, dt)?;
        debug_assert!(
            sys.d.iter().all(|v| *v == 0.0),
            "ZOH of a strictly proper L(s)"
        );
        Ok(DiscreteActuator {
            params,
            sys,
            x: Array1::zeros(2),
        })
    }
    pub fn params(&self) -> ActuatorParams {
        self.params
    }
    /// The discrete model u -> a, for series with a plant model in design.
    pub fn state_space(&self) -> &StateSpace {
        &self.sys
    }
    /// The actuator output at the current sampling instant.
    pub fn output(&self) -> f64 {
        self.sys.c.row(0).dot(&self.x)
    }
    /// Advances one sampling interval with u held.
    pub fn advance(&mut self, u: f64) {
        self.x = self.sys.a.dot(&self.x) + &self.sys.b.column(0) * u;
    }
    pub fn reset(&mut self) {
        self.x.fill(0.0);
    }
    pub fn state(&self) -> Vec<f64> {
        self.x.to_vec()
    }
    pub fn set_state(&mut self, s: &[f64]) -> Result<()> {
        check_state_len("actuator", s, 2)?;
        self.x = Array1::from(s.to_vec());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_response_matches_the_analytic_one() {
        // Unit step of an underdamped 2nd-order system:
        // a(t) = k (1 - e^{-z w t} (cos wd t + z / sqrt(1 - z^2) sin wd t)).
        let p = ActuatorParams::paper();
        let (w, z) = (p.omega, p.zeta);
        let wd = w * (1.0 - z * z).sqrt();
        let exact = |t: f64| {
            1.0 - (-z * w * t).exp() * ((wd * t).cos() + z / (1.0 - z * z).sqrt() * (wd * t).sin())
        };
        let dt = 0.05;
        let mut d = DiscreteActuator::new(p, dt).unwrap();
        let mut f10 = Actuator::new(p).unwrap();
        let mut f20 = Actuator::new(p).unwrap();
        let (mut err_d, mut err_10, mut err_20) = (0.0f64, 0.0f64, 0.0f64);
        for k in 1..=100 {
            d.advance(1.0);
            f10.advance_for(1.0, dt, 10);
            f20.advance_for(1.0, dt, 20);
            let t = k as f64 * dt;
            err_d = err_d.max((d.output() - exact(t)).abs());
            err_10 = err_10.max((f10.output() - exact(t)).abs());
            err_20 = err_20.max((f20.output() - exact(t)).abs());
        }
        eprintln!("ZOH {err_d:e}, RK4 h = dt/10 {err_10:e}, dt/20 {err_20:e}");
        // ZOH is exact for a held input: only expm rounding remains
        // (measured 2.4e-15). RK4 at w h = 0.031: measured 1.04e-8, and
        // fourth order: halving h divides the error by ~16 (measured 16.1).
        assert!(err_d < 1e-13, "discrete {err_d}");
        assert!(err_10 < 2e-8, "fine RK4 {err_10}");
        let ratio = err_10 / err_20;
        assert!((12.0..20.0).contains(&ratio), "RK4 order: ratio {ratio}");
    }

    #[test]
    fn fine_and_discrete_agree_for_piecewise_constant_input() {
        let p = ActuatorParams::paper();
        let dt = 0.1;
        let mut d = DiscreteActuator::new(p, dt).unwrap();
        let mut f = Actuator::new(p).unwrap();
        let mut err = 0.0f64;
        for k in 0..300 {
            let u = ((k as f64) * 0.37).sin() + if k % 7 == 0 { 1.0 } else { 0.0 };
            d.advance(u);
            // 25 solver steps per sample, as a DNS would call it.
            f.advance_for(u, dt, 25);
            err = err.max((d.output() - f.output()).abs());
        }
        // RK4 at w h = 0.025; measured 8.4e-9 on outputs of order 1.
        eprintln!("fine vs ZOH at sampling instants: {err:e}");
        assert!(err < 1.5e-8, "{err}");
    }

    #[test]
    fn state_round_trip_and_bad_params() {
        let p = ActuatorParams::paper();
        let mut a = DiscreteActuator::new(p, 0.1).unwrap();
        a.advance(1.0);
        let mut b = DiscreteActuator::new(p, 0.1).unwrap();
        b.set_state(&a.state()).unwrap();
        a.advance(0.5);
        b.advance(0.5);
        assert_eq!(a.output(), b.output());
        let bad = ActuatorParams { omega: -1.0, ..p };
        assert!(
            Actuator::new(bad)
                .unwrap_err()
                .to_string()
                .contains("omega")
        );
    }
}
