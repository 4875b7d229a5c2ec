//! Normalized coprime factors of a discrete plant G = C (zI - A)^-1 B + D
//! and the optimal robustness b_max = 1 / gamma_min of Glover-McFarlane
//! loop shaping, in the forms checked in `shared/notes/loop-shaping-and-nu-gap.md`
//! (section 1):
//!
//!   R = I + D D^T, S = I + D^T D, Ar = A - B S^-1 D^T C,
//!   X = Ar^T X Ar - Ar^T X B (S + B^T X B)^-1 B^T X Ar + C^T R^-1 C   (control DARE),
//!   Z = Ar Z Ar^T - Ar Z C^T (R + C Z C^T)^-1 C Z Ar^T + B S^-1 B^T   (filter DARE).
//!
//! Right factors G = N M^-1, with F = -(S + B^T X B)^-1 (B^T X A + D^T C)
//! and W = (S + B^T X B)^-1/2: [N; M] = (A + B F, B W, [C + D F; F], [D; I] W).
//! Left factors G = M~^-1 N~, with L = -(A Z C^T + B D^T)(R + C Z C^T)^-1 and
//! V = (R + C Z C^T)^-1/2: [N~ M~] = (A + L C, [B + L D, L], V C, V [D, I]).
//! In discrete time the normalizers W and V hold X and Z: the continuous
//! S^-1/2 and R^-1/2 would be wrong. gamma_min = sqrt(1 + lambda_max(X Z)),
//! with Z the a-priori (predictor) solution.
//!
//! The Ar form needs no cross term in the Riccati solver. Both DAREs have
//! stabilizing solutions when (A, B) is stabilizable and (C, A) detectable;
//! poles on the unit circle (an integrator) are fine.

use crate::error::{ControlError, Result};
use crate::lti::StateSpace;
use crate::{linalg, riccati};
use ndarray::{Array2, Axis, concatenate};

/// Both normalized coprime factorizations of one plant.
#[derive(Debug, Clone)]
pub struct CoprimeFactors {
    /// Right graph symbol [N; M]: m inputs, p + m outputs (N's p rows first).
    pub right: StateSpace,
    /// Left graph symbol [N~ M~]: m + p inputs (u first, then y), p outputs.
    pub left: StateSpace,
    /// Control DARE solution.
    pub x: Array2<f64>,
    /// Filter DARE solution (a priori).
    pub z: Array2<f64>,
    /// Largest relative residual of the two DAREs.
    pub residual: f64,
}

impl CoprimeFactors {
    /// sqrt(1 + lambda_max(X Z)): the smallest achievable H-infinity norm
    /// of the loop-shaping 4-block, 1 / b_max.
    pub fn gamma_min(&self) -> Result<f64> {
        let n = self.x.nrows();
        if n == 0 {
            return Ok(1.0);
        }
        let ev = linalg::eigvals(&self.x.dot(&self.z))?;
        // X Z is similar to Z^1/2 X Z^1/2 >= 0: its eigenvalues are real and
        // non-negative up to round-off.
        let lmax = ev.iter().map(|l| l.re).fold(0.0, f64::max);
        Ok((1.0 + lmax).sqrt())
    }
}

