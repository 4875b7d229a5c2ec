//! Discrete algebraic Riccati equation
//!
//!   X = A^T X A - A^T X B (R + B^T X B)^-1 B^T X A + Q
//!
//! solved by the structure-preserving doubling algorithm (SDA; Chu, Fan, Lin
//! & Wang 2004) and, unless its residual is already at round-off, polished by
//! at most two Newton (Hewer) steps, each a Stein equation solved by Smith
//! doubling. faer has no real Schur form, which the
//! classical Laub/Van Dooren pencil method needs; SDA needs only products and
//! LU solves and converges quadratically. R must be positive definite.
//!
//! The stabilizing solution exists iff (A, B) is stabilizable and (Q, A) has
//! no unobservable mode on the unit circle; both are checked by the PBH rank
//! test so that a bad design problem gets a clear error.

use crate::error::{ControlError, Result};
use crate::linalg::{self, norm_fro};
use ndarray::Array2;
use num_complex::Complex64;

/// The stabilizing solution of a DARE.
#[derive(Debug, Clone)]
pub struct DareSolution {
    /// Symmetric positive semidefinite stabilizing solution.
    pub x: Array2<f64>,
    /// Gain K = (R + B^T X B)^-1 B^T X A, so that A - B K is stable.
    pub k: Array2<f64>,
    /// Relative residual ||Res(X)||_F / ||X||_F (||Q||_F if X = 0).
    pub residual: f64,
    /// SDA doubling steps taken.
    pub iterations: usize,
    /// Newton (Hewer) refinement steps accepted.
    pub newton_steps: usize,
    /// Spectral radius of A - B K (below 1).
    pub closed_loop_radius: f64,
}

/// Relative PBH tolerance: sigma_min([A - lambda I, B]) below this times the
/// scale of the matrix counts as rank deficient. Round-off in the eigenvalues
/// of a diagonalizable A leaves sigma_min ~ 1e-15; genuine near-losses of
/// controllability above 1e-10 are left to the solver, which then reports a
/// large but finite X.
const PBH_TOL: f64 = 1e-10;

/// The relative residual at which the Newton polish stops: 1e-14, or n eps
/// for n states. Below n eps the residual is the round-off of forming it (its
/// products sum n terms), and a Newton step, a Stein solve that costs about
/// a third of a 150-state DARE, gains nothing the gain K can use. Measured
/// on the bench's 150-state problem: SDA alone 2.1e-14 (n eps = 3.3e-14),
/// scipy's solve_discrete_are 1.1e-14.
fn polished(n: usize) -> f64 {
    (n as f64 * f64::EPSILON).max(1e-14)
}

/// Modes within this distance of the unit circle count as on it.
const CIRCLE_TOL: f64 = 1e-10;

/// Solves the DARE for the stabilizing solution. See the module docs.
pub fn dare(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: &Array2<f64>,
    r: &Array2<f64>,
) -> Result<DareSolution> {
    check_inputs(a, b, q, r)?;
    let (n, m) = (a.nrows(), b.ncols());
    let q = sym(q);
    let r = sym(r);
    let rmin = min_sym_eig(&r)?;
    if rmin <= 0.0 {
        return Err(ControlError::invalid(format!(
            "dare: R must be positive definite (smallest eigenvalue {rmin:.3e})"
        )));
    }
    if min_sym_eig(&q)? < -1e-12 * norm_fro(&q).max(1e-300) {
        return Err(ControlError::invalid(
            "dare: Q must be positive semidefinite",
        ));
    }
    if n == 0 {
        return Ok(DareSolution {
            x: Array2::zeros((0, 0)),
            k: Array2::zeros((m, 0)),
            residual: 0.0,
            iterations: 0,
            newton_steps: 0,
            closed_loop_radius: 0.0,
        });
    }
    check_pbh(a, b, q.view(), n)?;

    let rib = linalg::solve(&r, &b.t().to_owned())?;
    let g0 = sym(&b.dot(&rib));
    let (x, mut iterations) = sda(a, &g0, &q)?;
    let (mut x, mut res, mut newton_steps) = polish(a, b, &q, &r, x)?;
    // One eigenvalue computation in the usual case: the closed loop of the
    // polished solution is checked once, and only a non-stabilizing one
    // (the case below) costs a second.
    let (mut k, mut radius) = gain_and_radius(a, b, &r, &x)?;
    if radius >= 1.0 {
        // With an unstable mode that the cost does not see, SDA from H0 = Q
        // converges to a non-stabilizing solution. Start instead from the
        // solution for a slightly larger Q (detectable, hence stabilizing)
        // and run Hewer's Newton iteration with the true Q: from a
        // stabilizing gain it decreases monotonically to the stabilizing X.
        let (x0, it0, hewer_steps) = hewer_from_larger_q(a, b, &q, &r, &g0)?;
        iterations += it0;
        let (xp, rp, steps) = polish(a, b, &q, &r, x0)?;
        (x, res, newton_steps) = (xp, rp, hewer_steps + steps);
        (k, radius) = gain_and_radius(a, b, &r, &x)?;
    }
    if radius >= 1.0 {
        return Err(ControlError::NotStabilizable(format!(
            "dare: the computed solution does not stabilize A - B K (spectral radius {radius:.6})"
        )));
    }
    Ok(DareSolution {
        x,
        k,
        residual: res,
        iterations,
        newton_steps,
        closed_loop_radius: radius,
    })
}

