//! LQR, Kalman predictor and the LQG regulator of Section 3.2.
//!
//! Sign convention (the paper's Fig. 1): the controller maps the measured y
//! to uf, and the plant receives u = uw - uf. The regulator law is
//! u = -K x_hat, so uf = +K x_hat. The estimator is the one-step predictor
//!
//!   x_hat[k+1] = A x_hat + B u + L (y - C x_hat - D u),  u = -K x_hat,
//!
//! which gives the controller C(z): A_c = A - B K - L C + L D K, B_c = L,
//! C_c = K, D_c = 0. With the plant in closed loop the poles are exactly
//! eig(A - B K) and eig(A - L C) (separation).

use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use crate::riccati::{self, DareSolution};
use ndarray::Array2;
use num_complex::Complex64;

/// The paper's second-order actuator L(s) = k wn^2 / (s^2 + 2 zeta wn s + wn^2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// Natural frequency, rad per unit time of the model's dt.
    pub wn: f64,
    pub zeta: f64,
    /// Static gain.
    pub k: f64,
}

/// Design inputs of the LQG regulator.
#[derive(Debug, Clone, PartialEq)]
pub struct LqgOptions {
    /// Control weight: Qu = qu I (Qx = C^T C).
    pub qu: f64,
    /// Measurement noise variance (V = noise_var I).
    pub noise_var: f64,
    /// Process noise variance at the plant input (W = process_var B B^T).
    pub process_var: f64,
    /// Optional actuator in series before the plant, discretized by ZOH.
    pub actuator: Option<Actuator>,
    /// State weight Qx = C^T diag(w) C, one weight per output (None: all 1,
    /// the paper's Qx = C^T C).
    pub qx_output: Option<Vec<f64>>,
}

impl LqgOptions {
    pub fn new(qu: f64, noise_var: f64) -> Self {
        LqgOptions {
            qu,
            noise_var,
            process_var: 1.0,
            actuator: None,
            qx_output: None,
        }
    }
}

/// A designed LQG regulator and everything it came from.
#[derive(Debug, Clone)]
pub struct Lqg {
    /// The design plant: the model, with the actuator in front if given.
    pub plant: StateSpace,
    /// The regulator y -> uf (plant gets u = uw - uf).
    pub controller: StateSpace,
    /// State-feedback gain (p x n).
    pub k: Array2<f64>,
    /// Predictor gain (n x q).
    pub l: Array2<f64>,
    /// Control Riccati solution.
    pub x: Array2<f64>,
    /// Filter Riccati solution (a priori error covariance).
    pub y: Array2<f64>,
    pub control_residual: f64,
    pub filter_residual: f64,
}

/// Discrete LQR: K = (R + B^T X B)^-1 B^T X A for u = -K x.
pub fn dlqr(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: &Array2<f64>,
    r: &Array2<f64>,
) -> Result<DareSolution> {
    riccati::dare(a, b, q, r).map_err(|e| match e {
        ControlError::NotStabilizable(m) => {
            ControlError::NotStabilizable(format!("LQR (A, B): {m}"))
        }
        ControlError::NotDetectable(m) => ControlError::NotDetectable(format!("LQR (A, Q): {m}")),
        other => other,
    })
}

/// Kalman predictor gain L = A Y C^T (C Y C^T + V)^-1 from the dual DARE with
/// (A^T, C^T, W, V). Returns (L, solution of the dual DARE with x = Y).
pub fn kalman_predictor(
    a: &Array2<f64>,
    c: &Array2<f64>,
    w: &Array2<f64>,
    v: &Array2<f64>,
) -> Result<(Array2<f64>, DareSolution)> {
    let sol = riccati::dare(&a.t().to_owned(), &c.t().to_owned(), w, v).map_err(|e| match e {
        // The dual's "input" is the sensor and its "cost" is the noise.
        ControlError::NotStabilizable(m) => ControlError::NotDetectable(format!(
            "Kalman filter: (A, C) is not detectable, the sensor does not see an unstable mode \
             (dual problem: {m})"
        )),
        ControlError::NotDetectable(m) => ControlError::NotDetectable(format!(
            "Kalman filter: the process noise does not excite a mode on the unit circle \
             (dual problem: {m})"
        )),
        other => other,
    })?;
    let l = sol.k.t().to_owned();
    Ok((l, sol))
}