/// The normalized right and left coprime factors of `g`.
pub fn factors(g: &StateSpace) -> Result<CoprimeFactors> {
    let (a, b, c, d) = (&g.a, &g.b, &g.c, &g.d);
    let (n, m, p) = (g.n_states(), g.n_inputs(), g.n_outputs());
    let r = Array2::<f64>::eye(p) + d.dot(&d.t());
    let sm = Array2::<f64>::eye(m) + d.t().dot(d);
    let s_inv = linalg::inv(&sm)?;
    let r_inv = linalg::inv(&r)?;
    let (x, z, residual) = if n == 0 {
        (Array2::zeros((0, 0)), Array2::zeros((0, 0)), 0.0)
    } else {
        let ar = a - &b.dot(&s_inv).dot(&d.t()).dot(c);
        let ctrl = riccati::dare(&ar, b, &c.t().dot(&r_inv).dot(c), &sm).map_err(|e| {
            ControlError::Numerical(format!("coprime factors: control Riccati equation: {e}"))
        })?;
        let filt = riccati::dare(
            &ar.t().to_owned(),
            &c.t().to_owned(),
            &b.dot(&s_inv).dot(&b.t()),
            &r,
        )
        .map_err(|e| {
            ControlError::Numerical(format!("coprime factors: filter Riccati equation: {e}"))
        })?;
        (ctrl.x, filt.x, ctrl.residual.max(filt.residual))
    };

    // Right factors.
    let h = &sm + &b.t().dot(&x).dot(b);
    let f = -linalg::solve(&h, &(b.t().dot(&x).dot(a) + d.t().dot(c)))?;
    let w = linalg::sym_inv_sqrt(&h, "coprime factors: (S + B'XB)^-1/2")?;
    let right = StateSpace::new(
        a + &b.dot(&f),
        b.dot(&w),
        concatenate![Axis(0), c + &d.dot(&f), f],
        concatenate![Axis(0), d.dot(&w), w],
        g.dt,
    )?;

    // Left factors.
    let hl = &r + &c.dot(&z).dot(&c.t());
    let l = -linalg::solve(
        &hl.t().to_owned(),
        &(a.dot(&z).dot(&c.t()) + b.dot(&d.t())).t().to_owned(),
    )?
    .t()
    .to_owned();
    let v = linalg::sym_inv_sqrt(&hl, "coprime factors: (R + CZC')^-1/2")?;
    let left = StateSpace::new(
        a + &l.dot(c),
        concatenate![Axis(1), b + &l.dot(d), l],
        v.dot(c),
        v.dot(&concatenate![Axis(1), d.clone(), Array2::eye(p)]),
        g.dt,
    )?;
    Ok(CoprimeFactors {
        right,
        left,
        x,
        z,
        residual,
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::lti::sigma_max;
    use ndarray::{array, s};
    use num_complex::Complex64;

    /// The notes' SISO demo plant (section 3): three modal blocks, one
    /// unstable lightly damped pair, dt = 0.1, D = 0.
    /// Modal blocks [[r cos t, r sin t], [-r sin t, r cos t]], as the notes'.
    fn modal(blocks: &[(f64, f64)]) -> Array2<f64> {
        let n = 2 * blocks.len();
        let mut a = Array2::zeros((n, n));
        for (i, (r, t)) in blocks.iter().enumerate() {
            let (c, s) = (r * f64::cos(*t), r * f64::sin(*t));
            a[[2 * i, 2 * i]] = c;
            a[[2 * i, 2 * i + 1]] = s;
            a[[2 * i + 1, 2 * i]] = -s;
            a[[2 * i + 1, 2 * i + 1]] = c;
        }
        a
    }

    pub(crate) fn demo_siso() -> StateSpace {
        StateSpace::new(
            modal(&[(1.015, 0.6), (0.97, 0.25), (0.90, 1.5)]),
            array![[0.3], [-0.2], [0.5], [0.1], [-0.4], [0.25]],
            array![[0.2, 0.4, -0.3, 0.35, 0.15, -0.25]],
            array![[0.0]],
            0.1,
        )
        .unwrap()
    }

    /// The notes' 2x2 demo plant with D != 0 (section 3).
    pub(crate) fn demo_mimo() -> StateSpace {
        StateSpace::new(
            modal(&[(1.015, 0.8), (0.96, 0.3), (0.85, 2.0)]),
            array![
                [0.3, 0.1],
                [-0.2, 0.4],
                [0.5, -0.1],
                [0.1, 0.2],
                [-0.4, 0.3],
                [0.25, -0.2]
            ],
            array![
                [0.2, 0.4, -0.3, 0.35, 0.15, -0.25],
                [0.1, -0.3, 0.2, 0.25, -0.35, 0.3]
            ],
            array![[0.2, -0.1], [0.05, 0.3]],
            0.1,
        )
        .unwrap()
    }

    fn eval(g: &StateSpace, w: f64) -> Array2<Complex64> {
        g.evaluator()
            .unwrap()
            .eval(Complex64::from_polar(1.0, w))
            .unwrap()
    }

    #[test]
    fn factors_rebuild_the_plant_and_are_normalized() {
        for g in [demo_siso(), demo_mimo()] {
            let (p, m) = (g.n_outputs(), g.n_inputs());
            let cf = factors(&g).unwrap();
            assert!(cf.residual < 1e-10, "{}", cf.residual);
            assert!(cf.right.is_stable().unwrap() && cf.left.is_stable().unwrap());
            let mut worst: f64 = 0.0;
            for k in 1..60 {
                let w = 3.1 * k as f64 / 60.0;
                let gv = eval(&g, w);
                let r = eval(&cf.right, w);
                let (nn, mm) = (
                    r.slice(s![..p, ..]).to_owned(),
                    r.slice(s![p.., ..]).to_owned(),
                );
                // N M^-1 = G  <=>  N = G M.
                worst = worst.max(sigma_max(&(&nn - &gv.dot(&mm))));
                // N*N + M*M = I.
                let gram = nn.t().mapv(|v| v.conj()).dot(&nn) + mm.t().mapv(|v| v.conj()).dot(&mm);
                worst = worst.max(sigma_max(&(gram - Array2::<Complex64>::eye(m))));
                let l = eval(&cf.left, w);
                let (nl, ml) = (
                    l.slice(s![.., ..m]).to_owned(),
                    l.slice(s![.., m..]).to_owned(),
                );
                // M~^-1 N~ = G  <=>  N~ = M~ G;  N~N~* + M~M~* = I.
                worst = worst.max(sigma_max(&(&nl - &ml.dot(&gv))));
                let gram = nl.dot(&nl.t().mapv(|v| v.conj())) + ml.dot(&ml.t().mapv(|v| v.conj()));
                worst = worst.max(sigma_max(&(gram - Array2::<Complex64>::eye(p))));
            }
            // Measured 2e-15 to 4e-15; the DAREs are solved to 1e-15.
            assert!(worst < 1e-11, "{worst}");
        }
    }

    #[test]
    fn gamma_min_matches_the_notes() {
        // Notes section 3: gamma_min of the 2x2 demo plant (no weights) is
        // 1.822814 (printed to 6 decimals).
        let g = factors(&demo_mimo()).unwrap().gamma_min().unwrap();
        assert!((g - 1.822814).abs() < 6e-7, "{g}");
    }

    #[test]
    fn static_gain_and_integrator() {
        // G = k: X = Z = empty, gamma_min = 1; the factors are
        // N = k / sqrt(1 + k^2), M = 1 / sqrt(1 + k^2).
        let k = 3.0;
        let g = StateSpace::new(
            Array2::zeros((0, 0)),
            Array2::zeros((0, 1)),
            Array2::zeros((1, 0)),
            array![[k]],
            1.0,
        )
        .unwrap();
        let cf = factors(&g).unwrap();
        assert_eq!(cf.gamma_min().unwrap(), 1.0);
        assert!((cf.right.d[[0, 0]] - k / 10f64.sqrt()).abs() < 1e-15);
        assert!((cf.right.d[[1, 0]] - 1.0 / 10f64.sqrt()).abs() < 1e-15);
        // A pole on the unit circle: 0.1 / (z - 1) factors into stable symbols.
        let g = StateSpace::new(
            array![[1.0]],
            array![[1.0]],
            array![[0.1]],
            array![[0.0]],
            1.0,
        )
        .unwrap();
        let cf = factors(&g).unwrap();
        assert!(cf.right.spectral_radius().unwrap() < 1.0);
        assert!(cf.left.spectral_radius().unwrap() < 1.0);
    }
}