/// A, B, Q, R fit (A n x n, B n x m, Q n x n, R m x m) and are finite.
fn check_inputs(a: &Array2<f64>, b: &Array2<f64>, q: &Array2<f64>, r: &Array2<f64>) -> Result<()> {
    let n = a.nrows();
    let m = b.ncols();
    if a.ncols() != n || b.nrows() != n || q.dim() != (n, n) || r.dim() != (m, m) {
        return Err(ControlError::Dimension(format!(
            "dare: A {:?}, B {:?}, Q {:?}, R {:?} do not fit (A n x n, B n x m, Q n x n, R m x m)",
            a.dim(),
            b.dim(),
            q.dim(),
            r.dim()
        )));
    }
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if mat.iter().any(|v| !v.is_finite()) {
            return Err(ControlError::invalid(format!(
                "dare: {name} holds NaN or Inf"
            )));
        }
    }
    Ok(())
}

/// The stabilizing X when SDA from H0 = Q found a non-stabilizing one:
/// SDA for a slightly larger Q (detectable, hence stabilizing), then Hewer's
/// Newton iteration with the true Q. Returns X, the SDA iterations and the
/// Newton steps.
fn hewer_from_larger_q(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: &Array2<f64>,
    r: &Array2<f64>,
    g0: &Array2<f64>,
) -> Result<(Array2<f64>, usize, usize)> {
    let n = a.nrows();
    let delta = 1e-6 * norm_fro(q).max(norm_fro(g0)).max(1.0);
    let (mut x, iterations) = sda(a, g0, &(q + &(Array2::<f64>::eye(n) * delta)))?;
    let mut newton_steps = 0;
    for _ in 0..100 {
        let xn = hewer_step(a, b, q, r, &x)?;
        let change = norm_fro(&(&xn - &x));
        x = xn;
        newton_steps += 1;
        if change <= 1e-14 * norm_fro(&x).max(1e-300) {
            break;
        }
    }
    Ok((x, iterations, newton_steps))
}

/// SDA: A0 = A, G0 = B R^-1 B^T, H0 = Q; H_k -> X quadratically.
fn sda(a: &Array2<f64>, g0: &Array2<f64>, q: &Array2<f64>) -> Result<(Array2<f64>, usize)> {
    let n = a.nrows();
    let mut ak = a.clone();
    let mut gk = g0.clone();
    let mut hk = q.clone();
    let id = Array2::<f64>::eye(n);
    let mut iterations = 0;
    for it in 1..=100 {
        iterations = it;
        let w = &id + &gk.dot(&hk);
        // One factorization of W for both right-hand sides.
        let both = ndarray::concatenate![ndarray::Axis(1), ak, gk];
        let sol = linalg::solve(&w, &both)
            .map_err(|e| ControlError::Numerical(format!("dare: SDA step {it}: {e}")))?;
        let wa = sol.slice(ndarray::s![.., ..n]).to_owned();
        let wg = sol.slice(ndarray::s![.., n..]).to_owned();
        let h_new = sym(&(&hk + &ak.t().dot(&hk).dot(&wa)));
        let g_new = sym(&(&gk + &ak.dot(&wg).dot(&ak.t())));
        let a_new = ak.dot(&wa);
        let dh = norm_fro(&(&h_new - &hk));
        let hn = norm_fro(&h_new);
        hk = h_new;
        gk = g_new;
        ak = a_new;
        let an = norm_fro(&ak);
        if !hn.is_finite() || !an.is_finite() {
            break;
        }
        if dh <= 1e-14 * hn.max(1e-300) || an <= 1e-15 {
            return Ok((hk, iterations));
        }
    }
    Err(ControlError::Numerical(format!(
        "dare: doubling did not converge in {iterations} steps; the problem is close to \
         losing stabilizability or detectability"
    )))
}

