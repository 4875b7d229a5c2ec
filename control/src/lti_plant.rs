//! A discrete state-space model as a [`Plant`]: the sampled-data plant
//! x[k+1] = A x[k] + B u[k] + G w[k],  y[k] = C x[k],
//! with optional seeded Gaussian process noise w (G n x m, w ~ N(0, std^2 I)).
//!
//! Used in tests of the loop and as a plain "plant = lti" (an ERA model).
//! The loop reads y before it computes u, so the plant must be strictly
//! proper: a nonzero D would make an algebraic loop. [`LtiPlant::new`]
//! rejects it; [`LtiPlant::drop_feedthrough`] zeroes it on purpose (an ERA D
//! estimated from a ZOH record is the response before the input has acted,
//! zero in truth and small noise in the estimate).
//!
//! The noise of step k is drawn from its own ChaCha stream (seed, k), so the
//! plant's whole state is (x, k) and a restart reproduces it bit for bit.

use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use crate::plant::Plant;
use ndarray::{Array1, Array2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

#[derive(Debug, Clone)]
struct ProcessNoise {
    g: Array2<f64>,
    std: f64,
    seed: u64,
}

#[derive(Debug, Clone)]
pub struct LtiPlant {
    sys: StateSpace,
    x: Array1<f64>,
    k: u64,
    noise: Option<ProcessNoise>,
}

/// The plant's full state, for checkpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct LtiPlantState {
    pub x: Vec<f64>,
    pub k: u64,
}

impl LtiPlant {
    /// Errors if D is not zero (see the module doc).
    pub fn new(sys: StateSpace) -> Result<Self> {
        if sys.d.iter().any(|v| *v != 0.0) {
            return Err(ControlError::invalid(
                "the plant's D matrix is nonzero: a sampled-data plant read before its input is \
                 computed must be strictly proper (use LtiPlant::drop_feedthrough to zero D)",
            ));
        }
        let n = sys.n_states();
        Ok(LtiPlant {
            sys,
            x: Array1::zeros(n),
            k: 0,
            noise: None,
        })
    }

    /// Zeroes D, then as [`LtiPlant::new`].
    pub fn drop_feedthrough(mut sys: StateSpace) -> Self {
        sys.d.fill(0.0);
        LtiPlant::new(sys).expect("D is zero")
    }

    /// Sets the initial state.
    pub fn with_state(mut self, x0: Array1<f64>) -> Result<Self> {
        if x0.len() != self.sys.n_states() {
            return Err(ControlError::Dimension(format!(
                "initial state has {} entries but the plant has {} states",
                x0.len(),
                self.sys.n_states()
            )));
        }
        self.x = x0;
        Ok(self)
    }

    /// Adds process noise G w[k], w ~ N(0, std^2 I), seeded.
    pub fn with_process_noise(mut self, g: Array2<f64>, std: f64, seed: u64) -> Result<Self> {
        if g.nrows() != self.sys.n_states() {
            return Err(ControlError::Dimension(format!(
                "process-noise matrix G has {} rows but the plant has {} states",
                g.nrows(),
                self.sys.n_states()
            )));
        }
        if !(std.is_finite() && std >= 0.0) {
            return Err(ControlError::invalid(format!(
                "process-noise std = {std}: it must be finite and >= 0"
            )));
        }
        self.noise = Some(ProcessNoise { g, std, seed });
        Ok(self)
    }

    pub fn system(&self) -> &StateSpace {
        &self.sys
    }
    pub fn x(&self) -> &Array1<f64> {
        &self.x
    }

    pub fn state(&self) -> LtiPlantState {
        LtiPlantState {
            x: self.x.to_vec(),
            k: self.k,
        }
    }

    pub fn set_state(&mut self, s: &LtiPlantState) -> Result<()> {
        if s.x.len() != self.sys.n_states() {
            return Err(ControlError::Dimension(format!(
                "saved plant state has {} entries but the plant has {} states",
                s.x.len(),
                self.sys.n_states()
            )));
        }
        self.x = Array1::from(s.x.clone());
        self.k = s.k;
        Ok(())
    }
}

impl Plant for LtiPlant {
    fn n_inputs(&self) -> usize {
        self.sys.n_inputs()
    }
    fn n_outputs(&self) -> usize {
        self.sys.n_outputs()
    }
    fn sample_dt(&self) -> f64 {
        self.sys.dt
    }
    fn time(&self) -> f64 {
        self.k as f64 * self.sys.dt
    }
    fn measure(&self) -> Vec<f64> {
        self.sys.c.dot(&self.x).to_vec()
    }
    fn advance(&mut self, u: &[f64]) -> Result<()> {
        if u.len() != self.sys.n_inputs() {
            return Err(ControlError::Dimension(format!(
                "plant input has {} channels but the plant takes {}",
                u.len(),
                self.sys.n_inputs()
            )));
        }
        let u = Array1::from(u.to_vec());
        let mut next = self.sys.a.dot(&self.x) + self.sys.b.dot(&u);
        if let Some(pn) = &self.noise {
            let mut rng = ChaCha8Rng::seed_from_u64(pn.seed);
            rng.set_stream(self.k);
            let w = Array1::from_shape_fn(pn.g.ncols(), |_| {
                pn.std * rng.sample::<f64, _>(StandardNormal)
            });
            next += &pn.g.dot(&w);
        }
        self.x = next;
        self.k += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    fn sys() -> StateSpace {
        StateSpace::new(
            array![[0.9, 0.2], [-0.1, 0.8]],
            array![[0.0], [1.0]],
            array![[1.0, 0.5]],
            array![[0.0]],
            0.1,
        )
        .unwrap()
    }

    #[test]
    fn follows_the_difference_equation() {
        let mut p = LtiPlant::new(sys()).unwrap();
        let s = sys();
        let mut x = Array1::<f64>::zeros(2);
        for k in 0..20 {
            let u = [(k as f64 * 0.7).sin()];
            let y = p.measure();
            assert_eq!(y, s.c.dot(&x).to_vec());
            p.advance(&u).unwrap();
            x = s.a.dot(&x) + s.b.dot(&array![u[0]]);
        }
        assert!((p.time() - 2.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_feedthrough_and_bad_input() {
        let mut s = sys();
        s.d[[0, 0]] = 0.1;
        let e = LtiPlant::new(s.clone()).unwrap_err().to_string();
        assert!(e.contains("D matrix"), "{e}");
        let mut p = LtiPlant::drop_feedthrough(s);
        assert!(p.advance(&[1.0, 2.0]).is_err());
    }

    #[test]
    fn process_noise_is_seeded_and_restartable() {
        let mk = || {
            LtiPlant::new(sys())
                .unwrap()
                .with_process_noise(array![[1.0], [0.0]], 0.1, 7)
                .unwrap()
        };
        let mut a = mk();
        let mut b = mk();
        for _ in 0..10 {
            a.advance(&[0.0]).unwrap();
        }
        let saved = a.state();
        for _ in 0..10 {
            a.advance(&[0.0]).unwrap();
        }
        b.set_state(&saved).unwrap();
        for _ in 0..10 {
            b.advance(&[0.0]).unwrap();
        }
        assert_eq!(a.state(), b.state());
        assert!(a.x()[0] != 0.0, "noise must move the state");
    }
}
