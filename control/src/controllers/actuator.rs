//! Actuator dynamics between the loop's u and the plant input (the body
//! force): L(s) = kL wL^2 / (s^2 + 2 zL wL s + wL^2), the paper's Section 4.2
//! (kL = 1, wL = 6.28, zL = 0.3).
//!
//! State x = (a, da/dt) with a the actuator output:
//!   da/dt = v,  dv/dt = -wL^2 a - 2 zL wL v + kL wL^2 u.
//!
//! [`DiscreteActuator`] is its exact zero-order-hold discretization at the
//! control sampling interval, and the loop runs it at the sample rate: the
//! plant input over interval k is a[k] = C x[k] (the actuator output at the
//! sampling instant, held), so the loop sees exactly the series model
//! `DiscreteActuator::state_space()` then P(z), the model a design "with the
//! actuator" uses. (A form stepped every solver step would vary the force
//! inside each interval, which the sampled-data models cannot see.)

use super::check_state_len;
use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use ndarray::Array1;
use serde::{Deserialize, Serialize};

/// L(s) parameters (case TOML keys `gain`, `omega`, `zeta`). `omega` is in
/// radians per plant time unit.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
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

    /// The continuous model advanced by `n_sub` classical RK4 steps over
    /// `dt` with u held: an independent reference for the ZOH form.
    fn rk4(p: ActuatorParams, x: &mut [f64; 2], u: f64, dt: f64, n_sub: usize) {
        let (k, w, z) = (p.gain, p.omega, p.zeta);
        let f = |x: [f64; 2]| [x[1], -w * w * x[0] - 2.0 * z * w * x[1] + k * w * w * u];
        let add = |a: [f64; 2], b: [f64; 2], c: f64| [a[0] + c * b[0], a[1] + c * b[1]];
        let h = dt / n_sub as f64;
        for _ in 0..n_sub {
            let k1 = f(*x);
            let k2 = f(add(*x, k1, 0.5 * h));
            let k3 = f(add(*x, k2, 0.5 * h));
            let k4 = f(add(*x, k3, h));
            for i in 0..2 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
    }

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
        let mut err_d = 0.0f64;
        for k in 1..=100 {
            d.advance(1.0);
            err_d = err_d.max((d.output() - exact(k as f64 * dt)).abs());
        }
        eprintln!("ZOH {err_d:e}");
        // ZOH is exact for a held input: only expm rounding remains
        // (measured 2.4e-15).
        assert!(err_d < 1e-13, "discrete {err_d}");
    }

    #[test]
    fn zoh_matches_fine_rk4_for_piecewise_constant_input() {
        let p = ActuatorParams::paper();
        let dt = 0.1;
        let mut d = DiscreteActuator::new(p, dt).unwrap();
        let mut x = [0.0; 2];
        let mut err = 0.0f64;
        for k in 0..300 {
            let u = ((k as f64) * 0.37).sin() + if k % 7 == 0 { 1.0 } else { 0.0 };
            d.advance(u);
            rk4(p, &mut x, u, dt, 25);
            err = err.max((d.output() - x[0]).abs());
        }
        // RK4 at w h = 0.025; measured 8.4e-9 on outputs of order 1.
        eprintln!("fine RK4 vs ZOH at sampling instants: {err:e}");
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
            DiscreteActuator::new(bad, 0.1)
                .unwrap_err()
                .to_string()
                .contains("omega")
        );
    }
}