/// Newton (Hewer) polish: each step solves a Stein equation with the
/// current closed loop; a step is kept only if it lowers the residual (at
/// most two, none once the residual is below `polished`: a step costs a Stein
/// solve, about a third of a 150-state DARE, and from there it gains only
/// round-off). Returns X, its residual and the steps kept.
fn polish(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: &Array2<f64>,
    r: &Array2<f64>,
    mut x: Array2<f64>,
) -> Result<(Array2<f64>, f64, usize)> {
    let mut res = residual(a, b, q, r, &x)?;
    let mut steps = 0;
    for _ in 0..2 {
        if res <= polished(a.nrows()) {
            break;
        }
        let Ok(xn) = hewer_step(a, b, q, r, &x) else {
            break;
        };
        let rn = residual(a, b, q, r, &xn)?;
        if rn < res {
            x = xn;
            res = rn;
            steps += 1;
        } else {
            break;
        }
    }
    Ok((x, res, steps))
}

/// The gain of X and the spectral radius of A - B K.
fn gain_and_radius(
    a: &Array2<f64>,
    b: &Array2<f64>,
    r: &Array2<f64>,
    x: &Array2<f64>,
) -> Result<(Array2<f64>, f64)> {
    let k = gain(a, b, r, x)?;
    let radius = linalg::eigvals(&(a - &b.dot(&k)))?
        .iter()
        .map(|p| p.norm())
        .fold(0.0, f64::max);
    Ok((k, radius))
}

/// One Hewer step: K from X, then X+ solves X+ = Acl^T X+ Acl + Q + K^T R K.
fn hewer_step(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: &Array2<f64>,
    r: &Array2<f64>,
    x: &Array2<f64>,
) -> Result<Array2<f64>> {
    let k = gain(a, b, r, x)?;
    let acl = a - &b.dot(&k);
    stein(&acl, &sym(&(q + &k.t().dot(r).dot(&k))))
}

/// K = (R + B^T X B)^-1 B^T X A.
fn gain(a: &Array2<f64>, b: &Array2<f64>, r: &Array2<f64>, x: &Array2<f64>) -> Result<Array2<f64>> {
    let btx = b.t().dot(x);
    linalg::solve(&(r + &btx.dot(b)), &btx.dot(a))
}

/// Relative residual of a candidate solution: ||Res(X)||_F / ||X||_F.
pub fn residual(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: &Array2<f64>,
    r: &Array2<f64>,
    x: &Array2<f64>,
) -> Result<f64> {
    let k = gain(a, b, r, x)?;
    let atxa = a.t().dot(x).dot(a);
    let atxb = a.t().dot(x).dot(b);
    let res = &atxa - x - &atxb.dot(&k) + q;
    let scale = norm_fro(x);
    let scale = if scale > 0.0 {
        scale
    } else {
        norm_fro(q).max(1e-300)
    };
    Ok(norm_fro(&res) / scale)
}

/// Solves the Stein (discrete Lyapunov) equation X = A^T X A + Q for a
/// stable A by Smith doubling: X = sum_k (A^T)^k Q A^k, doubled each step.
pub fn stein(a: &Array2<f64>, q: &Array2<f64>) -> Result<Array2<f64>> {
    let n = a.nrows();
    if a.ncols() != n || q.dim() != (n, n) {
        return Err(ControlError::Dimension(format!(
            "stein: A {:?} and Q {:?} must be square and equal",
            a.dim(),
            q.dim()
        )));
    }
    let mut x = q.clone();
    let mut ak = a.clone();
    for _ in 0..200 {
        let inc = ak.t().dot(&x).dot(&ak);
        let xi = norm_fro(&inc);
        x = &x + &inc;
        ak = ak.dot(&ak);
        let an = norm_fro(&ak);
        if !an.is_finite() || !xi.is_finite() {
            break;
        }
        if xi <= 1e-17 * norm_fro(&x) || an < 1e-300 {
            return Ok(sym(&x));
        }
    }
    Err(ControlError::Numerical(
        "stein: Smith doubling did not converge (A is not stable)".into(),
    ))
}

fn sym(m: &Array2<f64>) -> Array2<f64> {
    (m + &m.t()) * 0.5
}

fn min_sym_eig(m: &Array2<f64>) -> Result<f64> {
    if m.nrows() == 0 {
        return Ok(f64::INFINITY);
    }
    Ok(linalg::sym_eigvals(m)?
        .into_iter()
        .fold(f64::INFINITY, f64::min))
}

