//! Discrete-time linear time-invariant systems in state-space form.
//!
//! x[k+1] = A x[k] + B u[k],  y[k] = C x[k] + D u[k],  sampled every `dt`.
//! p inputs, q outputs, n states (the paper's notation, Eq. 1).

use crate::error::{ControlError, Result};
use ndarray::Array2;

#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    pub a: Array2<f64>,
    pub b: Array2<f64>,
    pub c: Array2<f64>,
    pub d: Array2<f64>,
    /// Sampling interval; the model maps sampled u[k] to sampled y[k].
    pub dt: f64,
}

impl StateSpace {
    pub fn new(
        a: Array2<f64>,
        b: Array2<f64>,
        c: Array2<f64>,
        d: Array2<f64>,
        dt: f64,
    ) -> Result<Self> {
        let n = a.nrows();
        if a.ncols() != n {
            return Err(ControlError::Dimension(format!(
                "A is {:?}; it must be square",
                a.dim()
            )));
        }
        if b.nrows() != n {
            return Err(ControlError::Dimension(format!(
                "B has {} rows but A is {n} x {n}",
                b.nrows()
            )));
        }
        if c.ncols() != n {
            return Err(ControlError::Dimension(format!(
                "C has {} columns but A is {n} x {n}",
                c.ncols()
            )));
        }
        if d.dim() != (c.nrows(), b.ncols()) {
            return Err(ControlError::Dimension(format!(
                "D is {:?} but C and B make it {} x {}",
                d.dim(),
                c.nrows(),
                b.ncols()
            )));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlError::invalid(format!(
                "dt = {dt}: it must be positive"
            )));
        }
        if [&a, &b, &c, &d]
            .iter()
            .any(|m| m.iter().any(|v| !v.is_finite()))
        {
            return Err(ControlError::invalid(
                "state-space matrices hold NaN or Inf",
            ));
        }
        Ok(StateSpace { a, b, c, d, dt })
    }
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }
}