/// Designs the LQG regulator for `model` (see the module docs).
pub fn design(model: &StateSpace, opt: &LqgOptions) -> Result<Lqg> {
    if !(opt.qu.is_finite() && opt.qu > 0.0) {
        return Err(ControlError::invalid(format!(
            "qu = {}: the control weight must be positive",
            opt.qu
        )));
    }
    if !(opt.noise_var.is_finite() && opt.noise_var > 0.0) {
        return Err(ControlError::invalid(format!(
            "noise variance = {}: it must be positive (the Kalman filter needs V > 0)",
            opt.noise_var
        )));
    }
    if !(opt.process_var.is_finite() && opt.process_var >= 0.0) {
        return Err(ControlError::invalid(format!(
            "process noise variance = {}: it must be zero or positive",
            opt.process_var
        )));
    }
    if model.n_states() == 0 {
        return Err(ControlError::invalid("the model has no states"));
    }
    let plant = match opt.actuator {
        Some(act) => StateSpace::actuator(act.wn, act.zeta, act.k, model.dt)?.series(model)?,
        None => model.clone(),
    };
    let (a, b, c, d) = (&plant.a, &plant.b, &plant.c, &plant.d);
    let (p, q) = (plant.n_inputs(), plant.n_outputs());
    let qx = match &opt.qx_output {
        None => c.t().dot(c),
        Some(w) => {
            if w.len() != q {
                return Err(ControlError::invalid(format!(
                    "qx_output has {} weight(s) but the model has {q} output(s); give one per output",
                    w.len()
                )));
            }
            if w.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || w.iter().all(|v| *v == 0.0) {
                return Err(ControlError::invalid(format!(
                    "qx_output = {w:?}: expected finite weights >= 0, not all zero"
                )));
            }
            let mut wc = c.clone();
            for (i, mut row) in wc.rows_mut().into_iter().enumerate() {
                row *= w[i];
            }
            c.t().dot(&wc)
        }
    };
    let qu = Array2::<f64>::eye(p) * opt.qu;
    let ctrl = dlqr(a, b, &qx, &qu)?;
    let w = b.dot(&b.t()) * opt.process_var;
    let v = Array2::<f64>::eye(q) * opt.noise_var;
    let (l, filt) = kalman_predictor(a, c, &w, &v)?;
    let k = ctrl.k.clone();
    let ac = a - &b.dot(&k) - &l.dot(c) + &l.dot(d).dot(&k);
    let controller = StateSpace::new(ac, l.clone(), k.clone(), Array2::zeros((p, q)), plant.dt)?;
    Ok(Lqg {
        plant,
        controller,
        k,
        l,
        x: ctrl.x,
        y: filt.x,
        control_residual: ctrl.residual,
        filter_residual: filt.residual,
    })
}

impl Lqg {
    /// The closed loop from the forcing uw to the measurement y, with
    /// u = uw - uf; states [plant; controller].
    pub fn closed_loop(&self) -> Result<StateSpace> {
        self.plant.feedback(&self.controller, -1.0)
    }

    pub fn closed_loop_poles(&self) -> Result<Vec<Complex64>> {
        self.closed_loop()?.poles()
    }