/// sigma_min of [A - lambda I, M] (M beside: n x m) or, with `stack`, of
/// [A - lambda I; M] (M below: m x n), in complex arithmetic (singular
/// values only, which is much cheaper than a full SVD).
fn pbh_sigma(
    a: &Array2<f64>,
    mmat: ndarray::ArrayView2<f64>,
    lam: Complex64,
    stack: bool,
) -> Result<f64> {
    use faer::Mat;
    let n = a.nrows();
    let c = |v: f64| Complex64::new(v, 0.0);
    let entry = |i: usize, j: usize| {
        if i == j {
            c(a[[i, j]]) - lam
        } else {
            c(a[[i, j]])
        }
    };
    let m: Mat<Complex64> = if stack {
        Mat::from_fn(n + mmat.nrows(), n, |i, j| {
            if i < n {
                entry(i, j)
            } else {
                c(mmat[[i - n, j]])
            }
        })
    } else {
        Mat::from_fn(n, n + mmat.ncols(), |i, j| {
            if j < n {
                entry(i, j)
            } else {
                c(mmat[[i, j - n]])
            }
        })
    };
    let sv = m
        .singular_values()
        .map_err(|e| ControlError::Numerical(format!("PBH test: SVD failed: {e:?}")))?;
    // The matrix has rank n exactly when its n-th singular value is nonzero.
    Ok(sv.get(n - 1).copied().unwrap_or(0.0))
}

