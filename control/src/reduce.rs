//! Frequency-limited balanced truncation (Gawronski & Juang, 1990): a
//! reduced model balanced on the controllability and observability
//! gramians restricted to a band,
//!   P = (1/pi) int_{theta1}^{theta2} Re[(z I - A)^-1 B B^T (z I - A)^-H] dtheta,
//! z = e^{i theta}, Q likewise with (A^T, C^T). ERA's full-band balancing
//! keeps the modes with the largest Hankel singular values wherever they
//! are; on the cavity DNS it kept two modes at St 9-10 and lost the third
//! Rossiter peak (St 0.98) at 8 states. Restricting the gramians to the band
//! keeps the band's modes. The gramians are integrated by the midpoint rule
//! (no closed form for a system with unstable poles is needed this way; only
//! poles on the unit circle inside the band are excluded). Written by hand:
//! no crate offers frequency-limited balancing.

use crate::error::{ControlError, Result};
use crate::linalg::{solve, svd};
use crate::lti::StateSpace;
use ndarray::{Array1, Array2, s};

/// Midpoints of the band [f_lo, f_hi] (cycles per time unit) used for the
/// gramian quadrature.
const POINTS: usize = 600;

/// The band-limited gramian of (A, B): see the module docs.
fn band_gramian(
    a: &Array2<f64>,
    b: &Array2<f64>,
    dt: f64,
    f_lo: f64,
    f_hi: f64,
) -> Result<Array2<f64>> {
    let n = a.nrows();
    let (t1, t2) = (
        std::f64::consts::TAU * f_lo * dt,
        std::f64::consts::TAU * f_hi * dt,
    );
    let h = (t2 - t1) / POINTS as f64;
    let mut p = Array2::<f64>::zeros((n, n));
    let mut m = Array2::<f64>::zeros((2 * n, 2 * n));
    let mut rhs = Array2::<f64>::zeros((2 * n, b.ncols()));
    rhs.slice_mut(s![..n, ..]).assign(b);
    for k in 0..POINTS {
        let th = t1 + (k as f64 + 0.5) * h;
        let (sn, cs) = th.sin_cos();
        // (zI - A)(xr + i xi) = B as a real system of twice the size.
        for i in 0..n {
            for j in 0..n {
                let d = if i == j { cs } else { 0.0 } - a[[i, j]];
                m[[i, j]] = d;
                m[[n + i, n + j]] = d;
                m[[i, n + j]] = if i == j { -sn } else { 0.0 };
                m[[n + i, j]] = if i == j { sn } else { 0.0 };
            }
        }
        let x = solve(&m, &rhs)?;
        let (xr, xi) = (x.slice(s![..n, ..]), x.slice(s![n.., ..]));
        p = p + (xr.dot(&xr.t()) + xi.dot(&xi.t())) * (h / std::f64::consts::PI);
    }
    Ok(p)
}

/// A square-root factor L (P = L L^T) of a symmetric positive semidefinite
/// matrix, from its SVD (negative rounding noise clipped).
fn sqrt_factor(p: &Array2<f64>) -> Result<Array2<f64>> {
    let sym = (p + &p.t()) * 0.5;
    let (u, sv, _) = svd(&sym)?;
    let mut l = u;
    for (j, mut col) in l.columns_mut().into_iter().enumerate() {
        col *= sv[j].max(0.0).sqrt();
    }
    Ok(l)
}

