//! Exact linearization of the delay system about the quiescent state.
//!
//! Linearizing King's law, q' = kappa u_f(t - tau) / U with kappa = Q sqrt(3)/2,
//! the loop flame -> modes -> flame velocity is rank one, so the eigenvalues
//! are the roots of the scalar characteristic function
//!   D(s) = 1 + kappa e^{-s tau} vel_scale sum_j g_j / (s^2 + 2 zeta_j omega_j s + omega_j^2),
//!   g_j = cos(k_j x_f) b_flame_j omega_j,
//! with the delay kept exact (no Pade, no discretization). Each acoustic mode
//! is tracked by Newton's method on D(s) times that mode's own denominator,
//! which removes the pole the root sits next to.

use super::RijkeError;
use super::model::Modal;
use num_complex::Complex64;

/// One eigenvalue of the linearized tube, near acoustic mode `mode` (1-based).
#[derive(Debug, Clone, Copy)]
pub struct LinearMode {
    pub mode: usize,
    /// The eigenvalue s, 1/s (growth rate + i angular frequency).
    pub s: Complex64,
}

impl LinearMode {
    pub fn frequency_hz(&self) -> f64 {
        self.s.im / (2.0 * std::f64::consts::PI)
    }
    pub fn growth_rate(&self) -> f64 {
        self.s.re
    }
}

fn g(m: &Modal, j: usize) -> f64 {
    m.cos_flame[j] * m.b_flame[j] * m.omega[j]
}

fn den(m: &Modal, j: usize, s: Complex64) -> Complex64 {
    s * s + 2.0 * m.zeta[j] * m.omega[j] * s + m.omega[j] * m.omega[j]
}

/// D(s) multiplied by mode j's denominator.
fn char_j(m: &Modal, j: usize, s: Complex64) -> Complex64 {
    let kappa = m.flame_gain * 3f64.sqrt() / 2.0;
    let dj = den(m, j, s);
    let others: Complex64 = (0..m.n_modes())
        .filter(|&i| i != j)
        .map(|i| g(m, i) / den(m, i, s))
        .sum();
    dj + kappa * m.vel_scale * (-s * m.delay_s).exp() * (g(m, j) + dj * others)
}

/// The full characteristic function D(s) (zero at an eigenvalue).
pub fn characteristic(m: &Modal, s: Complex64) -> Complex64 {
    let kappa = m.flame_gain * 3f64.sqrt() / 2.0;
    let sum: Complex64 = (0..m.n_modes()).map(|i| g(m, i) / den(m, i, s)).sum();
    1.0 + kappa * m.vel_scale * (-s * m.delay_s).exp() * sum
}

/// The eigenvalue next to each acoustic mode, from Newton's method started at
/// the damped duct mode.
pub fn linear_modes(m: &Modal) -> Result<Vec<LinearMode>, RijkeError> {
    (0..m.n_modes())
        .map(|j| {
            let (w, z) = (m.omega[j], m.zeta[j]);
            let mut s = Complex64::new(-z * w, w * (1.0 - z * z).max(0.0).sqrt());
            for _ in 0..200 {
                // Central difference along the real axis is exact to O(h^2)
                // for this analytic function; h relative to |s|.
                let h = 1e-6 * s.norm();
                let f = char_j(m, j, s);
                let df = (char_j(m, j, s + h) - char_j(m, j, s - h)) / (2.0 * h);
                let ds = f / df;
                // Limit the step to a fraction of the mode spacing so Newton
                // cannot jump to a neighbouring mode's root.
                let lim = 0.3 * m.omega[0];
                s -= if ds.norm() > lim {
                    ds * (lim / ds.norm())
                } else {
                    ds
                };
                if ds.norm() < 1e-12 * s.norm() {
                    return Ok(LinearMode { mode: j + 1, s });
                }
            }
            Err(RijkeError::Numerical(format!(
                "Newton's method did not converge for the eigenvalue near mode {}",
                j + 1
            )))
        })
        .collect()
}