fn check_pbh(
    a: &Array2<f64>,
    b: &Array2<f64>,
    q: ndarray::ArrayView2<f64>,
    n: usize,
) -> Result<()> {
    let poles = linalg::eigvals(a)?;
    let scale = (norm_fro(a) + norm_fro(b)).max(1e-300);
    let qscale = (norm_fro(a) + norm_fro(&q.to_owned())).max(1e-300);
    for lam in &poles {
        if lam.norm() >= 1.0 - CIRCLE_TOL {
            let smin = pbh_sigma(a, b.view(), *lam, false)?;
            if smin <= PBH_TOL * scale {
                return Err(ControlError::NotStabilizable(format!(
                    "the mode at z = {:.6}{:+.6}i (|z| = {:.6}) cannot be reached by the input \
                     (PBH rank test, sigma_min = {smin:.2e})",
                    lam.re,
                    lam.im,
                    lam.norm()
                )));
            }
        }
        if (lam.norm() - 1.0).abs() <= CIRCLE_TOL.max(1e-8) {
            let smin = pbh_sigma(a, q, *lam, true)?;
            if smin <= PBH_TOL * qscale {
                return Err(ControlError::NotDetectable(format!(
                    "the mode at z = {:.6}{:+.6}i lies on the unit circle and is not seen by the \
                     cost/output (PBH rank test, sigma_min = {smin:.2e})",
                    lam.re, lam.im
                )));
            }
        }
    }
    let _ = n;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;
    use rand::{Rng, SeedableRng};

    fn max_rel_err(x: &Array2<f64>, exact: &Array2<f64>) -> f64 {
        norm_fro(&(x - exact)) / norm_fro(exact)
    }

    #[test]
    fn darex_1_3_closed_form() {
        // SLICOT DAREX / BB02AD example 1.3.
        let a = array![[0.0, 1.0], [0.0, 0.0]];
        let b = array![[0.0], [1.0]];
        let q = array![[1.0, 2.0], [2.0, 4.0]];
        let r = array![[1.0]];
        let sol = dare(&a, &b, &q, &r).unwrap();
        let exact = array![[1.0, 2.0], [2.0, 2.0 + 5f64.sqrt()]];
        let e = max_rel_err(&sol.x, &exact);
        println!(
            "DAREX 1.3: rel error {e:.2e}, residual {:.2e}, {} SDA + {} Newton",
            sol.residual, sol.iterations, sol.newton_steps
        );
        assert!(e < 1e-12, "error {e}");
        assert!(sol.residual < 1e-10, "residual {}", sol.residual);
        assert!(sol.closed_loop_radius < 1.0);
    }

    #[test]
    fn darex_1_1_closed_form() {
        // BB02AD example 1.1 (Jonckheere 1981): X = (1 + sqrt 5)/2 * Q.
        let a = array![[4.0, 3.0], [-4.5, -3.5]];
        let b = array![[1.0], [-1.0]];
        let q = array![[9.0, 6.0], [6.0, 4.0]];
        let r = array![[1.0]];
        let sol = dare(&a, &b, &q, &r).unwrap();
        let exact = &q * ((1.0 + 5f64.sqrt()) / 2.0);
        let e = max_rel_err(&sol.x, &exact);
        println!(
            "DAREX 1.1: rel error {e:.2e}, residual {:.2e}",
            sol.residual
        );
        assert!(e < 1e-12, "error {e}");
        assert!(sol.residual < 1e-10, "residual {}", sol.residual);
    }

    #[test]
    fn scalar_dare_closed_form() {
        // b^2 x^2 + (r - a^2 r - q b^2) x - q r = 0, positive root.
        for &(a, b, q, r) in &[
            (2.0, 1.0, 1.0, 1.0),
            (0.5, 3.0, 0.1, 7.0),
            (-1.3, 0.2, 5.0, 0.01),
        ] {
            let (aa, bb, qq, rr): (f64, f64, f64, f64) = (a, b, q, r);
            let p = rr - aa * aa * rr - qq * bb * bb;
            let exact = (-p + (p * p + 4.0 * bb * bb * qq * rr).sqrt()) / (2.0 * bb * bb);
            let sol = dare(&array![[a]], &array![[b]], &array![[q]], &array![[r]]).unwrap();
            let e = ((sol.x[[0, 0]] - exact) / exact).abs();
            println!(
                "scalar ({a}, {b}, {q}, {r}): rel error {e:.2e}, residual {:.2e}",
                sol.residual
            );
            assert!(e < 1e-12, "{a} {b} {q} {r}");
            assert!(sol.residual < 1e-10);
        }
    }

    #[test]
    fn random_systems_reach_small_residual() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for n in [4usize, 12, 30] {
            let a = Array2::from_shape_fn((n, n), |_| {
                rng.random_range(-1.0..1.0) * 1.2 / (n as f64).sqrt()
            });
            let b = Array2::from_shape_fn((n, 2), |_| rng.random_range(-1.0..1.0));
            let c = Array2::from_shape_fn((1, n), |_| rng.random_range(-1.0..1.0));
            let q = c.t().dot(&c);
            let r = Array2::eye(2) * 0.1;
            let sol = dare(&a, &b, &q, &r).unwrap();
            println!("random n = {n}: residual {:.2e}", sol.residual);
            // Measured residuals 1e-16 .. 1e-15.
            assert!(sol.residual < 1e-12, "n = {n}: residual {}", sol.residual);
            assert!(sol.closed_loop_radius < 1.0);
        }
    }

    #[test]
    fn unobserved_unstable_mode_is_still_stabilized() {
        // Mode at 2 is not in the cost; the stabilizing X still moves it inside.
        let a = array![[2.0, 0.0], [0.0, 0.5]];
        let b = array![[1.0], [1.0]];
        let q = array![[0.0, 0.0], [0.0, 1.0]];
        let sol = dare(&a, &b, &q, &array![[1.0]]).unwrap();
        assert!(sol.closed_loop_radius < 1.0 && sol.residual < 1e-10);
    }

    #[test]
    fn bad_problems_get_clear_errors() {
        let a = array![[2.0, 0.0], [0.0, 0.5]];
        let q = Array2::eye(2);
        let r = array![[1.0]];
        // Unstable mode unreachable.
        let e = dare(&a, &array![[0.0], [1.0]], &q, &r).unwrap_err();
        assert!(matches!(e, ControlError::NotStabilizable(_)), "{e}");
        assert!(e.to_string().contains("z = 2.0"), "{e}");
        // Unit-circle mode unseen by the cost.
        let a1 = array![[1.0, 0.0], [0.0, 0.5]];
        let e = dare(
            &a1,
            &array![[1.0], [1.0]],
            &array![[0.0, 0.0], [0.0, 1.0]],
            &r,
        )
        .unwrap_err();
        assert!(matches!(e, ControlError::NotDetectable(_)), "{e}");
        // R not positive definite.
        assert!(matches!(
            dare(&a, &array![[1.0], [1.0]], &q, &array![[0.0]]),
            Err(ControlError::InvalidInput(_))
        ));
    }

    #[test]
    fn stein_matches_series() {
        let a = array![[0.5, 0.2], [-0.1, 0.3]];
        let q = array![[1.0, 0.0], [0.0, 2.0]];
        let x = stein(&a, &q).unwrap();
        let res = &a.t().dot(&x).dot(&a) + &q - &x;
        assert!(norm_fro(&res) < 1e-14);
        assert!(stein(&array![[1.1]], &array![[1.0]]).is_err());
    }
}