    /// eig(A - B K) followed by eig(A - L C): what separation predicts.
    pub fn separation_poles(&self) -> Result<Vec<Complex64>> {
        let (a, b, c) = (&self.plant.a, &self.plant.b, &self.plant.c);
        let mut p = crate::linalg::eigvals(&(a - &b.dot(&self.k)))?;
        p.extend(crate::linalg::eigvals(&(a - &self.l.dot(c)))?);
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// Largest distance from a pole of `a` to its nearest unused match in `b`.
    fn match_poles(a: &[Complex64], b: &[Complex64]) -> f64 {
        assert_eq!(a.len(), b.len());
        let mut used = vec![false; b.len()];
        let mut worst: f64 = 0.0;
        for pa in a {
            let (j, d) = b
                .iter()
                .enumerate()
                .filter(|(j, _)| !used[*j])
                .map(|(j, pb)| (j, (pa - pb).norm()))
                .min_by(|x, y| x.1.partial_cmp(&y.1).unwrap())
                .unwrap();
            used[j] = true;
            worst = worst.max(d);
        }
        worst
    }

    /// An open-loop unstable lightly damped plant: a growing mode
    /// (r = 1.02 at 0.4 rad) and a stable one, with a D term.
    fn unstable_plant() -> StateSpace {
        let blk = |r: f64, w: f64| array![[r * w.cos(), -r * w.sin()], [r * w.sin(), r * w.cos()]];
        let mut a = Array2::zeros((4, 4));
        a.slice_mut(ndarray::s![..2, ..2]).assign(&blk(1.02, 0.4));
        a.slice_mut(ndarray::s![2.., 2..]).assign(&blk(0.95, 1.1));
        StateSpace::new(
            a,
            array![[1.0], [0.2], [0.5], [-0.3]],
            array![[0.3, 1.0, 0.4, 0.1]],
            array![[0.05]],
            0.1,
        )
        .unwrap()
    }

    #[test]
    #[allow(clippy::approx_constant)] // 6.28 is the paper's wL, not 2 pi
    fn separation_holds_and_loop_is_stable() {
        let plant = unstable_plant();
        assert!(!plant.is_stable().unwrap());
        for opt in [
            LqgOptions::new(0.1, 0.01),
            LqgOptions {
                actuator: Some(Actuator {
                    wn: 6.28,
                    zeta: 0.3,
                    k: 1.0,
                }),
                ..LqgOptions::new(2.5e-3, 7.5e-7)
            },
        ] {
            let lqg = design(&plant, &opt).unwrap();
            let cl = lqg.closed_loop_poles().unwrap();
            let sep = lqg.separation_poles().unwrap();
            let worst = match_poles(&cl, &sep);
            println!(
                "separation mismatch {worst:.2e}, residuals {:.1e} {:.1e}",
                lqg.control_residual, lqg.filter_residual
            );
            // Eigenvalues of the 2n x 2n closed loop vs the two n x n sets:
            // measured 8.5e-15 without the actuator, 5.9e-10 with it and the
            // paper's tiny noise variance (clustered fast filter poles are
            // ill-conditioned eigenvalues).
            assert!(worst < 1e-8, "separation mismatch {worst}");
            assert!(cl.iter().all(|p| p.norm() < 1.0));
            assert!(lqg.control_residual < 1e-10 && lqg.filter_residual < 1e-10);
            assert_eq!(lqg.controller.n_states(), lqg.plant.n_states());
        }
    }

    #[test]
    fn controller_sign_is_negative_feedback() {
        // Simulate plant + controller by hand with u = uw - uf and compare
        // with the closed-loop system's impulse response.
        let plant = unstable_plant();
        let lqg = design(&plant, &LqgOptions::new(0.1, 0.01)).unwrap();
        let cl = lqg.closed_loop().unwrap();
        let n = 60;
        let mut uw = Array2::zeros((n, 1));
        uw[[0, 0]] = 1.0;
        let y_cl = cl.simulate(&uw, None).unwrap();
        let (mut xp, mut xc) = (ndarray::Array1::zeros(4), ndarray::Array1::zeros(4));
        for k in 0..n {
            // D_c = 0, so uf depends on the controller state only.
            let uf = lqg.controller.c.dot(&xc);
            let u = &uw.row(k) - &uf;
            let y = plant.c.dot(&xp) + plant.d.dot(&u);
            assert!((y[0] - y_cl[[k, 0]]).abs() < 1e-12 * (1.0 + y[0].abs()));
            xp = plant.a.dot(&xp) + plant.b.dot(&u);
            xc = lqg.controller.a.dot(&xc) + lqg.controller.b.dot(&y);
        }
        // The loop decays.
        assert!(y_cl[[n - 1, 0]].abs() < 1e-2 * y_cl.iter().fold(0.0f64, |m, v| m.max(v.abs())));
    }

    #[test]
    fn undetectable_and_unstabilizable_are_errors() {
        // Unstable mode 1.5 invisible to the sensor.
        let p = StateSpace::new(
            array![[1.5, 0.0], [0.0, 0.5]],
            array![[1.0], [1.0]],
            array![[0.0, 1.0]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let e = design(&p, &LqgOptions::new(1.0, 0.1)).unwrap_err();
        assert!(matches!(e, ControlError::NotDetectable(_)), "{e}");
        // Unstable mode unreachable from the input.
        let p = StateSpace::new(
            array![[1.5, 0.0], [0.0, 0.5]],
            array![[0.0], [1.0]],
            array![[1.0, 1.0]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let e = design(&p, &LqgOptions::new(1.0, 0.1)).unwrap_err();
        assert!(matches!(e, ControlError::NotStabilizable(_)), "{e}");
        assert!(matches!(
            design(&p, &LqgOptions::new(-1.0, 0.1)),
            Err(ControlError::InvalidInput(_))
        ));
    }

    #[test]
    fn scalar_lqr_and_kalman_closed_forms() {
        // Scalar: K = b x a / (r + b^2 x), L = a y c / (c^2 y + v).
        let sol = dlqr(
            &array![[2.0]],
            &array![[1.0]],
            &array![[1.0]],
            &array![[1.0]],
        )
        .unwrap();
        let x = 2.0 + 5f64.sqrt();
        assert!((sol.k[[0, 0]] - 2.0 * x / (1.0 + x)).abs() < 1e-13);
        let (l, ysol) = kalman_predictor(
            &array![[2.0]],
            &array![[1.0]],
            &array![[1.0]],
            &array![[1.0]],
        )
        .unwrap();
        assert!((ysol.x[[0, 0]] - x).abs() < 1e-12);
        assert!((l[[0, 0]] - 2.0 * x / (x + 1.0)).abs() < 1e-13);
    }
}