/// The model of `order` states balanced on the gramians of the band
/// [f_lo, f_hi] (cycles per time unit), and the band's Hankel-like singular
/// values (all of them, largest first). SISO or MIMO, discrete time.
pub fn band_limited_truncation(
    sys: &StateSpace,
    f_lo: f64,
    f_hi: f64,
    order: usize,
) -> Result<(StateSpace, Array1<f64>)> {
    let nyq = 0.5 / sys.dt;
    if !(f_lo >= 0.0 && f_lo < f_hi && f_hi <= nyq) {
        return Err(ControlError::invalid(format!(
            "band [{f_lo}, {f_hi}]: expected 0 <= lo < hi <= the Nyquist frequency {nyq}"
        )));
    }
    let n = sys.n_states();
    if order == 0 || order > n {
        return Err(ControlError::invalid(format!(
            "order {order}: expected 1 to the model's {n} states"
        )));
    }
    let p = band_gramian(&sys.a, &sys.b, sys.dt, f_lo, f_hi)?;
    let q = band_gramian(
        &sys.a.t().to_owned(),
        &sys.c.t().to_owned(),
        sys.dt,
        f_lo,
        f_hi,
    )?;
    let (lp, lq) = (sqrt_factor(&p)?, sqrt_factor(&q)?);
    // svd returns V, not V^T.
    let (u, sv, v) = svd(&lq.t().dot(&lp))?;
    if sv[order - 1].is_nan() || sv[order - 1] <= 1e-14 * sv[0] {
        return Err(ControlError::invalid(format!(
            "order {order}: the band holds only {} significant states",
            sv.iter().filter(|&&v| v > 1e-14 * sv[0]).count()
        )));
    }
    let isq: Array1<f64> = sv.slice(s![..order]).mapv(|v| 1.0 / v.sqrt());
    let mut t = lp.dot(&v.slice(s![.., ..order]));
    for (j, mut col) in t.columns_mut().into_iter().enumerate() {
        col *= isq[j];
    }
    let mut ti = u.slice(s![.., ..order]).t().dot(&lq.t());
    for (i, mut row) in ti.rows_mut().into_iter().enumerate() {
        row *= isq[i];
    }
    let red = StateSpace::new(
        ti.dot(&sys.a).dot(&t),
        ti.dot(&sys.b),
        sys.c.dot(&t),
        sys.d.clone(),
        sys.dt,
    )?;
    Ok((red, sv))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::array;

    /// Two resonances, one at f = 0.05 inside the band and one at 0.3
    /// outside it with ten times the gain: full-band balancing at two states
    /// keeps the strong one, band-limited balancing the one in the band.
    #[test]
    fn keeps_the_mode_in_the_band() {
        let mode = |f: f64, r: f64| {
            let th = std::f64::consts::TAU * f;
            array![[r * th.cos(), -r * th.sin()], [r * th.sin(), r * th.cos()]]
        };
        let mut a = Array2::zeros((4, 4));
        a.slice_mut(s![..2, ..2]).assign(&mode(0.05, 0.98));
        a.slice_mut(s![2.., 2..]).assign(&mode(0.3, 0.98));
        let b = array![[1.0], [0.0], [10.0], [0.0]];
        let c = array![[1.0, 0.0, 1.0, 0.0]];
        let sys = StateSpace::new(a, b, c, array![[0.0]], 1.0).unwrap();
        let (red, sv) = band_limited_truncation(&sys, 0.02, 0.1, 2).unwrap();
        assert_eq!(sv.len(), 4);
        let poles = red.poles().unwrap();
        let f = poles[0].arg().abs() / std::f64::consts::TAU;
        // Measured f = 0.04987 (numpy gives the same).
        assert!((f - 0.05).abs() < 1e-3, "reduced pole at f = {f}");
        // Around the in-band resonance the reduced model follows the full
        // one (not near the zero between the modes, which 2 states lack).
        let grid: Vec<f64> = (0..11).map(|k| 0.045 + 0.001 * k as f64).collect();
        let (g, gr) = (sys.freqresp(&grid).unwrap(), red.freqresp(&grid).unwrap());
        let worst = g
            .iter()
            .zip(&gr)
            .map(|(x, y)| (x[[0, 0]] - y[[0, 0]]).norm() / x[[0, 0]].norm())
            .fold(0.0, f64::max);
        eprintln!("in-band worst relative error {worst}");
        // Measured: 0.22 at worst (the dropped mode's tail, ten times as
        // strong, is what 2 states cannot hold).
        assert!(worst < 0.3, "in-band relative error {worst}");
        // The full-band choice (ERA's) keeps the strong mode instead.
        let era = crate::era::era(
            &crate::markov::of_system(&sys, 200),
            1.0,
            &crate::era::EraOptions {
                block_rows: None,
                block_cols: None,
                order: crate::era::Order::Fixed(2),
            },
        )
        .unwrap();
        let fe = era.sys.poles().unwrap()[0].arg().abs() / std::f64::consts::TAU;
        assert!((fe - 0.3).abs() < 2e-3, "ERA pole at f = {fe}");
        assert!(band_limited_truncation(&sys, 0.1, 0.02, 2).is_err());
        assert!(band_limited_truncation(&sys, 0.02, 0.1, 5).is_err());
    }
}
