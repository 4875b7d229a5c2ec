//! A discrete linear controller mapping the measurement y to uf:
//! xc[k+1] = A xc[k] + B y[k],  uf[k] = C xc[k] + D y[k].
//!
//! This is the convention of the controller files `cavity design` writes
//! (an LQG regulator u = -K xhat is uf = K xhat, with u = uw - uf). Its
//! sampling interval must equal the plant's; the loop checks it.

use super::{Controller, check_state_len};
use crate::error::Result;
use crate::lti::StateSpace;
use ndarray::Array1;

#[derive(Debug, Clone)]
pub struct LtiController {
    sys: StateSpace,
    x: Array1<f64>,
    /// Operating point subtracted from the sensors (the mean the model's
    /// identification removed).
    y_offset: Array1<f64>,
    /// |uf| <= limit, each output (None: no limit). The state update does
    /// not see the clip: the realization has no input for the applied
    /// signal, so there is no anti-windup.
    limit: Option<f64>,
}

impl LtiController {
    pub fn new(sys: StateSpace) -> Self {
        let n = sys.n_states();
        let q = sys.n_inputs();
        LtiController {
            sys,
            x: Array1::zeros(n),
            y_offset: Array1::zeros(q),
            limit: None,
        }
    }
    /// The controller with its outputs clipped to [-u_max, u_max].
    pub fn with_limit(mut self, u_max: Option<f64>) -> Result<Self> {
        use crate::controller_io::{U_MAX_EXPECTED, valid_u_max};
        if let Some(u) = u_max
            && !valid_u_max(u)
        {
            return Err(crate::error::ControlError::invalid(format!(
                "u_max = {u}: {U_MAX_EXPECTED}"
            )));
        }
        self.limit = u_max;
        Ok(self)
    }
    /// The controller acting on y - offset.
    pub fn with_offset(mut self, offset: &[f64]) -> Result<Self> {
        if offset.len() != self.sys.n_inputs() {
            return Err(crate::error::ControlError::invalid(format!(
                "y_offset has {} value(s) but the controller reads {} sensor(s)",
                offset.len(),
                self.sys.n_inputs()
            )));
        }
        if offset.iter().any(|v| !v.is_finite()) {
            return Err(crate::error::ControlError::invalid(format!(
                "y_offset = {offset:?}: expected finite numbers"
            )));
        }
        self.y_offset = Array1::from(offset.to_vec());
        Ok(self)
    }
    pub fn system(&self) -> &StateSpace {
        &self.sys
    }
}

impl Controller for LtiController {
    fn n_inputs(&self) -> usize {
        self.sys.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.sys.n_outputs()
    }
    fn sample_dt(&self) -> Option<f64> {
        Some(self.sys.dt)
    }
    fn output(&mut self, _t: f64, y: &[f64]) -> Vec<f64> {
        let y = Array1::from(y[..self.sys.n_inputs()].to_vec()) - &self.y_offset;
        let mut uf = self.sys.c.dot(&self.x) + self.sys.d.dot(&y);
        self.x = self.sys.a.dot(&self.x) + self.sys.b.dot(&y);
        if let Some(m) = self.limit {
            uf.mapv_inplace(|v| v.clamp(-m, m));
        }
        uf.to_vec()
    }
    fn reset(&mut self) {
        self.x.fill(0.0);
    }
    fn state(&self) -> Vec<f64> {
        self.x.to_vec()
    }
    fn set_state(&mut self, s: &[f64]) -> Result<()> {
        check_state_len("LTI controller", s, self.x.len())?;
        self.x = Array1::from(s.to_vec());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// xc[k+1] = xc + y, uf = xc + 0.5 y: a discrete PI.
    fn pi() -> StateSpace {
        StateSpace::new(
            array![[1.0]],
            array![[1.0]],
            array![[1.0]],
            array![[0.5]],
            0.1,
        )
        .unwrap()
    }

    #[test]
    fn integrator_with_feedthrough() {
        let sys = pi();
        let mut c = LtiController::new(sys);
        let out: Vec<f64> = (0..4).map(|_| c.output(0.0, &[2.0])[0]).collect();
        assert_eq!(out, vec![1.0, 3.0, 5.0, 7.0]);
        assert_eq!(c.state(), vec![8.0]);
        c.reset();
        assert_eq!(c.output(0.0, &[2.0]), vec![1.0]);
        assert!(c.set_state(&[1.0, 2.0]).is_err());
        assert_eq!(c.sample_dt(), Some(0.1));
    }

    #[test]
    fn the_operating_point_is_subtracted() {
        let sys = pi();
        let mut c = LtiController::new(sys.clone()).with_offset(&[0.7]).unwrap();
        // y = 2.7 with the offset 0.7 is the y = 2 of the test above.
        let out: Vec<f64> = (0..4).map(|_| c.output(0.0, &[2.7])[0]).collect();
        let expect = [1.0, 3.0, 5.0, 7.0];
        for (o, e) in out.iter().zip(expect) {
            assert!((o - e).abs() < 1e-12, "{out:?}");
        }
        // At the operating point the regulator does nothing.
        let mut c = LtiController::new(sys.clone()).with_offset(&[0.7]).unwrap();
        assert_eq!(c.output(0.0, &[0.7]), vec![0.0]);
        assert!(LtiController::new(sys).with_offset(&[0.7, 0.1]).is_err());
    }

    #[test]
    fn the_output_is_clipped_and_the_state_runs_on() {
        let sys = pi();
        let mut c = LtiController::new(sys.clone())
            .with_limit(Some(4.0))
            .unwrap();
        let out: Vec<f64> = (0..4).map(|_| c.output(0.0, &[2.0])[0]).collect();
        assert_eq!(out, vec![1.0, 3.0, 4.0, 4.0]);
        assert_eq!(c.state(), vec![8.0], "the unclipped recursion's state");
        let mut c = LtiController::new(sys.clone())
            .with_limit(Some(2.0))
            .unwrap();
        assert_eq!(c.output(0.0, &[-10.0]), vec![-2.0]);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = LtiController::new(sys.clone())
                .with_limit(Some(bad))
                .unwrap_err();
            assert!(
                e.to_string().contains("expected a positive finite limit"),
                "{e}"
            );
        }
    }
}
